//! What a prediction-error probe produces (PROTOCOL.md section 4,
//! "Prediction error"): per validation transition the object-position error
//! in mm of every estimate ([`TransitionRecord`]): each model's decoded
//! imagined state, each decoder on the real state, and the baselines; per
//! estimate a curve of the task-weighted error ([`ErrorCurve`]); the fitted
//! decoders ([`DecoderInfo`]); the settings ([`ProbeConfig`]).

use plannable_core::InvalidSetting;
use serde::Serialize;

use crate::diagnostics::curve::{cell, mean_over_tasks, Curve, CurveKey, Point, Record};
use crate::diagnostics::{check_lookaheads, DiagnosticResult};

/// Every setting of a probe measurement; the default is the protocol's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeConfig {
    /// The target lookaheads `L`.
    pub lookaheads: Vec<usize>,
    /// The most training states the decoder is fitted on.
    pub max_rows: usize,
    /// The most principal components it keeps.
    pub max_components: usize,
    /// The ridge penalty.
    pub alpha: f64,
    /// A transition counts only if the object moves more than this (mm).
    pub min_displacement_mm: f64,
    /// The seed of the decoder's row sample.
    pub seed: u64,
}

impl Default for ProbeConfig {
    fn default() -> ProbeConfig {
        ProbeConfig {
            lookaheads: vec![1, 2, 3, 5, 10, 20],
            max_rows: 8000,
            max_components: 512,
            alpha: 1.0,
            min_displacement_mm: 5.0,
            seed: 0,
        }
    }
}

impl ProbeConfig {
    /// Checks that the settings make a measurement; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        check_lookaheads(&self.lookaheads, "1,2,3,5,10,20")?;
        if self.max_rows == 0 {
            return Err(InvalidSetting::new(
                "max_rows",
                "must be at least 1: the decoder needs a training row",
            ));
        }
        if self.max_components == 0 {
            return Err(InvalidSetting::new(
                "max_components",
                "must be at least 1: the decoder keeps a principal component",
            ));
        }
        non_negative(
            "alpha",
            self.alpha,
            "a ridge penalty (a finite number >= 0)",
        )?;
        non_negative(
            "min_displacement_mm",
            self.min_displacement_mm,
            "a displacement in mm (a finite number >= 0, e.g. 5)",
        )
    }
}

/// Refuses `value` for `setting` unless it is a finite number >= 0 (`what`
/// says what it must be, for the message).
fn non_negative(setting: &'static str, value: f64, what: &str) -> Result<(), InvalidSetting> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(InvalidSetting::new(
            setting,
            format!("{value} is not {what}"),
        ))
    }
}

/// What predicts the object position at `t + L`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Estimate {
    /// The decoder applied to the model's imagined state `t + L`.
    Imagined {
        /// The model's label.
        model: String,
    },
    /// The decoder applied to the real state `t + L` (its own floor).
    DecoderFloor {
        /// The models whose decoder it is (models standardising latents
        /// alike share one).
        models: Vec<String>,
    },
    /// `p_t`.
    NoMotion,
    /// `p_t + L (p_t - p_{t-1})`.
    ConstantVelocity,
    /// The training rows' mean position.
    TrainingMean,
}

impl Estimate {
    /// The label on tables and figures.
    pub fn label(&self) -> String {
        match self {
            Estimate::Imagined { model } => format!("{model}: imagined state, decoded"),
            Estimate::DecoderFloor { models } => {
                format!("{}: real state, decoded (decoder floor)", models.join(", "))
            }
            Estimate::NoMotion => "no-motion baseline".into(),
            Estimate::ConstantVelocity => "constant-velocity baseline".into(),
            Estimate::TrainingMean => "predict-the-mean baseline".into(),
        }
    }

    /// What kind of estimate it is, for the tables' `kind` column.
    pub fn kind(&self) -> &'static str {
        match self {
            Estimate::Imagined { .. } => "model (imagined)",
            Estimate::DecoderFloor { .. } => "decoder floor (real latent)",
            _ => "baseline",
        }
    }

    /// Whether this is a reference rather than a model's prediction.
    pub fn is_reference(&self) -> bool {
        !matches!(self, Estimate::Imagined { .. })
    }

    /// This estimate's error on a transition.
    pub fn error_mm(&self, r: &TransitionRecord) -> f64 {
        let of = |model: &str| {
            r.models
                .iter()
                .find(|m| m.model == model)
                .expect("every model measures every transition")
        };
        match self {
            Estimate::Imagined { model } => of(model).imagined_mm,
            Estimate::DecoderFloor { models } => of(&models[0]).decoder_floor_mm,
            Estimate::NoMotion => r.no_motion_mm,
            Estimate::ConstantVelocity => r.constant_velocity_mm,
            Estimate::TrainingMean => r.training_mean_mm,
        }
    }
}

/// One model's errors on one transition.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelErrors {
    /// The model's label.
    pub model: String,
    /// The decoded imagined state's error, mm.
    pub imagined_mm: f64,
    /// The decoded real state's error, mm.
    pub decoder_floor_mm: f64,
}

/// One validation transition's errors.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionRecord {
    /// The task.
    pub task: String,
    /// Expert or random.
    pub mode: String,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// The start state `t`.
    pub start: usize,
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// How far the object moves from `t` to `t + L`, mm.
    pub displacement_mm: f64,
    /// The no-motion baseline's error, mm.
    pub no_motion_mm: f64,
    /// The constant-velocity baseline's error, mm.
    pub constant_velocity_mm: f64,
    /// The predict-the-mean baseline's error, mm.
    pub training_mean_mm: f64,
    /// Per model, in the order measured.
    pub models: Vec<ModelErrors>,
}

