//! The settings of a range measurement (PROTOCOL.md section 4): lookaheads,
//! rollout horizons (one `K`, a sweep, or `K = L`), the alternatives and
//! their number, the distance inside `J`, fixed or per-lookahead windows,
//! the episode fractions, the thresholds of `P*` and the seed. The default
//! is the protocol's.

use plannable_core::distance::Distance;
use plannable_core::InvalidSetting;
use serde::Serialize;

use crate::diagnostics::{check_lookaheads, list};

/// The protocol's episode fractions where windows start (the range's and
/// action identification's).
pub const DEFAULT_FRACTIONS: [f64; 5] = [0.15, 0.35, 0.50, 0.65, 0.85];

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

/// How the alternatives to the expert are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Alternatives {
    /// Standard Gaussian, clipped to [-1, 1].
    Random,
    /// The expert's blocks plus Gaussian noise of this std, clipped.
    Perturbed {
        /// The noise std.
        sigma: f64,
    },
    /// Corpus-matched Gaussian (PROTOCOL.md section 7): per action
    /// dimension, the mean and std of the recorded actions of the cache's
    /// training split, not clipped (real-robot actions are not in [-1, 1]).
    GaussianMatched,
}

/// Twenty-episode sweeps across seeds (PROTOCOL.md section 7): each seed
/// draws `episodes` of the demonstrations (without replacement) and its own
/// alternatives; curves are the mean of the sweeps' curves.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sweeps {
    /// Episodes per sweep.
    pub episodes: usize,
    /// One sweep per seed.
    pub seeds: Vec<u64>,
}

/// `5` or `5,10,20`, or `matched`, as the command line gives them.
impl std::fmt::Display for Horizons {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Horizons::List(ks) => f.write_str(&list(ks)),
            Horizons::Matched => f.write_str("matched"),
        }
    }
}

/// `random` or `perturbed:0.25`, as tables and the command line name them.
impl std::fmt::Display for Alternatives {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Alternatives::Random => f.write_str("random"),
            Alternatives::Perturbed { sigma } => write!(f, "perturbed:{sigma}"),
            Alternatives::GaussianMatched => f.write_str("gaussian-matched"),
        }
    }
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
    /// The seed of the alternatives (each sweep's own seed under `sweeps`).
    pub seed: u64,
    /// Average sweeps of a few episodes across seeds instead of measuring
    /// every episode once.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweeps: Option<Sweeps>,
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
            fractions: DEFAULT_FRACTIONS.to_vec(),
            thresholds: vec![5.0, 10.0, 20.0],
            seed: 0,
            sweeps: None,
        }
    }
}

impl RangeConfig {
    /// Checks that the settings make a measurement; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        check_lookaheads(&self.lookaheads, "1,2,3,5,10,20")?;
        if matches!(&self.horizons, Horizons::List(k) if k.is_empty() || k.contains(&0)) {
            return Err(InvalidSetting::new(
                "horizons",
                "must list positive rollout horizons, e.g. 5 or 5,10,20",
            ));
        }
        if let Alternatives::Perturbed { sigma } = self.alternatives {
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(InvalidSetting::new(
                    "alternatives",
                    format!("{} needs a noise std SIGMA > 0", self.alternatives),
                ));
            }
        }
        if self.candidates == 0 {
            return Err(InvalidSetting::new(
                "candidates",
                "must be at least 1: the expert is ranked against alternatives",
            ));
        }
        if let Some(bad) = self
            .thresholds
            .iter()
            .find(|t| !(**t > 0.0 && **t <= 100.0))
        {
            return Err(InvalidSetting::new(
                "thresholds",
                format!("{bad} is not a percentile in (0, 100]"),
            ));
        }
        if let Some(sweeps) = &self.sweeps {
            if sweeps.episodes == 0 || sweeps.seeds.is_empty() {
                return Err(InvalidSetting::new(
                    "episodes",
                    "sweeps need at least one episode and one seed, e.g. --episodes 20 --seeds 0,1,2",
                ));
            }
        }
        if self.thresholds.is_empty() {
            return Err(InvalidSetting::new(
                "thresholds",
                "must list at least one threshold",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::refused_setting;

    /// The setting `change` makes the protocol's settings refuse.
    fn refused(change: impl FnOnce(&mut RangeConfig)) -> Result<(), &'static str> {
        refused_setting(RangeConfig::validate, change)
    }

    #[test]
    fn the_protocol_is_valid_and_each_bad_setting_is_named() {
        assert_eq!(refused(|_| ()), Ok(()));
        assert_eq!(refused(|c| c.horizons = Horizons::Matched), Ok(()));
        assert_eq!(refused(|c| c.lookaheads = vec![]), Err("lookaheads"));
        assert_eq!(refused(|c| c.lookaheads = vec![1, 0]), Err("lookaheads"));
        assert_eq!(
            refused(|c| c.horizons = Horizons::List(vec![0])),
            Err("horizons")
        );
        assert_eq!(
            refused(|c| c.horizons = Horizons::List(vec![])),
            Err("horizons")
        );
        assert_eq!(refused(|c| c.candidates = 0), Err("candidates"));
        assert_eq!(
            refused(|c| c.alternatives = Alternatives::Perturbed { sigma: 0.0 }),
            Err("alternatives")
        );
        assert_eq!(refused(|c| c.thresholds = vec![]), Err("thresholds"));
        let sweeps = |episodes, seeds: &[u64]| {
            Some(Sweeps {
                episodes,
                seeds: seeds.to_vec(),
            })
        };
        assert_eq!(refused(|c| c.sweeps = sweeps(20, &[0, 1, 2])), Ok(()));
        assert_eq!(refused(|c| c.sweeps = sweeps(0, &[0])), Err("episodes"));
        assert_eq!(refused(|c| c.sweeps = sweeps(20, &[])), Err("episodes"));
    }

    #[test]
    fn thresholds_must_be_percentiles() {
        let with = |thresholds: Vec<f64>| RangeConfig {
            thresholds,
            ..RangeConfig::default()
        };
        assert!(with(vec![5.0, 10.0, 100.0]).validate().is_ok());
        for bad in [0.0, -1.0, 100.5, f64::NAN] {
            let e = with(vec![10.0, bad]).validate().unwrap_err();
            assert_eq!(e.setting, "thresholds");
            assert!(e.reason.contains("(0, 100]"), "{e}");
        }
    }

    #[test]
    fn settings_are_written_as_the_command_line_gives_them() {
        assert_eq!(Alternatives::Random.to_string(), "random");
        assert_eq!(
            Alternatives::Perturbed { sigma: 0.25 }.to_string(),
            "perturbed:0.25"
        );
        assert_eq!(
            Alternatives::GaussianMatched.to_string(),
            "gaussian-matched"
        );
        assert_eq!(Horizons::List(vec![5, 10]).to_string(), "5,10");
        assert_eq!(Horizons::Matched.to_string(), "matched");
    }
}
