//! Reference values computed once in Python (scipy 1.17.1, numpy 2.4.6, the
//! project virtualenv) and pasted here, so the tests need no Python.
//! Each block gives the Python that produced its numbers.

use plannable_results::stats::{
    binomial_two_sided_p, mcnemar_exact, quantile_linear, sign_test, task_bootstrap,
    wilson_interval, wilson_interval_95, SuccessRate, TaskPairs, BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED, LEVEL, Z_95,
};

fn close(got: f64, want: f64, rel: f64) -> bool {
    got == want || (got - want).abs() <= rel * want.abs().max(f64::MIN_POSITIVE)
}

#[track_caller]
fn assert_close(got: f64, want: f64, rel: f64, what: &str) {
    assert!(
        close(got, want, rel),
        "{what}: got {got:e}, want {want:e} (rel err {:e})",
        ((got - want) / want).abs()
    );
}

#[test]
fn z_95_is_the_normal_quantile() {
    // python -c "from scipy.special import ndtri; print(repr(float(ndtri(0.975))))"
    assert_eq!(Z_95, 1.959963984540054);
}

#[test]
fn wilson_matches_scipy() {
    // python -c "from scipy.stats import binomtest; ci = binomtest(k, n).proportion_ci(method='wilson'); print(repr(float(ci.low)), repr(float(ci.high)))"
    // (scipy's 'wilson' is the score interval without continuity correction,
    // confidence_level 0.95 by default)
    let cases: [(u64, u64, f64, f64); 9] = [
        (0, 10, 0.0, 0.27753279986288926),
        (3, 10, 0.10779126740630102, 0.6032218525388546),
        (10, 10, 0.7224672001371109, 1.0),
        (1, 1, 0.20654931437723745, 1.0),
        (50, 100, 0.4038315303659956, 0.5961684696340044),
        (480, 1000, 0.44917079499694124, 0.510982275342481),
        (7, 20, 0.1811918241010821, 0.5671457233147637),
        (1, 3000, 5.8843941871566355e-05, 0.001885818884304179),
        (2999, 3000, 0.9981141811156957, 0.9999411560581284),
    ];
    for (k, n, lo, hi) in cases {
        let (l, h) = wilson_interval_95(k, n);
        assert_close(l, lo, 1e-12, &format!("wilson lower {k}/{n}"));
        assert_close(h, hi, 1e-12, &format!("wilson upper {k}/{n}"));
        assert_eq!(wilson_interval(k, n, Z_95), (l, h));
        let r = SuccessRate::from_counts(k, n).unwrap();
        assert_eq!((r.lower, r.upper), (l, h));
    }
}

#[test]
fn binomial_half_matches_exact_rationals_and_scipy() {
    // Exact rational arithmetic:
    // python -c "from fractions import Fraction as F; from math import comb; k, n = 480, 1000; m = min(k, n - k); print(repr(float(F(2 * sum(comb(n, j) for j in range(m + 1)), 2**n))))"
    // and scipy agrees to 1e-14 relative on every case:
    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(480, 1000, 0.5).pvalue)))"
    // (scipy: 0.2174482932041415 for (480, 1000)).
    let cases: [(u64, u64, f64); 15] = [
        (0, 10, 0.001953125),
        (10, 10, 0.001953125),
        (3, 10, 0.34375),
        (5, 10, 1.0),
        (1, 20, 4.00543212890625e-05),
        (480, 1000, 0.21744829320414094),
        (520, 1000, 0.21744829320414094),
        (450, 1000, 0.0017305360849763176),
        (0, 1000, 1.8665272370064378e-301),
        (1000, 1000, 1.8665272370064378e-301),
        (1234, 2500, 0.5352661709465244),
        (1400, 3000, 0.0002785639610392337),
        (1499, 3000, 0.9854339014842043),
        (1500, 3000, 1.0),
        // 2 * (1 + 2000 + C(2000, 2)) / 2^2000 underflows f64 (scipy also gives 0.0).
        (2, 2000, 0.0),
    ];
    for (k, n, want) in cases {
        let got = binomial_two_sided_p(k, n, 0.5).unwrap();
        assert_close(got, want, 1e-12, &format!("binomial p ({k}, {n}, 0.5)"));
    }
}

