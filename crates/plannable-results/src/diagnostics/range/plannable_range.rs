//! The plannable range `P*` of a curve at a threshold (PROTOCOL.md section
//! 4): the largest tested lookahead whose percentile is at most the
//! threshold, right-censored when it is the farthest one tested.

use serde::Serialize;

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
}
