//! The encoders against the reference implementation (transformers) on the
//! tiny random-weight fixtures of make_fixtures.py, loaded through the same
//! loaders as the real checkpoints.

mod common;

use common::{edited_copy, fixture, max_abs, synthetic_histories, tensors, HISTORY_SEED};
use plannable_encoders::{Dinov2, Encoder, VideoMaeV2, VideoPrism, Vjepa2};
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

/// transformers' VideoMAEModel, renamed into the VideoMAEv2 layout by
/// convert-weights (see make_fixtures.py), on frames prepared by
/// VideoMAEv2's own transform (OpenCV resize).
#[test]
fn videomaev2_matches_the_reference() {
    let model = VideoMaeV2::load(&fixture("videomaev2"), Device::Cpu).unwrap();
    let reference = tensors("videomaev2/reference.safetensors");
    assert_eq!(model.name(), "videomaev2-vit-w16-d2-p16-224");
    assert_eq!(model.output_shape(), ([8, 14, 14], 16));
    let histories = synthetic_histories(1, HISTORY_SEED, 16, 256);
    let tokens = model.encode(&histories).unwrap();
    assert_eq!(tokens.size(), [1, 8, 14, 14, 16]);
    check("videomaev2 encode", &tokens, &reference["encode"]);

    // A mean-pooling checkpoint (fc_norm, no final norm) outputs the tokens before that norm.
    let pooling = edited_copy(
        "videomaev2",
        |_| {},
        |c| c.replace("\"use_mean_pooling\": false", "\"use_mean_pooling\": true"),
    );
    let model = VideoMaeV2::load(pooling.path(), Device::Cpu).unwrap();
    check(
        "videomaev2 encode (mean pooling)",
        &model.encode(&histories).unwrap(),
        &reference["encode_unnormed"],
    );
    let err = model.forward_pixels(&tch::Tensor::zeros(
        [1, 8, 3, 224, 224],
        (tch::Kind::Float, Device::Cpu),
    ));
    assert!(err
        .unwrap_err()
        .to_string()
        .contains("[B, 16, 3, 224, 224]"));
}

/// transformers' VideoPrismVisionModel (attention logits soft-capped; the
/// tiny fixture caps at 2, where its logits of about 1 bend, instead of the
/// released 50).
#[test]
fn videoprism_matches_the_reference() {
    let model = VideoPrism::load(&fixture("videoprism"), Device::Cpu).unwrap();
    let reference = tensors("videoprism/reference.safetensors");
    assert_eq!(model.name(), "videoprism-vit-w16-d2-p18-288");
    assert_eq!(model.output_shape(), ([8, 16, 16], 16));
    let tokens = model
        .encode(&synthetic_histories(1, HISTORY_SEED, 16, 256))
        .unwrap();
    assert_eq!(tokens.size(), [1, 8, 16, 16, 16]);
    check("videoprism encode", &tokens, &reference["encode"]);
    // 3 frames of 36 x 54 pixels: both position tables interpolated.
    let hidden = model.forward_pixels(&reference["pixels_in"]).unwrap();
    check(
        "videoprism forward_pixels 3x36x54",
        &hidden,
        &reference["pixels_out"],
    );
}

/// Without its soft cap the fixture's attention would differ: the cap is
/// exercised, not idle.
#[test]
fn the_videoprism_fixture_needs_its_logit_cap() {
    let uncapped = edited_copy(
        "videoprism",
        |_| {},
        |c| {
            c.replace(
                "\"attn_logit_softcapping\": 2.0",
                "\"attn_logit_softcapping\": null",
            )
        },
    );
    let model = VideoPrism::load(uncapped.path(), Device::Cpu).unwrap();
    let reference = tensors("videoprism/reference.safetensors");
    let tokens = model
        .encode(&synthetic_histories(1, HISTORY_SEED, 16, 256))
        .unwrap();
    let err = max_abs(&tokens, &reference["encode"]);
    assert!(err > 1e-2, "max abs error without the cap {err:e}");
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
