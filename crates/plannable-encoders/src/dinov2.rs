//! DINOv2 (`facebook/dinov2-large`, ViT-L/14) and DINOv2 with registers
//! (`facebook/dinov2-with-registers-large`), as transformers' `Dinov2Model`
//! and `Dinov2WithRegistersModel` (`modeling_dinov2.py`,
//! `modeling_dinov2_with_registers.py`) compute them.
//!
//! An image encoder: of a history it sees the **last frame only**, prepared
//! as `facebook/dinov2-large`'s image processor does at evaluation
//! ([`EvalTransform::dinov2`]: shortest edge to 256 bicubic, which leaves a
//! 256x256 frame unchanged, center crop 224, rescale 1/255, ImageNet mean
//! and std). The output is the patch tokens after the final layer norm (the
//! CLS token and the registers left out) as `[B, 1, 16, 16, 1024]` for
//! ViT-L/14 at 224 px.
//!
//! Every size comes from `config.json`, so any DINOv2 size loads. The
//! checkpoints' position embeddings are for a 518 px (37x37) grid and are
//! bicubically interpolated to the input's grid, each variant exactly as its
//! reference class does (see [`Dinov2::forward_pixels`]).

use crate::preprocess::EvalTransform;
use crate::vit::{
    run_blocks, token_grid, vit_tag, Block, BlockConfig, HfFolder, LayerNorm, Linear, LoadError,
    PatchEmbed, SelfAttention,
};
use crate::weights::{WeightError, WeightsView};
use crate::{check_histories, EncodeError, Encoder};
use serde::Deserialize;
use std::path::Path;
use tch::{Device, Tensor};

/// An int or a `[height, width]` pair, as `image_size` and `patch_size` may be written.
#[derive(Clone, Copy, Deserialize)]
#[serde(untagged)]
enum Size {
    Square(i64),
    Pair([i64; 2]),
}

impl Size {
    fn pair(self) -> [i64; 2] {
        match self {
            Size::Square(s) => [s, s],
            Size::Pair(p) => p,
        }
    }
}

/// The fields of `config.json` the model needs; defaults as the reference config classes.
#[derive(Deserialize)]
#[serde(default)]
struct Config {
    hidden_size: i64,
    num_hidden_layers: i64,
    num_attention_heads: i64,
    mlp_ratio: f64,
    hidden_act: String,
    layer_norm_eps: f64,
    image_size: Size,
    /// Defaults to 14 (`Dinov2Config`) or 16 (`Dinov2WithRegistersConfig`).
    patch_size: Option<Size>,
    num_channels: i64,
    qkv_bias: bool,
    use_swiglu_ffn: bool,
    num_register_tokens: i64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            hidden_size: 768,
            num_hidden_layers: 12,
            num_attention_heads: 12,
            mlp_ratio: 4.0,
            hidden_act: "gelu".into(),
            layer_norm_eps: 1e-6,
            image_size: Size::Square(224),
            patch_size: None,
            num_channels: 3,
            qkv_bias: true,
            use_swiglu_ffn: false,
            num_register_tokens: 4,
        }
    }
}

/// The `model_type` of plain DINOv2 folders.
const PLAIN: &str = "dinov2";
/// The `model_type` of DINOv2-with-registers folders.
const WITH_REGISTERS: &str = "dinov2_with_registers";

/// A DINOv2 image encoder, with or without registers, on one device.
pub struct Dinov2 {
    name: String,
    device: Device,
    transform: EvalTransform,
    hidden: i64,
    channels: i64,
    patch: [i64; 2],
    patch_embed: PatchEmbed<2>,
    cls_token: Tensor,
    /// `[1, 1 + S*S, D]`: the CLS position and an `S x S` grid.
    position_embeddings: Tensor,
    /// `[1, R, D]`, with registers only.
    register_tokens: Option<Tensor>,
    blocks: Vec<Block>,
    layernorm: LayerNorm,
}

