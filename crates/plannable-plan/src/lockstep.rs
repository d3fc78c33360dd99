//! Lockstep batching (`plannable plan model --lockstep M`): the CEM
//! candidates of several episodes go through one predictor call, and their
//! observations through one encoder call.
//!
//! The `M` episodes of a [`LockstepGroup`] run on their own worker threads
//! (each with its simulator, encoder and predictor copy, as without
//! lockstep); each episode joins the group as a [`Member`] once its planner
//! starts and leaves it when the episode ends. A member does not roll out
//! or encode on its own: it hands its request (candidates to score, or an
//! observation history to encode) to the group and waits. When every member
//! of the group has a request pending, the pending requests of one kind
//! (encodings if there are any, else scores) are run together by one of
//! the threads that asked for that kind, with its own copy of the model:
//! scoring as one
//! [`Predictor::rollout_grouped_scores`] — each history once, then all `sum N_i`
//! candidates together at every imagined step — each episode's rows scored
//! against its own target exactly as [`ModelCritic`] alone does; encoding as
//! one [`LiveEncoder::encode`] of all the histories. Every member gets its
//! own rows back. Encodings go first because an episode that encodes is
//! about to score: the scores then wait for it and run in one call.
//!
//! Results are those of planning each episode alone: the rows of a batched
//! rollout or encoding are the rows of the call alone (libtorch's fp32 CPU
//! kernels compute a row independently of the others with one thread; the
//! tests `batched_scores_are_bit_identical_to_one_episode_at_a_time` and
//! `batched_encodings_are_bit_identical_to_one_episode_at_a_time` check it
//! bit for bit), and the score of an episode runs on its own slice. The
//! one-candidate imagined steps between observations and the encodings of
//! demonstrations at an episode's start stay per episode.
//!
//! [`ModelCritic`]: crate::model_critic::ModelCritic

use crate::live_encoder::LiveEncoder;
use plannable_encoders::EncodeError;
use plannable_model::{Distance, Predictor};
use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use tch::{Device, Kind, TchError, Tensor};

