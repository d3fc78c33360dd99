//! The exact-dynamics critic (PROTOCOL.md section 5): no encoder, no
//! predictor. Every candidate is rolled out in the real simulator from the
//! current state (one batched branch request per CEM iteration) and scored by
//! the minimum unweighted Euclidean distance of its 7-d states to the target.

use crate::cem::{env_actions, Critic};
use crate::targets::neg_euclidean;
use plannable_core::protocol::{BLOCK_DIM, ENV_STEPS_PER_BLOCK};
use plannable_sim::{Env, SimError, State7};
use std::time::{Duration, Instant};

/// Scores candidates by simulating them in `env`, which is left unchanged.
pub struct SimCritic<'a, E: Env> {
    env: &'a mut E,
    target: State7,
    /// Wall time spent in branch requests (simulation + IPC).
    pub elapsed: Duration,
    /// Of which the worker reported this much as simulation.
    pub simulated: Duration,
}

impl<'a, E: Env> SimCritic<'a, E> {
    /// A critic aiming at `target` from `env`'s current state.
    pub fn new(env: &'a mut E, target: State7) -> Self {
        SimCritic {
            env,
            target,
            elapsed: Duration::ZERO,
            simulated: Duration::ZERO,
        }
    }
}

impl<E: Env> Critic for SimCritic<'_, E> {
    type Error = SimError;

    fn score(&mut self, candidates: &[f32], horizon: usize) -> Result<Vec<f64>, SimError> {
        // [N, K, 8] blocks are [N, 2K, 4] env actions in the same memory order.
        let actions = env_actions(candidates);
        let steps = horizon * ENV_STEPS_PER_BLOCK;
        debug_assert_eq!(candidates.len() % (horizon * BLOCK_DIM), 0);
        let start = Instant::now();
        let out = self.env.branch(&actions, steps, false)?;
        self.elapsed += start.elapsed();
        self.simulated += Duration::from_secs_f64(out.worker_seconds);
        Ok((0..out.candidates)
            .map(|c| min_distance(out.candidate(c), &self.target))
            .collect())
    }
}

/// `min over the trajectory of |state - target|`.
pub fn min_distance(trajectory: &[State7], target: &State7) -> f64 {
    trajectory
        .iter()
        .map(|s| -neg_euclidean(s, target))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_score_is_the_closest_point_of_the_trajectory() {
        let target = [0.0; 7];
        let mut far = [0.0; 7];
        far[0] = 3.0;
        let mut near = [0.0; 7];
        near[1] = 4.0;
        near[2] = 3.0;
        assert_eq!(min_distance(&[far, near, far], &target), 3.0);
        assert_eq!(min_distance(&[near], &target), 5.0);
    }
}
