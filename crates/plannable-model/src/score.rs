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
    let goal = target
        .reshape([-1, 1, flat.size()[2]])
        .to_kind(Kind::Float)
        .expand_as(&flat);
    match distance {
        Distance::Cosine => 1.0 - Tensor::cosine_similarity(&flat, &goal, 2, 1e-8),
        Distance::SquaredEuclidean => (flat - goal)
            .square()
            .sum_dim_intlist(2, false, Kind::Float),
        Distance::L1 => (flat - goal).abs().mean_dim(2, false, Kind::Float),
    }
}

/// `J` per candidate: the minimum over the `K` imagined steps of
/// [`step_distances`]; `[B]`.
pub fn score(imagined: &Tensor, target: &Tensor, distance: Distance) -> Tensor {
    step_distances(imagined, target, distance).amin(1, false)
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
