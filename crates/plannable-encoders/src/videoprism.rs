//! VideoPrism (google-deepmind/videoprism, `videoprism_public_v1_large`:
//! ViT-L, 8 frames at 288 px), as transformers' `VideoPrismVisionModel`
//! (`modeling_videoprism.py`) computes it, on its tensor names
//! (`plannable convert-weights --encoder videoprism` writes them from the
//! Flax `.npz`, mapped as transformers' own converter maps them).
//!
//! A factorised video encoder (ViViT "model 2", `encoders.py`,
//! `FactorizedEncoder`): every frame is cut into 18 x 18 patches (a Conv3d
//! of tubelet 1), a learned spatial position table is added and a spatial
//! transformer runs on each frame alone (`spatial_layers`, then
//! `layernorm1`); then each patch position's sequence over the frames gets
//! a learned temporal position table and runs through a temporal
//! transformer (`temporal_layers`, then `layernorm2`). Its attention caps
//! the logits softly, `c * tanh(logits / c)` with `c = 50`
//! (`atten_logit_cap`), scales the query by `1 / sqrt(head_dim)` (the
//! backbone's `VisionTransformer` sets `internal_enable_per_dim_scale=False`;
//! the learned per-dimension query scale, `PerDimScale`, belongs to the
//! attention-pooling head of the video-text model only, which this encoder
//! does not have), and its layer norms scale by the stored weight plus one
//! (Flax `LayerNorm` with `direct_scale=False`).
//!
//! Inputs are RGB in [0, 1], not normalised. Of the 16-frame history the
//! encoder sees 8 frames, every other one ending at the last (1, 3, ...,
//! 15; the reference's `np.linspace(0, 16, 8, endpoint=False)` would take
//! 0, 2, ..., 14 and leave the newest frame out), each resized to 288 x 288
//! as transformers' VideoPrism processor does ([`EvalTransform::videoprism`]).
//! Output: `[B, 8, 16, 16, 1024]` for ViT-L.

use crate::preprocess::{evenly_spaced, EvalTransform};
use crate::vit::{
    run_blocks, token_grid, vit_tag, Block, BlockConfig, HfFolder, LayerNorm, Linear, LoadError,
    PatchEmbed, SelfAttention,
};
use crate::weights::{WeightError, WeightsView};
use crate::{check_histories, check_video_pixels, EncodeError, Encoder, HISTORY_FRAMES};
use serde::Deserialize;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The fields of `config.json` the encoder needs; defaults as
/// `VideoPrismVisionConfig` (the base model's sizes).
#[derive(Deserialize)]
#[serde(default)]
struct Config {
    image_size: i64,
    num_frames: i64,
    tubelet_size: [i64; 3],
    num_channels: i64,
    hidden_size: i64,
    num_attention_heads: i64,
    intermediate_size: i64,
    hidden_act: String,
    layer_norm_eps: f64,
    qkv_bias: bool,
    num_spatial_layers: i64,
    num_temporal_layers: i64,
    attn_logit_softcapping: Option<f64>,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            image_size: 288,
            num_frames: 16,
            tubelet_size: [1, 18, 18],
            num_channels: 3,
            hidden_size: 768,
            num_attention_heads: 12,
            intermediate_size: 3072,
            hidden_act: "gelu_python".into(),
            layer_norm_eps: 1e-6,
            qkv_bias: true,
            num_spatial_layers: 12,
            num_temporal_layers: 4,
            attn_logit_softcapping: Some(50.0),
        }
    }
}

/// The `model_type` of the vision model's folders.
const MODEL_TYPE: &str = "videoprism_vision_model";

/// A VideoPrism video encoder on one device.
pub struct VideoPrism {
    name: String,
    device: Device,
    transform: EvalTransform,
    hidden: i64,
    channels: i64,
    patch: i64,
    frames: i64,
    patch_embed: PatchEmbed<3>,
    /// `[1, S x S, D]`.
    spatial_positions: Tensor,
    /// `[1, T, D]`.
    temporal_positions: Tensor,
    spatial_blocks: Vec<Block>,
    spatial_norm: LayerNorm,
    temporal_blocks: Vec<Block>,
    temporal_norm: LayerNorm,
}

impl VideoPrism {
    /// Loads `dir/config.json` (`model_type` `videoprism_vision_model`) and
    /// `dir/model.safetensors` onto `device`, checking every tensor's name
    /// and shape against the config.
    pub fn load(dir: &Path, device: Device) -> Result<VideoPrism, LoadError> {
        let folder: HfFolder<Config> = HfFolder::read(dir, &[MODEL_TYPE], device)?;
        let c = &folder.config;
        folder.require_gelu(&c.hidden_act)?;
        let [tubelet, patch, patch_w] = c.tubelet_size;
        if tubelet != 1 || patch != patch_w || c.image_size % patch != 0 {
            return Err(folder.unsupported(format!(
                "tubelet_size {:?} with image_size {} (square patches of one frame, a whole number of them)",
                c.tubelet_size, c.image_size
            )));
        }
        if !(1..=HISTORY_FRAMES as i64).contains(&c.num_frames) {
            return Err(folder.unsupported(format!(
                "num_frames {} (at most the {HISTORY_FRAMES} history frames)",
                c.num_frames
            )));
        }
        let d = c.hidden_size;
        let mut cfg = folder.block_config(
            d,
            c.num_attention_heads,
            c.intermediate_size,
            c.layer_norm_eps,
        )?;
        cfg.logit_cap = c.attn_logit_softcapping.filter(|&cap| cap > 0.0);
        cfg.norm_weight_offset = 1.0;
        let vb = folder.weights();
        let stack = |name: &str, layers: i64| {
            (0..layers)
                .map(|i| block(&vb.pp(name).pp(i), &cfg, c.qkv_bias))
                .collect::<Result<Vec<_>, _>>()
        };
        let grid = c.image_size / patch;
        let spatial = vb.pp("spatial_embeddings");
        Ok(VideoPrism {
            name: format!(
                "videoprism-{}-{}",
                vit_tag(d, c.num_spatial_layers, patch),
                c.image_size
            ),
            device,
            transform: EvalTransform::videoprism(c.image_size),
            hidden: d,
            channels: c.num_channels,
            patch,
            frames: c.num_frames,
            patch_embed: PatchEmbed::load(
                &spatial.pp("patch_embeddings.projection"),
                c.num_channels,
                d,
                [1, patch, patch],
            )?,
            spatial_positions: spatial.get("position_embeddings", &[1, grid * grid, d])?,
            temporal_positions: vb
                .pp("temporal_embeddings")
                .get("position_embeddings", &[1, c.num_frames, d])?,
            spatial_blocks: stack("spatial_layers", c.num_spatial_layers)?,
            spatial_norm: LayerNorm::load(&vb.pp("layernorm1"), &cfg)?,
            temporal_blocks: stack("temporal_layers", c.num_temporal_layers)?,
            temporal_norm: LayerNorm::load(&vb.pp("layernorm2"), &cfg)?,
        })
    }

