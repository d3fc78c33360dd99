//! Training on a tiny synthetic latent cache: pooled 8-d latents following
//! `z_{t+1} = 0.9 z_t + W a_t` for a fixed `W`, random action blocks; and
//! resuming an interrupted run to the same bytes.

use plannable_core::Classify;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use plannable_core::protocol::{BLOCK_DIM, STATE_DIM};
use plannable_data::latents::{
    split_episodes, CacheManifest, EpisodeEntry, LatentCacheWriter, LatentEpisode,
};
use plannable_data::synthetic::synthetic_manifest;
use plannable_model::resume::RESUME_FILE;
use plannable_model::train::{
    train, EpochRecord, RunMode, StepProgress, TrainConfig, TrainError, TrainMonitor,
    TRAIN_LOG_FILE,
};
use plannable_model::{Checkpoint, CONFIG_FILE, TRAINING_KEY, WEIGHTS_FILE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Training sets libtorch's global seed: runs must not interleave.
static SERIAL: Mutex<()> = Mutex::new(());

const EPISODES: usize = 60;
const STATES: usize = 16;

fn manifest(dim: usize) -> CacheManifest {
    synthetic_manifest(1, dim)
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

/// A test's scratch folder holding the 8-d synthetic cache at `cache`, and
/// the lock that keeps its training from interleaving with another test's.
struct Scratch {
    dir: tempfile::TempDir,
    cache: PathBuf,
    _serial: MutexGuard<'static, ()>,
}

impl Scratch {
    fn new() -> Scratch {
        let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let cache = dir.path().join("cache");
        write_cache(&cache, 8, false);
        Scratch {
            dir,
            cache,
            _serial: serial,
        }
    }

    /// `name` in the folder.
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

/// Records what a run reports; stops it after epoch `stop_after`.
#[derive(Default)]
struct Recorder {
    epochs: Vec<EpochRecord>,
    steps: Vec<StepProgress>,
    stop_after: Option<usize>,
}

impl TrainMonitor for Recorder {
    fn step(&mut self, progress: &StepProgress) {
        self.steps.push(progress.clone());
    }

    fn epoch(&mut self, record: &EpochRecord) -> ControlFlow<()> {
        self.epochs.push(record.clone());
        if self.stop_after == Some(record.epoch) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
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
    let s = Scratch::new();
    let (cache, out) = (&s.cache, s.path("out"));
    let mut recorder = Recorder::default();
    let summary = train(
        cache,
        &out,
        &TrainConfig {
            lr: 3e-3,
            ..tiny(15)
        },
        RunMode::New,
        &mut recorder,
    )
    .unwrap();
    let seen = &recorder.epochs;
    eprintln!("{summary:?}");
    for r in seen {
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
    for (line, record) in lines.iter().zip(seen) {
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
    assert_eq!(&summary.epochs, seen);
    assert!(summary.finished && summary.resumed_after == 0);

    // One step callback per optimiser step, counting the epoch's windows.
    let per_epoch = summary.train_windows.div_ceil(16);
    assert_eq!(recorder.steps.len(), per_epoch * summary.epochs_run);
    let last = &recorder.steps[per_epoch - 1];
    assert_eq!((last.epoch, last.epochs), (1, 15));
    assert_eq!(
        (last.windows_done, last.windows),
        (summary.train_windows, summary.train_windows)
    );
    assert!(recorder
        .steps
        .iter()
        .all(|s| s.loss.is_finite() && s.loss > 0.0));
}

#[test]
fn the_same_seed_gives_the_same_weights() {
    let s = Scratch::new();
    let cache = &s.cache;
    let weights: Vec<Vec<u8>> = ["a", "b"]
        .iter()
        .map(|name| {
            let out = s.path(name);
            train(cache, &out, &tiny(2), RunMode::New, &mut ()).unwrap();
            std::fs::read(out.join(WEIGHTS_FILE)).unwrap()
        })
        .collect();
    assert_eq!(weights[0], weights[1]);
    let out = s.path("c");
    let cfg = TrainConfig { seed: 1, ..tiny(2) };
    train(cache, &out, &cfg, RunMode::New, &mut ()).unwrap();
    assert_ne!(std::fs::read(out.join(WEIGHTS_FILE)).unwrap(), weights[0]);
}

#[test]
fn an_empty_training_split_a_too_long_h_train_and_a_nan_are_refused() {
    let s = Scratch::new();
    let cache = &s.cache;

    let cfg = TrainConfig {
        h_train: STATES,
        ..tiny(1)
    };
    let err = train(cache, &s.path("long"), &cfg, RunMode::New, &mut ()).unwrap_err();
    assert!(matches!(err, TrainError::NoWindow { .. }), "{err}");
    assert!(err.to_string().contains("lower h_train"), "{err}");

    let index = cache.join("index.json");
    let text = std::fs::read_to_string(&index).unwrap();
    std::fs::write(&index, text.replace("\"train\"", "\"validation\"")).unwrap();
    let err = train(cache, &s.path("empty"), &tiny(1), RunMode::New, &mut ()).unwrap_err();
    assert!(matches!(err, TrainError::EmptyTrainSplit { .. }), "{err}");

    let poisoned = s.path("nan");
    write_cache(&poisoned, 8, true);
    let err = train(
        &poisoned,
        &s.path("nan-out"),
        &tiny(1),
        RunMode::New,
        &mut (),
    )
    .unwrap_err();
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

/// The log's lines without the wall-clock `seconds` of each epoch.
fn log_without_seconds(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join(TRAIN_LOG_FILE))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("seconds");
            v
        })
        .collect()
}

/// Every file of a folder with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    files.sort();
    files
}

#[test]
fn an_interrupted_run_resumes_to_the_same_bytes() {
    let s = Scratch::new();
    let cache = &s.cache;
    // Patience over the whole run: every epoch runs, so the stops below
    // fall before the end whatever the losses.
    let cfg = TrainConfig {
        threads: Some(1),
        patience: 6,
        ..tiny(6)
    };
    let whole = s.path("whole");
    let full = train(cache, &whole, &cfg, RunMode::New, &mut ()).unwrap();
    assert!(full.finished && full.epochs_run > 4, "{full:?}");

    // Stopped after epoch 2, then after epoch 4, then run to the end.
    let parts = s.path("parts");
    let mut first = Recorder {
        stop_after: Some(2),
        ..Recorder::default()
    };
    let summary = train(cache, &parts, &cfg, RunMode::New, &mut first).unwrap();
    assert!(!summary.finished && summary.epochs_run == 2, "{summary:?}");
    assert!(parts.join(RESUME_FILE).is_file());
    // What a kill during epoch 3 could leave: a logged line the resume state
    // does not know of, and a half-written resume file.
    let log = parts.join(TRAIN_LOG_FILE);
    let text = std::fs::read_to_string(&log).unwrap();
    std::fs::write(&log, text + "{\"epoch\": 3}\n").unwrap();
    std::fs::write(parts.join(".resume.safetensors.partial"), b"half").unwrap();

    let mut second = Recorder {
        stop_after: Some(4),
        ..Recorder::default()
    };
    let summary = train(cache, &parts, &cfg, RunMode::Resume, &mut second).unwrap();
    assert_eq!((summary.resumed_after, summary.epochs_run), (2, 4));
    assert_eq!(second.epochs.first().map(|r| r.epoch), Some(3));
    let rest = train(cache, &parts, &cfg, RunMode::Resume, &mut ()).unwrap();
    assert_eq!(rest.resumed_after, 4);

    for file in [WEIGHTS_FILE, CONFIG_FILE] {
        let read = |d: &Path| std::fs::read(d.join(file)).unwrap();
        assert!(read(&whole) == read(&parts), "{file} differs");
    }
    assert_eq!(log_without_seconds(&whole), log_without_seconds(&parts));
    assert_eq!(
        (rest.best_epoch, rest.best_val_loss, rest.epochs_run),
        (full.best_epoch, full.best_val_loss, full.epochs_run)
    );
    assert_eq!(rest.epochs.len(), full.epochs.len());
}

#[test]
fn a_finished_run_resumes_as_a_no_op_and_an_occupied_or_different_run_is_refused() {
    let s = Scratch::new();
    let (cache, out) = (&s.cache, s.path("out"));
    let done = train(cache, &out, &tiny(2), RunMode::New, &mut ()).unwrap();
    let before = snapshot(&out);

    let mut recorder = Recorder::default();
    let again = train(cache, &out, &tiny(2), RunMode::Resume, &mut recorder).unwrap();
    assert_eq!(again.resumed_after, again.epochs_run);
    assert!(again.finished && recorder.epochs.is_empty() && recorder.steps.is_empty());
    assert_eq!(again.best_val_loss.to_bits(), done.best_val_loss.to_bits());
    assert_eq!(again.epochs.len(), done.epochs.len());
    assert!(snapshot(&out) == before, "a no-op resume changed files");

    let err = train(cache, &out, &tiny(2), RunMode::New, &mut ()).unwrap_err();
    assert!(matches!(err, TrainError::RunExists { .. }), "{err}");
    assert!(err.to_string().contains("resume it"), "{err}");

    let err = train(cache, &out, &tiny(3), RunMode::Resume, &mut ()).unwrap_err();
    assert!(matches!(err, TrainError::ResumeMismatch { .. }), "{err}");
    assert!(err.to_string().contains("settings.epochs = 2"), "{err}");
    assert!(err.to_string().contains("settings.epochs = 3"), "{err}");

    let other = s.path("cache4");
    write_cache(&other, 4, false);
    let err = train(&other, &out, &tiny(2), RunMode::Resume, &mut ()).unwrap_err();
    assert!(err.to_string().contains("latents.dim = 8"), "{err}");
    assert!(snapshot(&out) == before, "a refused run changed files");
    assert!(err.is_input_error());

    std::fs::write(out.join(RESUME_FILE), b"not safetensors").unwrap();
    let err = train(cache, &out, &tiny(2), RunMode::Resume, &mut ()).unwrap_err();
    assert!(matches!(err, TrainError::Resume { .. }), "{err}");
}