impl Dinov2 {
    /// Loads `dir/config.json` and `dir/model.safetensors` of a Hugging Face
    /// DINOv2 folder (`model_type` `dinov2` or `dinov2_with_registers`) onto
    /// `device`, checking every tensor's name and shape against the config.
    pub fn load(dir: &Path, device: Device) -> Result<Dinov2, LoadError> {
        let folder: HfFolder<Config> = HfFolder::read(dir, &[PLAIN, WITH_REGISTERS], device)?;
        let c = &folder.config;
        let registers = folder.model_type == WITH_REGISTERS;
        folder.require_gelu(&c.hidden_act)?;
        if c.use_swiglu_ffn {
            return Err(
                folder.unsupported("use_swiglu_ffn = true (the SwiGLU MLP of ViT-g)".into())
            );
        }
        let default_patch = if registers { 16 } else { 14 };
        let patch = c.patch_size.unwrap_or(Size::Square(default_patch)).pair();
        let image = c.image_size.pair();
        let grid = [image[0] / patch[0], image[1] / patch[1]];
        if grid[0] != grid[1] {
            return Err(folder.unsupported(format!(
                "image_size {image:?} with patch_size {patch:?} (a non-square position grid)"
            )));
        }
        let d = c.hidden_size;
        let cfg = folder.block_config(
            d,
            c.num_attention_heads,
            (d as f64 * c.mlp_ratio) as i64,
            c.layer_norm_eps,
        )?;
        let vb = folder.weights();
        let embeddings = vb.pp("embeddings");
        let patch_embed = PatchEmbed::load(
            &embeddings.pp("patch_embeddings.projection"),
            c.num_channels,
            d,
            patch,
        )?;
        let cls_token = embeddings.get("cls_token", &[1, 1, d])?;
        let position_embeddings =
            embeddings.get("position_embeddings", &[1, 1 + grid[0] * grid[1], d])?;
        let register_tokens = registers
            .then(|| embeddings.get("register_tokens", &[1, c.num_register_tokens, d]))
            .transpose()?;
        let layers = vb.pp("encoder.layer");
        let blocks = (0..c.num_hidden_layers)
            .map(|i| block(&layers.pp(i), &cfg, c.qkv_bias))
            .collect::<Result<Vec<_>, _>>()?;
        let prefix = if registers { "dinov2-reg" } else { "dinov2" };
        Ok(Dinov2 {
            name: format!("{prefix}-{}", vit_tag(d, c.num_hidden_layers, patch[0])),
            device,
            transform: EvalTransform::dinov2(),
            hidden: d,
            channels: c.num_channels,
            patch,
            patch_embed,
            cls_token,
            position_embeddings,
            register_tokens,
            blocks,
            layernorm: LayerNorm::load(&vb.pp("layernorm"), &cfg)?,
        })
    }