/// One episode's scoring request.
struct ScoreRequest {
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

/// What a member asks its group for.
enum Work {
    /// The scores of CEM candidates.
    Score(ScoreRequest),
    /// The latent states of `uint8 [B, 16, 256, 256, 3]` observation
    /// histories.
    Encode(Tensor),
}

/// The kinds of [`Work`]: requests of one kind run in one call.
#[derive(Clone, Copy, PartialEq, Eq)]
enum WorkKind {
    Score,
    Encode,
}

impl Work {
    fn kind(&self) -> WorkKind {
        match self {
            Work::Score(_) => WorkKind::Score,
            Work::Encode(_) => WorkKind::Encode,
        }
    }
}

/// What a batch hands back for one request.
enum Product {
    Scores(Vec<f32>),
    Latents(Tensor),
}

/// A request waiting in its group.
struct Request {
    ticket: u64,
    work: Work,
}

/// Every request's result, by ticket (or the failure of its call).
type Results = Vec<(u64, Result<Product, String>)>;

/// A batch's results and the number of model calls it took.
type Ran = (Results, u64);

#[derive(Default)]
struct GroupState {
    /// Episodes in the group now.
    members: usize,
    /// In the order asked.
    pending: Vec<Request>,
    done: HashMap<u64, Result<Product, String>>,
    next_ticket: u64,
    /// A batch is being computed (its requests left `pending`).
    running: bool,
    stats: LockstepStats,
}

/// Episodes whose candidates are scored together (see the module docs).
#[derive(Default)]
pub struct LockstepGroup {
    state: Mutex<GroupState>,
    wake: Condvar,
}

/// Counts of a group's batching (failed calls and their requests
/// included).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LockstepStats {
    /// Predictor calls (batches) run.
    pub calls: u64,
    /// Scoring requests they served (one per episode per CEM iteration).
    pub requests: u64,
    /// Encoder calls (batches) run.
    pub encoder_calls: u64,
    /// Encoding requests they served (one per episode per observation).
    pub encodings: u64,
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
        self.lock().stats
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
        let work = Work::Score(ScoreRequest {
            latents: latents.shallow_clone(),
            actions: actions.shallow_clone(),
            candidates: candidates.shallow_clone(),
            target: target.shallow_clone(),
            distance,
        });
        match self.submit(work, |batch| run_scores(predictor, batch)) {
            Ok(Product::Scores(scores)) => Ok(scores),
            Ok(Product::Latents(_)) => unreachable!("a scoring request gets scores"),
            Err(e) => Err(TchError::Torch(e)),
        }
    }

    /// The standardised latent states of `histories` (`uint8 [B, 16, 256,
    /// 256, 3]`), as [`LiveEncoder::encode`] gives them, computed in one
    /// encoder call with the other members' pending histories; `encoder`
    /// must be a copy of theirs (it runs the batch if this thread is the one
    /// to run it).
    pub fn encode(&self, encoder: &LiveEncoder, histories: &Tensor) -> Result<Tensor, EncodeError> {
        let work = Work::Encode(histories.shallow_clone());
        match self.submit(work, |batch| run_encodings(encoder, batch)) {
            Ok(Product::Latents(latents)) => Ok(latents),
            Ok(Product::Scores(_)) => unreachable!("an encoding request gets latents"),
            Err(e) => Err(EncodeError::Torch(TchError::Torch(e))),
        }
    }

    /// Queues `work` and waits for its product; when every member is
    /// waiting and `work`'s kind is the one to run next (encodings before
    /// scores), takes every pending request of that kind and runs them with
    /// `run`.
    fn submit(&self, work: Work, run: impl FnOnce(Vec<Request>) -> Ran) -> Result<Product, String> {
        let group = &self.group;
        let kind = work.kind();
        let mut run = Some(run);
        let mut s = group.lock();
        let ticket = s.next_ticket;
        s.next_ticket += 1;
        s.pending.push(Request { ticket, work });
        // This request may complete the set for a waiting thread of the
        // other kind (which alone may run it).
        group.wake.notify_all();
        loop {
            if let Some(result) = s.done.remove(&ticket) {
                return result;
            }
            // Encodings first: an episode waiting to encode is about to
            // score, so its scores then join the others' in one call.
            let encoding = s.pending.iter().any(|r| r.work.kind() == WorkKind::Encode);
            let next = if encoding {
                WorkKind::Encode
            } else {
                WorkKind::Score
            };
            if !s.running && s.pending.len() >= s.members && kind == next {
                let (batch, rest): (Vec<Request>, Vec<Request>) = std::mem::take(&mut s.pending)
                    .into_iter()
                    .partition(|r| r.work.kind() == kind);
                s.pending = rest;
                s.running = true;
                drop(s);
                let tickets: Vec<u64> = batch.iter().map(|r| r.ticket).collect();
                let run = run.take().expect("a thread runs its own request once");
                let (results, calls) = settled(&tickets, || run(batch));
                let served = tickets.len() as u64;
                s = group.lock();
                s.running = false;
                let stats = &mut s.stats;
                match kind {
                    WorkKind::Score => {
                        stats.calls += calls;
                        stats.requests += served;
                    }
                    WorkKind::Encode => {
                        stats.encoder_calls += calls;
                        stats.encodings += served;
                    }
                }
                s.done.extend(results);
                group.wake.notify_all();
                continue;
            }
            s = group.wake.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }
}

/// Runs `batch`'s scoring requests (grouped by horizon and distance, one
/// predictor call each).
fn run_scores(predictor: &Predictor, batch: Vec<Request>) -> Ran {
    let mut calls: Vec<Vec<(u64, ScoreRequest)>> = Vec::new();
    for request in batch {
        let Work::Score(r) = request.work else {
            unreachable!("a scoring batch holds scoring requests")
        };
        let key = |r: &ScoreRequest| (r.candidates.size()[1], r.distance);
        match calls.iter_mut().find(|c| key(&c[0].1) == key(&r)) {
            Some(call) => call.push((request.ticket, r)),
            None => calls.push(vec![(request.ticket, r)]),
        }
    }
    let count = calls.len() as u64;
    let mut out = Vec::new();
    for call in calls {
        let (tickets, requests): (Vec<u64>, Vec<ScoreRequest>) = call.into_iter().unzip();
        let scores = score_together(predictor, &requests).map_err(|e| e.to_string());
        out.extend(each(tickets, scores, Product::Scores));
    }
    (out, count)
}

/// Runs `batch`'s encoding requests as one encoder call.
fn run_encodings(encoder: &LiveEncoder, batch: Vec<Request>) -> Ran {
    let (tickets, histories): (Vec<u64>, Vec<Tensor>) = batch
        .into_iter()
        .map(|r| match r.work {
            Work::Encode(h) => (r.ticket, h),
            Work::Score(_) => unreachable!("an encoding batch holds encoding requests"),
        })
        .unzip();
    let latents = encode_together(encoder, &histories).map_err(|e| e.to_string());
    (each(tickets, latents, Product::Latents), 1)
}

