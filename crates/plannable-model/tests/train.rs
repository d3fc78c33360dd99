//! Training on a tiny synthetic latent cache: pooled 8-d latents following
//! `z_{t+1} = 0.9 z_t + W a_t` for a fixed `W`, random action blocks.

use std::path::Path;
use std::sync::Mutex;

use plannable_data::latents::{
    split_episodes, CacheManifest, EpisodeEntry, LatentCacheWriter, LatentDtype, LatentEpisode,
    BLOCK_DIM, STATE_DIM,
};
use plannable_model::train::{train, EpochRecord, TrainConfig, TrainError, TRAIN_LOG_FILE};
use plannable_model::{Checkpoint, TRAINING_KEY, WEIGHTS_FILE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Training sets libtorch's global seed: runs must not interleave.
static SERIAL: Mutex<()> = Mutex::new(());

const EPISODES: usize = 60;
const STATES: usize = 16;

fn manifest(dim: usize) -> CacheManifest {
    CacheManifest {
        encoder: "synthetic".into(),
        pretrained: false,
        weights_sha256: None,
        tokens: "pooled".into(),
        tokens_per_state: 1,
        dim,
        dtype: LatentDtype::F32,
        dataset: "/synthetic".into(),
        dataset_sha256: "0".into(),
        preprocessing: "none".into(),
        env_steps_per_state: 2,
        history_frames: 16,
        plannable_version: "test".into(),
    }
}

/// Writes the synthetic cache; `poison` puts a NaN into the first state.
fn write_cache(dir: &Path, dim: usize, poison: bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let w: Vec<f32> = (0..dim * BLOCK_DIM)
        .map(|_| rng.random_range(-0.5..0.5))
        .collect();
    let keys: Vec<(String, u64)> = (0..EPISODES as u64)
        .map(|e| ("reach".to_string(), e))
        .collect();
    let splits = split_episodes(&keys);
    let mut writer = LatentCacheWriter::open(dir, manifest(dim)).unwrap();
    for (e, split) in splits.into_iter().enumerate() {
        let mut z: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut latents = Vec::new();
        let mut actions = Vec::new();
        for s in 0..STATES {
            latents.extend_from_slice(&z);
            if s + 1 == STATES {
                break;
            }
            let a: Vec<f32> = (0..BLOCK_DIM)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            z = (0..dim)
                .map(|i| {
                    0.9 * z[i]
                        + (0..BLOCK_DIM)
                            .map(|j| w[i * BLOCK_DIM + j] * a[j])
                            .sum::<f32>()
                })
                .collect();
            actions.extend_from_slice(&a);
        }
        if poison && e == 0 {
            latents[0] = f32::NAN;
        }
        writer
            .write(&LatentEpisode {
                entry: EpisodeEntry {
                    episode_index: e as u64,
                    task: "reach".into(),
                    mode: "random".into(),
                    episode: e as u64,
                    split,
                    states: STATES,
                    success: None,
                },
                latents,
                actions,
                state: vec![0.0; STATES * STATE_DIM],
            })
            .unwrap();
    }
    writer.finish().unwrap();
}

/// A tiny predictor; batches of 16 in micro-batches of 8 (more optimiser
/// steps on little data, still accumulating).
fn tiny(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        batch: 16,
        micro_batch: 8,
        width: 32,
        depth: 1,
        heads: 2,
        ..TrainConfig::default()
    }
}

