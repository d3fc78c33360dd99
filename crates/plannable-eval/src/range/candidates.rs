//! The alternatives the expert's actions are ranked against (PROTOCOL.md
//! sections 4 and 7): `M` random `K`-block sequences, standard Gaussian
//! clipped to [-1, 1] per action dimension; perturbations of the expert's own
//! blocks by Gaussian noise of std `sigma` (clipped); corpus-matched Gaussian
//! sequences with the recorded per-dimension mean and std ([`ActionScale`],
//! not clipped); and, for action identification, uniform sequences in
//! [-1, 1] ([`uniform_alternatives`]).
//!
//! Determinism: candidate `i` of a window draws from its own stream, named by
//! the seed, the task, the episode, the window's start and `i`, block after
//! block. The same window therefore gets the same candidates for every
//! checkpoint (the models are compared on paired candidates) and a shorter
//! rollout horizon gets a prefix of a longer one's candidates.

use plannable_core::seeding::rng_for;
use plannable_data::latents::Split;
use tch::Kind;

use crate::episodes::ExpertEpisode;
use plannable_results::diagnostics::range::{ActionScale, Alternatives};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Where a window is, for naming its random streams.
#[derive(Clone, Copy, Debug)]
pub struct WindowKey<'a> {
    /// The task.
    pub task: &'a str,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// The window's start block.
    pub start: usize,
}

/// The per-dimension mean and std of the action blocks of the training-split
/// episodes among `episodes` (the scale `gaussian-matched` alternatives of
/// `model` are drawn with: for a dataset without success labels, every
/// training episode's recorded actions).
pub fn training_action_scale(model: &str, episodes: &[ExpertEpisode]) -> ActionScale {
    let width = episodes.first().map_or(0, ExpertEpisode::block_dim);
    let (mut sum, mut sum_sq, mut blocks) = (vec![0.0f64; width], vec![0.0f64; width], 0usize);
    for ep in episodes.iter().filter(|e| e.split == Split::Train) {
        let values: Vec<f32> =
            Vec::try_from(ep.actions.to_kind(Kind::Float).reshape([-1])).expect("f32 blocks");
        for block in values.chunks_exact(width.max(1)) {
            for ((s, q), &v) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(block) {
                *s += f64::from(v);
                *q += f64::from(v) * f64::from(v);
            }
            blocks += 1;
        }
    }
    let n = blocks.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sum_sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
        .collect();
    ActionScale {
        model: model.to_string(),
        mean,
        std,
        blocks,
    }
}

/// `count` alternatives of `horizon` blocks each, candidate-major
/// `[count, horizon, block_dim]`; `expert` holds the expert's `horizon`
/// blocks (used by [`Alternatives::Perturbed`], and giving the block width);
/// `scale` is required by [`Alternatives::GaussianMatched`].
pub fn alternatives(
    kind: Alternatives,
    scale: Option<&ActionScale>,
    expert: &[f32],
    count: usize,
    horizon: usize,
    seed: u64,
    window: WindowKey,
) -> Vec<f32> {
    assert_eq!(expert.len() % horizon, 0, "expert blocks");
    let block_dim = expert.len() / horizon;
    let matched = match kind {
        Alternatives::GaussianMatched => {
            let s = scale.expect("gaussian-matched alternatives need the action scale");
            assert_eq!(s.mean.len(), block_dim, "action scale width");
            Some(s)
        }
        _ => None,
    };
    per_candidate_streams(
        "range-candidates",
        count,
        horizon * block_dim,
        seed,
        window,
        |rng, v| {
            let noise: f64 = rng.sample(StandardNormal);
            match (kind, matched) {
                (Alternatives::Random, _) => noise.clamp(-1.0, 1.0),
                (Alternatives::Perturbed { sigma }, _) => {
                    (expert[v] as f64 + sigma * noise).clamp(-1.0, 1.0)
                }
                (Alternatives::GaussianMatched, Some(s)) => {
                    let d = v % block_dim;
                    s.mean[d] + s.std[d] * noise
                }
                (Alternatives::GaussianMatched, None) => unreachable!("checked above"),
            }
        },
    )
}

/// `count` sequences of `horizon` blocks of `block_dim` values, uniform in
/// [-1, 1] per action dimension, candidate-major (the alternatives of action
/// identification, PROTOCOL.md section 4). Seeded per window and candidate
/// like [`alternatives`], on streams of their own.
pub fn uniform_alternatives(
    count: usize,
    horizon: usize,
    block_dim: usize,
    seed: u64,
    window: WindowKey,
) -> Vec<f32> {
    per_candidate_streams(
        "uniform-candidates",
        count,
        horizon * block_dim,
        seed,
        window,
        |rng, _| rng.random_range(-1.0..=1.0),
    )
}