/// Each ticket with its part of a call's outputs, or the call's failure.
fn each<T>(
    tickets: Vec<u64>,
    outputs: Result<Vec<T>, String>,
    product: fn(T) -> Product,
) -> Results {
    match outputs {
        Ok(parts) => tickets
            .into_iter()
            .zip(parts.into_iter().map(|p| Ok(product(p))))
            .collect(),
        Err(e) => tickets.into_iter().map(|t| (t, Err(e.clone()))).collect(),
    }
}

/// `run()`'s results with one for every ticket of the batch, so that no
/// member waits forever: a panic becomes every ticket's failure (its
/// message), and a ticket `run` left out gets a failure of its own.
fn settled(tickets: &[u64], run: impl FnOnce() -> Ran) -> Ran {
    let (mut results, calls) = catch_unwind(AssertUnwindSafe(run)).unwrap_or_else(|panic| {
        let message = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the batched call panicked".into());
        let failed = tickets.iter().map(|&t| (t, Err(message.clone())));
        (failed.collect(), 0)
    });
    for &t in tickets {
        if !results.iter().any(|(r, _)| *r == t) {
            results.push((
                t,
                Err("the batched call gave no result for this request".into()),
            ));
        }
    }
    (results, calls)
}

/// One grouped rollout of `call`'s requests; each request's rows scored on
/// their own against its target.
fn score_together(predictor: &Predictor, call: &[ScoreRequest]) -> Result<Vec<Vec<f32>>, TchError> {
    let cat =
        |f: fn(&ScoreRequest) -> &Tensor| Tensor::cat(&call.iter().map(f).collect::<Vec<_>>(), 0);
    let groups: Vec<i64> = call.iter().map(|r| r.candidates.size()[0]).collect();
    let targets: Vec<&Tensor> = call.iter().map(|r| &r.target).collect();
    let distance = call[0].distance;
    let scores = tch::no_grad(|| {
        predictor.rollout_grouped_scores(
            (&cat(|r| &r.latents), &cat(|r| &r.actions)),
            &cat(|r| &r.candidates),
            &groups,
            (&targets, distance),
        )
    });
    scores
        .into_iter()
        .map(|j| Vec::<f32>::try_from(j.to_device(Device::Cpu).to_kind(Kind::Float)))
        .collect()
}