#[test]
fn learns_well_below_the_no_motion_baseline_and_logs_each_epoch() {
    let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (cache, out) = (dir.path().join("cache"), dir.path().join("out"));
    write_cache(&cache, 8, false);
    let mut seen: Vec<EpochRecord> = Vec::new();
    let summary = train(
        &cache,
        &out,
        &TrainConfig {
            lr: 3e-3,
            ..tiny(15)
        },
        |r| seen.push(r.clone()),
    )
    .unwrap();
    eprintln!("{summary:?}");
    for r in &seen {
        eprintln!("{r:?}");
    }
    assert!(
        summary.best_val_loss < 0.85 * summary.no_motion_val_loss,
        "{summary:?}"
    );
    assert!(seen[0].val_loss > summary.best_val_loss);

    let log = std::fs::read_to_string(out.join(TRAIN_LOG_FILE)).unwrap();
    let lines: Vec<EpochRecord> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // JSON round trips f64 only to the last bit or so.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
    assert_eq!(lines.len(), seen.len());
    for (line, record) in lines.iter().zip(&seen) {
        assert_eq!(line.epoch, record.epoch);
        assert!(close(line.val_loss, record.val_loss) && close(line.train_loss, record.train_loss));
        assert!(close(line.no_motion_val_loss, record.no_motion_val_loss));
    }
    assert_eq!(lines.len(), summary.epochs_run);
    for pair in lines.windows(2) {
        assert!(pair[1].best_val_loss <= pair[0].best_val_loss);
        assert_eq!(pair[1].epoch, pair[0].epoch + 1);
    }
    assert!(close(
        lines.last().unwrap().best_val_loss,
        summary.best_val_loss
    ));

    let loaded = Checkpoint::load(&out, tch::Device::Cpu).unwrap();
    assert_eq!(loaded.predictor.config().latent_dim, 8);
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    let record = &config[TRAINING_KEY];
    assert_eq!(record["best_epoch"], summary.best_epoch);
    assert_eq!(record["latents"]["dim"], 8);
    assert_eq!(record["settings"]["h_train"], 5);
    assert!(out.join("stats.safetensors").exists());

    // The folder now holds a predictor for 8-d latents: a 4-d cache is refused.
    let other = dir.path().join("cache4");
    write_cache(&other, 4, false);
    let err = train(&other, &out, &tiny(1), |_| {}).unwrap_err();
    assert!(matches!(err, TrainError::LatentMismatch { .. }), "{err}");
    assert!(
        err.to_string().contains("train into another folder"),
        "{err}"
    );
}

#[test]
fn the_same_seed_gives_the_same_weights() {
    let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    write_cache(&cache, 8, false);
    let weights: Vec<Vec<u8>> = ["a", "b"]
        .iter()
        .map(|name| {
            let out = dir.path().join(name);
            train(&cache, &out, &tiny(2), |_| {}).unwrap();
            std::fs::read(out.join(WEIGHTS_FILE)).unwrap()
        })
        .collect();
    assert_eq!(weights[0], weights[1]);
    let out = dir.path().join("c");
    let cfg = TrainConfig { seed: 1, ..tiny(2) };
    train(&cache, &out, &cfg, |_| {}).unwrap();
    assert_ne!(std::fs::read(out.join(WEIGHTS_FILE)).unwrap(), weights[0]);
}

#[test]
fn an_empty_training_split_a_too_long_h_train_and_a_nan_are_refused() {
    let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    write_cache(&cache, 8, false);

    let cfg = TrainConfig {
        h_train: STATES,
        ..tiny(1)
    };
    let err = train(&cache, &dir.path().join("long"), &cfg, |_| {}).unwrap_err();
    assert!(matches!(err, TrainError::NoWindow { .. }), "{err}");
    assert!(err.to_string().contains("lower --h-train"), "{err}");

    let index = cache.join("index.json");
    let text = std::fs::read_to_string(&index).unwrap();
    std::fs::write(&index, text.replace("\"train\"", "\"validation\"")).unwrap();
    let err = train(&cache, &dir.path().join("empty"), &tiny(1), |_| {}).unwrap_err();
    assert!(matches!(err, TrainError::EmptyTrainSplit { .. }), "{err}");

    let poisoned = dir.path().join("nan");
    write_cache(&poisoned, 8, true);
    let err = train(&poisoned, &dir.path().join("nan-out"), &tiny(1), |_| {}).unwrap_err();
    assert!(
        matches!(
            err,
            TrainError::NonFinite {
                epoch: 1,
                step: 1,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("last finite loss none"), "{err}");
}
