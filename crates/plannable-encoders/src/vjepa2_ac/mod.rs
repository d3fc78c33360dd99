//! The released V-JEPA 2-AC world model (facebookresearch/vjepa2, hub
//! `vjepa2_ac_vit_giant`, file `vjepa2-ac-vitg.pt`): the frozen V-JEPA 2
//! ViT-g/16 encoder ([`Vjepa2AcEncoder`], zoo name `vjepa2-ac`) and the
//! action-conditioned predictor post-trained on DROID ([`Vjepa2AcPredictor`]),
//! with the planning-time pieces around them ([`normalize_reps`],
//! [`l1_energy`], [`compute_new_pose`], [`actions_from_states`] and the
//! autoregressive [`Vjepa2AcPredictor::imagine`]).
//!
//! Ported from the reference repository at commit `c2963a4` (MIT):
//! `src/models/ac_predictor.py` (`VisionTransformerPredictorAC`),
//! `src/models/utils/modules.py` (`ACRoPEAttention`, `ACBlock`,
//! `rotate_queries_or_keys`, `build_action_block_causal_attention_mask`),
//! `src/models/vision_transformer.py` (the encoder), `src/hub/backbones.py`
//! (sizes, `_clean_backbone_key`), `notebooks/utils/world_model_wrapper.py`
//! (`encode`, `step_predictor`), `notebooks/utils/mpc_utils.py`
//! (`compute_new_pose`, the rollout inside `cem`, `l1`) and
//! `app/vjepa_droid/droid.py` (`poses_to_diffs`). The parity test
//! (`tests/vjepa2_ac.rs`) runs a torch-only transcription of that code
//! (`python/plannable_tools/vjepa2_ac_reference.py`) on tiny random weights
//! with the official tensor names, through `convert-weights`.
//!
//! # The folder
//!
//! `plannable convert-weights --encoder vjepa2-ac --input vjepa2-ac-vitg.pt
//! --out DIR` writes `DIR/model.safetensors` (the encoder's tensors under
//! their official names: `patch_embed.proj`, `blocks.N.{norm1, attn.qkv,
//! attn.proj, norm2, mlp.fc1, mlp.fc2}`, `norm`), `DIR/predictor.safetensors`
//! (the predictor's: `predictor_embed`, `action_encoder`, `state_encoder`,
//! `extrinsics_encoder` (checked, unused), `predictor_blocks.N.*`,
//! `predictor_norm`, `predictor_proj`) and `DIR/config.json` (`model_type`
//! `vjepa2_ac`; the encoder's sizes at the top level as for V-JEPA 2.1, the
//! predictor's under `predictor`). Two files, so that the planner loads
//! the 305M-parameter predictor without the 1B-parameter encoder and the
//! encoder without the predictor.
//!
//! # The predictor (exactly as the reference)
//!
//! Input latents `z [B, T*256, 1408]` (T frames of 16 x 16 tokens, layer-normed
//! encoder outputs), actions `[B, T, 7]` and states `[B, T, 7]`:
//! `predictor_embed` (1408 -> 1024); per frame an action token
//! (`action_encoder`) and a state token (`state_encoder`) are put before the
//! 256 patch tokens (258 tokens a frame, in the order action, state,
//! patches); 24 pre-norm blocks (LayerNorm eps 1e-6, exact-erf GELU MLP of
//! 4096) with a block-causal bool mask (a token sees every token of its own
//! and earlier frames); the action and state tokens are dropped;
//! `predictor_norm`, `predictor_proj` (1024 -> 1408). Output frame `t` is the
//! prediction of frame `t + 1`.
//!
//! The attention (`ACRoPEAttention`, 16 heads of 64) rotates queries and
//! keys by 3D RoPE on segments of `2 * ((64 / 3) / 2) = 20` channels: patch
//! tokens turn channels [0, 20) by their frame index, [20, 40) by their row
//! and [40, 60) by their column (positions from an `arange` over the patch
//! tokens only, so the action and state tokens do not shift them; rows and
//! columns scaled by `grid / H = 1`); action and state tokens turn only
//! [0, 20), by their frame index; channels [60, 64) never turn. Here that
//! is one rotation of every token, with row and column 0 (no turn) for the
//! action and state tokens. **The quirk, reproduced:** within a segment the
//! frequencies are tiled, `[w0..w9, w0..w9]` (`repeat`), while the channel
//! pairs turned together are neighbours `(2m, 2m+1)`, so the two channels of
//! a pair turn by different angles; the reference keeps this known bug for
//! checkpoint compatibility ([`crate::rope`], `RopeLayout::Tiled`, shared
//! with the V-JEPA 2 encoders). The attention's scale is `1/sqrt(64)`.
//!
//! # The encoder
//!
//! The V-JEPA 2 ViT-g/16 (1408 wide, 40 blocks, 22 heads, MLP 6144, tiled
//! 3D RoPE, final `norm`), the same network as [`crate::Vjepa21`]'s core
//! without its 2.1 pieces. Each image is encoded on its own, repeated twice
//! on time to fill one tubelet: 256 tokens x 1408 per image. Frames are
//! resized to 256 x 256 as a whole (no crop: the reference's
//! `random_resized_crop` with scale and ratio 1; 256 x 256 frames are not
//! resized), rescaled by 1/255 and normalised with the ImageNet mean and
//! std; the outputs are layer-normed without affine ([`normalize_reps`]).
//!
//! # States, actions, planning
//!
//! States are `[x, y, z, roll, pitch, yaw, gripper]` (DROID's cartesian
//! position with scipy's extrinsic `"xyz"` Euler angles, radians, and the
//! gripper in [0, 1]); actions are `[Δxyz, euler_xyz(R_{t+1} R_tᵀ), Δgripper]`
//! ([`pose`]). Imagination ([`Vjepa2AcPredictor::imagine`]) follows `cem`'s
//! rollout: each step reruns the predictor on the whole trajectory so far
//! (no KV cache), keeps the last frame's 256 tokens, layer-norms them, and
//! moves the state by `compute_new_pose` with that step's action. The energy
//! of a plan is [`l1_energy`] of its last imagined frame to the goal image's
//! latent (lower is better).

