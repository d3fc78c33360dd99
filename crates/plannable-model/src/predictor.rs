//! The action-conditioned predictor (PROTOCOL section 1) and its KV-cached
//! rollout.
//!
//! # Sequence layout
//!
//! A trajectory of `T` time steps is one sequence of `T * (N + 1)` tokens,
//! step-major: step `s` contributes its `N = tokens_per_state` visual tokens
//! (the latent state `z_s`, each projected from `latent_dim` to `width`, plus a
//! fixed sinusoidal encoding of its spatial index `0..N`, the flattened token
//! grid) followed by one action token (the block `a_s` projected from
//! `action_dim` to `width`; no spatial encoding, its own projection tells it
//! apart). So the token group of step `s` is `(z_s, a_s)`, where `a_s` is the
//! block executed *from* state `s`.
//!
//! # Which action conditions which prediction
//!
//! The visual-token outputs of step `s` are read out as the residual update
//! `z_{s+1} = z_s + head(h_s)`. Within a step all tokens see each other, so the
//! prediction of `z_{s+1}` sees `a_s`: with history states `z_{t-3..t}` and
//! blocks `a_{t-3..t}`, the prediction of `z_{t+1}` uses `a_t`, the block taken
//! from `z_t`. In [`Predictor::rollout`], `history_actions` holds the
//! `H - 1` blocks between the history states and the candidate's first block
//! is `a_t`.
//!
//! # Attention mask and time encoding
//!
//! Attention is block-causal over time within a sliding window of `history`
//! steps: every token of step `s` attends to every token of steps
//! `s - history + 1 ..= s`. For a window of at most `history` steps
//! ([`Predictor::forward_window`]) that is plain block-causal attention.
//!
//! Time is encoded by rotary embeddings (fixed sinusoidal frequencies applied
//! to queries and keys), so attention depends only on the time *difference*
//! between two steps, which the window bounds by `history - 1`. Together these
//! make the cached rollout exact: a key/value computed for step `s` never
//! changes when the rollout moves on (its position does not shift, and the
//! steps it attended to are the same), so each imagined step costs one step.
//! The alternatives were worse: additive time encodings relative to the
//! window start change every cached key when the window slides, and
//! re-running the last `history` states from scratch at every step (the
//! window's oldest tokens losing the context they were computed with) cannot
//! be cached beyond the input projections, costing `history` times more per
//! imagined step. Additive absolute time encodings would cache, but rollouts
//! of 30 steps would then see time positions that training (5 recursive
//! steps) never did; rotary positions leave the model invariant to where a
//! trajectory starts. The price: beyond the first `history` steps a token's
//! deeper layers carry context from further back (depth x window), as in any
//! sliding-window transformer; [`Predictor::forward_sequence`] and
//! [`Predictor::rollout_naive`] compute exactly this semantics without a cache.

use std::collections::HashMap;
use std::sync::Mutex;

use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::config::{ConfigError, PredictorConfig};
use crate::init::{draw_linear, zeroed_linear, LinearInit};
use crate::score::{Distance, RunningScore};
pub use crate::tape::WeightTape;

/// The arithmetic of the predictor's inference ([`Predictor::set_precision`]).
///
/// In [`Precision::Bf16`] the matrix products (input projections, QKV,
/// output and MLP projections, readout head) and attention run in bf16 on
/// bf16 copies of the weights; the residual stream, the layer norms, the
/// rotary rotation and the predicted latents stay f32 (attention's softmax
/// accumulates in f32 inside libtorch's kernel), and so does everything
/// downstream of a rollout ([`crate::score`]). Training always runs in fp32.
pub use plannable_core::precision::Precision;

/// A bf16 copy of a linear layer's weights (inference only).
#[derive(Debug)]
struct HalfLinear {
    ws: Tensor,
    bs: Option<Tensor>,
}

impl HalfLinear {
    fn of(l: &nn::Linear) -> HalfLinear {
        tch::no_grad(|| HalfLinear {
            ws: l.ws.detach().to_kind(Kind::BFloat16),
            bs: l.bs.as_ref().map(|b| b.detach().to_kind(Kind::BFloat16)),
        })
    }

    /// `x W^T + b` in bf16 (`x` cast first); the result is bf16.
    fn apply(&self, x: &Tensor) -> Tensor {
        x.to_kind(Kind::BFloat16).linear(&self.ws, self.bs.as_ref())
    }
}

/// How a forward pass runs the linear layers of a part of the predictor,
/// `H` being that part's bf16 copies ([`HalfWeights`], a block's
/// [`HalfBlock`], one [`HalfLinear`]).
#[derive(Debug)]
enum Mode<'a, H> {
    /// Their f32 weights.
    Fp32,
    /// Their bf16 copies (inference under [`Precision::Bf16`]).
    Bf16(&'a H),
    /// Their f32 weights, each use recorded on the tape for
    /// [`WeightTape::backward`] (training).
    Taped(&'a WeightTape<'a>),
}

impl<H> Clone for Mode<'_, H> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<H> Copy for Mode<'_, H> {}

impl<'a, H> Mode<'a, H> {
    /// The same mode for a part of this part (`pick` chooses its bf16
    /// copies).
    fn part<G>(self, pick: impl FnOnce(&'a H) -> &'a G) -> Mode<'a, G> {
        match self {
            Mode::Fp32 => Mode::Fp32,
            Mode::Bf16(h) => Mode::Bf16(pick(h)),
            Mode::Taped(tape) => Mode::Taped(tape),
        }
    }

    fn is_bf16(self) -> bool {
        matches!(self, Mode::Bf16(_))
    }
}

/// A linear layer in the pass's mode: its own f32 weights, their bf16 copy,
/// or its f32 weights with the use taped.
fn linear(x: &Tensor, l: &nn::Linear, mode: Mode<'_, HalfLinear>) -> Tensor {
    match mode {
        Mode::Fp32 => x.apply(l),
        Mode::Bf16(h) => h.apply(x),
        Mode::Taped(tape) => tape.linear(x, l),
    }
}

/// The bf16 copies of one block's matrices.
#[derive(Debug)]
struct HalfBlock {
    qkv: HalfLinear,
    proj: HalfLinear,
    fc1: HalfLinear,
    fc2: HalfLinear,
}

/// The bf16 copies of every matrix of a predictor, taken by
/// [`Predictor::set_precision`].
#[derive(Debug)]
struct HalfWeights {
    visual_in: HalfLinear,
    action_in: HalfLinear,
    blocks: Vec<HalfBlock>,
    head: HalfLinear,
}

/// `W_in W_head` `[W, W]` and `W_in b_head` `[W]` (in the predictor's
/// matmul precision), and the weights they were computed from: each
/// matrix's data address and version counter (libtorch bumps it on every
/// in-place change: an optimiser step, a load), and the precision.
#[derive(Debug)]
struct FoldedReadout {
    key: (Vec<(usize, i64)>, Precision),
    matrix: Tensor,
    bias: Option<Tensor>,
}

