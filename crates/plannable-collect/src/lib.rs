//! Episodes from the simulator: this crate drives Meta-World (through
//! `plannable-sim`) to run scripted-expert and random-action episodes, and
//! turns them into datasets and gate results. It is the only crate that both
//! simulates and writes datasets, so the dataset format (`plannable-data`)
//! stays free of the simulator.
//!
//! - [`run_episode`] runs one [`EpisodeSpec`] ([`Mode::Expert`] or
//!   [`Mode::Random`]) into a [`RecordedEpisode`];
//! - [`collect`] runs a [`CollectConfig`] in parallel workers into a LeRobot
//!   v3 dataset, resumably;
//! - [`run_gate`] runs the expert gate of PROTOCOL.md section 2.

#![deny(missing_docs)]

mod collection;
mod episode;
mod gate;

pub use collection::{
    collect, dataset_info, to_dataset_episode, CollectConfig, CollectError, CollectReport,
};
pub use episode::{run_episode, EpisodeSpec, Mode, RandomActions, RecordedEpisode};
pub use gate::{run_gate, GateConfig, GateResult};
