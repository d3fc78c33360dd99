//! V-JEPA 2 (`facebook/vjepa2-vitl-fpc64-256`, ViT-L/16 at 256 px), the
//! encoder of transformers' `VJEPA2Model` (`modeling_vjepa2.py`,
//! `VJEPA2Encoder`; the predictor's `predictor.*` tensors are not read).
//!
//! A video encoder: it sees the whole 16-frame history, prepared as
//! `VJEPA2VideoProcessor` does ([`EvalTransform::vjepa2`]: every frame's
//! shortest edge resized to `int(256 * 256 / 224) = 292` bilinear, center crop
//! 256, rescale 1/255, ImageNet mean and std; so a 256x256 frame is upscaled
//! and its border cut, not only normalised). Tubelets of 2 frames x 16 x 16
//! pixels are embedded by a Conv3d; there are no absolute position embeddings,
//! the attention rotates queries and keys by 3D RoPE (`Rope`, below); a final layer
//! norm follows the blocks. Output: `[B, 8, 16, 16, 1024]` for ViT-L.
//!
//! Every size comes from `config.json`, so any V-JEPA 2 encoder size loads.

use crate::preprocess::EvalTransform;
use crate::vit::{vit_tag, Block, BlockNames, HfFolder, LayerNorm, LoadError};
use crate::{check_histories, EncodeError, Encoder};
use serde::Deserialize;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The fields of `config.json` the encoder needs; defaults as `VJEPA2Config`.
#[derive(Deserialize)]
#[serde(default)]
struct Config {
    patch_size: i64,
    crop_size: i64,
    tubelet_size: i64,
    hidden_size: i64,
    in_chans: i64,
    num_attention_heads: i64,
    num_hidden_layers: i64,
    mlp_ratio: f64,
    layer_norm_eps: f64,
    qkv_bias: bool,
    hidden_act: String,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            patch_size: 16,
            crop_size: 256,
            tubelet_size: 2,
            hidden_size: 1024,
            in_chans: 3,
            num_attention_heads: 16,
            num_hidden_layers: 24,
            mlp_ratio: 4.0,
            layer_norm_eps: 1e-6,
            qkv_bias: true,
            hidden_act: "gelu".into(),
        }
    }
}

/// A V-JEPA 2 video encoder on one device.
pub struct Vjepa2 {
    name: String,
    device: Device,
    transform: EvalTransform,
    hidden: i64,
    heads: i64,
    channels: i64,
    patch: i64,
    tubelet: i64,
    /// `crop_size / patch_size`: the grid RoPE positions are computed on.
    grid: i64,
    patch_weight: Tensor,
    patch_bias: Tensor,
    blocks: Vec<Block>,
    layernorm: LayerNorm,
}

impl Vjepa2 {
    /// Loads `dir/config.json` and `dir/model.safetensors` of a Hugging Face
    /// V-JEPA 2 folder (`model_type` `vjepa2`) onto `device`, checking every
    /// encoder tensor's name and shape against the config.
    pub fn load(dir: &Path, device: Device) -> Result<Vjepa2, LoadError> {
        let folder: HfFolder<Config> = HfFolder::read(dir, &["vjepa2"], device)?;
        let c = &folder.config;
        folder.require_gelu(&c.hidden_act)?;
        let d = c.hidden_size;
        let dims = folder.block_dims(
            d,
            c.num_attention_heads,
            c.mlp_ratio,
            c.qkv_bias,
            c.layer_norm_eps,
        )?;
        let proj = "encoder.embeddings.patch_embeddings.proj";
        let patch_weight = folder.get(
            &format!("{proj}.weight"),
            &[d, c.in_chans, c.tubelet_size, c.patch_size, c.patch_size],
        )?;
        let patch_bias = folder.get(&format!("{proj}.bias"), &[d])?;
        let blocks = (0..c.num_hidden_layers)
            .map(|i| folder.block(&block_names(i), &dims))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Vjepa2 {
            name: format!(
                "vjepa2-{}-{}",
                vit_tag(d, c.num_hidden_layers, c.patch_size),
                c.crop_size
            ),
            device,
            transform: EvalTransform::vjepa2(c.crop_size),
            hidden: d,
            heads: c.num_attention_heads,
            channels: c.in_chans,
            patch: c.patch_size,
            tubelet: c.tubelet_size,
            grid: c.crop_size / c.patch_size,
            patch_weight,
            patch_bias,
            blocks,
            layernorm: folder.layer_norm("encoder.layernorm", d, c.layer_norm_eps)?,
        })
    }

    /// The encoder on preprocessed videos `float32 [B, T, C, H, W]`:
    /// `last_hidden_state` of the reference, `[B, N, D]` with the tokens in
    /// (tubelet, row, column) order, on the model's device.
    ///
    /// As the reference: a clip shorter than a tubelet is repeated to one,
    /// and the RoPE positions of token `i` are computed on the config's grid
    /// (`crop_size / patch_size` square), whatever the input's size.
    pub fn forward_pixels(&self, pixel_values_videos: &Tensor) -> Result<Tensor, EncodeError> {
        let size = pixel_values_videos.size();
        let p = self.patch;
        if size.len() != 5 || size[1] < 1 || size[2] != self.channels || size[3] < p || size[4] < p
        {
            return Err(EncodeError::BadPixels {
                expected: format!("[B, T >= 1, {}, H >= {p}, W >= {p}]", self.channels),
                shape: size,
            });
        }
        Ok(tch::no_grad(|| {
            let mut x = pixel_values_videos
                .to_device(self.device)
                .to_kind(Kind::Float)
                .permute([0, 2, 1, 3, 4]);
            if size[1] < self.tubelet {
                x = x.repeat([1, 1, self.tubelet, 1, 1]);
            }
            let stride = [self.tubelet, self.patch, self.patch];
            let mut x = x
                .conv3d(&self.patch_weight, Some(&self.patch_bias), stride, 0, 1, 1)
                .flatten(2, -1)
                .transpose(1, 2);
            let rope = Rope::new(
                x.size()[1],
                self.grid,
                self.hidden / self.heads,
                self.device,
            );
            let rotate = |t: &Tensor| rope.apply(t);
            for block in &self.blocks {
                x = block.forward(&x, Some(&rotate));
            }
            self.layernorm.forward(&x)
        }))
    }
}

