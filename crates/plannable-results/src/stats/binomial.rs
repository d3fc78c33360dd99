//! The exact two-sided binomial test, shared by the McNemar and sign tests.
//!
//! Probabilities are computed without logarithms or `lgamma`: each binomial
//! probability is a product of the factors `(n - i) / (i + 1)` and of powers of
//! `p` and `1 - p`, carried as a mantissa with a separate binary exponent so
//! that nothing underflows on the way (`0.5^n` is an exact exponent shift).
//! Tail sums are taken relative to their largest term. For `n` up to several
//! thousand the result agrees with scipy to about `1e-13` relative.

use super::StatsError;

/// The exact two-sided p-value of observing `k` successes in `n` trials under
/// a binomial null with success probability `p`; `p = 0.5` is the case used
/// by the McNemar and sign tests.
///
/// The convention is scipy's `scipy.stats.binomtest(k, n, p).pvalue` (two-sided):
/// the probability, under the null, of every outcome whose probability is no
/// larger than that of `k` (with a relative tolerance of `1e-7`), capped at 1.
/// For `p = 0.5` this is exactly `min(1, 2 · P(X <= min(k, n - k)))`, and it is
/// 1 when `k = n / 2` (in particular for `n = 0`).
///
/// Errors if `k > n` or if `p` is not in `[0, 1]`.
pub fn binomial_two_sided_p(k: u64, n: u64, p: f64) -> Result<f64, StatsError> {
    if !(0.0..=1.0).contains(&p) {
        return Err(StatsError::ProbabilityOutOfRange(p));
    }
    if k > n {
        return Err(StatsError::SuccessesExceedTrials { successes: k, n });
    }
    Ok(two_sided(k, n, p))
}

/// The two-sided p-value at `p = 0.5`: `min(1, 2 · P(X <= min(k, n - k)))`,
/// 1 when `k = n / 2` (in particular for `n = 0`). Requires `k <= n`.
pub(crate) fn two_sided_half(k: u64, n: u64) -> f64 {
    debug_assert!(k <= n);
    let m = k.min(n - k);
    if 2 * m == n {
        return 1.0;
    }
    (2.0 * lower_tail(m, n, 0.5)).min(1.0)
}

/// scipy's relative tolerance for "no more probable than the observed count".
const RERR: f64 = 1.0 + 1e-7;

fn two_sided(k: u64, n: u64, p: f64) -> f64 {
    if p == 0.5 {
        two_sided_half(k, n)
    } else {
        two_sided_general(k, n, p)
    }
}

/// scipy's two-sided definition for any `p` in `[0, 1]`.
fn two_sided_general(k: u64, n: u64, p: f64) -> f64 {
    if p == 0.0 {
        return if k == 0 { 1.0 } else { 0.0 };
    }
    if p == 1.0 {
        return if k == n { 1.0 } else { 0.0 };
    }
    let np = p * n as f64;
    let kf = k as f64;
    if kf == np {
        return 1.0;
    }
    let d = pmf(k, n, p);
    let no_more_probable = |j: u64| pmf(j, n, p).ratio(d) <= RERR;
    let total = if kf < np {
        // The other tail: outcomes in [ceil(np), n], where the probability
        // decreases, from the first one no more probable than k.
        let lo = (np.ceil() as u64).min(n);
        let other = first_true(lo, n, no_more_probable).map_or(0.0, |j| upper_tail(j, n, p));
        lower_tail(k, n, p) + other
    } else {
        // The other tail: outcomes in [0, floor(np)], where the probability
        // increases, up to the last one no more probable than k.
        let hi = (np.floor() as u64).min(n);
        let other = match first_true(0, hi, |j| !no_more_probable(j)) {
            Some(0) => 0.0,
            Some(j) => lower_tail(j - 1, n, p),
            None => lower_tail(hi, n, p),
        };
        upper_tail(k, n, p) + other
    };
    total.min(1.0)
}

/// The smallest `j` in `[lo, hi]` with `pred(j)`, for a predicate that is
/// false then true over that range; `None` if it is never true.
fn first_true(mut lo: u64, hi: u64, pred: impl Fn(u64) -> bool) -> Option<u64> {
    if lo > hi || !pred(hi) {
        return None;
    }
    let mut hi = hi;
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    Some(lo)
}

