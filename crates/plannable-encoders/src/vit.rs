//! Shared Vision Transformer building blocks for the pretrained encoders, and
//! reading the Hugging Face folders (`config.json` + `model.safetensors`)
//! they come in.
//!
//! Inference only: the blocks hold frozen plain tensors (no `VarStore`, no
//! gradients, no dropout or drop-path) on the encoder's device, float32;
//! [`Block::set_precision`] turns a block's matmuls and attention to bf16
//! ([`Precision::Bf16`]) while its layer norms, softmax (inside the attention
//! kernel, accumulated in f32), residual stream and outputs stay f32.
//! Each layer's `load` reads its tensors from a [`WeightsView`] under its
//! own name (`weight`, `bias`, `fc1`, ...); the encoder files name those
//! views where they build the layers, so each file shows the tensor names
//! of its checkpoints.

use crate::weights::{WeightError, Weights, WeightsView};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

/// The arithmetic of an encoder's transformer blocks (`plannable encode
/// --precision`): in [`Precision::Bf16`] the linear layers (qkv, attention
/// output, MLP) and attention run in bfloat16 with bf16 weights; layer
/// norms, the attention softmax (f32 accumulation in the kernel;
/// VideoPrism's soft-capped logits in f32), the residual stream, patch
/// embedding and outputs stay float32.
pub use plannable_core::precision::Precision;

/// The tensor kind of the blocks' matmuls in `precision`.
fn matmul_kind(precision: Precision) -> Kind {
    match precision {
        Precision::Fp32 => Kind::Float,
        Precision::Bf16 => Kind::BFloat16,
    }
}

/// What can be wrong with an encoder's Hugging Face folder.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// `config.json` is missing or not valid for this encoder.
    #[error("{path} is not a readable Hugging Face config.json ({reason})")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// `config.json` describes another kind of model.
    #[error("{path} says model_type `{found}`, expected {expected}; is it the folder of another encoder?")]
    WrongModel {
        /// The file.
        path: PathBuf,
        /// The model type in the file.
        found: String,
        /// The model types this loader takes.
        expected: String,
    },
    /// `config.json` asks for a variant this crate does not implement.
    #[error("{path}: {what} is not supported")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The setting and its value.
        what: String,
    },
    /// The weights do not match the config.
    #[error(transparent)]
    Weights(#[from] WeightError),
}

/// The two files of a Hugging Face model folder, with its config parsed.
pub(crate) struct HfFolder<C> {
    /// The folder's `config.json`.
    pub(crate) config_path: PathBuf,
    /// The parsed config.
    pub(crate) config: C,
    /// The model type the config names.
    pub(crate) model_type: String,
    /// The folder's `model.safetensors`.
    weights: Weights,
}

impl<C: DeserializeOwned> HfFolder<C> {
    /// Reads `dir/config.json`, checks its `model_type` is one of `expected`,
    /// and reads `dir/model.safetensors`, whose tensors go to `device`.
    pub(crate) fn read(dir: &Path, expected: &[&str], device: Device) -> Result<Self, LoadError> {
        Self::read_with(dir, expected, device, "model.safetensors")
    }

    /// [`HfFolder::read`] with the tensors from `dir/{weights_file}`
    /// instead of `model.safetensors` (a folder holding two models).
    pub(crate) fn read_with(
        dir: &Path,
        expected: &[&str],
        device: Device,
        weights_file: &str,
    ) -> Result<Self, LoadError> {
        let config_path = dir.join("config.json");
        let bad = |reason: String| LoadError::Config {
            path: config_path.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&config_path).map_err(|e| bad(e.to_string()))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let model_type = match value.get("model_type") {
            Some(serde_json::Value::String(s)) => s.clone(),
            _ => String::from("<none>"),
        };
        if !expected.contains(&model_type.as_str()) {
            return Err(LoadError::WrongModel {
                path: config_path,
                found: model_type,
                expected: expected.join(" or "),
            });
        }
        let config = serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        let weights = Weights::load(&dir.join(weights_file), device)?;
        Ok(HfFolder {
            config_path,
            config,
            model_type,
            weights,
        })
    }

