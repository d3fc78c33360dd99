//! From windows to curves (PROTOCOL.md section 4): average within a task,
//! then give every task equal weight; the plannable range `P*` at a
//! threshold, right-censored when the farthest tested lookahead passes.

use serde::Serialize;
use std::collections::BTreeMap;

/// The plannable range at one threshold.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlannableRange {
    /// The percentile threshold (in (0, 100]).
    pub threshold: f64,
    /// The largest tested lookahead whose percentile is at most the
    /// threshold, or 0 if none.
    pub lookahead: usize,
    /// Whether that lookahead is the largest one measured: the true range
    /// may be longer (report as `>= L`).
    pub censored: bool,
}

impl PlannableRange {
    /// `12`, `>= 20` or `0`.
    pub fn label(&self) -> String {
        if self.censored {
            format!(">= {}", self.lookahead)
        } else {
            self.lookahead.to_string()
        }
    }
}

/// `P*` of a curve of `(lookahead, percentile)` points in increasing
/// lookahead (points without windows left out). The curve is taken as it
/// is: a non-monotone curve's `P*` is its largest passing lookahead, even
/// past a failing one.
pub fn plannable_range(curve: &[(usize, f64)], threshold: f64) -> PlannableRange {
    let passing = curve
        .iter()
        .filter(|(_, q)| *q <= threshold)
        .map(|(l, _)| *l)
        .max();
    let farthest = curve.iter().map(|(l, _)| *l).max();
    match passing {
        Some(lookahead) => PlannableRange {
            threshold,
            lookahead,
            censored: Some(lookahead) == farthest,
        },
        None => PlannableRange {
            threshold,
            lookahead: 0,
            censored: false,
        },
    }
}

/// Checks thresholds: each in (0, 100].
pub fn check_thresholds(thresholds: &[f64]) -> Result<(), String> {
    match thresholds.iter().find(|t| !(**t > 0.0 && **t <= 100.0)) {
        Some(bad) => Err(format!(
            "--thresholds: each threshold must be a percentile in (0, 100], got {bad}"
        )),
        None if thresholds.is_empty() => Err("--thresholds: give at least one threshold".into()),
        None => Ok(()),
    }
}

/// Mean of `values` by key, then the equal-weight mean over keys: returns
/// `(per key mean, count per key, mean over keys)`.
pub fn task_weighted_mean<'a>(
    values: impl IntoIterator<Item = (&'a str, f64)>,
) -> (BTreeMap<String, f64>, BTreeMap<String, usize>, Option<f64>) {
    let mut sums: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for (task, v) in values {
        let e = sums.entry(task.to_string()).or_default();
        e.0 += v;
        e.1 += 1;
    }
    let means: BTreeMap<String, f64> = sums
        .iter()
        .map(|(t, (s, n))| (t.clone(), s / *n as f64))
        .collect();
    let counts = sums.iter().map(|(t, (_, n))| (t.clone(), *n)).collect();
    let overall = (!means.is_empty()).then(|| means.values().sum::<f64>() / means.len() as f64);
    (means, counts, overall)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_is_the_largest_passing_lookahead() {
        let curve = [
            (1, 2.0),
            (2, 4.0),
            (3, 8.0),
            (5, 12.0),
            (10, 30.0),
            (20, 45.0),
        ];
        assert_eq!(plannable_range(&curve, 10.0).label(), "3");
        assert_eq!(plannable_range(&curve, 5.0).label(), "2");
        assert_eq!(plannable_range(&curve, 20.0).label(), "5");
        // At the threshold passes (at most).
        assert_eq!(plannable_range(&curve, 8.0).lookahead, 3);
    }

    #[test]
    fn none_passing_gives_zero_and_all_passing_is_censored() {
        let bad = [(1, 30.0), (2, 40.0)];
        assert_eq!(
            plannable_range(&bad, 10.0),
            PlannableRange {
                threshold: 10.0,
                lookahead: 0,
                censored: false
            }
        );
        let good = [(1, 0.0), (5, 1.0), (20, 3.0)];
        let r = plannable_range(&good, 10.0);
        assert_eq!(
            (r.lookahead, r.censored, r.label()),
            (20, true, ">= 20".to_string())
        );
    }

    #[test]
    fn non_monotone_curves_are_taken_as_they_are() {
        let curve = [(1, 5.0), (2, 15.0), (3, 9.0), (5, 20.0)];
        let r = plannable_range(&curve, 10.0);
        assert_eq!((r.lookahead, r.censored), (3, false));
    }

    #[test]
    fn thresholds_must_be_percentiles() {
        assert!(check_thresholds(&[5.0, 10.0, 100.0]).is_ok());
        for bad in [[0.0], [-1.0], [100.5], [f64::NAN]] {
            assert!(check_thresholds(&bad).is_err(), "{bad:?}");
        }
        assert!(check_thresholds(&[]).is_err());
    }

    #[test]
    fn tasks_get_equal_weight() {
        let values = [("a", 0.0), ("a", 0.0), ("a", 0.0), ("b", 90.0)];
        let (means, counts, overall) = task_weighted_mean(values.iter().map(|(t, v)| (*t, *v)));
        assert_eq!(means["a"], 0.0);
        assert_eq!(counts["a"], 3);
        assert_eq!(overall, Some(45.0));
    }
}
