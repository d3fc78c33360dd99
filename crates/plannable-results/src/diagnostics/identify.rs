//! What an action-identification measurement produces (PROTOCOL.md section
//! 4): per window, lookahead and protocol whether the recorded action
//! sequence is imagined closest to the real future ([`IdentifyRecord`]);
//! per model and protocol a curve of the task-weighted identification rate
//! ([`IdentifyCurve`]); the settings ([`IdentifyConfig`]).

use plannable_core::InvalidSetting;
use serde::Serialize;

use crate::diagnostics::curve::{cell, mean_over_tasks, Curve, CurveKey, Point, Record};
use crate::diagnostics::range::DEFAULT_FRACTIONS;
use crate::diagnostics::{check_lookaheads, DiagnosticResult};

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

impl Protocol {
    /// `unrolled` or `fixed`, as tables name it.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Unrolled => "unrolled",
            Protocol::Fixed => "fixed",
        }
    }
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
    /// Checks that the settings make a measurement; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        check_lookaheads(&self.lookaheads, "1,2,3,5,10,15,20")?;
        if self.alternatives == 0 {
            return Err(InvalidSetting::new(
                "alternatives",
                "must be at least 1: the recorded sequence competes with alternatives",
            ));
        }
        if self.fixed_horizon == 0 {
            return Err(InvalidSetting::new(
                "fixed_horizon",
                "must be a positive rollout horizon, e.g. 5",
            ));
        }
        Ok(())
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

impl Record for IdentifyRecord {
    fn task(&self) -> &str {
        &self.task
    }

    fn lookahead(&self) -> usize {
        self.lookahead
    }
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

impl IdentifyPoint {
    /// The point of the windows `at` one lookahead.
    pub fn of(lookahead: usize, at: &[&IdentifyRecord]) -> IdentifyPoint {
        let (rate, tasks) = mean_over_tasks(at, |r| f64::from(u8::from(r.identified)));
        IdentifyPoint {
            lookahead,
            rate,
            windows: at.len(),
            tasks,
        }
    }
}

impl Point for IdentifyPoint {
    type Reading = ();
    type TaskFacts = ();
    const COUNTED: &'static str = "windows";

    fn lookahead(&self) -> usize {
        self.lookahead
    }

    fn columns() -> &'static [&'static str] {
        &["rate", "windows", "tasks"]
    }

    fn cells(&self) -> Vec<String> {
        vec![
            cell(self.rate, 6),
            self.windows.to_string(),
            self.tasks.to_string(),
        ]
    }

    /// The rate in percent.
    fn shown(&self) -> Option<f64> {
        self.rate.map(|r| 100.0 * r)
    }

    fn count(&self) -> usize {
        self.windows
    }
}

/// Whose identification curve: a model under one protocol.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyKey {
    /// The model's label.
    pub model: String,
    /// The protocol.
    pub protocol: Protocol,
    /// The rollout horizon `K` (`None` for `K = L`).
    pub horizon: Option<usize>,
}

impl IdentifyKey {
    /// `model, unrolled (K=L)` or `model, fixed (K=5)`.
    pub fn label(&self) -> String {
        match self.horizon {
            None => format!("{}, unrolled (K=L)", self.model),
            Some(k) => format!("{}, fixed (K={k})", self.model),
        }
    }

    /// The horizon as tables show it: `5`, or `L` for `K = L`.
    pub fn horizon_cell(&self) -> String {
        self.horizon.map_or_else(|| "L".into(), |k| k.to_string())
    }
}

impl CurveKey for IdentifyKey {
    fn columns() -> &'static [&'static str] {
        &["model", "protocol", "horizon"]
    }

    fn cells(&self) -> Vec<String> {
        vec![
            self.model.clone(),
            self.protocol.name().into(),
            self.horizon_cell(),
        ]
    }
}

/// The identification curve of one model under one protocol.
pub type IdentifyCurve = Curve<IdentifyKey, IdentifyPoint>;

/// What an identification measurement found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifyFindings {
    /// The chance rate `1 / (M + 1)`.
    pub chance: f64,
    /// Per model: unrolled, then fixed.
    pub curves: Vec<IdentifyCurve>,
    /// Every window's measurements.
    pub windows: Vec<IdentifyRecord>,
}

/// Everything an identification measurement produced, `M` describing each model.
pub type IdentifyResult<M> = DiagnosticResult<IdentifyConfig, IdentifyFindings, M>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::refused_setting;

    /// The setting `change` makes the protocol's settings refuse.
    fn refused(change: impl FnOnce(&mut IdentifyConfig)) -> Result<(), &'static str> {
        refused_setting(IdentifyConfig::validate, change)
    }

    #[test]
    fn each_bad_setting_is_named() {
        assert_eq!(refused(|_| ()), Ok(()));
        assert_eq!(refused(|c| c.lookaheads = vec![0, 1]), Err("lookaheads"));
        assert_eq!(refused(|c| c.alternatives = 0), Err("alternatives"));
        assert_eq!(refused(|c| c.fixed_horizon = 0), Err("fixed_horizon"));
        let d = IdentifyConfig::default();
        assert_eq!(d.chance(), 1.0 / 16.0);
        assert_eq!(d.horizon(Protocol::Unrolled, 10), 10);
        assert_eq!(d.horizon(Protocol::Fixed, 10), 5);
    }
}