    /// The view of every tensor of `model.safetensors`, under its full name.
    pub(crate) fn weights(&self) -> WeightsView<'_> {
        self.weights.view()
    }

    /// Fails unless the weights file holds exactly `expected` tensors (so
    /// that none beyond those the config describes, e.g. extra blocks, go
    /// unread); `what` describes the expected set.
    pub(crate) fn require_tensor_count(
        &self,
        expected: usize,
        what: &str,
    ) -> Result<(), LoadError> {
        let found = self.weights.len();
        if found == expected {
            Ok(())
        } else {
            Err(self.unsupported(format!(
                "{} holds {found} tensors where the config describes {expected} ({what})",
                self.weights.path().display()
            )))
        }
    }

    /// An error for a setting of the config this crate does not implement.
    pub(crate) fn unsupported(&self, what: String) -> LoadError {
        LoadError::Unsupported {
            path: self.config_path.clone(),
            what,
        }
    }

    /// Fails unless the config's `hidden_act` is exact (erf) GELU, the only
    /// one implemented (`gelu`, or `gelu_python`: the same formula in Python).
    pub(crate) fn require_gelu(&self, hidden_act: &str) -> Result<(), LoadError> {
        if matches!(hidden_act, "gelu" | "gelu_python") {
            Ok(())
        } else {
            Err(self.unsupported(format!("hidden_act `{hidden_act}` (only `gelu` is)")))
        }
    }

    /// The settings of the model's blocks, `hidden` checked to split evenly
    /// into `heads`; no attention logit cap and plain layer norms.
    pub(crate) fn block_config(
        &self,
        hidden: i64,
        heads: i64,
        mlp_hidden: i64,
        eps: f64,
    ) -> Result<BlockConfig, LoadError> {
        if heads <= 0 || hidden % heads != 0 {
            return Err(self.unsupported(format!(
                "hidden_size {hidden} with num_attention_heads {heads} (not a whole head width)"
            )));
        }
        Ok(BlockConfig {
            hidden,
            heads,
            mlp_hidden,
            eps,
            logit_cap: None,
            norm_weight_offset: 0.0,
        })
    }
}

/// The transformer sizes of the `config.json` that convert-weights writes
/// for the official (non-Hugging Face) code bases, VideoMAEv2 and V-JEPA
/// 2.1, flattened into each model's config; defaults are the released
/// ViT-L/16's.
#[derive(Deserialize)]
#[serde(default)]
pub(crate) struct OfficialVit {
    pub(crate) patch_size: i64,
    pub(crate) tubelet_size: i64,
    pub(crate) in_chans: i64,
    pub(crate) embed_dim: i64,
    pub(crate) depth: i64,
    pub(crate) num_heads: i64,
    pub(crate) mlp_hidden_dim: i64,
    pub(crate) qkv_bias: bool,
    pub(crate) layer_norm_eps: f64,
}

impl Default for OfficialVit {
    fn default() -> Self {
        OfficialVit {
            patch_size: 16,
            tubelet_size: 2,
            in_chans: 3,
            embed_dim: 1024,
            depth: 24,
            num_heads: 16,
            mlp_hidden_dim: 4096,
            qkv_bias: true,
            layer_norm_eps: 1e-6,
        }
    }
}

impl OfficialVit {
    /// The settings of the blocks (see [`HfFolder::block_config`]).
    pub(crate) fn block_config<C: DeserializeOwned>(
        &self,
        folder: &HfFolder<C>,
    ) -> Result<BlockConfig, LoadError> {
        folder.block_config(
            self.embed_dim,
            self.num_heads,
            self.mlp_hidden_dim,
            self.layer_norm_eps,
        )
    }
}

/// The settings of one transformer block (made by [`HfFolder::block_config`]).
pub(crate) struct BlockConfig {
    /// The token width `D`.
    pub(crate) hidden: i64,
    heads: i64,
    /// The MLP's hidden width (`int(hidden * mlp_ratio)` in the references).
    mlp_hidden: i64,
    eps: f64,
    /// `c`: attention logits become `c * tanh(logits / c)` (VideoPrism's soft cap).
    pub(crate) logit_cap: Option<f64>,
    /// Added to every stored layer-norm weight: 1 for VideoPrism, whose
    /// Flax layer norms store `scale - 1`.
    pub(crate) norm_weight_offset: f64,
}

/// `y = x W^T + b`.
pub(crate) struct Linear {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Linear {
    /// The layer of `weight` `[out, inp]` and, if any, `bias` `[out]`.
    pub(crate) fn new(weight: Tensor, bias: Option<Tensor>) -> Linear {
        Linear { weight, bias }
    }

