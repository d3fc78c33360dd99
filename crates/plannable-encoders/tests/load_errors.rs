//! Loading fails early and clearly on the wrong folder, a missing tensor or
//! a tensor of the wrong shape, naming the tensor and both shapes.

mod common;

use common::{edited_copy, fixture};
use plannable_encoders::{Dinov2, LoadError, Vjepa2, WeightError};
use std::path::Path;
use tch::Device;

fn dinov2_err(dir: &Path) -> LoadError {
    Dinov2::load(dir, Device::Cpu)
        .err()
        .expect("loading should fail")
}

#[test]
fn a_missing_tensor_is_named_with_its_expected_shape() {
    let gone = "encoder.layer.1.mlp.fc1.weight";
    let dir = edited_copy("dinov2", |w| w.retain(|(n, _)| n != gone), |c| c);
    let err = dinov2_err(dir.path());
    assert!(
        matches!(&err, LoadError::Weights(WeightError::Missing { name, expected, .. })
            if name == gone && expected == &[128, 32]),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(msg.contains(gone) && msg.contains("[128, 32]"), "{msg}");
}

#[test]
fn a_wrong_shape_is_named_with_both_shapes() {
    let name = "embeddings.register_tokens";
    let dir = edited_copy(
        "dinov2_with_registers",
        |w| {
            for (n, t) in w.iter_mut() {
                if n == name {
                    *t = t.narrow(1, 0, 3);
                }
            }
        },
        |c| c,
    );
    let msg = dinov2_err(dir.path()).to_string();
    assert!(
        msg.contains(name) && msg.contains("[1, 3, 32]") && msg.contains("[1, 4, 32]"),
        "{msg}"
    );
}

#[test]
fn the_vjepa2_loader_refuses_a_dinov2_folder() {
    let err = Vjepa2::load(&fixture("dinov2"), Device::Cpu).err().unwrap();
    assert!(matches!(err, LoadError::WrongModel { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("model_type `dinov2`") && msg.contains("expected vjepa2"),
        "{msg}"
    );
}

#[test]
fn the_vjepa2_loader_refuses_dinov2_weights_under_a_vjepa2_config() {
    let dir = edited_copy(
        "dinov2",
        |_| {},
        |_| std::fs::read_to_string(fixture("vjepa2/config.json")).unwrap(),
    );
    let msg = Vjepa2::load(dir.path(), Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("no tensor `encoder.embeddings.patch_embeddings.proj.weight`"),
        "{msg}"
    );
}

#[test]
fn the_dinov2_loader_refuses_a_vjepa2_folder() {
    let msg = dinov2_err(&fixture("vjepa2")).to_string();
    assert!(
        msg.contains("model_type `vjepa2`")
            && msg.contains("expected dinov2 or dinov2_with_registers"),
        "{msg}"
    );
}

#[test]
fn unsupported_settings_are_named() {
    // The DINOv2 fixture's error message with `from` replaced by `to` in its config.json.
    let refusal = |from: &str, to: &str| {
        let dir = edited_copy("dinov2", |_| {}, |c| c.replace(from, to));
        dinov2_err(dir.path()).to_string()
    };
    let msg = refusal("\"use_swiglu_ffn\": false", "\"use_swiglu_ffn\": true");
    assert!(msg.contains("use_swiglu_ffn"), "{msg}");
    let msg = refusal("\"hidden_act\": \"gelu\"", "\"hidden_act\": \"gelu_new\"");
    assert!(msg.contains("hidden_act `gelu_new`"), "{msg}");
}

#[test]
fn a_missing_folder_names_config_json() {
    let msg = dinov2_err(Path::new("/nonexistent/dinov2")).to_string();
    assert!(msg.contains("/nonexistent/dinov2/config.json"), "{msg}");
}
