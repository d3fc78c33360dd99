//! The predictor: cached rollout against the naive recomputation, the
//! block-causal mask, determinism, parameter counts, checkpoints.

use plannable_model::{
    score, Checkpoint, CheckpointError, Distance, Precision, PredictorConfig, WEIGHTS_FILE,
};
use tch::{Device, Kind, Tensor};

/// A small predictor (fast on two cores) with the baseline's history.
fn small(latent_dim: usize, tokens: usize) -> PredictorConfig {
    PredictorConfig {
        width: 32,
        depth: 2,
        heads: 4,
        ..PredictorConfig::baseline(latent_dim, tokens)
    }
}

fn randn(shape: &[i64]) -> Tensor {
    Tensor::randn(shape, (Kind::Float, Device::Cpu))
}

/// `t` with its step `step` (along dimension 1) drawn afresh.
fn redrawn(t: &Tensor, step: i64) -> Tensor {
    let mut shape = t.size();
    shape[1] = 1;
    let out = t.copy();
    out.narrow(1, step, 1).copy_(&randn(&shape));
    out
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
}

/// Runs the cached and the naive rollout for pooled and 32-token latents,
/// histories of 1, 2, 4 and 6 states, shared by the candidates and one per
/// candidate (whose first imagined step joins the history's pass), K = 1,
/// 5, 10 (beyond the history); returns the largest difference relative to
/// the largest latent magnitude, and the largest absolute difference.
fn cached_against_naive(kind: Kind) -> (f64, f64) {
    let (mut relative, mut absolute) = (0.0f64, 0.0f64);
    for tokens in [1usize, 32] {
        let mut ckpt = Checkpoint::random_init(small(24, tokens), 7, Device::Cpu).unwrap();
        ckpt.vs.set_kind(kind);
        let p = &ckpt.predictor;
        let n = tokens as i64;
        for (h, rows) in [1i64, 2, 4, 6]
            .into_iter()
            .flat_map(|h| [(h, 1i64), (h, 3)])
        {
            let history = randn(&[rows, h, n, 24]).to_kind(kind);
            let history_actions = randn(&[rows, h - 1, 8]).to_kind(kind);
            for k in [1i64, 5, 10] {
                let candidates = randn(&[3, k, 8]).to_kind(kind);
                let (cached, naive) = tch::no_grad(|| {
                    (
                        p.rollout(&history, &history_actions, &candidates),
                        p.rollout_naive(&history, &history_actions, &candidates),
                    )
                });
                assert_eq!(cached.size(), [3, k, n, 24]);
                assert_eq!(cached.kind(), kind);
                let diff = max_abs_diff(&cached, &naive);
                let scale = naive.abs().max().double_value(&[]);
                println!(
                    "{kind:?} tokens {tokens}, H {h} ({rows} rows), K {k}: max |z| {scale:.1}, diff {diff:e}"
                );
                relative = relative.max(diff / scale);
                absolute = absolute.max(diff);
            }
        }
    }
    (relative, absolute)
}

#[test]
fn cached_rollout_equals_naive_recomputation() {
    // In f64 the two paths agree to far below 1e-5: the cache is exact.
    let (_, absolute) = cached_against_naive(Kind::Double);
    assert!(
        absolute < 1e-10,
        "f64: cached vs naive differ by {absolute}"
    );
    // In f32 they agree to float rounding; the untrained predictor's latents
    // grow to ~40 over 10 steps, so the bound is relative to their magnitude.
    let (relative, _) = cached_against_naive(Kind::Float);
    assert!(
        relative < 1e-6,
        "f32: cached vs naive differ by {relative} relative"
    );
}

/// A predictor whose state spans 512 token rows (511 visual tokens and the
/// action's), so that an imagined step of more than 4 candidates exceeds
/// the 2048 rows a CPU rollout runs at once and is cut into chunks.
fn wide_state() -> PredictorConfig {
    PredictorConfig {
        width: 16,
        depth: 2,
        heads: 2,
        ..PredictorConfig::baseline(4, 511)
    }
}

