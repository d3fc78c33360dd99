//! The prediction-error probe: its decoder against scikit-learn on the same
//! data; its baselines and decoder on a synthetic cache whose latents are a
//! linear view of an object moving at constant velocity (so the
//! constant-velocity baseline and the decoder are exact, and an oracle's
//! imagined states decode exactly as well as the real ones); a real
//! predictor's windows grouped by horizon against its one-window rollouts;
//! determinism of the decoder's row sample; refusals of bad input.

mod common;

use plannable_core::Classify;
use std::path::Path;
use std::process::Command;

use common::{refused_setting, serial, Frozen, Oracle};
use plannable_core::protocol::{BLOCK_DIM, STATE_DIM};
use plannable_data::latents::{EpisodeEntry, LatentCache, LatentCacheWriter, LatentEpisode, Split};
use plannable_data::synthetic::synthetic_manifest;
use plannable_eval::episodes::expert_episodes;
use plannable_eval::imagine::Imaginer;
use plannable_eval::measured::{load_models, ModelInfo};
use plannable_eval::probe::linalg::RidgeDecoder;
use plannable_eval::probe::rows::training_rows;
use plannable_eval::probe::run_probe;
use plannable_eval::rollouts::{imagine_windows_by_horizon, recorded_blocks, Window};
use plannable_results::diagnostics::probe::{ErrorCurve, Estimate, ProbeConfig, ProbeResult};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

const TOKENS: usize = 2;
const DIM: usize = 4;

/// One synthetic episode: its object starts at `p0` and moves `velocity`
/// (metres per block) for `blocks` blocks.
struct Motion {
    task: &'static str,
    split: Split,
    blocks: usize,
    p0: [f32; 3],
    velocity: [f32; 3],
}

/// A cache whose latents are a fixed linear map of the object position
/// (plus a constant), episodes alternating expert and random.
fn write_cache(dir: &Path, motions: &[Motion]) -> LatentCache {
    let manifest = synthetic_manifest(TOKENS, DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let map: Vec<[f32; 4]> = (0..TOKENS * DIM)
        .map(|_| std::array::from_fn(|_| rng.random_range(-20.0..20.0)))
        .collect();
    let mut writer = LatentCacheWriter::open(dir, manifest).unwrap();
    for (e, m) in motions.iter().enumerate() {
        let states = m.blocks + 1;
        let mut latents = Vec::new();
        let mut state = Vec::new();
        for s in 0..states {
            let p: [f32; 3] = std::array::from_fn(|i| m.p0[i] + m.velocity[i] * s as f32);
            latents.extend(
                map.iter()
                    .map(|a| a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + a[3]),
            );
            let mut row = [0.1f32; STATE_DIM];
            row[4..7].copy_from_slice(&p);
            state.extend(row);
        }
        let actions = (0..m.blocks * BLOCK_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        writer
            .write(&LatentEpisode {
                entry: EpisodeEntry {
                    episode_index: e as u64,
                    task: m.task.into(),
                    mode: if e % 2 == 0 { "expert" } else { "random" }.into(),
                    episode: e as u64,
                    split: m.split,
                    states,
                    success: Some(true),
                },
                latents,
                actions,
                state,
            })
            .unwrap();
    }
    writer.finish().unwrap()
}

/// Two tasks, four training episodes each moving at assorted velocities,
/// one validation episode each: task-a's object moves 2 mm per block,
/// task-b's 3 mm.
fn moving_cache(dir: &Path) -> LatentCache {
    let mut motions = Vec::new();
    for (task, val_speed) in [("task-a", 0.002f32), ("task-b", 0.003)] {
        for e in 0..4 {
            let f = e as f32;
            motions.push(Motion {
                task,
                split: Split::Train,
                blocks: 40,
                p0: [-0.05 + 0.03 * f, 0.6 - 0.02 * f, 0.02 * f],
                velocity: [0.001 * (f - 1.5), 0.002, -0.0005 * f],
            });
        }
        motions.push(Motion {
            task,
            split: Split::Validation,
            blocks: 30,
            p0: [0.0, 0.65, 0.02],
            velocity: [val_speed, 0.0, 0.0],
        });
    }
    write_cache(dir, &motions)
}

/// The probe of `model` on `cache` with the protocol's settings.
fn probe(cache: &LatentCache, model: impl Imaginer) -> ProbeResult<ModelInfo> {
    let cfg = ProbeConfig::default();
    run_probe(cache, &[model], &cfg, Device::Cpu, |_, _| {}).unwrap()
}

fn curve<'a>(result: &'a ProbeResult<ModelInfo>, estimate: &Estimate) -> &'a ErrorCurve {
    result
        .findings
        .curves
        .iter()
        .find(|c| c.key.estimate == *estimate)
        .unwrap()
}