    /// `vb`'s `weight` `[out, inp]` and, if `bias`, its `bias` `[out]`.
    pub(crate) fn load(
        vb: &WeightsView,
        inp: i64,
        out: i64,
        bias: bool,
    ) -> Result<Linear, WeightError> {
        Ok(Linear {
            weight: vb.get("weight", &[out, inp])?,
            bias: bias.then(|| vb.get("bias", &[out])).transpose()?,
        })
    }

    /// Query, key and value projections of width `d` stored as three
    /// `[d, d]` layers `vb.pp(names[i])` (with biases if `bias`), fused into
    /// one `[3d, d]` layer: one matrix product per block.
    pub(crate) fn load_qkv(
        vb: &WeightsView,
        names: [&str; 3],
        d: i64,
        bias: bool,
    ) -> Result<Linear, WeightError> {
        let parts = names
            .iter()
            .map(|name| Linear::load(&vb.pp(name), d, d, bias))
            .collect::<Result<Vec<_>, _>>()?;
        let weights: Vec<&Tensor> = parts.iter().map(|p| &p.weight).collect();
        let biases: Option<Vec<&Tensor>> = parts.iter().map(|p| p.bias.as_ref()).collect();
        Ok(Linear {
            weight: Tensor::cat(&weights, 0),
            bias: biases.map(|b| Tensor::cat(&b, 0)),
        })
    }

    /// Stores the weights in `precision`'s kind: [`Linear::forward`] then
    /// computes in it.
    pub(crate) fn set_precision(&mut self, precision: Precision) {
        let kind = matmul_kind(precision);
        self.weight = self.weight.to_kind(kind);
        self.bias = self.bias.as_ref().map(|b| b.to_kind(kind));
    }

    /// `x W^T + b` over the last dimension of `x`, in the weights' kind
    /// (`x` is cast to it where it differs; so is the result).
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        let kind = self.weight.kind();
        if x.kind() == kind {
            x.linear(&self.weight, self.bias.as_ref())
        } else {
            x.to_kind(kind).linear(&self.weight, self.bias.as_ref())
        }
    }
}

/// Layer normalisation over the last dimension, with affine weight and bias.
pub(crate) struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// `vb`'s `weight` and `bias` of the blocks' width, with the blocks'
    /// epsilon and weight offset.
    pub(crate) fn load(vb: &WeightsView, cfg: &BlockConfig) -> Result<LayerNorm, WeightError> {
        let weight = vb.get("weight", &[cfg.hidden])?;
        Ok(LayerNorm {
            weight: if cfg.norm_weight_offset == 0.0 {
                weight
            } else {
                weight + cfg.norm_weight_offset
            },
            bias: vb.get("bias", &[cfg.hidden])?,
            eps: cfg.eps,
        })
    }

    /// Normalises `x` over its last dimension.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        x.layer_norm(
            self.weight.size(),
            Some(&self.weight),
            Some(&self.bias),
            self.eps,
            true,
        )
    }
}

/// A patch embedding: a convolution whose stride is its kernel, over the
/// last `N` dimensions; `PatchEmbed<2>` takes images `[B, C, H, W]`
/// (`kernel = [patch_h, patch_w]`), `PatchEmbed<3>` videos `[B, C, T, H, W]`
/// (`kernel = [tubelet, patch, patch]`).
pub(crate) struct PatchEmbed<const N: usize> {
    weight: Tensor,
    bias: Tensor,
    kernel: [i64; N],
}

impl<const N: usize> PatchEmbed<N> {
    /// `vb`'s `weight` `[dim, channels, kernel...]` and `bias` `[dim]`.
    pub(crate) fn load(
        vb: &WeightsView,
        channels: i64,
        dim: i64,
        kernel: [i64; N],
    ) -> Result<PatchEmbed<N>, WeightError> {
        let shape: Vec<i64> = [dim, channels].into_iter().chain(kernel).collect();
        Ok(PatchEmbed {
            weight: vb.get("weight", &shape)?,
            bias: vb.get("bias", &[dim])?,
            kernel,
        })
    }

    /// The input's patches as `[B, L, D]` tokens, in row-major order of the
    /// patch grid (tubelet, row, column for videos); a remainder of frames
    /// or pixels is dropped, as the strided convolution drops it.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        x.convolution(
            &self.weight,
            Some(&self.bias),
            self.kernel,
            [0; N],
            [1; N],
            false,
            [0; N],
            1,
        )
        .flatten(2, -1)
        .transpose(1, 2)
    }

    /// The tokens' grid for an input of these sizes of its last `N` dimensions.
    pub(crate) fn grid(&self, sizes: [i64; N]) -> [i64; N] {
        std::array::from_fn(|i| sizes[i] / self.kernel[i])
    }
}