#[test]
fn binomial_general_p_matches_exact_rationals_and_scipy() {
    // scipy's two-sided definition (outcomes no more probable than k, with a
    // 1e-7 relative tolerance), evaluated in exact rationals:
    // python -c "from fractions import Fraction as F; from math import comb; k, n, p = 700, 2500, F(0.3); pm = [comb(n, j) * p**j * (1 - p)**(n - j) for j in range(n + 1)]; print(repr(float(min(1, sum(x for x in pm if x <= pm[k] * (1 + F(1, 10**7)))))))"
    // scipy agrees to 1e-14 relative:
    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(700, 2500, 0.3).pvalue)))"
    let cases: [(u64, u64, f64, f64); 10] = [
        (3, 10, 0.3, 1.0),
        (0, 10, 0.3, 0.038839603300000004),
        (10, 10, 0.3, 5.9048999999999975e-06),
        (30, 100, 0.2, 0.016945359676785142),
        (12, 50, 0.1, 0.0032199211359099133),
        (90, 100, 0.95, 0.03410882338375026),
        (700, 2500, 0.3, 0.029091234794628922),
        (800, 2500, 0.3, 0.030719016293119024),
        (1, 1000, 0.01, 0.0011310695918519673),
        (25, 1000, 0.01, 4.202920844836745e-05),
    ];
    for (k, n, p, want) in cases {
        let got = binomial_two_sided_p(k, n, p).unwrap();
        assert_close(got, want, 1e-12, &format!("binomial p ({k}, {n}, {p})"));
    }
}

fn pairs(gains: usize, losses: usize, both_success: usize, both_fail: usize) -> Vec<(bool, bool)> {
    // Interleave so that order plays no part.
    let mut v = Vec::new();
    v.extend(std::iter::repeat_n((true, true), both_success));
    v.extend(std::iter::repeat_n((false, true), gains));
    v.extend(std::iter::repeat_n((false, false), both_fail));
    v.extend(std::iter::repeat_n((true, false), losses));
    v.reverse();
    v
}

#[test]
fn mcnemar_matches_scipy_binomtest() {
    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(losses, gains + losses, 0.5).pvalue)))"
    // (= statsmodels' mcnemar(exact=True): binomial test on the discordant pairs)
    let cases: [(usize, usize, usize, usize, f64); 4] = [
        // (gains, losses, both succeed, both fail, p)
        (9, 3, 4, 5, 0.14599609375),
        (2, 15, 10, 0, 0.002349853515625),
        (60, 40, 30, 70, 0.05688793364098089),
        (0, 0, 3, 2, 1.0),
    ];
    for (g, l, s, f, want) in cases {
        let m = mcnemar_exact(&pairs(g, l, s, f)).unwrap();
        assert_eq!(
            (m.gains, m.losses, m.ties_both_success, m.ties_both_fail),
            (g as u64, l as u64, s as u64, f as u64),
            "counts for {g}/{l}/{s}/{f}"
        );
        assert_close(m.p_value, want, 1e-12, &format!("mcnemar {g}/{l}"));
    }
}

#[test]
fn mcnemar_direction_is_pinned() {
    // (baseline, treatment): the treatment solves 9 episodes the baseline
    // failed and fails 3 the baseline solved. A swapped convention would
    // report gains = 3.
    let m = mcnemar_exact(&pairs(9, 3, 4, 5)).unwrap();
    assert_eq!((m.gains, m.losses), (9, 3));
    let only_gains = mcnemar_exact(&[(false, true); 6]).unwrap();
    assert_eq!((only_gains.gains, only_gains.losses), (6, 0));
    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(6, 6, 0.5).pvalue)))"
    assert_close(only_gains.p_value, 0.03125, 1e-15, "mcnemar 6/0");
}

#[test]
fn sign_test_matches_scipy_binomtest() {
    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(2, 9, 0.5).pvalue)))"
    let d = [
        0.2, 0.1, -0.05, 0.0, 0.0, 0.3, 0.4, 0.5, -0.1, 0.25, 0.15, -0.0,
    ];
    let t = sign_test(&d).unwrap();
    assert_eq!((t.positive, t.negative, t.ties), (7, 2, 3));
    assert_close(t.p_value, 0.1796875, 1e-15, "sign test 7/2");

    // python -c "from scipy.stats import binomtest; print(repr(float(binomtest(12, 42, 0.5).pvalue)))"
    let mut d = vec![0.5; 30];
    d.extend([-0.25; 12]);
    d.extend([0.0; 5]);
    let t = sign_test(&d).unwrap();
    assert_eq!((t.positive, t.negative, t.ties), (30, 12, 5));
    assert_close(t.p_value, 0.007915897334896727, 1e-12, "sign test 30/12");
}