fn errors(result: &ProbeResult<ModelInfo>, estimate: &Estimate) -> Vec<(usize, Option<f64>)> {
    curve(result, estimate)
        .points
        .iter()
        .map(|p| (p.lookahead, p.error_mm))
        .collect()
}

#[test]
fn baselines_and_an_oracle_on_constant_velocity_motion() {
    let dir = tempfile::tempdir().unwrap();
    let cache = moving_cache(dir.path());
    let result = probe(&cache, Oracle::new(&cache));
    let oracle = "oracle".to_string();
    // Transitions: 2 mm (task-a) and 3 mm (task-b) per block; more than 5 mm
    // needs L >= 3 for task-a and L >= 2 for task-b. Starts 3..=30-L.
    let nm = curve(&result, &Estimate::NoMotion);
    let at = |l: usize| nm.points.iter().find(|p| p.lookahead == l).unwrap();
    assert_eq!((at(1).transitions, at(1).error_mm), (0, None));
    assert_eq!((at(2).transitions, at(2).tasks), (26, 1));
    assert_eq!((at(3).transitions, at(3).tasks), (2 * 25, 2));
    // No-motion errs by the displacement: task mean of 2L and 3L mm.
    assert!(
        (at(10).error_mm.unwrap() - 25.0).abs() < 1e-3,
        "{:?}",
        at(10)
    );
    assert!((at(2).error_mm.unwrap() - 6.0).abs() < 1e-3);
    // Constant velocity is exact here.
    for (l, e) in errors(&result, &Estimate::ConstantVelocity) {
        assert!(e.is_none_or(|e| e < 1e-3), "L = {l}: {e:?}");
    }
    // The latents are a linear view of the position: the decoder is nearly
    // exact, and the oracle's imagined states are the real ones.
    let floor = errors(
        &result,
        &Estimate::DecoderFloor {
            models: vec![oracle.clone()],
        },
    );
    assert!(
        floor.iter().all(|(_, e)| e.is_none_or(|e| e < 1.0)),
        "{floor:?}"
    );
    assert_eq!(
        floor,
        errors(&result, &Estimate::Imagined { model: oracle })
    );
    // Predict-the-mean is far off: the validation objects are centimetres
    // from the training mean.
    let mean = errors(&result, &Estimate::TrainingMean);
    assert!(
        mean.iter().all(|(_, e)| e.is_none_or(|e| e > 10.0)),
        "{mean:?}"
    );
    let d = &result.findings.decoders[0];
    assert_eq!(
        (d.rows, d.available_rows, d.features, d.components),
        (8 * 41, 8 * 41, TOKENS * DIM, TOKENS * DIM)
    );
    assert!(d.fit_error_mm < 1.0, "{d:?}");
    // 1 model (imagined) + 1 decoder floor + 3 baselines.
    assert_eq!(result.findings.curves.len(), 5);
    assert!(result.findings.curves.iter().all(|c| c.tasks.len() == 2));
}

#[test]
fn a_predictor_that_imagines_no_motion_is_as_wrong_as_the_no_motion_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let cache = moving_cache(dir.path());
    // Every candidate standing still at the window's start.
    let result = probe(&cache, Frozen::new(&cache, 0));
    let imagined = errors(
        &result,
        &Estimate::Imagined {
            model: "oracle".into(),
        },
    );
    let still = errors(&result, &Estimate::NoMotion);
    for ((l, a), (_, b)) in imagined.iter().zip(&still) {
        match (a, b) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1.0, "L = {l}: {a} vs {b}"),
            _ => assert_eq!(a, b),
        }
    }
}

