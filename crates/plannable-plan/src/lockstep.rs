//! Lockstep batching (`plannable plan model --lockstep M`): the CEM
//! candidates of several episodes go through one predictor call.
//!
//! The `M` episodes of a [`LockstepGroup`] run on their own worker threads
//! (each with its simulator, encoder and predictor copy, as without
//! lockstep); each episode joins the group as a [`Member`] once its planner
//! starts and leaves it when the episode ends. A [`ModelCritic`] of a member
//! does not roll out on its own: it hands its request (history, candidates,
//! target) to the group and waits. When every member of the group has a
//! request pending, the thread whose request completed the set (or any
//! waiting one) runs them all as one [`Predictor::rollout_grouped`] — each
//! history once, then all `sum N_i` candidates together at every imagined
//! step — scores each episode's rows against its own target exactly as
//! [`ModelCritic`] alone does, and hands every member its scores.
//!
//! Results are those of planning each episode alone: the rows of a batched
//! rollout are the rows of the rollout alone (libtorch's fp32 CPU kernels
//! compute a row independently of the others; the test
//! `batched_scores_are_bit_identical_to_one_episode_at_a_time` checks it
//! bit for bit), and the score of an episode runs on its own slice.
//! Only the predictor's rollouts of CEM candidates are batched: the encoder
//! and the one-candidate imagined steps between observations stay per
//! episode.
//!
//! [`ModelCritic`]: crate::model_critic::ModelCritic

use plannable_model::{score, Distance, Predictor};
use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use tch::{Device, Kind, TchError, Tensor};

/// One episode's scoring request.
struct Request {
    ticket: u64,
    /// `[1, H, N, D]`.
    latents: Tensor,
    /// `[1, H - 1, A]`.
    actions: Tensor,
    /// `[n, K, A]`.
    candidates: Tensor,
    /// `[N, D]` (or whatever [`score`] takes for one episode).
    target: Tensor,
    distance: Distance,
}

#[derive(Default)]
struct GroupState {
    /// Episodes in the group now.
    members: usize,
    pending: Vec<Request>,
    done: HashMap<u64, Result<Vec<f32>, String>>,
    next_ticket: u64,
    /// A batch is being computed (its requests left `pending`).
    running: bool,
    /// Predictor calls made and requests they served.
    calls: u64,
    requests: u64,
}

/// Episodes whose candidates are scored together (see the module docs).
#[derive(Default)]
pub struct LockstepGroup {
    state: Mutex<GroupState>,
    wake: Condvar,
}

/// Counts of a group's batching.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LockstepStats {
    /// Predictor calls (batches) run.
    pub calls: u64,
    /// Scoring requests they served (one per episode per CEM iteration).
    pub requests: u64,
}

impl LockstepGroup {
    /// An empty group.
    pub fn new() -> Arc<LockstepGroup> {
        Arc::new(LockstepGroup::default())
    }

    fn lock(&self) -> MutexGuard<'_, GroupState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Joins the group: until the [`Member`] is dropped, every batch waits
    /// for its request.
    pub fn join(self: &Arc<Self>) -> Member {
        self.lock().members += 1;
        Member {
            group: Arc::clone(self),
        }
    }

    /// Batches run so far and the requests they served.
    pub fn stats(&self) -> LockstepStats {
        let s = self.lock();
        LockstepStats {
            calls: s.calls,
            requests: s.requests,
        }
    }
}

/// One episode's membership of a [`LockstepGroup`]; leaves on drop.
pub struct Member {
    group: Arc<LockstepGroup>,
}

impl Drop for Member {
    fn drop(&mut self) {
        let mut s = self.group.lock();
        s.members -= 1;
        drop(s);
        // The others may now all be waiting: one of them runs the batch.
        self.group.wake.notify_all();
    }
}

