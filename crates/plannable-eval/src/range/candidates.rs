//! The alternatives the expert's actions are ranked against (PROTOCOL.md
//! section 4): `M` random `K`-block sequences, standard Gaussian clipped to
//! [-1, 1] per action dimension, or perturbations of the expert's own blocks
//! by Gaussian noise of std `sigma` (clipped); and, for action
//! identification, uniform sequences in [-1, 1] ([`uniform_alternatives`]).
//!
//! Determinism: candidate `i` of a window draws from its own stream, named by
//! the seed, the task, the episode, the window's start and `i`, block after
//! block. The same window therefore gets the same candidates for every
//! checkpoint (the models are compared on paired candidates) and a shorter
//! rollout horizon gets a prefix of a longer one's candidates.

use plannable_core::protocol::BLOCK_DIM;
use plannable_core::seeding::rng_for;
use plannable_results::diagnostics::range::Alternatives;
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

/// `count` alternatives of `horizon` blocks each, candidate-major
/// `[count, horizon, 8]`; `expert` holds the expert's `horizon` blocks
/// (used by [`Alternatives::Perturbed`]).
pub fn alternatives(
    kind: Alternatives,
    expert: &[f32],
    count: usize,
    horizon: usize,
    seed: u64,
    window: WindowKey,
) -> Vec<f32> {
    assert_eq!(expert.len(), horizon * BLOCK_DIM, "expert blocks");
    per_candidate_streams(
        "range-candidates",
        count,
        horizon,
        seed,
        window,
        |rng, v| {
            let noise: f64 = rng.sample(StandardNormal);
            let value = match kind {
                Alternatives::Random => noise,
                Alternatives::Perturbed { sigma } => expert[v] as f64 + sigma * noise,
            };
            value.clamp(-1.0, 1.0)
        },
    )
}

/// `count` sequences of `horizon` blocks, uniform in [-1, 1] per action
/// dimension, candidate-major `[count, horizon, 8]` (the alternatives of
/// action identification, PROTOCOL.md section 4). Seeded per window and
/// candidate like [`alternatives`], on streams of their own.
pub fn uniform_alternatives(
    count: usize,
    horizon: usize,
    seed: u64,
    window: WindowKey,
) -> Vec<f32> {
    per_candidate_streams(
        "uniform-candidates",
        count,
        horizon,
        seed,
        window,
        |rng, _| rng.random_range(-1.0..=1.0),
    )
}

/// Draws `count` candidates of `horizon` blocks, candidate `i` from the
/// stream named by `stream`, the seed, the window and `i`; `value(rng, v)`
/// gives the candidate's `v`-th value (block-major within the candidate).
fn per_candidate_streams(
    stream: &str,
    count: usize,
    horizon: usize,
    seed: u64,
    window: WindowKey,
    mut value: impl FnMut(&mut ChaCha8Rng, usize) -> f64,
) -> Vec<f32> {
    let (episode, start) = (window.episode_index.to_string(), window.start.to_string());
    let mut out = Vec::with_capacity(count * horizon * BLOCK_DIM);
    for i in 0..count {
        let index = i.to_string();
        let mut rng = rng_for(seed, &[stream, window.task, &episode, &start, &index]);
        for v in 0..horizon * BLOCK_DIM {
            out.push(value(&mut rng, v) as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let a = alternatives(Alternatives::Random, &expert, 100, 5, 7, key(4));
        assert_eq!(
            a,
            alternatives(Alternatives::Random, &expert, 100, 5, 7, key(4))
        );
        assert_ne!(
            a,
            alternatives(Alternatives::Random, &expert, 100, 5, 8, key(4))
        );
        assert_ne!(
            a,
            alternatives(Alternatives::Random, &expert, 100, 5, 7, key(5))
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
            &[0.0; 10 * BLOCK_DIM],
            3,
            10,
            1,
            key(4),
        );
        let short = alternatives(Alternatives::Random, &[0.0; 5 * BLOCK_DIM], 3, 5, 1, key(4));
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
        let a = uniform_alternatives(15, 10, 0, key(4));
        assert_eq!(a.len(), 15 * 10 * BLOCK_DIM);
        assert_eq!(a, uniform_alternatives(15, 10, 0, key(4)));
        assert_ne!(a, uniform_alternatives(15, 10, 1, key(4)));
        assert_ne!(a, uniform_alternatives(15, 10, 0, key(5)));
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
        let short = uniform_alternatives(15, 5, 0, key(4));
        for i in 0..15 {
            assert_eq!(
                short[i * 5 * BLOCK_DIM..(i + 1) * 5 * BLOCK_DIM],
                a[i * 10 * BLOCK_DIM..i * 10 * BLOCK_DIM + 5 * BLOCK_DIM]
            );
        }
    }
}