#[test]
fn windows_grouped_by_horizon_are_imagined_as_one_at_a_time() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let cache = moving_cache(dir.path());
    let models = load_models(&["random-init".into()], &cache, 0, Device::Cpu).unwrap();
    let model = &models[0];
    let ep = &expert_episodes(&cache, model.standardiser()).unwrap()[0];
    let windows: Vec<Window> = [(5, 4), (9, 2), (12, 4), (20, 1), (30, 4)]
        .map(|(start, horizon)| Window { start, horizon })
        .to_vec();
    // At most two windows per batch: horizon 4 takes two batches.
    let grouped = imagine_windows_by_horizon(model, ep, &windows, 1, 2, |w| recorded_blocks(ep, w));
    for (w, imagined) in windows.iter().zip(&grouped) {
        let blocks = ep
            .actions
            .narrow(0, w.start as i64, w.horizon as i64)
            .unsqueeze(0);
        let alone = model.imagine(ep, w.start, &blocks);
        assert_eq!(imagined.size(), alone.size());
        assert!(imagined.allclose(&alone, 1e-5, 1e-5, false), "{w:?}");
    }
    // The whole probe runs on predictors and repeats exactly; two models
    // standardising alike share one decoder and one floor.
    let models = load_models(
        &["random-init".into(), "twin=random-init".into()],
        &cache,
        0,
        Device::Cpu,
    )
    .unwrap();
    let cfg = ProbeConfig {
        lookaheads: vec![2, 5],
        ..ProbeConfig::default()
    };
    let run = || run_probe(&cache, &models, &cfg, Device::Cpu, |_, _| {}).unwrap();
    let first = run();
    assert_eq!(first.findings.transitions, run().findings.transitions);
    assert!(first
        .findings
        .transitions
        .iter()
        .all(|r| r.models.iter().all(|m| m.imagined_mm.is_finite())));
    assert_eq!(first.findings.decoders.len(), 1);
    assert_eq!(
        first.findings.decoders[0].models,
        vec!["random-init", "twin"]
    );
    let floors = first
        .findings
        .curves
        .iter()
        .filter(|c| matches!(c.key.estimate, Estimate::DecoderFloor { .. }))
        .count();
    assert_eq!((first.findings.curves.len(), floors), (2 + 1 + 3, 1));
}

#[test]
fn the_decoder_rows_are_a_deterministic_sample_of_the_training_split() {
    let dir = tempfile::tempdir().unwrap();
    let cache = moving_cache(dir.path());
    let all = training_rows(&cache, 8000, 0).unwrap();
    assert_eq!((all.count(), all.available), (8 * 41, 8 * 41));
    let a = training_rows(&cache, 100, 0).unwrap();
    assert_eq!(a.count(), 100);
    let b = training_rows(&cache, 100, 0).unwrap();
    assert!(a.latents.equal(&b.latents) && a.positions.equal(&b.positions));
    let c = training_rows(&cache, 100, 1).unwrap();
    assert!(!a.positions.equal(&c.positions));
    // A sample of the training rows, never a validation state.
    let full: Vec<f64> = Vec::try_from(all.positions.reshape([-1])).unwrap();
    let rows: Vec<f64> = Vec::try_from(a.positions.reshape([-1])).unwrap();
    for r in rows.chunks(3) {
        assert!(full.chunks(3).any(|f| f == r), "{r:?}");
    }
}

