//! The transitions the probe measures and the baselines that need no model
//! (PROTOCOL.md section 4, "Prediction error").
//!
//! A transition starts at state `t` of a validation episode of `n` blocks
//! and looks `L` blocks ahead: it needs the recorded blocks `t .. t + L - 1`
//! (`t + L <= n`), the models' history and the previous state for the
//! constant-velocity baseline (`t >= first_start`), and the object must move
//! more than the displacement threshold between `t` and `t + L`.
//!
//! Baselines, each against the real object position `p_{t+L}`:
//! no-motion predicts `p_t`; constant velocity `p_t + L (p_t - p_{t-1})`;
//! predict-the-mean the mean object position of the decoder's training rows.

use super::rows::object_position;

/// One measured transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// The start state `t`.
    pub start: usize,
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// `|p_{t+L} - p_t|` in mm.
    pub displacement_mm: f64,
}

/// Euclidean distance in mm between two positions in metres.
pub fn distance_mm(a: [f64; 3], b: [f64; 3]) -> f64 {
    1000.0
        * a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
}

/// The transitions of an episode of `n` blocks with row-major `[n + 1, 7]`
/// `state`, from `first_start` on, for each lookahead, whose object moves
/// more than `min_displacement_mm`; ordered by start, then lookahead.
pub fn transitions(
    state: &[f32],
    n: usize,
    first_start: usize,
    lookaheads: &[usize],
    min_displacement_mm: f64,
) -> Vec<Transition> {
    let mut out = Vec::new();
    for start in first_start..n {
        let p = object_position(state, start);
        for &lookahead in lookaheads.iter().filter(|&&l| start + l <= n) {
            let displacement_mm = distance_mm(object_position(state, start + lookahead), p);
            if displacement_mm > min_displacement_mm {
                out.push(Transition {
                    start,
                    lookahead,
                    displacement_mm,
                });
            }
        }
    }
    out
}

/// The errors (mm) of the baselines that need no model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaselineErrors {
    /// Predicting `p_t`.
    pub no_motion_mm: f64,
    /// Predicting `p_t + L (p_t - p_{t-1})`.
    pub constant_velocity_mm: f64,
    /// Predicting the training mean position.
    pub training_mean_mm: f64,
}

/// The baselines' errors on transition `tr` (which needs `tr.start >= 1`).
pub fn baseline_errors(state: &[f32], tr: Transition, training_mean: [f64; 3]) -> BaselineErrors {
    let (t, l) = (tr.start, tr.lookahead);
    let (now, before) = (object_position(state, t), object_position(state, t - 1));
    let truth = object_position(state, t + l);
    let velocity = [0, 1, 2].map(|i| now[i] + l as f64 * (now[i] - before[i]));
    BaselineErrors {
        no_motion_mm: distance_mm(now, truth),
        constant_velocity_mm: distance_mm(velocity, truth),
        training_mean_mm: distance_mm(training_mean, truth),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_core::protocol::STATE_DIM;

    /// States whose object moves `step` metres along x per state.
    fn moving(states: usize, step: f32) -> Vec<f32> {
        (0..states)
            .flat_map(|s| {
                let mut row = [0.0f32; STATE_DIM];
                row[4] = step * s as f32;
                row[6] = 0.1;
                row
            })
            .collect()
    }

    #[test]
    fn transitions_need_the_blocks_and_the_displacement() {
        // 2 mm per state: L = 1, 2 move at most 4 mm, L = 3 moves 6 mm.
        let state = moving(11, 0.002);
        let tr = transitions(&state, 10, 3, &[1, 2, 3], 5.0);
        assert!(tr.iter().all(|t| t.lookahead == 3));
        // Starts 3..=7 (t + 3 <= 10).
        assert_eq!(
            tr.iter().map(|t| t.start).collect::<Vec<_>>(),
            vec![3, 4, 5, 6, 7]
        );
        assert!((tr[0].displacement_mm - 6.0).abs() < 1e-3);
        // Strictly more than the threshold.
        assert!(transitions(&state, 10, 3, &[1, 2, 3], 6.1).is_empty());
    }

    #[test]
    fn baselines_on_constant_velocity_motion() {
        let state = moving(21, 0.004);
        let tr = Transition {
            start: 5,
            lookahead: 10,
            displacement_mm: 40.0,
        };
        let b = baseline_errors(&state, tr, [0.0, 0.0, 0.1]);
        assert!((b.no_motion_mm - 40.0).abs() < 1e-3, "{b:?}");
        assert!(b.constant_velocity_mm < 1e-3, "{b:?}");
        // The truth is at x = 60 mm.
        assert!((b.training_mean_mm - 60.0).abs() < 1e-3, "{b:?}");
    }
}
