//! The released V-JEPA 2-AC measured zero-shot by `plannable range`
//! (PROTOCOL.md section 7), on random weights with the real key names (the
//! official checkpoint cannot be downloaded here): the project's torch
//! reference writes a tiny checkpoint, `convert-weights` converts it, its
//! encoder encodes the LeRobot-written Bridge fixture, and `range
//! --checkpoint vjepa2-ac=DIR` ranks the demonstrations' state-difference
//! actions among gaussian-matched alternatives.

mod common;

use common::{ok, plannable, refused};
use plannable_data::lerobot::LeRobotDataset;
use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::vjepa2_ac::actions_from_states;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../plannable-data/tests/fixtures/bridge-v30")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Per-dimension population std of rows of `width`.
fn column_std(values: &[f64], width: usize) -> Vec<f64> {
    let n = (values.len() / width) as f64;
    (0..width)
        .map(|d| {
            let column: Vec<f64> = values.iter().skip(d).step_by(width).copied().collect();
            let mean = column.iter().sum::<f64>() / n;
            (column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
        })
        .collect()
}

/// The training episodes' actions of the fixture two ways: from the
/// recorded state differences (V-JEPA 2-AC's convention, pad dropped) and
/// as the dataset records them.
fn training_actions() -> (Vec<f64>, Vec<f64>) {
    let ds = LeRobotDataset::open(fixture()).unwrap();
    let (mut from_states, mut recorded) = (Vec::new(), Vec::new());
    // Every fifth episode (index 4) validates.
    for meta in ds.episodes().iter().filter(|m| m.episode_index % 5 != 4) {
        let ep = ds.read_episode(meta.episode_index).unwrap();
        let state = ep.column("observation.state").unwrap().as_f32().unwrap();
        let poses: Vec<f32> = state
            .chunks_exact(8)
            .flat_map(|s| [&s[..6], &s[7..8]].concat())
            .collect();
        let diffs = actions_from_states(&Tensor::from_slice(&poses).reshape([-1, 7]));
        let diffs: Vec<f64> = Vec::try_from(diffs.to_kind(Kind::Double).reshape([-1])).unwrap();
        from_states.extend(diffs);
        let action = ep.column("action").unwrap().as_f32().unwrap();
        recorded.extend(action[..action.len() - 7].iter().map(|v| *v as f64));
    }
    (from_states, recorded)
}

#[test]
fn the_released_model_ranks_state_difference_actions_on_bridge_data() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("vjepa2_ac_range");
    let _ = std::fs::remove_dir_all(&dir);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let tools = PythonTools {
        python: root.join(".venv/bin/python"),
        path: root.join("python"),
    };
    ok(tools
        .module("vjepa2_ac_reference")
        .arg("--out")
        .arg(dir.join("reference")));
    let model = dir.join("vjepa2-ac");
    ok(plannable()
        .args(["convert-weights", "--encoder", "vjepa2-ac"])
        .arg("--input")
        .arg(dir.join("reference/official.pt"))
        .arg("--out")
        .arg(&model)
        .args(["--num-heads", "3", "--image-size", "64"]));
    let cache = dir.join("cache");
    ok(plannable()
        .args(["encode", "--encoder", "vjepa2-ac", "--tokens", "1x4x4"])
        .arg("--weights")
        .arg(&model)
        .arg("--dataset")
        .arg(fixture())
        .arg("--out")
        .arg(&cache));
    let range = |out: &str, extra: &[&str]| {
        ok(plannable()
            .arg("range")
            .arg("--checkpoint")
            .arg(format!("vjepa2-ac={}", model.display()))
            .arg("--cache")
            .arg(&cache)
            .arg("--out")
            .arg(dir.join(out))
            .args(["--lookahead", "1,2,3", "--horizon", "3"])
            .args(extra));
        json(&dir.join(out).join("range.json"))
    };
    let result = range("range", &["--alternatives", "gaussian-matched"]);
    let measured = &result["models"][0];
    assert_eq!(measured["label"], "vjepa2-ac");
    assert_eq!(measured["config"]["action_dim"], 7);
    assert_eq!(measured["config"]["tokens_per_state"], 16);
    assert_eq!(result["demonstrations"], "all-no-success-filter");
    assert!(!result["windows"].as_array().unwrap().is_empty());
    // The alternatives were drawn at the scale of the state-difference
    // actions, which differ from the dataset's recorded actions (gripper
    // delta against absolute gripper; composed against subtracted angles).
    let scale = &result["action_scales"][0];
    assert_eq!(scale["model"], "vjepa2-ac");
    let std: Vec<f64> = serde_json::from_value(scale["std"].clone()).unwrap();
    let (from_states, recorded) = training_actions();
    let (want, other) = (column_std(&from_states, 7), column_std(&recorded, 7));
    for d in 0..7 {
        assert!(
            (std[d] - want[d]).abs() <= 1e-6 * (1.0 + want[d]),
            "dimension {d}: {} against {}",
            std[d],
            want[d]
        );
    }
    assert!(
        (want[6] - other[6]).abs() > 1e-3,
        "the gripper columns must tell the conventions apart"
    );
    // Its energy, beside the cosine.
    let l1 = range("range-l1", &["--distance", "l1"]);
    assert_eq!(l1["config"]["distance"], "l1");
    assert_ne!(
        l1["windows"][0]["expert_score"],
        result["windows"][0]["expert_score"]
    );
    // Latents of another encoder are refused, naming the command that makes them.
    let thumbnail = dir.join("thumbnail");
    ok(plannable()
        .arg("encode")
        .arg("--dataset")
        .arg(fixture())
        .arg("--out")
        .arg(&thumbnail));
    let line = refused(
        plannable()
            .arg("range")
            .arg("--checkpoint")
            .arg(&model)
            .arg("--cache")
            .arg(&thumbnail)
            .arg("--out")
            .arg(dir.join("refused")),
    );
    assert!(line.contains("--encoder vjepa2-ac"), "{line}");
}