impl FoldedReadout {
    fn key(
        visual_in: &nn::Linear,
        head: &nn::Linear,
        precision: Precision,
    ) -> (Vec<(usize, i64)>, Precision) {
        let tensors = linear_tensors(visual_in)
            .into_iter()
            .chain(linear_tensors(head));
        let key = tensors
            .map(|t| (t.data_ptr() as usize, t.internal_version()))
            .collect();
        (key, precision)
    }

    fn new(
        visual_in: &nn::Linear,
        head: &nn::Linear,
        key: (Vec<(usize, i64)>, Precision),
    ) -> FoldedReadout {
        tch::no_grad(|| {
            let kind = match key.1 {
                Precision::Fp32 => visual_in.ws.kind(),
                Precision::Bf16 => Kind::BFloat16,
            };
            FoldedReadout {
                matrix: visual_in.ws.matmul(&head.ws).to_kind(kind),
                bias: head
                    .bs
                    .as_ref()
                    .map(|b| visual_in.ws.matmul(b).to_kind(kind)),
                key,
            }
        })
    }
}

/// Base of the geometric frequency ladders of the spatial and rotary encodings.
const ENCODING_BASE: f64 = 10_000.0;

/// The residual head starts small (weights uniform within a tenth of
/// `1 / sqrt(width)`, zero bias), so an untrained predictor moves the state
/// a little per step instead of jumping by whole standard deviations:
/// training starts near the no-motion baseline, and the untrained control
/// still depends on the actions.
const HEAD_INIT_SCALE: f64 = 0.1;

/// One pre-norm transformer block: LayerNorm, multi-head self-attention,
/// LayerNorm, MLP with GELU, each with a residual connection.
#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    qkv: nn::Linear,
    proj: nn::Linear,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
    heads: i64,
}

/// Keys and values of one block for the tokens a step may attend to, each
/// `[B, heads, tokens, head_dim]`.
#[derive(Debug)]
struct KeyValues {
    keys: Tensor,
    values: Tensor,
}

