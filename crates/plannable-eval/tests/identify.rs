//! Action identification on synthetic latent caches: an oracle identifies
//! the recorded sequence at every lookahead when unrolled to it; a model
//! that imagines the same future for every candidate identifies nothing
//! (ties fail); windows follow the range's rules; the measurement repeats
//! exactly; bad input is refused in one sentence.

mod common;

use plannable_core::Classify;
use std::path::Path;

use common::{refused_setting, serial, Frozen, Oracle};
use plannable_data::latents::LatentCache;
use plannable_data::synthetic::write_random_walk_cache;
use plannable_eval::identify::run_identify;
use plannable_eval::imagine::Imaginer;
use plannable_eval::measured::{load_models, ModelInfo};
use plannable_results::diagnostics::identify::{IdentifyConfig, IdentifyResult, Protocol};
use tch::Device;

fn write_cache(dir: &Path, lengths: &[usize], mode: &str) -> LatentCache {
    write_random_walk_cache(dir, lengths, mode, 2, 3).unwrap()
}

/// The identification of `model` on `cache` with the protocol's settings.
fn identify(cache: &LatentCache, model: impl Imaginer) -> IdentifyResult<ModelInfo> {
    let cfg = IdentifyConfig::default();
    run_identify(cache, &[model], &cfg, |_, _| {}).unwrap()
}

fn rates(result: &IdentifyResult<ModelInfo>, protocol: Protocol) -> Vec<(usize, Option<f64>)> {
    let curve = result
        .findings
        .curves
        .iter()
        .find(|c| c.key.protocol == protocol)
        .unwrap();
    curve.points.iter().map(|p| (p.lookahead, p.rate)).collect()
}

#[test]
fn an_oracle_identifies_the_recorded_sequence_at_every_lookahead_when_unrolled() {
    let _serial = serial();
    tch::manual_seed(0);
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[40, 30, 36, 25], "expert");
    let result = identify(&cache, Oracle::new(&cache));
    assert_eq!(result.findings.chance, 1.0 / 16.0);
    for (l, rate) in rates(&result, Protocol::Unrolled) {
        assert_eq!(rate, Some(1.0), "unrolled, L = {l}");
    }
    // The fixed 5-step rollout passes through the true state L <= 5.
    for (l, rate) in rates(&result, Protocol::Fixed) {
        if l <= 5 {
            assert_eq!(rate, Some(1.0), "fixed, L = {l}");
        }
    }
    assert!(result
        .findings
        .windows
        .iter()
        .filter(|w| w.protocol == Protocol::Unrolled)
        .all(|w| w.identified && w.rank == 1 && w.recorded_mse == 0.0));
    // Two tasks, equal weight; per-task curves too.
    let curve = &result.findings.curves[0];
    assert_eq!(curve.tasks.len(), 2);
    assert_eq!(curve.key.label(), "oracle, unrolled (K=L)");
    assert_eq!(result.findings.curves[1].key.label(), "oracle, fixed (K=5)");
}

#[test]
fn ties_count_as_failures() {
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[30, 26], "expert");
    // The real next state for every candidate.
    let result = identify(&cache, Frozen::new(&cache, 1));
    // At L = 1 the shared future is exactly the target: distance 0 for all
    // sixteen candidates, and still no identification.
    assert!(result
        .findings
        .windows
        .iter()
        .all(|w| !w.identified && w.rank == 16));
    assert!(result
        .findings
        .windows
        .iter()
        .filter(|w| w.lookahead == 1)
        .all(|w| w.recorded_mse == 0.0 && w.best_alternative_mse == 0.0));
    for protocol in [Protocol::Unrolled, Protocol::Fixed] {
        assert!(rates(&result, protocol)
            .iter()
            .all(|(_, r)| r.is_none_or(|r| r == 0.0)));
    }
}

