//! V-JEPA 2.1 (facebookresearch/vjepa2, `app/vjepa_2_1/models/vision_transformer.py`,
//! ViT-L/16 at 384 px: `vjepa2_1_vitl_dist_vitG_384`), on the official
//! tensor names of the checkpoint's `ema_encoder` (`plannable
//! convert-weights --encoder vjepa2.1` writes them). There is no Hugging
//! Face port; nothing here has been run against the reference (see the
//! tests for what is checked instead).
//!
//! The encoder is V-JEPA 2's ([`crate::Vjepa2`]: Conv3d tubelets of 2 x 16 x
//! 16, pre-norm blocks with 3D RoPE, no absolute positions) with these
//! differences, each from the 2.1 source:
//!
//! - **RoPE frequency layout** (`utils/modules.py`, `rotate_queries_or_keys`):
//!   sines and cosines `repeat_interleave(2)`, so both channels of a pair
//!   turn by the same angle ([`RopeLayout::Interleaved`]), where V-JEPA 2
//!   tiles them.
//! - **RoPE position interpolation** (`RoPEAttention`, `interpolate_rope`):
//!   positions come from the input's own patch grid (`H_patches`,
//!   `W_patches`), and height and width positions are rescaled to the
//!   training grid, `p * (G - 1) / (H_patches - 1)` with `G = 256 / 16 =
//!   16` (`252 / 14` for patch 14), so a 384 px input (24 x 24 patches)
//!   spans the positions 0..15 the model was pre-trained on. Depth
//!   positions are tubelet indices, not rescaled.
//! - **A separate image patch embedding** (`patch_embed_img`, Conv3d with
//!   tubelet 1), used when the clip has `img_temporal_dim_size` (1) frames.
//! - **Modality embeddings**: `video_mod_embed` or `img_mod_embed` added to
//!   every token right after the patch embedding.
//! - **Multi-norm output**: no single final norm but one layer norm per
//!   hierarchical layer (`norms_block`, four for ViT-L); the evaluation
//!   output is the last of them applied to the final tokens
//!   (`norms_block[-1](x)`), which for ViT-L (`n_output_distillation=1`) is
//!   also its distillation output. The other norms only serve the
//!   reference's training outputs and are not read.
//!
//! The network itself, with these pieces as options ([`VitVariant`]), is
//! `OfficialVjepaVit`, which the V-JEPA 2-AC encoder
//! ([`crate::Vjepa2AcEncoder`]: V-JEPA 2's ViT-g/16 under the same official
//! names, tiled RoPE, none of the 2.1 pieces, final `norm`) shares.
//!
//! A video encoder: all 16 history frames, prepared as V-JEPA 2's
//! evaluation transform at the model's size ([`EvalTransform::vjepa2`]:
//! shortest edge `int(384 * 256 / 224) = 438` bilinear, center crop 384,
//! ImageNet mean and std, as `notebooks/vjepa21_train_classifier.py`'s
//! `build_val_transform`). Output: `[B, 8, 24, 24, 1024]` for ViT-L.

use crate::preprocess::EvalTransform;
use crate::rope::{grid_positions, Rope, RopeLayout};
use crate::vit::{
    run_blocks, token_grid, vit_tag, Block, HfFolder, LayerNorm, Linear, LoadError, OfficialVit,
    PatchEmbed, SelfAttention,
};
use crate::weights::WeightError;
use crate::{check_histories, check_video_pixels, EncodeError, Encoder, HISTORY_FRAMES};
use serde::Deserialize;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The fields of `config.json` (as convert-weights writes them); defaults
/// are the released ViT-L's.
#[derive(Deserialize)]
#[serde(default)]
struct Config {
    img_size: i64,
    #[serde(flatten)]
    vit: OfficialVit,
    interpolate_rope: bool,
    modality_embedding: bool,
    img_temporal_dim_size: Option<i64>,
    num_output_norms: i64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            img_size: 384,
            vit: OfficialVit::default(),
            interpolate_rope: true,
            modality_embedding: true,
            img_temporal_dim_size: Some(1),
            num_output_norms: 4,
        }
    }
}

