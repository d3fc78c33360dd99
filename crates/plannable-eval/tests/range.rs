//! The plannable range on a synthetic latent cache: an oracle imaginer (true
//! futures for the expert's blocks, noise for every other candidate) must put
//! the expert at percentile 0 for every L <= K; windows, omissions and
//! refusals follow PROTOCOL.md section 4.

use std::path::Path;

mod common;

use common::{refused_setting, serial, Oracle};
use plannable_data::latents::LatentCache;
use plannable_data::synthetic::write_random_walk_cache;
use plannable_eval::episodes::expert_episodes;
use plannable_eval::imagine::Imaginer;
use plannable_eval::measured::{load_models, ModelInfo};
use plannable_eval::range::run_range;
use plannable_results::diagnostics::range::{Horizons, RangeConfig, RangeResult};
use tch::{Device, Tensor};

const DIM: usize = 6;

/// Expert (or random) episodes of `lengths` blocks, pooled latents of width `DIM`.
fn write_cache(dir: &Path, lengths: &[usize], mode: &str) -> LatentCache {
    write_random_walk_cache(dir, lengths, mode, 1, DIM).unwrap()
}

/// The range of the oracle on `cache` with `cfg`.
fn oracle_range(cache: &LatentCache, cfg: &RangeConfig) -> RangeResult<ModelInfo> {
    run_range(cache, &[Oracle::new(cache)], cfg, |_, _| {}).unwrap()
}

#[test]
fn an_oracle_ranks_the_expert_first_at_every_lookahead_within_the_horizon() {
    let _serial = serial();
    tch::manual_seed(0);
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[40, 30, 36, 25], "expert");
    let cfg = RangeConfig {
        horizons: Horizons::List(vec![5]),
        ..RangeConfig::default()
    };
    let result = oracle_range(&cache, &cfg);
    let curve = &result.findings.curves[0];
    for p in &curve.points {
        if p.lookahead <= 5 {
            assert_eq!(p.percentile, Some(0.0), "L = {}: {p:?}", p.lookahead);
        }
    }
    // Every window at L <= K is at 0, not just the average.
    assert!(result
        .findings
        .windows
        .iter()
        .filter(|w| w.lookahead <= 5)
        .all(|w| w.scores.percentile == 0.0));
    // 1, 2, 3 and 5 pass; beyond K the oracle's last true state only
    // approaches the target, so the farthest lookahead fails.
    let p10 = curve.reading.at(10.0).unwrap();
    assert!(p10.lookahead >= 5 && !p10.censored, "{:?}", curve.points);
    assert_eq!(curve.tasks.len(), 2);
    // The observed path to the target: L + 1 distances relative to the
    // first, ending on the target itself.
    for w in &result.findings.windows {
        let d = &w.observed_approach;
        assert_eq!(d.len(), w.lookahead + 1, "{w:?}");
        assert!(
            (d[0] - 1.0).abs() < 1e-9 && d[w.lookahead].abs() < 1e-3,
            "{d:?}"
        );
    }
}

#[test]
fn targets_beyond_the_episode_are_omitted_and_windows_counted() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // 25 blocks: windows at 3, 8, 12, 16 (21 fails t + 5 < 25? 21 + 5 = 26: out).
    let cache = write_cache(dir.path(), &[25], "expert");
    let result = oracle_range(&cache, &RangeConfig::default());
    let count = |l: usize| {
        result.findings.curves[0]
            .points
            .iter()
            .find(|p| p.lookahead == l)
            .unwrap()
            .windows
    };
    assert_eq!(count(1), 4);
    // L = 10: 3, 8, 12 reach (16 + 10 > 25). L = 20: only 3.
    assert_eq!(count(10), 3);
    assert_eq!(count(20), 1);
    // Fixed windows: only the windows reaching L = 20, at every L.
    let fixed = RangeConfig {
        fixed_windows: true,
        ..RangeConfig::default()
    };
    let result = oracle_range(&cache, &fixed);
    assert!(result.findings.curves[0]
        .points
        .iter()
        .all(|p| p.windows == 1));
}

