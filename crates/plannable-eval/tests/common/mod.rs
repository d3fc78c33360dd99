//! Test doubles shared by the diagnostics' tests: an oracle world model that
//! knows the recorded futures, and one that imagines a single recorded state
//! for every candidate; the setting a refusal names; and the lock that keeps
//! their use of libtorch's generator apart.

// Each test binary compiles this module and uses only some of it.
#![allow(dead_code)]

use plannable_core::Classify;
use plannable_data::latents::LatentCache;
use plannable_eval::episodes::ExpertEpisode;
use plannable_eval::error::DiagError;
use plannable_eval::imagine::Imaginer;
use plannable_eval::measured::ModelInfo;
use plannable_model::{PredictorConfig, Standardiser};
use std::sync::{Mutex, MutexGuard};
use tch::{Device, Kind, Tensor};

/// libtorch's global RNG (the oracle's noise, random-init weights) must not
/// be shared by tests running at the same time.
static SERIAL: Mutex<()> = Mutex::new(());

/// Holds [`SERIAL`] for as long as the guard lives (a test that panicked
/// while holding it does not block the others).
pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Imagines the true future for the recorded blocks and noise for any other
/// candidate.
pub struct Oracle {
    info: ModelInfo,
    standardiser: Standardiser,
}

impl Oracle {
    /// An oracle for the latents of `cache`.
    pub fn new(cache: &LatentCache) -> Oracle {
        let m = &cache.manifest;
        Oracle {
            info: ModelInfo {
                label: "oracle".into(),
                checkpoint: None,
                weights_sha256: None,
                parameters: 0,
                config: PredictorConfig::baseline(m.dim, m.tokens_per_state),
            },
            standardiser: Standardiser::of_cache(cache),
        }
    }
}

impl Imaginer for Oracle {
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor {
        let (b, k) = (candidates.size()[0], candidates.size()[1]);
        let recorded = episode.actions.narrow(0, start as i64, k);
        let truth = episode.latents.narrow(0, start as i64 + 1, k);
        let rows: Vec<Tensor> = (0..b)
            .map(|i| {
                if candidates.get(i).allclose(&recorded, 0.0, 0.0, false) {
                    truth.shallow_clone()
                } else {
                    Tensor::randn(truth.size(), (Kind::Float, Device::Cpu))
                }
            })
            .collect();
        Tensor::stack(&rows, 0)
    }

    fn history(&self) -> usize {
        4
    }

    fn info(&self) -> &ModelInfo {
        &self.info
    }

    fn standardiser(&self) -> &Standardiser {
        &self.standardiser
    }
}

/// Imagines the same future for every candidate at every step: the recorded
/// state `offset` blocks after the window's start (0: standing still at the
/// start; 1: the real next state). It describes itself as the oracle does.
pub struct Frozen {
    oracle: Oracle,
    offset: i64,
}

impl Frozen {
    /// For the latents of `cache`, the state `offset` blocks after each start.
    pub fn new(cache: &LatentCache, offset: i64) -> Frozen {
        Frozen {
            oracle: Oracle::new(cache),
            offset,
        }
    }
}

impl Imaginer for Frozen {
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor {
        let (b, k) = (candidates.size()[0], candidates.size()[1]);
        let z = episode.latents.get(start as i64 + self.offset);
        z.unsqueeze(0)
            .unsqueeze(0)
            .expand([b, k, z.size()[0], z.size()[1]], false)
            .contiguous()
    }

    fn history(&self) -> usize {
        self.oracle.history()
    }

    fn info(&self) -> &ModelInfo {
        self.oracle.info()
    }

    fn standardiser(&self) -> &Standardiser {
        self.oracle.standardiser()
    }
}

/// The configuration key of the setting a diagnostic refused, and the
/// refusal's message, which names no command-line flag (the CLI adds those).
pub fn refused_setting(err: DiagError) -> (&'static str, String) {
    assert!(err.is_input_error(), "{err}");
    let message = err.to_string();
    assert!(
        !message.contains("--"),
        "a library error names a flag: {message}"
    );
    match err {
        DiagError::Setting(s) => (s.setting, message),
        other => panic!("not a refused setting: {other}"),
    }
}
