//! Action identification (PROTOCOL.md section 4): from a window of a
//! successful expert episode, can the world model tell the recorded action
//! sequence from uniform random ones by where it says they lead?
//!
//! At each window (the range's windows, [`crate::range::windows`]) the
//! recorded blocks and `M` = 15 alternatives uniform in [-1, 1]
//! ([`uniform_alternatives`], seeded per window and candidate) are imagined
//! from the real 4-state history, and every candidate's imagined future is
//! compared with the *real* encoded state `L` blocks ahead by the mean
//! squared distance over the standardised latent (squared Euclidean over
//! the flattened tokens, divided by their number). Two protocols:
//!
//! - **unrolled** (`K = L`): the candidate's endpoint, the imagined state
//!   `L`, against the real state `L`; the window needs `t + L < n` (the
//!   range's strict rule with `K = L`).
//! - **fixed** (`K = 5`): a fixed 5-step rollout whatever `L`, scored like
//!   the range ranks candidates: `J` = the minimum over the 5 imagined
//!   states of the distance to the real state `L` ahead (the goal moves with
//!   `L`, the rollout does not); the window needs `t + 5 < n` and the target
//!   `t + L <= n`.
//!
//! The recorded sequence is identified when it is strictly closer than every
//! alternative: a tie counts as a failure (a model that cannot separate
//! candidates identifies nothing). Chance is `1 / (M + 1)` = 1/16. Rates
//! average within a task, then over tasks with equal weight (like the range).
//!
//! One rollout per window serves every lookahead and both protocols: it is
//! as long as the longest sequence the window needs, and the predictor is
//! causal, so its first `k` imagined states are the rollout of the first `k`
//! blocks (the alternatives of a shorter horizon are prefixes too). The
//! windows of an episode that need the same horizon share one batch.

use std::time::Instant;

use plannable_data::latents::LatentCache;
use plannable_model::{score, Distance};
use serde::Serialize;
use tch::Tensor;

use crate::episodes::{expert_episodes, ExpertEpisode};
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use crate::range::aggregate::task_weighted_mean;
use crate::range::candidates::{uniform_alternatives, WindowKey};
use crate::range::windows::{target_exists, window_starts, DEFAULT_FRACTIONS};
use crate::rollouts::{imagine_windows_by_horizon, recorded_blocks, Window};

/// How a candidate's imagined future is compared with the real one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// `K = L`: the imagined state `L` against the real state `L`.
    Unrolled,
    /// A fixed rollout horizon: the closest of its imagined states to the
    /// real state `L` ahead.
    Fixed,
}

/// Every setting of an identification measurement; the default is the protocol's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyConfig {
    /// The target lookaheads `L`.
    pub lookaheads: Vec<usize>,
    /// How many uniform alternatives `M` the recorded sequence competes with.
    pub alternatives: usize,
    /// The rollout horizon `K` of the fixed protocol.
    pub fixed_horizon: usize,
    /// The episode fractions where windows start.
    pub fractions: Vec<f64>,
    /// The seed of the alternatives.
    pub seed: u64,
}

impl Default for IdentifyConfig {
    fn default() -> IdentifyConfig {
        IdentifyConfig {
            lookaheads: vec![1, 2, 3, 5, 10, 15, 20],
            alternatives: 15,
            fixed_horizon: 5,
            fractions: DEFAULT_FRACTIONS.to_vec(),
            seed: 0,
        }
    }
}

impl IdentifyConfig {
    fn validate(&self) -> Result<(), DiagError> {
        let input = |m: &str| Err(DiagError::Input(m.into()));
        if self.lookaheads.is_empty() || self.lookaheads.contains(&0) {
            return input("--lookahead: give positive lookaheads, e.g. 1,2,3,5,10,15,20");
        }
        if self.alternatives == 0 {
            return input("--alternatives: at least one alternative is needed");
        }
        if self.fixed_horizon == 0 {
            return input("--fixed-horizon: give a positive rollout horizon, e.g. 5");
        }
        Ok(())
    }

    /// The lookaheads in increasing order, once each.
    fn sorted_lookaheads(&self) -> Vec<usize> {
        let mut l = self.lookaheads.clone();
        l.sort_unstable();
        l.dedup();
        l
    }

    /// The rollout horizon of `protocol` at lookahead `l`.
    pub fn horizon(&self, protocol: Protocol, l: usize) -> usize {
        match protocol {
            Protocol::Unrolled => l,
            Protocol::Fixed => self.fixed_horizon,
        }
    }

    /// The chance rate of identification, `1 / (M + 1)`.
    pub fn chance(&self) -> f64 {
        1.0 / (self.alternatives + 1) as f64
    }
}