/// The `model_type` of the folders convert-weights writes.
const MODEL_TYPE: &str = "vjepa2_1";

/// The patch embedding of one modality and the embedding added after it.
struct Modality {
    patch_embed: PatchEmbed<3>,
    /// `[1, 1, D]`, if the model has modality embeddings.
    embedding: Option<Tensor>,
}

/// Which of the official V-JEPA ViT's variant pieces a model has (V-JEPA 2.1
/// sets them from its config; the V-JEPA 2 ViT-g/16 of V-JEPA 2-AC has none
/// of the 2.1 pieces and the tiled RoPE layout).
pub(crate) struct VitVariant<'a> {
    /// Rescale RoPE height and width positions to the 16-patch training grid.
    pub(crate) interpolate_rope: bool,
    /// `video_mod_embed` (and `img_mod_embed`) added after the patch embedding.
    pub(crate) modality_embedding: bool,
    /// The clip length that takes the image patch embedding, if there is one.
    pub(crate) img_temporal_dim_size: Option<i64>,
    /// The RoPE frequency layout.
    pub(crate) rope_layout: RopeLayout,
    /// The name of the final layer norm's tensors (`norm`, `norms_block.3`).
    pub(crate) final_norm: &'a str,
}

/// The official facebookresearch/vjepa2 Vision Transformer (tensor names of
/// `vision_transformer.py`: `patch_embed.proj`, `blocks.N.attn.qkv`, ...),
/// with the variant pieces of [`VitVariant`]; on one device.
pub(crate) struct OfficialVjepaVit {
    device: Device,
    hidden: i64,
    heads: i64,
    channels: i64,
    patch: i64,
    tubelet: i64,
    video: Modality,
    /// The image path and the clip length that selects it.
    image: Option<(i64, Modality)>,
    /// The training grid RoPE positions are rescaled to, if they are.
    rope_grid: Option<i64>,
    pub(crate) rope_layout: RopeLayout,
    blocks: Vec<Block>,
    norm: LayerNorm,
}

impl OfficialVjepaVit {
    /// Its blocks' matmuls and attention in `precision`.
    pub(crate) fn set_precision(&mut self, precision: crate::Precision) {
        crate::vit::set_blocks_precision(&mut self.blocks, precision);
    }

