//! Shared Vision Transformer building blocks for the pretrained encoders, and
//! reading the Hugging Face folders (`config.json` + `model.safetensors`)
//! they come in.
//!
//! Inference only: the blocks hold frozen plain tensors (no `VarStore`, no
//! gradients, no dropout or drop-path) on the encoder's device, float32.

use crate::weights::{WeightError, Weights};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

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
    /// Where the loaded tensors go.
    device: Device,
}

impl<C: DeserializeOwned> HfFolder<C> {
    /// Reads `dir/config.json`, checks its `model_type` is one of `expected`,
    /// and reads `dir/model.safetensors`, whose tensors go to `device`.
    pub(crate) fn read(dir: &Path, expected: &[&str], device: Device) -> Result<Self, LoadError> {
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
        let weights = Weights::load(&dir.join("model.safetensors"))?;
        Ok(HfFolder {
            config_path,
            config,
            model_type,
            weights,
            device,
        })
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

    /// The tensor `name`, checked to have `shape`, as float32 on the device.
    pub(crate) fn get(&self, name: &str, shape: &[i64]) -> Result<Tensor, WeightError> {
        Ok(self.weights.get(name, shape)?.to_device(self.device))
    }

    /// The fixed-shape layers of one pre-norm transformer block.
    pub(crate) fn block(
        &self,
        names: &BlockNames,
        cfg: &BlockConfig,
    ) -> Result<Block, WeightError> {
        let d = cfg.hidden;
        let ln = |name: &str| self.layer_norm_offset(name, d, cfg.eps, cfg.norm_weight_offset);
        let lin = |name: &str, inp: i64, out: i64| -> Result<Linear, WeightError> {
            Ok(Linear {
                weight: self.get(&format!("{name}.weight"), &[out, inp])?,
                bias: Some(self.get(&format!("{name}.bias"), &[out])?),
            })
        };
        let scale = |name: &Option<String>| -> Result<Option<Tensor>, WeightError> {
            name.as_ref().map(|n| self.get(n, &[d])).transpose()
        };
        Ok(Block {
            norm1: ln(&names.norm1)?,
            attention: SelfAttention {
                qkv: self.qkv(&names.qkv, d)?,
                output: lin(&names.output, d, d)?,
                heads: cfg.heads,
                logit_cap: cfg.logit_cap,
            },
            scale1: scale(&names.scale1)?,
            norm2: ln(&names.norm2)?,
            mlp: Mlp {
                fc1: lin(&names.fc1, d, cfg.mlp_hidden)?,
                fc2: lin(&names.fc2, cfg.mlp_hidden, d)?,
            },
            scale2: scale(&names.scale2)?,
        })
    }

    /// The query, key and value projections of width `d` as one fused
    /// `[3d, d]` linear layer (one matrix product per block), whatever the
    /// layout they are stored in; a missing bias part is zero, as the
    /// references add no bias there.
    fn qkv(&self, names: &QkvNames, d: i64) -> Result<Linear, WeightError> {
        let zeros = || Tensor::zeros([d], (Kind::Float, self.device));
        let (weight, bias) = match names {
            QkvNames::Separate {
                query,
                key,
                value,
                bias,
            } => {
                let parts = [query, key, value];
                let weights = parts
                    .iter()
                    .map(|n| self.get(&format!("{n}.weight"), &[d, d]))
                    .collect::<Result<Vec<_>, _>>()?;
                let bias = bias
                    .then(|| {
                        parts
                            .iter()
                            .map(|n| self.get(&format!("{n}.bias"), &[d]))
                            .collect::<Result<Vec<_>, _>>()
                    })
                    .transpose()?;
                (Tensor::cat(&weights, 0), bias.map(|b| Tensor::cat(&b, 0)))
            }
            QkvNames::Fused { qkv, bias } => {
                let weight = self.get(&format!("{qkv}.weight"), &[3 * d, d])?;
                let bias = match bias {
                    FusedBias::None => None,
                    FusedBias::Whole => Some(self.get(&format!("{qkv}.bias"), &[3 * d])?),
                    FusedBias::QueryValue { query, value } => Some(Tensor::cat(
                        &[self.get(query, &[d])?, zeros(), self.get(value, &[d])?],
                        0,
                    )),
                };
                (weight, bias)
            }
        };
        Ok(Linear { weight, bias })
    }

    /// A layer norm of width `dim` named `name` (`name.weight`, `name.bias`).
    pub(crate) fn layer_norm(
        &self,
        name: &str,
        dim: i64,
        eps: f64,
    ) -> Result<LayerNorm, WeightError> {
        self.layer_norm_offset(name, dim, eps, 0.0)
    }

    /// A layer norm whose scale is the stored weight plus `offset` (1 for
    /// VideoPrism, whose Flax layer norms store `scale - 1`).
    pub(crate) fn layer_norm_offset(
        &self,
        name: &str,
        dim: i64,
        eps: f64,
        offset: f64,
    ) -> Result<LayerNorm, WeightError> {
        let weight = self.get(&format!("{name}.weight"), &[dim])?;
        Ok(LayerNorm {
            weight: if offset == 0.0 {
                weight
            } else {
                weight + offset
            },
            bias: self.get(&format!("{name}.bias"), &[dim])?,
            eps,
        })
    }

    /// A patch embedding: a Conv3d of `channels -> dim` with kernel and
    /// stride `[tubelet, patch, patch]`, named `name` (`name.weight`, `name.bias`).
    pub(crate) fn patch_embed(
        &self,
        name: &str,
        channels: i64,
        dim: i64,
        tubelet: i64,
        patch: i64,
    ) -> Result<PatchEmbed, WeightError> {
        Ok(PatchEmbed {
            weight: self.get(
                &format!("{name}.weight"),
                &[dim, channels, tubelet, patch, patch],
            )?,
            bias: self.get(&format!("{name}.bias"), &[dim])?,
            tubelet,
            patch,
        })
    }
}

/// How a block stores its query, key and value projections.
pub(crate) enum QkvNames {
    /// Three linear layers of these names (Hugging Face layouts), each with
    /// a bias when `bias` is set.
    Separate {
        query: String,
        key: String,
        value: String,
        bias: bool,
    },
    /// One `[3D, D]` linear layer `qkv.weight` (query, key, value rows in
    /// that order), as the original ViT code bases store it.
    Fused {
        /// The layer's name, without `.weight`.
        qkv: String,
        /// Its bias.
        bias: FusedBias,
    },
}

/// The bias of a fused query/key/value projection.
pub(crate) enum FusedBias {
    /// No bias.
    None,
    /// `qkv.bias`, `[3D]`.
    Whole,
    /// Separate query and value biases (full tensor names) and none for the
    /// key, as VideoMAEv2 (`attn.q_bias`, `attn.v_bias`).
    QueryValue { query: String, value: String },
}

/// The tensor names (without `.weight`/`.bias`) of one transformer block.
pub(crate) struct BlockNames {
    pub(crate) norm1: String,
    pub(crate) qkv: QkvNames,
    pub(crate) output: String,
    /// The layer scale after attention, if the model has one (the full tensor name).
    pub(crate) scale1: Option<String>,
    pub(crate) norm2: String,
    pub(crate) fc1: String,
    pub(crate) fc2: String,
    /// The layer scale after the MLP, if the model has one (the full tensor name).
    pub(crate) scale2: Option<String>,
}

/// The settings of one transformer block (made by [`HfFolder::block_config`]).
pub(crate) struct BlockConfig {
    hidden: i64,
    heads: i64,
    /// The MLP's hidden width (`int(hidden * mlp_ratio)` in the references).
    mlp_hidden: i64,
    eps: f64,
    /// `c`: attention logits become `c * tanh(logits / c)` (VideoPrism's soft cap).
    pub(crate) logit_cap: Option<f64>,
    /// Added to every stored layer-norm weight (see [`HfFolder::layer_norm_offset`]).
    pub(crate) norm_weight_offset: f64,
}

/// `y = x W^T + b`.
struct Linear {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Linear {
    fn forward(&self, x: &Tensor) -> Tensor {
        x.linear(&self.weight, self.bias.as_ref())
    }
}

/// Layer normalisation over the last dimension, with affine weight and bias.
pub(crate) struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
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

/// A Conv3d patch (tubelet) embedding of videos.
pub(crate) struct PatchEmbed {
    weight: Tensor,
    bias: Tensor,
    tubelet: i64,
    patch: i64,
}

impl PatchEmbed {
    /// `[B, C, T, H, W]` videos to `[B, N, D]` tokens in (tubelet, row,
    /// column) order; a remainder of frames or pixels is dropped, as the
    /// strided convolution drops it.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        let stride = [self.tubelet, self.patch, self.patch];
        x.conv3d(&self.weight, Some(&self.bias), stride, 0, 1, 1)
            .flatten(2, -1)
            .transpose(1, 2)
    }

