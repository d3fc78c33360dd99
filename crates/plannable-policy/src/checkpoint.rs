//! A trained built-in policy's folder: `policy.safetensors` (the velocity
//! network's variables) and `policy.json` (what it is, its shape and
//! statistics, how it was trained), written last so that a folder with a
//! record is complete. Its identity in results files is the SHA-256 of the
//! weights.

use crate::chunk_policy::{ChunkPolicy, ChunkPolicyConfig};
use crate::error::PolicyError;
use plannable_core::fsutil::{sha256_file, write_atomic};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::Device;

/// The variables file of a policy folder.
pub const POLICY_WEIGHTS: &str = "policy.safetensors";
/// The record file of a policy folder.
pub const POLICY_RECORD: &str = "policy.json";
/// What the built-in policy is, in every record and server metadata.
pub const POLICY_KIND: &str =
    "plannable built-in flow-matching action-chunk policy (behaviour cloning on state and task; not a VLA)";

/// How a policy was trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyTrainingRecord {
    /// The dataset it cloned.
    pub dataset: PathBuf,
    /// Expert episodes used (training and validation).
    pub episodes: usize,
    /// Training samples (one per demonstrated env step).
    pub train_samples: usize,
    /// Validation samples (every `validation_every`-th episode's steps).
    pub validation_samples: usize,
    /// The training settings.
    pub settings: crate::train::PolicyTrainConfig,
    /// Mean training loss of each epoch.
    pub train_loss: Vec<f64>,
    /// Validation loss after each epoch (none without validation episodes).
    pub validation_loss: Vec<Option<f64>>,
}

/// The contents of `policy.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyRecord {
    /// Always [`POLICY_KIND`].
    pub kind: String,
    /// Shape and statistics.
    pub config: ChunkPolicyConfig,
    /// How it was trained.
    pub training: PolicyTrainingRecord,
}

/// A policy opened from its folder.
pub struct LoadedPolicy {
    /// The policy.
    pub policy: ChunkPolicy,
    /// Its record.
    pub record: PolicyRecord,
    /// SHA-256 of its weights file.
    pub weights_sha256: String,
    /// The folder.
    pub dir: PathBuf,
}

/// Refuses `dir` if it already holds a policy.
pub fn check_free(dir: &Path) -> Result<(), PolicyError> {
    if dir.join(POLICY_RECORD).exists() {
        return Err(PolicyError::Occupied {
            dir: dir.to_path_buf(),
        });
    }
    Ok(())
}

/// Writes `policy` and its training record into `dir` (weights first, the
/// record last).
pub fn save(
    dir: &Path,
    policy: &ChunkPolicy,
    training: PolicyTrainingRecord,
) -> Result<(), PolicyError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PolicyError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let weights = dir.join(POLICY_WEIGHTS);
    // tch picks the format by the extension, so the partial file keeps it.
    let partial = dir.join(".policy.partial.safetensors");
    policy.vs.save(&partial)?;
    std::fs::rename(&partial, &weights).map_err(io(&weights))?;
    let record = PolicyRecord {
        kind: POLICY_KIND.to_string(),
        config: policy.config.clone(),
        training,
    };
    let json = serde_json::to_vec_pretty(&record).expect("a policy record serialises");
    let path = dir.join(POLICY_RECORD);
    write_atomic(&path, &json).map_err(io(&path))
}

/// Opens the policy in `dir` on `device`.
pub fn load(dir: &Path, device: Device) -> Result<LoadedPolicy, PolicyError> {
    let path = dir.join(POLICY_RECORD);
    if !path.is_file() {
        return Err(PolicyError::NotAPolicy {
            dir: dir.to_path_buf(),
        });
    }
    let bad = |reason: String| PolicyError::BadRecord {
        path: path.clone(),
        reason,
    };
    let text = std::fs::read(&path).map_err(|source| PolicyError::Io {
        path: path.clone(),
        source,
    })?;
    let record: PolicyRecord = serde_json::from_slice(&text)
        .map_err(|e| bad(format!("not a built-in policy record ({e})")))?;
    if record.kind != POLICY_KIND {
        return Err(bad(format!(
            "kind {:?} is not the built-in policy",
            record.kind
        )));
    }
    let weights = dir.join(POLICY_WEIGHTS);
    let mut policy = ChunkPolicy::new(record.config.clone(), device);
    policy.vs.load(&weights)?;
    let weights_sha256 = sha256_file(&weights).map_err(|source| PolicyError::Io {
        path: weights,
        source,
    })?;
    Ok(LoadedPolicy {
        policy,
        record,
        weights_sha256,
        dir: dir.to_path_buf(),
    })
}
