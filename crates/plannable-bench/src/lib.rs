//! The benchmarks behind `plannable bench`, kept out of the library crates
//! they measure. Each one times plannable's code beside a reference run in
//! the same process or machine, so ratios are comparable within one run:
//!
//! - [`sim`]: env steps/s through the Meta-World worker against plain
//!   Python, and branch-rollout throughput;
//! - [`plan`]: decisions/s of the exact-dynamics planner and its IPC share;
//! - [`matmul`]: this machine's fp32 and bf16 matmul peak, for headers;
//! - [`decode`]: frames/s of decoding a LeRobot dataset's videos against
//!   PyAV in-process;
//! - [`encoder`]: seconds per history of a Rust encoder against its PyTorch
//!   (transformers) reference;
//! - [`predictor`] and [`predictor_reference`]: one CEM decision's predictor
//!   work and one training step, against the same model in PyTorch eager;
//! - [`control_step`]: one learned-model control step split into encode,
//!   plan and step;
//! - [`lockstep`]: CEM decisions/s with `M` episodes' candidates in one
//!   predictor call;
//! - [`policy`]: proposals through openpi's protocol (msgpack-numpy against
//!   openpi-client's, a loopback request against the in-process proposal).

pub mod control_step;
pub mod decode;
pub mod encoder;
pub mod lockstep;
pub mod matmul;
pub mod plan;
pub mod policy;
pub mod predictor;
pub mod predictor_reference;
pub mod sim;