/// The tensor names of encoder block `i` in the Hugging Face V-JEPA 2 layout.
fn block_names(i: i64) -> BlockNames {
    let p = format!("encoder.layer.{i}");
    BlockNames {
        norm1: format!("{p}.norm1"),
        query: format!("{p}.attention.query"),
        key: format!("{p}.attention.key"),
        value: format!("{p}.attention.value"),
        output: format!("{p}.attention.proj"),
        scale1: None,
        norm2: format!("{p}.norm2"),
        fc1: format!("{p}.mlp.fc1"),
        fc2: format!("{p}.mlp.fc2"),
        scale2: None,
    }
}

impl Encoder for Vjepa2 {
    /// `vjepa2-vitl16-256` (other sizes likewise).
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let g = (self.transform.crop() / self.patch) as usize;
        let t = (crate::HISTORY_FRAMES as i64 / self.tubelet) as usize;
        ([t, g, g], self.hidden as usize)
    }

    /// All 16 frames' tokens, `[B, 16 / tubelet, crop / patch, crop / patch, D]`.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let s = histories.size();
        let frames = histories.reshape([s[0] * s[1], s[2], s[3], s[4]]);
        let c = self.transform.crop();
        let videos = self
            .transform
            .apply(&frames, self.device)
            .reshape([s[0], s[1], 3, c, c]);
        let ([t, gh, gw], d) = self.output_shape();
        Ok(self
            .forward_pixels(&videos)?
            .reshape([s[0], t as i64, gh as i64, gw as i64, d as i64]))
    }
}

/// V-JEPA 2's 3D rotary position embedding, as `VJEPA2RopeAttention` applies it.
///
/// Token `i` of a `grid x grid` frame layout sits at depth `i / grid²`,
/// height `(i mod grid²) / grid`, width `i mod grid`. Each head's `head_dim`
/// channels are split into three segments of `s = 2 * ((head_dim / 3) / 2)`
/// channels (depth, height, width, in that order; 20 each for head_dim 64),
/// and the `head_dim - 3s` channels left over are not rotated.
///
/// Within a segment, for position `p` and frequencies
/// `w_f = 10000^(-f / (s/2))`, `f = 0..s/2`, the reference builds the
/// angle of channel `j` as `p * w_(j mod s/2)` (the `s/2` angles repeated
/// end to end, `repeat(1, 1, 1, 2)`), but pairs channels as neighbours
/// `(2m, 2m+1)`: `out_j = x_j cos(a_j) + r_j sin(a_j)` with
/// `r_2m = -x_(2m+1)`, `r_(2m+1) = x_2m`. So the two channels of one pair are
/// turned by different angles; this quirk is reproduced, not fixed.
pub(crate) struct Rope {
    /// Channels per axis segment.
    segment: i64,
    /// Per axis (depth, height, width): `[N, segment]` cosines and sines.
    cos: [Tensor; 3],
    sin: [Tensor; 3],
}