/// `P(X <= k)` for `X ~ Binomial(n, p)`, valid when `k` is at or below the
/// mode (so the terms decrease from `k` downwards).
fn lower_tail(k: u64, n: u64, p: f64) -> f64 {
    let r = (1.0 - p) / p;
    // Terms relative to P(X = k): w(j - 1) = w(j) * j / (n - j + 1) * q / p.
    let ratios = (1..=k).rev().map(|j| j as f64 / (n - j + 1) as f64 * r);
    pmf(k, n, p).times(relative_sum(ratios))
}

/// `P(X >= k)` for `X ~ Binomial(n, p)`, valid when `k` is at or above the
/// mode (so the terms decrease from `k` upwards).
fn upper_tail(k: u64, n: u64, p: f64) -> f64 {
    let r = p / (1.0 - p);
    // Terms relative to P(X = k): w(j + 1) = w(j) * (n - j) / (j + 1) * p / q.
    let ratios = (k..n).map(|j| (n - j) as f64 / (j + 1) as f64 * r);
    pmf(k, n, p).times(relative_sum(ratios))
}

/// A tail's sum relative to its first term, `1 + w1 + w2 + ...`, from the
/// ratios of each term to the one before (decreasing away from the mode).
fn relative_sum(ratios: impl Iterator<Item = f64>) -> f64 {
    let mut w = 1.0f64;
    let mut s = 1.0f64;
    for ratio in ratios {
        w *= ratio;
        if w == 0.0 {
            break;
        }
        s += w;
        // Later ratios are smaller still, so the rest is at most a geometric
        // series with this ratio.
        if ratio < 1.0 && w * ratio / (1.0 - ratio) < s * 1e-18 {
            break;
        }
    }
    s
}

/// `P(X = j)` for `X ~ Binomial(n, p)`, `0 < p < 1`, as a scaled number.
fn pmf(j: u64, n: u64, p: f64) -> Scaled {
    let c = binomial_coefficient(n, j);
    if p == 0.5 {
        return Scaled {
            m: c.m,
            e: c.e - n as i64,
        };
    }
    c.mul(Scaled::powi(p, j)).mul(Scaled::powi(1.0 - p, n - j))
}

/// `C(n, j)` as a scaled number.
fn binomial_coefficient(n: u64, j: u64) -> Scaled {
    let j = j.min(n - j);
    let mut acc = Scaled::ONE;
    for i in 0..j {
        acc = acc.mul_f64((n - i) as f64 / (i + 1) as f64);
    }
    acc
}

/// A positive number `m · 2^e` with `m` in `[0.5, 1)` (or zero), so products
/// of many small factors neither underflow nor overflow.
#[derive(Debug, Clone, Copy)]
struct Scaled {
    m: f64,
    e: i64,
}

impl Scaled {
    const ONE: Scaled = Scaled { m: 0.5, e: 1 };

    /// Normalises `m · 2^e` for a finite, non-negative `m`.
    fn new(m: f64, e: i64) -> Scaled {
        debug_assert!(m.is_finite() && m >= 0.0);
        if m == 0.0 {
            return Scaled { m: 0.0, e: 0 };
        }
        let bits = m.to_bits();
        let biased = ((bits >> 52) & 0x7ff) as i64;
        if biased == 0 {
            // Subnormal: bring it into the normal range first (exact).
            return Scaled::new(m * pow2(64), e - 64);
        }
        let mantissa = f64::from_bits((bits & !(0x7ff_u64 << 52)) | (1022_u64 << 52));
        Scaled {
            m: mantissa,
            e: e + biased - 1022,
        }
    }

    fn mul_f64(self, x: f64) -> Scaled {
        Scaled::new(self.m * x, self.e)
    }

    fn mul(self, other: Scaled) -> Scaled {
        Scaled::new(self.m * other.m, self.e + other.e)
    }

    /// `x^k` for `0 < x < 1`, by repeated squaring.
    fn powi(x: f64, mut k: u64) -> Scaled {
        let mut result = Scaled::ONE;
        let mut base = Scaled::new(x, 0);
        while k > 0 {
            if k & 1 == 1 {
                result = result.mul(base);
            }
            k >>= 1;
            if k > 0 {
                base = base.mul(base);
            }
        }
        result
    }

    /// `self · s` as an ordinary float (0 where it underflows).
    fn times(self, s: f64) -> f64 {
        let x = Scaled::new(self.m * s, self.e);
        ldexp(x.m, x.e)
    }

