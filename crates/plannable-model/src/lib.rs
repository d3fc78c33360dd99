//! The model room of plannable, on tch (libtorch). For now: choosing a
//! device and reporting the linked libtorch; the predictor, its KV-cached
//! rollout and training follow.

pub mod device;

pub use device::{parse_device, TorchInfo};