impl Record for TransitionRecord {
    fn task(&self) -> &str {
        &self.task
    }

    fn lookahead(&self) -> usize {
        self.lookahead
    }
}

/// One point of an error curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorPoint {
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// The mean Euclidean error in mm (`None` without a transition).
    pub error_mm: Option<f64>,
    /// Transitions measured.
    pub transitions: usize,
    /// Tasks with a transition.
    pub tasks: usize,
}

impl ErrorPoint {
    /// The point of `estimate` on the transitions `at` one lookahead.
    pub fn of(lookahead: usize, estimate: &Estimate, at: &[&TransitionRecord]) -> ErrorPoint {
        let (error_mm, tasks) = mean_over_tasks(at, |r| estimate.error_mm(r));
        ErrorPoint {
            lookahead,
            error_mm,
            transitions: at.len(),
            tasks,
        }
    }
}

impl Point for ErrorPoint {
    type Reading = ();
    type TaskFacts = ();
    const COUNTED: &'static str = "transitions";

    fn lookahead(&self) -> usize {
        self.lookahead
    }

    fn columns() -> &'static [&'static str] {
        &["error_mm", "transitions", "tasks"]
    }

    fn cells(&self) -> Vec<String> {
        vec![
            cell(self.error_mm, 4),
            self.transitions.to_string(),
            self.tasks.to_string(),
        ]
    }

    fn shown(&self) -> Option<f64> {
        self.error_mm
    }

    fn count(&self) -> usize {
        self.transitions
    }
}

/// Whose error curve: an estimate, with its label.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeKey {
    /// What predicts.
    pub estimate: Estimate,
    /// Its label.
    pub label: String,
}

impl CurveKey for ProbeKey {
    fn columns() -> &'static [&'static str] {
        &["estimate", "kind"]
    }

    fn cells(&self) -> Vec<String> {
        vec![self.label.clone(), self.estimate.kind().into()]
    }
}

/// One estimate's error by lookahead.
pub type ErrorCurve = Curve<ProbeKey, ErrorPoint>;

/// A fitted decoder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DecoderInfo {
    /// The models whose standardised latents it reads (models with the same
    /// standardisation share one decoder).
    pub models: Vec<String>,
    /// The training states it was fitted on.
    pub rows: usize,
    /// The training states there were to draw from.
    pub available_rows: usize,
    /// Input features (tokens x width).
    pub features: usize,
    /// Principal components kept.
    pub components: usize,
    /// Its mean Euclidean error on its own fitting rows, mm.
    pub fit_error_mm: f64,
}

/// What a probe measurement found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeFindings {
    /// The decoders, one per distinct standardisation of the models.
    pub decoders: Vec<DecoderInfo>,
    /// The predict-the-mean baseline's position (metres).
    pub training_mean_position: [f64; 3],
    /// Per model its imagined curve, per decoder its floor, then the baselines.
    pub curves: Vec<ErrorCurve>,
    /// Every measured transition.
    pub transitions: Vec<TransitionRecord>,
}

/// Everything a probe measurement produced, `M` describing each model.
pub type ProbeResult<M> = DiagnosticResult<ProbeConfig, ProbeFindings, M>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::refused_setting;

    fn transition(task: &str, imagined_mm: f64) -> TransitionRecord {
        TransitionRecord {
            task: task.into(),
            mode: "expert".into(),
            episode_index: 0,
            start: 1,
            lookahead: 5,
            displacement_mm: 12.0,
            no_motion_mm: 12.0,
            constant_velocity_mm: 3.0,
            training_mean_mm: 40.0,
            models: vec![ModelErrors {
                model: "m".into(),
                imagined_mm,
                decoder_floor_mm: 1.0,
            }],
        }
    }

    #[test]
    fn each_estimate_reads_its_own_error() {
        let (a, b) = (transition("a", 2.0), transition("b", 6.0));
        let imagined = Estimate::Imagined { model: "m".into() };
        assert_eq!(ErrorPoint::of(5, &imagined, &[&a, &b]).error_mm, Some(4.0));
        let floor = Estimate::DecoderFloor {
            models: vec!["m".into()],
        };
        assert_eq!(ErrorPoint::of(5, &floor, &[&a]).error_mm, Some(1.0));
        assert_eq!(ErrorPoint::of(5, &Estimate::NoMotion, &[]).error_mm, None);
        assert_eq!(
            (imagined.kind(), floor.kind(), Estimate::TrainingMean.kind()),
            (
                "model (imagined)",
                "decoder floor (real latent)",
                "baseline"
            )
        );
    }

    /// The setting `change` makes the protocol's settings refuse.
    fn refused(change: impl FnOnce(&mut ProbeConfig)) -> Result<(), &'static str> {
        refused_setting(ProbeConfig::validate, change)
    }

    #[test]
    fn each_bad_setting_is_named() {
        assert_eq!(refused(|_| ()), Ok(()));
        assert_eq!(refused(|c| c.lookaheads = vec![]), Err("lookaheads"));
        assert_eq!(refused(|c| c.max_rows = 0), Err("max_rows"));
        assert_eq!(refused(|c| c.max_components = 0), Err("max_components"));
        assert_eq!(refused(|c| c.alpha = -1.0), Err("alpha"));
        assert_eq!(refused(|c| c.alpha = f64::NAN), Err("alpha"));
        assert_eq!(
            refused(|c| c.min_displacement_mm = -1.0),
            Err("min_displacement_mm")
        );
    }
}
