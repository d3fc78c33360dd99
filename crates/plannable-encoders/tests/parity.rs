//! The encoders against the reference implementation (transformers) on the
//! tiny random-weight fixtures of make_fixtures.py, loaded through the same
//! loaders as the real checkpoints.

mod common;

use common::{fixture, max_abs, synthetic_histories, tensors, HISTORY_SEED};
use plannable_encoders::{Dinov2, Encoder, Vjepa2};
use tch::Device;

/// The tolerance of every model-output comparison.
const TOL: f64 = 1e-4;

fn check(what: &str, got: &tch::Tensor, want: &tch::Tensor) {
    let err = max_abs(got, want);
    eprintln!("{what}: max abs error {err:.3e}");
    assert!(err < TOL, "{what}: max abs error {err:e} exceeds {TOL:e}");
}

fn check_dinov2(folder: &str, name: &str) {
    let model = Dinov2::load(&fixture(folder), Device::Cpu).unwrap();
    let reference = tensors(&format!("{folder}/reference.safetensors"));
    assert_eq!(model.name(), name);
    assert_eq!(model.output_shape(), ([1, 16, 16], 32));

    let tokens = model
        .encode(&synthetic_histories(2, HISTORY_SEED, 16, 256))
        .unwrap();
    assert_eq!(tokens.size(), [2, 1, 16, 16, 32]);
    check(&format!("{folder} encode"), &tokens, &reference["encode"]);

    let hidden = model.forward_pixels(&reference["pixels_in"]).unwrap();
    check(
        &format!("{folder} forward_pixels 42x70"),
        &hidden,
        &reference["pixels_out"],
    );
}

#[test]
fn dinov2_matches_the_reference() {
    check_dinov2("dinov2", "dinov2-vit-w32-d2-p14");
}

#[test]
fn dinov2_with_registers_matches_the_reference() {
    check_dinov2("dinov2_with_registers", "dinov2-reg-vit-w32-d2-p14");
}

#[test]
fn vjepa2_matches_the_reference() {
    let model = Vjepa2::load(&fixture("vjepa2"), Device::Cpu).unwrap();
    let reference = tensors("vjepa2/reference.safetensors");
    assert_eq!(model.name(), "vjepa2-vit-w64-d2-p16-256");
    assert_eq!(model.output_shape(), ([8, 16, 16], 64));

    let tokens = model
        .encode(&synthetic_histories(1, HISTORY_SEED, 16, 256))
        .unwrap();
    assert_eq!(tokens.size(), [1, 8, 16, 16, 64]);
    check("vjepa2 encode", &tokens, &reference["encode"]);

    let hidden = model.forward_pixels(&reference["pixels_in"]).unwrap();
    check(
        "vjepa2 forward_pixels 3x64x48",
        &hidden,
        &reference["pixels_out"],
    );

    let hidden = model.forward_pixels(&reference["single_in"]).unwrap();
    check(
        "vjepa2 forward_pixels 1x32x32",
        &hidden,
        &reference["single_out"],
    );
}

#[test]
fn encoders_reject_bad_histories() {
    let model = Dinov2::load(&fixture("dinov2"), Device::Cpu).unwrap();
    let err = model.encode(&tch::Tensor::zeros(
        [1, 16, 224, 224, 3],
        (tch::Kind::Uint8, Device::Cpu),
    ));
    assert!(err
        .unwrap_err()
        .to_string()
        .contains("[B, 16, 256, 256, 3]"));
    let err = model.forward_pixels(&tch::Tensor::zeros(
        [1, 4, 28, 28],
        (tch::Kind::Float, Device::Cpu),
    ));
    assert!(err
        .unwrap_err()
        .to_string()
        .contains("[B, 3, H >= 14, W >= 14]"));
}
