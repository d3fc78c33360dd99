//! What a planner searches with at each control step: CEM (PROTOCOL.md
//! section 5), or a policy's proposals (section 6).
//!
//! - **Selection** ([`ControllerSpec::Select`]): the policy samples `N`
//!   action chunks with independent noise; each contributes its first
//!   [`SELECT_BLOCKS`] blocks (ten env actions); the planner's critic (the
//!   learned world model, its untrained control or the simulator) scores
//!   them like CEM candidates, and the first block of the best one is
//!   executed.
//! - **The policy alone** ([`ControllerSpec::Policy`]), at the same control
//!   rate: one chunk's first two actions ([`PolicyBaseline::Chunk`]), or the
//!   first action of each of two independent draws
//!   ([`PolicyBaseline::PerStep`]: the policy queried once per env step from
//!   the control step's observation). The executed block is still scored, for
//!   the trace, but the critic chooses nothing.
//!
//! Noise: where the source takes it from the caller, it is drawn from the
//! episode's own seeded stream and scaled by the temperature, so a run
//! repeats exactly.

use crate::cem::{Cem, CemConfig, Critic, Decision};
use crate::closed_loop::{LoopConfig, PlanEpisode};
use plannable_core::protocol::{ACTION_DIM, BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use plannable_core::seeding::rng_for;
use plannable_core::InvalidSetting;
use plannable_policy::{
    Chunk, Image, PolicyIdentity, PolicyObservation, PolicySpec, ProposalError, ProposalSource,
};
use plannable_sim::{Frame, Observation, RenderWhen, StepOutcome, Task};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Blocks of each proposal the critic imagines (its first ten env actions).
pub const SELECT_BLOCKS: usize = 5;

/// The policy-alone baselines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum PolicyBaseline {
    /// The first two actions of one chunk.
    Chunk,
    /// The first action of each of two independent draws.
    PerStep,
}

/// The controller of a condition, as its results file records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ControllerSpec {
    /// CEM over the critic (the condition's `cem` settings).
    Cem,
    /// The critic selects among a policy's proposals.
    Select {
        /// Proposals per control step.
        num_proposals: usize,
        /// Scale of the proposals' noise.
        temperature: f32,
        /// The policy.
        policy: PolicyIdentity,
    },
    /// The policy alone.
    Policy {
        /// Which baseline.
        baseline: PolicyBaseline,
        /// Scale of the proposals' noise.
        temperature: f32,
        /// The policy.
        policy: PolicyIdentity,
    },
}

impl ControllerSpec {
    /// Whether this is CEM (left out of results files, which predate the others).
    pub fn is_cem(&self) -> bool {
        matches!(self, ControllerSpec::Cem)
    }

    /// The budget as results tables show it.
    pub fn budget(&self, cem: &CemConfig) -> String {
        match self {
            ControllerSpec::Cem => cem.budget(),
            ControllerSpec::Select { num_proposals, .. } => {
                format!("{num_proposals} proposals x {SELECT_BLOCKS} blocks")
            }
            ControllerSpec::Policy { baseline, .. } => match baseline {
                PolicyBaseline::Chunk => "policy alone, one chunk".to_string(),
                PolicyBaseline::PerStep => "policy alone, one draw per env step".to_string(),
            },
        }
    }

    /// Checks the settings against the policy; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let (temperature, policy) = match self {
            ControllerSpec::Cem => return Ok(()),
            ControllerSpec::Select {
                num_proposals,
                temperature,
                policy,
            } => {
                if *num_proposals == 0 {
                    return Err(InvalidSetting::new(
                        "num_proposals",
                        "0: selection needs at least one proposal",
                    ));
                }
                (*temperature, policy)
            }
            ControllerSpec::Policy {
                temperature,
                policy,
                ..
            } => (*temperature, policy),
        };
        if temperature.is_nan() || temperature <= 0.0 {
            return Err(InvalidSetting::new(
                "temperature",
                format!("{temperature} must be positive"),
            ));
        }
        if policy.noise == plannable_policy::NoiseOrigin::Server && temperature != 1.0 {
            return Err(InvalidSetting::new(
                "temperature",
                format!(
                    "{temperature} cannot be applied: {} takes no noise input, so its proposals come at its own temperature (use 1)",
                    policy.source
                ),
            ));
        }
        let needed = SELECT_BLOCKS * ENV_STEPS_PER_BLOCK;
        if let Some(horizon) = policy.horizon.filter(|&h| h < needed) {
            return Err(InvalidSetting::new(
                "policy",
                format!(
                    "{} proposes chunks of {horizon} env actions; selection imagines the first {needed}",
                    policy.source
                ),
            ));
        }
        Ok(())
    }
}

/// A proposal source at work in one episode: its noise stream, the frame it
/// looks at and the time it took.
pub struct Proposer {
    source: Box<dyn ProposalSource>,
    name: String,
    temperature: f32,
    rng: ChaCha8Rng,
    task: Task,
    frame: Option<Frame>,
    inference: Duration,
}