    /// The model on preprocessed pixel values `float32 [B, C, H, W]`:
    /// `last_hidden_state` of the reference, `[B, 1 + R + N, D]` (CLS, the
    /// `R` registers, the `N` patch tokens row by row), on the model's device.
    ///
    /// The position embeddings are used as stored when the input's patch
    /// count equals theirs and `H == W`; otherwise their grid is resized to
    /// `(H / patch, W / patch)` in float32 with `size=` (not a scale factor,
    /// no +0.1 offset) and `align_corners=False`: plain bicubic for DINOv2
    /// (`Dinov2Embeddings.interpolate_pos_encoding`), antialiased bicubic for
    /// the registers model (`Dinov2WithRegistersEmbeddings.interpolate_pos_encoding`,
    /// `antialias=True`). The registers are inserted after the CLS token,
    /// after the position embeddings are added.
    pub fn forward_pixels(&self, pixel_values: &Tensor) -> Result<Tensor, EncodeError> {
        let size = pixel_values.size();
        let [ph, pw] = self.patch;
        if size.len() != 4 || size[1] != self.channels || size[2] < ph || size[3] < pw {
            return Err(EncodeError::BadPixels {
                expected: format!("[B, {}, H >= {ph}, W >= {pw}]", self.channels),
                shape: size,
            });
        }
        let (b, h, w) = (size[0], size[2], size[3]);
        Ok(tch::no_grad(|| {
            let x = self.patch_embed.forward(
                &pixel_values
                    .to_device(self.device)
                    .to_kind(tch::Kind::Float),
            );
            let n = x.size()[1];
            let cls = self.cls_token.expand([b, -1, -1], false);
            let x = Tensor::cat(&[cls, x], 1) + self.positions(n, h, w);
            let x = match &self.register_tokens {
                Some(r) => Tensor::cat(
                    &[
                        x.narrow(1, 0, 1),
                        r.expand([b, -1, -1], false),
                        x.narrow(1, 1, n),
                    ],
                    1,
                ),
                None => x,
            };
            self.layernorm.forward(&run_blocks(&self.blocks, x, None))
        }))
    }

    /// The position embeddings for `n` patches of an `h x w` pixel input.
    fn positions(&self, n: i64, h: i64, w: i64) -> Tensor {
        let stored = self.position_embeddings.size()[1] - 1;
        if n == stored && h == w {
            return self.position_embeddings.shallow_clone();
        }
        let side = (stored as f64).sqrt() as i64;
        let cls = self.position_embeddings.narrow(1, 0, 1);
        let grid = self
            .position_embeddings
            .narrow(1, 1, stored)
            .reshape([1, side, side, self.hidden])
            .permute([0, 3, 1, 2]);
        let out_size = self.patch_embed.grid([h, w]);
        let grid = match self.register_tokens {
            Some(_) => grid.internal_upsample_bicubic2d_aa(out_size, false, None, None),
            None => grid.upsample_bicubic2d(out_size, false, None, None),
        };
        let grid = grid.permute([0, 2, 3, 1]).reshape([1, -1, self.hidden]);
        Tensor::cat(&[cls, grid], 1)
    }
}

/// Block `vb` (`encoder.layer.{i}`) in the Hugging Face DINOv2 layout.
fn block(vb: &WeightsView, cfg: &BlockConfig, qkv_bias: bool) -> Result<Block, WeightError> {
    let attention = vb.pp("attention");
    let qkv = Linear::load_qkv(
        &attention.pp("attention"),
        ["query", "key", "value"],
        cfg.hidden,
        qkv_bias,
    )?;
    let attention = SelfAttention::load(qkv, &attention.pp("output.dense"), cfg)?;
    let scale = |name: &str| vb.pp(name).get("lambda1", &[cfg.hidden]);
    Ok(Block::load(vb, ["norm1", "norm2"], attention, cfg)?
        .with_layer_scales(scale("layer_scale1")?, scale("layer_scale2")?))
}

impl Encoder for Dinov2 {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        crate::vit::set_blocks_precision(&mut self.blocks, precision);
        true
    }

    /// `dinov2-vitl14`, `dinov2-reg-vitl14` (other sizes likewise).
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let c = self.transform.crop();
        let grid = [
            1,
            (c / self.patch[0]) as usize,
            (c / self.patch[1]) as usize,
        ];
        (grid, self.hidden as usize)
    }

    /// The last frame's patch tokens, `[B, 1, crop / patch, crop / patch, D]`.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let last = histories.select(1, histories.size()[1] - 1);
        let tokens = self.forward_pixels(&self.transform.apply(&last, self.device))?;
        let ([_, gh, gw], _) = self.output_shape();
        let skip = 1 + self.register_tokens.as_ref().map_or(0, |r| r.size()[1]);
        let patches = tokens.narrow(1, skip, (gh * gw) as i64);
        Ok(token_grid(&patches, self.output_shape()))
    }
}
