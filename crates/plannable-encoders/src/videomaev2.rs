//! VideoMAEv2 (OpenGVLab/VideoMAEv2, ViT-L/16 at 224 px, 16 frames), the
//! `VisionTransformer` of `models/modeling_finetune.py`, on the official
//! tensor names (`plannable convert-weights --encoder videomaev2` writes
//! them from a released `.pth`).
//!
//! A video encoder: all 16 history frames, prepared as the reference's
//! evaluation transform ([`EvalTransform::videomaev2`]: shortest edge to 224
//! with OpenCV-style bilinear, center crop 224, rescale 1/255, ImageNet mean
//! and std). Tubelets of 2 frames x 16 x 16 pixels are embedded by a Conv3d
//! (`patch_embed.proj`), the fixed 1D sine-cosine table of
//! `get_sinusoid_encoding_table` (not stored in the weights) is added, and
//! pre-norm blocks follow whose fused `attn.qkv` projection has query and
//! value biases (`q_bias`, `v_bias`) and none for the key.
//!
//! Output: the last block's tokens `[B, 8, 14, 14, 1024]` for ViT-L, **not
//! normalised** for the released fine-tuned and distilled models
//! (`use_mean_pooling`: their `norm` is the identity and `fc_norm` is
//! applied to the mean of the tokens only, `forward_features` returning
//! `fc_norm(x.mean(1))`), and after the final `norm` for checkpoints without
//! `fc_norm` (pre-training encoders). So pooled tokens
//! ([`TokenSpec::Pooled`](crate::TokenSpec::Pooled)) are the mean the
//! reference feeds to `fc_norm`, before that layer norm; per-dimension
//! standardisation of the cache then absorbs `fc_norm`'s affine part but not
//! its per-state normalisation.

use crate::preprocess::EvalTransform;
use crate::vit::{
    run_blocks, token_grid, vit_tag, Block, BlockConfig, HfFolder, LayerNorm, Linear, LoadError,
    OfficialVit, PatchEmbed, SelfAttention,
};
use crate::weights::{WeightError, WeightsView};
use crate::{check_histories, EncodeError, Encoder, HISTORY_FRAMES};
use serde::Deserialize;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The fields of `config.json` (as convert-weights writes them); defaults
/// are the released ViT-L's.
#[derive(Deserialize)]
#[serde(default)]
struct Config {
    img_size: i64,
    num_frames: i64,
    #[serde(flatten)]
    vit: OfficialVit,
    use_mean_pooling: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            img_size: 224,
            num_frames: 16,
            vit: OfficialVit::default(),
            use_mean_pooling: true,
        }
    }
}

/// The `model_type` of the folders convert-weights writes.
const MODEL_TYPE: &str = "videomaev2";

/// A VideoMAEv2 video encoder on one device.
pub struct VideoMaeV2 {
    name: String,
    device: Device,
    transform: EvalTransform,
    hidden: i64,
    channels: i64,
    frames: i64,
    image: i64,
    patch_embed: PatchEmbed<3>,
    /// `[1, N, D]`: the fixed sine-cosine position table.
    positions: Tensor,
    blocks: Vec<Block>,
    /// The final `norm`, for checkpoints without mean pooling.
    norm: Option<LayerNorm>,
}

impl VideoMaeV2 {
    /// Loads `dir/config.json` (`model_type` `videomaev2`) and
    /// `dir/model.safetensors` onto `device`, checking every tensor's name and
    /// shape against the config.
    pub fn load(dir: &Path, device: Device) -> Result<VideoMaeV2, LoadError> {
        let folder: HfFolder<Config> = HfFolder::read(dir, &[MODEL_TYPE], device)?;
        let c = &folder.config;
        let v = &c.vit;
        let d = v.embed_dim;
        let whole = c.img_size % v.patch_size == 0 && c.num_frames % v.tubelet_size == 0;
        if !whole || !(1..=HISTORY_FRAMES as i64).contains(&c.num_frames) {
            return Err(folder.unsupported(format!(
                "img_size {} with patch_size {}, num_frames {} with tubelet_size {} (whole patches and tubelets of at most {HISTORY_FRAMES} frames)",
                c.img_size, v.patch_size, c.num_frames, v.tubelet_size
            )));
        }
        let cfg = v.block_config(&folder)?;
        let vb = folder.weights();
        let patch_embed = PatchEmbed::load(
            &vb.pp("patch_embed.proj"),
            v.in_chans,
            d,
            [v.tubelet_size, v.patch_size, v.patch_size],
        )?;
        let blocks = (0..v.depth)
            .map(|i| block(&vb.pp("blocks").pp(i), &cfg, v.qkv_bias))
            .collect::<Result<Vec<_>, _>>()?;
        let norm = (!c.use_mean_pooling)
            .then(|| LayerNorm::load(&vb.pp("norm"), &cfg))
            .transpose()?;
        let [t, h, w] = patch_embed.grid([c.num_frames, c.img_size, c.img_size]);
        Ok(VideoMaeV2 {
            name: format!(
                "videomaev2-{}-{}",
                vit_tag(d, v.depth, v.patch_size),
                c.img_size
            ),
            device,
            transform: EvalTransform::videomaev2(c.img_size),
            hidden: d,
            channels: v.in_chans,
            frames: c.num_frames,
            image: c.img_size,
            patch_embed,
            positions: sinusoid_table(t * h * w, d).to_device(device),
            blocks,
            norm,
        })
    }