impl Proposer {
    /// Opens `policy` for episode `ep`, its noise stream seeded by the plan seed.
    pub fn open(
        policy: &PolicySpec,
        temperature: f32,
        loop_cfg: &LoopConfig,
        ep: &PlanEpisode,
    ) -> Result<Proposer, ProposalError> {
        let rng = rng_for(
            loop_cfg.plan_seed,
            &["proposals", ep.task.name(), &ep.episode.to_string()],
        );
        Ok(Proposer::new(policy.reopen()?, temperature, rng, ep.task))
    }

    /// A proposer around an opened `source`, drawing noise from `rng`.
    pub fn new(
        source: Box<dyn ProposalSource>,
        temperature: f32,
        rng: ChaCha8Rng,
        task: Task,
    ) -> Proposer {
        Proposer {
            name: source.identity().source,
            source,
            temperature,
            rng,
            task,
            frame: None,
            inference: Duration::ZERO,
        }
    }

    /// `count` proposals for the current observation, each at least
    /// `actions` env actions long.
    fn propose(
        &mut self,
        obs: &Observation,
        count: usize,
        actions: usize,
    ) -> Result<Vec<Chunk>, ProposalError> {
        let noise = self.source.noise_shape().map(|(h, d)| {
            (0..count)
                .map(|_| {
                    (0..h * d)
                        .map(|_| {
                            let z: f32 = StandardNormal.sample(&mut self.rng);
                            z * self.temperature
                        })
                        .collect()
                })
                .collect::<Vec<Vec<f32>>>()
        });
        let image = if self.source.needs_image() {
            let frame = self.frame.as_ref().ok_or_else(|| ProposalError::BadChunk {
                source_name: self.name.clone(),
                reason: "nothing: no frame was rendered for it (a bug in the render schedule)"
                    .into(),
            })?;
            Some(Image {
                width: frame.width,
                height: frame.height,
                rgb: &frame.rgb,
            })
        } else {
            None
        };
        let state = obs.state7().map(|v| v as f32);
        let view = PolicyObservation {
            image,
            state,
            task: self.task.name(),
        };
        let start = Instant::now();
        let chunks = self.source.propose(&view, count, noise.as_deref())?;
        self.inference += start.elapsed();
        if chunks.len() != count {
            return Err(ProposalError::BadChunk {
                source_name: self.name.clone(),
                reason: format!("{} chunks where {count} were asked for", chunks.len()),
            });
        }
        let need = actions * ACTION_DIM;
        if let Some(short) = chunks
            .iter()
            .find(|c| c.len() < need || c.len() % ACTION_DIM != 0)
        {
            return Err(ProposalError::BadChunk {
                source_name: self.name.clone(),
                reason: format!(
                    "a chunk of {} values where at least {actions} env actions of {ACTION_DIM} were expected",
                    short.len()
                ),
            });
        }
        Ok(chunks)
    }
}

/// How a planner searches: CEM, selection among proposals, or the policy alone.
pub enum Search {
    /// CEM over the critic.
    Cem(Cem),
    /// The critic picks the best of `count` proposals.
    Select {
        /// The proposals' source.
        proposer: Proposer,
        /// Proposals per control step.
        count: usize,
    },
    /// The policy alone.
    Policy {
        /// The proposals' source.
        proposer: Proposer,
        /// Which baseline.
        baseline: PolicyBaseline,
    },
}

/// What can stop a decision: the critic or the policy.
#[derive(Debug)]
pub enum SearchError<E> {
    /// The critic failed.
    Critic(E),
    /// The policy failed.
    Policy(ProposalError),
}

impl<E> SearchError<E> {
    /// The planner's own error for this failure.
    pub fn into_error<T: From<E> + From<ProposalError>>(self) -> T {
        match self {
            SearchError::Critic(e) => e.into(),
            SearchError::Policy(e) => e.into(),
        }
    }
}

impl Search {
    /// The search of `controller` for episode `ep` (opening its policy).
    pub fn open(
        controller: &ControllerSpec,
        cem: &CemConfig,
        policy: Option<&PolicySpec>,
        loop_cfg: &LoopConfig,
        ep: &PlanEpisode,
    ) -> Result<Search, ProposalError> {
        let proposer = |temperature: f32| {
            let spec = policy.expect("a policy comes with every proposal controller");
            Proposer::open(spec, temperature, loop_cfg, ep)
        };
        Ok(match controller {
            ControllerSpec::Cem => Search::Cem(Cem::new(cem.clone())),
            ControllerSpec::Select {
                num_proposals,
                temperature,
                ..
            } => Search::Select {
                proposer: proposer(*temperature)?,
                count: *num_proposals,
            },
            ControllerSpec::Policy {
                baseline,
                temperature,
                ..
            } => Search::Policy {
                proposer: proposer(*temperature)?,
                baseline: *baseline,
            },
        })
    }

