//! The V-JEPA 2-AC encoder: the V-JEPA 2 ViT-g/16 on single images; see
//! the module docs.

use super::{normalize_reps, FolderConfig, MODEL_TYPE};
use crate::preprocess::{IMAGENET_MEAN, IMAGENET_STD};
use crate::rope::RopeLayout;
use crate::vit::{token_grid, vit_tag, HfFolder, LoadError};
use crate::vjepa2_1::{OfficialVjepaVit, VitVariant};
use crate::{check_histories, EncodeError, Encoder, HISTORY_FRAMES};
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The V-JEPA 2-AC image encoder on one device.
pub struct Vjepa2AcEncoder {
    name: String,
    img_size: i64,
    vit: OfficialVjepaVit,
}

impl Vjepa2AcEncoder {
    /// Loads `dir/config.json` (`model_type` `vjepa2_ac`) and the encoder's
    /// `dir/model.safetensors` onto `device`, checking every tensor it reads
    /// against the config.
    pub fn load(dir: &Path, device: Device) -> Result<Vjepa2AcEncoder, LoadError> {
        let folder: HfFolder<FolderConfig> = HfFolder::read(dir, &[MODEL_TYPE], device)?;
        let c = &folder.config;
        // The patch embedding, 12 tensors a block, the final norm.
        folder.require_tensor_count(
            (2 + 12 * c.vit.depth + 2) as usize,
            &format!("{} encoder blocks", c.vit.depth),
        )?;
        let variant = VitVariant {
            interpolate_rope: false,
            modality_embedding: false,
            img_temporal_dim_size: None,
            rope_layout: RopeLayout::Tiled,
            final_norm: "norm",
        };
        Ok(Vjepa2AcEncoder {
            name: format!(
                "vjepa2-ac-{}-{}",
                vit_tag(c.vit.embed_dim, c.vit.depth, c.vit.patch_size),
                c.img_size
            ),
            img_size: c.img_size,
            vit: OfficialVjepaVit::load(&folder, &c.vit, variant)?,
        })
    }

    /// Preprocesses `uint8 [N, H, W, 3]` frames into the model's `float32
    /// [N, 3, S, S]` inputs on its device: the whole frame resized to `S x
    /// S` (bilinear, no antialiasing, `align_corners=False`, on 0..255
    /// values, as the reference's `random_resized_crop` of scale 1; frames
    /// of that size are left as they are), rescaled by 1/255, ImageNet mean
    /// and std.
    pub fn preprocess(&self, frames: &Tensor) -> Tensor {
        let s = self.img_size;
        let x = frames
            .to_device(self.vit.device())
            .permute([0, 3, 1, 2])
            .to_kind(Kind::Float);
        let x = if x.size()[2..] == [s, s] {
            x
        } else {
            x.upsample_bilinear2d([s, s], false, None, None)
        };
        let channel = |v: [f64; 3]| {
            Tensor::from_slice(&v.map(|c| c as f32))
                .to_device(self.vit.device())
                .view([1, 3, 1, 1])
        };
        (x / 255.0 - channel(IMAGENET_MEAN)) / channel(IMAGENET_STD)
    }

    /// `world_model_wrapper.encode` on preprocessed images `float32 [N, 3,
    /// H, W]`: each image repeated to fill one tubelet, then the ViT and
    /// [`normalize_reps`]: `[N, (H/16)(W/16), E]` on the model's device.
    pub fn encode_images(&self, images: &Tensor) -> Result<Tensor, EncodeError> {
        let s = images.size();
        if s.len() != 4 {
            return Err(EncodeError::BadPixels {
                expected: "[N, 3, H, W]".into(),
                shape: s,
            });
        }
        let clips = images.unsqueeze(1).repeat([1, self.vit.tubelet(), 1, 1, 1]);
        let tokens = self.vit.forward_pixels(&clips)?;
        Ok(tch::no_grad(|| normalize_reps(&tokens)))
    }

    /// [`Vjepa2AcEncoder::preprocess`] then [`Vjepa2AcEncoder::encode_images`]
    /// on `uint8 [N, H, W, 3]` frames: `[N, 256, E]` for the released size.
    pub fn encode_frames(&self, frames: &Tensor) -> Result<Tensor, EncodeError> {
        self.encode_images(&self.preprocess(frames))
    }
}

impl Encoder for Vjepa2AcEncoder {
    fn set_precision(&mut self, precision: crate::Precision) -> bool {
        self.vit.set_precision(precision);
        true
    }

    /// `vjepa2-ac-vitg16-256` for the release.
    fn name(&self) -> &str {
        &self.name
    }

    fn output_shape(&self) -> ([usize; 3], usize) {
        let g = (self.img_size / self.vit.patch()) as usize;
        ([1, g, g], self.vit.hidden() as usize)
    }

    /// The **last** frame of each history only (V-JEPA 2-AC encodes images
    /// one by one, and the world model's latent of a step is that of its
    /// current frame): `[B, 1, 16, 16, 1408]`, layer-normed.
    fn encode(&self, histories: &Tensor) -> Result<Tensor, EncodeError> {
        check_histories(histories)?;
        let last = histories.select(1, HISTORY_FRAMES as i64 - 1);
        let tokens = self.encode_frames(&last)?;
        Ok(token_grid(&tokens, self.output_shape()))
    }
}
