//! The file formats between plannable's stages, with no simulator and no
//! tensors: LeRobot v3 datasets ([`lerobot`], read and written, with the
//! columns plannable collects in [`columns`]) and latent caches
//! ([`latents`]: one safetensors file per episode, the train/validation
//! split, the manifest naming the encoder and the training statistics).
//!
//! The main types are [`lerobot::LeRobotDataset`] / [`lerobot::LeRobotWriter`]
//! and [`latents::LatentCache`] / [`latents::LatentCacheWriter`]. With the
//! `test-util` feature, [`synthetic`] writes small caches for other crates'
//! tests (no simulator, no encoder).

pub mod columns;
pub mod latents;
pub mod lerobot;
#[cfg(feature = "test-util")]
pub mod synthetic;
