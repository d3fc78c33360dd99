//! The cross-entropy method of PROTOCOL.md section 5, shared by every planner.
//!
//! A candidate is `K` action blocks (control steps) of [`BLOCK_DIM`] values.
//! The first iteration samples from a Gaussian with std 1 around the mean
//! (zero at an episode's first control step, afterwards the previous solution
//! shifted forward one block with zeros appended: the warm start), clipped to
//! [-1, 1]. The elites' mean and std define the next iteration's Gaussian.
//! After the last iteration the first block of the final mean is executed.

use plannable_core::protocol::BLOCK_DIM;
use plannable_core::InvalidSetting;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// CEM settings; the protocol's defaults in [`CemConfig::default`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CemConfig {
    /// Candidates sampled per iteration.
    pub candidates: usize,
    /// Lowest-scoring candidates that define the next distribution.
    pub elites: usize,
    /// Iterations per decision.
    pub iterations: usize,
    /// Rollout horizon `K`: blocks per candidate.
    pub horizon: usize,
    /// Std of the first iteration's Gaussian.
    pub init_std: f32,
    /// Start each decision from the previous solution shifted one block.
    pub warm_start: bool,
}

impl Default for CemConfig {
    fn default() -> Self {
        CemConfig {
            candidates: 100,
            elites: 10,
            iterations: 3,
            horizon: 5,
            init_std: 1.0,
            warm_start: true,
        }
    }
}

impl CemConfig {
    /// The search budget as the protocol writes it: candidates x rollout
    /// steps x iterations, e.g. `100x5x3`.
    pub fn budget(&self) -> String {
        format!("{}x{}x{}", self.candidates, self.horizon, self.iterations)
    }

    /// Checks that the settings make a search; the error names the setting.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        for (setting, value) in [
            ("candidates", self.candidates),
            ("iterations", self.iterations),
            ("horizon", self.horizon),
        ] {
            if value == 0 {
                return Err(InvalidSetting::new(setting, "must be at least 1"));
            }
        }
        if self.elites == 0 || self.elites > self.candidates {
            return Err(InvalidSetting::new(
                "elites",
                format!(
                    "{} must be between 1 and the candidates ({})",
                    self.elites, self.candidates
                ),
            ));
        }
        if self.init_std.is_nan() || self.init_std <= 0.0 {
            return Err(InvalidSetting::new(
                "init_std",
                format!("{} must be positive", self.init_std),
            ));
        }
        Ok(())
    }
}

/// Anything that scores a batch of candidate block sequences against its
/// target: lower is better.
pub trait Critic {
    /// The critic's error.
    type Error;

    /// Scores `candidates.len() / (horizon * BLOCK_DIM)` candidates laid out
    /// candidate-major as `[N, horizon, BLOCK_DIM]`.
    fn score(&mut self, candidates: &[f32], horizon: usize) -> Result<Vec<f64>, Self::Error>;
}

/// What one decision chose.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The block to execute: the first block of the final mean.
    pub block: [f32; BLOCK_DIM],
    /// The final mean, `horizon` blocks.
    pub mean: Vec<f32>,
    /// The best score seen in the last iteration.
    pub best_score: f64,
    /// With selection, the index of the chosen proposal.
    pub proposal: Option<usize>,
}

/// A CEM planner that remembers its previous solution for the warm start.
#[derive(Clone, Debug)]
pub struct Cem {
    config: CemConfig,
    mean: Vec<f32>,
    bookkeeping: Duration,
}

impl Cem {
    /// A planner at the start of an episode (zero mean).
    pub fn new(config: CemConfig) -> Cem {
        let mean = vec![0.0; config.horizon * BLOCK_DIM];
        Cem {
            config,
            mean,
            bookkeeping: Duration::ZERO,
        }
    }

    /// The settings.
    pub fn config(&self) -> &CemConfig {
        &self.config
    }

    /// The mean the next decision starts from.
    pub fn initial_mean(&self) -> &[f32] {
        &self.mean
    }

    /// Wall time spent so far in the search itself (sampling, elite
    /// selection, moments), i.e. every decision's time outside the critic.
    pub fn bookkeeping(&self) -> Duration {
        self.bookkeeping
    }

