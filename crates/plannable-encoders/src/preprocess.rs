//! The evaluation transforms of the Hugging Face image and video processors,
//! reproduced exactly: resize the shortest edge, center crop, rescale by
//! 1/255 and normalise with a per-channel mean and std.
//!
//! The reference is transformers' torchvision backend
//! (`image_processing_backends.py`, `TorchvisionBackend.resize`,
//! `.center_crop`, `.rescale_and_normalize`), shared by image processors such
//! as `BitImageProcessor` (DINOv2) and by `BaseVideoProcessor` (V-JEPA 2):
//!
//! - resize: the output size is `get_resize_output_image_size(..,
//!   default_to_square=False)` (`image_transforms.py`): the shortest edge
//!   becomes `shortest_edge`, the other `int(shortest_edge * long / short)`.
//!   An image already of that size is returned unchanged (torchvision
//!   `resize_image` does so). Otherwise it is resampled as torchvision does on
//!   the CPU for uint8 images: libtorch's antialiased kernels
//!   (`_upsample_bilinear2d_aa` / `_upsample_bicubic2d_aa`, `align_corners =
//!   False`) run on the uint8 pixels themselves. Resizing therefore always
//!   runs on the CPU, whatever the input's device. (torchvision takes a float
//!   path for bilinear resizing on x86 CPUs without AVX2; there results may
//!   differ from the reference by one grey level.)
//! - center crop: top `int((h - crop) / 2)`, left likewise.
//!
//! Two encoders use other transforms, from their own code bases:
//! VideoMAEv2 ([`EvalTransform::videomaev2`]: OpenCV's bilinear resize, see
//! [`crate::opencv`], and a rounded crop offset) and VideoPrism
//! ([`EvalTransform::videoprism`]: no normalisation).
//! - rescale and normalise, fused as the reference fuses them:
//!   `(x - 255 mean) / (255 std)` in float32.

use tch::{Device, Kind, Tensor};

/// ImageNet's channel means, as `IMAGENET_DEFAULT_MEAN` in transformers.
pub const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
/// ImageNet's channel standard deviations, as `IMAGENET_DEFAULT_STD` in transformers.
pub const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];
/// The processors' `rescale_factor`.
const RESCALE_FACTOR: f64 = 1.0 / 255.0;

/// The resampling filter of a resize.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    /// Antialiased bilinear (`PILImageResampling.BILINEAR`, `resample = 2`).
    Bilinear,
    /// Antialiased bicubic (`PILImageResampling.BICUBIC`, `resample = 3`).
    Bicubic,
    /// OpenCV's `cv2.resize(.., interpolation=cv2.INTER_LINEAR)` on the
    /// uint8 pixels: bilinear without antialiasing, in fixed point
    /// (reproduced bit for bit, see [`crate::opencv`]).
    OpenCvLinear,
}

/// The channel means of VideoPrism's inputs: none (pixels are only rescaled to [0, 1]).
pub const NO_MEAN: [f64; 3] = [0.0; 3];
/// The channel standard deviations of VideoPrism's inputs: none.
pub const NO_STD: [f64; 3] = [1.0; 3];

/// How a center crop's offset `(size - crop) / 2` is made whole.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum CropOffset {
    /// Truncated, `int(..)`: the Hugging Face processors.
    Floor,
    /// Rounded half to even, `int(round(..))`: VideoMAEv2's `video_transforms.CenterCrop`.
    Round,
}

impl CropOffset {
    fn of(self, size: i64, crop: i64) -> i64 {
        match self {
            CropOffset::Floor => (size - crop) / 2,
            CropOffset::Round => ((size - crop) as f64 / 2.0).round_ties_even() as i64,
        }
    }
}

/// An evaluation transform: resize, square center crop, normalise.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalTransform {
    shortest_edge: i64,
    filter: Filter,
    crop: i64,
    crop_offset: CropOffset,
    mean: [f64; 3],
    std: [f64; 3],
}