/// What a block's new tokens attend to besides each other.
#[derive(Clone, Copy)]
enum Past<'a> {
    /// Nothing.
    None,
    /// These keys and values, before the new tokens' (the block returns
    /// the concatenation).
    Before(&'a KeyValues),
    /// A window of `history` step slots, `[B, heads, history * (N + 1),
    /// head_dim]`, holding the last `history - 1` steps' keys and values:
    /// the new step's keys and values overwrite slot `.1` (the oldest
    /// step's), and
    /// attention spans the whole window in slot order (softmax attention
    /// does not depend on the keys' order; their rotary encoding carries
    /// their times). No copy of the past, unlike [`Past::Before`].
    Window(&'a KeyValues, i64),
}

/// The rotary tables, `[tokens or 1, head_dim]`: the cosines of the angles
/// and the signed sines (`-sin` for the first half, `sin` for the second),
/// each angle twice, so that a rotation is two products and a sum.
#[derive(Debug)]
struct Rotary {
    cos: Tensor,
    signed_sin: Tensor,
}

impl Rotary {
    /// Rotates the last dimension of `x` (its two halves as the real and
    /// imaginary parts: `(x1 cos - x2 sin, x2 cos + x1 sin)`), the tables
    /// broadcast over the leading dimensions: `x cos + (x2, x1) signed_sin`.
    fn rotate(&self, x: &Tensor) -> Tensor {
        let last = x.dim() as i64 - 1;
        let half = x.size()[last as usize] / 2;
        let swapped = Tensor::cat(&[x.narrow(last, half, half), x.narrow(last, 0, half)], last);
        (x * &self.cos).addcmul_(&swapped, &self.signed_sin)
    }
}

impl Block {
    fn new(p: &nn::Path, cfg: &PredictorConfig) -> Block {
        let (w, hidden) = (cfg.width as i64, (cfg.mlp_ratio * cfg.width) as i64);
        Block {
            norm1: nn::layer_norm(p / "norm1", vec![w], Default::default()),
            qkv: zeroed_linear(p / "qkv", w, 3 * w),
            proj: zeroed_linear(p / "proj", w, w),
            norm2: nn::layer_norm(p / "norm2", vec![w], Default::default()),
            fc1: zeroed_linear(p / "fc1", w, hidden),
            fc2: zeroed_linear(p / "fc2", hidden, w),
            heads: cfg.heads as i64,
        }
    }

    /// The queries, keys and values of `x` `[B, S, W]`, each
    /// `[B, heads, S, head_dim]`, queries and keys rotated (f32 or, under
    /// bf16, bf16 for attention).
    fn project(
        &self,
        x: &Tensor,
        rotary: &Rotary,
        mode: Mode<'_, HalfBlock>,
    ) -> (Tensor, KeyValues) {
        let (b, s, w) = x.size3().expect("block input is [B, S, W]");
        let head_dim = w / self.heads;
        let qkv = linear(&x.apply(&self.norm1), &self.qkv, mode.part(|h| &h.qkv))
            .reshape([b, s, 3, self.heads, head_dim])
            .permute([2, 0, 3, 1, 4]);
        // Queries and keys rotated together: one pass over both.
        let mut rotated = rotary.rotate(&qkv.narrow(0, 0, 2));
        if mode.is_bf16() {
            // The rotation ran in f32 (the tables are f32); attention in bf16.
            rotated = rotated.to_kind(Kind::BFloat16);
        }
        let keys = KeyValues {
            keys: rotated.get(1),
            values: qkv.get(2),
        };
        (rotated.get(0), keys)
    }

    /// The block's keys and values of `x` `[B, S, W]` alone: what a token
    /// whose output nobody reads still gives the tokens after it.
    fn keys_values(&self, x: &Tensor, rotary: &Rotary, mode: Mode<'_, HalfBlock>) -> KeyValues {
        self.project(x, rotary, mode).1
    }

    /// Runs the block on `x` `[B, S, W]`; the new tokens attend to `past`
    /// (already within the window; see [`Past`]) and, under `mask`, to
    /// each other.
    /// Returns the outputs of the `outputs.1` tokens from `outputs.0` on
    /// (all `S` when `None`; the others' outputs are never computed, their
    /// keys and values are) and the keys and values attended to: `past`'s,
    /// then the new tokens' (for [`Past::Window`], the window).
    fn forward(
        &self,
        x: &Tensor,
        rotary: &Rotary,
        past: Past<'_>,
        mask: Option<&Tensor>,
        mode: Mode<'_, HalfBlock>,
        outputs: Option<(i64, i64)>,
    ) -> (Tensor, KeyValues) {
        let (b, s, w) = x.size3().expect("block input is [B, S, W]");
        let (mut q, kv) = self.project(x, rotary, mode);
        let (mut x, mut mask, mut s) = (x.shallow_clone(), mask.map(|m| m.shallow_clone()), s);
        if let Some((first, n)) = outputs.filter(|&(_, n)| n < s) {
            q = q.narrow(2, first, n);
            x = x.narrow(1, first, n);
            mask = mask.map(|m| m.narrow(0, first, n));
            s = n;
        }
        let kv = match past {
            Past::None => kv,
            Past::Before(past) => KeyValues {
                keys: Tensor::cat(&[&past.keys, &kv.keys], 2),
                values: Tensor::cat(&[&past.values, &kv.values], 2),
            },
            Past::Window(window, slot) => {
                let tokens = kv.keys.size()[2];
                window.keys.narrow(2, slot * tokens, tokens).copy_(&kv.keys);
                window
                    .values
                    .narrow(2, slot * tokens, tokens)
                    .copy_(&kv.values);
                KeyValues {
                    keys: window.keys.shallow_clone(),
                    values: window.values.shallow_clone(),
                }
            }
        };
        let attended = attention(&q, &kv, mask.as_ref());
        let attended = attended.permute([0, 2, 1, 3]).reshape([b, s, w]);
        // Adding a bf16 update to the f32 residual stream keeps it f32.
        let x = x + linear(&attended, &self.proj, mode.part(|h| &h.proj));
        let hidden = linear(&x.apply(&self.norm2), &self.fc1, mode.part(|h| &h.fc1)).gelu("none");
        let mlp = linear(&hidden, &self.fc2, mode.part(|h| &h.fc2));
        (x + mlp, kv)
    }

    fn linears(&self) -> [&nn::Linear; 4] {
        [&self.qkv, &self.proj, &self.fc1, &self.fc2]
    }

    fn layer_norms(&self) -> [&nn::LayerNorm; 2] {
        [&self.norm1, &self.norm2]
    }
}

/// The longest history pass, in tokens, that the first imagined step joins
/// (`Predictor::rollout_steps`, per-candidate histories only): the joined
/// pass saves one call of every layer for attention over the whole pass
/// under a mask, which pays for short passes (pooled latents, 4 steps of 2
/// tokens: 8% of a training step) and not for long ones (2x4x4, 4 steps of
/// 33 tokens: 6% slower; both measured on an AMD EPYC, docs/bench.md).
const JOINED_PASS_TOKENS: i64 = 16;

/// The most token rows (candidates x `N + 1`) one imagined step of an
/// inference rollout runs at once on a CPU ([`Predictor::candidate_chunks`]):
/// beyond a few thousand rows the step's activations (the MLP's hidden
/// layer is 4 KiB per row) fall out of the caches and every elementwise
/// pass goes to memory, so a lockstep group of 16 episodes' 2x4x4 rollouts
/// (52,800 rows) ran at 0.62x the decisions/s of one episode at a time
/// (docs/bench.md, "Lockstep batching").
const CPU_STEP_ROWS: i64 = 2048;

/// The most query-key pairs per row and head for which [`attention`]
/// computes the product explicitly.
const EXPLICIT_ATTENTION_PAIRS: i64 = 64;

/// Softmax attention of `q` `[B, heads, S, head_dim]` over `kv`
/// (`[B, heads, T, head_dim]`), under a boolean `mask` `[S, T]` (true:
/// attend). Through libtorch's fused kernel, except where `q` needs no
/// gradient, there is no mask and `S x T` is at most
/// [`EXPLICIT_ATTENTION_PAIRS`] (an imagined step of pooled latents: 2
/// queries, 8 keys): there the explicit product (scores, softmax in f32 or f64,
/// weighted values), the same arithmetic, costs half of the fused kernel's
/// set-up on a CPU (docs/bench.md, "Predictor"). With gradients the fused
/// kernel's backward pass is the faster one.
fn attention(q: &Tensor, kv: &KeyValues, mask: Option<&Tensor>) -> Tensor {
    let (s, t) = (q.size()[2], kv.keys.size()[2]);
    if mask.is_none() && s * t <= EXPLICIT_ATTENTION_PAIRS && !q.requires_grad() {
        let scale = 1.0 / (q.size()[3] as f64).sqrt();
        let scores = q.matmul(&kv.keys.transpose(-2, -1)) * scale;
        // Softmax in f32 at least (bf16 scores), f64 in f64.
        let accumulate = match q.kind() {
            Kind::Double => Kind::Double,
            _ => Kind::Float,
        };
        return scores
            .softmax(-1, accumulate)
            .to_kind(kv.values.kind())
            .matmul(&kv.values);
    }
    Tensor::scaled_dot_product_attention(q, &kv.keys, &kv.values, mask, 0.0, false, None, false)
}

fn linear_tensors(l: &nn::Linear) -> Vec<&Tensor> {
    std::iter::once(&l.ws).chain(l.bs.as_ref()).collect()
}

/// A layer norm's variables (its scale and shift).
pub(crate) fn layer_norm_tensors(l: &nn::LayerNorm) -> Vec<&Tensor> {
    l.ws.iter().chain(l.bs.as_ref()).collect()
}

/// The action-conditioned latent predictor: a pre-norm transformer over the
/// history's token groups `(z_s, a_s)` that predicts the next latent state as
/// a residual update of the last one. See the module documentation for the
/// sequence layout, the mask and the time encoding.
#[derive(Debug)]
pub struct Predictor {
    cfg: PredictorConfig,
    visual_in: nn::Linear,
    action_in: nn::Linear,
    blocks: Vec<Block>,
    final_norm: nn::LayerNorm,
    head: nn::Linear,
    /// Fixed sinusoidal encodings of the spatial token index, `[N, W]`.
    spatial: Tensor,
    /// Inverse rotary frequencies, `[head_dim / 2]`.
    inv_freq: Tensor,
    /// Attention masks by number of time steps, built once per shape.
    masks: Mutex<HashMap<usize, Tensor>>,
    /// The readout folded into the next step's input projection, for
    /// rollouts without gradients ([`Predictor::folded_readout`]).
    folded_readout: Mutex<Option<FoldedReadout>>,
    device: Device,
    /// The bf16 copies of the matrices under [`Precision::Bf16`].
    half: Option<HalfWeights>,
}

impl Predictor {
    /// Creates the predictor's variables under `vs`: layer norms at one and
    /// zero, every linear layer zero until [`Predictor::initialise`] draws
    /// it or a checkpoint's weights are loaded into it.
    pub fn new(vs: &nn::Path, cfg: PredictorConfig) -> Result<Predictor, ConfigError> {
        cfg.validate()?;
        let (w, d, a) = (
            cfg.width as i64,
            cfg.latent_dim as i64,
            cfg.action_dim as i64,
        );
        let device = vs.device();
        let blocks = (0..cfg.depth)
            .map(|i| Block::new(&(vs / "blocks" / i), &cfg))
            .collect();
        let half = (cfg.head_dim() / 2) as i64;
        let inv_freq = (Tensor::arange(half, (Kind::Float, device))
            * (-2.0 / (2 * half) as f64)
            * ENCODING_BASE.ln())
        .exp();
        Ok(Predictor {
            visual_in: zeroed_linear(vs / "visual_in", d, w),
            action_in: zeroed_linear(vs / "action_in", a, w),
            blocks,
            final_norm: nn::layer_norm(vs / "final_norm", vec![w], Default::default()),
            head: zeroed_linear(vs / "head", w, d),
            spatial: sinusoidal(cfg.tokens_per_state as i64, w, device),
            inv_freq,
            masks: Mutex::new(HashMap::new()),
            folded_readout: Mutex::new(None),
            device,
            half: None,
            cfg,
        })
    }

    /// Draws every linear layer's initial values from the streams of
    /// `seed` (each layer its own, named by its path): the default uniform
    /// initialisation, and the residual head within [`HEAD_INIT_SCALE`]`
    /// / sqrt(width)` with a zero bias, so that an untrained predictor stays
    /// near the identity. Layer norms keep one and zero.
    pub fn initialise(&self, seed: u64) {
        draw_linear(&self.visual_in, LinearInit::Default, seed, "visual_in");
        draw_linear(&self.action_in, LinearInit::Default, seed, "action_in");
        for (i, block) in self.blocks.iter().enumerate() {
            for (name, linear) in [
                ("qkv", &block.qkv),
                ("proj", &block.proj),
                ("fc1", &block.fc1),
                ("fc2", &block.fc2),
            ] {
                draw_linear(
                    linear,
                    LinearInit::Default,
                    seed,
                    &format!("blocks.{i}.{name}"),
                );
            }
        }
        draw_linear(
            &self.head,
            LinearInit::Scaled(HEAD_INIT_SCALE),
            seed,
            "head",
        );
    }

    /// Sets the arithmetic of every later forward pass (see [`Precision`]).
    /// [`Precision::Bf16`] takes bf16 copies of the weights as they are now:
    /// for inference on a trained or loaded model (weights that change
    /// afterwards are not seen; set it again). [`Precision::Fp32`] drops
    /// the copies.
    pub fn set_precision(&mut self, precision: Precision) {
        self.half = match precision {
            Precision::Fp32 => None,
            Precision::Bf16 => Some(HalfWeights {
                visual_in: HalfLinear::of(&self.visual_in),
                action_in: HalfLinear::of(&self.action_in),
                blocks: self
                    .blocks
                    .iter()
                    .map(|b| HalfBlock {
                        qkv: HalfLinear::of(&b.qkv),
                        proj: HalfLinear::of(&b.proj),
                        fc1: HalfLinear::of(&b.fc1),
                        fc2: HalfLinear::of(&b.fc2),
                    })
                    .collect(),
                head: HalfLinear::of(&self.head),
            }),
        };
    }

    /// The arithmetic forward passes run in.
    pub fn precision(&self) -> Precision {
        if self.half.is_some() {
            Precision::Bf16
        } else {
            Precision::Fp32
        }
    }

    /// The mode of a forward pass: taped when `tape` is given (training
    /// runs in fp32), else the predictor's precision.
    ///
    /// # Panics
    /// If taped under [`Precision::Bf16`].
    fn mode<'a>(&'a self, tape: Option<&'a WeightTape<'a>>) -> Mode<'a, HalfWeights> {
        match (tape, self.half.as_ref()) {
            (Some(_), Some(_)) => panic!("training runs in fp32: set_precision(Fp32) first"),
            (Some(tape), None) => Mode::Taped(tape),
            (None, Some(half)) => Mode::Bf16(half),
            (None, None) => Mode::Fp32,
        }
    }

    /// The configuration this predictor was built from.
    pub fn config(&self) -> &PredictorConfig {
        &self.cfg
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The number of learned parameters (equals
    /// [`PredictorConfig::parameter_count`]).
    pub fn parameter_count(&self) -> usize {
        let linears = self.linears().into_iter().flat_map(linear_tensors);
        let norms = self.layer_norms().into_iter().flat_map(layer_norm_tensors);
        linears.chain(norms).map(|t| t.numel()).sum()
    }

    /// Every linear layer: the input projections, each block's (QKV,
    /// output, MLP), the readout head.
    pub(crate) fn linears(&self) -> Vec<&nn::Linear> {
        let mut out = vec![&self.visual_in, &self.action_in];
        out.extend(self.blocks.iter().flat_map(Block::linears));
        out.push(&self.head);
        out
    }

    /// Every layer norm: each block's two, the final one.
    pub(crate) fn layer_norms(&self) -> Vec<&nn::LayerNorm> {
        let mut out: Vec<_> = self.blocks.iter().flat_map(Block::layer_norms).collect();
        out.push(&self.final_norm);
        out
    }

    /// Predicts the next latent state from one window of at most `history`
    /// steps: `latents` `[B, T, N, D]` are `z_{t-T+1..=t}` and `actions`
    /// `[B, T, action_dim]` the blocks `a_{t-T+1..=t}` taken from them (the
    /// last one, `a_t`, is the block whose outcome is predicted). Returns
    /// `z_{t+1}` `[B, N, D]`. Recomputes the whole window (the naive path).
    ///
    /// # Panics
    /// If the shapes disagree with the configuration or `T > history`.
    pub fn forward_window(&self, latents: &Tensor, actions: &Tensor) -> Tensor {
        let steps = latents.size().get(1).copied().unwrap_or(0);
        assert!(
            (1..=self.cfg.history as i64).contains(&steps),
            "forward_window takes 1..={} time steps, got latents {:?}",
            self.cfg.history,
            latents.size()
        );
        let hidden = self.trunk(latents, actions);
        self.readout(
            &hidden.select(1, steps - 1),
            &latents.select(1, steps - 1),
            self.mode(None),
        )
    }

    /// Predicts the next latent state at every step of a trajectory of any
    /// length `T` under the sliding-window mask: `latents` `[B, T, N, D]`,
    /// `actions` `[B, T, action_dim]` (`a_s` taken from `z_s`); returns
    /// `[B, T, N, D]` whose step `s` is the prediction of `z_{s+1}`. For
    /// `T <= history` the last step equals [`Predictor::forward_window`].
    ///
    /// # Panics
    /// If the shapes disagree with the configuration.
    pub fn forward_sequence(&self, latents: &Tensor, actions: &Tensor) -> Tensor {
        let hidden = self.trunk(latents, actions);
        self.readout(&hidden, latents, self.mode(None))
    }

    /// Imagines `K` steps for each of `B` candidates, autoregressively, with
    /// the history shared across candidates.
    ///
    /// - `history_latents` `[1 or B, H, N, D]`: the history states `z_{t-H+1..=t}`;
    /// - `history_actions` `[1 or B, H - 1, action_dim]`: the blocks between them;
    /// - `candidates` `[B, K, action_dim]`: the blocks `a_t .. a_{t+K-1}`.
    ///
    /// Returns `ẑ_{t+1..=t+K}` `[B, K, N, D]`. The history's first `H - 1`
    /// token groups are run once (at the history's batch size, then expanded)
    /// into a key/value cache per block; each imagined step then runs only its
    /// own `N + 1` tokens against the cache and appends its keys and values,
    /// the oldest step leaving the cache once it holds `history - 1` steps.
    /// With a history of its own for each of several candidates (training
    /// windows), the first imagined step runs within the history's pass
    /// instead (its state is known). On a CPU, more candidates than fit
    /// 2048 token rows per step run as chunks, one after the other. Equal
    /// (to float rounding) to [`Predictor::rollout_naive`].
    ///
    /// # Panics
    /// If the shapes disagree with each other or the configuration.
    pub fn rollout(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
    ) -> Tensor {
        self.check_rollout(history_latents, history_actions, candidates);
        self.in_chunks(
            (history_latents, history_actions),
            candidates,
            |(latents, actions), chunk| self.stacked_rollout(latents, actions, chunk, None),
        )
    }

    /// [`Predictor::rollout`] for training: the imagined states (with
    /// gradients) and the tape of the weight matrices' uses, through which a
    /// loss of them is backpropagated ([`WeightTape::backward`]; a plain
    /// `backward()` would leave the linear layers without gradients).
    ///
    /// # Panics
    /// As [`Predictor::rollout`], and under [`Precision::Bf16`].
    pub fn rollout_for_training(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
    ) -> (Tensor, WeightTape<'_>) {
        let tape = WeightTape::new(self);
        let states =
            self.stacked_rollout(history_latents, history_actions, candidates, Some(&tape));
        (states, tape)
    }

    /// The rollout's imagined states stacked, `[B, K, N, D]` (taped on
    /// `tape` when given).
    fn stacked_rollout(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
        tape: Option<&WeightTape<'_>>,
    ) -> Tensor {
        self.check_rollout(history_latents, history_actions, candidates);
        let mut states = Vec::new();
        self.rollout_steps(
            history_latents,
            history_actions,
            candidates,
            None,
            tape,
            &mut |z| states.push(z.shallow_clone()),
        );
        Tensor::stack(&states, 1)
    }

    /// The scores `J` (`[B]`, [`crate::score`]) of [`Predictor::rollout`]'s
    /// imagined states against `target`, taken step by step as the rollout
    /// makes them: the same values without holding and stacking the `K`
    /// states (see [`RunningScore`]).
    ///
    /// # Panics
    /// As [`Predictor::rollout`].
    pub fn rollout_scores(
        &self,
        (history_latents, history_actions): (&Tensor, &Tensor),
        candidates: &Tensor,
        target: &Tensor,
        distance: Distance,
    ) -> Tensor {
        self.check_rollout(history_latents, history_actions, candidates);
        self.in_chunks(
            (history_latents, history_actions),
            candidates,
            |(latents, actions), chunk| {
                let mut j = RunningScore::new(target, distance);
                self.rollout_steps(latents, actions, chunk, None, None, &mut |z| j.push(z));
                j.finish()
            },
        )
    }

    /// `rollout` of `candidates` in [`Predictor::candidate_chunks`], the
    /// results concatenated: `rollout` gets each chunk's candidates and
    /// histories (the shared one, or the chunk's own).
    fn in_chunks(
        &self,
        (history_latents, history_actions): (&Tensor, &Tensor),
        candidates: &Tensor,
        mut rollout: impl FnMut((&Tensor, &Tensor), &Tensor) -> Tensor,
    ) -> Tensor {
        let b = candidates.size()[0];
        let chunks = self.candidate_chunks(b);
        if chunks.len() == 1 {
            return rollout((history_latents, history_actions), candidates);
        }
        let per_candidate = history_latents.size()[0] == b;
        let parts: Vec<Tensor> = chunks
            .into_iter()
            .map(|(start, len)| {
                let own = |t: &Tensor| {
                    if per_candidate {
                        t.narrow(0, start, len)
                    } else {
                        t.shallow_clone()
                    }
                };
                let (latents, actions) = (own(history_latents), own(history_actions));
                rollout((&latents, &actions), &candidates.narrow(0, start, len))
            })
            .collect();
        Tensor::cat(&parts, 0)
    }

    /// The candidate ranges `(start, len)` an inference rollout of `b`
    /// candidates runs as: on a CPU, balanced chunks of at most
    /// [`CPU_STEP_ROWS`] token rows per imagined step (at least 2
    /// candidates each), elsewhere one. Every candidate's rollout is
    /// computed on its own rows, so chunking changes no result where
    /// libtorch computes a row of a matrix product independently of the
    /// others (its fp32 CPU kernels do with one thread).
    fn candidate_chunks(&self, b: i64) -> Vec<(i64, i64)> {
        let rows_per_candidate = self.cfg.tokens_per_state as i64 + 1;
        let capacity = match self.device {
            Device::Cpu => (CPU_STEP_ROWS / rows_per_candidate).max(2),
            _ => b,
        };
        let count = ((b + capacity - 1) / capacity).max(1);
        (0..count)
            .map(|i| {
                let (start, end) = (i * b / count, (i + 1) * b / count);
                (start, end - start)
            })
            .collect()
    }

    /// [`Predictor::rollout_scores`] of several histories at once (lockstep
    /// batching of several episodes): `history_latents` `[G, H, N, D]` and
    /// `history_actions` `[G, H - 1, action_dim]` are `G` histories;
    /// `candidates` `[B, K, action_dim]` are theirs in order, `groups[g]` of
    /// history `g` (`B` = their sum), scored against `targets[g]`. Each
    /// history runs on its own (at batch 1, as in `rollout`), its cache and
    /// last state are repeated `groups[g]` times, and every imagined step
    /// runs all `B` candidates at once (on a CPU, a chunk of at most 2048
    /// token rows at a time, a group cut by a chunk's edge running its
    /// history once per chunk); each group's rows are scored on their own.
    /// Bit-identical to [`Predictor::rollout_scores`] of each history
    /// alone with its candidates, where libtorch computes a row of a matrix
    /// product independently of the others (its fp32 CPU kernels do with one
    /// thread: tested in `plannable-plan`'s lockstep module).
    ///
    /// # Panics
    /// If the shapes disagree with each other, `groups`, `targets` or the
    /// configuration.
    pub fn rollout_grouped_scores(
        &self,
        (history_latents, history_actions): (&Tensor, &Tensor),
        candidates: &Tensor,
        groups: &[i64],
        (targets, distance): (&[&Tensor], Distance),
    ) -> Vec<Tensor> {
        let g = history_latents.size().first().copied().unwrap_or(0);
        let b = candidates.size().first().copied().unwrap_or(0);
        assert!(
            g == groups.len() as i64
                && targets.len() == groups.len()
                && groups.iter().all(|&n| n >= 1)
                && groups.iter().sum::<i64>() == b,
            "rollout_grouped_scores: {g} histories, {} targets and {b} candidates do not match the groups {groups:?}",
            targets.len()
        );
        // Where each group's candidates start.
        let mut group_start = 0;
        let starts: Vec<i64> = groups
            .iter()
            .map(|&n| {
                group_start += n;
                group_start - n
            })
            .collect();
        for (i, (&start, &n)) in starts.iter().zip(groups).enumerate() {
            self.check_rollout(
                &history_latents.narrow(0, i as i64, 1),
                &history_actions.narrow(0, i as i64, 1),
                &candidates.narrow(0, start, n),
            );
        }
        // Each chunk's groups (a contiguous run of them, the first and
        // last possibly in part), then each group's parts concatenated.
        let mut parts: Vec<Vec<Tensor>> = groups.iter().map(|_| Vec::new()).collect();
        for (start, len) in self.candidate_chunks(b) {
            let end = start + len;
            let first = starts.partition_point(|&s| s <= start) - 1;
            let last = starts.partition_point(|&s| s < end) - 1;
            let counts: Vec<i64> = (first..=last)
                .map(|g| (starts[g] + groups[g]).min(end) - starts[g].max(start))
                .collect();
            let run = (last - first + 1) as i64;
            let mut scores: Vec<RunningScore> = targets[first..=last]
                .iter()
                .map(|t| RunningScore::new(t, distance))
                .collect();
            let visit = &mut |z: &Tensor| {
                let mut row = 0;
                for (j, &n) in scores.iter_mut().zip(&counts) {
                    j.push(&z.narrow(0, row, n));
                    row += n;
                }
            };
            self.rollout_steps(
                &history_latents.narrow(0, first as i64, run),
                &history_actions.narrow(0, first as i64, run),
                &candidates.narrow(0, start, len),
                Some(&counts),
                None,
                visit,
            );
            for (g, j) in (first..=last).zip(scores) {
                parts[g].push(j.finish());
            }
        }
        parts.iter().map(|p| Tensor::cat(p, 0)).collect()
    }

    /// The KV-cached rollout: with `groups`, of one history per group (each
    /// run alone, then repeated over its candidates), else of the history
    /// (batch 1 or `B`) expanded over the candidates; hands each imagined
    /// step's states `[B, N, D]` to `visit`, in order. Taped on `tape`
    /// when given ([`Predictor::rollout_for_training`]).
    fn rollout_steps(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
        groups: Option<&[i64]>,
        tape: Option<&WeightTape<'_>>,
        visit: &mut dyn FnMut(&Tensor),
    ) {
        let mode = self.mode(tape);
        let (b, k, h) = (
            candidates.size()[0],
            candidates.size()[1],
            history_latents.size()[1],
        );
        let n = self.cfg.tokens_per_state as i64;
        let keep = (self.cfg.history as i64 - 1) * (n + 1);
        let rotary_all = self.rotary_steps(h + k);
        // The histories as run (one, or one per group) and how many
        // candidates each one's rows spread to.
        let histories: Vec<(Tensor, Tensor, i64)> = match groups {
            None => vec![(
                history_latents.shallow_clone(),
                history_actions.shallow_clone(),
                b,
            )],
            Some(groups) => groups
                .iter()
                .enumerate()
                .map(|(i, &count)| {
                    (
                        history_latents.narrow(0, i as i64, 1),
                        history_actions.narrow(0, i as i64, 1),
                        count,
                    )
                })
                .collect(),
        };
        // Each history's tensor expanded to its candidates (a view), then
        // the groups' concatenated.
        let spread = |parts: Vec<(Tensor, i64)>| -> Tensor {
            let mut expanded: Vec<Tensor> = parts
                .into_iter()
                .map(|(t, count)| {
                    let mut shape = t.size();
                    if shape[0] == count {
                        return t;
                    }
                    shape[0] = count;
                    t.expand(&shape, false)
                })
                .collect();
            if expanded.len() == 1 {
                expanded.pop().expect("one part")
            } else {
                Tensor::cat(&expanded, 0)
            }
        };
        let last_block = self.blocks.len() - 1;
        // With a history of its own for each of several candidates (training
        // and validation windows) and a short pass, the first imagined step
        // joins the history's pass: its state is known, so one pass over the
        // H steps (the candidate's first block as the last step's action)
        // replaces a pass over H - 1 steps and a step (see
        // [`JOINED_PASS_TOKENS`]). A batch-1 history (the planner's, shared
        // by the candidates, and each history of a lockstep group) is not
        // joined, so that a group decides bit for bit as its episodes alone.
        let joined = groups.is_none()
            && history_latents.size()[0] == b
            && b > 1
            && h * (n + 1) <= JOINED_PASS_TOKENS;
        let passed = if joined { h } else { h - 1 };
        // The joined pass's last block outputs of the last step's visual
        // tokens, `[B, N, W]`, and its projection of `z_t`.
        let (mut first_outputs, mut joined_visual) = (None, None);
        let mut caches: Vec<Option<KeyValues>> = (0..self.blocks.len()).map(|_| None).collect();
        if passed > 0 && (keep > 0 || joined) {
            let rotary = self.rotary_tokens(&rotary_all, 0, passed);
            let mask = self.mask(passed as usize);
            let mut per_history: Vec<Vec<(KeyValues, i64)>> =
                (0..self.blocks.len()).map(|_| Vec::new()).collect();
            for (latents, actions, count) in &histories {
                let actions = if joined {
                    Tensor::cat(&[actions, &candidates.narrow(1, 0, 1)], 1)
                } else {
                    actions.shallow_clone()
                };
                let visual = self.embed_visual(&latents.narrow(1, 0, passed), mode);
                let mut x = join_tokens(&visual, &self.embed_actions(&actions, mode));
                if joined {
                    joined_visual = Some(visual.narrow(1, h - 1, 1));
                }
                for (i, block) in self.blocks.iter().enumerate() {
                    let half = mode.part(|h| &h.blocks[i]);
                    // The last block's outputs feed nothing but the first
                    // imagined step's readout: of a joined pass, the last
                    // step's visual tokens'; else only keys and values.
                    let kv = if i == last_block && !joined {
                        block.keys_values(&x, &rotary, half)
                    } else {
                        let outputs = (i == last_block).then_some(((passed - 1) * (n + 1), n));
                        let (out, kv) =
                            block.forward(&x, &rotary, Past::None, Some(&mask), half, outputs);
                        x = out;
                        kv
                    };
                    if keep > 0 {
                        per_history[i].push((trim(kv, keep), *count));
                    }
                }
                if joined {
                    first_outputs = Some(x);
                }
            }
            for (cache, parts) in caches.iter_mut().zip(per_history) {
                if parts.is_empty() {
                    continue;
                }
                let (keys, values): (Vec<_>, Vec<_>) = parts
                    .into_iter()
                    .map(|(kv, count)| ((kv.keys, count), (kv.values, count)))
                    .unzip();
                *cache = Some(KeyValues {
                    keys: spread(keys),
                    values: spread(values),
                });
            }
        }
        let last: Vec<(Tensor, i64)> = histories
            .iter()
            .map(|(latents, _, count)| (latents.select(1, h - 1), *count))
            .collect();
        let mut z = spread(last);
        // The first step's visual tokens are each history's last state's:
        // projected once per history, then spread to its candidates.
        let mut visual = joined_visual.unwrap_or_else(|| {
            spread(
                histories
                    .iter()
                    .map(|(latents, _, count)| {
                        (
                            self.embed_visual(&latents.narrow(1, h - 1, 1), mode),
                            *count,
                        )
                    })
                    .collect(),
            )
        });
        // Without gradients, each block's cache becomes (with a full
        // history) a window of step slots written in place, no copy of the
        // past at every step, and the readout is folded into the next
        // step's input projection ([`Predictor::folded_readout`]); with
        // gradients the cache grows by concatenation and each state is
        // projected anew, which autograd follows.
        let inference = !visual.requires_grad();
        let folded = inference.then(|| self.folded_readout());
        let history = self.cfg.history as i64;
        let windows: Option<Vec<KeyValues>> = (inference && keep > 0 && passed >= history - 1)
            .then(|| {
                caches
                    .iter()
                    .flatten()
                    .map(|c| step_window(c, b, n + 1, history))
                    .collect()
            });
        for step in 0..k {
            // The window slot of this step's keys and values: the first
            // step run here takes the free one, the last of the window.
            let slot = (history - 1 + step - joined as i64) % history;
            let x = match first_outputs.take() {
                Some(outputs) => outputs,
                None => {
                    let actions = self.embed_actions(&candidates.narrow(1, step, 1), mode);
                    let mut x = join_tokens(&visual, &actions);
                    let rotary = self.rotary_tokens(&rotary_all, h - 1 + step, 1);
                    for (i, (block, cache)) in self.blocks.iter().zip(caches.iter_mut()).enumerate()
                    {
                        // The readout reads the visual tokens of the last
                        // block only: its action token's output is never
                        // computed.
                        let outputs = (i == last_block).then_some((0, n));
                        let past = match (&windows, cache.as_ref()) {
                            (Some(windows), _) => Past::Window(&windows[i], slot),
                            (None, Some(cache)) => Past::Before(cache),
                            (None, None) => Past::None,
                        };
                        let block_mode = mode.part(|h| &h.blocks[i]);
                        let (out, kv) = block.forward(&x, &rotary, past, None, block_mode, outputs);
                        x = out;
                        if keep > 0 && windows.is_none() {
                            *cache = Some(trim(kv, keep));
                        }
                    }
                    x
                }
            };
            let normed = self.final_norm_visual(&x);
            z = self.readout_normed(&normed, &z, mode);
            visit(&z);
            if step + 1 < k {
                visual = match &folded {
                    Some((matrix, bias)) => {
                        let update = normed
                            .to_kind(matrix.kind())
                            .linear(matrix, bias.as_ref())
                            .to_kind(visual.kind());
                        visual + update.unsqueeze(1)
                    }
                    None => self.embed_visual(&z.unsqueeze(1), mode),
                };
            }
        }
    }

    /// The uncached reference of [`Predictor::rollout`]: at every imagined
    /// step, recomputes the whole trajectory so far (history plus the
    /// predictions) with [`Predictor::forward_sequence`] and appends the last
    /// prediction. Same arguments and result; `K` times the work.
    ///
    /// # Panics
    /// If the shapes disagree with each other or the configuration.
    pub fn rollout_naive(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
    ) -> Tensor {
        let (b, k, h) = self.check_rollout(history_latents, history_actions, candidates);
        let (n, d, a) = (
            self.cfg.tokens_per_state as i64,
            self.cfg.latent_dim as i64,
            self.cfg.action_dim as i64,
        );
        let mut latents = history_latents.expand([b, h, n, d], false);
        let past_actions = history_actions.expand([b, h - 1, a], false);
        for step in 0..k {
            let actions = Tensor::cat(&[&past_actions, &candidates.narrow(1, 0, step + 1)], 1);
            let next = self
                .forward_sequence(&latents, &actions)
                .select(1, h - 1 + step);
            latents = Tensor::cat(&[latents, next.unsqueeze(1)], 1);
        }
        latents.narrow(1, h, k)
    }

    /// Checks rollout shapes; returns `(B, K, H)`.
    fn check_rollout(
        &self,
        history_latents: &Tensor,
        history_actions: &Tensor,
        candidates: &Tensor,
    ) -> (i64, i64, i64) {
        let (n, d, a) = (
            self.cfg.tokens_per_state as i64,
            self.cfg.latent_dim as i64,
            self.cfg.action_dim as i64,
        );
        let (hz, ha, c) = (
            history_latents.size(),
            history_actions.size(),
            candidates.size(),
        );
        let shapes = format!(
            "history_latents {hz:?}, history_actions {ha:?}, candidates {c:?} \
             (expected [1 or B, H, {n}, {d}], [1 or B, H-1, {a}], [B, K, {a}])"
        );
        assert!(
            hz.len() == 4 && ha.len() == 3 && c.len() == 3,
            "rollout: {shapes}"
        );
        let (b, k, h) = (c[0], c[1], hz[1]);
        assert!(
            hz[2] == n && hz[3] == d && ha[2] == a && c[2] == a,
            "rollout: {shapes}"
        );
        assert!(
            h >= 1 && ha[1] == h - 1 && k >= 1 && b >= 1,
            "rollout: {shapes}"
        );
        assert!(
            (hz[0] == 1 || hz[0] == b) && ha[0] == hz[0],
            "rollout: {shapes}"
        );
        (b, k, h)
    }

    /// Projects a trajectory `[B, T, N, D]`, `[B, T, A]` into its token
    /// sequence `[B, T * (N + 1), W]` (per step: N visual tokens, then the
    /// action token).
    fn embed(&self, latents: &Tensor, actions: &Tensor, mode: Mode<'_, HalfWeights>) -> Tensor {
        let (n, d, a) = (
            self.cfg.tokens_per_state as i64,
            self.cfg.latent_dim as i64,
            self.cfg.action_dim as i64,
        );
        let (lz, la) = (latents.size(), actions.size());
        assert!(
            lz.len() == 4
                && lz[2] == n
                && lz[3] == d
                && la.len() == 3
                && la[0] == lz[0]
                && la[1] == lz[1]
                && la[2] == a,
            "predictor: latents {lz:?} and actions {la:?} are not [B, T, {n}, {d}] and [B, T, {a}]"
        );
        join_tokens(
            &self.embed_visual(latents, mode),
            &self.embed_actions(actions, mode),
        )
    }

    /// The visual tokens of latents `[B, T, N, D]`: projected to the width
    /// plus the spatial encoding, `[B, T, N, W]` (f32, the residual stream).
    fn embed_visual(&self, latents: &Tensor, mode: Mode<'_, HalfWeights>) -> Tensor {
        // A bf16 projection plus the f32 encoding is f32.
        linear(latents, &self.visual_in, mode.part(|h| &h.visual_in)) + &self.spatial
    }

    /// The action tokens of blocks `[B, T, A]`, `[B, T, 1, W]` (f32).
    fn embed_actions(&self, actions: &Tensor, mode: Mode<'_, HalfWeights>) -> Tensor {
        linear(actions, &self.action_in, mode.part(|h| &h.action_in))
            .to_kind(Kind::Float)
            .unsqueeze(2)
    }

    /// Runs the blocks over a whole trajectory; returns the hidden states
    /// `[B, T, N + 1, W]`.
    fn trunk(&self, latents: &Tensor, actions: &Tensor) -> Tensor {
        let mode = self.mode(None);
        let mut x = self.embed(latents, actions, mode);
        let steps = latents.size()[1];
        let rotary = self.rotary_tokens(&self.rotary_steps(steps), 0, steps);
        let mask = self.mask(steps as usize);
        for (i, block) in self.blocks.iter().enumerate() {
            x = block
                .forward(
                    &x,
                    &rotary,
                    Past::None,
                    Some(&mask),
                    mode.part(|h| &h.blocks[i]),
                    None,
                )
                .0;
        }
        x.reshape([
            latents.size()[0],
            steps,
            self.cfg.tokens_per_step() as i64,
            -1,
        ])
    }

    /// The residual readout: `z + head(norm(h))` over the visual tokens,
    /// `hidden` `[.., N + 1 or N, W]`, `z` `[.., N, D]`.
    fn readout(&self, hidden: &Tensor, z: &Tensor, mode: Mode<'_, HalfWeights>) -> Tensor {
        self.readout_normed(&self.final_norm_visual(hidden), z, mode)
    }

    /// `norm(h)` of the visual tokens of `hidden` `[.., N + 1 or N, W]`.
    fn final_norm_visual(&self, hidden: &Tensor) -> Tensor {
        let dims = hidden.dim() as i64;
        hidden
            .narrow(dims - 2, 0, self.cfg.tokens_per_state as i64)
            .apply(&self.final_norm)
    }

    /// `z + head(normed)`.
    fn readout_normed(&self, normed: &Tensor, z: &Tensor, mode: Mode<'_, HalfWeights>) -> Tensor {
        z + linear(normed, &self.head, mode.part(|h| &h.head))
    }

    /// The readout folded into the input projection, for imagined steps
    /// without gradients: `visual_in(z + head(n)) = visual_in(z) +
    /// n (W_in W_head)^T + W_in b_head`, so the next step's visual tokens
    /// are this step's plus a `W x W` product of the normed hidden state
    /// instead of the `D x W` projection of the new state (a quarter of it
    /// at D = 1024, W = 256), the same to float rounding. Returns the
    /// matrix and bias, computed once per version of the weights.
    fn folded_readout(&self) -> (Tensor, Option<Tensor>) {
        let mut folded = self.folded_readout.lock().expect("folded readout poisoned");
        let key = FoldedReadout::key(&self.visual_in, &self.head, self.precision());
        if folded.as_ref().is_none_or(|f| f.key != key) {
            *folded = Some(FoldedReadout::new(&self.visual_in, &self.head, key));
        }
        let f = folded.as_ref().expect("just set");
        (
            f.matrix.shallow_clone(),
            f.bias.as_ref().map(|b| b.shallow_clone()),
        )
    }

    /// Rotary tables per time step `0..steps`, `[steps, head_dim]`.
    fn rotary_steps(&self, steps: i64) -> Rotary {
        let positions = Tensor::arange(steps, (Kind::Float, self.device));
        let angles = positions.unsqueeze(1) * self.inv_freq.unsqueeze(0);
        let (cos, sin) = (angles.cos(), angles.sin());
        Rotary {
            cos: Tensor::cat(&[&cos, &cos], 1),
            signed_sin: Tensor::cat(&[-&sin, sin], 1),
        }
    }

    /// The per-token rotary tables of steps `first..first + steps`, each step
    /// repeated for its `N + 1` tokens (`[1, head_dim]` when one step).
    fn rotary_tokens(&self, table: &Rotary, first: i64, steps: i64) -> Rotary {
        let per_step = self.cfg.tokens_per_step() as i64;
        let pick = |t: &Tensor| {
            let rows = t.narrow(0, first, steps);
            if steps == 1 {
                rows
            } else {
                rows.repeat_interleave_self_int(per_step, 0, None)
            }
        };
        Rotary {
            cos: pick(&table.cos),
            signed_sin: pick(&table.signed_sin),
        }
    }

    /// The boolean attention mask of a `steps`-step trajectory, `[S, S]`:
    /// query step `s` sees key steps `s - history + 1 ..= s`. Built once per
    /// number of steps.
    fn mask(&self, steps: usize) -> Tensor {
        let mut masks = self.masks.lock().expect("mask cache poisoned");
        masks
            .entry(steps)
            .or_insert_with(|| {
                let per_step = self.cfg.tokens_per_step() as i64;
                let step = Tensor::arange(steps as i64, (Kind::Int64, self.device))
                    .repeat_interleave_self_int(per_step, 0, None);
                let lag = step.unsqueeze(1) - step.unsqueeze(0);
                lag.ge(0).logical_and(&lag.lt(self.cfg.history as i64))
            })
            .shallow_clone()
    }
}

/// The token sequence `[B, T * (N + 1), W]` of visual tokens `[B, T, N, W]`
/// and action tokens `[B, T, 1, W]`: per step the N visual tokens, then the
/// action token.
fn join_tokens(visual: &Tensor, actions: &Tensor) -> Tensor {
    let b = visual.size()[0];
    Tensor::cat(&[visual, actions], 2).reshape([b, -1, visual.size()[3]])
}

/// A window of `history` slots of `tokens` tokens for `rows` rows, its first
/// `history - 1` slots holding `cache` (`[1 or rows, heads, (history - 1) *
/// tokens, head_dim]`), the last one free.
fn step_window(cache: &KeyValues, rows: i64, tokens: i64, history: i64) -> KeyValues {
    let window = |past: &Tensor| {
        let size = past.size();
        let out = Tensor::empty(
            [rows, size[1], history * tokens, size[3]],
            (past.kind(), past.device()),
        );
        out.narrow(2, 0, size[2]).copy_(past);
        out
    };
    KeyValues {
        keys: window(&cache.keys),
        values: window(&cache.values),
    }
}

/// Keeps the last `keep` tokens of a cache entry.
fn trim(kv: KeyValues, keep: i64) -> KeyValues {
    let len = kv.keys.size()[2];
    if len <= keep {
        return kv;
    }
    KeyValues {
        keys: kv.keys.narrow(2, len - keep, keep),
        values: kv.values.narrow(2, len - keep, keep),
    }
}

/// Fixed sinusoidal encodings of positions `0..n` in `width` dimensions,
/// `[n, width]`: even dimensions sin, odd cos, geometric wavelengths.
fn sinusoidal(n: i64, width: i64, device: Device) -> Tensor {
    let positions = Tensor::arange(n, (Kind::Float, device)).unsqueeze(1);
    let pairs = (width + 1) / 2;
    let inv_freq =
        (Tensor::arange(pairs, (Kind::Float, device)) * (-2.0 / width as f64) * ENCODING_BASE.ln())
            .exp();
    let angles = positions * inv_freq.unsqueeze(0);
    Tensor::stack(&[angles.sin(), angles.cos()], 2)
        .reshape([n, 2 * pairs])
        .narrow(1, 0, width)
}