    /// The encoder on preprocessed videos `float32 [B, T, C, H, W]` of the
    /// config's `num_frames` and `img_size` (the reference refuses other
    /// sizes): the last block's tokens `[B, N, D]` in (tubelet, row,
    /// column) order, after the final `norm` if the model has one, on the
    /// model's device.
    pub fn forward_pixels(&self, pixel_values: &Tensor) -> Result<Tensor, EncodeError> {
        let s = pixel_values.size();
        let (t, c, i) = (self.frames, self.channels, self.image);
        if s.len() != 5 || s[1] != t || s[2] != c || s[3] != i || s[4] != i {
            return Err(EncodeError::BadPixels {
                expected: format!("[B, {t}, {c}, {i}, {i}]"),
                shape: s,
            });
        }
        Ok(tch::no_grad(|| {
            let x = pixel_values
                .to_device(self.device)
                .to_kind(Kind::Float)
                .permute([0, 2, 1, 3, 4]);
            let x = self.patch_embed.forward(&x) + &self.positions;
            let x = run_blocks(&self.blocks, x, None);
            match &self.norm {
                Some(norm) => norm.forward(&x),
                None => x,
            }
        }))
    }
}

/// Block `vb` (`blocks.{i}`) in the official VideoMAEv2 layout: a fused
/// `attn.qkv` projection whose bias, if `qkv_bias`, is `attn.q_bias` for
/// the query, zero for the key (the reference adds none) and `attn.v_bias`
/// for the value.
fn block(vb: &WeightsView, cfg: &BlockConfig, qkv_bias: bool) -> Result<Block, WeightError> {
    let attn = vb.pp("attn");
    let d = cfg.hidden;
    let bias = if qkv_bias {
        let key = Tensor::zeros([d], (Kind::Float, vb.device()));
        let parts = [attn.get("q_bias", &[d])?, key, attn.get("v_bias", &[d])?];
        Some(Tensor::cat(&parts, 0))
    } else {
        None
    };
    let qkv = Linear::new(attn.pp("qkv").get("weight", &[3 * d, d])?, bias);
    let attention = SelfAttention::load(qkv, &attn.pp("proj"), cfg)?;
    Block::load(vb, ["norm1", "norm2"], attention, cfg)
}

/// `get_sinusoid_encoding_table(n, d)` of the reference, `[1, n, d]`:
/// position `p`, channel `j` is `sin` (even `j`) or `cos` (odd `j`) of
/// `p / 10000^(2 floor(j / 2) / d)`, computed in float64 and stored as float32.
fn sinusoid_table(n: i64, d: i64) -> Tensor {
    let values: Vec<f32> = (0..n)
        .flat_map(|p| {
            (0..d).map(move |j| {
                let angle = p as f64 / 10000f64.powf((2 * (j / 2)) as f64 / d as f64);
                (if j % 2 == 0 { angle.sin() } else { angle.cos() }) as f32
            })
        })
        .collect();
    Tensor::from_slice(&values).view([1, n, d])
}

impl Encoder for VideoMaeV2 {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        crate::vit::set_blocks_precision(&mut self.blocks, precision);
        true
    }

    /// `videomaev2-vitl16-224` (other sizes likewise).
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let [t, h, w] = self.patch_embed.grid([self.frames, self.image, self.image]);
        ([t as usize, h as usize, w as usize], self.hidden as usize)
    }

    /// The history's frames (all 16 for the released models, evenly spaced
    /// ending at the last for other frame counts), `[B, 8, 14, 14, D]` for ViT-L.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let frames = crate::preprocess::evenly_spaced(self.frames, HISTORY_FRAMES as i64);
        let videos = self.transform.apply_clips(histories, &frames, self.device);
        let tokens = self.forward_pixels(&videos)?;
        Ok(token_grid(&tokens, self.output_shape()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_missing_from_config_json_take_the_released_vit_l_values() {
        let c: Config = serde_json::from_value(serde_json::json!({
            "model_type": "videomaev2", "img_size": 160, "embed_dim": 16, "qkv_bias": false
        }))
        .unwrap();
        assert_eq!((c.img_size, c.num_frames, c.vit.embed_dim), (160, 16, 16));
        assert_eq!(
            (c.vit.patch_size, c.vit.depth, c.vit.mlp_hidden_dim),
            (16, 24, 4096)
        );
        assert!(c.use_mean_pooling && !c.vit.qkv_bias);
    }

    #[test]
    fn the_sinusoid_table_alternates_sine_and_cosine() {
        let t = sinusoid_table(3, 4);
        let v = Vec::<f32>::try_from(t.flatten(0, -1)).unwrap();
        // position 0: sin 0, cos 0, sin 0, cos 0
        assert_eq!(&v[..4], &[0.0, 1.0, 0.0, 1.0]);
        // position 2: channel 0,1 at 2 / 10000^0 = 2; channels 2,3 at 2 / 10000^(2/4) = 0.02
        let want = [2f64.sin(), 2f64.cos(), 0.02f64.sin(), 0.02f64.cos()];
        for (g, w) in v[8..].iter().zip(want) {
            assert!((*g as f64 - w).abs() < 1e-7, "{g} vs {w}");
        }
    }
}