impl Member {
    /// The scores `J` of `candidates` (`[n, K, A]`) imagined from the
    /// history `latents` `[1, H, N, D]`, `actions` `[1, H - 1, A]` against
    /// `target`, computed in one predictor call with the other members'
    /// pending requests; `predictor` must be a copy of theirs (it runs the
    /// batch if this thread is the one to run it).
    pub fn score(
        &self,
        predictor: &Predictor,
        (latents, actions): (&Tensor, &Tensor),
        candidates: &Tensor,
        target: &Tensor,
        distance: Distance,
    ) -> Result<Vec<f32>, TchError> {
        let group = &self.group;
        let mut s = group.lock();
        let ticket = s.next_ticket;
        s.next_ticket += 1;
        s.pending.push(Request {
            ticket,
            latents: latents.shallow_clone(),
            actions: actions.shallow_clone(),
            candidates: candidates.shallow_clone(),
            target: target.shallow_clone(),
            distance,
        });
        loop {
            if let Some(result) = s.done.remove(&ticket) {
                return result.map_err(TchError::Torch);
            }
            if !s.running && !s.pending.is_empty() && s.pending.len() >= s.members {
                let batch = std::mem::take(&mut s.pending);
                s.running = true;
                drop(s);
                let results = run_batch(predictor, batch);
                s = group.lock();
                s.running = false;
                s.calls += 1;
                s.requests += results.len() as u64;
                s.done.extend(results);
                group.wake.notify_all();
                continue;
            }
            s = group.wake.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }
}

/// Runs `batch` (grouped by horizon and distance, one predictor call each);
/// every request's scores, or the failure for all of a call's requests.
fn run_batch(predictor: &Predictor, batch: Vec<Request>) -> Vec<(u64, Result<Vec<f32>, String>)> {
    let mut calls: Vec<Vec<Request>> = Vec::new();
    for request in batch {
        let key = |r: &Request| (r.candidates.size()[1], r.distance);
        match calls.iter_mut().find(|c| key(&c[0]) == key(&request)) {
            Some(call) => call.push(request),
            None => calls.push(vec![request]),
        }
    }
    let mut out = Vec::new();
    for call in calls {
        let tickets: Vec<u64> = call.iter().map(|r| r.ticket).collect();
        match catch_unwind(AssertUnwindSafe(|| score_together(predictor, &call))) {
            Ok(Ok(scores)) => out.extend(tickets.into_iter().zip(scores.into_iter().map(Ok))),
            Ok(Err(e)) => {
                let e = e.to_string();
                out.extend(tickets.into_iter().map(|t| (t, Err(e.clone()))));
            }
            Err(panic) => {
                let e = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "the batched rollout panicked".into());
                out.extend(tickets.into_iter().map(|t| (t, Err(e.clone()))));
            }
        }
    }
    out
}

