//! V-JEPA 2-AC against its PyTorch reference on tiny random weights.
//!
//! `python -m plannable_tools.vjepa2_ac_reference` (a torch-only
//! transcription of facebookresearch/vjepa2's predictor, encoder, pose
//! update and rollout, python/plannable_tools/vjepa2_ac_reference.py)
//! writes a checkpoint shaped like `vjepa2-ac-vitg.pt` (image 64, patch
//! 16: a 4 x 4 grid; encoder 192 wide with 3 heads of 64, predictor 128 wide
//! with 2 heads of 64, so RoPE's 20/20/20 + 4 split is exercised; 2 blocks
//! each) and the reference's outputs; `convert-weights` converts it and the
//! Rust loaders load the folder, so names, conversion and numbers are
//! checked together. It needs the project virtualenv (torch, scipy,
//! safetensors), as the build does.

mod common;

use common::max_abs;
use plannable_encoders::convert::{convert_weights, Conversion};
use plannable_encoders::python_tools::PythonTools;
use plannable_encoders::vjepa2_ac::{
    actions_from_states, compute_new_pose, l1_energy, normalize_reps,
};
use plannable_encoders::{zoo, Encoder, Vjepa2AcEncoder, Vjepa2AcPredictor};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use tch::{Device, Kind, Tensor};

/// Relative tolerance (max abs error over the reference's max abs) in float32.
const REL_TOL: f64 = 2e-5;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tools() -> PythonTools {
    PythonTools {
        python: root().join(".venv/bin/python"),
        path: root().join("python"),
    }
}

/// The reference's folder: `official.pt`, `reference.safetensors` and
/// `converted/` (what convert-weights makes of the checkpoint); made once per run.
fn reference_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("vjepa2_ac_parity");
        let _ = std::fs::remove_dir_all(&dir);
        let out = tools()
            .module("vjepa2_ac_reference")
            .arg("--out")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "the reference failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let conversion = Conversion {
            encoder: "vjepa2-ac".into(),
            input: dir.join("official.pt"),
            out: dir.join("converted"),
            num_heads: Some(3),
            image_size: Some(64),
            key: None,
            allow_pickle: false,
        };
        convert_weights(&tools(), &conversion).unwrap();
        dir
    })
}

fn reference() -> HashMap<String, Tensor> {
    Tensor::read_safetensors(reference_dir().join("reference.safetensors"))
        .unwrap()
        .into_iter()
        .collect()
}

fn converted() -> PathBuf {
    reference_dir().join("converted")
}

/// Asserts `got` matches `want` to [`REL_TOL`] of `want`'s scale; prints both errors.
fn check(what: &str, got: &Tensor, want: &Tensor) {
    let abs = max_abs(got, want);
    let scale = want.to_kind(Kind::Double).abs().max().double_value(&[]);
    let rel = abs / scale;
    eprintln!("{what}: max abs error {abs:.3e}, relative {rel:.3e}");
    assert!(
        rel < REL_TOL,
        "{what}: relative error {rel:e} exceeds {REL_TOL:e}"
    );
}

#[test]
fn the_predictor_matches_the_reference_on_one_and_three_frames() {
    let r = reference();
    let model = Vjepa2AcPredictor::load(&converted(), Device::Cpu).unwrap();
    assert_eq!(model.config().tokens_per_frame(), 16);
    for t in [1, 3] {
        let case = |name: &str| &r[&format!("predict_t{t}_{name}")];
        let out = model
            .forward(case("z"), case("actions"), case("states"))
            .unwrap();
        check(&format!("predictor T={t}"), &out, case("out"));
    }
}

#[test]
fn the_rollout_matches_the_reference_with_one_and_two_context_frames() {
    let r = reference();
    let model = Vjepa2AcPredictor::load(&converted(), Device::Cpu).unwrap();
    for c in [1, 2] {
        let case = |name: &str| &r[&format!("rollout_c{c}_{name}")];
        let rollout = model
            .rollout(
                case("context"),
                case("states"),
                case("actions"),
                case("candidates"),
            )
            .unwrap();
        assert_eq!(rollout.latents.size(), [4, 3, 16, 192]);
        check(
            &format!("rollout C={c} latents"),
            &rollout.latents,
            case("out"),
        );
        check(
            &format!("rollout C={c} states"),
            &rollout.states,
            case("out_states"),
        );
        let imagined = model
            .imagine(
                case("context"),
                case("states"),
                case("actions"),
                case("candidates"),
            )
            .unwrap();
        assert!(imagined.equal(&rollout.latents));
    }
}

#[test]
fn the_encoder_matches_the_reference() {
    let r = reference();
    let model = Vjepa2AcEncoder::load(&converted(), Device::Cpu).unwrap();
    assert_eq!(model.name(), "vjepa2-ac-vit-w192-d2-p16-64");
    assert_eq!(model.output_shape(), ([1, 4, 4], 192));
    let out = model.encode_images(&r["encode_images"]).unwrap();
    check("encoder (normalized images)", &out, &r["encode_out"]);
    let out = model.encode_frames(&r["frames"]).unwrap();
    check("encoder (uint8 frames)", &out, &r["frames_out"]);
}

#[test]
fn poses_match_scipy() {
    let r = reference();
    let err = max_abs(&actions_from_states(&r["diffs_states"]), &r["diffs_out"]);
    eprintln!("actions_from_states vs poses_to_diffs: max abs error {err:.3e}");
    assert!(err < 1e-9, "{err:e}");
    let new = compute_new_pose(&r["pose_in"], &r["pose_action"]);
    let err = max_abs(&new, &r["pose_out"]);
    eprintln!("compute_new_pose vs mpc_utils: max abs error {err:.3e}");
    assert!(err < 1e-9, "{err:e}");
}

