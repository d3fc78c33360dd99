//! A training step's gradients two ways: plain autograd over
//! `Predictor::rollout` (one weight-gradient product per use of a linear
//! layer, summed) against `Predictor::rollout_for_training` and
//! `WeightTape::backward` (one product per layer over all its uses), as
//! `plannable train` now takes them. The baseline predictor, untrained, a
//! random micro-batch of 16 windows (history 4, H_train 5) of pooled and
//! 2x4x4 tokens of 1024-d latents, one libtorch thread; forward and backward
//! timed together, the two ways taking turns, the median of the repeats; the
//! weights do not change between repeats (no optimiser step), so both ways
//! do the same work every time.
//!
//! `cargo run --release -p plannable-bench --example training_gradients`

use plannable_bench::predictor::medians_taking_turns;
use plannable_model::train::window_losses;
use plannable_model::{Checkpoint, PredictorConfig};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// Windows per micro-batch, history states and imagined steps, as the
/// protocol's training step.
const MICRO_BATCH: i64 = 16;
const HISTORY: i64 = 4;
const H_TRAIN: i64 = 5;

/// Every variable's gradient (a copy), then zeroed.
fn take_gradients(model: &Checkpoint) -> Vec<Tensor> {
    model
        .vs
        .trainable_variables()
        .into_iter()
        .map(|mut v| {
            let grad = v.grad().copy();
            v.zero_grad();
            grad
        })
        .collect()
}

fn main() {
    tch::set_num_threads(1);
    tch::manual_seed(0);
    println!("{}", plannable_core::cpu::detect().line());
    println!("| tokens | repeats | autograd ms | taped ms | taped / autograd | max gradient difference (relative) |");
    println!("|---|---:|---:|---:|---:|---:|");
    for (tokens, repeats) in [(1i64, 15usize), (32, 3)] {
        let cfg = PredictorConfig::baseline(1024, tokens as usize);
        let model = Checkpoint::random_init(cfg, 0, Device::Cpu).expect("the baseline is valid");
        let p = &model.predictor;
        let options = (Kind::Float, Device::Cpu);
        let latents = Tensor::randn([MICRO_BATCH, HISTORY, tokens, 1024], options);
        let actions = Tensor::randn([MICRO_BATCH, HISTORY - 1, 8], options);
        let future = Tensor::randn([MICRO_BATCH, H_TRAIN, 8], options).clamp(-1.0, 1.0);
        let targets = Tensor::randn([MICRO_BATCH, H_TRAIN, tokens, 1024], options);
        let autograd = || {
            let predicted = p.rollout(&latents, &actions, &future);
            window_losses(&predicted, &targets).mean(None).backward();
        };
        let taped = || {
            let (predicted, tape) = p.rollout_for_training(&latents, &actions, &future);
            tape.backward(&window_losses(&predicted, &targets).mean(None));
        };
        let time = |f: &dyn Fn()| {
            let start = Instant::now();
            f();
            let ms = start.elapsed().as_secs_f64() * 1e3;
            take_gradients(&model);
            ms
        };
        // Warm-up, and the gradients of each way compared.
        autograd();
        let expected = take_gradients(&model);
        taped();
        let difference = expected
            .iter()
            .zip(take_gradients(&model))
            .map(|(e, g)| {
                let scale = e.abs().max().double_value(&[]).max(f64::MIN_POSITIVE);
                (e - g).abs().max().double_value(&[]) / scale
            })
            .fold(0.0, f64::max);
        let (old, new) = medians_taking_turns(repeats, || time(&autograd), || time(&taped));
        println!(
            "| {} | {repeats} | {old:.1} | {new:.1} | {:.3} | {difference:.1e} |",
            if tokens == 1 { "pooled" } else { "2x4x4" },
            new / old
        );
    }
}