mod encoder;
pub mod pose;
mod predictor;

pub use encoder::Vjepa2AcEncoder;
pub use pose::{actions_from_states, compute_new_pose, euler_xyz_to_matrix, matrix_to_euler_xyz};
pub use predictor::{block_causal_mask, Rollout, Vjepa2AcPredictor};

use crate::vit::OfficialVit;
use serde::Deserialize;
use tch::Tensor;

/// The `model_type` of the folders convert-weights writes.
pub(crate) const MODEL_TYPE: &str = "vjepa2_ac";

/// Whether `dir` is a folder `plannable convert-weights --encoder vjepa2-ac`
/// wrote (its `config.json` says `model_type` `vjepa2_ac`).
pub fn is_vjepa2_ac_folder(dir: &std::path::Path) -> bool {
    std::fs::read_to_string(dir.join("config.json"))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .is_some_and(|config| config["model_type"] == MODEL_TYPE)
}

/// The epsilon of `normalize_reps` (`F.layer_norm`'s default).
pub const NORMALIZE_REPS_EPS: f64 = 1e-5;

/// `DIR/config.json`: the encoder's sizes at the top level, the predictor's
/// under `predictor`.
#[derive(Deserialize)]
pub(crate) struct FolderConfig {
    #[serde(default = "released_img_size")]
    pub(crate) img_size: i64,
    #[serde(flatten)]
    pub(crate) vit: OfficialVit,
    pub(crate) predictor: PredictorConfig,
}

fn released_img_size() -> i64 {
    256
}

