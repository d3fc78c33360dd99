//! The encoders against the reference implementation (transformers) on the
//! tiny random-weight fixtures of make_fixtures.py, loaded through the same
//! loaders as the real checkpoints.

mod common;

use common::{edited_copy, fixture, max_abs, synthetic_histories, tensors, HISTORY_SEED};
use plannable_encoders::{Dinov2, Encoder, LoadError, Precision, VideoMaeV2, VideoPrism, Vjepa2};
use std::collections::HashMap;
use std::path::Path;
use tch::{Device, Tensor};

/// The tolerance of every model-output comparison.
const TOL: f64 = 1e-4;

fn check(what: &str, got: &tch::Tensor, want: &tch::Tensor) {
    let err = max_abs(got, want);
    eprintln!("{what}: max abs error {err:.3e}");
    assert!(err < TOL, "{what}: max abs error {err:e} exceeds {TOL:e}");
}

/// Loads fixture `folder` with `load`, checks the encoder's name and
/// output shape, and its tokens for `batch` synthetic histories against the
/// reference's `encode`; returns the encoder and the reference tensors.
fn check_encode<E: Encoder>(
    folder: &str,
    load: impl FnOnce(&Path, Device) -> Result<E, LoadError>,
    name: &str,
    shape: ([usize; 3], usize),
    batch: i64,
) -> (E, HashMap<String, Tensor>) {
    let model = load(&fixture(folder), Device::Cpu).unwrap();
    let reference = tensors(&format!("{folder}/reference.safetensors"));
    assert_eq!(model.name(), name);
    assert_eq!(model.output_shape(), shape);
    let tokens = model
        .encode(&synthetic_histories(batch, HISTORY_SEED, 16, 256))
        .unwrap();
    let ([t, h, w], d) = shape;
    assert_eq!(
        tokens.size(),
        [batch, t as i64, h as i64, w as i64, d as i64]
    );
    check(&format!("{folder} encode"), &tokens, &reference["encode"]);
    (model, reference)
}

/// Checks `forward` (an encoder's `forward_pixels`) on the reference's
/// `CASE_in` against its `CASE_out`; `what` names the check.
fn check_pixels<E: std::fmt::Debug>(
    what: &str,
    forward: impl Fn(&Tensor) -> Result<Tensor, E>,
    reference: &HashMap<String, Tensor>,
    case: &str,
) {
    let hidden = forward(&reference[&format!("{case}_in")]).unwrap();
    check(what, &hidden, &reference[&format!("{case}_out")]);
}

fn check_dinov2(folder: &str, name: &str) {
    let (model, reference) = check_encode(folder, Dinov2::load, name, ([1, 16, 16], 32), 2);
    let case = format!("{folder} forward_pixels 42x70");
    check_pixels(&case, |x| model.forward_pixels(x), &reference, "pixels");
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
    let (model, reference) = check_encode(
        "vjepa2",
        Vjepa2::load,
        "vjepa2-vit-w64-d2-p16-256",
        ([8, 16, 16], 64),
        1,
    );
    let forward = |x: &Tensor| model.forward_pixels(x);
    check_pixels(
        "vjepa2 forward_pixels 3x64x48",
        forward,
        &reference,
        "pixels",
    );
    check_pixels(
        "vjepa2 forward_pixels 1x32x32",
        forward,
        &reference,
        "single",
    );
}

/// transformers' VideoMAEModel, renamed into the VideoMAEv2 layout by
/// convert-weights (see make_fixtures.py), on frames prepared by
/// VideoMAEv2's own transform (OpenCV resize).
#[test]
fn videomaev2_matches_the_reference() {
    let (_, reference) = check_encode(
        "videomaev2",
        VideoMaeV2::load,
        "videomaev2-vit-w16-d2-p16-224",
        ([8, 14, 14], 16),
        1,
    );
    let histories = synthetic_histories(1, HISTORY_SEED, 16, 256);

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
    let (model, reference) = check_encode(
        "videoprism",
        VideoPrism::load,
        "videoprism-vit-w16-d2-p18-288",
        ([8, 16, 16], 16),
        1,
    );
    // 3 frames of 36 x 54 pixels: both position tables interpolated.
    let forward = |x: &Tensor| model.forward_pixels(x);
    check_pixels(
        "videoprism forward_pixels 3x36x54",
        forward,
        &reference,
        "pixels",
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

/// `--precision bf16` against fp32 on fixture `folder`: every output token's
/// cosine to the fp32 token is at least 0.999 (issue 16's parity bar), the
/// output stays float32, and fp32 is still the reference's within [`TOL`].
fn check_bf16<E: Encoder>(
    folder: &str,
    load: impl FnOnce(&Path, Device) -> Result<E, LoadError>,
    batch: i64,
) {
    let mut model = load(&fixture(folder), Device::Cpu).unwrap();
    let histories = synthetic_histories(batch, HISTORY_SEED, 16, 256);
    let fp32 = model.encode(&histories).unwrap();
    check(
        &format!("{folder} encode (fp32)"),
        &fp32,
        &tensors(&format!("{folder}/reference.safetensors"))["encode"],
    );
    assert!(model.set_precision(Precision::Bf16));
    let bf16 = model.encode(&histories).unwrap();
    assert_eq!(bf16.kind(), tch::Kind::Float);
    assert_eq!(bf16.size(), fp32.size());
    let d = *fp32.size().last().unwrap();
    let cos = Tensor::cosine_similarity(&fp32.reshape([-1, d]), &bf16.reshape([-1, d]), 1, 1e-12);
    let min = cos.min().double_value(&[]);
    let mean = cos.mean(tch::Kind::Double).double_value(&[]);
    eprintln!("{folder} bf16 vs fp32: token cosine min {min:.6}, mean {mean:.6}");
    assert!(min >= 0.999, "{folder}: min token cosine {min} below 0.999");
}

#[test]
fn bf16_dinov2_keeps_a_cosine_of_0_999_to_fp32() {
    check_bf16("dinov2", Dinov2::load, 2);
    check_bf16("dinov2_with_registers", Dinov2::load, 2);
}

#[test]
fn bf16_vjepa2_keeps_a_cosine_of_0_999_to_fp32() {
    check_bf16("vjepa2", Vjepa2::load, 1);
}

#[test]
fn bf16_videomaev2_keeps_a_cosine_of_0_999_to_fp32() {
    check_bf16("videomaev2", VideoMaeV2::load, 1);
}

#[test]
fn bf16_videoprism_keeps_a_cosine_of_0_999_to_fp32() {
    check_bf16("videoprism", VideoPrism::load, 1);
}

#[test]
fn weight_free_encoders_refuse_bf16() {
    let mut pixels = plannable_encoders::Pixels;
    assert!(!pixels.set_precision(Precision::Bf16));
    assert!(pixels.set_precision(Precision::Fp32));
}
