//! The arithmetic of inference (`--precision` of `encode`, the diagnostics,
//! `plan model` and the benchmarks): float32, or bfloat16 matrix products
//! and attention with the rest in float32. Named here, without tensors, so
//! that the encoders, the predictor, settings and results share one
//! vocabulary; each crate decides what runs in bf16.

use serde::{Deserialize, Serialize};

/// The arithmetic of an encoder's transformer blocks or of the predictor's
/// rollouts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Everything in float32 (the default).
    #[default]
    Fp32,
    /// Matrix products and attention in bfloat16; layer norms, softmax
    /// accumulation, the residual stream and the outputs in float32.
    Bf16,
}

impl Precision {
    /// Both, in the order the command line lists them.
    pub const ALL: [Precision; 2] = [Precision::Fp32, Precision::Bf16];

    /// The name on the command line and in results: `fp32` or `bf16`.
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
        }
    }

    /// `true` for the default, [`Precision::Fp32`] (results that do not name
    /// their precision were measured in it).
    pub fn is_fp32(&self) -> bool {
        *self == Precision::Fp32
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Precision {
    type Err = String;

    /// `fp32` (or `f32`, `float32`) and `bf16` (or `bfloat16`).
    fn from_str(s: &str) -> Result<Precision, String> {
        match s {
            "fp32" | "f32" | "float32" => Ok(Precision::Fp32),
            "bf16" | "bfloat16" => Ok(Precision::Bf16),
            _ => Err(format!("unknown precision `{s}` (fp32 or bf16)")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_name_is_the_serialised_and_parsed_one() {
        for p in Precision::ALL {
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(json, format!("\"{}\"", p.name()));
            assert_eq!(p.name().parse::<Precision>(), Ok(p));
        }
        assert!("fp16".parse::<Precision>().is_err());
    }
}
