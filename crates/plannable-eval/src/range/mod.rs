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
//! ([`aggregate`]).

pub mod aggregate;
pub mod candidates;
pub mod measure;
pub mod windows;

use std::time::Instant;

use plannable_core::protocol::BLOCK_DIM;
use plannable_data::latents::LatentCache;
use plannable_model::{score, Distance};
use serde::Serialize;
use tch::{Kind, Tensor};

use crate::episodes::{expert_episodes, ExpertEpisode};
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use aggregate::{plannable_range, task_weighted_mean, PlannableRange};
use candidates::{alternatives, Alternatives, WindowKey};
use measure::{window_scores, WindowScores};
use windows::{target_exists, window_starts};

/// The rollout horizons measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Horizons {
    /// Each of these `K` for every lookahead, on windows matched across them.
    List(Vec<usize>),
    /// `K = L` for each lookahead (the matched rollout of the harder-
    /// alternatives variant).
    Matched,
}

impl Horizons {
    /// Parses `5`, `5,10,20,30` or `matched`.
    pub fn parse(text: &str) -> Result<Horizons, String> {
        if text == "matched" {
            return Ok(Horizons::Matched);
        }
        let list = parse_positive_list(text)
            .map_err(|e| format!("--horizon: expected `matched` or a list like 5,10,20 ({e})"))?;
        Ok(Horizons::List(list))
    }
}

/// Parses a comma-separated list of positive integers.
pub fn parse_positive_list(text: &str) -> Result<Vec<usize>, String> {
    let list: Vec<usize> = text
        .split(',')
        .map(|s| s.trim().parse::<usize>().ok().filter(|v| *v > 0))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("`{text}` is not a list of positive integers"))?;
    Ok(list)
}

/// Every setting of a range measurement; the default is the protocol's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RangeConfig {
    /// The target lookaheads `L`.
    pub lookaheads: Vec<usize>,
    /// The rollout horizons `K`.
    pub horizons: Horizons,
    /// What the expert is ranked against.
    pub alternatives: Alternatives,
    /// How many alternatives `M`.
    pub candidates: usize,
    /// The distance inside `J`.
    pub distance: Distance,
    /// Use the same windows at every lookahead.
    pub fixed_windows: bool,
    /// The episode fractions where windows start.
    pub fractions: Vec<f64>,
    /// The percentile thresholds `P*` is read at.
    pub thresholds: Vec<f64>,
    /// The seed of the alternatives.
    pub seed: u64,
}

impl Default for RangeConfig {
    fn default() -> RangeConfig {
        RangeConfig {
            lookaheads: vec![1, 2, 3, 5, 10, 20],
            horizons: Horizons::List(vec![5]),
            alternatives: Alternatives::Random,
            candidates: 100,
            distance: Distance::Cosine,
            fixed_windows: false,
            fractions: windows::DEFAULT_FRACTIONS.to_vec(),
            thresholds: vec![5.0, 10.0, 20.0],
            seed: 0,
        }
    }
}

impl RangeConfig {
    fn validate(&self) -> Result<(), DiagError> {
        let input = |m: String| Err(DiagError::Input(m));
        if self.lookaheads.is_empty() || self.lookaheads.contains(&0) {
            return input("--lookahead: give positive lookaheads, e.g. 1,2,3,5,10,20".into());
        }
        if matches!(&self.horizons, Horizons::List(k) if k.is_empty() || k.contains(&0)) {
            return input("--horizon: give positive rollout horizons, e.g. 5 or 5,10,20".into());
        }
        if self.candidates == 0 {
            return input("--candidates: at least one alternative is needed".into());
        }
        aggregate::check_thresholds(&self.thresholds).map_err(DiagError::Input)?;
        Ok(())
    }

    /// The rollout horizons and the lookaheads each one scores.
    fn passes(&self) -> Vec<(usize, Vec<usize>)> {
        let mut lookaheads = self.lookaheads.clone();
        lookaheads.sort_unstable();
        lookaheads.dedup();
        match &self.horizons {
            Horizons::List(ks) => ks.iter().map(|&k| (k, lookaheads.clone())).collect(),
            Horizons::Matched => lookaheads.iter().map(|&l| (l, vec![l])).collect(),
        }
    }
}

/// One window at one lookahead.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WindowRecord {
    /// The model's label.
    pub model: String,
    /// The rollout horizon `K`.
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
    /// The measurements.
    #[serde(flatten)]
    pub scores: WindowScores,
}