impl EvalTransform {
    /// A transform resizing the shortest edge to `shortest_edge` with
    /// `filter`, cropping the center `crop x crop`, and normalising with
    /// `mean` and `std` (of pixel values rescaled to [0, 1]).
    ///
    /// # Panics
    /// If `crop` exceeds `shortest_edge` (the processors would pad; no
    /// encoder here needs that).
    pub fn new(
        shortest_edge: i64,
        filter: Filter,
        crop: i64,
        mean: [f64; 3],
        std: [f64; 3],
    ) -> Self {
        assert!(
            0 < crop && crop <= shortest_edge,
            "crop {crop} must be positive and at most the resized shortest edge {shortest_edge}"
        );
        EvalTransform {
            shortest_edge,
            filter,
            crop,
            crop_offset: CropOffset::Floor,
            mean,
            std,
        }
    }

    /// DINOv2's: the `BitImageProcessor` of `facebook/dinov2-large`'s
    /// `preprocessor_config.json` (the same for the registers models):
    /// shortest edge 256, bicubic, center crop 224, ImageNet mean and std.
    pub fn dinov2() -> Self {
        Self::new(256, Filter::Bicubic, 224, IMAGENET_MEAN, IMAGENET_STD)
    }

    /// V-JEPA 2's: `VJEPA2VideoProcessor` for a model of input size `crop`:
    /// shortest edge `int(crop * 256 / 224)` (292 for 256), bilinear, center
    /// crop `crop`, ImageNet mean and std.
    pub fn vjepa2(crop: i64) -> Self {
        let shortest_edge = (crop as f64 * 256.0 / 224.0) as i64;
        Self::new(
            shortest_edge,
            Filter::Bilinear,
            crop,
            IMAGENET_MEAN,
            IMAGENET_STD,
        )
    }

    /// VideoMAEv2's: the evaluation transform of OpenGVLab/VideoMAEv2
    /// (`dataset/datasets.py`, `VideoClsDataset`, `mode='validation'`, with
    /// `run_class_finetuning.py`'s defaults `--short_side_size 224`
    /// `--input_size 224`): `video_transforms.Resize(224, 'bilinear')` (OpenCV
    /// `INTER_LINEAR` on the decoded uint8 frames), `CenterCrop(224)`,
    /// `ClipToTensor` (1/255), ImageNet mean and std.
    /// The crop offset is `int(round((size - crop) / 2))`, as that
    /// `CenterCrop` computes it.
    pub fn videomaev2(size: i64) -> Self {
        EvalTransform {
            crop_offset: CropOffset::Round,
            ..Self::new(
                size,
                Filter::OpenCvLinear,
                size,
                IMAGENET_MEAN,
                IMAGENET_STD,
            )
        }
    }

    /// VideoPrism's: frames resized to `size x size` and rescaled to [0, 1],
    /// not normalised, as transformers' VideoPrism video processor
    /// (`LlavaOnevisionVideoProcessor` with `size = 288 x 288`,
    /// `do_normalize = False`; bicubic, antialiased).
    pub fn videoprism(size: i64) -> Self {
        Self::new(size, Filter::Bicubic, size, NO_MEAN, NO_STD)
    }

    /// The side of the output images.
    pub fn crop(&self) -> i64 {
        self.crop
    }

