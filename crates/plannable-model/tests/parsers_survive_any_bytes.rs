//! A checkpoint folder comes from outside (another machine's training run, a
//! download, a half-copied folder): reading its training record, loading its
//! weights and opening it whole return an error or a model for any bytes in
//! `config.json`, `model.safetensors` or `stats.safetensors`, and never
//! panic, hang or allocate more than the files warrant (a `config.json` that
//! asks for a predictor larger than its weights file is refused before any
//! memory is taken). Cases per property: `PROPTEST_CASES` or 2,000
//! (docs/architecture.md, "Parsers of outside bytes").

#[path = "../../plannable-core/tests/support/outside_bytes.rs"]
mod outside_bytes;
#[path = "../../plannable-core/tests/support/wrong_json.rs"]
mod wrong_json;

use plannable_data::synthetic::synthetic_manifest;
use plannable_model::trained::{read_training_record, write_config, TrainingRecord, STATS_FILE};
use plannable_model::{
    Checkpoint, CheckpointError, PredictorChoice, PredictorConfig, TrainConfig, TrainedModel,
    CONFIG_FILE, WEIGHTS_FILE,
};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use tch::{Device, Tensor};

const FILES: [&str; 3] = [CONFIG_FILE, WEIGHTS_FILE, STATS_FILE];

fn config() -> PredictorConfig {
    PredictorConfig {
        latent_dim: 2,
        tokens_per_state: 1,
        width: 8,
        depth: 1,
        heads: 2,
        mlp_ratio: 1,
        history: 2,
        action_dim: 8,
    }
}

fn record() -> TrainingRecord {
    TrainingRecord {
        settings: TrainConfig::default(),
        latents: synthetic_manifest(1, 2),
        stats: "/cache/stats.safetensors".into(),
        stats_copy: STATS_FILE.into(),
        seed: 0,
        best_epoch: 3,
        best_val_loss: 0.5,
        no_motion_val_loss: 1.0,
        train_windows: 10,
        val_windows: 2,
    }
}

/// A trained checkpoint folder, written once by the crate's own writers.
fn example() -> &'static (tempfile::TempDir, PathBuf) {
    static EXAMPLE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    EXAMPLE.get_or_init(|| {
        let dir = outside_bytes::scratch_dir();
        let root = dir.path().join("checkpoint");
        Checkpoint::random_init(config(), 0, Device::Cpu)
            .unwrap()
            .save(&root)
            .unwrap();
        write_config(&root, &config(), &record()).unwrap();
        let mean = Tensor::from_slice(&[0.5f32, -0.5]);
        let std = Tensor::from_slice(&[1.0f32, 2.0]);
        Tensor::write_safetensors(&[("mean", mean), ("std", std)], root.join(STATS_FILE)).unwrap();
        (dir, root)
    })
}

fn bytes(file: &str) -> Vec<u8> {
    std::fs::read(example().1.join(file)).unwrap()
}

thread_local! {
    static SCRATCH: tempfile::TempDir = outside_bytes::scratch_dir();
}

/// A copy of the example with `file` replaced by `content`.
fn copy_with(file: &str, content: &[u8]) -> PathBuf {
    let root = SCRATCH.with(|d| d.path().to_path_buf());
    for f in FILES {
        std::fs::copy(example().1.join(f), root.join(f)).unwrap();
    }
    std::fs::write(root.join(file), content).unwrap();
    root
}

/// Reads the folder every way a command does; any result but a panic passes.
fn open_every_way(dir: &Path) {
    let _ = read_training_record(dir);
    let _ = Checkpoint::load(dir, Device::Cpu);
    let _ = Checkpoint::load_for_latents(dir, Device::Cpu, 2, 1);
    let _ = TrainedModel::open(dir, PredictorChoice::Trained, Device::Cpu);
    let _ = TrainedModel::open(dir, PredictorChoice::RandomInit { seed: 1 }, Device::Cpu);
}

fn file_with(file: &'static str) -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    outside_bytes::around(bytes(file)).prop_map(move |b| (file, b))
}

proptest! {
    #![proptest_config(outside_bytes::config())]

    #[test]
    fn config_json_of_any_bytes_is_read_or_refused((file, content) in file_with(CONFIG_FILE)) {
        open_every_way(&copy_with(file, &content));
    }

    #[test]
    fn config_json_of_the_wrong_shape_is_refused(
        content in wrong_json::wrong_json(serde_json::from_slice(&bytes(CONFIG_FILE)).unwrap())
    ) {
        open_every_way(&copy_with(CONFIG_FILE, &content));
    }

    #[test]
    fn weights_and_statistics_of_any_bytes_are_read_or_refused(
        (file, content) in prop_oneof![file_with(WEIGHTS_FILE), file_with(STATS_FILE)]
    ) {
        open_every_way(&copy_with(file, &content));
    }
}

#[test]
fn the_example_is_valid() {
    let dir = &example().1;
    assert!(read_training_record(dir).unwrap().is_some());
    assert!(TrainedModel::open(dir, PredictorChoice::Trained, Device::Cpu).is_ok());
}

/// Found while writing these tests: `Checkpoint::load` built the predictor
/// `config.json` describes before reading the weights, so a config of
/// `"width": 1048576` asked libtorch for 13 trillion parameters (52 TB),
/// and sizes whose parameter count overflows `usize` wrapped silently.
#[test]
fn a_config_larger_than_its_weights_is_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    for f in FILES {
        std::fs::copy(example().1.join(f), dir.path().join(f)).unwrap();
    }
    let huge = |patch: serde_json::Value| {
        let mut value: serde_json::Value = serde_json::from_slice(&bytes(CONFIG_FILE)).unwrap();
        for (k, v) in patch.as_object().unwrap() {
            value[k] = v.clone();
        }
        std::fs::write(dir.path().join(CONFIG_FILE), value.to_string()).unwrap();
        Checkpoint::load(dir.path(), Device::Cpu).unwrap_err()
    };
    let err = huge(serde_json::json!({"width": 1u64 << 20}));
    assert!(
        matches!(err, CheckpointError::WeightsTooSmall { .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains(WEIGHTS_FILE) && msg.contains(CONFIG_FILE),
        "{msg}"
    );
    let err = huge(serde_json::json!({"width": 1u64 << 40, "depth": 1u64 << 40}));
    assert!(matches!(err, CheckpointError::Config { .. }), "{err}");
    assert!(err.to_string().contains(CONFIG_FILE), "{err}");
    let err = huge(serde_json::json!({"tokens_per_state": 1u64 << 30}));
    assert!(matches!(err, CheckpointError::Config { .. }), "{err}");
}