/// The predictor's sizes (`config.json`'s `predictor`); defaults are the release's.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default)]
pub struct PredictorConfig {
    /// The latent width `E` it reads and writes (the encoder's, 1408).
    pub embed_dim: i64,
    /// Its own token width (1024).
    pub predictor_embed_dim: i64,
    /// Blocks (24).
    pub depth: i64,
    /// Attention heads (16).
    pub num_heads: i64,
    /// The MLP's hidden width (4096).
    pub mlp_hidden_dim: i64,
    /// Whether `qkv` has a bias (true).
    pub qkv_bias: bool,
    /// The layer norms' epsilon (1e-6).
    pub layer_norm_eps: f64,
    /// Action width (7).
    pub action_dim: i64,
    /// State width (7).
    pub state_dim: i64,
    /// Token rows per frame (16).
    pub grid_height: i64,
    /// Token columns per frame (16).
    pub grid_width: i64,
    /// The most frames its attention mask was built for (32).
    pub max_frames: i64,
    /// Extrinsics tokens (false in the release; not implemented).
    pub use_extrinsics: bool,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        PredictorConfig {
            embed_dim: 1408,
            predictor_embed_dim: 1024,
            depth: 24,
            num_heads: 16,
            mlp_hidden_dim: 4096,
            qkv_bias: true,
            layer_norm_eps: 1e-6,
            action_dim: 7,
            state_dim: 7,
            grid_height: 16,
            grid_width: 16,
            max_frames: 32,
            use_extrinsics: false,
        }
    }
}

impl PredictorConfig {
    /// Patch tokens per frame (256).
    pub fn tokens_per_frame(&self) -> i64 {
        self.grid_height * self.grid_width
    }

    /// The parameters of the checkpoint's predictor tensors (the unused
    /// extrinsics encoder included): 305,220,992 for the release.
    pub fn parameter_count(&self) -> usize {
        let (e, w, m) = (
            self.embed_dim,
            self.predictor_embed_dim,
            self.mlp_hidden_dim,
        );
        let linear = |i: i64, o: i64| i * o + o;
        let block = 2 * w + linear(w, 3 * w) + linear(w, w) + 2 * w + linear(w, m) + linear(m, w);
        let inputs =
            linear(e, w) + linear(self.action_dim, w) + linear(self.state_dim, w) + linear(6, w);
        (inputs + self.depth * block + 2 * w + linear(w, e)) as usize
    }
}

/// `normalize_reps`: layer norm over the last dimension without affine
/// parameters, epsilon [`NORMALIZE_REPS_EPS`] (`F.layer_norm(h, (D,))`).
pub fn normalize_reps(x: &Tensor) -> Tensor {
    let d = *x.size().last().expect("a tensor with a last dimension");
    x.layer_norm(
        [d],
        None::<&Tensor>,
        None::<&Tensor>,
        NORMALIZE_REPS_EPS,
        true,
    )
}

/// The planning energy `mpc_utils.l1`: the mean absolute difference over the
/// last two dimensions (tokens x width) of `a [..., N, D]` and `b`
/// (broadcast, e.g. a goal latent `[N, D]`): `[...]`. For imagined
/// trajectories `[B, K, N, D]`, compare the last frame: `l1_energy(&x.select(1, -1), &goal)`.
pub fn l1_energy(a: &Tensor, b: &Tensor) -> Tensor {
    (a - b)
        .abs()
        .mean_dim([-2i64, -1].as_slice(), false, tch::Kind::Float)
}

/// What the predictor refuses.
#[derive(Debug, thiserror::Error)]
pub enum Vjepa2AcError {
    /// An input of the wrong shape.
    #[error("V-JEPA 2-AC: {what} has shape {got:?}, expected {expected}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// The shape given.
        got: Vec<i64>,
        /// The shape expected, in words.
        expected: String,
    },
    /// More frames than the predictor's attention mask covers.
    #[error(
        "V-JEPA 2-AC: {frames} frames exceed the predictor's {max} (its attention mask's size)"
    )]
    TooManyFrames {
        /// Frames asked for.
        frames: i64,
        /// The most the predictor takes.
        max: i64,
    },
    /// libtorch failed.
    #[error("libtorch failed in the V-JEPA 2-AC predictor")]
    Torch(#[from] tch::TchError),
}

impl plannable_core::Classify for Vjepa2AcError {
    /// Shapes come from the caller's data: an input error; libtorch failing is not.
    fn is_input_error(&self) -> bool {
        !matches!(self, Vjepa2AcError::Torch(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_release_has_305m_predictor_parameters() {
        assert_eq!(PredictorConfig::default().parameter_count(), 305_220_992);
    }
}
