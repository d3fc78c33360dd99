//! Choosing an encoder by name, with its weights, for `plannable encode`.
//!
//! Every encoder's manifest name starts with its zoo name and a dash
//! (`vjepa2.1-vitl16-384`), which is how a cache or checkpoint finds its
//! encoder again.

use crate::pixels::{Thumbnail, THUMBNAIL_PREPROCESSING};
use crate::stage::{sha256_file, LatentSource};
use crate::state::PrivilegedState;
use crate::{
    Dinov2, Encoder, LoadError, Pixels, VideoMaeV2, VideoPrism, Vjepa2, Vjepa21, Vjepa2AcEncoder,
};
use std::path::{Path, PathBuf};
use tch::Device;

/// The built-in encoders that need no weights folder (not pretrained:
/// deterministic downsampled views of the frames).
pub const WEIGHT_FREE: [&str; 2] = ["pixels", "thumbnail"];

/// Whether `name` is one of the [`WEIGHT_FREE`] encoders.
pub fn is_weight_free(name: &str) -> bool {
    WEIGHT_FREE.contains(&name)
}

/// The encoders this build offers, as `--encoder` takes them. `vjepa2-ac`
/// comes before `vjepa2`, so that a search for the first name that prefixes
/// a manifest's encoder (`vjepa2-ac-vitg16-256`) finds it.
pub const AVAILABLE: [&str; 8] = [
    "pixels",
    "thumbnail",
    "dinov2",
    "vjepa2-ac",
    "vjepa2",
    "vjepa2.1",
    "videomaev2",
    "videoprism",
];
/// Why an encoder could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ZooError {
    /// Not a known encoder name.
    #[error("the encoder `{name}` is not available (available: {}; and the privileged state `state`, `state:obs`)", AVAILABLE.join(", "))]
    Unknown {
        /// The name given.
        name: String,
    },
    /// A pretrained encoder without `--weights`.
    #[error("the encoder `{name}` needs a weights folder with config.json and model.safetensors ({source_hint})")]
    NeedsWeights {
        /// The encoder.
        name: String,
        /// Where such a folder comes from.
        source_hint: &'static str,
    },
    /// A weights folder for a weight-free encoder.
    #[error("the weight-free `{name}` encoder takes no weights folder")]
    NoWeights {
        /// The encoder.
        name: String,
    },
    /// Weights were given for privileged state.
    #[error(
        "`{name}` is the simulator's privileged state, not an encoder: it takes no weights folder"
    )]
    StateTakesNoWeights {
        /// The name given.
        name: String,
    },
    /// The weights could not be loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The weights file could not be hashed.
    #[error("cannot read {path} to hash it")]
    Hash {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl plannable_core::Classify for ZooError {
    /// A wrong name or weights folder is the user's; a file that cannot be
    /// read to hash it is a runtime failure.
    fn is_input_error(&self) -> bool {
        !matches!(self, ZooError::Hash { .. })
    }
}

/// A loaded encoder with what its cache manifest records.
pub struct Loaded {
    /// The encoder.
    pub encoder: Box<dyn Encoder>,
    /// Its preprocessing, in words.
    pub preprocessing: &'static str,
    /// SHA-256 of its weights file, if it has one.
    pub weights_sha256: Option<String>,
}

/// What `plannable encode --encoder NAME` selects: a frozen encoder, or the
/// simulator's privileged state (`state`, `state:obs`).
pub enum Source {
    /// A frozen encoder of frame histories.
    Encoder(Loaded),
    /// The perfect-perception control.
    State(PrivilegedState),
}

impl Source {
    /// What makes the latents, for the encode stage.
    pub fn latent_source(&self) -> LatentSource<'_> {
        match self {
            Source::Encoder(l) => LatentSource::Encoder(l.encoder.as_ref()),
            Source::State(s) => LatentSource::State(*s),
        }
    }

    /// SHA-256 of the encoder's weights, if it has any.
    pub fn weights_sha256(&self) -> Option<String> {
        match self {
            Source::Encoder(l) => l.weights_sha256.clone(),
            Source::State(_) => None,
        }
    }

    /// How states become latents, in words (the cache manifest's `preprocessing`).
    pub fn preprocessing(&self) -> &'static str {
        match self {
            Source::Encoder(l) => l.preprocessing,
            Source::State(s) => s.description(),
        }
    }
}

/// The latent source `name` names: privileged state for `state` and
/// `state:obs` (which take no weights), else the encoder [`load`] makes.
pub fn load_source(name: &str, weights: Option<&Path>, device: Device) -> Result<Source, ZooError> {
    match PrivilegedState::from_zoo_name(name) {
        Some(_) if weights.is_some() => Err(ZooError::StateTakesNoWeights {
            name: name.to_string(),
        }),
        Some(state) => Ok(Source::State(state)),
        None => load(name, weights, device).map(Source::Encoder),
    }
}