    /// The ViT of sizes `v` and pieces `variant` from `folder`'s tensors
    /// (under their official names at the root of the file), each checked
    /// against the sizes.
    pub(crate) fn load<C: serde::de::DeserializeOwned>(
        folder: &HfFolder<C>,
        v: &OfficialVit,
        variant: VitVariant,
    ) -> Result<OfficialVjepaVit, LoadError> {
        let d = v.embed_dim;
        let rope_grid = match (variant.interpolate_rope, v.patch_size) {
            (false, _) => None,
            (true, 16) => Some(256 / 16),
            (true, 14) => Some(252 / 14),
            (true, p) => {
                return Err(folder.unsupported(format!(
                    "interpolate_rope with patch_size {p} (the reference defines the training grid for 14 and 16 only)"
                )))
            }
        };
        let cfg = v.block_config(folder)?;
        let vb = folder.weights();
        let modality =
            |patch_embed: &str, tubelet: i64, embedding: &str| -> Result<_, WeightError> {
                Ok(Modality {
                    patch_embed: PatchEmbed::load(
                        &vb.pp(patch_embed).pp("proj"),
                        v.in_chans,
                        d,
                        [tubelet, v.patch_size, v.patch_size],
                    )?,
                    embedding: variant
                        .modality_embedding
                        .then(|| vb.get(embedding, &[1, 1, d]))
                        .transpose()?,
                })
            };
        let video = modality("patch_embed", v.tubelet_size, "video_mod_embed")?;
        let image = match variant.img_temporal_dim_size {
            None => None,
            Some(frames) => Some((frames, modality("patch_embed_img", 1, "img_mod_embed")?)),
        };
        let blocks = (0..v.depth)
            .map(|i| {
                let block = vb.pp("blocks").pp(i);
                let attn = block.pp("attn");
                let qkv = Linear::load(&attn.pp("qkv"), d, 3 * d, v.qkv_bias)?;
                let attention = SelfAttention::load(qkv, &attn.pp("proj"), &cfg)?;
                Block::load(&block, ["norm1", "norm2"], attention, &cfg)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(OfficialVjepaVit {
            device: vb.device(),
            hidden: d,
            heads: v.num_heads,
            channels: v.in_chans,
            patch: v.patch_size,
            tubelet: v.tubelet_size,
            video,
            image,
            rope_grid,
            rope_layout: variant.rope_layout,
            blocks,
            norm: LayerNorm::load(&vb.pp(variant.final_norm), &cfg)?,
        })
    }

    /// The token width `D`.
    pub(crate) fn hidden(&self) -> i64 {
        self.hidden
    }

    /// The patch side in pixels.
    pub(crate) fn patch(&self) -> i64 {
        self.patch
    }

    /// The frames per video tubelet.
    pub(crate) fn tubelet(&self) -> i64 {
        self.tubelet
    }

    /// The device the model runs on.
    pub(crate) fn device(&self) -> Device {
        self.device
    }

    /// The network on preprocessed clips `float32 [B, T, C, H, W]`: the
    /// reference's evaluation output `[B, N, D]` (tokens in (tubelet, row,
    /// column) order, after the final norm), on the model's device.
    ///
    /// As the reference: a clip of `img_temporal_dim_size` frames takes the
    /// image path (one token row per frame), any other the video path
    /// (`T / tubelet` token frames; a remainder frame is dropped); with RoPE
    /// interpolation the patch grid must be at least 2 x 2 (the reference
    /// divides by `H_patches - 1`).
    pub(crate) fn forward_pixels(
        &self,
        pixel_values_videos: &Tensor,
    ) -> Result<Tensor, EncodeError> {
        let s = pixel_values_videos.size();
        let image = self
            .image
            .as_ref()
            .filter(|(frames, _)| s.len() == 5 && s[1] == *frames)
            .map(|(_, m)| m);
        let min_frames = if image.is_some() { 1 } else { self.tubelet };
        let min_side = self.patch * if self.rope_grid.is_some() { 2 } else { 1 };
        check_video_pixels(pixel_values_videos, self.channels, min_frames, min_side)?;
        let modality = image.unwrap_or(&self.video);
        Ok(tch::no_grad(|| {
            let x = pixel_values_videos
                .to_device(self.device)
                .to_kind(Kind::Float)
                .permute([0, 2, 1, 3, 4]);
            let mut tokens = modality.patch_embed.forward(&x);
            if let Some(e) = &modality.embedding {
                tokens += e;
            }
            let [hp, wp] = [s[3] / self.patch, s[4] / self.patch];
            let positions = self.rope_positions(tokens.size()[1], hp, wp);
            let rope = Rope::new(&positions, self.hidden / self.heads, self.rope_layout);
            let rotate = |t: &Tensor| rope.apply(t);
            self.norm
                .forward(&run_blocks(&self.blocks, tokens, Some(&rotate)))
        }))
    }

    /// The RoPE positions of `tokens` tokens on `hp x wp` patch frames:
    /// depth unchanged, height and width rescaled to the training grid `G`
    /// as `p * (G - 1) / (hp - 1)` (computed in float32 in that order, as
    /// the reference) when the model interpolates.
    fn rope_positions(&self, tokens: i64, hp: i64, wp: i64) -> [Tensor; 3] {
        let [depth, height, width] = grid_positions(tokens, hp, wp, self.device);
        match self.rope_grid {
            None => [depth, height, width],
            Some(g) => {
                let scale = |p: Tensor, n: i64| p * (g - 1) as f64 / (n - 1) as f64;
                [depth, scale(height, hp), scale(width, wp)]
            }
        }
    }
}

/// A V-JEPA 2.1 video (and image) encoder on one device.
pub struct Vjepa21 {
    name: String,
    transform: EvalTransform,
    vit: OfficialVjepaVit,
}

impl Vjepa21 {
    /// Loads `dir/config.json` (`model_type` `vjepa2_1`) and
    /// `dir/model.safetensors` onto `device`, checking every tensor the
    /// encoder reads against the config.
    pub fn load(dir: &Path, device: Device) -> Result<Vjepa21, LoadError> {
        let folder: HfFolder<Config> = HfFolder::read(dir, &[MODEL_TYPE], device)?;
        let c = &folder.config;
        let v = &c.vit;
        if c.num_output_norms < 1 {
            return Err(folder.unsupported(format!("num_output_norms {}", c.num_output_norms)));
        }
        let last_norm = format!("norms_block.{}", c.num_output_norms - 1);
        let variant = VitVariant {
            interpolate_rope: c.interpolate_rope,
            modality_embedding: c.modality_embedding,
            img_temporal_dim_size: c.img_temporal_dim_size,
            rope_layout: RopeLayout::Interleaved,
            final_norm: &last_norm,
        };
        Ok(Vjepa21 {
            name: format!(
                "vjepa2.1-{}-{}",
                vit_tag(v.embed_dim, v.depth, v.patch_size),
                c.img_size
            ),
            transform: EvalTransform::vjepa2(c.img_size),
            vit: OfficialVjepaVit::load(&folder, v, variant)?,
        })
    }

    /// The encoder on preprocessed clips `float32 [B, T, C, H, W]`: the
    /// reference's evaluation output `[B, N, D]` (tokens in (tubelet, row,
    /// column) order), on the model's device.
    ///
    /// As the reference: a clip of `img_temporal_dim_size` frames takes the
    /// image path (one token row per frame), any other the video path
    /// (`T / tubelet` token frames; a remainder frame is dropped); with RoPE
    /// interpolation the patch grid must be at least 2 x 2 (the reference
    /// divides by `H_patches - 1`).
    pub fn forward_pixels(&self, pixel_values_videos: &Tensor) -> Result<Tensor, EncodeError> {
        self.vit.forward_pixels(pixel_values_videos)
    }
}

impl Encoder for Vjepa21 {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        self.vit.set_precision(precision);
        true
    }

    /// `vjepa2.1-vitl16-384` (other sizes likewise).
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let g = (self.transform.crop() / self.vit.patch) as usize;
        let t = (HISTORY_FRAMES as i64 / self.vit.tubelet) as usize;
        ([t, g, g], self.vit.hidden as usize)
    }

