//! `convert-weights` end to end: a random checkpoint with the official key
//! names and tiny sizes (python/plannable_tools/checkpoints.py) is converted
//! by the Python converter, loaded by the Rust loader and run. This checks
//! names, shapes and the plumbing, not numbers (the parity tests do that).
//! It needs the project virtualenv (.venv with torch), as the build does.

mod common;

use common::{synthetic_histories, HISTORY_SEED};
use plannable_core::Classify;
use plannable_encoders::convert::{convert_weights, Conversion, ConvertError};
use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::zoo;
use std::path::{Path, PathBuf};
use tch::Device;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tools() -> PythonTools {
    PythonTools {
        python: root().join(".venv/bin/python"),
        path: root().join("python"),
    }
}

/// Writes a tiny random official checkpoint of `encoder` into `dir`.
fn checkpoint(encoder: &str, dir: &Path) -> PathBuf {
    let ext = match encoder {
        "videomaev2" => "pth",
        "vjepa2.1" => "pt",
        _ => "npz",
    };
    let path = dir.join(format!("official.{ext}"));
    let tools = tools();
    let status = std::process::Command::new(&tools.python)
        .args([
            "-m",
            "plannable_tools.checkpoints",
            "--encoder",
            encoder,
            "--out",
        ])
        .arg(&path)
        .env("PYTHONPATH", &tools.path)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "writing the {encoder} checkpoint failed");
    path
}

fn conversion(encoder: &str, input: PathBuf, out: PathBuf) -> Conversion {
    Conversion {
        encoder: encoder.into(),
        input,
        out,
        num_heads: Some(2),
        image_size: None,
        key: None,
        allow_pickle: false,
    }
}

/// Converts, loads through the zoo and encodes one history.
fn round_trip(encoder: &str, name: &str, grid: [usize; 3], dim: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let input = checkpoint(encoder, tmp.path());
    let out = tmp.path().join("converted");
    let summary = convert_weights(&tools(), &conversion(encoder, input, out.clone()))
        .unwrap_or_else(|e| panic!("{encoder}: {e}"));
    assert!(summary.starts_with("converted official."), "{summary}");
    let loaded = zoo::load(encoder, Some(&out), Device::Cpu).unwrap();
    assert_eq!(loaded.encoder.name(), name);
    assert_eq!(loaded.encoder.output_shape(), (grid, dim));
    let tokens = loaded
        .encoder
        .encode(&synthetic_histories(1, HISTORY_SEED, 16, 256))
        .unwrap();
    let [t, h, w] = grid.map(|g| g as i64);
    assert_eq!(tokens.size(), [1, t, h, w, dim as i64]);
    let finite = tokens.isfinite().all().int64_value(&[]) == 1;
    assert!(finite, "{encoder}: non-finite tokens");
    assert!(
        tokens.std(true).double_value(&[]) > 1e-3,
        "{encoder}: constant tokens"
    );
}

#[test]
fn a_videomaev2_release_converts_loads_and_encodes() {
    round_trip(
        "videomaev2",
        "videomaev2-vit-w16-d2-p16-224",
        [8, 14, 14],
        16,
    );
}

#[test]
fn a_vjepa2_1_release_converts_loads_and_encodes() {
    round_trip("vjepa2.1", "vjepa2.1-vit-w24-d2-p16-384", [8, 24, 24], 24);
}

#[test]
fn a_videoprism_release_converts_loads_and_encodes() {
    round_trip(
        "videoprism",
        "videoprism-vit-w16-d2-p18-288",
        [8, 16, 16],
        16,
    );
}

#[test]
fn refusals_are_input_errors_with_the_converters_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let refusal = |encoder: &str, input: PathBuf| {
        let err = convert_weights(
            &tools(),
            &conversion(encoder, input, tmp.path().join("out")),
        )
        .unwrap_err();
        assert!(err.is_input_error(), "{err}");
        match err {
            ConvertError::Refused(m) => m,
            other => panic!("not a refusal: {other}"),
        }
    };
    let npz = checkpoint("videoprism", tmp.path());
    let msg = refusal("vjepa2.1", npz);
    assert!(msg.contains("is not a PyTorch checkpoint"), "{msg}");
    let pth = checkpoint("videomaev2", tmp.path());
    let msg = refusal("vjepa2.1", pth.clone());
    assert!(
        msg.contains("has no ema_encoder or target_encoder state dict"),
        "{msg}"
    );
    let msg = refusal("videoprism", pth);
    assert!(msg.contains("the Flax .npz"), "{msg}");
    let err = convert_weights(
        &tools(),
        &conversion("dinov2", tmp.path().join("x"), tmp.path().join("out")),
    )
    .unwrap_err();
    assert!(err.to_string().contains("has no converter"), "{err}");
}