/// Loads the encoder `name` (weights from `weights` where it needs them) onto `device`.
pub fn load(name: &str, weights: Option<&Path>, device: Device) -> Result<Loaded, ZooError> {
    let need = |source_hint| {
        weights.ok_or(ZooError::NeedsWeights {
            name: name.to_string(),
            source_hint,
        })
    };
    let hash = |dir: &Path| {
        let file = dir.join("model.safetensors");
        sha256_file(&file)
            .map(Some)
            .map_err(|source| ZooError::Hash { path: file, source })
    };
    match name {
        _ if is_weight_free(name) && weights.is_some() => Err(ZooError::NoWeights {
            name: name.to_string(),
        }),
        "pixels" => Ok(Loaded {
            encoder: Box::new(Pixels),
            preprocessing: "history frames 7 and 15, area-averaged 256 -> 32 px, 8x8 grid of 4x4 patches, values in [0, 1]",
            weights_sha256: None,
        }),
        "thumbnail" => Ok(Loaded {
            encoder: Box::new(Thumbnail::standard()),
            preprocessing: THUMBNAIL_PREPROCESSING,
            weights_sha256: None,
        }),
        "dinov2" => {
            let dir = need("a download of facebook/dinov2-large or facebook/dinov2-with-registers-large")?;
            Ok(Loaded {
                encoder: Box::new(Dinov2::load(dir, device)?),
                preprocessing: "last frame; BitImageProcessor: shortest edge 256 bicubic, center crop 224, rescale 1/255, ImageNet mean/std; position embeddings interpolated to 16x16",
                weights_sha256: hash(dir)?,
            })
        }
        "vjepa2" => {
            let dir = need("a download of facebook/vjepa2-vitl-fpc64-256")?;
            Ok(Loaded {
                encoder: Box::new(Vjepa2::load(dir, device)?),
                preprocessing: "16 frames; VJEPA2VideoProcessor: shortest edge 292 bilinear (antialias), center crop 256, rescale 1/255, ImageNet mean/std; tubelet 2",
                weights_sha256: hash(dir)?,
            })
        }
        "vjepa2.1" => {
            let dir = need("written by `plannable convert-weights --encoder vjepa2.1` from facebookresearch/vjepa2's vjepa2_1_vitl_dist_vitG_384.pt")?;
            Ok(Loaded {
                encoder: Box::new(Vjepa21::load(dir, device)?),
                preprocessing: "16 frames; V-JEPA 2 evaluation transform at 384: shortest edge 438 bilinear (antialias), center crop 384, rescale 1/255, ImageNet mean/std; tubelet 2",
                weights_sha256: hash(dir)?,
            })
        }
        "vjepa2-ac" => {
            let dir = need("written by `plannable convert-weights --encoder vjepa2-ac` from facebookresearch/vjepa2's vjepa2-ac-vitg.pt")?;
            Ok(Loaded {
                encoder: Box::new(Vjepa2AcEncoder::load(dir, device)?),
                preprocessing: "last frame, alone, repeated to a tubelet of 2; resized to 256 x 256 as a whole (no crop; 256 px frames as they are), rescale 1/255, ImageNet mean/std; outputs layer-normed without affine (eps 1e-5)",
                weights_sha256: hash(dir)?,
            })
        }
        "videomaev2" => {
            let dir = need("written by `plannable convert-weights --encoder videomaev2` from an OpenGVLab/VideoMAEv2 ViT-L checkpoint")?;
            Ok(Loaded {
                encoder: Box::new(VideoMaeV2::load(dir, device)?),
                preprocessing: "16 frames; VideoMAEv2 validation transform: shortest edge 224 with OpenCV INTER_LINEAR, center crop 224, rescale 1/255, ImageNet mean/std; tubelet 2",
                weights_sha256: hash(dir)?,
            })
        }
        "videoprism" => {
            let dir = need("written by `plannable convert-weights --encoder videoprism` from google-deepmind/videoprism's flax_large_f8r288_repeated.npz")?;
            Ok(Loaded {
                encoder: Box::new(VideoPrism::load(dir, device)?),
                preprocessing: "8 frames (history frames 1, 3, ..., 15); VideoPrism processor: resized to 288 x 288 bicubic (antialias), rescale 1/255, not normalised",
                weights_sha256: hash(dir)?,
            })
        }
        other => Err(ZooError::Unknown {
            name: other.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_weights_are_checked() {
        let err = load("clip", None, Device::Cpu).err().unwrap().to_string();
        assert!(
            err.contains(
                "available: pixels, thumbnail, dinov2, vjepa2-ac, vjepa2, vjepa2.1, videomaev2, videoprism"
            ),
            "{err}"
        );
        let err = load("dinov2", None, Device::Cpu).err().unwrap().to_string();
        assert!(err.contains("needs a weights folder"), "{err}");
        for name in ["pixels", "thumbnail"] {
            let err = load(name, Some(Path::new("/x")), Device::Cpu)
                .err()
                .unwrap();
            assert!(matches!(err, ZooError::NoWeights { .. }), "{err}");
            assert!(err.to_string().contains(&format!("`{name}`")), "{err}");
            let loaded = load(name, None, Device::Cpu).unwrap();
            assert_eq!(loaded.encoder.name(), name);
            assert!(loaded.weights_sha256.is_none());
        }
        assert_eq!(
            load("thumbnail", None, Device::Cpu)
                .unwrap()
                .encoder
                .output_shape(),
            ([1, 1, 1], 192)
        );
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let loaded = load("dinov2", Some(&fixtures.join("dinov2")), Device::Cpu).unwrap();
        assert_eq!(loaded.weights_sha256.unwrap().len(), 64);
        let wrong = load("vjepa2", Some(&fixtures.join("dinov2")), Device::Cpu)
            .err()
            .unwrap();
        assert!(wrong.to_string().contains("model_type"), "{wrong}");
        let videomae = load(
            "videomaev2",
            Some(&fixtures.join("videomaev2")),
            Device::Cpu,
        )
        .unwrap();
        assert_eq!(videomae.encoder.output_shape(), ([8, 14, 14], 16));
        let prism = load(
            "videoprism",
            Some(&fixtures.join("videoprism")),
            Device::Cpu,
        )
        .unwrap();
        assert_eq!(prism.encoder.output_shape(), ([8, 16, 16], 16));
    }
}