/// Ten candidates run as chunks of 3, 3 and 4: the stacked rollout equals
/// the naive recomputation (shared history and one per candidate, f64),
/// the scores equal those of the stacked states, and lockstep groups of 1,
/// 6 and 3 candidates (the second cut by both chunk edges) score as each
/// history alone does (to the f32 scores' rounding).
#[test]
fn chunked_rollouts_equal_whole_ones() {
    let mut ckpt = Checkpoint::random_init(wide_state(), 11, Device::Cpu).unwrap();
    ckpt.vs.set_kind(Kind::Double);
    let p = &ckpt.predictor;
    let f64s = |shape: &[i64]| randn(shape).to_kind(Kind::Double);
    let candidates = f64s(&[10, 3, 8]);
    for rows in [1i64, 10] {
        let (history, history_actions) = (f64s(&[rows, 4, 511, 4]), f64s(&[rows, 3, 8]));
        let (chunked, naive) = tch::no_grad(|| {
            (
                p.rollout(&history, &history_actions, &candidates),
                p.rollout_naive(&history, &history_actions, &candidates),
            )
        });
        let diff = max_abs_diff(&chunked, &naive);
        assert!(diff < 1e-10, "{rows} history rows: chunked vs naive {diff}");
    }
    let target = f64s(&[511, 4]);
    let groups = [1i64, 6, 3];
    let histories = f64s(&[3, 4, 511, 4]);
    let actions = f64s(&[3, 3, 8]);
    let targets: Vec<Tensor> = (0..3).map(|_| f64s(&[511, 4])).collect();
    let target_refs: Vec<&Tensor> = targets.iter().collect();
    let (scores, stacked, grouped) = tch::no_grad(|| {
        let one = (&histories.narrow(0, 0, 1), &actions.narrow(0, 0, 1));
        (
            p.rollout_scores(one, &candidates, &target, Distance::Cosine),
            score(
                &p.rollout(one.0, one.1, &candidates),
                &target,
                Distance::Cosine,
            ),
            p.rollout_grouped_scores(
                (&histories, &actions),
                &candidates,
                &groups,
                (&target_refs, Distance::Cosine),
            ),
        )
    });
    // Scores are f32 (`plannable_model::score`), whatever the states' kind;
    // their matrix-vector products round by batch shape.
    let diff = max_abs_diff(&scores, &stacked);
    assert!(diff < 1e-6, "running against stacked scores: {diff}");
    let mut start = 0;
    for (g, &count) in groups.iter().enumerate() {
        let alone = tch::no_grad(|| {
            p.rollout_scores(
                (
                    &histories.narrow(0, g as i64, 1),
                    &actions.narrow(0, g as i64, 1),
                ),
                &candidates.narrow(0, start, count),
                &targets[g],
                Distance::Cosine,
            )
        });
        assert_eq!(grouped[g].size(), [count]);
        let diff = max_abs_diff(&grouped[g], &alone);
        assert!(diff < 1e-6, "group {g}: grouped vs alone {diff}");
        start += count;
    }
}

/// The rollout without gradients folds the readout into the next input
/// projection from a cached matrix: a change of the weights in place (as an
/// optimiser step or a load makes) must be seen by the next rollout, which
/// still equals the naive recomputation (which folds nothing).
#[test]
fn a_rollout_after_the_weights_change_in_place_uses_the_new_weights() {
    let ckpt = Checkpoint::random_init(small(24, 1), 7, Device::Cpu).unwrap();
    let p = &ckpt.predictor;
    let history = randn(&[1, 4, 1, 24]);
    let history_actions = randn(&[1, 3, 8]);
    let candidates = randn(&[3, 6, 8]);
    let run = || {
        tch::no_grad(|| {
            (
                p.rollout(&history, &history_actions, &candidates),
                p.rollout_naive(&history, &history_actions, &candidates),
            )
        })
    };
    let (before, naive_before) = run();
    assert!(max_abs_diff(&before, &naive_before) < 1e-4);
    let vars = ckpt.vs.variables();
    for name in ["head.weight", "visual_in.weight", "head.bias"] {
        let mut t = vars[name].shallow_clone();
        tch::no_grad(|| {
            let _ = t.g_add_scalar_(0.05);
        });
    }
    let (after, naive_after) = run();
    assert!(
        max_abs_diff(&naive_after, &naive_before) > 1e-2,
        "the change moved nothing"
    );
    let gap = max_abs_diff(&after, &naive_after);
    assert!(gap < 1e-4, "the cached rollout kept the old weights: {gap}");
}

