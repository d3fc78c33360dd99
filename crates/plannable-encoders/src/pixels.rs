//! The built-in, weight-free encoders. **Not pretrained encoders**:
//! deterministic downsampled views of the history, fast on CPU, so that the
//! whole pipeline can be learned and tested without weights.
//!
//! - [`Pixels`] (`pixels`): frames 7 and 15 of the 16-frame history (the
//!   middle and the last, as a tubelet-2 video encoder's grid would pool
//!   them) are area-averaged from 256x256 to 32x32 and cut into an 8x8 grid
//!   of 4x4-pixel patches, each token holding its patch's 48 values in
//!   [0, 1]. Output: `[B, 2, 8, 8, 48]`, for the grid modes (e.g. `2x4x4`).
//!   Its `pooled` vector is the image's mean 4x4 patch, which keeps almost
//!   nothing of where things are.
//! - [`Thumbnail`] (`thumbnail`): the last history frame area-averaged to
//!   8x8 RGB and flattened into one token of 192 values in [0, 1]
//!   (`[B, 1, 1, 1, 192]`), so that the `pooled` latent keeps the layout:
//!   where the arm and the objects are. Only `pooled` (= `1x1x1`) fits its
//!   grid. Chosen by closed-loop success of the learned critic against
//!   the mean patch and other thumbnails (16x16, grayscale, two frames).

use crate::{check_histories, EncodeError, Encoder, FRAME_SIZE};
use tch::{Kind, Tensor};

/// History frames the encoder looks at.
const FRAMES: [i64; 2] = [7, 15];
/// Side of the downsampled frame.
const SIDE: i64 = 32;
/// Side of one token's patch in the downsampled frame.
const PATCH: i64 = 4;

/// The weight-free default encoder.
#[derive(Clone, Copy, Debug, Default)]
pub struct Pixels;

impl Encoder for Pixels {
    fn name(&self) -> &str {
        "pixels"
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let g = (SIDE / PATCH) as usize;
        ([FRAMES.len(), g, g], (PATCH * PATCH * 3) as usize)
    }

    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let b = histories.size()[0];
        let t = FRAMES.len() as i64;
        let idx = Tensor::from_slice(&FRAMES).to_device(histories.device());
        let block = FRAME_SIZE as i64 / SIDE;
        let g = SIDE / PATCH;
        // [B, 2, 256, 256, 3] -> [B*2, 3, 256, 256] in [0, 1]
        let frames = histories
            .f_index_select(1, &idx)?
            .to_kind(Kind::Float)
            .f_div_scalar(255.0)?
            .view([b * t, FRAME_SIZE as i64, FRAME_SIZE as i64, 3])
            .permute([0, 3, 1, 2]);
        let small = frames.f_avg_pool2d(
            [block, block],
            [block, block],
            [0, 0],
            false,
            true,
            None::<i64>,
        )?;
        // [B*2, 3, 32, 32] -> [B, 2, 8 (rows), 8 (cols), 4, 4, 3] -> tokens of 48
        let tokens = small
            .view(&[b, t, 3, g, PATCH, g, PATCH][..])
            .permute([0, 1, 3, 5, 4, 6, 2])
            .contiguous()
            .view([b, t, g, g, PATCH * PATCH * 3]);
        Ok(tokens)
    }
}

/// A weight-free encoder whose single token keeps the layout: history
/// `frames`, each area-averaged from 256x256 to `side x side` (RGB, or
/// grayscale with ITU-R 601 weights), flattened frame by frame in (channel,
/// row, column) order into one token: `[B, 1, 1, 1, frames x channels x
/// side x side]`.
#[derive(Clone, Debug)]
pub struct Thumbnail {
    name: String,
    side: i64,
    gray: bool,
    frames: Vec<i64>,
}

/// The `thumbnail` encoder's preprocessing, as manifests record it.
pub const THUMBNAIL_PREPROCESSING: &str =
    "history frame 15 (the last), area-averaged 256 -> 8x8 px, RGB, flattened (channel, row, column) into one token of 192 values in [0, 1]";