/// Two linear layers with exact (erf) GELU between them.
struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// `vb`'s `fc1` (blocks' width to the MLP width) and `fc2` (back).
    fn load(vb: &WeightsView, cfg: &BlockConfig) -> Result<Mlp, WeightError> {
        Ok(Mlp {
            fc1: Linear::load(&vb.pp("fc1"), cfg.hidden, cfg.mlp_hidden, true)?,
            fc2: Linear::load(&vb.pp("fc2"), cfg.mlp_hidden, cfg.hidden, true)?,
        })
    }

    /// In the layers' kind.
    fn forward(&self, x: &Tensor) -> Tensor {
        self.fc2.forward(&self.fc1.forward(x).gelu("none"))
    }
}

/// Multi-head self-attention, scaled by `1/sqrt(head_dim)`, with an
/// optional tanh soft cap on the logits and an optional attention mask.
pub(crate) struct SelfAttention {
    /// Query, key and value projections fused: `[3D, D]`.
    qkv: Linear,
    output: Linear,
    heads: i64,
    logit_cap: Option<f64>,
}

impl SelfAttention {
    /// The attention of the fused projection `qkv` (`[3D, D]`, query, key
    /// and value rows in that order) and the output projection `output`
    /// (`[D, D]` with a bias), with the blocks' heads and logit cap.
    pub(crate) fn load(
        qkv: Linear,
        output: &WeightsView,
        cfg: &BlockConfig,
    ) -> Result<SelfAttention, WeightError> {
        Ok(SelfAttention {
            qkv,
            output: Linear::load(output, cfg.hidden, cfg.hidden, true)?,
            heads: cfg.heads,
            logit_cap: cfg.logit_cap,
        })
    }

    /// `x`: `[B, N, D]`; the result is in the projections' kind. `rotate`, if given, is applied to the queries and
    /// keys laid out as `[B, heads, N, head_dim]` (rotary position
    /// embeddings); `mask`, if given, is a bool `[N, N]` (true: query `i`
    /// may attend to key `j`), as `scaled_dot_product_attention` takes it.
    fn forward(
        &self,
        x: &Tensor,
        rotate: Option<&dyn Fn(&Tensor) -> Tensor>,
        mask: Option<&Tensor>,
    ) -> Tensor {
        let size = x.size();
        let (b, n, d) = (size[0], size[1], size[2]);
        let head_dim = d / self.heads;
        let qkv = self
            .qkv
            .forward(x)
            .view([b, n, 3, self.heads, head_dim])
            .permute([2, 0, 3, 1, 4]);
        let (mut q, mut k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        if let Some(rotate) = rotate {
            // The rotation's f32 tables promote bf16 queries and keys: back to v's kind.
            q = rotate(&q).to_kind(v.kind());
            k = rotate(&k).to_kind(v.kind());
        }
        let out = match self.logit_cap {
            None => Tensor::scaled_dot_product_attention(&q, &k, &v, mask, 0.0, false, None, false),
            Some(cap) => {
                let logits = q.matmul(&k.transpose(-2, -1)).to_kind(Kind::Float)
                    * (head_dim as f64).powf(-0.5);
                let mut logits = (logits / cap).tanh() * cap;
                if let Some(mask) = mask {
                    logits = logits.masked_fill(&mask.logical_not(), f64::NEG_INFINITY);
                }
                logits.softmax(-1, Kind::Float).to_kind(v.kind()).matmul(&v)
            }
        };
        self.output.forward(&out.transpose(1, 2).reshape([b, n, d]))
    }
}

/// A pre-norm transformer block: `x + s1 * attn(norm1(x))`, then
/// `x + s2 * mlp(norm2(x))`, with optional per-channel layer scales `s1`, `s2`.
pub(crate) struct Block {
    norm1: LayerNorm,
    attention: SelfAttention,
    scale1: Option<Tensor>,
    norm2: LayerNorm,
    mlp: Mlp,
    scale2: Option<Tensor>,
}

impl Block {
    /// The block of `attention` between the layer norms `vb.pp(norm1)` and
    /// `vb.pp(norm2)`, with the MLP `vb.pp("mlp")`; no layer scales.
    pub(crate) fn load(
        vb: &WeightsView,
        [norm1, norm2]: [&str; 2],
        attention: SelfAttention,
        cfg: &BlockConfig,
    ) -> Result<Block, WeightError> {
        Ok(Block {
            norm1: LayerNorm::load(&vb.pp(norm1), cfg)?,
            attention,
            scale1: None,
            norm2: LayerNorm::load(&vb.pp(norm2), cfg)?,
            mlp: Mlp::load(&vb.pp("mlp"), cfg)?,
            scale2: None,
        })
    }

