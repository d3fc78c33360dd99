//! The predictor's shape: [`PredictorConfig`], saved beside the weights as
//! `config.json`.

use serde::{Deserialize, Serialize};

/// A predictor configuration the model cannot be built from.
#[derive(Debug, thiserror::Error)]
#[error("predictor config: `{field}` {reason}")]
pub struct ConfigError {
    /// The offending key of [`PredictorConfig`].
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl plannable_core::Classify for ConfigError {
    fn is_input_error(&self) -> bool {
        true
    }
}

/// The shape of the action-conditioned predictor (PROTOCOL section 1).
///
/// Every field is a config key; [`PredictorConfig::baseline`] gives the
/// protocol's baseline (width 256, 4 blocks, 4 heads, MLP ratio 4, history of
/// 4 latent states, 8-d action blocks). Capacity variants change `width` and
/// `depth` only.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictorConfig {
    /// Dimension of one visual token of a latent state (the encoder's feature width).
    pub latent_dim: usize,
    /// Visual tokens per latent state: 1 when pooled, 32 for a 2x4x4 grid, 98 for 2x7x7.
    pub tokens_per_state: usize,
    /// Hidden width of the transformer.
    pub width: usize,
    /// Number of transformer blocks.
    pub depth: usize,
    /// Attention heads per block; `width / heads` must be even (rotary time encoding).
    pub heads: usize,
    /// MLP hidden width as a multiple of `width`.
    pub mlp_ratio: usize,
    /// The history: how many latent states (time steps) one attention window spans.
    pub history: usize,
    /// Dimension of one action block (two 4-d env actions: 8).
    pub action_dim: usize,
}

/// The most values the fixed spatial encoding (`tokens_per_state` x
/// `width`) may hold: 16 Mi, 160 times the 98 tokens x 1024 of the largest
/// configuration in use, so that a `config.json` cannot ask for unbounded memory.
pub const MAX_ENCODING_VALUES: usize = 1 << 24;

impl PredictorConfig {
    /// The protocol's baseline predictor for latents of `latent_dim` with
    /// `tokens_per_state` visual tokens per state.
    pub fn baseline(latent_dim: usize, tokens_per_state: usize) -> PredictorConfig {
        PredictorConfig {
            latent_dim,
            tokens_per_state,
            width: 256,
            depth: 4,
            heads: 4,
            mlp_ratio: 4,
            history: 4,
            action_dim: 8,
        }
    }

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.width / self.heads
    }

    /// Tokens per time step: the visual tokens of the state plus one action token.
    pub fn tokens_per_step(&self) -> usize {
        self.tokens_per_state + 1
    }

    /// Checks that a model can be built from this configuration.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("latent_dim", self.latent_dim),
            ("tokens_per_state", self.tokens_per_state),
            ("width", self.width),
            ("depth", self.depth),
            ("heads", self.heads),
            ("mlp_ratio", self.mlp_ratio),
            ("history", self.history),
            ("action_dim", self.action_dim),
        ];
        for (field, value) in positive {
            if value == 0 {
                return Err(ConfigError {
                    field,
                    reason: "must be at least 1".to_string(),
                });
            }
        }
        if !self.width.is_multiple_of(self.heads) || !self.head_dim().is_multiple_of(2) {
            return Err(ConfigError {
                field: "heads",
                reason: format!(
                    "must divide width {} into heads of even width (got {} heads)",
                    self.width, self.heads
                ),
            });
        }
        if self.checked_parameter_count().is_none() {
            return Err(ConfigError {
                field: "width",
                reason: format!(
                    "{} with depth {}, mlp_ratio {} and latent_dim {} makes more parameters than a machine holds",
                    self.width, self.depth, self.mlp_ratio, self.latent_dim
                ),
            });
        }
        match self.tokens_per_state.checked_mul(self.width) {
            Some(n) if n <= MAX_ENCODING_VALUES => {}
            _ => {
                return Err(ConfigError {
                    field: "tokens_per_state",
                    reason: format!(
                        "{} x width {} exceeds the {MAX_ENCODING_VALUES} values of the largest spatial encoding",
                        self.tokens_per_state, self.width
                    ),
                })
            }
        }
        Ok(())
    }

    /// The number of learned parameters, counted analytically (weights and
    /// biases of every linear layer and LayerNorm; the sinusoidal and rotary
    /// encodings are fixed, not learned).
    ///
    /// # Panics
    /// If the count overflows `usize` (a configuration [`validate`](Self::validate) refuses).
    pub fn parameter_count(&self) -> usize {
        self.checked_parameter_count()
            .expect("a validated config counts its parameters")
    }

    /// [`PredictorConfig::parameter_count`], `None` where it overflows `usize`.
    pub fn checked_parameter_count(&self) -> Option<usize> {
        let (w, d, a) = (self.width, self.latent_dim, self.action_dim);
        let hidden = self.mlp_ratio.checked_mul(w)?;
        let linear = |inp: usize, out: usize| inp.checked_mul(out)?.checked_add(out);
        let layer_norm = w.checked_mul(2)?;
        let block = [
            layer_norm,
            linear(w, w.checked_mul(3)?)?,
            linear(w, w)?,
            layer_norm,
            linear(w, hidden)?,
            linear(hidden, w)?,
        ]
        .into_iter()
        .try_fold(0usize, usize::checked_add)?;
        [
            linear(d, w)?,
            linear(a, w)?,
            self.depth.checked_mul(block)?,
            layer_norm,
            linear(w, d)?,
        ]
        .into_iter()
        .try_fold(0usize, usize::checked_add)
    }
}

/// The capacity ladder of PROTOCOL.md section 1: the baseline predictor and
/// five larger ones, named by their parameter count at the protocol's
/// pooled 1024-d latents (other latent sizes change the count a little:
/// `train` prints the real one). `(name, width, depth, heads)`.
pub const SIZE_PRESETS: [(&str, usize, usize, usize); 6] = [
    ("baseline", 256, 4, 4),
    ("13m", 384, 7, 6),
    ("40m", 640, 8, 10),
    ("85m", 768, 12, 12),
    ("165m", 1024, 13, 16),
    ("305m", 1344, 14, 16),
];

/// `(width, depth, heads)` of the size preset `name`.
pub fn size_preset(name: &str) -> Option<(usize, usize, usize)> {
    SIZE_PRESETS
        .iter()
        .find(|(n, ..)| *n == name)
        .map(|&(_, w, d, h)| (w, d, h))
}

#[cfg(test)]
mod size_tests {
    use super::*;

    #[test]
    fn the_size_presets_have_the_parameter_counts_they_are_named_by() {
        for (name, width, depth, heads) in SIZE_PRESETS {
            let cfg = PredictorConfig {
                width,
                depth,
                heads,
                ..PredictorConfig::baseline(1024, 1)
            };
            cfg.validate().unwrap();
            let millions = cfg.parameter_count() as f64 / 1e6;
            let named = match name {
                "baseline" => 3.75,
                n => n.trim_end_matches('m').parse::<f64>().unwrap(),
            };
            assert!(
                (millions / named - 1.0).abs() < 0.06,
                "{name}: {millions:.2}M parameters"
            );
        }
    }
}