impl Thumbnail {
    /// A thumbnail encoder named `name` (as manifests record it) of history
    /// `frames` (each in `0..16`) at `side x side` pixels (dividing 256 or
    /// not: area averaging as adaptive average pooling does it).
    ///
    /// # Panics
    /// If `frames` is empty or holds an index outside the history, or `side`
    /// is not in `1..=256`.
    pub fn new(name: &str, side: i64, gray: bool, frames: &[i64]) -> Thumbnail {
        assert!(
            !frames.is_empty() && frames.iter().all(|f| (0..16).contains(f)),
            "history frames {frames:?} must be in 0..16"
        );
        assert!(
            (1..=FRAME_SIZE as i64).contains(&side),
            "side {side} must be in 1..=256"
        );
        Thumbnail {
            name: name.to_string(),
            side,
            gray,
            frames: frames.to_vec(),
        }
    }

    /// The `thumbnail` encoder: the last frame at 8x8 RGB (192 values).
    pub fn standard() -> Thumbnail {
        Thumbnail::new("thumbnail", 8, false, &[15])
    }

    /// Values per frame.
    fn per_frame(&self) -> i64 {
        self.side * self.side * if self.gray { 1 } else { 3 }
    }
}

impl Encoder for Thumbnail {
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        (
            [1, 1, 1],
            (self.per_frame() * self.frames.len() as i64) as usize,
        )
    }

    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let b = histories.size()[0];
        let t = self.frames.len() as i64;
        let idx = Tensor::from_slice(&self.frames).to_device(histories.device());
        // [B, T, 256, 256, 3] -> [B*T, 3, 256, 256] in [0, 1]
        let frames = histories
            .f_index_select(1, &idx)?
            .to_kind(Kind::Float)
            .f_div_scalar(255.0)?
            .view([b * t, FRAME_SIZE as i64, FRAME_SIZE as i64, 3])
            .permute([0, 3, 1, 2]);
        let small = frames.f_adaptive_avg_pool2d([self.side, self.side])?;
        let small = if self.gray {
            let w = Tensor::from_slice(&[0.299f32, 0.587, 0.114])
                .to_device(histories.device())
                .view([1, 3, 1, 1]);
            (small * w).sum_dim_intlist(1, true, Kind::Float)
        } else {
            small
        };
        // [B*T, C, side, side] -> one token per history
        Ok(small.contiguous().view([b, 1, 1, 1, self.per_frame() * t]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pooling::TokenSpec;

    fn histories(b: i64) -> Tensor {
        Tensor::arange(b * 16 * 256 * 256 * 3, (Kind::Int64, tch::Device::Cpu))
            .remainder(251)
            .to_kind(Kind::Uint8)
            .view([b, 16, 256, 256, 3])
    }

    #[test]
    fn tokens_are_block_means_of_the_chosen_frames() {
        let h = histories(2);
        let out = Pixels.encode(&h).unwrap();
        assert_eq!(out.size(), [2, 2, 8, 8, 48]);
        // Token (b=1, t=1, row 2, col 3), value (y=1, x=2, channel 0): the mean of
        // the 8x8 block of frame 15 at pixel rows 8*(4*2+1).., columns 8*(4*3+2)...
        let y0 = 8 * (4 * 2 + 1);
        let x0 = 8 * (4 * 3 + 2);
        let block = h
            .get(1)
            .get(15)
            .narrow(0, y0, 8)
            .narrow(1, x0, 8)
            .select(2, 0);
        let want = block
            .to_kind(Kind::Double)
            .mean(Kind::Double)
            .double_value(&[])
            / 255.0;
        let got = out.double_value(&[1, 1, 2, 3, (4 + 2) * 3]);
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn the_output_fits_both_pooled_and_grid_modes_and_is_deterministic() {
        let out = Pixels.encode(&histories(1)).unwrap();
        assert_eq!(TokenSpec::Pooled.reduce(&out).unwrap().size(), [1, 1, 48]);
        assert_eq!(
            TokenSpec::Grid([2, 4, 4]).reduce(&out).unwrap().size(),
            [1, 32, 48]
        );
        assert!(out.equal(&Pixels.encode(&histories(1)).unwrap()));
        let (grid, d) = Pixels.output_shape();
        assert_eq!((grid, d), ([2, 8, 8], 48));
    }

    #[test]
    fn the_thumbnail_is_the_block_means_of_the_last_frame_in_one_token() {
        let h = histories(2);
        let thumb = Thumbnail::standard();
        let out = thumb.encode(&h).unwrap();
        assert_eq!(out.size(), [2, 1, 1, 1, 192]);
        assert_eq!(thumb.output_shape(), ([1, 1, 1], 192));
        // History 1, channel 2, row 5, column 6: the mean of the 32x32 block of
        // frame 15 at pixel rows 32*5.., columns 32*6...
        let want = h
            .get(1)
            .get(15)
            .narrow(0, 32 * 5, 32)
            .narrow(1, 32 * 6, 32)
            .select(2, 2)
            .to_kind(Kind::Double)
            .mean(Kind::Double)
            .double_value(&[])
            / 255.0;
        let got = out.double_value(&[1, 0, 0, 0, 2 * 64 + 5 * 8 + 6]);
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        // Only frame 15 counts.
        let other = h.copy();
        let _ = other.narrow(1, 0, 15).fill_(0);
        assert!(out.equal(&thumb.encode(&other).unwrap()));
    }

    #[test]
    fn the_pooled_thumbnail_keeps_the_layout_and_grids_are_refused() {
        let h = histories(1);
        let out = Thumbnail::standard().encode(&h).unwrap();
        let pooled = TokenSpec::Pooled.reduce(&out).unwrap();
        assert_eq!(pooled.size(), [1, 1, 192]);
        assert!(pooled.flatten(0, -1).equal(&out.flatten(0, -1)));
        assert!(TokenSpec::Grid([2, 4, 4]).reduce(&out).is_err());
        // The same image with its halves swapped is another latent (the
        // mean patch of `pixels` would not tell them apart).
        let swapped = Tensor::cat(&[h.narrow(3, 128, 128), h.narrow(3, 0, 128)], 3);
        let other = TokenSpec::Pooled
            .reduce(&Thumbnail::standard().encode(&swapped).unwrap())
            .unwrap();
        assert!((&other - &pooled).abs().max().double_value(&[]) > 0.01);
        let mean_patch = |x: &Tensor| {
            TokenSpec::Pooled
                .reduce(&Pixels.encode(x).unwrap())
                .unwrap()
        };
        assert!(
            (mean_patch(&swapped) - mean_patch(&h))
                .abs()
                .max()
                .double_value(&[])
                < 1e-5
        );
    }

    #[test]
    fn thumbnail_variants_have_their_sizes() {
        let h = histories(1);
        let gray = Thumbnail::new("g", 16, true, &[7, 15]);
        assert_eq!(gray.output_shape(), ([1, 1, 1], 2 * 16 * 16));
        let out = gray.encode(&h).unwrap();
        assert_eq!(out.size(), [1, 1, 1, 1, 512]);
        let rgb = Thumbnail::new("c", 16, false, &[15]).encode(&h).unwrap();
        // Gray value = 0.299 R + 0.587 G + 0.114 B of the same block (frame 15 comes second).
        let (r, g, b) = (
            rgb.double_value(&[0, 0, 0, 0, 3]),
            rgb.double_value(&[0, 0, 0, 0, 256 + 3]),
            rgb.double_value(&[0, 0, 0, 0, 512 + 3]),
        );
        let got = out.double_value(&[0, 0, 0, 0, 256 + 3]);
        assert!((got - (0.299 * r + 0.587 * g + 0.114 * b)).abs() < 1e-6);
        assert_eq!(
            Thumbnail::new("x", 24, false, &[15])
                .encode(&h)
                .unwrap()
                .size(),
            [1, 1, 1, 1, 1728]
        );
    }

    #[test]
    fn a_wrong_input_is_named() {
        let bad = Tensor::zeros([1, 8, 256, 256, 3], (Kind::Uint8, tch::Device::Cpu));
        for err in [
            Pixels.encode(&bad).unwrap_err().to_string(),
            Thumbnail::standard().encode(&bad).unwrap_err().to_string(),
        ] {
            assert!(
                err.contains("[B, 16, 256, 256, 3]") && err.contains("[1, 8, 256, 256, 3]"),
                "{err}"
            );
        }
    }
}
