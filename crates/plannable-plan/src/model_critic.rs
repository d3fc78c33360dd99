//! The learned critic (PROTOCOL.md sections 3 and 5): every candidate is
//! imagined by the predictor from the latent history (one KV-cached rollout
//! of the whole population per CEM iteration) and scored by
//! `J = min over k of d(ẑ_{t+k}, g)` against the target latent `g`.

use crate::cem::Critic;
use crate::latent_history::LatentHistory;
use crate::lockstep::Member;
use plannable_core::protocol::BLOCK_DIM;
use plannable_model::{Distance, Predictor};
use std::time::{Duration, Instant};
use tch::{Device, Kind, Tensor};

/// Scores candidates by imagining them with `predictor` from `history`.
pub struct ModelCritic<'a> {
    predictor: &'a Predictor,
    history: &'a LatentHistory,
    target: &'a Tensor,
    distance: Distance,
    /// The lockstep group the candidates are scored with, if any.
    lockstep: Option<&'a Member>,
    /// Wall time spent imagining and scoring (including the device round
    /// trip and, in lockstep, the wait for the other episodes).
    pub elapsed: Duration,
}

impl<'a> ModelCritic<'a> {
    /// A critic aiming at `target` (`[tokens, dim]`) from `history`.
    pub fn new(
        predictor: &'a Predictor,
        history: &'a LatentHistory,
        target: &'a Tensor,
        distance: Distance,
    ) -> Self {
        ModelCritic {
            predictor,
            history,
            target,
            distance,
            lockstep: None,
            elapsed: Duration::ZERO,
        }
    }

    /// Scores through `member`'s lockstep group (one predictor call for the
    /// whole group; the same scores) instead of alone, when given.
    pub fn in_lockstep(mut self, member: Option<&'a Member>) -> Self {
        self.lockstep = member;
        self
    }
}

/// `candidates` laid out `[N, horizon, 8]` as a tensor on `device`.
pub fn candidate_tensor(candidates: &[f32], horizon: usize, device: Device) -> Tensor {
    let n = candidates.len() / (horizon * BLOCK_DIM);
    Tensor::from_slice(candidates)
        .view([n as i64, horizon as i64, BLOCK_DIM as i64])
        .to_device(device)
}

impl Critic for ModelCritic<'_> {
    type Error = tch::TchError;

    fn score(&mut self, candidates: &[f32], horizon: usize) -> Result<Vec<f64>, tch::TchError> {
        let start = Instant::now();
        let blocks = candidate_tensor(candidates, horizon, self.predictor.device());
        let (latents, actions) = self.history.tensors();
        if let Some(member) = self.lockstep {
            let scores = member.score(
                self.predictor,
                (latents, actions),
                &blocks,
                self.target,
                self.distance,
            )?;
            self.elapsed += start.elapsed();
            return Ok(scores.into_iter().map(f64::from).collect());
        }
        let j = tch::no_grad(|| {
            self.predictor
                .rollout_scores((latents, actions), &blocks, self.target, self.distance)
        });
        let scores = Vec::<f32>::try_from(j.to_device(Device::Cpu).to_kind(Kind::Float))?;
        self.elapsed += start.elapsed();
        Ok(scores.into_iter().map(f64::from).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cem::{Cem, CemConfig};
    use plannable_model::{score, Checkpoint, PredictorConfig};
    use rand::SeedableRng;

    fn tiny() -> Checkpoint {
        let cfg = PredictorConfig {
            width: 16,
            depth: 1,
            heads: 2,
            ..PredictorConfig::baseline(6, 2)
        };
        Checkpoint::random_init(cfg, 0, Device::Cpu).unwrap()
    }

    #[test]
    fn scores_are_the_protocol_score_of_the_cached_rollout() {
        let model = tiny();
        let history = LatentHistory::new(&Tensor::randn([2, 6], (Kind::Float, Device::Cpu)), 4);
        let target = Tensor::randn([2, 6], (Kind::Float, Device::Cpu));
        let candidates: Vec<f32> = (0..5 * 3 * BLOCK_DIM)
            .map(|i| ((i as f32) * 0.37).sin())
            .collect();
        let mut critic = ModelCritic::new(&model.predictor, &history, &target, Distance::Cosine);
        let got = critic.score(&candidates, 3).unwrap();
        assert_eq!(got.len(), 5);
        let (z, a) = history.tensors();
        let naive = tch::no_grad(|| {
            model
                .predictor
                .rollout_naive(z, a, &candidate_tensor(&candidates, 3, Device::Cpu))
        });
        let expected: Vec<f32> = Vec::try_from(score(&naive, &target, Distance::Cosine)).unwrap();
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - f64::from(*e)).abs() < 1e-5, "{got:?} vs {expected:?}");
        }
        assert!(
            got.iter().any(|&s| (s - got[0]).abs() > 1e-9),
            "the actions matter"
        );
        assert!(critic.elapsed > Duration::ZERO);
    }

    #[test]
    fn cem_with_the_model_critic_repeats_for_a_seed() {
        let model = tiny();
        let history = LatentHistory::new(&Tensor::ones([2, 6], (Kind::Float, Device::Cpu)), 4);
        let target = Tensor::randn([2, 6], (Kind::Float, Device::Cpu));
        let decide = || {
            let mut critic =
                ModelCritic::new(&model.predictor, &history, &target, Distance::Cosine);
            let cfg = CemConfig {
                candidates: 16,
                elites: 4,
                iterations: 2,
                horizon: 3,
                ..CemConfig::default()
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            Cem::new(cfg).decide(&mut critic, &mut rng).unwrap()
        };
        assert_eq!(decide(), decide());
    }
}
