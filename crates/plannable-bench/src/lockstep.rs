//! `plannable bench lockstep`: CEM decisions/s of the learned critic when
//! `M` episodes score their candidates in one predictor call
//! ([`plannable_plan::lockstep`]) against one episode at a time.
//!
//! Each of the `M` episodes runs on its own thread with its own copy of the
//! predictor (the baseline shape, untrained: weights do not change the time),
//! its own history and target, and plans `decisions` CEM decisions in a
//! row (each decided block and a fixed latent pushed onto its history). The
//! simulator is left out; so is the encoder unless one is named, when
//! every episode encodes an observation history (its own uniform frames)
//! before each decision, as `plan model` does under MPC, through the group
//! like the candidates (the latents are checked, not fed to the history).
//! `M = 1` plans without a group, as `plan model` does without
//! `--lockstep`. Every row also checks that episode 0 decided (and
//! encoded) exactly what it does alone.

use plannable_core::protocol::BLOCK_DIM;
use plannable_encoders::zoo::{self, ZooError};
use plannable_encoders::{TokenSpec, HISTORY_FRAMES};
use plannable_model::{Checkpoint, ConfigError, Distance, PredictorConfig};
use plannable_plan::cem::{Cem, CemConfig, Decision};
use plannable_plan::latent_history::LatentHistory;
use plannable_plan::live_encoder::LiveEncoder;
use plannable_plan::lockstep::{LockstepGroup, Member};
use plannable_plan::model_critic::ModelCritic;
use rand::SeedableRng;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Barrier;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// What to measure.
#[derive(Clone, Debug)]
pub struct LockstepBenchConfig {
    /// The predictor's shape (latent width and tokens per state included).
    pub predictor: PredictorConfig,
    /// The CEM search of every decision.
    pub cem: CemConfig,
    /// The group sizes `M` to time, one row each.
    pub lockstep: Vec<usize>,
    /// Decisions timed per episode (after one warm-up decision).
    pub decisions: usize,
    /// libtorch intra-op threads.
    pub threads: usize,
    /// The encoder each episode encodes with before every decision (zoo
    /// name and weights folder), pooled; none leaves the encoder out.
    pub encoder: Option<(String, Option<PathBuf>)>,
}

/// What stops the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum LockstepBenchError {
    /// The predictor's configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The encoder does not load.
    #[error(transparent)]
    Encoder(#[from] ZooError),
}

impl plannable_core::Classify for LockstepBenchError {
    fn is_input_error(&self) -> bool {
        match self {
            LockstepBenchError::Config(e) => e.is_input_error(),
            LockstepBenchError::Encoder(e) => e.is_input_error(),
        }
    }
}

/// One measured group size.
#[derive(Clone, Debug, Serialize)]
pub struct LockstepRow {
    /// Episodes in lockstep.
    pub lockstep: usize,
    /// Candidate rows per predictor call (`M` x candidates).
    pub rows_per_call: usize,
    /// Decisions timed (all episodes).
    pub decisions: usize,
    /// Wall time of the timed decisions, seconds.
    pub seconds: f64,
    /// Decisions per second, all episodes together.
    pub decisions_per_s: f64,
    /// Predictor calls per decision of one episode (the CEM iterations
    /// when the group always batches).
    pub calls_per_decision: f64,
    /// Whether episode 0 decided (and encoded) bit for bit what it does
    /// alone.
    pub same_decisions: bool,
    /// Encoder calls per decision of one episode (1 when the group always
    /// batches; 0 without an encoder).
    pub encoder_calls_per_decision: f64,
}

/// The pooled, unstandardised live encoder `choice` names.
fn live_encoder((name, weights): &(String, Option<PathBuf>)) -> Result<LiveEncoder, ZooError> {
    let loaded = zoo::load(name, weights.as_deref(), Device::Cpu)?;
    Ok(LiveEncoder::unstandardised(
        loaded.encoder,
        TokenSpec::Pooled,
        Device::Cpu,
        1,
    ))
}

/// Episode `e`'s starting history and target (deterministic values).
fn episode(cfg: &PredictorConfig, e: usize) -> (LatentHistory, Tensor) {
    let (tokens, dim) = (cfg.tokens_per_state as i64, cfg.latent_dim as i64);
    let latent = |seed: usize| {
        let v: Vec<f32> = (0..(tokens * dim) as usize)
            .map(|i| ((i * 7 + seed * 131 + 1) as f32 * 0.618).sin())
            .collect();
        Tensor::from_slice(&v).view([tokens, dim])
    };
    let mut history = LatentHistory::new(&latent(10 * e), cfg.history);
    history.push(&[0.1; BLOCK_DIM], &latent(10 * e + 1));
    (history, latent(1000 + e))
}

/// One episode's decisions and encodings.
type Planned = (Vec<Decision>, Vec<Tensor>);