#[test]
fn rollout_with_a_per_candidate_history_matches_shared_history() {
    let ckpt = Checkpoint::random_init(small(16, 4), 3, Device::Cpu).unwrap();
    let p = &ckpt.predictor;
    let history = randn(&[1, 4, 4, 16]);
    let history_actions = randn(&[1, 3, 8]);
    let candidates = randn(&[5, 6, 8]);
    let shared = p.rollout(&history, &history_actions, &candidates);
    let per_candidate = p.rollout(
        &history.expand([5, 4, 4, 16], false),
        &history_actions.expand([5, 3, 8], false),
        &candidates,
    );
    assert!(max_abs_diff(&shared, &per_candidate) < 1e-5);
}

#[test]
fn first_imagined_step_is_the_window_prediction_with_the_first_block() {
    let ckpt = Checkpoint::random_init(small(16, 2), 5, Device::Cpu).unwrap();
    let p = &ckpt.predictor;
    let history = randn(&[1, 4, 2, 16]);
    let history_actions = randn(&[1, 3, 8]);
    let candidates = randn(&[2, 3, 8]);
    let rollout = p.rollout(&history, &history_actions, &candidates);
    // The window's token groups are (z_s, a_s); the last block is the candidate's first.
    let actions = Tensor::cat(
        &[
            history_actions.expand([2, 3, 8], false),
            candidates.narrow(1, 0, 1),
        ],
        1,
    );
    let window = p.forward_window(&history.expand([2, 4, 2, 16], false), &actions);
    assert!(max_abs_diff(&rollout.select(1, 0), &window) < 1e-5);
}

#[test]
fn mask_is_block_causal_over_time() {
    let ckpt = Checkpoint::random_init(small(16, 3), 11, Device::Cpu).unwrap();
    let p = &ckpt.predictor;
    let latents = randn(&[2, 4, 3, 16]);
    let actions = randn(&[2, 4, 8]);
    let base = p.forward_sequence(&latents, &actions);

    // Changing step 2's state changes the predictions from step 2 on, never before.
    let changed = p.forward_sequence(&redrawn(&latents, 2), &actions);
    assert!(max_abs_diff(&base.narrow(1, 0, 2), &changed.narrow(1, 0, 2)) == 0.0);
    assert!(max_abs_diff(&base.narrow(1, 2, 2), &changed.narrow(1, 2, 2)) > 1e-3);

    // Changing a_2 changes the prediction of z_3 (made at step 2) but not of z_1, z_2.
    let changed = p.forward_sequence(&latents, &redrawn(&actions, 2));
    assert!(max_abs_diff(&base.narrow(1, 0, 2), &changed.narrow(1, 0, 2)) == 0.0);
    assert!(max_abs_diff(&base.select(1, 2), &changed.select(1, 2)) > 1e-3);

    // Within the window, the last prediction sees the first step.
    let first = redrawn(&latents, 0);
    let window = p.forward_window(&latents, &actions);
    assert!(max_abs_diff(&window, &p.forward_window(&first, &actions)) > 1e-3);
    assert!(max_abs_diff(&window, &base.select(1, 3)) < 1e-5);
}

#[test]
fn attention_window_spans_history_steps() {
    // A one-block predictor sees exactly `history` steps: a state `history`
    // steps back does not reach the prediction.
    let cfg = PredictorConfig {
        depth: 1,
        ..small(16, 2)
    };
    let ckpt = Checkpoint::random_init(cfg, 2, Device::Cpu).unwrap();
    let p = &ckpt.predictor;
    let latents = randn(&[1, 6, 2, 16]);
    let actions = randn(&[1, 6, 8]);
    let base = p.forward_sequence(&latents, &actions);
    let changed = p.forward_sequence(&redrawn(&latents, 1), &actions);
    // Step 4 sees steps 1..=4, step 5 sees 2..=5.
    assert!(max_abs_diff(&base.select(1, 4), &changed.select(1, 4)) > 1e-3);
    assert!(max_abs_diff(&base.select(1, 5), &changed.select(1, 5)) == 0.0);
}