    fn proposer_mut(&mut self) -> Option<&mut Proposer> {
        match self {
            Search::Cem(_) => None,
            Search::Select { proposer, .. } | Search::Policy { proposer, .. } => Some(proposer),
        }
    }

    /// The frames the next block must render for the policy: the last one,
    /// where the policy looks at images.
    pub fn frames_wanted(&self) -> RenderWhen {
        match self {
            Search::Select { proposer, .. } | Search::Policy { proposer, .. }
                if proposer.source.needs_image() =>
            {
                RenderWhen::Last
            }
            _ => RenderWhen::Never,
        }
    }

    /// Shows the policy the episode's first frame.
    pub fn start(&mut self, frame: Option<&Frame>) {
        if let Some(p) = self.proposer_mut() {
            p.frame = frame.cloned();
        }
    }

    /// Shows the policy the last frame an executed block rendered.
    pub fn observe(&mut self, step: &StepOutcome) {
        if let Some(p) = self.proposer_mut() {
            if let Some(frame) = step.frames.last() {
                p.frame = Some(frame.clone());
            }
        }
    }

    /// One decision from the current observation, with `critic` scoring
    /// candidates.
    pub fn decide<C: Critic>(
        &mut self,
        critic: &mut C,
        rng: &mut ChaCha8Rng,
        obs: &Observation,
    ) -> Result<Decision, SearchError<C::Error>> {
        match self {
            Search::Cem(cem) => cem.decide(critic, rng).map_err(SearchError::Critic),
            Search::Select { proposer, count } => {
                let actions = SELECT_BLOCKS * ENV_STEPS_PER_BLOCK;
                let chunks = proposer
                    .propose(obs, *count, actions)
                    .map_err(SearchError::Policy)?;
                let len = actions * ACTION_DIM;
                let candidates: Vec<f32> = chunks.iter().flat_map(|c| &c[..len]).copied().collect();
                let scores = critic
                    .score(&candidates, SELECT_BLOCKS)
                    .map_err(SearchError::Critic)?;
                let best = best_candidate(&scores);
                let mean = candidates[best * len..(best + 1) * len].to_vec();
                Ok(Decision {
                    block: mean[..BLOCK_DIM].try_into().expect("one block"),
                    mean,
                    best_score: scores[best],
                    proposal: Some(best),
                })
            }
            Search::Policy { proposer, baseline } => {
                let block: Vec<f32> = match baseline {
                    PolicyBaseline::Chunk => {
                        let chunks = proposer
                            .propose(obs, 1, ENV_STEPS_PER_BLOCK)
                            .map_err(SearchError::Policy)?;
                        chunks[0][..BLOCK_DIM].to_vec()
                    }
                    PolicyBaseline::PerStep => {
                        let chunks = proposer
                            .propose(obs, ENV_STEPS_PER_BLOCK, 1)
                            .map_err(SearchError::Policy)?;
                        chunks
                            .iter()
                            .flat_map(|c| &c[..ACTION_DIM])
                            .copied()
                            .collect()
                    }
                };
                let score = critic.score(&block, 1).map_err(SearchError::Critic)?[0];
                Ok(Decision {
                    block: block[..].try_into().expect("one block"),
                    mean: block,
                    best_score: score,
                    proposal: None,
                })
            }
        }
    }

    /// Time spent so far outside the critic: CEM's bookkeeping, or the policy's inference.
    pub fn timing(&self) -> (String, Duration) {
        match self {
            Search::Cem(cem) => ("cem".into(), cem.bookkeeping()),
            Search::Select { proposer, .. } | Search::Policy { proposer, .. } => {
                ("policy".into(), proposer.inference)
            }
        }
    }
}

/// The index of the lowest score (the first of equals; NaN never wins
/// over a number).
pub fn best_candidate(scores: &[f64]) -> usize {
    (0..scores.len())
        .min_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)))
        .expect("at least one candidate")
}

/// The more demanding of two render requests.
pub fn render_union(a: RenderWhen, b: RenderWhen) -> RenderWhen {
    let rank = |r: RenderWhen| match r {
        RenderWhen::Never => 0,
        RenderWhen::Last => 1,
        RenderWhen::Every => 2,
    };
    if rank(a) >= rank(b) {
        a
    } else {
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_candidate_is_the_lowest_score_and_nan_never_wins() {
        assert_eq!(best_candidate(&[3.0, 1.0, 2.0, 1.0]), 1);
        assert_eq!(best_candidate(&[f64::NAN, 5.0]), 1);
        assert_eq!(best_candidate(&[4.0]), 0);
    }

    #[test]
    fn render_requests_combine_to_the_more_demanding() {
        use RenderWhen::*;
        assert_eq!(render_union(Never, Last), Last);
        assert_eq!(render_union(Every, Last), Every);
        assert_eq!(render_union(Never, Never), Never);
    }
}