#[test]
fn quantile_matches_numpy() {
    // python -c "import numpy as np; x = np.array([0.3, -1.25, 2.5, 0.0, 0.7, 0.7, -0.1, 1e-3, 4.0, -2.0, 0.55, 0.123456789, 3.3]); print([repr(float(v)) for v in np.quantile(x, [0.0, 0.025, 0.1, 0.25, 0.5, 0.7, 0.975, 1.0, (1-0.95)/2, (1+0.95)/2, 1/3])])"
    let x = [
        0.3,
        -1.25,
        2.5,
        0.0,
        0.7,
        0.7,
        -0.1,
        1e-3,
        4.0,
        -2.0,
        0.55,
        0.123456789,
        3.3,
    ];
    let cases = [
        (0.0, -2.0),
        (0.025, -1.775),
        (0.1, -1.0199999999999998),
        (0.25, 0.0),
        (0.5, 0.3),
        (0.7, 0.7),
        (0.975, 3.7899999999999996),
        (1.0, 4.0),
        ((1.0 - 0.95) / 2.0, -1.775),
        ((1.0 + 0.95) / 2.0, 3.7899999999999996),
        (1.0 / 3.0, 0.001),
    ];
    for (q, want) in cases {
        let got = quantile_linear(&x, q).unwrap();
        assert!((got - want).abs() <= 1e-15, "q={q}: {got} vs {want}");
    }
}

fn small_tasks() -> Vec<TaskPairs> {
    let (f, t) = (false, true);
    let mk = |name: &str, p: &[(bool, bool)]| TaskPairs {
        task: name.to_string(),
        pairs: p.to_vec(),
    };
    // (treatment - baseline successes, pairs) = (2,3) (-1,5) (1,2) (-1,6) (3,4)
    vec![
        mk("t0", &[(f, t), (f, t), (t, t)]),
        mk("t1", &[(t, f), (f, f), (t, t), (f, t), (t, f)]),
        mk("t2", &[(f, t), (f, f)]),
        mk("t3", &[(t, f), (t, f), (f, f), (f, f), (t, t), (f, t)]),
        mk("t4", &[(f, t), (f, t), (f, t), (t, t)]),
    ]
}

#[test]
fn bootstrap_matches_numpy_on_the_same_indices() {
    // INDICES = the 20 resamples of `task_bootstrap(.., 20, 0, ..)`, pinned in
    // `INDICES_5_TASKS_SEED_0` in src/stats/bootstrap.rs:
    // python -c "import numpy as np; I = np.array(INDICES); D = np.array([2, -1, 1, -1, 3]); N = np.array([3, 5, 2, 6, 4]); print([repr(float(v)) for v in np.quantile(D[I].sum(1) / N[I].sum(1), [(1-0.95)/2, (1+0.95)/2])])"
    let r = task_bootstrap(&small_tasks(), 20, 0, 0.95).unwrap();
    assert_eq!(r.mean_difference, 0.2); // 4 / 20
    assert_close(r.lower, -0.02624999999999998, 1e-14, "lower 95");
    assert_close(r.upper, 0.6476715686274509, 1e-14, "upper 95");
    // Same with [(1-0.9)/2, (1+0.9)/2].
    let r = task_bootstrap(&small_tasks(), 20, 0, 0.9).unwrap();
    assert_close(r.lower, -0.0025000000000000135, 1e-12, "lower 90");
    assert_close(r.upper, 0.5894607843137256, 1e-14, "upper 90");
}

#[test]
fn bootstrap_protocol_defaults_match_numpy() {
    // Twelve unbalanced tasks; task i has 3 + (7i mod 9) pairs, pair j being
    // (baseline, treatment) = ((3i + 5j) mod 7 < 3, (5i + 2j + ij) mod 11 < 5).
    // INDICES = the 10,000 resamples of 12 tasks the bootstrap draws (seed 0):
    // python -c "import numpy as np; I = np.array(INDICES); D = np.array([2, 0, 1, 0, 0, 0, -1, 1, 0, 2, 0, 2]); N = np.array([3, 10, 8, 6, 4, 11, 9, 7, 5, 3, 10, 8]); print(repr(float(D.sum() / N.sum())), [repr(float(v)) for v in np.quantile(D[I].sum(1) / N[I].sum(1), [(1-0.95)/2, (1+0.95)/2])])"
    // The mean of per-task differences would be 0.14500661375661375 instead.
    let tasks: Vec<TaskPairs> = (0..12u64)
        .map(|i| TaskPairs {
            task: format!("task-{i}"),
            pairs: (0..3 + (7 * i) % 9)
                .map(|j| ((3 * i + 5 * j) % 7 < 3, (5 * i + 2 * j + i * j) % 11 < 5))
                .collect(),
        })
        .collect();
    let r = task_bootstrap(&tasks, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL).unwrap();
    assert_close(r.mean_difference, 0.08333333333333333, 1e-15, "point");
    assert_close(r.lower, 0.01, 1e-14, "lower");
    assert_close(r.upper, 0.1875, 1e-14, "upper");
    assert!(r.lower <= r.mean_difference && r.mean_difference <= r.upper);

    let json = serde_json::to_string(&r).unwrap();
    assert!(json.contains("\"mean_difference\"") && json.contains("\"seed\":0"));
}