/// One grouped rollout of `call`'s requests; each request's rows scored on
/// their own against its target.
fn score_together(predictor: &Predictor, call: &[Request]) -> Result<Vec<Vec<f32>>, TchError> {
    let cat = |f: fn(&Request) -> &Tensor| Tensor::cat(&call.iter().map(f).collect::<Vec<_>>(), 0);
    let groups: Vec<i64> = call.iter().map(|r| r.candidates.size()[0]).collect();
    let imagined = tch::no_grad(|| {
        predictor.rollout_grouped(
            &cat(|r| &r.latents),
            &cat(|r| &r.actions),
            &cat(|r| &r.candidates),
            &groups,
        )
    });
    let mut start = 0;
    let mut scores = Vec::with_capacity(call.len());
    for (r, &n) in call.iter().zip(&groups) {
        let rows = imagined.narrow(0, start, n);
        start += n;
        let j = tch::no_grad(|| score(&rows, &r.target, r.distance));
        scores.push(Vec::<f32>::try_from(
            j.to_device(Device::Cpu).to_kind(Kind::Float),
        )?);
    }
    Ok(scores)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cem::{Cem, CemConfig, Decision};
    use crate::latent_history::LatentHistory;
    use crate::model_critic::{candidate_tensor, ModelCritic};
    use plannable_core::protocol::BLOCK_DIM;
    use plannable_model::{Checkpoint, PredictorConfig};
    use rand::SeedableRng;

    fn tiny() -> PredictorConfig {
        PredictorConfig {
            width: 16,
            depth: 2,
            heads: 2,
            ..PredictorConfig::baseline(6, 2)
        }
    }

    /// Episode `e`'s history (pushed `e + 1` times, so histories differ),
    /// candidates and target.
    fn episode(
        cfg: &PredictorConfig,
        e: usize,
        n: usize,
        k: usize,
    ) -> (LatentHistory, Tensor, Tensor) {
        let (tokens, dim) = (cfg.tokens_per_state as i64, cfg.latent_dim as i64);
        // Deterministic values without libtorch's global generator (the
        // tests run on several threads at once).
        let latent = |seed: usize| {
            let v: Vec<f32> = (0..(tokens * dim) as usize)
                .map(|i| ((i * 7 + seed * 131 + 1) as f32 * 0.618).sin())
                .collect();
            Tensor::from_slice(&v).view([tokens, dim])
        };
        let mut history = LatentHistory::new(&latent(10 * e), cfg.history);
        for i in 0..=e {
            let block = [0.1 * (i + e) as f32; BLOCK_DIM];
            history.push(&block, &latent(10 * e + i + 1));
        }
        let candidates: Vec<f32> = (0..n * k * BLOCK_DIM)
            .map(|i| ((i * (e + 3)) as f32 * 0.37).sin())
            .collect();
        let target = latent(1000 + e);
        (
            history,
            candidate_tensor(&candidates, k, Device::Cpu),
            target,
        )
    }

    fn alone(p: &Predictor, (h, c, t): &(LatentHistory, Tensor, Tensor), d: Distance) -> Vec<f32> {
        let (z, a) = h.tensors();
        let j = tch::no_grad(|| score(&p.rollout(z, a, c), t, d));
        Vec::try_from(j).unwrap()
    }

    fn request(ticket: u64, (h, c, t): &(LatentHistory, Tensor, Tensor), d: Distance) -> Request {
        let (z, a) = h.tensors();
        Request {
            ticket,
            latents: z.shallow_clone(),
            actions: a.shallow_clone(),
            candidates: c.shallow_clone(),
            target: t.shallow_clone(),
            distance: d,
        }
    }

    /// The batched rows equal the rows alone bit for bit, for the tiny test
    /// model and the baseline predictor on pooled 1x1024 latents with the
    /// protocol's 100 candidates x 5 steps, whatever else is in the batch.
    #[test]
    fn batched_scores_are_bit_identical_to_one_episode_at_a_time() {
        tch::set_num_threads(1);
        for (cfg, n, k) in [(tiny(), 7, 3), (PredictorConfig::baseline(1024, 1), 100, 5)] {
            let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
            let p = &model.predictor;
            let distances: &[Distance] = match cfg.latent_dim {
                1024 => &[Distance::Cosine],
                _ => &[Distance::Cosine, Distance::SquaredEuclidean],
            };
            for &d in distances {
                let eps: Vec<_> = (0..4).map(|e| episode(&cfg, e, n, k)).collect();
                let solo: Vec<Vec<f32>> = eps.iter().map(|ep| alone(p, ep, d)).collect();
                for members in [vec![0, 1, 2, 3], vec![2, 0], vec![3]] {
                    let call: Vec<Request> = members
                        .iter()
                        .map(|&e| request(e as u64, &eps[e], d))
                        .collect();
                    let got = score_together(p, &call).unwrap();
                    for (&e, scores) in members.iter().zip(&got) {
                        assert_eq!(scores, &solo[e], "{cfg:?} {d:?} episode {e} in {members:?}");
                    }
                }
            }
        }
        // With two intra-op threads libtorch's matrix products split their
        // work by shape, so a row's rounding depends on the batch (as it
        // depends on the thread count): measured here at 1-2 ulp, as
        // between one and two threads alone.
        let cfg = PredictorConfig::baseline(1024, 1);
        let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
        let p = &model.predictor;
        let d = Distance::Cosine;
        let eps: Vec<_> = (0..4).map(|e| episode(&cfg, e, 100, 5)).collect();
        let one: Vec<f32> = eps.iter().flat_map(|ep| alone(p, ep, d)).collect();
        tch::set_num_threads(2);
        let two: Vec<f32> = eps.iter().flat_map(|ep| alone(p, ep, d)).collect();
        let call: Vec<Request> = (0..4).map(|e| request(e as u64, &eps[e], d)).collect();
        let batched: Vec<f32> = score_together(p, &call).unwrap().concat();
        tch::set_num_threads(1);
        let worst = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs() / x.abs().max(1.0))
                .fold(0f32, f32::max)
        };
        let (lockstep, threads) = (worst(&two, &batched), worst(&one, &two));
        eprintln!("2 threads: batched vs alone {lockstep:e}, 1 vs 2 threads alone {threads:e}");
        assert!(lockstep < 1e-5 && threads < 1e-5, "{lockstep} {threads}");
    }

    /// `decisions[e]` CEM decisions of episode `e`, each pushing the
    /// decided block and a fixed latent onto its history, alone or in lockstep.
    fn plan(
        member: Option<&Member>,
        p: &Predictor,
        cfg: &PredictorConfig,
        e: usize,
        decisions: usize,
    ) -> Vec<Decision> {
        let (mut history, _, target) = episode(cfg, e, 1, 1);
        let next = Tensor::full(
            [cfg.tokens_per_state as i64, cfg.latent_dim as i64],
            0.5,
            (Kind::Float, Device::Cpu),
        );
        let mut cem = Cem::new(CemConfig {
            candidates: 12,
            elites: 3,
            iterations: 2,
            horizon: 3,
            ..CemConfig::default()
        });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e as u64);
        (0..decisions)
            .map(|_| {
                let mut critic =
                    ModelCritic::new(p, &history, &target, Distance::Cosine).in_lockstep(member);
                let decision = cem.decide(&mut critic, &mut rng).unwrap();
                history.push(&decision.block, &next);
                decision
            })
            .collect()
    }

    /// Episodes planned in lockstep on their own threads (each with its own
    /// copy of the predictor; one leaves early) decide exactly what each
    /// decides alone, with one predictor call per CEM iteration of the group.
    #[test]
    fn lockstep_episodes_decide_as_they_do_alone() {
        let cfg = tiny();
        let decisions = [3usize, 1, 3];
        let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
        let solo: Vec<Vec<Decision>> = (0..3)
            .map(|e| plan(None, &model.predictor, &cfg, e, decisions[e]))
            .collect();
        let group = LockstepGroup::new();
        let members: Vec<Member> = (0..3).map(|_| group.join()).collect();
        let together: Vec<Vec<Decision>> = std::thread::scope(|scope| {
            let handles: Vec<_> = members
                .into_iter()
                .enumerate()
                .map(|(e, member)| {
                    let cfg = &cfg;
                    let n = decisions[e];
                    scope.spawn(move || {
                        let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
                        let out = plan(Some(&member), &model.predictor, cfg, e, n);
                        drop(member);
                        out
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(together, solo);
        // 2 iterations x 3 decisions: the first 2 calls serve 3 episodes,
        // the other 4 the two that stay.
        assert_eq!(
            group.stats(),
            LockstepStats {
                calls: 6,
                requests: 2 * 3 + 4 * 2
            }
        );
    }
}