#[test]
fn the_same_seed_gives_the_same_weights() {
    // Another thread draws from libtorch's global generator throughout:
    // the initialisation must not read it.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let drawing = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let _ = randn(&[64]);
            }
        })
    };
    let variables = |seed| {
        let ckpt = Checkpoint::random_init(small(16, 1), seed, Device::Cpu).unwrap();
        let mut vars: Vec<(String, Tensor)> = ckpt.vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        vars
    };
    let (a, b, c) = (variables(0), variables(0), variables(1));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    drawing.join().unwrap();
    assert_eq!(a.len(), b.len());
    for ((na, ta), (nb, tb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(ta.equal(tb), "{na} differs under the same seed");
    }
    let weights = |v: &[(String, Tensor)]| {
        v.iter()
            .find(|(n, _)| n == "visual_in.weight")
            .unwrap()
            .1
            .shallow_clone()
    };
    assert!(!weights(&a).equal(&weights(&c)));
}

#[test]
fn baseline_parameter_count() {
    // PROTOCOL: "about 3.75M" for the baseline. Ours, pooled 1024-d latents:
    // in 1024x256 (262,400) + action 8x256 (2,304) + 4 blocks x 789,760
    // + final LayerNorm (512) + head 256x1024 (263,168) = 3,687,424.
    let cfg = PredictorConfig::baseline(1024, 1);
    let ckpt = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
    let count = ckpt.predictor.parameter_count();
    println!("baseline predictor, pooled 1024-d latents: {count} parameters");
    assert_eq!(count, cfg.parameter_count());
    assert_eq!(count, 3_687_424);
    // Within 5% of the protocol's figure: its rounding plus small unknowns
    // (e.g. a two-layer action embedding would add 65,792).
    assert!((3_560_000..=3_940_000).contains(&count), "{count}");
    let vs_count: i64 = ckpt
        .vs
        .trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum();
    assert_eq!(vs_count as usize, count);
    // Token grids do not change the count (spatial encodings are fixed).
    assert_eq!(PredictorConfig::baseline(1024, 32).parameter_count(), count);
}

#[test]
fn checkpoint_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = Checkpoint::random_init(small(16, 2), 4, Device::Cpu).unwrap();
    ckpt.save(dir.path()).unwrap();
    let loaded = Checkpoint::load_for_latents(dir.path(), Device::Cpu, 16, 2).unwrap();
    assert_eq!(loaded.predictor.config(), ckpt.predictor.config());
    let history = randn(&[1, 4, 2, 16]);
    let history_actions = randn(&[1, 3, 8]);
    let candidates = randn(&[2, 3, 8]);
    let a = ckpt
        .predictor
        .rollout(&history, &history_actions, &candidates);
    let b = loaded
        .predictor
        .rollout(&history, &history_actions, &candidates);
    assert!(a.equal(&b));
}

#[test]
fn checkpoint_for_other_latents_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    Checkpoint::random_init(small(16, 2), 4, Device::Cpu)
        .unwrap()
        .save(dir.path())
        .unwrap();
    let err = Checkpoint::load_for_latents(dir.path(), Device::Cpu, 24, 2).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, CheckpointError::LatentMismatch { .. }),
        "{text}"
    );
    assert!(
        text.contains("config.json") && text.contains("latent_dim = 16"),
        "{text}"
    );

    // A config.json that disagrees with the weights names file, tensor and shapes.
    let config = dir.path().join("config.json");
    let edited = std::fs::read_to_string(&config)
        .unwrap()
        .replace("\"latent_dim\": 16", "\"latent_dim\": 24");
    std::fs::write(&config, edited).unwrap();
    let text = Checkpoint::load(dir.path(), Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(text.contains(WEIGHTS_FILE), "{text}");
    // Tensors are checked in name order; `head.bias` is the first that differs.
    assert!(
        text.contains("head.bias") && text.contains("[24]") && text.contains("[16]"),
        "{text}"
    );
}

