//! `plannable bench lockstep`: CEM decisions/s of the learned critic when
//! `M` episodes score their candidates in one predictor call
//! ([`plannable_plan::lockstep`]) against one episode at a time.
//!
//! Each of the `M` episodes runs on its own thread with its own copy of the
//! predictor (the baseline shape, untrained: weights do not change the time),
//! its own history and target, and plans `decisions` CEM decisions in a
//! row (each decided block and a fixed latent pushed onto its history); the
//! simulator and the encoder are left out, so the figures are the
//! predictor's share of `plan model`. `M = 1` plans without a group, as
//! `plan model` does without `--lockstep`. Every row also checks that
//! episode 0 decided exactly what it decides alone.

use plannable_core::protocol::BLOCK_DIM;
use plannable_model::{Checkpoint, ConfigError, Distance, PredictorConfig};
use plannable_plan::cem::{Cem, CemConfig, Decision};
use plannable_plan::latent_history::LatentHistory;
use plannable_plan::lockstep::{LockstepGroup, Member};
use plannable_plan::model_critic::ModelCritic;
use rand::SeedableRng;
use serde::Serialize;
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
    /// Whether episode 0 decided bit for bit what it decides alone.
    pub same_decisions: bool,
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

/// Episode `e`'s `1 + decisions` decisions (the first one a warm-up) and
/// the instant its warm-up ended.
fn plan_episode(
    ckpt: &Checkpoint,
    cfg: &LockstepBenchConfig,
    e: usize,
    member: Option<&Member>,
    warm: &Barrier,
) -> (Vec<Decision>, Instant) {
    let p = &cfg.predictor;
    let (mut history, target) = episode(p, e);
    let next = Tensor::full(
        [p.tokens_per_state as i64, p.latent_dim as i64],
        0.25,
        (Kind::Float, Device::Cpu),
    );
    let mut cem = Cem::new(cfg.cem.clone());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e as u64);
    let mut decisions = Vec::with_capacity(cfg.decisions + 1);
    let mut start = Instant::now();
    for i in 0..=cfg.decisions {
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
    (decisions, start)
}

/// Times every group size of `cfg`.
pub fn bench_lockstep(cfg: &LockstepBenchConfig) -> Result<Vec<LockstepRow>, ConfigError> {
    tch::set_num_threads(cfg.threads as i32);
    let reference = {
        let ckpt = Checkpoint::random_init(cfg.predictor.clone(), 0, Device::Cpu)?;
        plan_episode(&ckpt, cfg, 0, None, &Barrier::new(1)).0
    };
    let mut rows = Vec::new();
    for &m in &cfg.lockstep {
        let copies: Vec<Checkpoint> = (0..m)
            .map(|_| Checkpoint::random_init(cfg.predictor.clone(), 0, Device::Cpu))
            .collect::<Result<_, _>>()?;
        let group = LockstepGroup::new();
        let members: Vec<Option<Member>> = (0..m).map(|_| (m > 1).then(|| group.join())).collect();
        let warm = Barrier::new(m);
        let results: Vec<(Vec<Decision>, Instant)> = std::thread::scope(|scope| {
            let handles: Vec<_> = copies
                .into_iter()
                .zip(members)
                .enumerate()
                .map(|(e, (ckpt, member))| {
                    let warm = &warm;
                    scope.spawn(move || {
                        tch::set_num_threads(cfg.threads as i32);
                        let out = plan_episode(&ckpt, cfg, e, member.as_ref(), warm);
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
            same_decisions: results[0].0 == reference,
        });
    }
    Ok(rows)
}