    /// Runs the iterations against `critic` and returns the decision; the
    /// next decision starts from its mean shifted one block (when warm
    /// starting) or from zero.
    pub fn decide<C: Critic>(
        &mut self,
        critic: &mut C,
        rng: &mut impl Rng,
    ) -> Result<Decision, C::Error> {
        let start = Instant::now();
        let mut in_critic = Duration::ZERO;
        let cfg = &self.config;
        let dim = cfg.horizon * BLOCK_DIM;
        let mut mean = self.mean.clone();
        let mut std = vec![cfg.init_std; dim];
        let mut samples = vec![0.0f32; cfg.candidates * dim];
        let mut best_score = f64::INFINITY;
        for _ in 0..cfg.iterations {
            for (i, x) in samples.iter_mut().enumerate() {
                let d = i % dim;
                let z: f32 = StandardNormal.sample(rng);
                *x = (mean[d] + std[d] * z).clamp(-1.0, 1.0);
            }
            let scored = Instant::now();
            let scores = critic.score(&samples, cfg.horizon)?;
            in_critic += scored.elapsed();
            assert_eq!(
                scores.len(),
                cfg.candidates,
                "critic returned a score per candidate"
            );
            let elites = lowest(&scores, cfg.elites);
            best_score = scores[elites[0]];
            (mean, std) = elite_moments(&samples, &elites, dim);
        }
        let block: [f32; BLOCK_DIM] = mean[..BLOCK_DIM].try_into().expect("one block");
        self.mean = if cfg.warm_start {
            shift_one_block(&mean)
        } else {
            vec![0.0; dim]
        };
        self.bookkeeping += start.elapsed().saturating_sub(in_critic);
        Ok(Decision {
            block,
            mean,
            best_score,
            proposal: None,
        })
    }
}

/// Blocks (or whole candidates) as the env actions they are made of: every
/// 4 consecutive values are one action, in order.
pub fn env_actions(blocks: &[f32]) -> Vec<plannable_sim::Action> {
    blocks
        .chunks_exact(plannable_core::protocol::ACTION_DIM)
        .map(|a| a.try_into().expect("4 values"))
        .collect()
}

/// The warm start: drop the first block, append a zero block.
pub fn shift_one_block(mean: &[f32]) -> Vec<f32> {
    let mut shifted = mean[BLOCK_DIM..].to_vec();
    shifted.extend([0.0; BLOCK_DIM]);
    shifted
}

/// Indices of the `k` lowest scores, lowest first (ties by index; NaN last).
fn lowest(scores: &[f64], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)));
    idx.truncate(k);
    idx
}