#[test]
fn checkpoint_missing_a_tensor_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = Checkpoint::random_init(small(16, 2), 4, Device::Cpu).unwrap();
    ckpt.save(dir.path()).unwrap();
    let weights = dir.path().join(WEIGHTS_FILE);
    let kept: Vec<(String, Tensor)> = Tensor::read_safetensors(&weights)
        .unwrap()
        .into_iter()
        .filter(|(name, _)| name != "blocks.1.fc2.weight")
        .collect();
    Tensor::write_safetensors(&kept, &weights).unwrap();
    let err = Checkpoint::load(dir.path(), Device::Cpu).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, CheckpointError::MissingTensor { .. }),
        "{text}"
    );
    assert!(
        text.contains(WEIGHTS_FILE)
            && text.contains("blocks.1.fc2.weight")
            && text.contains("[32, 128]"),
        "{text}"
    );
}

#[test]
fn rollout_is_differentiable() {
    // Recursive training backpropagates through the cached rollout.
    let ckpt = Checkpoint::random_init(small(16, 2), 9, Device::Cpu).unwrap();
    let history = randn(&[2, 4, 2, 16]);
    let history_actions = randn(&[2, 3, 8]);
    let candidates = randn(&[2, 5, 8]);
    let loss = ckpt
        .predictor
        .rollout(&history, &history_actions, &candidates)
        .square()
        .mean(Kind::Float);
    loss.backward();
    for (name, var) in ckpt.vs.variables() {
        let grad = var.grad();
        assert!(grad.defined(), "{name} has no gradient");
        assert!(
            grad.abs().sum(Kind::Float).double_value(&[]) > 0.0,
            "{name}: zero gradient"
        );
    }
}