/// One window at one lookahead under one protocol.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyRecord {
    /// The model's label.
    pub model: String,
    /// The protocol.
    pub protocol: Protocol,
    /// The rollout horizon `K` (`L` when unrolled).
    pub horizon: usize,
    /// The task.
    pub task: String,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// The window's start block `t`.
    pub start: usize,
    /// The episode's length in blocks.
    pub blocks: usize,
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// The recorded sequence's mean squared distance to the real state `L` ahead.
    pub recorded_mse: f64,
    /// The closest alternative's.
    pub best_alternative_mse: f64,
    /// `1 +` the number of alternatives at most as far as the recorded
    /// sequence (ties rank ahead of it).
    pub rank: usize,
    /// Whether the recorded sequence ranks first (`rank == 1`).
    pub identified: bool,
}

/// One point of an identification curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyPoint {
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// The top-1 identification rate (`None` without a valid window).
    pub rate: Option<f64>,
    /// Valid windows.
    pub windows: usize,
    /// Tasks with a valid window.
    pub tasks: usize,
}

/// One task's identification curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskIdentify {
    /// The task.
    pub task: String,
    /// By lookahead.
    pub points: Vec<IdentifyPoint>,
}

/// The identification curve of one model under one protocol.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyCurve {
    /// The model's label.
    pub model: String,
    /// The protocol.
    pub protocol: Protocol,
    /// The rollout horizon `K` (`None` for `K = L`).
    pub horizon: Option<usize>,
    /// Over tasks with equal weight.
    pub points: Vec<IdentifyPoint>,
    /// Per task.
    pub tasks: Vec<TaskIdentify>,
}

impl IdentifyCurve {
    /// `model, unrolled (K=L)` or `model, fixed (K=5)`.
    pub fn label(&self) -> String {
        match self.horizon {
            None => format!("{}, unrolled (K=L)", self.model),
            Some(k) => format!("{}, fixed (K={k})", self.model),
        }
    }
}

/// Everything an identification measurement produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyResult {
    /// The settings.
    pub config: IdentifyConfig,
    /// The models measured.
    pub models: Vec<ModelInfo>,
    /// The encoder of the evaluated cache.
    pub encoder: String,
    /// Whether that encoder is pretrained.
    pub pretrained: bool,
    /// The cache's token reduction.
    pub tokens: String,
    /// The chance rate `1 / (M + 1)`.
    pub chance: f64,
    /// Per model: unrolled, then fixed.
    pub curves: Vec<IdentifyCurve>,
    /// Every window's measurements.
    pub windows: Vec<IdentifyRecord>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Measures action identification for every model on the expert episodes of
