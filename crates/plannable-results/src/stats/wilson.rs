//! Success rates with Wilson score intervals over episodes.
//!
//! The interval is the Wilson score interval *without* continuity correction
//! (Newcombe 1998, method 3), the same as
//! `scipy.stats.binomtest(k, n).proportion_ci(method='wilson')`.

use serde::{Deserialize, Serialize};

use super::StatsError;

/// The standard normal quantile for a two-sided 95% interval,
/// `scipy.special.ndtri(0.975)`.
pub const Z_95: f64 = 1.959963984540054;

/// The Wilson score interval `(lower, upper)` for `successes` out of `n`
/// episodes at normal quantile `z` (for example [`Z_95`]).
///
/// Computed as `center ± delta` with `center = (2np + z²) / (2(n + z²))` and
/// `delta = z / (2(n + z²)) · sqrt(4npq + z²)`, `p = successes / n`,
/// `q = 1 - p`. The bounds are clamped to `[0, 1]`; with no successes the
/// lower bound is exactly 0 and with all successes the upper bound is
/// exactly 1 (as in scipy).
///
/// With `n = 0` nothing is known and the interval is the whole range
/// `(0.0, 1.0)`; this is a convention, not an error, so that a table with an
/// empty cell still renders. Use [`SuccessRate::from_counts`] where an empty
/// set of episodes should be rejected.
///
/// # Panics
///
/// If `successes > n`, or if `z` is negative or not finite: those are
/// programming errors (counts come from the outcome files), not user input.
/// [`SuccessRate::from_counts`] reports a bad count as an error instead.
pub fn wilson_interval(successes: u64, n: u64, z: f64) -> (f64, f64) {
    assert!(
        successes <= n,
        "wilson_interval: the success count {successes} exceeds the number of trials {n}"
    );
    assert!(
        z.is_finite() && z >= 0.0,
        "wilson_interval: the normal quantile z must be finite and non-negative, got {z}"
    );
    if n == 0 {
        return (0.0, 1.0);
    }
    let nf = n as f64;
    let p = successes as f64 / nf;
    let q = 1.0 - p;
    let z2 = z * z;
    let denom = 2.0 * (nf + z2);
    let center = (2.0 * nf * p + z2) / denom;
    let delta = z / denom * (4.0 * nf * p * q + z2).sqrt();
    let lower = if successes == 0 { 0.0 } else { center - delta };
    let upper = if successes == n { 1.0 } else { center + delta };
    (lower.clamp(0.0, 1.0), upper.clamp(0.0, 1.0))
}

/// The Wilson 95% interval: [`wilson_interval`] with `z = `[`Z_95`].
///
/// # Panics
///
/// If `successes > n` (see [`wilson_interval`]).
pub fn wilson_interval_95(successes: u64, n: u64) -> (f64, f64) {
    wilson_interval(successes, n, Z_95)
}

/// A success rate over episodes with its Wilson 95% interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessRate {
    /// Episodes that succeeded.
    pub successes: u64,
    /// Episodes run.
    pub episodes: u64,
    /// `successes / episodes`.
    pub rate: f64,
    /// Lower bound of the Wilson 95% interval.
    pub lower: f64,
    /// Upper bound of the Wilson 95% interval.
    pub upper: f64,
}

impl SuccessRate {
    /// The success rate of `successes` out of `episodes`, with its Wilson 95%
    /// interval. Errors if there are no episodes or more successes than
    /// episodes.
    pub fn from_counts(successes: u64, episodes: u64) -> Result<Self, StatsError> {
        if episodes == 0 {
            return Err(StatsError::NoEpisodes);
        }
        if successes > episodes {
            return Err(StatsError::SuccessesExceedTrials {
                successes,
                n: episodes,
            });
        }
        let (lower, upper) = wilson_interval_95(successes, episodes);
        Ok(SuccessRate {
            successes,
            episodes,
            rate: successes as f64 / episodes as f64,
            lower,
            upper,
        })
    }

    /// The success rate of a list of episode outcomes (`true` = success).
    /// Errors if the list is empty.
    pub fn from_outcomes(outcomes: &[bool]) -> Result<Self, StatsError> {
        let successes = outcomes.iter().filter(|&&s| s).count() as u64;
        Self::from_counts(successes, outcomes.len() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_is_whole_range() {
        assert_eq!(wilson_interval_95(0, 0), (0.0, 1.0));
        assert_eq!(wilson_interval(0, 0, 3.0), (0.0, 1.0));
    }

    #[test]
    fn zero_z_collapses_to_the_rate() {
        let (lo, hi) = wilson_interval(3, 10, 0.0);
        assert!((lo - 0.3).abs() < 1e-15 && (hi - 0.3).abs() < 1e-15);
    }

    #[test]
    fn bounds_are_ordered_and_contain_the_rate() {
        for n in 1..60u64 {
            for k in 0..=n {
                let (lo, hi) = wilson_interval_95(k, n);
                let p = k as f64 / n as f64;
                assert!(0.0 <= lo && lo <= p && p <= hi && hi <= 1.0, "{k}/{n}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "exceeds")]
    fn too_many_successes_panics() {
        wilson_interval_95(5, 4);
    }

    #[test]
    fn success_rate_checks_input() {
        assert_eq!(SuccessRate::from_counts(1, 0), Err(StatsError::NoEpisodes));
        assert_eq!(
            SuccessRate::from_counts(5, 4),
            Err(StatsError::SuccessesExceedTrials { successes: 5, n: 4 })
        );
        assert_eq!(SuccessRate::from_outcomes(&[]), Err(StatsError::NoEpisodes));
        let r = SuccessRate::from_outcomes(&[true, false, true, true]).unwrap();
        assert_eq!((r.successes, r.episodes), (3, 4));
        assert_eq!(r.rate, 0.75);
        assert_eq!((r.lower, r.upper), wilson_interval_95(3, 4));
    }
}
