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
        /// Proposals per observation.
        num_proposals: usize,
        /// Scale of the proposals' noise.
        temperature: f32,
        /// The policy sees a new observation every this many control steps
        /// (1: every step; left out of results files when 1).
        #[serde(default = "one", skip_serializing_if = "is_one")]
        observe_every: usize,
        /// The policy.
        policy: PolicyIdentity,
    },
    /// The policy alone.
    Policy {
        /// Which baseline.
        baseline: PolicyBaseline,
        /// Scale of the proposals' noise.
        temperature: f32,
        /// The policy sees a new observation every this many control steps
        /// and executes its chunk in between (1: every step).
        #[serde(default = "one", skip_serializing_if = "is_one")]
        observe_every: usize,
        /// The policy.
        policy: PolicyIdentity,
    },
}

/// ", observing every N control steps" unless N is 1.
fn blind(every: usize) -> String {
    if every == 1 {
        String::new()
    } else {
        format!(", observing every {every} control steps")
    }
}

fn one() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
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
            ControllerSpec::Select {
                num_proposals,
                observe_every,
                ..
            } => format!(
                "{num_proposals} proposals x {SELECT_BLOCKS} blocks{}",
                blind(*observe_every)
            ),
            ControllerSpec::Policy {
                baseline,
                observe_every,
                ..
            } => match baseline {
                PolicyBaseline::Chunk => {
                    format!("policy alone, one chunk{}", blind(*observe_every))
                }
                PolicyBaseline::PerStep => "policy alone, one draw per env step".to_string(),
            },
        }
    }

    /// Checks the settings against the policy; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let (temperature, every, policy, blocks) = match self {
            ControllerSpec::Cem => return Ok(()),
            ControllerSpec::Select {
                num_proposals,
                temperature,
                observe_every,
                policy,
            } => {
                if *num_proposals == 0 {
                    return Err(InvalidSetting::new(
                        "num_proposals",
                        "0: selection needs at least one proposal",
                    ));
                }
                let blocks = (*observe_every).max(SELECT_BLOCKS);
                (*temperature, *observe_every, policy, blocks)
            }
            ControllerSpec::Policy {
                baseline,
                temperature,
                observe_every,
                policy,
            } => {
                if *baseline == PolicyBaseline::PerStep && *observe_every > 1 {
                    return Err(InvalidSetting::new(
                        "observe_every",
                        format!(
                            "{observe_every} applies to the chunk baseline: the per-step baseline draws anew at every observation"
                        ),
                    ));
                }
                (*temperature, *observe_every, policy, *observe_every)
            }
        };
        if every == 0 {
            return Err(InvalidSetting::new(
                "observe_every",
                "0: observations come every N >= 1 control steps",
            ));
        }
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
        let needed = blocks * ENV_STEPS_PER_BLOCK;
        if let Some(horizon) = policy.horizon.filter(|&h| h < needed) {
            return Err(InvalidSetting::new(
                "policy",
                format!(
                    "{} proposes chunks of {horizon} env actions; this controller needs {needed} from each",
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

/// How a planner searches: CEM, or from a policy's proposals.
pub enum Search {
    /// CEM over the critic.
    Cem(Cem),
    /// Selection among proposals, or the policy alone.
    Proposals(Box<ProposalSearch>),
}

/// What is done with the proposals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProposalMode {
    /// The critic picks the best of `count`.
    Select {
        /// Proposals per observation.
        count: usize,
    },
    /// The policy alone.
    Policy(PolicyBaseline),
}

/// A search from proposals, which holds them between observations: the
/// policy sees a new observation every `every` control steps; in between,
/// selection re-scores the held proposals' next blocks from the planner's
/// current (possibly imagined) state, and the policy alone executes its
/// chunk's next block.
pub struct ProposalSearch {
    proposer: Proposer,
    mode: ProposalMode,
    every: usize,
    step: usize,
    held: Vec<Chunk>,
}

impl ProposalSearch {
    /// A search with `proposer`, observing every `every` control steps.
    pub fn new(proposer: Proposer, mode: ProposalMode, every: usize) -> ProposalSearch {
        ProposalSearch {
            proposer,
            mode,
            every: every.max(1),
            step: 0,
            held: Vec::new(),
        }
    }

    /// One decision; the held proposals are renewed at observation steps.
    fn decide<C: Critic>(
        &mut self,
        critic: &mut C,
        obs: &Observation,
    ) -> Result<Decision, SearchError<C::Error>> {
        let offset = self.step % self.every;
        self.step += 1;
        // Env actions each proposal must hold: the blocks up to the next
        // observation, and (for selection) the imagined ones past the last.
        let blocks_needed = self.every.max(SELECT_BLOCKS);
        let (count, actions) = match self.mode {
            ProposalMode::Select { count } => (count, blocks_needed * ENV_STEPS_PER_BLOCK),
            ProposalMode::Policy(PolicyBaseline::Chunk) => (1, self.every * ENV_STEPS_PER_BLOCK),
            ProposalMode::Policy(PolicyBaseline::PerStep) => (ENV_STEPS_PER_BLOCK, 1),
        };
        if offset == 0 {
            self.held = self
                .proposer
                .propose(obs, count, actions)
                .map_err(SearchError::Policy)?;
        }
        let start = offset * BLOCK_DIM;
        match self.mode {
            ProposalMode::Select { .. } => {
                let available = self.held[0].len() / BLOCK_DIM - offset;
                let horizon = SELECT_BLOCKS.min(available);
                let len = horizon * BLOCK_DIM;
                let candidates: Vec<f32> = self
                    .held
                    .iter()
                    .flat_map(|c| &c[start..start + len])
                    .copied()
                    .collect();
                let scores = critic
                    .score(&candidates, horizon)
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
            ProposalMode::Policy(baseline) => {
                let block: Vec<f32> = match baseline {
                    PolicyBaseline::Chunk => self.held[0][start..start + BLOCK_DIM].to_vec(),
                    PolicyBaseline::PerStep => self
                        .held
                        .iter()
                        .flat_map(|c| &c[..ACTION_DIM])
                        .copied()
                        .collect(),
                };
                // Scored for the trace only: the critic chooses nothing.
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
        let (mode, temperature, every) = match controller {
            ControllerSpec::Cem => return Ok(Search::Cem(Cem::new(cem.clone()))),
            ControllerSpec::Select {
                num_proposals,
                temperature,
                observe_every,
                ..
            } => (
                ProposalMode::Select {
                    count: *num_proposals,
                },
                *temperature,
                *observe_every,
            ),
            ControllerSpec::Policy {
                baseline,
                temperature,
                observe_every,
                ..
            } => (
                ProposalMode::Policy(*baseline),
                *temperature,
                *observe_every,
            ),
        };
        let spec = policy.expect("a policy comes with every proposal controller");
        let proposer = Proposer::open(spec, temperature, loop_cfg, ep)?;
        let search = ProposalSearch::new(proposer, mode, every);
        Ok(Search::Proposals(Box::new(search)))
    }

    fn proposer_mut(&mut self) -> Option<&mut Proposer> {
        match self {
            Search::Cem(_) => None,
            Search::Proposals(p) => Some(&mut p.proposer),
        }
    }

    /// The frames the next block must render for the policy: the last one,
    /// where the policy looks at images.
    pub fn frames_wanted(&self) -> RenderWhen {
        match self {
            Search::Proposals(p) if p.proposer.source.needs_image() => RenderWhen::Last,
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
            Search::Proposals(p) => p.decide(critic, obs),
        }
    }

    /// Time spent so far outside the critic: CEM's bookkeeping, or the policy's inference.
    pub fn timing(&self) -> (String, Duration) {
        match self {
            Search::Cem(cem) => ("cem".into(), cem.bookkeeping()),
            Search::Proposals(p) => ("policy".into(), p.proposer.inference),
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

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_policy::NoiseOrigin;
    use rand::SeedableRng;
    use std::convert::Infallible;

    /// Scripted proposals (not a policy): call `c` proposes chunks whose
    /// every value is `c + i / 10` for proposal `i`, so the test can tell
    /// which call and which proposal a block came from.
    struct Counting(usize);

    impl ProposalSource for Counting {
        fn needs_image(&self) -> bool {
            false
        }
        fn noise_shape(&self) -> Option<(usize, usize)> {
            None
        }
        fn propose(
            &mut self,
            _obs: &PolicyObservation<'_>,
            count: usize,
            _noise: Option<&[Vec<f32>]>,
        ) -> Result<Vec<Chunk>, ProposalError> {
            self.0 += 1;
            Ok((0..count)
                .map(|i| vec![self.0 as f32 + i as f32 / 10.0; 50 * ACTION_DIM])
                .collect())
        }
        fn identity(&self) -> PolicyIdentity {
            PolicyIdentity {
                source: "counting".into(),
                kind: "test".into(),
                weights_sha256: None,
                metadata: None,
                noise: NoiseOrigin::Server,
                horizon: Some(50),
            }
        }
    }

    /// Prefers the proposal whose values are closest to 1.2 and records
    /// each call's horizon.
    struct Near(Vec<usize>);

    impl Critic for Near {
        type Error = Infallible;
        fn score(&mut self, c: &[f32], horizon: usize) -> Result<Vec<f64>, Infallible> {
            self.0.push(horizon);
            Ok(c.chunks(horizon * BLOCK_DIM)
                .map(|x| f64::from((x[0] - 1.2).abs()))
                .collect())
        }
    }

    fn search(mode: ProposalMode, every: usize) -> ProposalSearch {
        let proposer = Proposer::new(
            Box::new(Counting(0)),
            1.0,
            ChaCha8Rng::seed_from_u64(0),
            Task::parse("reach").unwrap(),
        );
        ProposalSearch::new(proposer, mode, every)
    }

    #[test]
    fn blind_steps_hold_the_proposals_until_the_next_observation() {
        let obs = Observation([0.0; 39]);
        let mut chunk = search(ProposalMode::Policy(PolicyBaseline::Chunk), 3);
        let mut critic = Near(Vec::new());
        let firsts: Vec<f32> = (0..6)
            .map(|_| chunk.decide(&mut critic, &obs).unwrap().block[0])
            .collect();
        assert_eq!(
            firsts,
            [1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
            "a new chunk every 3 steps"
        );
        let mut select = search(ProposalMode::Select { count: 4 }, 25);
        let mut critic = Near(Vec::new());
        let decisions: Vec<Decision> = (0..25)
            .map(|_| select.decide(&mut critic, &obs).unwrap())
            .collect();
        assert!(
            decisions.iter().all(|d| d.proposal == Some(2)),
            "1.2 is proposal 2"
        );
        assert_eq!(select.proposer.source.identity().source, "counting");
        // The held chunks' last blocks are scored on what remains of them.
        assert_eq!(critic.0[..21], [SELECT_BLOCKS; 21]);
        assert_eq!(critic.0[21..], [4, 3, 2, 1]);
    }

    #[test]
    fn the_best_candidate_is_the_lowest_score_and_nan_never_wins() {
        assert_eq!(best_candidate(&[3.0, 1.0, 2.0, 1.0]), 1);
        assert_eq!(best_candidate(&[f64::NAN, 5.0]), 1);
        assert_eq!(best_candidate(&[4.0]), 0);
    }

    #[test]
    fn render_requests_combine_to_the_more_demanding() {
        use RenderWhen::*;
        assert_eq!(Never.max(Last), Last);
        assert_eq!(Every.max(Last), Every);
        assert_eq!(Never.max(Never), Never);
    }
}
