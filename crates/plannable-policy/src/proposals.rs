//! Where selection's candidates come from (PROTOCOL.md section 6): a
//! [`ProposalSource`] looks at the current observation and returns `N`
//! action chunks. The built-in policy answers in-process ([`LocalPolicy`]);
//! `crate::remote` asks a policy server over openpi's websocket protocol.
//!
//! Independent proposals come from independent noise. Where a source takes
//! its noise from the caller ([`ProposalSource::noise_shape`]), the planner
//! draws it from the episode's seeded stream and scales it by the
//! temperature, so a run repeats exactly; otherwise the source draws its own.

use crate::checkpoint::{load, LoadedPolicy, POLICY_KIND};
use crate::error::PolicyError;
use crate::source::ProposalError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::{Device, Tensor};

/// An RGB image, row-major `height × width × 3`.
#[derive(Clone, Copy, Debug)]
pub struct Image<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The pixels.
    pub rgb: &'a [u8],
}

/// What a policy sees at a control step: the camera image, the 7-d state
/// (hand position, gripper opening, object position) and the task.
#[derive(Clone, Copy, Debug)]
pub struct PolicyObservation<'a> {
    /// The rendered frame, when the source asked for images.
    pub image: Option<Image<'a>>,
    /// The 7-d state.
    pub state: [f32; 7],
    /// The task's canonical name (the prompt is its instruction).
    pub task: &'a str,
}

/// Who drew a proposal's noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseOrigin {
    /// The planner, from its seeded stream, scaled by the temperature.
    Client,
    /// The policy itself (a stock server: one request per proposal).
    Server,
}

/// The identity of a proposal source, as results files record it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyIdentity {
    /// `builtin:DIR` or the server's URL.
    pub source: String,
    /// What the policy is (the built-in's kind, or what the server's metadata says).
    pub kind: String,
    /// SHA-256 of the built-in policy's weights.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
    /// The server's metadata frame, as JSON.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metadata: Option<serde_json::Value>,
    /// Who draws the noise.
    pub noise: NoiseOrigin,
    /// Env actions per chunk, where the source says.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
}

/// A proposal: one action chunk, `horizon × 4` values.
pub type Chunk = Vec<f32>;

/// A source of action-chunk proposals.
pub trait ProposalSource {
    /// Whether it looks at the camera image (else frames are not rendered for it).
    fn needs_image(&self) -> bool;

    /// The shape `(horizon, dim)` of the standard-normal noise one proposal
    /// is drawn from, when the caller supplies it; `None` when the source
    /// draws its own.
    fn noise_shape(&self) -> Option<(usize, usize)>;

    /// `count` proposals for `obs`: one per entry of `noise` when given
    /// (each `horizon × dim` values), else drawn by the source.
    fn propose(
        &mut self,
        obs: &PolicyObservation<'_>,
        count: usize,
        noise: Option<&[Vec<f32>]>,
    ) -> Result<Vec<Chunk>, ProposalError>;

    /// Who it is.
    fn identity(&self) -> PolicyIdentity;
}

/// The built-in policy, answering in-process.
pub struct LocalPolicy {
    loaded: LoadedPolicy,
}

impl LocalPolicy {
    /// Opens the built-in policy in `dir`.
    pub fn open(dir: &Path, device: Device) -> Result<LocalPolicy, PolicyError> {
        Ok(LocalPolicy {
            loaded: load(dir, device)?,
        })
    }

    /// The opened policy.
    pub fn loaded(&self) -> &LoadedPolicy {
        &self.loaded
    }

    /// `noise.len()` proposals for `state` and `task` from the given noise,
    /// one at a time: a batch of one is what the policy's server computes
    /// per request, so the same noise gives the same chunk bit for bit
    /// in-process and over the websocket (batched matrix products may round
    /// differently).
    pub fn sample(
        &self,
        state: &[f32; 7],
        task: &str,
        noise: &[Vec<f32>],
    ) -> Result<Vec<Chunk>, PolicyError> {
        let policy = &self.loaded.policy;
        let cfg = &policy.config;
        let index = cfg
            .task_index(task)
            .ok_or_else(|| PolicyError::UnknownTask {
                task: task.to_string(),
                trained: cfg.tasks.clone(),
            })?;
        noise
            .iter()
            .map(|one| {
                let one =
                    Tensor::from_slice(one).view([1, cfg.horizon as i64, cfg.action_dim as i64]);
                let chunk = policy.sample(state, index, &one);
                Ok(Vec::<f32>::try_from(chunk.reshape([-1]))?)
            })
            .collect()
    }
}

impl ProposalSource for LocalPolicy {
    fn needs_image(&self) -> bool {
        false
    }

    fn noise_shape(&self) -> Option<(usize, usize)> {
        let cfg = &self.loaded.policy.config;
        Some((cfg.horizon, cfg.action_dim))
    }

    fn propose(
        &mut self,
        obs: &PolicyObservation<'_>,
        count: usize,
        noise: Option<&[Vec<f32>]>,
    ) -> Result<Vec<Chunk>, ProposalError> {
        let noise = noise.expect("the built-in policy takes its noise from the caller");
        debug_assert_eq!(noise.len(), count);
        Ok(self.sample(&obs.state, obs.task, noise)?)
    }

    fn identity(&self) -> PolicyIdentity {
        PolicyIdentity {
            source: format!("builtin:{}", self.loaded.dir.display()),
            kind: POLICY_KIND.to_string(),
            weights_sha256: Some(self.loaded.weights_sha256.clone()),
            metadata: None,
            noise: NoiseOrigin::Client,
            horizon: Some(self.loaded.policy.config.horizon),
        }
    }
}