/// One encoder call of all `histories`; each request's rows.
fn encode_together(
    encoder: &LiveEncoder,
    histories: &[Tensor],
) -> Result<Vec<Tensor>, EncodeError> {
    let latents = encoder.encode(&Tensor::cat(histories, 0))?;
    let mut start = 0;
    Ok(histories
        .iter()
        .map(|h| {
            let n = h.size()[0];
            start += n;
            latents.narrow(0, start - n, n)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cem::{Cem, CemConfig, Decision};
    use crate::latent_history::LatentHistory;
    use crate::model_critic::{candidate_tensor, ModelCritic};
    use plannable_core::protocol::BLOCK_DIM;
    use plannable_encoders::{zoo, TokenSpec, HISTORY_FRAMES};
    use plannable_model::{Checkpoint, PredictorConfig};
    use rand::SeedableRng;

    /// The tests that compare results bit for bit or change libtorch's
    /// thread count run one at a time: the count is partly process-wide
    /// (MKL's), so a test switching to two threads could change another's
    /// rounding mid-comparison.
    fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
        static THREAD_COUNT: Mutex<()> = Mutex::new(());
        THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner())
    }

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
        let j = tch::no_grad(|| p.rollout_scores((z, a), c, t, d));
        Vec::try_from(j).unwrap()
    }

    fn request((h, c, t): &(LatentHistory, Tensor, Tensor), d: Distance) -> ScoreRequest {
        let (z, a) = h.tensors();
        ScoreRequest {
            latents: z.shallow_clone(),
            actions: a.shallow_clone(),
            candidates: c.shallow_clone(),
            target: t.shallow_clone(),
            distance: d,
        }
    }

    /// The batched rows equal the rows alone bit for bit, for the tiny test
    /// model and the baseline predictor on pooled 1x1024 latents with the
    /// protocol's 100 candidates x 5 steps and with 600 (4 episodes' 4800
    /// rows per step run as 3 chunks of 800 candidates, cutting episodes 1
    /// and 2: `Predictor::rollout_grouped_scores`), whatever else is in the
    /// batch.
    #[test]
    fn batched_scores_are_bit_identical_to_one_episode_at_a_time() {
        let _serial = one_at_a_time();
        tch::set_num_threads(1);
        let baseline = PredictorConfig::baseline(1024, 1);
        for (cfg, n, k) in [
            (tiny(), 7, 3),
            (baseline.clone(), 100, 5),
            (baseline, 600, 5),
        ] {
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
                    let call: Vec<ScoreRequest> =
                        members.iter().map(|&e| request(&eps[e], d)).collect();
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
        let call: Vec<ScoreRequest> = (0..4).map(|e| request(&eps[e], d)).collect();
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

    /// The live encoder of `name` (weight-free, or the encoder crate's
    /// tiny random-weight fixture) with `tokens`, unstandardised.
    fn live_encoder(name: &str, fixture: Option<&str>, tokens: TokenSpec) -> LiveEncoder {
        let weights = fixture.map(|f| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../plannable-encoders/tests/fixtures")
                .join(f)
        });
        let loaded = zoo::load(name, weights.as_deref(), Device::Cpu).unwrap();
        tokens.check(loaded.encoder.output_shape().0).unwrap();
        LiveEncoder::unstandardised(loaded.encoder, tokens, Device::Cpu, 1)
    }

    /// Observation history `e` (deterministic frames, distinct per `e`).
    fn observation_history(e: usize) -> Tensor {
        let count = (HISTORY_FRAMES * 256 * 256 * 3) as i64;
        (Tensor::arange(count, (Kind::Int64, Device::Cpu)) * (7 + 2 * e as i64) + 31 * e as i64)
            .remainder(251)
            .to_kind(Kind::Uint8)
            .view([1, HISTORY_FRAMES as i64, 256, 256, 3])
    }

    /// One encoder call of several episodes' histories gives each episode
    /// the latents its history gets alone, bit for bit, for the built-in
    /// encoders and the random-weight DINOv2 and V-JEPA 2 fixtures.
    #[test]
    fn batched_encodings_are_bit_identical_to_one_episode_at_a_time() {
        let _serial = one_at_a_time();
        tch::set_num_threads(1);
        for (name, fixture) in [
            ("pixels", None),
            ("thumbnail", None),
            ("dinov2", Some("dinov2")),
            ("vjepa2", Some("vjepa2")),
        ] {
            let encoder = live_encoder(name, fixture, TokenSpec::Pooled);
            let histories: Vec<Tensor> = (0..3).map(observation_history).collect();
            let solo: Vec<Tensor> = histories
                .iter()
                .map(|h| encoder.encode(h).unwrap())
                .collect();
            let together = encode_together(&encoder, &histories).unwrap();
            for (e, (alone, batched)) in solo.iter().zip(&together).enumerate() {
                assert_eq!(batched.size(), alone.size(), "{name}");
                assert!(
                    batched.equal(alone),
                    "{name}: episode {e} differs in the batch"
                );
            }
        }
    }

    /// `decisions` CEM decisions of episode `e`, each pushing the decided
    /// block and a fixed latent onto its history, alone or in lockstep;
    /// before decision `d` with `d % (e + 1) == 0` the episode encodes its
    /// observation history (the latents returned beside).
    fn plan(
        member: Option<&Member>,
        p: &Predictor,
        encoder: &LiveEncoder,
        e: usize,
        decisions: usize,
    ) -> (Vec<Decision>, Vec<Tensor>) {
        let cfg = p.config();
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
        let mut encodings = Vec::new();
        let decided = (0..decisions)
            .map(|d| {
                if d % (e + 1) == 0 {
                    let observed = observation_history(10 * e + d);
                    encodings.push(match member {
                        Some(member) => member.encode(encoder, &observed).unwrap(),
                        None => encoder.encode(&observed).unwrap(),
                    });
                }
                let mut critic =
                    ModelCritic::new(p, &history, &target, Distance::Cosine).in_lockstep(member);
                let decision = cem.decide(&mut critic, &mut rng).unwrap();
                history.push(&decision.block, &next);
                decision
            })
            .collect();
        (decided, encodings)
    }

    /// Runs each of `bodies` on its own thread as a member of one group;
    /// fails (instead of hanging) if they do not all finish within a
    /// minute, and with a body's panic if one panics.
    fn within_a_minute(bodies: Vec<Box<dyn FnOnce(Member) + Send>>) {
        let group = LockstepGroup::new();
        let count = bodies.len();
        let (done, finished) = std::sync::mpsc::channel();
        for body in bodies {
            let (member, done) = (group.join(), done.clone());
            std::thread::spawn(move || {
                let outcome = catch_unwind(AssertUnwindSafe(|| body(member)));
                done.send(outcome.is_ok()).unwrap();
            });
        }
        for _ in 0..count {
            let outcome = finished.recv_timeout(std::time::Duration::from_secs(60));
            assert_eq!(
                outcome,
                Ok(true),
                "a member panicked or was still waiting after a minute"
            );
        }
    }

    /// `member`'s scores of an episode's candidates (`episode`'s triple),
    /// with its own copy of the tiny predictor.
    fn score_in(
        member: &Member,
        (history, candidates, target): &(LatentHistory, Tensor, Tensor),
    ) -> Result<Vec<f32>, TchError> {
        let model = Checkpoint::random_init(tiny(), 0, Device::Cpu).unwrap();
        member.score(
            &model.predictor,
            history.tensors(),
            candidates,
            target,
            Distance::Cosine,
        )
    }

    /// An encoding asked for first and a score last: the score completes
    /// the set, but only the encoding's thread may run next, so the score's
    /// arrival must wake it (it once did not: both waited forever).
    #[test]
    fn a_request_that_completes_the_set_for_the_other_kind_wakes_it() {
        let cfg = tiny();
        let first = episode(&cfg, 0, 3, 2);
        let scorer: Box<dyn FnOnce(Member) + Send> = Box::new(move |member| {
            // Arrive after the encoding is waiting.
            std::thread::sleep(std::time::Duration::from_millis(300));
            assert_eq!(score_in(&member, &first).unwrap().len(), 3);
        });
        let second = episode(&cfg, 1, 3, 2);
        let encoder_first: Box<dyn FnOnce(Member) + Send> = Box::new(move |member| {
            let encoder = live_encoder("thumbnail", None, TokenSpec::Pooled);
            let latents = member.encode(&encoder, &observation_history(0)).unwrap();
            assert_eq!(latents.size()[0], 1);
            score_in(&member, &second).unwrap();
        });
        within_a_minute(vec![scorer, encoder_first]);
    }

    /// A batch whose call panics gives every member of it the failure
    /// instead of leaving them waiting.
    #[test]
    fn a_panicking_batch_fails_every_request_in_it() {
        let cfg = tiny();
        let bodies: Vec<Box<dyn FnOnce(Member) + Send>> = (0..2)
            .map(|e| {
                let (history, candidates, target) = episode(&cfg, e, 3, 2);
                // A target of the wrong width: the score inside the batch
                // panics (libtorch refuses the shapes).
                let wrong = (history, candidates, target.narrow(1, 0, 2));
                Box::new(move |member: Member| {
                    let result = score_in(&member, &wrong);
                    assert!(result.is_err(), "a failed batch is an error");
                }) as Box<dyn FnOnce(Member) + Send>
            })
            .collect();
        within_a_minute(bodies);
    }

    /// Episodes planned in lockstep on their own threads (each with its own
    /// copy of the predictor and encoder; one leaves early; each encodes on
    /// its own schedule) decide and encode exactly what each does alone,
    /// with one predictor call per CEM iteration of the group and one
    /// encoder call per control step at which any episode encodes.
    #[test]
    fn lockstep_episodes_decide_as_they_do_alone() {
        let _serial = one_at_a_time();
        let cfg = tiny();
        let decisions = [3usize, 1, 3];
        let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
        let thumbnail = || live_encoder("thumbnail", None, TokenSpec::Pooled);
        let encoder = thumbnail();
        let solo: Vec<(Vec<Decision>, Vec<Tensor>)> = (0..3)
            .map(|e| plan(None, &model.predictor, &encoder, e, decisions[e]))
            .collect();
        let group = LockstepGroup::new();
        let members: Vec<Member> = (0..3).map(|_| group.join()).collect();
        let together: Vec<(Vec<Decision>, Vec<Tensor>)> = std::thread::scope(|scope| {
            let handles: Vec<_> = members
                .into_iter()
                .enumerate()
                .map(|(e, member)| {
                    let cfg = &cfg;
                    let n = decisions[e];
                    scope.spawn(move || {
                        let model = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
                        let encoder = thumbnail();
                        let out = plan(Some(&member), &model.predictor, &encoder, e, n);
                        drop(member);
                        out
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (e, ((decided, encoded), (alone, alone_encoded))) in
            together.iter().zip(&solo).enumerate()
        {
            assert_eq!(decided, alone, "episode {e}'s decisions");
            assert_eq!(encoded.len(), alone_encoded.len());
            for (a, b) in encoded.iter().zip(alone_encoded) {
                assert!(a.equal(b), "episode {e}'s encodings");
            }
        }
        // 2 iterations x 3 decisions: the first 2 calls serve 3 episodes,
        // the other 4 the two that stay. Encodings: all three episodes at
        // the first decision, episode 0 alone at the second and third.
        assert_eq!(
            group.stats(),
            LockstepStats {
                calls: 6,
                requests: 2 * 3 + 4 * 2,
                encoder_calls: 3,
                encodings: 3 + 1 + 1,
            }
        );
    }
}