/// Episode `e`'s `1 + decisions` decisions (the first one a warm-up), each
/// after an encoding with `encoder` if there is one, and the instant its
/// warm-up ended.
fn plan_episode(
    (ckpt, encoder): (&Checkpoint, Option<&LiveEncoder>),
    cfg: &LockstepBenchConfig,
    e: usize,
    member: Option<&Member>,
    warm: &Barrier,
) -> (Planned, Instant) {
    let p = &cfg.predictor;
    let (mut history, target) = episode(p, e);
    let next = Tensor::full(
        [p.tokens_per_state as i64, p.latent_dim as i64],
        0.25,
        (Kind::Float, Device::Cpu),
    );
    let mut cem = Cem::new(cfg.cem.clone());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e as u64);
    let observation = Tensor::full(
        [1, HISTORY_FRAMES as i64, 256, 256, 3],
        (e * 37 % 251) as i64,
        (Kind::Uint8, Device::Cpu),
    );
    let mut decisions = Vec::with_capacity(cfg.decisions + 1);
    let mut encodings = Vec::new();
    let mut start = Instant::now();
    for i in 0..=cfg.decisions {
        if let Some(encoder) = encoder {
            encodings.push(
                match member {
                    Some(member) => member.encode(encoder, &observation),
                    None => encoder.encode(&observation),
                }
                .expect("the encoder runs"),
            );
        }
        let mut critic = ModelCritic::new(&ckpt.predictor, &history, &target, Distance::Cosine)
            .in_lockstep(member);
        let decision = cem
            .decide(&mut critic, &mut rng)
            .expect("the predictor runs");
        history.push(&decision.block, &next);
        decisions.push(decision);
        if i == 0 {
            warm.wait();
            start = Instant::now();
        }
    }
    ((decisions, encodings), start)
}

/// Whether two runs of an episode decided and encoded bit for bit alike.
fn same((decisions, encodings): &Planned, (other, other_encodings): &Planned) -> bool {
    decisions == other
        && encodings.len() == other_encodings.len()
        && encodings
            .iter()
            .zip(other_encodings)
            .all(|(a, b)| a.equal(b))
}

/// Times every group size of `cfg`.
pub fn bench_lockstep(cfg: &LockstepBenchConfig) -> Result<Vec<LockstepRow>, LockstepBenchError> {
    tch::set_num_threads(cfg.threads as i32);
    let encoder = || cfg.encoder.as_ref().map(live_encoder).transpose();
    // Loaded here first, so that an encoder that does not load is an error
    // before any episode thread starts.
    let reference = {
        let ckpt = Checkpoint::random_init(cfg.predictor.clone(), 0, Device::Cpu)?;
        let encoder = encoder()?;
        plan_episode((&ckpt, encoder.as_ref()), cfg, 0, None, &Barrier::new(1)).0
    };
    let mut rows = Vec::new();
    for &m in &cfg.lockstep {
        // Each episode's own copies (the zoo's encoders are made on the
        // thread that uses them: they cannot move between threads).
        let copies: Vec<Checkpoint> = (0..m)
            .map(|_| Checkpoint::random_init(cfg.predictor.clone(), 0, Device::Cpu))
            .collect::<Result<_, _>>()?;
        let group = LockstepGroup::new();
        let members: Vec<Option<Member>> = (0..m).map(|_| (m > 1).then(|| group.join())).collect();
        let warm = Barrier::new(m);
        let results: Vec<(Planned, Instant)> = std::thread::scope(|scope| {
            let handles: Vec<_> = copies
                .into_iter()
                .zip(members)
                .enumerate()
                .map(|(e, (ckpt, member))| {
                    let (warm, encoder) = (&warm, &encoder);
                    scope.spawn(move || {
                        tch::set_num_threads(cfg.threads as i32);
                        let encoder = encoder().expect("the encoder loaded before");
                        let model = (&ckpt, encoder.as_ref());
                        let out = plan_episode(model, cfg, e, member.as_ref(), warm);
                        drop(member);
                        out
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("an episode thread"))
                .collect()
        });
        let end = Instant::now();
        let start = results.iter().map(|r| r.1).min().expect("one episode");
        let seconds = (end - start).as_secs_f64();
        let decisions = m * cfg.decisions;
        let stats = group.stats();
        rows.push(LockstepRow {
            lockstep: m,
            rows_per_call: m * cfg.cem.candidates,
            decisions,
            seconds,
            decisions_per_s: decisions as f64 / seconds,
            calls_per_decision: if m > 1 {
                stats.calls as f64 / (cfg.decisions + 1) as f64
            } else {
                cfg.cem.iterations as f64
            },
            same_decisions: same(&results[0].0, &reference),
            encoder_calls_per_decision: match (&cfg.encoder, m > 1) {
                (None, _) => 0.0,
                (Some(_), true) => stats.encoder_calls as f64 / (cfg.decisions + 1) as f64,
                (Some(_), false) => 1.0,
            },
        });
    }
    Ok(rows)
}
