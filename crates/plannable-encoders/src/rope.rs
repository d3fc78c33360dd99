//! The 3D rotary position embeddings (RoPE) of the V-JEPA encoders.
//!
//! Each head's `head_dim` channels are split into three segments of
//! `s = 2 * ((head_dim / 3) / 2)` channels (depth, height, width, in that
//! order; 20 each for head_dim 64), and the `head_dim - 3s` channels left
//! over are not rotated. Within a segment, for position `p` and frequencies
//! `w_f = 10000^(-f / (s/2))`, `f = 0..s/2`, channels are paired as
//! neighbours `(2m, 2m+1)` and turned as
//! `out_j = x_j cos(a_j) + r_j sin(a_j)` with `r_2m = -x_(2m+1)`,
//! `r_(2m+1) = x_2m`. The two encoders differ in the angle `a_j` of channel `j`
//! ([`RopeLayout`]).

use tch::{Device, Kind, Tensor};

/// Which frequency each channel of a segment turns by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RopeLayout {
    /// V-JEPA 2 (`VJEPA2RopeAttention`, `repeat(1, 1, 1, 2)`): channel `j`
    /// uses `w_(j mod s/2)`, the `s/2` angles tiled end to end, so the two
    /// channels of a pair turn by different angles (the reference's quirk,
    /// reproduced).
    Tiled,
    /// V-JEPA 2.1 (`app/vjepa_2_1/models/utils/modules.py`,
    /// `repeat_interleave(2)`): channel `j` uses `w_(j / 2)`, so each pair
    /// turns by one angle, a proper rotation.
    Interleaved,
}

/// The rotation tables of one token layout, over the whole head: `out = x
/// cos + swap(x) sin`, where `swap` exchanges the channels of each pair
/// `(2m, 2m+1)` and the pair's sign (`r_2m = -x_(2m+1)`) is folded into the
/// sine table; the unrotated tail has cosine 1 and sine 0. Element by
/// element the same products and sum as rotating segment by segment, in
/// four tensor passes instead of some thirty.
pub(crate) struct Rope {
    /// `[N, head_dim]` cosines (1 on the tail).
    cos: Tensor,
    /// `[N, head_dim]` sines, negated on the even channel of each pair (0 on the tail).
    sin: Tensor,
}

/// The (depth, height, width) positions, as float32 `[N]` tensors, of
/// `tokens` tokens laid out frame by frame on `height x width` frames, row
/// by row: token `i` sits at depth `i / (h w)`, height `(i mod h w) / w`,
/// width `i mod w`.
pub(crate) fn grid_positions(tokens: i64, height: i64, width: i64, device: Device) -> [Tensor; 3] {
    let ids = Tensor::arange(tokens, (Kind::Int64, device));
    let per_frame = height * width;
    let depth = ids.divide_scalar_mode(per_frame, "floor");
    let in_frame = &ids - &depth * per_frame;
    let row = in_frame.divide_scalar_mode(width, "floor");
    let column = &in_frame - &row * width;
    [depth, row, column].map(|p| p.to_kind(Kind::Float))
}

impl Rope {
    /// The tables for tokens at `positions` (depth, height, width; float32
    /// `[N]` each) and heads of `head_dim` channels.
    pub(crate) fn new(positions: &[Tensor; 3], head_dim: i64, layout: RopeLayout) -> Rope {
        let segment = 2 * ((head_dim / 3) / 2);
        let half = segment / 2;
        let device = positions[0].device();
        let omega = Tensor::arange(half, (Kind::Float, device)) / (segment as f64 / 2.0);
        let omega = Tensor::pow_scalar(10000.0, &omega).reciprocal();
        let spread = |t: Tensor| match layout {
            RopeLayout::Tiled => t.repeat([1, 2]),
            RopeLayout::Interleaved => t.unsqueeze(-1).repeat([1, 1, 2]).flatten(-2, -1),
        };
        let table = |pos: &Tensor| {
            let angle = pos.unsqueeze(-1) * &omega;
            (spread(angle.cos()), spread(angle.sin()))
        };
        let [(cd, sd), (ch, sh), (cw, sw)] = [0, 1, 2].map(|axis| table(&positions[axis]));
        let tokens = positions[0].size()[0];
        // The tables cover whole pairs; an odd last channel passes through in `apply`.
        let even = head_dim - head_dim % 2;
        let tail = even - 3 * segment;
        let ones = Tensor::ones([tokens, tail], (Kind::Float, device));
        let zeros = Tensor::zeros([tokens, tail], (Kind::Float, device));
        let cos = Tensor::cat(&[cd, ch, cw, ones], -1);
        let sin = Tensor::cat(&[sd, sh, sw, zeros], -1);
        // -1 on even channels, +1 on odd ones.
        let sign = Tensor::from_slice(&[-1.0f32, 1.0])
            .to_device(device)
            .repeat([even / 2]);
        Rope {
            cos,
            sin: sin * sign,
        }
    }