    /// The encoder on videos `float32 [B, T, C, H, W]` in [0, 1]:
    /// `last_hidden_state` of the reference, `[B, T x N, D]` (frame by frame,
    /// patches row by row), on the model's device.
    ///
    /// Position tables are used as stored for the config's frame count and a
    /// square input of the config's patch count, and otherwise resized as the
    /// reference does with `interpolate_pos_encoding=True`: the spatial grid
    /// to `(H / patch, W / patch)`, the temporal table to `T` frames, both
    /// bilinear with antialiasing.
    pub fn forward_pixels(&self, pixel_values_videos: &Tensor) -> Result<Tensor, EncodeError> {
        check_video_pixels(pixel_values_videos, self.channels, 1, self.patch)?;
        let s = pixel_values_videos.size();
        let (b, t) = (s[0], s[1]);
        Ok(tch::no_grad(|| {
            let x = pixel_values_videos
                .to_device(self.device)
                .to_kind(Kind::Float)
                .permute([0, 2, 1, 3, 4]);
            let [_, gh, gw] = self.patch_embed.grid([t, s[3], s[4]]);
            let n = gh * gw;
            let x = self
                .patch_embed
                .forward(&x)
                .reshape([b * t, n, self.hidden])
                + self.spatial(gh, gw, s[3] == s[4]);
            let x = self
                .spatial_norm
                .forward(&run_blocks(&self.spatial_blocks, x, None));
            let x = x
                .view([b, t, n, self.hidden])
                .transpose(1, 2)
                .reshape([b * n, t, self.hidden])
                + self.temporal(t);
            self.temporal_norm
                .forward(&run_blocks(&self.temporal_blocks, x, None))
                .view([b, n, t, self.hidden])
                .transpose(1, 2)
                .reshape([b, t * n, self.hidden])
        }))
    }

    /// The spatial position table for a `gh x gw` patch grid (`square`: the
    /// pixel input is square).
    fn spatial(&self, gh: i64, gw: i64, square: bool) -> Tensor {
        let stored = self.spatial_positions.size()[1];
        if gh * gw == stored && square {
            return self.spatial_positions.shallow_clone();
        }
        let side = (stored as f64).sqrt() as i64;
        self.spatial_positions
            .reshape([1, side, side, self.hidden])
            .permute([0, 3, 1, 2])
            .internal_upsample_bilinear2d_aa([gh, gw], false, None, None)
            .permute([0, 2, 3, 1])
            .reshape([1, gh * gw, self.hidden])
    }

    /// The temporal position table for `t` frames.
    fn temporal(&self, t: i64) -> Tensor {
        if t == self.frames {
            return self.temporal_positions.shallow_clone();
        }
        self.temporal_positions
            .unsqueeze(1)
            .internal_upsample_bilinear2d_aa([t, self.hidden], false, None, None)
            .squeeze_dim(1)
    }
}

/// Layer `vb` of a stack (`spatial_layers.{i}`, `temporal_layers.{i}`).
fn block(vb: &WeightsView, cfg: &BlockConfig, qkv_bias: bool) -> Result<Block, WeightError> {
    let attention = vb.pp("attention");
    let qkv = Linear::load_qkv(
        &attention,
        ["q_proj", "k_proj", "v_proj"],
        cfg.hidden,
        qkv_bias,
    )?;
    let attention = SelfAttention::load(qkv, &attention.pp("o_proj"), cfg)?;
    Block::load(vb, ["layernorm_before", "layernorm_after"], attention, cfg)
}

impl Encoder for VideoPrism {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        crate::vit::set_blocks_precision(&mut self.spatial_blocks, precision);
        crate::vit::set_blocks_precision(&mut self.temporal_blocks, precision);
        true
    }

    /// `videoprism-vitl18-288` (other sizes likewise; the tag counts the spatial layers).
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let g = (self.transform.crop() / self.patch) as usize;
        ([self.frames as usize, g, g], self.hidden as usize)
    }

    /// `num_frames` history frames evenly spaced ending at the last,
    /// `[B, 8, 16, 16, D]` for ViT-L.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let frames = evenly_spaced(self.frames, HISTORY_FRAMES as i64);
        let videos = self.transform.apply_clips(histories, &frames, self.device);
        let tokens = self.forward_pixels(&videos)?;
        Ok(token_grid(&tokens, self.output_shape()))
    }
}
