//! The learned critic's work in one CEM decision (3 iterations of 100
//! candidates), the planner's way against the way it used to be done:
//! `Predictor::rollout_scores` (each imagined step scored as it is made, the
//! cosine as a matrix-vector product and a norm) against the rollout's `K`
//! states stacked and scored with libtorch's `cosine_similarity` (as
//! research code writes it). The baseline predictor, untrained (weights do
//! not change the time), pooled and 2x4x4 tokens of 1024-d latents, K = 5
//! and 30, one libtorch thread, taking turns; the median of `REPEATS`.
//!
//! `cargo run --release -p plannable-bench --example critic_scoring`

use plannable_bench::predictor::medians_taking_turns;
use plannable_model::{Checkpoint, Distance, PredictorConfig};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// Timed repetitions of each way per case.
const REPEATS: usize = 3;

/// CEM iterations of a decision, and candidates per iteration.
const ITERATIONS: usize = 3;
const CANDIDATES: i64 = 100;

fn main() {
    tch::set_num_threads(1);
    tch::manual_seed(0);
    println!("{}", plannable_core::cpu::detect().line());
    println!("| tokens | K | stacked + cosine_similarity ms | rollout_scores ms | ratio | max score difference |");
    println!("|---|---:|---:|---:|---:|---:|");
    for tokens in [1i64, 32] {
        let cfg = PredictorConfig::baseline(1024, tokens as usize);
        let model = Checkpoint::random_init(cfg, 0, Device::Cpu).expect("the baseline is valid");
        let p = &model.predictor;
        let options = (Kind::Float, Device::Cpu);
        let latents = Tensor::randn([1, 4, tokens, 1024], options);
        let actions = Tensor::randn([1, 3, 8], options);
        let target = Tensor::randn([tokens, 1024], options);
        for k in [5i64, 30] {
            let candidates = Tensor::randn([CANDIDATES, k, 8], options).clamp(-1.0, 1.0);
            let stacked = || {
                let flat = p
                    .rollout(&latents, &actions, &candidates)
                    .reshape([CANDIDATES, k, -1]);
                let goal = target.reshape([1, 1, -1]).expand_as(&flat);
                let cosine: Tensor = Tensor::cosine_similarity(&flat, &goal, 2, 1e-8);
                cosine.neg().g_add_scalar(1.0).amin(1, false)
            };
            let streamed =
                || p.rollout_scores((&latents, &actions), &candidates, &target, Distance::Cosine);
            tch::no_grad(|| {
                let difference = (stacked() - streamed()).abs().max().double_value(&[]);
                let time = |f: &dyn Fn() -> Tensor| {
                    let start = Instant::now();
                    for _ in 0..ITERATIONS {
                        let _ = f();
                    }
                    start.elapsed().as_secs_f64() * 1e3
                };
                let (old, new) =
                    medians_taking_turns(REPEATS, || time(&stacked), || time(&streamed));
                println!(
                    "| {} | {k} | {old:.1} | {new:.1} | {:.3} | {difference:.1e} |",
                    if tokens == 1 { "pooled" } else { "2x4x4" },
                    new / old
                );
            });
        }
    }
}