    /// Rotates queries or keys `[B, heads, N, head_dim]`.
    /// A bf16 `x` comes back f32 (the tables are f32).
    pub(crate) fn apply(&self, x: &Tensor) -> Tensor {
        let (head_dim, even) = (x.size()[3], self.cos.size()[1]);
        if head_dim > even {
            let rotated = self.apply(&x.narrow(3, 0, even));
            return Tensor::cat(
                &[
                    rotated,
                    x.narrow(3, even, head_dim - even).to_kind(Kind::Float),
                ],
                -1,
            );
        }
        let swapped = x.unflatten(-1, [-1, 2]).flip([-1]).flatten(-2, -1);
        let mut out = x * &self.cos;
        out += swapped * &self.sin;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layouts written out channel by channel, with no tensor ops, for
    /// tokens at `positions` (depth, height, width per token).
    fn rope_by_hand(
        x: &[f32],
        positions: &[[f64; 3]],
        head_dim: usize,
        layout: RopeLayout,
    ) -> Vec<f32> {
        let s = 2 * ((head_dim / 3) / 2);
        let half = s / 2;
        let mut out = x.to_vec();
        for (n, pos) in positions.iter().enumerate() {
            for (axis, &p) in pos.iter().enumerate() {
                for j in 0..s {
                    let c = n * head_dim + axis * s + j;
                    let f = match layout {
                        RopeLayout::Tiled => j % half,
                        RopeLayout::Interleaved => j / 2,
                    } as f64;
                    let angle = p / 10000f64.powf(f / half as f64);
                    let turned = if j % 2 == 0 { -x[c + 1] } else { x[c - 1] } as f64;
                    out[c] = (x[c] as f64 * angle.cos() + turned * angle.sin()) as f32;
                }
            }
        }
        out
    }

    fn input(tokens: usize, head_dim: usize) -> Vec<f32> {
        (0..tokens * head_dim)
            .map(|i| ((i * 37) % 23) as f32 / 7.0 - 1.5)
            .collect()
    }

    fn rotated(
        x: &[f32],
        positions: &[Tensor; 3],
        head_dim: usize,
        layout: RopeLayout,
    ) -> Vec<f32> {
        let tokens = x.len() / head_dim;
        let rope = Rope::new(positions, head_dim as i64, layout);
        let input = Tensor::from_slice(x).view([1, 1, tokens as i64, head_dim as i64]);
        Vec::<f32>::try_from(rope.apply(&input).flatten(0, -1)).unwrap()
    }

    fn assert_close(got: &[f32], want: &[f32]) {
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() < 1e-5, "channel {i}: {g} vs {w}");
        }
    }

    #[test]
    fn grid_positions_count_frames_rows_and_columns() {
        let [d, h, w] = grid_positions(12, 2, 3, Device::Cpu);
        let v = |t: Tensor| Vec::<f32>::try_from(t).unwrap();
        assert_eq!(v(d), [0., 0., 0., 0., 0., 0., 1., 1., 1., 1., 1., 1.]);
        assert_eq!(v(h), [0., 0., 0., 1., 1., 1., 0., 0., 0., 1., 1., 1.]);
        assert_eq!(v(w), [0., 1., 2., 0., 1., 2., 0., 1., 2., 0., 1., 2.]);
    }

    #[test]
    fn both_layouts_match_the_hand_computation_on_a_tiny_grid() {
        // 2 frames of 2 x 2 tokens; head_dim 14: segments of 4 channels
        // (frequencies 1 and 1/100) and 2 left over.
        let (tokens, head_dim) = (8, 14);
        let x = input(tokens, head_dim);
        let positions = grid_positions(tokens as i64, 2, 2, Device::Cpu);
        let by_hand: Vec<[f64; 3]> = (0..tokens)
            .map(|n| [(n / 4) as f64, ((n % 4) / 2) as f64, (n % 2) as f64])
            .collect();
        for layout in [RopeLayout::Tiled, RopeLayout::Interleaved] {
            let got = rotated(&x, &positions, head_dim, layout);
            assert_close(&got, &rope_by_hand(&x, &by_hand, head_dim, layout));
        }
    }

    #[test]
    fn fractional_positions_rotate_by_fractional_angles() {
        // One token at depth 0, height 0.6, width 1.5 (V-JEPA 2.1's
        // interpolated positions are not integers).
        let head_dim = 14;
        let x = input(1, head_dim);
        let positions = [0.0f32, 0.6, 1.5].map(|p| Tensor::from_slice(&[p]));
        let got = rotated(&x, &positions, head_dim, RopeLayout::Interleaved);
        let want = rope_by_hand(
            &x,
            &[[0.0, 0.6f32 as f64, 1.5]],
            head_dim,
            RopeLayout::Interleaved,
        );
        assert_close(&got, &want);
    }

    #[test]
    fn the_layouts_turn_the_two_channels_of_a_pair_differently() {
        // Token 7 of 2 x 2 x 2 sits at depth 1, height 1, width 1. A unit
        // vector on channel 1 (the second of the first depth pair) reaches
        // channel 0 as -sin(a) and stays as cos(b) on channel 1. Tiled:
        // a = w_0 = 1, b = w_1 = 1/100 (unequal); interleaved: a = b = w_0.
        let (tokens, head_dim) = (8, 14);
        let mut x = vec![0f32; tokens * head_dim];
        x[7 * head_dim + 1] = 1.0;
        let positions = grid_positions(tokens as i64, 2, 2, Device::Cpu);
        for (layout, b) in [(RopeLayout::Tiled, 0.01f32), (RopeLayout::Interleaved, 1.0)] {
            let got = rotated(&x, &positions, head_dim, layout);
            let row = &got[7 * head_dim..8 * head_dim];
            assert!((row[0] + 1f32.sin()).abs() < 1e-6, "{layout:?} {row:?}");
            assert!((row[1] - b.cos()).abs() < 1e-6, "{layout:?} {row:?}");
            assert!(row[2..].iter().all(|v| *v == 0.0), "{layout:?} {row:?}");
            // Token 0 is at the origin: nothing turns.
            assert!(got[..head_dim].iter().all(|v| *v == 0.0));
        }
    }
}