    /// Transforms `uint8 [N, H, W, 3]` frames (on any device) into
    /// `float32 [N, 3, crop, crop]` model inputs on `device`.
    ///
    /// # Panics
    /// If `frames` is not a uint8 tensor of that layout.
    pub fn apply(&self, frames: &Tensor, device: Device) -> Tensor {
        assert!(
            frames.kind() == Kind::Uint8 && frames.dim() == 4 && frames.size()[3] == 3,
            "expected uint8 [N, H, W, 3] frames, got {:?} {:?}",
            frames.size(),
            frames.kind()
        );
        let x = frames.permute([0, 3, 1, 2]);
        let (h, w) = (x.size()[2], x.size()[3]);
        let (nh, nw) = resized_size(h, w, self.shortest_edge);
        let x = if (nh, nw) == (h, w) {
            x
        } else {
            let x = x.to_device(Device::Cpu);
            match self.filter {
                Filter::Bilinear => x.internal_upsample_bilinear2d_aa([nh, nw], false, None, None),
                Filter::Bicubic => x.internal_upsample_bicubic2d_aa([nh, nw], false, None, None),
                Filter::OpenCvLinear => crate::opencv::resize_linear(&x, nh, nw),
            }
        };
        let x = x
            .narrow(2, self.crop_offset.of(nh, self.crop), self.crop)
            .narrow(3, self.crop_offset.of(nw, self.crop), self.crop)
            .to_device(device);
        let channel = |v: [f64; 3]| {
            let v = v.map(|c| c as f32);
            (Tensor::from_slice(&v).to_device(device) * (1.0 / RESCALE_FACTOR)).view([3, 1, 1])
        };
        (x.to_kind(Kind::Float) - channel(self.mean)) / channel(self.std)
    }

    /// The frames `frames` (indices into the history) of each `uint8 [B,
    /// 16, 256, 256, 3]` history, transformed into `float32 [B, T, 3, crop,
    /// crop]` clips on `device` (`T = frames.len()`).
    pub fn apply_clips(&self, histories: &Tensor, frames: &[i64], device: Device) -> Tensor {
        let s = histories.size();
        let t = frames.len() as i64;
        let index = Tensor::from_slice(frames).to_device(histories.device());
        let picked = histories
            .index_select(1, &index)
            .reshape([s[0] * t, s[2], s[3], s[4]]);
        self.apply(&picked, device)
            .reshape([s[0], t, 3, self.crop, self.crop])
    }
}

/// `count` history frame indices (`count <= history`), evenly spaced with
/// stride `history / count` and ending at the last frame: all of them for
/// `count == history`, `1, 3, ..., 15` for 8 of 16.
pub fn evenly_spaced(count: i64, history: i64) -> Vec<i64> {
    assert!(
        0 < count && count <= history,
        "cannot pick {count} of {history} frames"
    );
    let stride = history / count;
    (0..count)
        .map(|k| history - 1 - (count - 1 - k) * stride)
        .collect()
}

/// The reference's output size for resizing the shortest edge of an `h x w`
/// image to `shortest_edge`.
fn resized_size(h: i64, w: i64, shortest_edge: i64) -> (i64, i64) {
    let (short, long) = if w <= h { (w, h) } else { (h, w) };
    let long = (shortest_edge as f64 * long as f64 / short as f64) as i64;
    if w <= h {
        (long, shortest_edge)
    } else {
        (shortest_edge, long)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resized_size_keeps_aspect_like_the_reference() {
        assert_eq!(resized_size(256, 256, 256), (256, 256));
        assert_eq!(resized_size(256, 256, 292), (292, 292));
        // int(32 * 45 / 37) = 38; int(22 * 30 / 26) = 25
        assert_eq!(resized_size(37, 45, 32), (32, 38));
        assert_eq!(resized_size(30, 26, 22), (25, 22));
    }

    #[test]
    fn evenly_spaced_frames_end_at_the_last() {
        assert_eq!(evenly_spaced(16, 16), (0..16).collect::<Vec<_>>());
        assert_eq!(evenly_spaced(8, 16), vec![1, 3, 5, 7, 9, 11, 13, 15]);
        assert_eq!(evenly_spaced(1, 16), vec![15]);
        assert_eq!(evenly_spaced(5, 16), vec![3, 6, 9, 12, 15]);
    }

    #[test]
    fn vjepa2_resizes_to_292_for_256() {
        assert_eq!(EvalTransform::vjepa2(256).shortest_edge, 292);
        assert_eq!(EvalTransform::vjepa2(20).shortest_edge, 22);
    }
}