/// `cache`, calling `on_progress(done, total)` after each model's episode.
pub fn run_identify<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &IdentifyConfig,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<IdentifyResult, DiagError> {
    cfg.validate()?;
    let started = Instant::now();
    let lookaheads = cfg.sorted_lookaheads();
    let mut curves = Vec::new();
    let mut records = Vec::new();
    for (m, model) in models.iter().enumerate() {
        let episodes = expert_episodes(cache, model.standardiser())?;
        let mut model_records = Vec::new();
        for (e, ep) in episodes.iter().enumerate() {
            model_records.extend(measure_episode(model, ep, cfg, &lookaheads));
            on_progress(m * episodes.len() + e + 1, models.len() * episodes.len());
        }
        if model_records.is_empty() {
            return Err(no_window(cache, &episodes, model.history()));
        }
        for protocol in [Protocol::Unrolled, Protocol::Fixed] {
            curves.push(curve_of(
                &model.info().label,
                protocol,
                cfg,
                &lookaheads,
                &model_records,
            ));
        }
        records.extend(model_records);
    }
    Ok(IdentifyResult {
        config: cfg.clone(),
        models: models.iter().map(|m| m.info().clone()).collect(),
        encoder: cache.manifest.encoder.clone(),
        pretrained: cache.manifest.pretrained,
        tokens: cache.manifest.tokens.clone(),
        chance: cfg.chance(),
        curves,
        windows: records,
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn no_window(cache: &LatentCache, episodes: &[ExpertEpisode], history: usize) -> DiagError {
    let longest = episodes
        .iter()
        .map(ExpertEpisode::blocks)
        .max()
        .unwrap_or(0);
    DiagError::Input(format!(
        "--lookahead: no expert episode of {} has a window for any lookahead (a window needs \
         the {history}-state history and the rollout strictly inside the episode; the longest \
         has {longest} control steps); use shorter lookaheads",
        cache.dir.display()
    ))
}

/// The lookaheads each protocol measures at window `t` of an `n`-block
/// episode, by the range's window rules for the protocol's rollout horizon.
fn lookaheads_at(
    t: usize,
    n: usize,
    history: usize,
    cfg: &IdentifyConfig,
    lookaheads: &[usize],
) -> Vec<(Protocol, usize)> {
    let valid = |k: usize| window_starts(n, &cfg.fractions, history, k, None).contains(&t);
    let fixed = valid(cfg.fixed_horizon);
    let mut out: Vec<(Protocol, usize)> = lookaheads
        .iter()
        .filter(|&&l| valid(l))
        .map(|&l| (Protocol::Unrolled, l))
        .collect();
    out.extend(
        lookaheads
            .iter()
            .filter(|&&l| fixed && target_exists(t, l, n))
            .map(|&l| (Protocol::Fixed, l)),
    );
    out
}

fn measure_episode(
    model: &impl Imaginer,
    ep: &ExpertEpisode,
    cfg: &IdentifyConfig,
    lookaheads: &[usize],
) -> Vec<IdentifyRecord> {
    let n = ep.blocks();
    let history = model.history();
    let m = cfg.alternatives;
    let mut windows = Vec::new();
    let mut measured = Vec::new();
    for start in window_starts(n, &cfg.fractions, history, 0, None) {
        let at = lookaheads_at(start, n, history, cfg, lookaheads);
        if let Some(horizon) = at.iter().map(|&(p, l)| cfg.horizon(p, l)).max() {
            windows.push(Window { start, horizon });
            measured.push(at);
        }
    }
    let imagined = imagine_windows_by_horizon(model, ep, &windows, m + 1, windows.len(), |w| {
        let key = WindowKey {
            task: &ep.task,
            episode_index: ep.episode_index,
            start: w.start,
        };
        let mut blocks = recorded_blocks(ep, w);
        blocks.extend(uniform_alternatives(m, w.horizon, cfg.seed, key));
        blocks
    });
    let mut records = Vec::new();
    for ((w, at), imagined) in windows.iter().zip(measured).zip(imagined) {
        let t = w.start;
        for (protocol, l) in at {
            let steps = match protocol {
                Protocol::Unrolled => imagined.narrow(1, l as i64 - 1, 1),
                Protocol::Fixed => imagined.narrow(1, 0, cfg.fixed_horizon as i64),
            };
            let target = ep.latents.get((t + l) as i64).to_device(imagined.device());
            let d = mean_squared_distances(&steps, &target);
            let rank = 1 + d[1..].iter().filter(|&&a| a <= d[0]).count();
            records.push(IdentifyRecord {
                model: model.info().label.clone(),
                protocol,
                horizon: cfg.horizon(protocol, l),
                task: ep.task.clone(),
                episode_index: ep.episode_index,
                start: t,
                blocks: n,
                lookahead: l,
                recorded_mse: d[0],
                best_alternative_mse: d[1..].iter().copied().fold(f64::INFINITY, f64::min),
                rank,
                identified: rank == 1,
            });
        }
    }
    records
}

/// Per candidate, the smallest over `steps` `[B, k, N, D]` of the mean
/// squared distance to `target` `[N, D]`.
fn mean_squared_distances(steps: &Tensor, target: &Tensor) -> Vec<f64> {
    let width = target.numel() as f64;
    Vec::<f32>::try_from(score(steps, target, Distance::SquaredEuclidean))
        .expect("f32 scores")
        .into_iter()
        .map(|d| f64::from(d) / width)
        .collect()
}

fn point_of(lookahead: usize, records: &[&IdentifyRecord]) -> IdentifyPoint {
    let (_, counts, rate) = task_weighted_mean(
        records
            .iter()
            .map(|r| (r.task.as_str(), f64::from(u8::from(r.identified)))),
    );
    IdentifyPoint {
        lookahead,
        rate,
        windows: records.len(),
        tasks: counts.len(),
    }
}

fn curve_of(
    label: &str,
    protocol: Protocol,
    cfg: &IdentifyConfig,
    lookaheads: &[usize],
    records: &[IdentifyRecord],
) -> IdentifyCurve {
    let of_protocol: Vec<&IdentifyRecord> =
        records.iter().filter(|r| r.protocol == protocol).collect();
    let points_for = |task: Option<&str>| -> Vec<IdentifyPoint> {
        lookaheads
            .iter()
            .map(|&l| {
                let at: Vec<&IdentifyRecord> = of_protocol
                    .iter()
                    .copied()
                    .filter(|r| r.lookahead == l && task.is_none_or(|t| r.task == t))
                    .collect();
                point_of(l, &at)
            })
            .collect()
    };
    let mut tasks: Vec<&str> = records.iter().map(|r| r.task.as_str()).collect();
    tasks.sort_unstable();
    tasks.dedup();
    IdentifyCurve {
        model: label.to_string(),
        protocol,
        horizon: (protocol == Protocol::Fixed).then_some(cfg.fixed_horizon),
        points: points_for(None),
        tasks: tasks
            .into_iter()
            .map(|task| TaskIdentify {
                task: task.to_string(),
                points: points_for(Some(task)),
            })
            .collect(),
    }
}
