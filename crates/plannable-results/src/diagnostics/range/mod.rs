//! What a plannable-range measurement produces (PROTOCOL.md section 4): per
//! window and lookahead the expert percentile, the score dispersion and the
//! expert-to-alternative contrast ([`WindowRecord`]); per model and rollout
//! horizon a curve of their task-weighted means ([`RangeCurve`]) with `P*`
//! at each threshold ([`plannable_range`]); the settings ([`settings`]).

pub mod plannable_range;
pub mod settings;

use serde::Serialize;

use crate::diagnostics::curve::{cell, mean_over_tasks, Curve, CurveKey, Point, Record};
use crate::diagnostics::DiagnosticResult;
pub use plannable_range::{plannable_range, PlannableRange};
pub use settings::{Alternatives, Horizons, RangeConfig, Sweeps, DEFAULT_FRACTIONS};

/// One window's measurements at one lookahead.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct WindowScores {
    /// The expert percentile.
    pub percentile: f64,
    /// The expert's score `J`.
    pub expert_score: f64,
    /// The alternatives' mean score.
    pub alternative_mean: f64,
    /// The lowest score of all candidates (expert included).
    pub min_score: f64,
    /// The relative spread `(mean - min) / mean` of all candidates' scores
    /// (expert included): how much the scores separate candidates at all.
    pub dispersion: f64,
    /// `(mean of the alternatives - expert) / mean of the alternatives`:
    /// positive when the expert scores better than the average alternative.
    pub contrast: f64,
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
    /// The "why" beside the ranking: the distance of the observed
    /// demonstration's encoded state `k = 0..=L` blocks after `t` to the
    /// target, divided by the distance at `k = 0` (the encoder's geometry
    /// along the real path; no predictor). Empty where the first distance
    /// is zero, and in results written before it existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub observed_approach: Vec<f64>,
    /// The sweep (its seed) the window belongs to, under [`Sweeps`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep: Option<u64>,
}

impl Record for WindowRecord {
    fn task(&self) -> &str {
        &self.task
    }

    fn lookahead(&self) -> usize {
        self.lookahead
    }
}

/// One point of a range curve: a lookahead's task-weighted means.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PercentilePoint {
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

impl PercentilePoint {
    /// The point of the windows `at` one lookahead.
    pub fn of(lookahead: usize, at: &[&WindowRecord]) -> PercentilePoint {
        let mean = |f: fn(&WindowScores) -> f64| mean_over_tasks(at, |r| f(&r.scores));
        let (percentile, tasks) = mean(|s| s.percentile);
        PercentilePoint {
            lookahead,
            percentile,
            dispersion: mean(|s| s.dispersion).0,
            contrast: mean(|s| s.contrast).0,
            windows: at.len(),
            tasks,
        }
    }
}

impl Point for PercentilePoint {
    type Reading = Ranges;
    type TaskFacts = TaskLength;
    const COUNTED: &'static str = "windows";

    fn lookahead(&self) -> usize {
        self.lookahead
    }

    fn columns() -> &'static [&'static str] {
        &["percentile", "dispersion", "contrast", "windows", "tasks"]
    }

    fn cells(&self) -> Vec<String> {
        vec![
            cell(self.percentile, 4),
            cell(self.dispersion, 6),
            cell(self.contrast, 6),
            self.windows.to_string(),
            self.tasks.to_string(),
        ]
    }

    fn shown(&self) -> Option<f64> {
        self.percentile
    }

    fn count(&self) -> usize {
        self.windows
    }
}

/// What a range curve reads: `P*` at each threshold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Ranges {
    /// In the order of the thresholds.
    pub ranges: Vec<PlannableRange>,
}

impl Ranges {
    /// `P*` of `points` at each of `thresholds`.
    pub fn of(points: &[PercentilePoint], thresholds: &[f64]) -> Ranges {
        let curve: Vec<(usize, f64)> = points
            .iter()
            .filter_map(|p| p.percentile.map(|q| (p.lookahead, q)))
            .collect();
        Ranges {
            ranges: thresholds
                .iter()
                .map(|&t| plannable_range(&curve, t))
                .collect(),
        }
    }

    /// `P*` at `threshold`, if it was read.
    pub fn at(&self, threshold: f64) -> Option<&PlannableRange> {
        self.ranges.iter().find(|r| r.threshold == threshold)
    }
}

/// What a task's range curve says about the task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskLength {
    /// The mean length in blocks of its expert episodes (the task length).
    pub expert_blocks: f64,
}

/// Whose range curve: a model at one rollout horizon.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RangeKey {
    /// The model's label.
    pub model: String,
    /// `K` (`None` for `K = L`).
    pub horizon: Option<usize>,
}

impl RangeKey {
    /// `model` or `model, K=10` when several horizons are measured.
    pub fn label(&self, with_horizon: bool) -> String {
        match (with_horizon, self.horizon) {
            (true, Some(k)) => format!("{}, K={k}", self.model),
            (true, None) => format!("{}, K=L", self.model),
            (false, _) => self.model.clone(),
        }
    }

