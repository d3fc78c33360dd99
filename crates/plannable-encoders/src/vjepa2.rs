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
//! the attention rotates queries and keys by 3D RoPE ([`crate::rope`], tiled
//! layout); a final layer norm follows the blocks. Output: `[B, 8, 16, 16, 1024]` for ViT-L.
//!
//! Every size comes from `config.json`, so any V-JEPA 2 encoder size loads.

use crate::preprocess::EvalTransform;
use crate::rope::{grid_positions, Rope, RopeLayout};
use crate::vit::{
    run_blocks, token_grid, vit_tag, Block, BlockConfig, HfFolder, LayerNorm, Linear, LoadError,
    PatchEmbed, SelfAttention,
};
use crate::weights::{WeightError, WeightsView};
use crate::{check_histories, check_video_pixels, EncodeError, Encoder};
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
    patch_embed: PatchEmbed<3>,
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
        let cfg = folder.block_config(
            d,
            c.num_attention_heads,
            (d as f64 * c.mlp_ratio) as i64,
            c.layer_norm_eps,
        )?;
        let encoder = folder.weights().pp("encoder");
        let patch_embed = PatchEmbed::load(
            &encoder.pp("embeddings.patch_embeddings.proj"),
            c.in_chans,
            d,
            [c.tubelet_size, c.patch_size, c.patch_size],
        )?;
        let layers = encoder.pp("layer");
        let blocks = (0..c.num_hidden_layers)
            .map(|i| block(&layers.pp(i), &cfg, c.qkv_bias))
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
            patch_embed,
            blocks,
            layernorm: LayerNorm::load(&encoder.pp("layernorm"), &cfg)?,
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
        check_video_pixels(pixel_values_videos, self.channels, 1, self.patch)?;
        Ok(tch::no_grad(|| {
            let mut x = pixel_values_videos
                .to_device(self.device)
                .to_kind(Kind::Float)
                .permute([0, 2, 1, 3, 4]);
            if x.size()[2] < self.tubelet {
                x = x.repeat([1, 1, self.tubelet, 1, 1]);
            }
            let x = self.patch_embed.forward(&x);
            let positions = grid_positions(x.size()[1], self.grid, self.grid, self.device);
            let rope = Rope::new(&positions, self.hidden / self.heads, RopeLayout::Tiled);
            let rotate = |t: &Tensor| rope.apply(t);
            self.layernorm
                .forward(&run_blocks(&self.blocks, x, Some(&rotate)))
        }))
    }
}

/// Encoder block `vb` (`encoder.layer.{i}`) in the Hugging Face V-JEPA 2 layout.
fn block(vb: &WeightsView, cfg: &BlockConfig, qkv_bias: bool) -> Result<Block, WeightError> {
    let attention = vb.pp("attention");
    let qkv = Linear::load_qkv(&attention, ["query", "key", "value"], cfg.hidden, qkv_bias)?;
    let attention = SelfAttention::load(qkv, &attention.pp("proj"), cfg)?;
    Block::load(vb, ["norm1", "norm2"], attention, cfg)
}

impl Encoder for Vjepa2 {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        crate::vit::set_blocks_precision(&mut self.blocks, precision);
        true
    }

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
        let frames: Vec<i64> = (0..crate::HISTORY_FRAMES as i64).collect();
        let videos = self.transform.apply_clips(histories, &frames, self.device);
        let tokens = self.forward_pixels(&videos)?;
        Ok(token_grid(&tokens, self.output_shape()))
    }
}