/// Per-dimension mean and (population) std of the elite candidates.
fn elite_moments(samples: &[f32], elites: &[usize], dim: usize) -> (Vec<f32>, Vec<f32>) {
    let n = elites.len() as f64;
    let mut mean = vec![0.0f64; dim];
    for &e in elites {
        for (m, x) in mean.iter_mut().zip(&samples[e * dim..(e + 1) * dim]) {
            *m += f64::from(*x) / n;
        }
    }
    let mut var = vec![0.0f64; dim];
    for &e in elites {
        for ((v, x), m) in var
            .iter_mut()
            .zip(&samples[e * dim..(e + 1) * dim])
            .zip(&mean)
        {
            *v += (f64::from(*x) - m).powi(2) / n;
        }
    }
    (
        mean.iter().map(|&m| m as f32).collect(),
        var.iter().map(|&v| v.sqrt() as f32).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::convert::Infallible;

    /// A quadratic bowl with its minimum at `optimum` (inside [-1, 1]).
    struct Bowl {
        optimum: Vec<f32>,
        calls: usize,
    }

    impl Critic for Bowl {
        type Error = Infallible;
        fn score(&mut self, c: &[f32], horizon: usize) -> Result<Vec<f64>, Infallible> {
            self.calls += 1;
            let dim = horizon * BLOCK_DIM;
            Ok(c.chunks_exact(dim)
                .map(|x| {
                    x.iter()
                        .zip(&self.optimum)
                        .map(|(a, b)| f64::from(a - b).powi(2))
                        .sum()
                })
                .collect())
        }
    }

    fn bowl(horizon: usize) -> Bowl {
        let optimum = (0..horizon * BLOCK_DIM)
            .map(|i| ((i as f32) * 0.7).sin() * 0.8)
            .collect();
        Bowl { optimum, calls: 0 }
    }

    #[test]
    fn converges_to_the_optimum_of_a_quadratic_bowl() {
        let cfg = CemConfig {
            candidates: 200,
            elites: 20,
            iterations: 12,
            horizon: 3,
            ..CemConfig::default()
        };
        let mut critic = bowl(3);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let d = Cem::new(cfg).decide(&mut critic, &mut rng).unwrap();
        assert_eq!(critic.calls, 12, "one critic call per iteration");
        let err: f32 = d
            .mean
            .iter()
            .zip(&critic.optimum)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.05, "max error {err}");
        assert!(d.best_score < 0.05, "{}", d.best_score);
        assert_eq!(&d.block[..], &d.mean[..BLOCK_DIM]);
    }

    #[test]
    fn more_iterations_do_better_on_average() {
        let score = |iterations| {
            let cfg = CemConfig {
                iterations,
                ..CemConfig::default()
            };
            (0..5u64)
                .map(|s| {
                    let mut rng = ChaCha8Rng::seed_from_u64(s);
                    Cem::new(cfg.clone())
                        .decide(&mut bowl(5), &mut rng)
                        .unwrap()
                        .best_score
                })
                .sum::<f64>()
        };
        assert!(score(6) < score(1));
    }

    #[test]
    fn warm_start_shifts_the_solution_one_block_and_appends_zeros() {
        let cfg = CemConfig::default();
        let mut cem = Cem::new(cfg.clone());
        assert!(
            cem.initial_mean().iter().all(|&m| m == 0.0),
            "zero at the first step"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = cem.decide(&mut bowl(cfg.horizon), &mut rng).unwrap();
        let next = cem.initial_mean();
        assert_eq!(next.len(), cfg.horizon * BLOCK_DIM);
        assert_eq!(&next[..(cfg.horizon - 1) * BLOCK_DIM], &d.mean[BLOCK_DIM..]);
        assert!(next[(cfg.horizon - 1) * BLOCK_DIM..]
            .iter()
            .all(|&m| m == 0.0));

        let mut cold = Cem::new(CemConfig {
            warm_start: false,
            ..cfg
        });
        cold.decide(&mut bowl(5), &mut rng).unwrap();
        assert!(cold.initial_mean().iter().all(|&m| m == 0.0));
    }

    #[test]
    fn samples_are_clipped_and_the_same_seed_decides_the_same() {
        struct Recorder(Vec<f32>);
        impl Critic for Recorder {
            type Error = Infallible;
            fn score(&mut self, c: &[f32], horizon: usize) -> Result<Vec<f64>, Infallible> {
                self.0.extend_from_slice(c);
                Ok(c.chunks_exact(horizon * BLOCK_DIM)
                    .map(|x| f64::from(x[0]))
                    .collect())
            }
        }
        let run = |seed| {
            let mut rec = Recorder(Vec::new());
            let d = Cem::new(CemConfig::default())
                .decide(&mut rec, &mut ChaCha8Rng::seed_from_u64(seed))
                .unwrap();
            (d, rec.0)
        };
        let (d1, s1) = run(3);
        let (d2, s2) = run(3);
        assert_eq!(d1, d2);
        assert_eq!(s1, s2);
        assert!(s1.iter().all(|x| (-1.0..=1.0).contains(x)));
        assert!(
            s1.iter().any(|&x| x == -1.0 || x == 1.0),
            "std 1 must hit the clip"
        );
        assert!(d1.block[0] < -0.5, "the critic prefers a low first value");
        assert_ne!(run(4).1, s1);
    }

    #[test]
    fn bookkeeping_leaves_out_the_critics_time() {
        struct Slow(Bowl);
        impl Critic for Slow {
            type Error = Infallible;
            fn score(&mut self, c: &[f32], horizon: usize) -> Result<Vec<f64>, Infallible> {
                std::thread::sleep(Duration::from_millis(40));
                self.0.score(c, horizon)
            }
        }
        let mut cem = Cem::new(CemConfig {
            iterations: 2,
            ..CemConfig::default()
        });
        let start = Instant::now();
        cem.decide(&mut Slow(bowl(5)), &mut ChaCha8Rng::seed_from_u64(0))
            .unwrap();
        let total = start.elapsed();
        assert!(cem.bookkeeping() > Duration::ZERO);
        assert!(
            cem.bookkeeping() + Duration::from_millis(80) <= total,
            "{:?} of {total:?}",
            cem.bookkeeping()
        );
    }

    #[test]
    fn budget_and_validation_name_the_flags() {
        assert_eq!(CemConfig::default().budget(), "100x5x3");
        let bad = CemConfig {
            elites: 200,
            ..CemConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().setting, "elites");
        assert!(CemConfig::default().validate().is_ok());
    }
}