    /// The horizon as tables show it: `5`, or `L` for `K = L`.
    pub fn horizon_cell(&self) -> String {
        self.horizon.map_or_else(|| "L".into(), |k| k.to_string())
    }
}

impl CurveKey for RangeKey {
    fn columns() -> &'static [&'static str] {
        &["model", "horizon"]
    }

    fn cells(&self) -> Vec<String> {
        vec![self.model.clone(), self.horizon_cell()]
    }
}

/// The range curve of one model at one rollout horizon.
pub type RangeCurve = Curve<RangeKey, PercentilePoint>;

/// The recorded action scale that one model's `gaussian-matched`
/// alternatives are drawn with: per dimension of an action block, over the
/// training split's blocks (in the model's action space).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionScale {
    /// The model's label.
    pub model: String,
    /// The mean of each dimension.
    pub mean: Vec<f64>,
    /// The (population) std of each dimension.
    pub std: Vec<f64>,
    /// The blocks they were computed over.
    pub blocks: usize,
}

/// Which episodes were measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Demonstrations {
    /// The expert episodes that reached task success.
    SuccessfulExperts,
    /// Every demonstration: the dataset records no success, so no success
    /// filter was applied.
    AllNoSuccessFilter,
}

/// One sweep of a measurement under [`Sweeps`]: its seed, its episodes and
/// its own curves (the result's curves are their mean).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepFindings {
    /// The sweep's seed (of the episode draw and the alternatives).
    pub seed: u64,
    /// The dataset episode indices it measured.
    pub episodes: Vec<u64>,
    /// One curve per model and horizon, as [`RangeFindings::curves`].
    pub curves: Vec<RangeCurve>,
}

/// What a range measurement found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RangeFindings {
    /// One curve per model and horizon, in that order (under sweeps, the
    /// mean of the sweeps' curves).
    pub curves: Vec<RangeCurve>,
    /// Every window's measurements (under sweeps, `sweep` names the seed).
    pub windows: Vec<WindowRecord>,
    /// Which episodes count as demonstrations.
    pub demonstrations: Demonstrations,
    /// The scale of each model's `gaussian-matched` alternatives, when they
    /// were drawn.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub action_scales: Vec<ActionScale>,
    /// Each sweep, under [`Sweeps`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sweeps: Vec<SweepFindings>,
}

/// Everything a range measurement produced, `M` describing each model.
pub type RangeResult<M> = DiagnosticResult<RangeConfig, RangeFindings, M>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::curve::curve_of;

    fn window(task: &str, lookahead: usize, percentile: f64) -> WindowRecord {
        WindowRecord {
            model: "m".into(),
            horizon: 5,
            task: task.into(),
            episode_index: 0,
            start: 3,
            blocks: 30,
            lookahead,
            scores: WindowScores {
                percentile,
                expert_score: 0.1,
                alternative_mean: 0.5,
                min_score: 0.1,
                dispersion: 0.2,
                contrast: 0.8,
            },
            observed_approach: vec![],
            sweep: None,
        }
    }

    #[test]
    fn a_curve_reads_p_star_over_tasks_and_per_task() {
        let windows = [
            window("a", 1, 0.0),
            window("b", 1, 10.0),
            window("a", 5, 4.0),
            window("b", 5, 40.0),
        ];
        let records: Vec<&WindowRecord> = windows.iter().collect();
        let thresholds = [10.0, 30.0];
        let tasks = ["a", "b"]
            .map(|t| {
                (
                    t.to_string(),
                    TaskLength {
                        expert_blocks: 30.0,
                    },
                )
            })
            .to_vec();
        let key = RangeKey {
            model: "m".into(),
            horizon: Some(5),
        };
        let curve = curve_of(key, &[1, 5], tasks, &records, PercentilePoint::of, |p| {
            Ranges::of(p, &thresholds)
        });
        assert_eq!(curve.points[0].percentile, Some(5.0));
        assert_eq!(curve.points[1].percentile, Some(22.0));
        assert_eq!(curve.reading.at(10.0).unwrap().label(), "1");
        assert_eq!(curve.reading.at(30.0).unwrap().label(), ">= 5");
        assert_eq!(curve.tasks[0].reading.at(10.0).unwrap().label(), ">= 5");
        assert_eq!(curve.tasks[1].reading.at(10.0).unwrap().label(), "1");
        assert_eq!(curve.key.label(true), "m, K=5");
        let json = serde_json::to_string(&curve.tasks[0]).unwrap();
        assert!(
            json.starts_with(r#"{"task":"a","expert_blocks":30.0,"points":[{"lookahead":1,"#)
                && json.contains(r#"}],"ranges":[{"threshold":10.0"#),
            "{json}"
        );
    }
}