    /// `self / other` as an ordinary float (saturating to 0 or infinity).
    fn ratio(self, other: Scaled) -> f64 {
        ldexp(self.m / other.m, self.e - other.e)
    }
}

/// `2^e` for `e` in `[-1022, 1023]`, exactly.
fn pow2(e: i64) -> f64 {
    debug_assert!((-1022..=1023).contains(&e));
    f64::from_bits(((e + 1023) as u64) << 52)
}

/// `x · 2^e` for `x` in about `[0.25, 2]`, rounded once.
fn ldexp(mut x: f64, mut e: i64) -> f64 {
    if x == 0.0 || e < -1200 {
        return 0.0;
    }
    if e > 1200 {
        return f64::INFINITY;
    }
    while e > 1000 {
        x *= pow2(1000);
        e -= 1000;
    }
    while e < -1000 {
        x *= pow2(-1000);
        e += 1000;
    }
    x * pow2(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exact two-sided p at p = 0.5 by brute force over exact integers
    /// (n small enough for u128 binomial coefficients).
    fn brute_half(k: u64, n: u64) -> f64 {
        let c = |j: u64| -> u128 {
            let mut acc: u128 = 1;
            for i in 0..j {
                acc = acc * (n - i) as u128 / (i + 1) as u128;
            }
            acc
        };
        let m = k.min(n - k);
        let tail: u128 = (0..=m).map(c).sum();
        (2.0 * tail as f64 / 2f64.powi(n as i32)).min(1.0)
    }

    /// `got(k, n)` is within `tolerance` of `want(k, n)`, relative to
    /// `want`, for every `k <= n` of each of `ns`.
    fn agree(
        ns: impl IntoIterator<Item = u64>,
        tolerance: f64,
        got: impl Fn(u64, u64) -> f64,
        want: impl Fn(u64, u64) -> f64,
    ) {
        for n in ns {
            for k in 0..=n {
                let (got, want) = (got(k, n), want(k, n));
                assert!(
                    (got - want).abs() <= tolerance * want,
                    "k={k} n={n}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn half_matches_exact_integers() {
        let p = |k, n| binomial_two_sided_p(k, n, 0.5).unwrap();
        agree(0..=100, 1e-14, p, brute_half);
    }

    #[test]
    fn general_p_at_half_agrees_with_the_shortcut() {
        // Run the general branch (not the p = 0.5 shortcut) with p = 0.5.
        let general = |k, n| two_sided_general(k, n, 0.5);
        agree([1, 2, 7, 30, 101, 1000], 1e-13, general, two_sided_half);
    }

    #[test]
    fn probabilities_sum_to_one() {
        for (n, p) in [(10u64, 0.3), (1000, 0.5), (2500, 0.07), (3000, 0.9)] {
            let s: f64 = (0..=n).map(|j| pmf(j, n, p).times(1.0)).sum();
            assert!((s - 1.0).abs() < 1e-12, "n={n} p={p}: {s}");
        }
    }

    #[test]
    fn degenerate_p() {
        assert_eq!(binomial_two_sided_p(0, 5, 0.0), Ok(1.0));
        assert_eq!(binomial_two_sided_p(1, 5, 0.0), Ok(0.0));
        assert_eq!(binomial_two_sided_p(5, 5, 1.0), Ok(1.0));
        assert_eq!(binomial_two_sided_p(4, 5, 1.0), Ok(0.0));
        assert_eq!(binomial_two_sided_p(0, 0, 0.5), Ok(1.0));
        assert_eq!(binomial_two_sided_p(0, 0, 0.3), Ok(1.0));
    }

    #[test]
    fn bad_input() {
        assert!(matches!(
            binomial_two_sided_p(0, 5, 1.5),
            Err(StatsError::ProbabilityOutOfRange(_))
        ));
        assert!(matches!(
            binomial_two_sided_p(0, 5, f64::NAN),
            Err(StatsError::ProbabilityOutOfRange(_))
        ));
        assert_eq!(
            binomial_two_sided_p(6, 5, 0.5),
            Err(StatsError::SuccessesExceedTrials { successes: 6, n: 5 })
        );
    }

    #[test]
    fn huge_n_underflows_gracefully() {
        assert_eq!(binomial_two_sided_p(0, 5000, 0.5), Ok(0.0));
        let p = binomial_two_sided_p(2400, 5000, 0.5).unwrap();
        assert!(p > 0.0 && p < 1.0);
    }
}
