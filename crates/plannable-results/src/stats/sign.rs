//! The exact two-sided sign test over matched conditions.

use serde::{Deserialize, Serialize};

use super::binomial::two_sided_half;
use super::StatsError;

/// The outcome of [`sign_test`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SignTest {
    /// Differences above zero (the treatment did better).
    pub positive: u64,
    /// Differences below zero (the treatment did worse).
    pub negative: u64,
    /// Differences exactly zero (`0.0` or `-0.0`), excluded from the test.
    pub ties: u64,
    /// The exact two-sided p-value: the binomial test of `positive` out of
    /// `positive + negative` at probability 0.5; 1 when every difference is a
    /// tie.
    pub p_value: f64,
}

/// The exact two-sided sign test over matched conditions, ties excluded.
///
/// Each difference is *treatment minus baseline* for one matched condition
/// (for example one task's success rate under the two conditions), so a
/// positive difference favours the treatment. Zero differences are ties and
/// are dropped; the p-value is `min(1, 2 · P(X <= min(positive, negative)))`
/// for `X ~ Binomial(positive + negative, 0.5)` (scipy's
/// `binomtest(positive, positive + negative, 0.5).pvalue`), and 1 when no
/// difference is non-zero. Infinite differences count by their sign.
///
/// Errors if `differences` is empty or contains a NaN.
pub fn sign_test(differences: &[f64]) -> Result<SignTest, StatsError> {
    if differences.is_empty() {
        return Err(StatsError::NoDifferences);
    }
    let (mut positive, mut negative, mut ties) = (0, 0, 0);
    for (index, &d) in differences.iter().enumerate() {
        if d.is_nan() {
            return Err(StatsError::NanDifference { index });
        }
        if d > 0.0 {
            positive += 1;
        } else if d < 0.0 {
            negative += 1;
        } else {
            ties += 1;
        }
    }
    Ok(SignTest {
        positive,
        negative,
        ties,
        // 1 when every difference is a tie: `two_sided_half(0, 0)`.
        p_value: two_sided_half(positive, positive + negative),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_signs_and_ties() {
        let t = sign_test(&[0.1, -0.2, 0.0, -0.0, 0.3, f64::INFINITY]).unwrap();
        assert_eq!((t.positive, t.negative, t.ties), (3, 1, 2));
        // 2 * P(X <= 1), X ~ Bin(4, 1/2).
        assert!((t.p_value - 0.625).abs() < 1e-15);
    }

    #[test]
    fn all_ties_gives_one() {
        let t = sign_test(&[0.0, 0.0]).unwrap();
        assert_eq!((t.positive, t.negative, t.ties, t.p_value), (0, 0, 2, 1.0));
    }

    #[test]
    fn bad_input() {
        assert_eq!(sign_test(&[]), Err(StatsError::NoDifferences));
        assert_eq!(
            sign_test(&[1.0, f64::NAN]),
            Err(StatsError::NanDifference { index: 1 })
        );
    }
}