#[test]
fn windows_follow_the_range_rules_for_each_protocol() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // 25 blocks: fraction starts 3, 8, 12, 16, 21.
    let cache = write_cache(dir.path(), &[25], "expert");
    let result = identify(&cache, Oracle::new(&cache));
    let starts = |protocol: Protocol, l: usize| -> Vec<usize> {
        result
            .findings
            .windows
            .iter()
            .filter(|w| w.protocol == protocol && w.lookahead == l)
            .map(|w| w.start)
            .collect()
    };
    // Unrolled: t + L < 25.
    assert_eq!(starts(Protocol::Unrolled, 1), vec![3, 8, 12, 16, 21]);
    assert_eq!(starts(Protocol::Unrolled, 5), vec![3, 8, 12, 16]);
    assert_eq!(starts(Protocol::Unrolled, 10), vec![3, 8, 12]);
    assert_eq!(starts(Protocol::Unrolled, 20), vec![3]);
    // Fixed: t + 5 < 25 and the target t + L <= 25.
    assert_eq!(starts(Protocol::Fixed, 1), vec![3, 8, 12, 16]);
    assert_eq!(starts(Protocol::Fixed, 10), vec![3, 8, 12]);
    assert_eq!(starts(Protocol::Fixed, 20), vec![3]);
    assert!(result.findings.windows.iter().all(|w| w.horizon
        == if w.protocol == Protocol::Fixed {
            5
        } else {
            w.lookahead
        }));
}

#[test]
fn a_random_init_predictor_is_measured_deterministically_from_one_rollout_per_window() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let cache = write_cache(dir.path(), &[30, 34], "expert");
    let models = load_models(&["random-init".into()], &cache, 0, Device::Cpu).unwrap();
    let run = |cfg: &IdentifyConfig| run_identify(&cache, &models, cfg, |_, _| {}).unwrap();
    let cfg = IdentifyConfig::default();
    let (a, b) = (run(&cfg), run(&cfg));
    assert_eq!(a.findings.windows, b.findings.windows);
    assert!(a
        .findings
        .windows
        .iter()
        .all(|w| (1..=16).contains(&w.rank)));
    // Another seed draws other alternatives.
    let other = run(&IdentifyConfig {
        seed: 1,
        ..cfg.clone()
    });
    let best = |r: &IdentifyResult<ModelInfo>| -> Vec<f64> {
        r.findings
            .windows
            .iter()
            .map(|w| w.best_alternative_mse)
            .collect()
    };
    assert_ne!(best(&a), best(&other));
    // The window's long rollout serves L = 3 exactly as a rollout of 3
    // blocks alone would (the predictor is causal, the alternatives prefixes).
    let alone = run(&IdentifyConfig {
        lookaheads: vec![3],
        fixed_horizon: 3,
        ..cfg
    });
    let unrolled_at_3 = |r: &IdentifyResult<ModelInfo>| -> Vec<(usize, usize, f64)> {
        r.findings
            .windows
            .iter()
            .filter(|w| w.protocol == Protocol::Unrolled && w.lookahead == 3)
            .map(|w| (w.start, w.rank, w.recorded_mse))
            .collect()
    };
    let (long, short) = (unrolled_at_3(&a), unrolled_at_3(&alone));
    assert_eq!(long.len(), short.len());
    for (x, y) in long.iter().zip(&short) {
        assert_eq!((x.0, x.1), (y.0, y.1));
        assert!((x.2 - y.2).abs() <= 1e-5 * y.2.max(1e-6), "{x:?} {y:?}");
    }
}

#[test]
fn refusals_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let random_only = write_cache(&dir.path().join("random"), &[30], "random");
    let cfg = IdentifyConfig::default();
    let err =
        run_identify(&random_only, &[Oracle::new(&random_only)], &cfg, |_, _| {}).unwrap_err();
    assert!(err.is_input_error());
    assert!(
        err.to_string().contains("no successful expert episode"),
        "{err}"
    );

    let short = write_cache(&dir.path().join("short"), &[12], "expert");
    let too_far = IdentifyConfig {
        lookaheads: vec![15, 20],
        ..cfg.clone()
    };
    let (setting, err) = refused_setting(
        run_identify(&short, &[Oracle::new(&short)], &too_far, |_, _| {}).unwrap_err(),
    );
    assert_eq!(setting, "lookaheads");
    assert!(err.contains("12 control steps"), "{err}");

    for (bad, key) in [
        (
            IdentifyConfig {
                alternatives: 0,
                ..cfg.clone()
            },
            "alternatives",
        ),
        (
            IdentifyConfig {
                lookaheads: vec![0, 1],
                ..cfg.clone()
            },
            "lookaheads",
        ),
        (
            IdentifyConfig {
                fixed_horizon: 0,
                ..cfg.clone()
            },
            "fixed_horizon",
        ),
    ] {
        let (setting, err) = refused_setting(
            run_identify(&short, &[Oracle::new(&short)], &bad, |_, _| {}).unwrap_err(),
        );
        assert_eq!(setting, key, "{err}");
    }
}
