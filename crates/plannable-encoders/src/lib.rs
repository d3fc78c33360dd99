//! The frozen encoder zoo of PROTOCOL.md section 1, on tch (libtorch), and
//! the `encode` stage ([`stage::encode_dataset`]) that turns a collected
//! dataset into a latent cache: with an [`Encoder`], or with the simulator's
//! privileged state ([`PrivilegedState`], the perfect-perception control).
//!
//! Every encoder takes a batch of observation histories (the last 16 env-step
//! frames, 256x256 RGB, `uint8 [B, 16, 256, 256, 3]`) and returns latent
//! tokens as `float32 [B, T, H, W, D]` (time, grid rows, grid columns,
//! width); image encoders have `T = 1`. Each encoder resamples the history to
//! its own input format (frame count, resolution, normalisation) as its
//! reference evaluation transform does. Weights are loaded from safetensors
//! folders (the Hugging Face downloads, or what [`convert`] makes of an
//! official checkpoint) and checked name by name and shape by shape.
//!
//! The encoders: [`Pixels`] (weight-free), [`Dinov2`], [`Vjepa2`],
//! [`Vjepa21`], [`Vjepa2AcEncoder`], [`VideoMaeV2`] and [`VideoPrism`], found by name in [`zoo`];
//! `plannable-bench` times them beside their PyTorch references. [`vjepa2_ac`]
//! also holds the released V-JEPA 2-AC action-conditioned predictor
//! ([`Vjepa2AcPredictor`]), a world model of its own.

pub mod convert;
pub mod dinov2;
mod opencv;
pub mod pixels;
pub mod pooling;
pub mod preprocess;
pub mod python_tools;
mod rope;
pub mod stage;
pub mod state;
pub mod videomaev2;
pub mod videoprism;
pub mod vit;
pub mod vjepa2;
pub mod vjepa2_1;
pub mod vjepa2_ac;
pub mod weights;
pub mod zoo;

pub use dinov2::Dinov2;
pub use pixels::Pixels;
pub use pooling::{TokenSpec, TokenSpecError};
pub use state::PrivilegedState;
pub use videomaev2::VideoMaeV2;
pub use videoprism::VideoPrism;
pub use vit::{LoadError, Precision};
pub use vjepa2::Vjepa2;
pub use vjepa2_1::Vjepa21;
pub use vjepa2_ac::{Vjepa2AcEncoder, Vjepa2AcPredictor};
pub use weights::{WeightError, Weights};

/// The history length and frame size of the encoder contract above.
pub use plannable_core::protocol::{FRAME_SIZE, HISTORY_FRAMES};

/// A frozen visual encoder.
pub trait Encoder {
    /// The encoder's name as written in manifests (e.g. `dinov2-vitl14`).
    fn name(&self) -> &str;

    /// The token grid `(T, H, W)` and width `D` of one history's output.
    fn output_shape(&self) -> ([usize; 3], usize);

    /// Encodes `uint8 [B, 16, 256, 256, 3]` histories into `float32 [B, T, H, W, D]` tokens.
    fn encode(&self, histories: &tch::Tensor) -> Result<tch::Tensor, EncodeError>;

    /// Computes the encoder's transformer blocks in `precision` from now on;
    /// `false` where the encoder has no such blocks and only fp32 applies
    /// (the weight-free encoders), so that a caller can refuse bf16 for them.
    /// Outputs stay float32 either way. Set it once, after loading: bf16
    /// rounds the stored weights, so a later fp32 computes with the rounded ones.
    fn set_precision(&mut self, precision: Precision) -> bool {
        precision == Precision::Fp32
    }
}

/// Errors of encoding itself (loading errors are [`LoadError`] and [`WeightError`]).
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The input is not a batch of 16-frame 256x256 RGB histories.
    #[error("expected observation histories of shape [B, 16, 256, 256, 3] and dtype uint8, got {shape:?} {kind}")]
    BadInput {
        /// The shape given.
        shape: Vec<i64>,
        /// The dtype given.
        kind: String,
    },
    /// Model-level pixel values of the wrong rank or channel count.
    #[error("expected pixel values of shape {expected}, got {shape:?}")]
    BadPixels {
        /// The layout the model takes, e.g. `[B, 3, H, W]`.
        expected: String,
        /// The shape given.
        shape: Vec<i64>,
    },
    /// libtorch failed.
    #[error("libtorch failed while encoding")]
    Torch(#[from] tch::TchError),
}

impl plannable_core::Classify for EncodeError {
    /// Encoding fails on data the pipeline prepared, or in libtorch: a
    /// runtime failure.
    fn is_input_error(&self) -> bool {
        false
    }
}

/// Checks the input contract of [`Encoder::encode`].
pub fn check_histories(histories: &tch::Tensor) -> Result<(), EncodeError> {
    let shape = histories.size();
    let ok = histories.kind() == tch::Kind::Uint8
        && shape.len() == 5
        && shape[1] == HISTORY_FRAMES as i64
        && shape[2] == FRAME_SIZE as i64
        && shape[3] == FRAME_SIZE as i64
        && shape[4] == 3;
    if ok {
        Ok(())
    } else {
        Err(EncodeError::BadInput {
            shape,
            kind: format!("{:?}", histories.kind()),
        })
    }
}

/// Checks model-level video pixels: `[B, T >= min_frames, channels, H >= patch, W >= patch]`.
pub(crate) fn check_video_pixels(
    pixels: &tch::Tensor,
    channels: i64,
    min_frames: i64,
    patch: i64,
) -> Result<(), EncodeError> {
    let s = pixels.size();
    if s.len() == 5 && s[1] >= min_frames && s[2] == channels && s[3] >= patch && s[4] >= patch {
        Ok(())
    } else {
        Err(EncodeError::BadPixels {
            expected: format!("[B, T >= {min_frames}, {channels}, H >= {patch}, W >= {patch}]"),
            shape: s,
        })
    }
}
