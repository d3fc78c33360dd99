//! Token reduction by average pooling (PROTOCOL.md section 1): one pooled
//! vector per state, or a small `TxHxW` grid (`2x4x4` for the tubelet-2
//! video encoders, `2x7x7` for VideoMAEv2), accepted when it divides the
//! encoder's grid.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use tch::Tensor;

/// How an encoder's token grid is reduced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TokenSpec {
    /// One vector per state: the mean of every token.
    Pooled,
    /// A `[T, H, W]` grid of averages of equal blocks of tokens.
    Grid([usize; 3]),
}

/// A `--tokens` value that is neither `pooled` nor `TxHxW`, or does not
/// divide the encoder's grid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenSpecError {
    /// Not `pooled` and not three positive integers joined by `x`.
    #[error("the token reduction `{0}` is neither `pooled` nor a grid such as 2x4x4")]
    Malformed(String),
    /// The grid does not divide the encoder's.
    #[error("the token grid {asked} does not divide the encoder's {t}x{h}x{w} token grid", t = .grid[0], h = .grid[1], w = .grid[2])]
    NotDividing {
        /// The grid asked for.
        asked: TokenSpec,
        /// The encoder's grid.
        grid: [usize; 3],
    },
}

impl plannable_core::Classify for TokenSpecError {
    fn is_input_error(&self) -> bool {
        true
    }
}

impl fmt::Display for TokenSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TokenSpec::Pooled => f.write_str("pooled"),
            TokenSpec::Grid([t, h, w]) => write!(f, "{t}x{h}x{w}"),
        }
    }
}

impl FromStr for TokenSpec {
    type Err = TokenSpecError;

    fn from_str(s: &str) -> Result<TokenSpec, TokenSpecError> {
        if s == "pooled" {
            return Ok(TokenSpec::Pooled);
        }
        let dims: Vec<usize> = s
            .split('x')
            .map(|d| d.parse::<usize>().ok().filter(|&d| d > 0))
            .collect::<Option<_>>()
            .ok_or_else(|| TokenSpecError::Malformed(s.to_string()))?;
        match dims.as_slice() {
            [t, h, w] => Ok(TokenSpec::Grid([*t, *h, *w])),
            _ => Err(TokenSpecError::Malformed(s.to_string())),
        }
    }
}

impl TokenSpec {
    /// Tokens per state after reduction.
    pub fn tokens(&self) -> usize {
        match self {
            TokenSpec::Pooled => 1,
            TokenSpec::Grid([t, h, w]) => t * h * w,
        }
    }

    /// Checks that the reduction fits an encoder grid.
    pub fn check(&self, grid: [usize; 3]) -> Result<(), TokenSpecError> {
        match self {
            TokenSpec::Pooled => Ok(()),
            TokenSpec::Grid(g) => {
                if g.iter().zip(&grid).all(|(a, b)| b % a == 0) {
                    Ok(())
                } else {
                    Err(TokenSpecError::NotDividing { asked: *self, grid })
                }
            }
        }
    }

    /// Reduces `[B, T, H, W, D]` tokens to `[B, tokens, D]` (grid tokens in
    /// time, row, column order).
    pub fn reduce(&self, tokens: &Tensor) -> Result<Tensor, TokenSpecError> {
        let s = tokens.size();
        let (b, d) = (s[0], s[4]);
        let grid = [s[1] as usize, s[2] as usize, s[3] as usize];
        self.check(grid)?;
        Ok(match self {
            TokenSpec::Pooled => tokens
                .mean_dim(&[1i64, 2, 3][..], false, tch::Kind::Float)
                .view([b, 1, d]),
            TokenSpec::Grid([t, h, w]) => {
                let (t, h, w) = (*t as i64, *h as i64, *w as i64);
                tokens
                    .view(&[b, t, s[1] / t, h, s[2] / h, w, s[3] / w, d][..])
                    .mean_dim(&[2i64, 4, 6][..], false, tch::Kind::Float)
                    .view([b, t * h * w, d])
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_pooled_and_grids_and_refuses_the_rest() {
        assert_eq!("pooled".parse::<TokenSpec>().unwrap(), TokenSpec::Pooled);
        assert_eq!(
            "2x4x4".parse::<TokenSpec>().unwrap(),
            TokenSpec::Grid([2, 4, 4])
        );
        for bad in ["2x4", "0x4x4", "axbxc", "", "2x4x4x1"] {
            assert!(bad.parse::<TokenSpec>().is_err(), "{bad}");
        }
        assert_eq!(TokenSpec::Grid([2, 7, 7]).to_string(), "2x7x7");
    }

    #[test]
    fn a_grid_must_divide_the_encoder_grid() {
        let err = TokenSpec::Grid([3, 3, 3]).check([8, 16, 16]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "the token grid 3x3x3 does not divide the encoder's 8x16x16 token grid"
        );
        assert!(TokenSpec::Grid([2, 4, 4]).check([8, 16, 16]).is_ok());
        assert!(TokenSpec::Grid([2, 7, 7]).check([8, 14, 14]).is_ok());
    }

    #[test]
    fn reduction_averages_blocks_in_order() {
        // [1, 2, 2, 2, 1] tokens with values 0..8 in (t, h, w) order.
        let x = Tensor::arange(8, (tch::Kind::Float, tch::Device::Cpu)).view([1, 2, 2, 2, 1]);
        let pooled = TokenSpec::Pooled.reduce(&x).unwrap();
        assert_eq!(pooled.size(), [1, 1, 1]);
        assert_eq!(pooled.double_value(&[0, 0, 0]), 3.5);
        let grid = TokenSpec::Grid([2, 1, 2]).reduce(&x).unwrap();
        assert_eq!(grid.size(), [1, 4, 1]);
        let v: Vec<f32> = Vec::try_from(grid.flatten(0, -1)).unwrap();
        // t=0: columns w=0 (0, 2) and w=1 (1, 3); t=1: (4, 6), (5, 7).
        assert_eq!(v, vec![1.0, 2.0, 5.0, 6.0]);
        let same = TokenSpec::Grid([2, 2, 2]).reduce(&x).unwrap();
        assert_eq!(
            Vec::<f32>::try_from(same.flatten(0, -1)).unwrap(),
            (0..8).map(|i| i as f32).collect::<Vec<_>>()
        );
    }
}