#[test]
fn refusals_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let moving = moving_cache(&dir.path().join("moving"));
    let refusal = |cache: &LatentCache, cfg: &ProbeConfig| {
        run_probe(cache, &[Oracle::new(cache)], cfg, Device::Cpu, |_, _| {}).unwrap_err()
    };
    let run = |cache: &LatentCache, cfg: &ProbeConfig| {
        let err = refusal(cache, cfg);
        assert!(err.is_input_error(), "{err}");
        err.to_string()
    };
    let (setting, err) = refused_setting(refusal(
        &moving,
        &ProbeConfig {
            lookaheads: vec![31, 40],
            ..ProbeConfig::default()
        },
    ));
    assert_eq!(setting, "lookaheads");
    assert!(err.contains("the longest has 30 control steps"), "{err}");
    let (setting, _) = refused_setting(refusal(
        &moving,
        &ProbeConfig {
            max_components: 0,
            ..ProbeConfig::default()
        },
    ));
    assert_eq!(setting, "max_components");

    let still = |split: Split| Motion {
        task: "task-a",
        split,
        blocks: 30,
        p0: [0.0, 0.6, 0.02],
        velocity: [0.0001, 0.0, 0.0],
    };
    let resting = write_cache(
        &dir.path().join("resting"),
        &[still(Split::Train), still(Split::Validation)],
    );
    let err = run(&resting, &ProbeConfig::default());
    assert!(
        err.contains("no validation transition moves the object more than 5 mm"),
        "{err}"
    );

    let train_only = write_cache(&dir.path().join("train-only"), &[still(Split::Train)]);
    let err = run(&train_only, &ProbeConfig::default());
    assert!(err.contains("no validation episode"), "{err}");
}

/// The project virtualenv's Python, if it exists.
fn venv_python() -> Option<std::path::PathBuf> {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    python.exists().then_some(python)
}

fn write_f64(path: &Path, t: &Tensor) {
    let v: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).reshape([-1])).unwrap();
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

/// Correlated features with a constant column and a duplicated one, targets
/// linear in them plus noise; test rows from the same distribution.
fn regression_data(rows: i64, cols: i64, seed: i64) -> (Tensor, Tensor, Tensor) {
    tch::manual_seed(seed);
    let opts = (Kind::Double, Device::Cpu);
    let mixing = Tensor::randn([cols, cols], opts);
    let features = |n: i64| {
        let x = Tensor::randn([n, cols], opts).matmul(&mixing) + 3.0;
        let _ = x.narrow(1, 0, 1).fill_(2.5);
        x.narrow(1, 1, 1).copy_(&x.narrow(1, 2, 1));
        x
    };
    let (x, xt) = (features(rows), features(20));
    let w = Tensor::randn([cols, 3], opts);
    let y = x.matmul(&w) + 0.1 * Tensor::randn([rows, 3], opts);
    (x, y, xt)
}

#[test]
fn the_decoder_predicts_what_scikit_learn_predicts() {
    let _serial = serial();
    // Fails, as every other Python-dependent test does, without the venv.
    let python =
        venv_python().expect("the project virtualenv at .venv/ (make setup) runs scikit-learn");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ridge_reference.py");
    // (rows, cols, max components): all components; truncated; fewer rows
    // than columns; more than 512 columns and rows (the protocol's cap).
    for (case, &(rows, cols, max_components)) in [
        (300, 40, 512),
        (300, 40, 10),
        (30, 50, 512),
        (700, 600, 512),
    ]
    .iter()
    .enumerate()
    {
        let (x, y, xt) = regression_data(rows, cols, case as i64);
        let decoder = RidgeDecoder::fit(&x, &y, max_components, 1.0);
        assert_eq!(
            decoder.components() as i64,
            (max_components as i64).min(rows).min(cols)
        );
        let ours = decoder.predict(&xt);
        let dir = tempfile::tempdir().unwrap();
        for (name, t) in [("x.f64", &x), ("y.f64", &y), ("xt.f64", &xt)] {
            write_f64(&dir.path().join(name), t);
        }
        let out = Command::new(&python)
            .arg(&script)
            .arg(dir.path())
            .args([rows, cols, 3, 20, max_components as i64].map(|v| v.to_string()))
            .arg("1.0")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(dir.path().join("pred.f64")).unwrap();
        let theirs: Vec<f64> = bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        let ours: Vec<f64> = Vec::try_from(ours.reshape([-1])).unwrap();
        assert_eq!(ours.len(), theirs.len());
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-6,
            "case {rows}x{cols} (<= {max_components} components): relative difference {worst}"
        );
    }
}