    /// The block with the per-channel layer scales `s1` (after the
    /// attention) and `s2` (after the MLP).
    pub(crate) fn with_layer_scales(self, s1: Tensor, s2: Tensor) -> Block {
        Block {
            scale1: Some(s1),
            scale2: Some(s2),
            ..self
        }
    }

    /// Computes the block's matmuls and attention in `precision` (see
    /// [`Precision`]); its layer norms, scales and residual stream stay f32.
    pub(crate) fn set_precision(&mut self, precision: Precision) {
        self.attention.qkv.set_precision(precision);
        self.attention.output.set_precision(precision);
        self.mlp.fc1.set_precision(precision);
        self.mlp.fc2.set_precision(precision);
    }

    /// Applies the block to `x: [B, N, D]`; `rotate` as in the attention.
    pub(crate) fn forward(&self, x: &Tensor, rotate: Option<&dyn Fn(&Tensor) -> Tensor>) -> Tensor {
        self.forward_masked(x, rotate, None)
    }

    /// [`Block::forward`] with the attention restricted by `mask` (bool
    /// `[N, N]`, true where query `i` may attend to key `j`).
    pub(crate) fn forward_masked(
        &self,
        x: &Tensor,
        rotate: Option<&dyn Fn(&Tensor) -> Tensor>,
        mask: Option<&Tensor>,
    ) -> Tensor {
        // Back to the residual stream's kind (a no-op in fp32).
        let scaled = |h: Tensor, s: &Option<Tensor>| {
            let h = h.to_kind(x.kind());
            match s {
                Some(s) => h * s,
                None => h,
            }
        };
        let h = self.attention.forward(&self.norm1.forward(x), rotate, mask);
        let x = scaled(h, &self.scale1) + x;
        let h = self.mlp.forward(&self.norm2.forward(&x));
        scaled(h, &self.scale2) + x
    }
}

/// [`Block::set_precision`] on every block of `blocks`.
pub(crate) fn set_blocks_precision(blocks: &mut [Block], precision: Precision) {
    for block in blocks {
        block.set_precision(precision);
    }
}

/// Applies `blocks` in turn to `x: [B, N, D]`; `rotate` as in the attention.
pub(crate) fn run_blocks(
    blocks: &[Block],
    x: Tensor,
    rotate: Option<&dyn Fn(&Tensor) -> Tensor>,
) -> Tensor {
    blocks.iter().fold(x, |x, block| block.forward(&x, rotate))
}

/// Tokens `[B, T*H*W, D]` as the `[B, T, H, W, D]` grid of an
/// [`Encoder::output_shape`](crate::Encoder::output_shape).
pub(crate) fn token_grid(tokens: &Tensor, (grid, d): ([usize; 3], usize)) -> Tensor {
    let [t, h, w] = grid.map(|g| g as i64);
    tokens.reshape([tokens.size()[0], t, h, w, d as i64])
}

/// The conventional name of a ViT's size and patch (`vitl14`, `vitb16`; sizes
/// `s`, `b`, `l`, `h`, `g` (V-JEPA's 1408-wide and DINOv2's 1536-wide giants)), or `vit-w{width}-d{depth}-p{patch}` for any
/// other shape; used in encoder names.
pub(crate) fn vit_tag(hidden: i64, layers: i64, patch: i64) -> String {
    let size = match (hidden, layers) {
        (384, 12) => "s",
        (768, 12) => "b",
        (1024, 24) => "l",
        (1280, 32) => "h",
        (1408, 40) | (1536, 40) => "g",
        _ => return format!("vit-w{hidden}-d{layers}-p{patch}"),
    };
    format!("vit{size}{patch}")
}

#[cfg(test)]
mod tests {
    use super::vit_tag;

    #[test]
    fn real_sizes_get_their_conventional_names() {
        assert_eq!(vit_tag(1024, 24, 14), "vitl14");
        assert_eq!(vit_tag(1024, 24, 16), "vitl16");
        assert_eq!(vit_tag(768, 12, 14), "vitb14");
        assert_eq!(vit_tag(32, 2, 14), "vit-w32-d2-p14");
    }
}