    /// All 16 frames' tokens, `[B, 16 / tubelet, crop / patch, crop / patch, D]`.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let frames: Vec<i64> = (0..HISTORY_FRAMES as i64).collect();
        let videos = self
            .transform
            .apply_clips(histories, &frames, self.vit.device);
        let tokens = self.forward_pixels(&videos)?;
        Ok(token_grid(&tokens, self.output_shape()))
    }
}

#[cfg(test)]
mod tests {
    //! No reference implementation runs here (V-JEPA 2.1 has no Hugging Face
    //! port), so these check invariants: the 2.1 pieces switched off give
    //! V-JEPA 2 exactly, and each 2.1 piece does what the source says.

    use super::*;
    use crate::Vjepa2;
    use std::path::PathBuf;

    fn vjepa2_fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vjepa2")
    }

    /// The tiny V-JEPA 2 fixture (transformers' layout) renamed into the
    /// official V-JEPA 2.1 layout, with `config` (JSON fields added to the
    /// sizes) and `edit` applied to the tensors.
    fn vjepa21_folder(
        config: serde_json::Value,
        edit: impl FnOnce(&mut Vec<(String, Tensor)>),
    ) -> tempfile::TempDir {
        let hf: std::collections::HashMap<String, Tensor> =
            Tensor::read_safetensors(vjepa2_fixture().join("model.safetensors"))
                .unwrap()
                .into_iter()
                .collect();
        let get = |n: &str| hf[n].shallow_clone();
        let mut out = vec![
            (
                "patch_embed.proj.weight".to_string(),
                get("encoder.embeddings.patch_embeddings.proj.weight"),
            ),
            (
                "patch_embed.proj.bias".to_string(),
                get("encoder.embeddings.patch_embeddings.proj.bias"),
            ),
            (
                "norms_block.0.weight".to_string(),
                get("encoder.layernorm.weight"),
            ),
            (
                "norms_block.0.bias".to_string(),
                get("encoder.layernorm.bias"),
            ),
        ];
        for i in 0..2 {
            let (p, q) = (format!("encoder.layer.{i}."), format!("blocks.{i}."));
            for kind in ["weight", "bias"] {
                let parts: Vec<Tensor> = ["query", "key", "value"]
                    .iter()
                    .map(|n| get(&format!("{p}attention.{n}.{kind}")))
                    .collect();
                out.push((format!("{q}attn.qkv.{kind}"), Tensor::cat(&parts, 0)));
                for (ours, theirs) in [
                    ("attn.proj", "attention.proj"),
                    ("norm1", "norm1"),
                    ("norm2", "norm2"),
                    ("mlp.fc1", "mlp.fc1"),
                    ("mlp.fc2", "mlp.fc2"),
                ] {
                    out.push((
                        format!("{q}{ours}.{kind}"),
                        get(&format!("{p}{theirs}.{kind}")),
                    ));
                }
            }
        }
        edit(&mut out);
        let dir = tempfile::tempdir().unwrap();
        Tensor::write_safetensors(&out, dir.path().join("model.safetensors")).unwrap();
        let mut cfg = serde_json::json!({
            "model_type": "vjepa2_1", "img_size": 256, "patch_size": 16, "tubelet_size": 2,
            "in_chans": 3, "embed_dim": 64, "depth": 2, "num_heads": 2, "mlp_hidden_dim": 256,
            "qkv_bias": true, "layer_norm_eps": 1e-6, "num_output_norms": 1,
        });
        cfg.as_object_mut()
            .unwrap()
            .extend(config.as_object().unwrap().clone());
        std::fs::write(dir.path().join("config.json"), cfg.to_string()).unwrap();
        dir
    }

    /// The 2.1-only parts off: no RoPE interpolation, no modality or image embeddings.
    fn plain() -> serde_json::Value {
        serde_json::json!({
            "interpolate_rope": false, "modality_embedding": false, "img_temporal_dim_size": null
        })
    }

    fn max_abs(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        (a - b).abs().max().double_value(&[])
    }

    fn noise(shape: &[i64], seed: i64) -> Tensor {
        tch::manual_seed(seed);
        Tensor::randn(shape, (Kind::Float, Device::Cpu))
    }

    #[test]
    fn with_the_2_1_parts_disabled_and_the_v2_rope_layout_it_is_vjepa2() {
        let dir = vjepa21_folder(plain(), |_| {});
        let mut model = Vjepa21::load(dir.path(), Device::Cpu).unwrap();
        model.vit.rope_layout = RopeLayout::Tiled;
        let reference = Vjepa2::load(&vjepa2_fixture(), Device::Cpu).unwrap();
        assert_eq!(model.name(), "vjepa2.1-vit-w64-d2-p16-256");
        assert_eq!(model.output_shape(), reference.output_shape());
        tch::manual_seed(0);
        let histories = Tensor::randint(256, [1, 16, 256, 256, 3], (Kind::Uint8, Device::Cpu));
        let err = max_abs(
            &model.encode(&histories).unwrap(),
            &reference.encode(&histories).unwrap(),
        );
        assert!(err < 1e-6, "max abs {err}");
        // The 2.1 layout changes the output: the layouts differ (head_dim 32: segments of 10).
        model.vit.rope_layout = RopeLayout::Interleaved;
        let err = max_abs(
            &model.encode(&histories).unwrap(),
            &reference.encode(&histories).unwrap(),
        );
        assert!(err > 1e-3, "max abs {err}");
    }

    #[test]
    fn rope_positions_are_rescaled_to_the_16_patch_training_grid() {
        let dir = vjepa21_folder(
            serde_json::json!({"modality_embedding": false, "img_temporal_dim_size": null}),
            |_| {},
        );
        let model = Vjepa21::load(dir.path(), Device::Cpu).unwrap();
        let v = |t: &Tensor| Vec::<f32>::try_from(t).unwrap();
        // 24 x 24 patches (384 px): height and width 0..23 map onto 0..15.
        let [d, h, w] = model.vit.rope_positions(2 * 24 * 24, 24, 24);
        let (d, h, w) = (v(&d), v(&h), v(&w));
        assert_eq!((d[0], d[575], d[576], d[1151]), (0.0, 0.0, 1.0, 1.0));
        assert_eq!((h[0], w[0], h[575], w[575]), (0.0, 0.0, 15.0, 15.0));
        assert_eq!(w[1], 15.0f32 / 23.0);
        assert_eq!(h[24], 15.0f32 / 23.0);
        // A non-square 8 x 4 grid: each axis by its own size.
        let [_, h, w] = model.vit.rope_positions(32, 8, 4);
        assert_eq!((v(&h)[31], v(&w)[31], v(&w)[1]), (15.0, 15.0, 5.0));
        // On the training grid itself the positions are the plain indices.
        let [_, h, w] = model.vit.rope_positions(256, 16, 16);
        let indices = grid_positions(256, 16, 16, Device::Cpu);
        assert!(h.equal(&indices[1]) && w.equal(&indices[2]));
        // Without interpolation, never rescaled.
        let off = Vjepa21::load(vjepa21_folder(plain(), |_| {}).path(), Device::Cpu).unwrap();
        assert!(off.vit.rope_positions(576, 24, 24)[1]
            .equal(&grid_positions(576, 24, 24, Device::Cpu)[1]));
    }

    #[test]
    fn the_video_modality_embedding_is_added_after_the_patch_embedding() {
        // Adding video_mod_embed to every token is the same as adding it to the
        // patch embedding's bias.
        let embed = noise(&[1, 1, 64], 1);
        let with = vjepa21_folder(serde_json::json!({"img_temporal_dim_size": null}), |w| {
            w.push(("video_mod_embed".into(), embed.shallow_clone()));
        });
        let shifted = vjepa21_folder(
            serde_json::json!({"img_temporal_dim_size": null, "modality_embedding": false}),
            |w| {
                for (n, t) in w.iter_mut() {
                    if n == "patch_embed.proj.bias" {
                        *t = &*t + embed.view([64]);
                    }
                }
            },
        );
        let clip = noise(&[1, 4, 3, 48, 64], 2);
        let a = Vjepa21::load(with.path(), Device::Cpu)
            .unwrap()
            .forward_pixels(&clip)
            .unwrap();
        let b = Vjepa21::load(shifted.path(), Device::Cpu)
            .unwrap()
            .forward_pixels(&clip)
            .unwrap();
        assert_eq!(a.size(), [1, 2 * 3 * 4, 64]);
        assert!(max_abs(&a, &b) < 1e-5, "{}", max_abs(&a, &b));
    }

    #[test]
    fn a_single_frame_takes_the_image_patch_embedding_and_its_modality_embedding() {
        // The image path (tubelet 1) on one frame equals the video path on that
        // frame and a second one the video kernel ignores (its second time
        // slice zeroed), the video modality embedding being the image one.
        let kernel = noise(&[64, 3, 1, 16, 16], 3) * 0.05;
        let (bias, embed) = (noise(&[64], 4) * 0.2, noise(&[1, 1, 64], 5));
        let image_dir = vjepa21_folder(serde_json::json!({}), |w| {
            w.push(("patch_embed_img.proj.weight".into(), kernel.shallow_clone()));
            w.push(("patch_embed_img.proj.bias".into(), bias.shallow_clone()));
            w.push(("img_mod_embed".into(), embed.shallow_clone()));
            w.push(("video_mod_embed".into(), noise(&[1, 1, 64], 6)));
        });
        let video_dir = vjepa21_folder(serde_json::json!({"img_temporal_dim_size": null}), |w| {
            for (n, t) in w.iter_mut() {
                if n == "patch_embed.proj.weight" {
                    *t = Tensor::cat(&[kernel.shallow_clone(), kernel.zeros_like()], 2);
                }
                if n == "patch_embed.proj.bias" {
                    *t = bias.shallow_clone();
                }
            }
            w.push(("video_mod_embed".into(), embed.shallow_clone()));
        });
        let frame = noise(&[2, 1, 3, 32, 48], 7);
        let image = Vjepa21::load(image_dir.path(), Device::Cpu).unwrap();
        let a = image.forward_pixels(&frame).unwrap();
        let two = Tensor::cat(&[frame.shallow_clone(), noise(&[2, 1, 3, 32, 48], 8)], 1);
        let b = Vjepa21::load(video_dir.path(), Device::Cpu)
            .unwrap()
            .forward_pixels(&two)
            .unwrap();
        assert_eq!(a.size(), [2, 2 * 3, 64]);
        assert!(max_abs(&a, &b) < 1e-5, "{}", max_abs(&a, &b));
        // Two frames take the video path instead: a different embedding.
        assert!(max_abs(&image.forward_pixels(&two).unwrap(), &b) > 1e-3);
    }

    #[test]
    fn inputs_the_reference_cannot_take_are_refused() {
        let model = Vjepa21::load(vjepa21_folder(plain(), |_| {}).path(), Device::Cpu).unwrap();
        let one = noise(&[1, 1, 3, 32, 32], 9);
        let msg = model.forward_pixels(&one).unwrap_err().to_string();
        assert!(msg.contains("T >= 2"), "{msg}");
        let interpolating = Vjepa21::load(
            vjepa21_folder(
                serde_json::json!({"modality_embedding": false, "img_temporal_dim_size": null}),
                |_| {},
            )
            .path(),
            Device::Cpu,
        )
        .unwrap();
        let thin = noise(&[1, 2, 3, 16, 64], 10);
        let msg = interpolating.forward_pixels(&thin).unwrap_err().to_string();
        assert!(msg.contains("H >= 32"), "{msg}");
    }

    /// bf16 blocks (`--precision bf16`) against fp32 on the V-JEPA 2.1
    /// test folder (interleaved RoPE, interpolation and the video modality
    /// embedding on): every token's cosine to fp32 at least 0.999.
    #[test]
    fn bf16_tokens_keep_a_cosine_of_0_999_to_fp32() {
        let dir = vjepa21_folder(serde_json::json!({"img_temporal_dim_size": null}), |w| {
            w.push(("video_mod_embed".into(), noise(&[1, 1, 64], 1)));
        });
        let mut model = Vjepa21::load(dir.path(), Device::Cpu).unwrap();
        tch::manual_seed(0);
        let histories = Tensor::randint(256, [1, 16, 256, 256, 3], (Kind::Uint8, Device::Cpu));
        let fp32 = model.encode(&histories).unwrap();
        assert!(model.set_precision(crate::Precision::Bf16));
        let bf16 = model.encode(&histories).unwrap();
        assert_eq!(bf16.kind(), Kind::Float);
        let d = fp32.size()[4];
        let cos =
            Tensor::cosine_similarity(&fp32.reshape([-1, d]), &bf16.reshape([-1, d]), 1, 1e-12);
        let (min, mean) = (
            cos.min().double_value(&[]),
            cos.mean(Kind::Double).double_value(&[]),
        );
        eprintln!("vjepa2.1 bf16 vs fp32: token cosine min {min:.6}, mean {mean:.6}");
        assert!(min >= 0.999, "min token cosine {min}");
    }
}