impl Rope {
    /// The tables for `tokens` tokens on a `grid x grid` layout, heads of `head_dim`.
    pub(crate) fn new(tokens: i64, grid: i64, head_dim: i64, device: Device) -> Rope {
        let segment = 2 * ((head_dim / 3) / 2);
        let ids = Tensor::arange(tokens, (Kind::Int64, device));
        let per_frame = grid * grid;
        let depth = ids.divide_scalar_mode(per_frame, "floor");
        let in_frame = &ids - &depth * per_frame;
        let height = in_frame.divide_scalar_mode(grid, "floor");
        let width = &in_frame - &height * grid;
        let half = segment / 2;
        let omega = Tensor::arange(half, (Kind::Float, device)) / (segment as f64 / 2.0);
        let omega = Tensor::pow_scalar(10000.0, &omega).reciprocal();
        let table = |pos: &Tensor| {
            let angle = pos.unsqueeze(-1) * &omega;
            (angle.cos().repeat([1, 2]), angle.sin().repeat([1, 2]))
        };
        let (cd, sd) = table(&depth);
        let (ch, sh) = table(&height);
        let (cw, sw) = table(&width);
        Rope {
            segment,
            cos: [cd, ch, cw],
            sin: [sd, sh, sw],
        }
    }

    /// Rotates queries or keys `[B, heads, N, head_dim]`.
    pub(crate) fn apply(&self, x: &Tensor) -> Tensor {
        let s = self.segment;
        let head_dim = x.size()[3];
        let mut parts: Vec<Tensor> = (0..3)
            .map(|axis| {
                let seg = x.narrow(3, axis as i64 * s, s);
                let pairs = seg.unflatten(-1, [-1, 2]).unbind(-1);
                let turned =
                    Tensor::stack(&[-&pairs[1], pairs[0].shallow_clone()], -1).flatten(-2, -1);
                seg * &self.cos[axis] + turned * &self.sin[axis]
            })
            .collect();
        if 3 * s < head_dim {
            parts.push(x.narrow(3, 3 * s, head_dim - 3 * s));
        }
        Tensor::cat(&parts, -1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layout of [`Rope`] written out channel by channel, with no tensor ops.
    fn rope_by_hand(x: &[f32], tokens: usize, grid: usize, head_dim: usize) -> Vec<f32> {
        let s = 2 * ((head_dim / 3) / 2);
        let half = s / 2;
        let mut out = x.to_vec();
        for n in 0..tokens {
            let pos = [n / (grid * grid), (n % (grid * grid)) / grid, n % grid];
            for (axis, &p) in pos.iter().enumerate() {
                for j in 0..s {
                    let c = n * head_dim + axis * s + j;
                    let f = (j % half) as f64;
                    let angle = p as f64 / 10000f64.powf(f / half as f64);
                    let turned = if j % 2 == 0 { -x[c + 1] } else { x[c - 1] } as f64;
                    out[c] = (x[c] as f64 * angle.cos() + turned * angle.sin()) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn rope_matches_the_hand_computation_on_a_tiny_grid() {
        // 2 frames of 2 x 2 tokens; head_dim 14: segments of 4 channels
        // (frequencies 1 and 1/100, laid out [1, 1/100, 1, 1/100]) and 2 left over.
        let (tokens, grid, head_dim) = (8, 2, 14);
        let x: Vec<f32> = (0..tokens * head_dim)
            .map(|i| ((i * 37) % 23) as f32 / 7.0 - 1.5)
            .collect();
        let rope = Rope::new(tokens as i64, grid as i64, head_dim as i64, Device::Cpu);
        assert_eq!(rope.segment, 4);
        let input = Tensor::from_slice(&x).view([1, 1, tokens as i64, head_dim as i64]);
        let got = Vec::<f32>::try_from(rope.apply(&input).flatten(0, -1)).unwrap();
        let want = rope_by_hand(&x, tokens, grid, head_dim);
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g - w).abs() < 1e-5, "channel {i}: {g} vs {w}");
        }
    }

    #[test]
    fn rope_turns_the_two_channels_of_a_pair_by_different_angles() {
        // Token 7 of 2 x 2 x 2 sits at depth 1, height 1, width 1. A unit
        // vector on channel 1 (the second of the first depth pair) reaches
        // channel 0 as -sin(1 * w_0) but stays as cos(1 * w_1), with
        // w_0 = 1 and w_1 = 1/100: the pair's two channels turn unequally.
        let (tokens, head_dim) = (8, 14);
        let mut x = vec![0f32; tokens * head_dim];
        x[7 * head_dim + 1] = 1.0;
        let rope = Rope::new(tokens as i64, 2, head_dim as i64, Device::Cpu);
        let input = Tensor::from_slice(&x).view([1, 1, tokens as i64, head_dim as i64]);
        let got = Vec::<f32>::try_from(rope.apply(&input).flatten(0, -1)).unwrap();
        let row = &got[7 * head_dim..8 * head_dim];
        assert!((row[0] + 1f32.sin()).abs() < 1e-6, "{row:?}");
        assert!((row[1] - 0.01f32.cos()).abs() < 1e-6, "{row:?}");
        assert!(row[2..].iter().all(|v| *v == 0.0), "{row:?}");
        // Token 0 is at the origin: nothing turns.
        assert!(got[..head_dim].iter().all(|v| *v == 0.0));
    }
}
