//! The distance inside the score `J` (PROTOCOL.md section 3): `1 - cos`
//! over the flattened tokens of a state (the protocol's), the squared
//! Euclidean distance, or the mean absolute difference (V-JEPA 2-AC's
//! energy on layer-normed latents). Named here, without tensors, so that settings and
//! results can say which one was used; `plannable_model::score` computes it.

use serde::{Deserialize, Serialize};

/// The distance between an imagined state and the target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Distance {
    /// `1 - cos` over the flattened state (the protocol's default).
    #[default]
    Cosine,
    /// Squared Euclidean distance over the flattened state.
    #[cfg_attr(feature = "clap", value(alias = "sqeuclidean"))]
    SquaredEuclidean,
    /// Mean absolute difference over the flattened state: the energy V-JEPA
    /// 2-AC plans with (`mpc_utils.py`'s `l1`).
    L1,
}

impl Distance {
    /// The name settings and results give it: `cosine`, `squared-euclidean`
    /// or `l1`.
    pub fn name(self) -> &'static str {
        match self {
            Distance::Cosine => "cosine",
            Distance::SquaredEuclidean => "squared-euclidean",
            Distance::L1 => "l1",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_name_is_the_serialised_one() {
        for d in [Distance::Cosine, Distance::SquaredEuclidean, Distance::L1] {
            let json = serde_json::to_string(&d).unwrap();
            assert_eq!(json, format!("\"{}\"", d.name()));
            assert_eq!(serde_json::from_str::<Distance>(&json).unwrap(), d);
        }
    }

    #[cfg(feature = "clap")]
    #[test]
    fn the_flag_reads_the_name_and_the_short_alias() {
        use clap::ValueEnum;
        for d in [Distance::Cosine, Distance::SquaredEuclidean, Distance::L1] {
            assert_eq!(Distance::from_str(d.name(), false), Ok(d));
        }
        assert_eq!(
            Distance::from_str("sqeuclidean", false),
            Ok(Distance::SquaredEuclidean)
        );
        assert!(Distance::from_str("l2", false).is_err());
    }
}