#[test]
fn the_zoo_encodes_the_last_frame_of_each_history() {
    let loaded = zoo::load("vjepa2-ac", Some(&converted()), Device::Cpu).unwrap();
    assert_eq!(loaded.encoder.name(), "vjepa2-ac-vit-w192-d2-p16-64");
    let histories = common::synthetic_histories(2, common::HISTORY_SEED, 16, 256);
    let tokens = loaded.encoder.encode(&histories).unwrap();
    assert_eq!(tokens.size(), [2, 1, 4, 4, 192]);
    // Only the last frame counts; each token is layer-normed.
    let other = histories.copy();
    let _ = other.narrow(1, 0, 15).fill_(0);
    assert!(loaded.encoder.encode(&other).unwrap().equal(&tokens));
    let mean = tokens
        .mean_dim(-1, false, Kind::Float)
        .abs()
        .max()
        .double_value(&[]);
    assert!(mean < 1e-5, "{mean}");
}

#[test]
fn energy_and_normalization_are_the_references() {
    let x = Tensor::randn([2, 3, 16, 8], (Kind::Float, Device::Cpu));
    let n = normalize_reps(&x);
    let by_hand =
        (&x - x.mean_dim(-1, true, Kind::Float)) / (x.var_dim(-1, false, true) + 1e-5).sqrt();
    assert!(max_abs(&n, &by_hand) < 1e-5);
    let goal = Tensor::randn([16, 8], (Kind::Float, Device::Cpu));
    let e = l1_energy(&n.select(1, 2), &goal);
    assert_eq!(e.size(), [2]);
    let want = (n.get(1).get(2) - &goal).abs().mean(Kind::Float);
    assert!((e.get(1) - want).abs().double_value(&[]) < 1e-6);
}

#[test]
fn inputs_of_the_wrong_shape_are_refused() {
    let model = Vjepa2AcPredictor::load(&converted(), Device::Cpu).unwrap();
    let f = |s: &[i64]| Tensor::zeros(s, (Kind::Float, Device::Cpu));
    let msg = model
        .forward(&f(&[1, 17, 192]), &f(&[1, 1, 7]), &f(&[1, 1, 7]))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("[B, T * 16, 192]"), "{msg}");
    let msg = model
        .forward(&f(&[1, 32, 192]), &f(&[1, 1, 7]), &f(&[1, 2, 7]))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("actions") && msg.contains("[1, 2, 7]"),
        "{msg}"
    );
    let msg = model
        .forward(&f(&[1, 33 * 16, 192]), &f(&[1, 33, 7]), &f(&[1, 33, 7]))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("33 frames exceed the predictor's 32"), "{msg}");
    let msg = model
        .imagine(&f(&[2, 16, 192]), &f(&[2, 7]), &f(&[0, 7]), &f(&[3, 1, 7]))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("context actions") && msg.contains("[1, 7]"),
        "{msg}"
    );
}

#[test]
fn a_folder_without_the_predictor_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        converted().join("config.json"),
        dir.path().join("config.json"),
    )
    .unwrap();
    std::fs::copy(
        converted().join("model.safetensors"),
        dir.path().join("model.safetensors"),
    )
    .unwrap();
    assert!(Vjepa2AcEncoder::load(dir.path(), Device::Cpu).is_ok());
    let msg = Vjepa2AcPredictor::load(dir.path(), Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("predictor.safetensors"), "{msg}");
}

/// The time of one imagination call (B = 100 candidates, K = 5 steps, C =
/// 1 context frame) on the tiny model; run with `--ignored --nocapture`.
#[test]
#[ignore]
fn time_one_imagination() {
    let model = Vjepa2AcPredictor::load(&converted(), Device::Cpu).unwrap();
    let context = normalize_reps(&Tensor::randn([1, 16, 192], (Kind::Float, Device::Cpu)));
    let states = Tensor::zeros([1, 7], (Kind::Float, Device::Cpu));
    let actions = Tensor::zeros([0, 7], (Kind::Float, Device::Cpu));
    let candidates = Tensor::randn([100, 5, 7], (Kind::Float, Device::Cpu)) * 0.05;
    let _ = model
        .imagine(&context, &states, &actions, &candidates)
        .unwrap();
    let start = std::time::Instant::now();
    let runs = 5;
    for _ in 0..runs {
        let _ = model
            .imagine(&context, &states, &actions, &candidates)
            .unwrap();
    }
    eprintln!(
        "imagine B=100 K=5 C=1 (tiny): {:.1} ms per call, {} threads",
        start.elapsed().as_secs_f64() * 1000.0 / runs as f64,
        tch::get_num_threads()
    );
}

#[test]
fn tensors_beyond_the_config_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for file in ["config.json", "model.safetensors", "predictor.safetensors"] {
        std::fs::copy(converted().join(file), dir.path().join(file)).unwrap();
    }
    let config = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
    // One predictor block fewer in the config than in the file.
    let edited = config.replacen(
        "\"depth\": 2,\n    \"num_heads\": 2",
        "\"depth\": 1,\n    \"num_heads\": 2",
        1,
    );
    assert_ne!(edited, config);
    std::fs::write(dir.path().join("config.json"), edited).unwrap();
    let msg = Vjepa2AcPredictor::load(dir.path(), Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("holds 36 tensors where the config describes 24"),
        "{msg}"
    );
}