/// Every variable's gradient (a copy), by name.
fn gradients(ckpt: &Checkpoint) -> Vec<(String, Tensor)> {
    let mut out: Vec<(String, Tensor)> = ckpt
        .vs
        .variables()
        .into_iter()
        .map(|(name, var)| (name, var.grad().copy()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn zero_gradients(ckpt: &Checkpoint) {
    for (_, mut var) in ckpt.vs.variables() {
        var.zero_grad();
    }
}

#[test]
fn taped_training_gradients_equal_autograd_ones() {
    // The tape computes each linear layer's gradients as one product over
    // its uses; autograd sums one product per use. In f64 the two agree to
    // rounding; over two micro-batches both accumulate. Pooled and 4-token
    // latents; histories of 1 (no cache), 4 and 6 (beyond the window) states.
    for (tokens, h) in [(1usize, 4i64), (4, 4), (1, 1), (4, 6)] {
        let mut ckpt = Checkpoint::random_init(small(16, tokens), 3, Device::Cpu).unwrap();
        ckpt.vs.set_kind(Kind::Double);
        let n = tokens as i64;
        let batches: Vec<[Tensor; 4]> = (0..2)
            .map(|_| {
                [
                    randn(&[3, h, n, 16]),
                    randn(&[3, h - 1, 8]),
                    randn(&[3, 5, 8]),
                    randn(&[3, 5, n, 16]),
                ]
                .map(|t| t.to_kind(Kind::Double))
            })
            .collect();
        let loss_of = |predicted: &Tensor, target: &Tensor| {
            plannable_model::train::window_losses(predicted, target).mean(None)
        };
        for [history, actions, candidates, target] in &batches {
            let predicted = ckpt.predictor.rollout(history, actions, candidates);
            loss_of(&predicted, target).backward();
        }
        let autograd = gradients(&ckpt);
        zero_gradients(&ckpt);
        for [history, actions, candidates, target] in &batches {
            let (predicted, tape) = ckpt
                .predictor
                .rollout_for_training(history, actions, candidates);
            tape.backward(&loss_of(&predicted, target));
        }
        let taped = gradients(&ckpt);
        assert_eq!(autograd.len(), taped.len());
        for ((name, expected), (_, got)) in autograd.iter().zip(&taped) {
            assert!(got.defined(), "{name}: no taped gradient");
            let scale = expected.abs().max().double_value(&[]);
            let diff = max_abs_diff(expected, got);
            assert!(
                scale > 0.0 && diff <= 1e-12 * scale.max(1.0),
                "tokens {tokens}, history {h}: {name} differs by {diff:e} (largest {scale:e})"
            );
        }
    }
}

/// A small predictor whose steps move the state visibly: the residual head
/// scaled up from its small initialisation, so bf16 rounding is measured on
/// real motion, not on a near-identity map.
fn moving(tokens: usize, precision: Precision) -> Checkpoint {
    let mut ckpt = Checkpoint::random_init(small(24, tokens), 11, Device::Cpu).unwrap();
    tch::no_grad(|| {
        for (name, mut t) in ckpt.vs.variables() {
            if name.starts_with("head.") {
                let _ = t.f_mul_(&Tensor::from(10.0)).unwrap();
            }
        }
    });
    ckpt.predictor.set_precision(precision);
    ckpt
}

#[test]
fn bf16_rollout_is_close_to_fp32_and_ranks_candidates_alike() {
    for tokens in [1usize, 32] {
        let n = tokens as i64;
        let fp32 = moving(tokens, Precision::Fp32);
        let bf16 = moving(tokens, Precision::Bf16);
        assert_eq!(bf16.predictor.precision(), Precision::Bf16);
        let history = randn(&[1, 4, n, 24]);
        let history_actions = randn(&[1, 3, 8]);
        let candidates = randn(&[16, 10, 8]).clamp(-1.0, 1.0);
        let (full, half) = tch::no_grad(|| {
            (
                fp32.predictor
                    .rollout(&history, &history_actions, &candidates),
                bf16.predictor
                    .rollout(&history, &history_actions, &candidates),
            )
        });
        // Latents stay f32 in both.
        assert_eq!(half.kind(), Kind::Float);
        // The motion away from the last history state, bf16 against fp32.
        let last = history.select(1, 3).unsqueeze(1);
        let (moved, moved_half) = (&full - &last, &half - &last);
        let error = max_abs_diff(&moved, &moved_half) / moved.abs().max().double_value(&[]);
        let mean_error = (&moved - &moved_half)
            .abs()
            .mean(Kind::Float)
            .double_value(&[])
            / moved.abs().mean(Kind::Float).double_value(&[]);
        println!("tokens {tokens}: bf16 motion error max {error:.2e}, mean {mean_error:.2e}");
        assert!(
            error < 0.05,
            "bf16 motion differs by {error} of its largest value"
        );
        assert!(
            mean_error < 0.02,
            "bf16 motion differs by {mean_error} on average"
        );
        // A clear case: the target is where candidate 0 ends up; both pick
        // it, and every pair of candidates whose fp32 scores differ by more
        // than 10% is ordered alike in bf16.
        let target = full.select(0, 0).select(0, 9);
        let scores = |imagined: &Tensor| {
            Vec::<f64>::try_from(score(imagined, &target, Distance::SquaredEuclidean)).unwrap()
        };
        let (s_full, s_half) = (scores(&full), scores(&half));
        let best = |s: &[f64]| (0..s.len()).min_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap();
        assert_eq!(best(&s_full), 0);
        assert_eq!(best(&s_half), 0, "bf16 picks another candidate");
        for i in 0..s_full.len() {
            for j in 0..s_full.len() {
                if s_full[i] < 0.9 * s_full[j] {
                    assert!(
                        s_half[i] < s_half[j],
                        "tokens {tokens}: candidates {i} and {j} swap in bf16 ({s_full:?} vs {s_half:?})"
                    );
                }
            }
        }
    }
}

#[test]
fn bf16_weights_are_a_snapshot_and_fp32_drops_them() {
    let mut ckpt = moving(1, Precision::Bf16);
    let history = randn(&[1, 4, 1, 24]);
    let actions = randn(&[1, 3, 8]);
    let candidates = randn(&[2, 3, 8]);
    let half = tch::no_grad(|| ckpt.predictor.rollout(&history, &actions, &candidates));
    ckpt.predictor.set_precision(Precision::Fp32);
    assert_eq!(ckpt.predictor.precision(), Precision::Fp32);
    let full = tch::no_grad(|| ckpt.predictor.rollout(&history, &actions, &candidates));
    assert!(max_abs_diff(&half, &full) > 0.0, "bf16 changed nothing");
    assert_eq!("bf16".parse::<Precision>().unwrap(), Precision::Bf16);
    assert_eq!("fp32".parse::<Precision>().unwrap(), Precision::Fp32);
    assert!("fp16".parse::<Precision>().is_err());
}
