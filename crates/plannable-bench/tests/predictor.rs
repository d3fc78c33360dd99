//! The CEM-decision benchmark: the analytic FLOP count, and (ignored by
//! default) the timing table of the protocol's sizes.

use plannable_bench::predictor::time_train_step;
use plannable_bench::predictor::{rollout_flops, time_decision};
use plannable_model::{Checkpoint, PredictorConfig};
use tch::Device;

#[test]
fn flops_are_counted_by_hand() {
    // Width 4, depth 1, MLP ratio 1, pooled 2-d latents, 1-d actions, history 2.
    let cfg = PredictorConfig {
        latent_dim: 2,
        tokens_per_state: 1,
        width: 4,
        depth: 1,
        heads: 2,
        mlp_ratio: 1,
        history: 2,
        action_dim: 1,
    };
    // Per step of one candidate: inputs 2*(2+1)*4 = 24; dense 2 tokens x 12*16;
    // attention 2 queries x 2 keys/step x 4*4 per pair x key steps; head 2*4*2 = 16.
    let step = |key_steps: f64, head: f64| 24.0 + 2.0 * 192.0 + 2.0 * 2.0 * key_steps * 16.0 + head;
    // History of 2: one prefill step (batch 1, 1 key step), then K = 3 imagined
    // steps for 5 candidates, each seeing 2 key steps (the window is full).
    let expected = step(1.0, 0.0) + 3.0 * 5.0 * step(2.0, 16.0);
    assert_eq!(rollout_flops(&cfg, 2, 3, 5), expected);
}

#[test]
fn a_small_decision_is_timed() {
    let cfg = PredictorConfig {
        width: 32,
        depth: 2,
        ..PredictorConfig::baseline(16, 2)
    };
    let ckpt = Checkpoint::random_init(cfg.clone(), 0, Device::Cpu).unwrap();
    let timing = time_decision(&ckpt.predictor, 4, 5, 10, 3, 1);
    assert_eq!(timing.flops, 3.0 * rollout_flops(&cfg, 4, 5, 10));
    assert!(timing.ms > 0.0 && timing.gflop_per_s > 0.0, "{timing:?}");
}

#[test]
fn a_small_training_step_is_timed_and_changes_the_weights() {
    let cfg = PredictorConfig {
        width: 32,
        depth: 1,
        heads: 2,
        ..PredictorConfig::baseline(16, 2)
    };
    let ckpt = Checkpoint::random_init(cfg, 0, Device::Cpu).unwrap();
    let head = || ckpt.vs.variables()["head.weight"].copy();
    let before = head();
    let timing = time_train_step(&ckpt, 4, 3, 8, 2);
    assert_eq!((timing.micro_batch, timing.h_train), (8, 3));
    assert!(timing.ms > 0.0, "{timing:?}");
    assert!((timing.samples_per_s - 8.0 / (timing.ms * 1e-3)).abs() < 1e-6 * timing.samples_per_s);
    assert!(
        !before.equal(&head()),
        "three AdamW steps left the head unchanged"
    );
}

/// The PyTorch reference (`bench/predictor_reference.py` in the project's
/// `.venv`) computes the Rust predictor's rollout from the same weights, and
/// every case gets a time on both sides.
#[test]
fn the_pytorch_reference_is_the_same_model_and_every_case_is_timed() {
    use plannable_bench::predictor_reference::{bench_predictor, PredictorBench};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let bench = PredictorBench {
        latent_dim: 16,
        token_counts: vec![1, 3],
        horizons: vec![2, 6],
        ..PredictorBench::quick(1)
    };
    let report = bench_predictor(
        &bench,
        &root.join(".venv/bin/python"),
        &root.join("bench/predictor_reference.py"),
    )
    .unwrap();
    assert_eq!(report.decisions.len(), 4);
    assert_eq!(report.training.len(), 2);
    assert!(
        !report.checks.is_empty(),
        "the same-model check ran for no case"
    );
    for c in &report.checks {
        assert_eq!(c.horizon, 6);
        assert!(c.max_abs > 0.1, "{c:?}");
        assert!(c.max_abs_diff < 1e-5 * c.max_abs.max(1.0), "{c:?}");
    }
    let table = report.table();
    eprintln!("{table}");
    assert_eq!(table.matches("| pooled (1 x 16) |").count(), 3, "{table}");
    assert_eq!(table.matches("| 3 tokens x 16 |").count(), 3, "{table}");
}
