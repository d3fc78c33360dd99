//! The exact two-sided McNemar test on paired episodes.

use serde::{Deserialize, Serialize};

use super::binomial::two_sided_half;
use super::StatsError;

/// The outcome of [`mcnemar_exact`] over `(baseline, treatment)` episode pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McNemar {
    /// Pairs the baseline failed and the treatment solved, `(false, true)`.
    pub gains: u64,
    /// Pairs the baseline solved and the treatment failed, `(true, false)`.
    pub losses: u64,
    /// Pairs both solved, `(true, true)`.
    pub ties_both_success: u64,
    /// Pairs both failed, `(false, false)`.
    pub ties_both_fail: u64,
    /// The exact two-sided p-value: the binomial test of `gains` out of
    /// `gains + losses` discordant pairs at probability 0.5; 1 when there is
    /// no discordant pair.
    pub p_value: f64,
}

impl McNemar {
    /// All pairs counted, `gains + losses + ties_both_success + ties_both_fail`.
    pub fn pairs(&self) -> u64 {
        self.gains + self.losses + self.ties_both_success + self.ties_both_fail
    }

    /// The discordant pairs, `gains + losses`.
    pub fn discordant(&self) -> u64 {
        self.gains + self.losses
    }
}

/// The exact two-sided McNemar test of paired episodes (same task, same
/// episode seed).
///
/// Each pair is `(baseline, treatment)`, `true` meaning the episode succeeded.
/// A *gain* (for the treatment over the baseline) is `(false, true)`, a *loss*
/// is `(true, false)`; concordant pairs are ties and do not enter the test.
/// The p-value is `min(1, 2 · P(X <= min(gains, losses)))` for
/// `X ~ Binomial(gains + losses, 0.5)` — the convention of
/// `statsmodels.stats.contingency_tables.mcnemar(table, exact=True)` and of
/// `scipy.stats.binomtest(gains, gains + losses, 0.5).pvalue` — and 1 when
/// there are no discordant pairs. The test is symmetric: swapping baseline
/// and treatment swaps gains and losses and keeps the p-value.
///
/// Errors if `pairs` is empty (a comparison over no shared episodes is almost
/// always a mismatch of outcome files, not a result).
pub fn mcnemar_exact(pairs: &[(bool, bool)]) -> Result<McNemar, StatsError> {
    if pairs.is_empty() {
        return Err(StatsError::NoPairs);
    }
    let count = |pair: (bool, bool)| pairs.iter().filter(|&&p| p == pair).count() as u64;
    let (gains, losses) = (count((false, true)), count((true, false)));
    Ok(McNemar {
        gains,
        losses,
        ties_both_success: count((true, true)),
        ties_both_fail: count((false, false)),
        // 1 without a discordant pair: `two_sided_half(0, 0)`.
        p_value: two_sided_half(gains, gains + losses),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_follow_the_direction_convention() {
        // One gain (baseline fails, treatment succeeds), three losses.
        let pairs = [
            (false, true),
            (true, false),
            (true, false),
            (true, false),
            (true, true),
            (false, false),
            (false, false),
        ];
        let m = mcnemar_exact(&pairs).unwrap();
        assert_eq!(m.gains, 1);
        assert_eq!(m.losses, 3);
        assert_eq!(m.ties_both_success, 1);
        assert_eq!(m.ties_both_fail, 2);
        assert_eq!(m.pairs(), 7);
        assert_eq!(m.discordant(), 4);
        // 2 * P(X <= 1), X ~ Bin(4, 1/2) = 2 * 5/16.
        assert!((m.p_value - 0.625).abs() < 1e-15);

        let swapped: Vec<_> = pairs.iter().map(|&(a, b)| (b, a)).collect();
        let s = mcnemar_exact(&swapped).unwrap();
        assert_eq!((s.gains, s.losses), (3, 1));
        assert_eq!(s.p_value, m.p_value);
    }

    #[test]
    fn no_discordant_pairs_gives_one() {
        let m = mcnemar_exact(&[(true, true), (false, false)]).unwrap();
        assert_eq!((m.gains, m.losses, m.p_value), (0, 0, 1.0));
    }

    #[test]
    fn empty_is_an_error() {
        assert_eq!(mcnemar_exact(&[]), Err(StatsError::NoPairs));
    }
}
