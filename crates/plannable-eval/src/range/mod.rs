//! The plannable range (PROTOCOL.md section 4): at windows of successful
//! expert episodes, does the world model's imagination score the expert's
//! next blocks above alternatives, as the target moves further ahead?
//!
//! For every model, rollout horizon `K` and window ([`windows`]), the
//! expert's next `K` blocks and `M` alternatives ([`candidates`]) are
//! imagined from the real 4-state history in one batch; every lookahead `L`
//! then scores all of them against the real encoded state `L` blocks ahead
//! with `J` ([`plannable_model::score`]), giving the expert percentile, the
//! dispersion and the contrast ([`measure`]). Curves average within a task,
//! then over tasks with equal weight, and `P*` is read off at each threshold
//! ([`plannable_results::diagnostics::range`], where the settings and
//! results are defined).

pub mod candidates;
pub mod measure;
pub mod windows;

use std::time::Instant;

use plannable_core::seeding::rng_for;
use plannable_core::InvalidSetting;
use plannable_data::latents::LatentCache;
use plannable_model::{score, step_distances};
use plannable_results::diagnostics::curve::{curve_of, task_weighted_mean};
use plannable_results::diagnostics::range::{
    ActionScale, Alternatives, Horizons, PercentilePoint, RangeConfig, RangeCurve, RangeFindings,
    RangeKey, RangeResult, Ranges, SweepFindings, Sweeps, TaskLength, WindowRecord,
};
use plannable_results::diagnostics::{increasing, list};
use rand::seq::SliceRandom;
use tch::{Kind, Tensor};

use crate::episodes::{demonstrations, ExpertEpisode};
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use candidates::{alternatives, training_action_scale, WindowKey};
use measure::window_scores;
use windows::{target_exists, window_starts};

/// The rollout horizons of `cfg` and the lookaheads each one scores.
fn passes(cfg: &RangeConfig) -> Vec<(usize, Vec<usize>)> {
    let lookaheads = increasing(&cfg.lookaheads);
    match &cfg.horizons {
        Horizons::List(ks) => ks.iter().map(|&k| (k, lookaheads.clone())).collect(),
        Horizons::Matched => lookaheads.iter().map(|&l| (l, vec![l])).collect(),
    }
}

