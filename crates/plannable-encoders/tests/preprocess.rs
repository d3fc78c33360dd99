//! The evaluation transforms against the reference processors
//! (transformers' BitImageProcessor and VJEPA2VideoProcessor, torchvision
//! backend; VideoMAEv2's own transform with OpenCV), see make_fixtures.py.

mod common;

use common::{max_abs, synthetic_histories, tensors, HISTORY_SEED};
use plannable_encoders::preprocess::{EvalTransform, Filter, IMAGENET_MEAN, IMAGENET_STD};
use tch::Device;

/// One grey level after normalisation is about 1/(255 * 0.225) = 0.017, so
/// this tolerance only admits float rounding, never a different pixel.
const TOL: f64 = 1e-5;

fn check(what: &str, transform: &EvalTransform, frames: &tch::Tensor, want: &tch::Tensor) {
    let got = transform.apply(frames, Device::Cpu);
    let err = max_abs(&got, want);
    eprintln!("{what}: max abs error {err:.3e}");
    assert!(err < TOL, "{what}: max abs error {err:e}");
}

#[test]
fn the_real_transforms_match_the_reference_processors() {
    let reference = tensors("preprocess.safetensors");
    let frames = synthetic_histories(1, HISTORY_SEED, 16, 256).get(0);
    // DINOv2: the last frame; 256x256 is not resized, only cropped to 224.
    check(
        "dinov2 256x256",
        &EvalTransform::dinov2(),
        &frames.narrow(0, 15, 1),
        &reference["dinov2"],
    );
    // V-JEPA 2: every frame upscaled to 292 (bilinear), cropped to 256.
    check(
        "vjepa2 256x256",
        &EvalTransform::vjepa2(256),
        &frames.narrow(0, 14, 2),
        &reference["vjepa2"],
    );
}

#[test]
fn odd_sizes_match_the_reference_processors() {
    let reference = tensors("preprocess.safetensors");
    // 37 x 45 downscaled to 32 x 38 bicubic, cropped to 28.
    let bicubic = EvalTransform::new(32, Filter::Bicubic, 28, IMAGENET_MEAN, IMAGENET_STD);
    check(
        "bicubic 37x45",
        &bicubic,
        &reference["small_image_in"],
        &reference["small_image"],
    );
    // 30 x 26 downscaled to 25 x 22 bilinear, cropped to 20.
    check(
        "bilinear 30x26",
        &EvalTransform::vjepa2(20),
        &reference["small_video_in"],
        &reference["small_video"],
    );
}

#[test]
fn videomaev2_resizes_like_opencv_bit_for_bit() {
    let reference = tensors("preprocess.safetensors");
    let frame = synthetic_histories(1, HISTORY_SEED, 16, 256)
        .get(0)
        .narrow(0, 15, 1);
    // cv2.resize(.., (224, 224), INTER_LINEAR) in uint8, normalised here as the transform does.
    let resized = reference["videomaev2_resized"]
        .permute([2, 0, 1])
        .unsqueeze(0);
    let mean = tch::Tensor::from_slice(&IMAGENET_MEAN.map(|m| (255.0 * m) as f32)).view([3, 1, 1]);
    let std = tch::Tensor::from_slice(&IMAGENET_STD.map(|s| (255.0 * s) as f32)).view([3, 1, 1]);
    let want = (resized.to_kind(tch::Kind::Float) - mean) / std;
    check(
        "videomaev2 256x256",
        &EvalTransform::videomaev2(224),
        &frame,
        &want,
    );
    // 30 x 26 resized to 25 x 22, cropped at int(round(1.5)) = 2 rows from the top.
    check(
        "videomaev2 30x26",
        &EvalTransform::videomaev2(22),
        &reference["small_video_in"],
        &reference["videomaev2_small"],
    );
}