/// Draws `count` candidates of `values` values each, candidate `i` from the
/// stream named by `stream`, the seed, the window and `i`; `value(rng, v)`
/// gives the candidate's `v`-th value (block-major within the candidate).
fn per_candidate_streams(
    stream: &str,
    count: usize,
    values: usize,
    seed: u64,
    window: WindowKey,
    mut value: impl FnMut(&mut ChaCha8Rng, usize) -> f64,
) -> Vec<f32> {
    let (episode, start) = (window.episode_index.to_string(), window.start.to_string());
    let mut out = Vec::with_capacity(count * values);
    for i in 0..count {
        let index = i.to_string();
        let mut rng = rng_for(seed, &[stream, window.task, &episode, &start, &index]);
        for v in 0..values {
            out.push(value(&mut rng, v) as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLOCK_DIM: usize = plannable_core::protocol::BLOCK_DIM;

    fn key(start: usize) -> WindowKey<'static> {
        WindowKey {
            task: "reach",
            episode_index: 3,
            start,
        }
    }

    #[test]
    fn sampling_is_deterministic_and_clipped() {
        let expert = vec![0.0; 5 * BLOCK_DIM];
        let a = alternatives(Alternatives::Random, None, &expert, 100, 5, 7, key(4));
        assert_eq!(
            a,
            alternatives(Alternatives::Random, None, &expert, 100, 5, 7, key(4))
        );
        assert_ne!(
            a,
            alternatives(Alternatives::Random, None, &expert, 100, 5, 8, key(4))
        );
        assert_ne!(
            a,
            alternatives(Alternatives::Random, None, &expert, 100, 5, 7, key(5))
        );
        assert!(a.iter().all(|v| (-1.0..=1.0).contains(v)));
        // Clipping happens: about 32% of standard normal draws fall outside [-1, 1].
        let clipped = a.iter().filter(|v| v.abs() == 1.0).count() as f64 / a.len() as f64;
        assert!((0.25..0.4).contains(&clipped), "{clipped}");
    }

    #[test]
    fn a_shorter_horizon_gets_a_prefix_of_each_candidate() {
        let long = alternatives(
            Alternatives::Random,
            None,
            &[0.0; 10 * BLOCK_DIM],
            3,
            10,
            1,
            key(4),
        );
        let short = alternatives(
            Alternatives::Random,
            None,
            &[0.0; 5 * BLOCK_DIM],
            3,
            5,
            1,
            key(4),
        );
        for i in 0..3 {
            assert_eq!(
                short[i * 5 * BLOCK_DIM..(i + 1) * 5 * BLOCK_DIM],
                long[i * 10 * BLOCK_DIM..i * 10 * BLOCK_DIM + 5 * BLOCK_DIM]
            );
        }
    }

    #[test]
    fn perturbations_stay_near_the_expert() {
        let expert: Vec<f32> = (0..5 * BLOCK_DIM)
            .map(|i| (i % 3) as f32 * 0.3 - 0.3)
            .collect();
        let p = alternatives(
            Alternatives::Perturbed { sigma: 0.1 },
            None,
            &expert,
            50,
            5,
            1,
            key(4),
        );
        let mean_abs: f64 = p
            .iter()
            .zip(expert.iter().cycle())
            .map(|(a, e)| (a - e).abs() as f64)
            .sum::<f64>()
            / p.len() as f64;
        // E|N(0, 0.1)| = 0.08.
        assert!((0.06..0.1).contains(&mean_abs), "{mean_abs}");
    }

    #[test]
    fn uniform_alternatives_are_deterministic_uniform_and_prefix_stable() {
        let a = uniform_alternatives(15, 10, BLOCK_DIM, 0, key(4));
        assert_eq!(a.len(), 15 * 10 * BLOCK_DIM);
        assert_eq!(a, uniform_alternatives(15, 10, BLOCK_DIM, 0, key(4)));
        assert_ne!(a, uniform_alternatives(15, 10, BLOCK_DIM, 1, key(4)));
        assert_ne!(a, uniform_alternatives(15, 10, BLOCK_DIM, 0, key(5)));
        assert!(a.iter().all(|v| (-1.0..=1.0).contains(v)));
        // Uniform, not clipped Gaussian: no mass piles up at the bounds, the
        // mean is near 0 and the variance near 1/3.
        assert!(a.iter().filter(|v| v.abs() == 1.0).count() < 2);
        let n = a.len() as f64;
        let mean = a.iter().map(|v| *v as f64).sum::<f64>() / n;
        let var = a.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
        assert!(
            mean.abs() < 0.05 && (var - 1.0 / 3.0).abs() < 0.03,
            "{mean} {var}"
        );
        // A shorter rollout horizon gets a prefix of every candidate.
        let short = uniform_alternatives(15, 5, BLOCK_DIM, 0, key(4));
        for i in 0..15 {
            assert_eq!(
                short[i * 5 * BLOCK_DIM..(i + 1) * 5 * BLOCK_DIM],
                a[i * 10 * BLOCK_DIM..i * 10 * BLOCK_DIM + 5 * BLOCK_DIM]
            );
        }
    }

    #[test]
    fn gaussian_matched_alternatives_follow_the_recorded_scale_unclipped() {
        // Two dimensions of very different scale, as Bridge's position deltas
        // (centimetres) beside its gripper (0 or 1).
        let scale = ActionScale {
            model: "m".into(),
            mean: vec![0.01, 0.5],
            std: vec![0.02, 0.5],
            blocks: 10,
        };
        let expert = vec![0.0; 5 * 2];
        let draw = |seed| {
            alternatives(
                Alternatives::GaussianMatched,
                Some(&scale),
                &expert,
                400,
                5,
                seed,
                key(4),
            )
        };
        let a = draw(3);
        assert_eq!(a, draw(3));
        assert_ne!(a, draw(4));
        for d in 0..2 {
            let column: Vec<f64> = a.iter().skip(d).step_by(2).map(|v| *v as f64).collect();
            let n = column.len() as f64;
            let mean = column.iter().sum::<f64>() / n;
            let std = (column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            assert!(
                (mean - scale.mean[d]).abs() < 0.1 * scale.std[d] + 1e-3,
                "{d}: {mean}"
            );
            assert!((std / scale.std[d] - 1.0).abs() < 0.1, "{d}: {std}");
        }
        // Not clipped: the gripper dimension leaves [0, 1] and position deltas
        // stay small (a clipped standard Gaussian would not).
        assert!(a.iter().skip(1).step_by(2).any(|v| *v > 1.0 || *v < -0.5));
        assert!(a.iter().step_by(2).all(|v| v.abs() < 0.2));
    }
}