/// One point of a curve: a lookahead's averages.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CurvePoint {
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// The expert percentile (`None` without a valid window).
    pub percentile: Option<f64>,
    /// The score dispersion.
    pub dispersion: Option<f64>,
    /// The expert-to-alternative contrast.
    pub contrast: Option<f64>,
    /// Valid windows.
    pub windows: usize,
    /// Tasks with a valid window.
    pub tasks: usize,
}

/// One task's curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskCurve {
    /// The task.
    pub task: String,
    /// The mean length in blocks of its expert episodes (the task length).
    pub expert_blocks: f64,
    /// By lookahead.
    pub points: Vec<CurvePoint>,
    /// `P*` at each threshold.
    pub ranges: Vec<PlannableRange>,
}

/// The curves of one model at one rollout horizon.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    /// The model's label.
    pub model: String,
    /// `K` (`None` for `K = L`).
    pub horizon: Option<usize>,
    /// Aggregated over tasks with equal weight.
    pub points: Vec<CurvePoint>,
    /// `P*` of the aggregate curve at each threshold.
    pub ranges: Vec<PlannableRange>,
    /// Per task.
    pub tasks: Vec<TaskCurve>,
}

impl Curve {
    /// `model` or `model, K=10` when several horizons are measured.
    pub fn label(&self, with_horizon: bool) -> String {
        match (with_horizon, self.horizon) {
            (true, Some(k)) => format!("{}, K={k}", self.model),
            (true, None) => format!("{}, K=L", self.model),
            (false, _) => self.model.clone(),
        }
    }
}

/// Everything a range measurement produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RangeResult {
    /// The settings.
    pub config: RangeConfig,
    /// The models measured.
    pub models: Vec<ModelInfo>,
    /// The encoder of the evaluated cache.
    pub encoder: String,
    /// Whether that encoder is pretrained.
    pub pretrained: bool,
    /// The cache's token reduction.
    pub tokens: String,
    /// One curve per model and horizon, in that order.
    pub curves: Vec<Curve>,
    /// Every window's measurements.
    pub windows: Vec<WindowRecord>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Measures the range of every model on the expert episodes of `cache`,
/// calling `on_progress(done, total)` after each model and horizon's episodes.
pub fn run_range<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &RangeConfig,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<RangeResult, DiagError> {
    cfg.validate()?;
    let start = Instant::now();
    let passes = cfg.passes();
    let total = models.len() * passes.len();
    let mut curves = Vec::new();
    let mut records = Vec::new();
    for (m, model) in models.iter().enumerate() {
        let episodes = expert_episodes(cache, model.standardiser())?;
        check_lookaheads(cfg, &episodes, cache)?;
        for (p, (horizon, lookaheads)) in passes.iter().enumerate() {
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
            };
            let label = &model.info().label;
            let pass_records = measure_pass(model, label, &episodes, &ctx);
            curves.push(curve_of(label, &ctx, &pass_records, &episodes));
            records.extend(pass_records);
            on_progress(m * passes.len() + p + 1, total);
        }
    }
    if matches!(cfg.horizons, Horizons::Matched) {
        curves = merge_matched(curves, cfg);
    }
    if records.is_empty() {
        return Err(DiagError::Input(format!(
            "{}: no expert episode is long enough for a window (history of 4 states plus \
             the rollout horizon, strictly inside the episode); use a shorter --horizon",
            cache.dir.display()
        )));
    }
    Ok(RangeResult {
        config: cfg.clone(),
        models: models.iter().map(|m| m.info().clone()).collect(),
        encoder: cache.manifest.encoder.clone(),
        pretrained: cache.manifest.pretrained,
        tokens: cache.manifest.tokens.clone(),
        curves,
        windows: records,
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn lookaheads_max(cfg: &RangeConfig) -> &usize {
    cfg.lookaheads.iter().max().expect("validated")
}

/// Refuses lookaheads that no episode reaches.
fn check_lookaheads(
    cfg: &RangeConfig,
    episodes: &[ExpertEpisode],
    cache: &LatentCache,
) -> Result<(), DiagError> {
    let longest = episodes
        .iter()
        .map(ExpertEpisode::blocks)
        .max()
        .unwrap_or(0);
    let shortest_lookahead = cfg.lookaheads.iter().min().expect("validated");
    if *shortest_lookahead > longest {
        return Err(DiagError::Input(format!(
            "--lookahead: every lookahead is longer than every expert episode of {} \
             (the longest has {longest} control steps)",
            cache.dir.display()
        )));
    }
    Ok(())
}

/// One model's measurement at one rollout horizon.
struct Pass<'a> {
    cfg: &'a RangeConfig,
    horizon: usize,
    lookaheads: &'a [usize],
    max_horizon: usize,
}

impl Pass<'_> {
    fn fixed_for(&self) -> Option<usize> {
        self.cfg.fixed_windows.then(|| *lookaheads_max(self.cfg))
    }
}

