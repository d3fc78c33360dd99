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

use plannable_core::InvalidSetting;
use plannable_data::latents::LatentCache;
use plannable_model::{score, Distance};
use plannable_results::diagnostics::curve::{curve_of, tasks_of};
use plannable_results::diagnostics::identify::{
    IdentifyConfig, IdentifyCurve, IdentifyFindings, IdentifyKey, IdentifyPoint, IdentifyRecord,
    IdentifyResult, Protocol,
};
use plannable_results::diagnostics::{increasing, list};
use tch::Tensor;

use crate::episodes::ExpertEpisode;
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use crate::range::candidates::{uniform_alternatives, WindowKey};
use crate::range::windows::{target_exists, window_starts};
use crate::rollouts::{imagine_windows_by_horizon, recorded_blocks, Window};

/// Measures action identification for every model on the expert episodes of
/// `cache`, calling `on_progress(done, total)` after each model's episode.
pub fn run_identify<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &IdentifyConfig,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<IdentifyResult<ModelInfo>, DiagError> {
    cfg.validate()?;
    let started = Instant::now();
    let lookaheads = increasing(&cfg.lookaheads);
    let mut curves = Vec::new();
    let mut records = Vec::new();
    for (m, model) in models.iter().enumerate() {
        let episodes = model.demonstrations(cache)?;
        let mut model_records = Vec::new();
        for (e, ep) in episodes.iter().enumerate() {
            model_records.extend(measure_episode(model, ep, cfg, &lookaheads));
            on_progress(m * episodes.len() + e + 1, models.len() * episodes.len());
        }
        if model_records.is_empty() {
            return Err(no_window(cfg, cache, &episodes, model.history()).into());
        }
        for protocol in [Protocol::Unrolled, Protocol::Fixed] {
            curves.push(curve_of_protocol(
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
        findings: IdentifyFindings {
            chance: cfg.chance(),
            curves,
            windows: records,
        },
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The lookaheads leave no window in any expert episode.
fn no_window(
    cfg: &IdentifyConfig,
    cache: &LatentCache,
    episodes: &[ExpertEpisode],
    history: usize,
) -> InvalidSetting {
    let longest = episodes
        .iter()
        .map(ExpertEpisode::blocks)
        .max()
        .unwrap_or(0);
    InvalidSetting::new(
        "lookaheads",
        format!(
            "{} leaves no window in any expert episode of {} (a window needs the \
             {history}-state history and the rollout strictly inside the episode; the longest \
             has {longest} control steps)",
            list(&cfg.lookaheads),
            cache.dir.display()
        ),
    )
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
        blocks.extend(uniform_alternatives(
            m,
            w.horizon,
            ep.block_dim(),
            cfg.seed,
            key,
        ));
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

/// The curve of `protocol` over one model's `records`, with a task curve
/// for every task measured under either protocol.
fn curve_of_protocol(
    label: &str,
    protocol: Protocol,
    cfg: &IdentifyConfig,
    lookaheads: &[usize],
    records: &[IdentifyRecord],
) -> IdentifyCurve {
    let all: Vec<&IdentifyRecord> = records.iter().collect();
    let tasks = tasks_of(&all).into_iter().map(|t| (t, ())).collect();
    let of_protocol: Vec<&IdentifyRecord> =
        all.into_iter().filter(|r| r.protocol == protocol).collect();
    let key = IdentifyKey {
        model: label.to_string(),
        protocol,
        horizon: (protocol == Protocol::Fixed).then_some(cfg.fixed_horizon),
    };
    curve_of(
        key,
        lookaheads,
        tasks,
        &of_protocol,
        IdentifyPoint::of,
        |_| (),
    )
}