    /// The tokens' grid `[T, H, W]` for a `[.., T, H, W]` input of these sizes.
    pub(crate) fn grid(&self, frames: i64, height: i64, width: i64) -> [i64; 3] {
        [
            frames / self.tubelet,
            height / self.patch,
            width / self.patch,
        ]
    }
}

/// Two linear layers with exact (erf) GELU between them.
struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.fc2.forward(&self.fc1.forward(x).gelu("none"))
    }
}

/// Multi-head self-attention without masking, scaled by `1/sqrt(head_dim)`,
/// with an optional tanh soft cap on the logits.
struct SelfAttention {
    /// Query, key and value projections fused: `[3D, D]`.
    qkv: Linear,
    output: Linear,
    heads: i64,
    logit_cap: Option<f64>,
}

impl SelfAttention {
    /// `x`: `[B, N, D]`. `rotate`, if given, is applied to the queries and
    /// keys laid out as `[B, heads, N, head_dim]` (rotary position embeddings).
    fn forward(&self, x: &Tensor, rotate: Option<&dyn Fn(&Tensor) -> Tensor>) -> Tensor {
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
            q = rotate(&q);
            k = rotate(&k);
        }
        let out = match self.logit_cap {
            None => Tensor::scaled_dot_product_attention(
                &q,
                &k,
                &v,
                None::<Tensor>,
                0.0,
                false,
                None,
                false,
            ),
            Some(cap) => {
                let logits = q.matmul(&k.transpose(-2, -1)) * (head_dim as f64).powf(-0.5);
                let logits = (logits / cap).tanh() * cap;
                logits.softmax(-1, Kind::Float).matmul(&v)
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
    /// Applies the block to `x: [B, N, D]`; `rotate` as in the attention.
    pub(crate) fn forward(&self, x: &Tensor, rotate: Option<&dyn Fn(&Tensor) -> Tensor>) -> Tensor {
        let scaled = |h: Tensor, s: &Option<Tensor>| match s {
            Some(s) => h * s,
            None => h,
        };
        let h = self.attention.forward(&self.norm1.forward(x), rotate);
        let x = scaled(h, &self.scale1) + x;
        let h = self.mlp.forward(&self.norm2.forward(&x));
        scaled(h, &self.scale2) + x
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

/// The conventional name of a ViT's size and patch (`vitl14`, `vitb16`; sizes
/// `s`, `b`, `l`, `h`, `g`), or `vit-w{width}-d{depth}-p{patch}` for any
/// other shape; used in encoder names.
pub(crate) fn vit_tag(hidden: i64, layers: i64, patch: i64) -> String {
    let size = match (hidden, layers) {
        (384, 12) => "s",
        (768, 12) => "b",
        (1024, 24) => "l",
        (1280, 32) => "h",
        (1536, 40) => "g",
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