fn measure_pass(
    model: &impl Imaginer,
    label: &str,
    episodes: &[ExpertEpisode],
    pass: &Pass,
) -> Vec<WindowRecord> {
    let (k, m) = (pass.horizon, pass.cfg.candidates);
    let mut records = Vec::new();
    for ep in episodes {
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
        let mut blocks = Vec::with_capacity(starts.len() * (m + 1) * k * BLOCK_DIM);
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
                &expert,
                m,
                k,
                pass.cfg.seed,
                key,
            ));
        }
        let candidates = Tensor::from_slice(&blocks).reshape([
            starts.len() as i64,
            (m + 1) as i64,
            k as i64,
            BLOCK_DIM as i64,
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
                records.push(WindowRecord {
                    model: label.to_string(),
                    horizon: k,
                    task: ep.task.clone(),
                    episode_index: ep.episode_index,
                    start: t,
                    blocks: n,
                    lookahead: l,
                    scores: window_scores(scores[0], &scores[1..]),
                });
            }
        }
    }
    records
}

/// Averages of `records` (one lookahead's) within tasks, then over tasks.
fn point_of(lookahead: usize, records: &[&WindowRecord]) -> CurvePoint {
    let mean_of = |f: fn(&WindowScores) -> f64| {
        task_weighted_mean(records.iter().map(|r| (r.task.as_str(), f(&r.scores)))).2
    };
    let (_, counts, percentile) = task_weighted_mean(
        records
            .iter()
            .map(|r| (r.task.as_str(), r.scores.percentile)),
    );
    CurvePoint {
        lookahead,
        percentile,
        dispersion: mean_of(|s| s.dispersion),
        contrast: mean_of(|s| s.contrast),
        windows: records.len(),
        tasks: counts.len(),
    }
}

fn ranges_of(points: &[CurvePoint], thresholds: &[f64]) -> Vec<PlannableRange> {
    let curve: Vec<(usize, f64)> = points
        .iter()
        .filter_map(|p| p.percentile.map(|q| (p.lookahead, q)))
        .collect();
    thresholds
        .iter()
        .map(|&t| plannable_range(&curve, t))
        .collect()
}

fn curve_of(
    label: &str,
    pass: &Pass,
    records: &[WindowRecord],
    episodes: &[ExpertEpisode],
) -> Curve {
    let points_for = |task: Option<&str>| -> Vec<CurvePoint> {
        pass.lookaheads
            .iter()
            .map(|&l| {
                let at: Vec<&WindowRecord> = records
                    .iter()
                    .filter(|r| r.lookahead == l && task.is_none_or(|t| r.task == t))
                    .collect();
                point_of(l, &at)
            })
            .collect()
    };
    let (lengths, _, _) = task_weighted_mean(
        episodes
            .iter()
            .map(|e| (e.task.as_str(), e.blocks() as f64)),
    );
    let tasks = lengths
        .iter()
        .map(|(task, blocks)| {
            let points = points_for(Some(task));
            TaskCurve {
                task: task.clone(),
                expert_blocks: *blocks,
                ranges: ranges_of(&points, &pass.cfg.thresholds),
                points,
            }
        })
        .collect();
    let points = points_for(None);
    Curve {
        model: label.to_string(),
        horizon: matches!(pass.cfg.horizons, Horizons::List(_)).then_some(pass.horizon),
        ranges: ranges_of(&points, &pass.cfg.thresholds),
        points,
        tasks,
    }
}

/// Under `K = L`, each lookahead is its own pass; join a model's passes into one curve.
fn merge_matched(curves: Vec<Curve>, cfg: &RangeConfig) -> Vec<Curve> {
    let mut merged: Vec<Curve> = Vec::new();
    for c in curves {
        match merged.iter_mut().find(|m| m.model == c.model) {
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
        m.ranges = ranges_of(&m.points, &cfg.thresholds);
        for t in &mut m.tasks {
            t.ranges = ranges_of(&t.points, &cfg.thresholds);
        }
    }
    merged
}
