//! `pixels`: the built-in, weight-free default encoder. **Not a pretrained
//! encoder**: a deterministic downsampled view of the history, fast on CPU,
//! so that the whole pipeline can be learned and tested without weights.
//!
//! Frames 7 and 15 of the 16-frame history (the middle and the last, as a
//! tubelet-2 video encoder's grid would pool them) are area-averaged from
//! 256x256 to 32x32 and cut into an 8x8 grid of 4x4-pixel patches, each
//! token holding its patch's 48 values in [0, 1]. Output: `[B, 2, 8, 8, 48]`,
//! so both `pooled` and grid modes (e.g. `2x4x4`) work.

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
    fn a_wrong_input_is_named() {
        let bad = Tensor::zeros([1, 8, 256, 256, 3], (Kind::Uint8, tch::Device::Cpu));
        let err = Pixels.encode(&bad).unwrap_err().to_string();
        assert!(
            err.contains("[B, 16, 256, 256, 3]") && err.contains("[1, 8, 256, 256, 3]"),
            "{err}"
        );
    }
}