/// Measures the range of every model on the demonstrations of `cache`
/// ([`crate::episodes::demonstrations`]), calling `on_progress(done, total)`
/// after each model, horizon (and sweep)'s episodes.
pub fn run_range<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &RangeConfig,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<RangeResult<ModelInfo>, DiagError> {
    cfg.validate()?;
    let start = Instant::now();
    let passes = passes(cfg);
    let sweeps: Vec<Option<u64>> = match &cfg.sweeps {
        None => vec![None],
        Some(s) => s.seeds.iter().copied().map(Some).collect(),
    };
    let sweeping = cfg.sweeps.is_some();
    let total = models.len() * passes.len() * sweeps.len();
    // Under sweeps, per sweep: its episodes and its curves in (model, pass) order.
    let mut sweep_episodes: Vec<Vec<u64>> = vec![Vec::new(); sweeps.len()];
    let mut sweep_curves: Vec<Vec<RangeCurve>> = vec![Vec::new(); sweeps.len()];
    let mut curves = Vec::new();
    let mut records = Vec::new();
    let mut action_scales = Vec::new();
    let mut done = 0;
    for model in models {
        let all = model.demonstrations(cache)?;
        check_lookaheads(cfg, &all, cache)?;
        let label = &model.info().label;
        let action_scale = matches!(cfg.alternatives, Alternatives::GaussianMatched)
            .then(|| training_action_scale(label, &all));
        let drawn: Vec<Vec<&ExpertEpisode>> = sweeps
            .iter()
            .map(|&sweep| sweep_draw(&all, cfg.sweeps.as_ref(), sweep))
            .collect();
        if sweeping {
            for (episodes, these) in sweep_episodes.iter_mut().zip(&drawn) {
                *episodes = these.iter().map(|e| e.episode_index).collect();
            }
        }
        let union: Vec<&ExpertEpisode> = all
            .iter()
            .filter(|e| drawn.iter().flatten().any(|d| std::ptr::eq(*d, *e)))
            .collect();
        for (horizon, lookaheads) in &passes {
            let max_horizon = match cfg.horizons {
                Horizons::List(ref ks) => *ks.iter().max().expect("validated"),
                Horizons::Matched if cfg.fixed_windows => *lookaheads_max(cfg),
                Horizons::Matched => *horizon,
            };
            let ctx = Pass {
                cfg,
                horizon: *horizon,
                lookaheads,
                max_horizon,
                action_scale: action_scale.as_ref(),
            };
            let mut pass_records = Vec::new();
            for (s, (&sweep, episodes)) in sweeps.iter().zip(&drawn).enumerate() {
                let found = measure_pass(model, label, episodes, &ctx, sweep);
                if sweeping {
                    sweep_curves[s].push(pass_curve(label, &ctx, &found, episodes));
                }
                pass_records.extend(found);
                done += 1;
                on_progress(done, total);
            }
            let curve = pass_curve(label, &ctx, &pass_records, &union);
            curves.push(if sweeping {
                let each: Vec<&RangeCurve> = sweep_curves
                    .iter()
                    .map(|c| c.last().expect("pushed"))
                    .collect();
                mean_of_sweeps(curve, &each, cfg)
            } else {
                curve
            });
            records.extend(pass_records);
        }
        action_scales.extend(action_scale);
    }
    let matched = matches!(cfg.horizons, Horizons::Matched);
    if matched {
        curves = merge_matched(curves, cfg);
    }
    if records.is_empty() {
        return Err(InvalidSetting::new(
            "horizons",
            format!(
                "{} leaves no window in {}: no demonstration is long enough for the \
                 history of 4 states plus the rollout horizon, strictly inside the episode",
                cfg.horizons,
                cache.dir.display()
            ),
        )
        .into());
    }
    let sweeps = if sweeping {
        sweeps
            .iter()
            .zip(sweep_episodes)
            .zip(sweep_curves)
            .map(|((seed, episodes), curves)| SweepFindings {
                seed: seed.expect("a sweep has a seed"),
                episodes,
                curves: if matched {
                    merge_matched(curves, cfg)
                } else {
                    curves
                },
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok(RangeResult {
        config: cfg.clone(),
        models: models.iter().map(|m| m.info().clone()).collect(),
        encoder: cache.manifest.encoder.clone(),
        pretrained: cache.manifest.pretrained,
        tokens: cache.manifest.tokens.clone(),
        findings: RangeFindings {
            curves,
            windows: records,
            demonstrations: demonstrations(cache),
            action_scales,
            sweeps,
        },
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The episodes of one sweep: all of them without sweeps, else `episodes`
/// of them drawn without replacement by the sweep's seed (all when there
/// are fewer), in dataset order.
fn sweep_draw<'a>(
    all: &'a [ExpertEpisode],
    sweeps: Option<&Sweeps>,
    seed: Option<u64>,
) -> Vec<&'a ExpertEpisode> {
    let (Some(sweeps), Some(seed)) = (sweeps, seed) else {
        return all.iter().collect();
    };
    let mut order: Vec<usize> = (0..all.len()).collect();
    let mut rng = rng_for(seed, &["range-sweep"]);
    let (chosen, _) = order.partial_shuffle(&mut rng, sweeps.episodes.min(all.len()));
    let mut chosen = chosen.to_vec();
    chosen.sort_unstable();
    chosen.into_iter().map(|i| &all[i]).collect()
}

/// The curve of several sweeps: per lookahead, the mean over sweeps of each
/// sweep's task-weighted means (sweeps without a valid window left out),
/// their windows summed; per task, `union`'s curves over every sweep's
/// windows; `P*` read off the mean.
fn mean_of_sweeps(mut union: RangeCurve, sweeps: &[&RangeCurve], cfg: &RangeConfig) -> RangeCurve {
    for (j, point) in union.points.iter_mut().enumerate() {
        let at: Vec<&PercentilePoint> = sweeps.iter().map(|c| &c.points[j]).collect();
        let mean = |f: fn(&PercentilePoint) -> Option<f64>| {
            let values: Vec<f64> = at.iter().filter_map(|p| f(p)).collect();
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        };
        point.percentile = mean(|p| p.percentile);
        point.dispersion = mean(|p| p.dispersion);
        point.contrast = mean(|p| p.contrast);
        point.windows = at.iter().map(|p| p.windows).sum();
    }
    union.reading = Ranges::of(&union.points, &cfg.thresholds);
    union
}

fn lookaheads_max(cfg: &RangeConfig) -> &usize {
    cfg.lookaheads.iter().max().expect("validated")
}

/// Refuses lookaheads that no episode reaches.
fn check_lookaheads(
    cfg: &RangeConfig,
    episodes: &[ExpertEpisode],
    cache: &LatentCache,
) -> Result<(), InvalidSetting> {
    let longest = episodes
        .iter()
        .map(ExpertEpisode::blocks)
        .max()
        .unwrap_or(0);
    let shortest_lookahead = cfg.lookaheads.iter().min().expect("validated");
    if *shortest_lookahead > longest {
        return Err(InvalidSetting::new(
            "lookaheads",
            format!(
                "{} is longer than every expert episode of {} (the longest has {longest} \
                 control steps)",
                list(&cfg.lookaheads),
                cache.dir.display()
            ),
        ));
    }
    Ok(())
}

/// One model's measurement at one rollout horizon.
struct Pass<'a> {
    cfg: &'a RangeConfig,
    horizon: usize,
    lookaheads: &'a [usize],
    max_horizon: usize,
    action_scale: Option<&'a ActionScale>,
}

impl Pass<'_> {
    fn fixed_for(&self) -> Option<usize> {
        self.cfg.fixed_windows.then(|| *lookaheads_max(self.cfg))
    }
}

/// The windows of one pass over `episodes` (of one sweep, named by its seed,
/// whose seed then draws the alternatives).
fn measure_pass(
    model: &impl Imaginer,
    label: &str,
    episodes: &[&ExpertEpisode],
    pass: &Pass,
    sweep: Option<u64>,
) -> Vec<WindowRecord> {
    let (k, m) = (pass.horizon, pass.cfg.candidates);
    let seed = sweep.unwrap_or(pass.cfg.seed);
    let mut records = Vec::new();
    for &ep in episodes {
        let block_dim = ep.block_dim();
        let n = ep.blocks();
        let starts = window_starts(
            n,
            &pass.cfg.fractions,
            model.history(),
            pass.max_horizon,
            pass.fixed_for(),
        );
        if starts.is_empty() {
            continue;
        }
        let mut blocks = Vec::with_capacity(starts.len() * (m + 1) * k * block_dim);
        for &t in &starts {
            let expert: Vec<f32> = Vec::try_from(
                ep.actions
                    .narrow(0, t as i64, k as i64)
                    .reshape([-1])
                    .to_kind(Kind::Float),
            )
            .expect("f32 blocks");
            let key = WindowKey {
                task: &ep.task,
                episode_index: ep.episode_index,
                start: t,
            };
            blocks.extend_from_slice(&expert);
            blocks.extend(alternatives(
                pass.cfg.alternatives,
                pass.action_scale,
                &expert,
                m,
                k,
                seed,
                key,
            ));
        }
        let candidates = Tensor::from_slice(&blocks).reshape([
            starts.len() as i64,
            (m + 1) as i64,
            k as i64,
            block_dim as i64,
        ]);
        let all = model.imagine_windows(ep, &starts, &candidates);
        for (w, &t) in starts.iter().enumerate() {
            let imagined = all.get(w as i64);
            for &l in pass.lookaheads {
                if !target_exists(t, l, n) {
                    continue;
                }
                let target = ep.latents.get((t + l) as i64).to_device(imagined.device());
                let scores: Vec<f64> =
                    Vec::<f32>::try_from(score(&imagined, &target, pass.cfg.distance))
                        .expect("f32 scores")
                        .into_iter()
                        .map(f64::from)
                        .collect();
                let observed_approach = observed_approach(ep, t, l, &target, pass.cfg.distance);
                records.push(WindowRecord {
                    model: label.to_string(),
                    horizon: k,
                    task: ep.task.clone(),
                    episode_index: ep.episode_index,
                    start: t,
                    blocks: n,
                    lookahead: l,
                    scores: window_scores(scores[0], &scores[1..]),
                    observed_approach,
                    sweep,
                });
            }
        }
    }
    records
}

/// The distance of the observed states `t..=t + l` of `ep` to `target`, each
/// divided by the first (empty when the first is zero).
fn observed_approach(
    ep: &ExpertEpisode,
    t: usize,
    l: usize,
    target: &Tensor,
    distance: plannable_model::Distance,
) -> Vec<f64> {
    let path = ep
        .latents
        .narrow(0, t as i64, (l + 1) as i64)
        .to_device(target.device())
        .unsqueeze(0);
    let d: Vec<f32> =
        Vec::try_from(step_distances(&path, target, distance).get(0)).expect("f32 distances");
    match d.first() {
        Some(&first) if first > 0.0 => d.iter().map(|&x| f64::from(x / first)).collect(),
        _ => Vec::new(),
    }
}

/// The curve of one pass: every task of the episodes (with its mean
/// expert-episode length), the pass's lookaheads.
fn pass_curve(
    label: &str,
    pass: &Pass,
    records: &[WindowRecord],
    episodes: &[&ExpertEpisode],
) -> RangeCurve {
    let (lengths, _, _) = task_weighted_mean(
        episodes
            .iter()
            .map(|e| (e.task.as_str(), e.blocks() as f64)),
    );
    let tasks = lengths
        .into_iter()
        .map(|(task, expert_blocks)| (task, TaskLength { expert_blocks }))
        .collect();
    let key = RangeKey {
        model: label.to_string(),
        horizon: matches!(pass.cfg.horizons, Horizons::List(_)).then_some(pass.horizon),
    };
    let records: Vec<&WindowRecord> = records.iter().collect();
    curve_of(
        key,
        pass.lookaheads,
        tasks,
        &records,
        PercentilePoint::of,
        |points| Ranges::of(points, &pass.cfg.thresholds),
    )
}

/// Under `K = L`, each lookahead is its own pass; join a model's passes into one curve.
fn merge_matched(curves: Vec<RangeCurve>, cfg: &RangeConfig) -> Vec<RangeCurve> {
    let mut merged: Vec<RangeCurve> = Vec::new();
    for c in curves {
        match merged.iter_mut().find(|m| m.key.model == c.key.model) {
            None => merged.push(c),
            Some(m) => {
                m.points.extend(c.points);
                for (mt, ct) in m.tasks.iter_mut().zip(c.tasks) {
                    mt.points.extend(ct.points);
                }
            }
        }
    }
    for m in &mut merged {
        m.reading = Ranges::of(&m.points, &cfg.thresholds);
        for t in &mut m.tasks {
            t.reading = Ranges::of(&t.points, &cfg.thresholds);
        }
    }
    merged
}