#[test]
fn a_horizon_sweep_uses_the_same_windows_for_every_horizon() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[40, 22, 31], "expert");
    let cfg = RangeConfig {
        horizons: Horizons::List(vec![5, 10, 20]),
        lookaheads: vec![1, 5],
        ..RangeConfig::default()
    };
    let result = oracle_range(&cache, &cfg);
    let windows_of = |k: usize| -> Vec<(u64, usize, usize)> {
        result
            .findings
            .windows
            .iter()
            .filter(|w| w.horizon == k)
            .map(|w| (w.episode_index, w.start, w.lookahead))
            .collect()
    };
    assert!(!windows_of(20).is_empty());
    assert_eq!(windows_of(5), windows_of(20));
    assert_eq!(windows_of(10), windows_of(20));
    assert_eq!(result.findings.curves.len(), 3);
    // Every window satisfies the strict rule for the largest K.
    assert!(result
        .findings
        .windows
        .iter()
        .all(|w| w.start + 20 < w.blocks));
}

#[test]
fn a_random_init_predictor_is_measured_deterministically() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[30, 26], "expert");
    let cfg = RangeConfig {
        lookaheads: vec![1, 3],
        candidates: 20,
        ..RangeConfig::default()
    };
    let run = || {
        let models = load_models(&["random-init".into()], &cache, 0, Device::Cpu).unwrap();
        run_range(&cache, &models, &cfg, |_, _| {})
            .unwrap()
            .findings
            .windows
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a
        .iter()
        .all(|w| (0.0..=100.0).contains(&w.scores.percentile)));
    // Percentiles are multiples of 100 / M.
    assert!(a.iter().all(|w| (w.scores.percentile / 5.0).fract() == 0.0));
}

#[test]
fn refusals_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let random_only = write_cache(&dir.path().join("random"), &[30], "random");
    let err = run_range(
        &random_only,
        &[Oracle::new(&random_only)],
        &RangeConfig::default(),
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("no successful expert episode"), "{err}");

    let short = write_cache(&dir.path().join("short"), &[12], "expert");
    // Settings refused for this cache or alone: the key and the reason.
    let refusals = [
        (
            RangeConfig {
                lookaheads: vec![15, 20],
                ..RangeConfig::default()
            },
            "lookaheads",
            "12 control steps",
        ),
        (
            RangeConfig {
                thresholds: vec![10.0, 0.0],
                ..RangeConfig::default()
            },
            "thresholds",
            "(0, 100]",
        ),
        (
            RangeConfig {
                horizons: Horizons::List(vec![12]),
                ..RangeConfig::default()
            },
            "horizons",
            "12 leaves no window",
        ),
    ];
    for (cfg, key, reason) in refusals {
        let (setting, err) = refused_setting(
            run_range(&short, &[Oracle::new(&short)], &cfg, |_, _| {}).unwrap_err(),
        );
        assert_eq!(setting, key);
        assert!(err.contains(reason), "{err}");
    }

    let err = load_models(
        &["a=random-init".into(), "a=random-init".into()],
        &short,
        0,
        Device::Cpu,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("labelled `a`"), "{err}");
}

#[test]
fn batched_windows_imagine_what_single_windows_do() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[30], "expert");
    let models = load_models(&["random-init".into()], &cache, 0, Device::Cpu).unwrap();
    let episodes = expert_episodes(&cache, models[0].standardiser()).unwrap();
    let starts = [4usize, 9, 17];
    let candidates = Tensor::rand([3, 7, 5, 8], (tch::Kind::Float, Device::Cpu)) * 2.0 - 1.0;
    let batched = models[0].imagine_windows(&episodes[0], &starts, &candidates);
    assert_eq!(batched.size(), vec![3, 7, 5, 1, DIM as i64]);
    for (w, &t) in starts.iter().enumerate() {
        let single = models[0].imagine(&episodes[0], t, &candidates.get(w as i64));
        let diff = (batched.get(w as i64) - single)
            .abs()
            .max()
            .double_value(&[]);
        assert!(diff < 1e-5, "window {t}: {diff}");
    }
}
