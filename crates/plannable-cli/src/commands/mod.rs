//! One module per subcommand.

pub mod bench;
pub mod bench_control_step;
pub mod bench_decode;
pub mod bench_encoder;
pub mod bench_lockstep;
pub mod collect;
pub mod compare;
pub mod convert;
pub mod diagnostic;
pub mod doctor;
pub mod encode;
pub mod gate;
pub mod identify;
pub mod inspect;
pub mod merge;
pub mod plan;
pub mod probe;
pub mod range;
pub mod report;
pub mod run;
pub mod serve_policy;
pub mod summary;
pub mod tasks;
pub mod train;
pub mod train_policy;
