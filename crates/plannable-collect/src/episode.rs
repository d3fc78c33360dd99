//! Running one episode in an [`Env`] with the scripted expert or random
//! actions, recording what a dataset needs.

use plannable_core::seeding::rng_for;
use plannable_sim::{Action, Env, Frame, Observation, RenderWhen, SimError, Task};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Who chooses the actions of a collected episode. Ordered as a collection
/// plans them (expert episodes before random ones); spelled `expert` and
/// `random` in datasets, caches and flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Meta-World's scripted policy for the task.
    Expert,
    /// Random actions (see [`RandomActions`]).
    #[cfg_attr(
        feature = "clap",
        value(help = "Random actions (uniform or clipped-Gaussian draws)")
    )]
    Random,
}

impl Mode {
    /// The mode's name in files and flags.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Expert => "expert",
            Mode::Random => "random",
        }
    }
}

/// How random-mode actions are drawn, independently per env step and per
/// action dimension.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum RandomActions {
    /// Uniform in [-1, 1] (the default).
    #[default]
    Uniform,
    /// Standard Gaussian clipped to [-1, 1], as the range diagnostic's random
    /// candidates are drawn.
    Gaussian,
}

impl RandomActions {
    fn draw(self, rng: &mut impl Rng) -> Action {
        std::array::from_fn(|_| match self {
            RandomActions::Uniform => rng.random_range(-1.0f32..=1.0),
            RandomActions::Gaussian => {
                let x: f32 = StandardNormal.sample(rng);
                x.clamp(-1.0, 1.0)
            }
        })
    }
}

/// Which episode to run and how.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EpisodeSpec {
    /// The task.
    pub task: Task,
    /// Expert or random actions.
    pub mode: Mode,
    /// The episode number within (task, mode).
    pub episode: u64,
    /// The reset seed (`seed_base + episode`).
    pub seed: u64,
    /// At most this many env actions.
    pub max_steps: usize,
    /// End the episode at the first success.
    pub stop_on_success: bool,
    /// Render a frame of every observation.
    pub render: bool,
    /// How random-mode actions are drawn.
    pub random_actions: RandomActions,
    /// The seed of the random-action streams.
    pub action_seed: u64,
}

/// What one episode produced: `n` actions and `n + 1` observations (and frames).
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    /// The episode that was run.
    pub spec: EpisodeSpec,
    /// Observation `0..=n` (the reset observation first).
    pub obs: Vec<Observation>,
    /// Frame of each observation, when rendering.
    pub frames: Vec<Frame>,
    /// The `n` actions.
    pub actions: Vec<Action>,
    /// The reward after each action.
    pub reward: Vec<f64>,
    /// `info["success"]` after each action.
    pub success: Vec<bool>,
}

impl RecordedEpisode {
    /// Whether the task was solved at some step.
    pub fn succeeded(&self) -> bool {
        self.success.iter().any(|s| *s)
    }

    /// Env actions until the first success, if any.
    pub fn steps_to_success(&self) -> Option<usize> {
        self.success.iter().position(|s| *s).map(|i| i + 1)
    }
}

/// Runs one episode in `env` (already made for `spec.task`).
pub fn run_episode(env: &mut impl Env, spec: &EpisodeSpec) -> Result<RecordedEpisode, SimError> {
    let (first, frame) = env.reset(spec.seed, spec.render)?;
    let mut rec = RecordedEpisode {
        spec: spec.clone(),
        obs: vec![first],
        frames: frame.into_iter().collect(),
        actions: Vec::new(),
        reward: Vec::new(),
        success: Vec::new(),
    };
    let episode = spec.episode.to_string();
    let mut rng = rng_for(
        spec.action_seed,
        &["random-actions", spec.task.name(), &episode],
    );
    let render = if spec.render {
        RenderWhen::Last
    } else {
        RenderWhen::Never
    };
    while rec.actions.len() < spec.max_steps {
        let action = match spec.mode {
            Mode::Expert => env.expert_action()?,
            Mode::Random => spec.random_actions.draw(&mut rng),
        };
        let out = env.step(&[action], render)?;
        rec.actions.push(action);
        rec.obs.push(out.obs[0]);
        rec.frames.extend(out.frames);
        rec.reward.push(out.reward[0]);
        rec.success.push(out.success[0]);
        if (spec.stop_on_success && out.success[0]) || out.truncated {
            break;
        }
    }
    Ok(rec)
}
