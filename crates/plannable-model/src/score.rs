//! Scoring imagined futures against a target latent (PROTOCOL.md section 3):
//! `J(a) = min over k in 1..K of d(ẑ_{t+k}(a), g)` with `d = 1 - cos` over
//! the flattened tokens of a state, the squared Euclidean distance, or the
//! mean absolute difference. Lower is better. Shared by the planner's learned critic and the offline range.

pub use plannable_core::distance::Distance;
use tch::{Kind, Tensor};

/// Per-step distances of imagined states to targets: `imagined`
/// `[B, K, N, D]` against `target` `[N, D]` (one target for all) or
/// `[B, N, D]` (one per candidate); returns `[B, K]` in f32.
pub fn step_distances(imagined: &Tensor, target: &Tensor, distance: Distance) -> Tensor {
    let size = imagined.size();
    let (b, k) = (size[0], size[1]);
    let flat = imagined.reshape([b, k, -1]).to_kind(Kind::Float);
    let goal = target.reshape([-1, 1, flat.size()[2]]).to_kind(Kind::Float);
    match distance {
        Distance::Cosine => 1.0 - cosine_similarity(&flat, &goal),
        Distance::SquaredEuclidean => (flat - goal)
            .square()
            .sum_dim_intlist(2, false, Kind::Float),
        Distance::L1 => (flat - goal).abs().mean_dim(2, false, Kind::Float),
    }
}

/// The norms below which [`cosine_similarity`] divides by this instead
/// (libtorch's `cosine_similarity` default).
const COSINE_EPS: f64 = 1e-8;

/// `x·g / (max(|x|, eps) max(|g|, eps))` along the last dimension of `flat`
/// `[B, K, F]` against `goal` `[1 or B, 1, F]`, `[B, K]`: one matrix-vector
/// (or batched) product and one norm per state, nothing of `flat`'s size
/// written (libtorch's `cosine_similarity` normalises both sides into
/// full-size copies first, the goal expanded to every state: several
/// passes over `B x K x F` values, the bulk of a decision's scoring at
/// 2x4x4 tokens).
fn cosine_similarity(flat: &Tensor, goal: &Tensor) -> Tensor {
    let norms = flat
        .norm_scalaropt_dim(2.0, [2], false)
        .clamp_min(COSINE_EPS);
    let goal_norms = goal
        .norm_scalaropt_dim(2.0, [2], false)
        .clamp_min(COSINE_EPS);
    let dots = if goal.size()[0] == 1 {
        flat.matmul(&goal.reshape([-1]))
    } else {
        flat.matmul(&goal.transpose(1, 2)).squeeze_dim(2)
    };
    dots / (norms * goal_norms)
}

/// `J` per candidate: the minimum over the `K` imagined steps of
/// [`step_distances`]; `[B]`.
pub fn score(imagined: &Tensor, target: &Tensor, distance: Distance) -> Tensor {
    step_distances(imagined, target, distance).amin(1, false)
}

/// [`score`] of imagined states handed over step by step, so that a
/// rollout's `K` states need not be held and stacked (at 2x4x4 tokens and
/// 100 candidates a stacked `K = 30` rollout is 393 MB): the running
/// minimum of each step's distances.
pub struct RunningScore<'a> {
    target: &'a Tensor,
    distance: Distance,
    best: Option<Tensor>,
}

impl<'a> RunningScore<'a> {
    /// No steps yet, against `target` (as [`step_distances`] takes it).
    pub fn new(target: &'a Tensor, distance: Distance) -> RunningScore<'a> {
        RunningScore {
            target,
            distance,
            best: None,
        }
    }

    /// Takes the next step's states `[B, N, D]`.
    pub fn push(&mut self, states: &Tensor) {
        let d = step_distances(&states.unsqueeze(1), self.target, self.distance).squeeze_dim(1);
        self.best = Some(match self.best.take() {
            Some(best) => best.minimum(&d),
            None => d,
        });
    }

    /// `J` per candidate, `[B]`.
    ///
    /// # Panics
    /// If no step was pushed.
    pub fn finish(self) -> Tensor {
        self.best.expect("a score of at least one imagined step")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_score_takes_the_closest_step() {
        // Two candidates, K = 2, one token of width 2; target along x.
        let imagined =
            Tensor::from_slice(&[0.0f32, 1.0, 1.0, 1.0, 1.0, 0.0, -1.0, 0.0]).reshape([2, 2, 1, 2]);
        let target = Tensor::from_slice(&[2.0f32, 0.0]).reshape([1, 2]);
        let j: Vec<f32> = Vec::try_from(score(&imagined, &target, Distance::Cosine)).unwrap();
        assert!((j[0] - (1.0 - 1.0 / 2f32.sqrt())).abs() < 1e-6, "{j:?}");
        assert!(j[1].abs() < 1e-6, "{j:?}");
    }

    /// The product-and-norms cosine equals libtorch's `cosine_similarity`
    /// to float rounding, with one target and with one per candidate.
    #[test]
    fn cosine_distance_matches_libtorchs_cosine_similarity() {
        let values = |n: i64, phase: f64| {
            (Tensor::arange(n, (Kind::Float, tch::Device::Cpu)) * 0.37 + phase).sin()
        };
        let imagined = values(3 * 4 * 2 * 50, 0.0).reshape([3, 4, 2, 50]);
        for target in [
            values(100, 1.0).reshape([2, 50]),
            values(300, 2.0).reshape([3, 2, 50]),
        ] {
            let got = step_distances(&imagined, &target, Distance::Cosine);
            let flat = imagined.reshape([3, 4, 100]);
            let goal = target.reshape([-1, 1, 100]).expand_as(&flat);
            let expected = 1.0 - Tensor::cosine_similarity(&flat, &goal, 2, COSINE_EPS);
            assert_eq!(got.size(), vec![3, 4]);
            let diff = (&got - &expected).abs().max().double_value(&[]);
            assert!(diff < 1e-6, "differs by {diff}");
        }
    }

    /// Step by step, the score of the stacked states, for every distance.
    #[test]
    fn a_running_score_equals_the_score_of_the_stacked_steps() {
        let imagined = (Tensor::arange(3 * 4 * 2 * 5, (Kind::Float, tch::Device::Cpu)) * 0.61)
            .sin()
            .reshape([3, 4, 2, 5]);
        let target = (Tensor::arange(10, (Kind::Float, tch::Device::Cpu)) * 0.3)
            .cos()
            .reshape([2, 5]);
        for distance in [Distance::Cosine, Distance::SquaredEuclidean, Distance::L1] {
            let mut running = RunningScore::new(&target, distance);
            for k in 0..4 {
                running.push(&imagined.select(1, k));
            }
            let (got, expected) = (running.finish(), score(&imagined, &target, distance));
            let diff = (&got - &expected).abs().max().double_value(&[]);
            assert!(diff < 1e-6, "{distance:?} differs by {diff}");
        }
    }

    #[test]
    fn squared_euclidean_uses_per_candidate_targets() {
        let imagined = Tensor::from_slice(&[1.0f32, 0.0, 3.0, 4.0]).reshape([2, 1, 1, 2]);
        let target = Tensor::from_slice(&[0.0f32, 0.0, 0.0, 0.0]).reshape([2, 1, 2]);
        let j: Vec<f32> =
            Vec::try_from(score(&imagined, &target, Distance::SquaredEuclidean)).unwrap();
        assert_eq!(j, vec![1.0, 25.0]);
        let j: Vec<f32> = Vec::try_from(score(&imagined, &target, Distance::L1)).unwrap();
        assert_eq!(j, vec![0.5, 3.5], "mean absolute difference");
    }
}
