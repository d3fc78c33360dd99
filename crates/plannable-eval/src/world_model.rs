//! The world models a diagnostic measures: trained checkpoints (or the
//! untrained `random-init` control) paired with the latent cache they are
//! evaluated on, and the expert episodes of that cache.

use std::path::{Path, PathBuf};

use plannable_data::latents::{CacheManifest, LatentCache, LatentError};
use plannable_model::{
    Checkpoint, CheckpointError, Predictor, PredictorConfig, Standardiser, WEIGHTS_FILE,
};
use serde::Serialize;
use tch::{Device, Tensor};

/// The name of the untrained control on the command line.
pub const RANDOM_INIT: &str = "random-init";

/// What can stop a diagnostic before it measures anything.
#[derive(Debug, thiserror::Error)]
pub enum DiagError {
    /// The latent cache could not be read.
    #[error(transparent)]
    Latents(#[from] LatentError),
    /// A checkpoint could not be loaded.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A setting or an input is unusable; the message names it.
    #[error("{0}")]
    Input(String),
    /// Reading or writing a file failed.
    #[error("cannot {action} {}: {reason}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
}

impl DiagError {
    /// Whether the error is the user's input (exit status 2) rather than a failure.
    pub fn is_input_error(&self) -> bool {
        match self {
            DiagError::Latents(e) => e.is_input_error(),
            DiagError::Checkpoint(_) | DiagError::Input(_) => true,
            DiagError::Io { .. } => false,
        }
    }
}

/// What a result file says about one measured world model.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelInfo {
    /// The label on tables and figures.
    pub label: String,
    /// The checkpoint folder (`None` for `random-init`).
    pub checkpoint: Option<PathBuf>,
    /// SHA-256 of the checkpoint's weights (`None` for `random-init`).
    pub weights_sha256: Option<String>,
    /// The predictor's shape.
    pub config: PredictorConfig,
    /// Its parameter count.
    pub parameters: usize,
}

/// A predictor ready to imagine futures of one cache's latents.
#[derive(Debug)]
pub struct WorldModel {
    /// Identity and shape.
    pub info: ModelInfo,
    /// The predictor.
    pub checkpoint: Checkpoint,
    /// The statistics latents are standardised with (the training cache's).
    pub standardiser: Standardiser,
}

impl WorldModel {
    /// The predictor.
    pub fn predictor(&self) -> &Predictor {
        &self.checkpoint.predictor
    }
}

/// Splits `label=path` into its parts; a bare path is labelled by its folder
/// name, `random-init` by itself.
pub fn parse_model_spec(spec: &str) -> (String, String) {
    if let Some((label, path)) = spec.split_once('=') {
        return (label.to_string(), path.to_string());
    }
    let label = Path::new(spec)
        .file_name()
        .map_or_else(|| spec.to_string(), |n| n.to_string_lossy().into_owned());
    (label, spec.to_string())
}

/// Loads every model of `specs` (each `[label=]DIR` or `random-init`) for
/// evaluation on `cache`. `random-init`, the untrained control, takes the
/// shape of the first checkpoint folder in `specs` (the protocol's baseline
/// for the cache's latents when there is none) and weights seeded with
/// `seed`. Refuses checkpoints trained on other latents than the cache's
/// (another encoder, weights or token reduction), which also refuses
/// checkpoints of different latent specs passed together; labels must be
/// distinct.
pub fn load_models(
    specs: &[String],
    cache: &LatentCache,
    seed: i64,
    device: Device,
) -> Result<Vec<WorldModel>, DiagError> {
    if specs.is_empty() {
        return Err(DiagError::Input(
            "--checkpoint: give at least one checkpoint folder (or random-init)".into(),
        ));
    }
    let parsed: Vec<(String, String)> = specs.iter().map(|s| parse_model_spec(s)).collect();
    for (i, (label, _)) in parsed.iter().enumerate() {
        if parsed[..i].iter().any(|(l, _)| l == label) {
            return Err(DiagError::Input(format!(
                "--checkpoint: two models are labelled `{label}`; name them with LABEL=DIR"
            )));
        }
    }
    let mut loaded: Vec<Option<WorldModel>> = Vec::new();
    for (label, path) in &parsed {
        loaded.push(match path.as_str() {
            RANDOM_INIT => None,
            dir => Some(load_checkpoint(
                label.clone(),
                Path::new(dir),
                cache,
                device,
            )?),
        });
    }
    let m = &cache.manifest;
    let shape = loaded.iter().flatten().next().map_or_else(
        || PredictorConfig::baseline(m.dim, m.tokens_per_state),
        |w| w.info.config.clone(),
    );
    parsed
        .into_iter()
        .zip(loaded)
        .map(|((label, _), model)| match model {
            Some(model) => Ok(model),
            None => random_init(label, shape.clone(), cache, seed, device),
        })
        .collect()
}

fn random_init(
    label: String,
    config: PredictorConfig,
    cache: &LatentCache,
    seed: i64,
    device: Device,
) -> Result<WorldModel, DiagError> {
    let checkpoint = Checkpoint::random_init(config.clone(), seed, device)
        .map_err(|e| DiagError::Input(format!("random-init: {e}")))?;
    Ok(WorldModel {
        info: ModelInfo {
            label,
            checkpoint: None,
            weights_sha256: None,
            parameters: config.parameter_count(),
            config,
        },
        checkpoint,
        standardiser: Standardiser::of_cache(cache),
    })
}

fn load_checkpoint(
    label: String,
    dir: &Path,
    cache: &LatentCache,
    device: Device,
) -> Result<WorldModel, DiagError> {
    let m = &cache.manifest;
    let checkpoint = Checkpoint::load_for_latents(dir, device, m.dim, m.tokens_per_state)?;
    if let Some(trained_on) = plannable_model::trained_latents(dir)? {
        check_same_latents(dir, &trained_on, m, &cache.dir)?;
    }
    let stats = dir.join(plannable_model::train::STATS_FILE);
    let standardiser = if stats.exists() {
        Standardiser::load(&stats, m.tokens_per_state, m.dim).map_err(DiagError::Input)?
    } else {
        Standardiser::of_cache(cache)
    };
    let weights = dir.join(WEIGHTS_FILE);
    let sha = sha256_file(&weights)?;
    let config = checkpoint.predictor.config().clone();
    Ok(WorldModel {
        info: ModelInfo {
            label,
            checkpoint: Some(dir.to_path_buf()),
            weights_sha256: Some(sha),
            parameters: checkpoint.predictor.parameter_count(),
            config,
        },
        checkpoint,
        standardiser,
    })
}

fn check_same_latents(
    dir: &Path,
    trained: &CacheManifest,
    evaluated: &CacheManifest,
    cache_dir: &Path,
) -> Result<(), DiagError> {
    let fields = [
        (
            "encoder",
            trained.encoder.clone(),
            evaluated.encoder.clone(),
        ),
        (
            "encoder weights",
            format!("{:?}", trained.weights_sha256),
            format!("{:?}", evaluated.weights_sha256),
        ),
        ("tokens", trained.tokens.clone(), evaluated.tokens.clone()),
    ];
    for (field, a, b) in fields {
        if a != b {
            return Err(DiagError::Input(format!(
                "checkpoint {} was trained on latents with {field} {a}, but the cache {} has {b}; \
                 evaluate it on a cache encoded the same way",
                dir.display(),
                cache_dir.display()
            )));
        }
    }
    Ok(())
}

fn sha256_file(path: &Path) -> Result<String, DiagError> {
    plannable_core::fsutil::sha256_file(path).map_err(|e| DiagError::Io {
        action: "read",
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// One successful expert episode of the evaluated cache, standardised for
/// one model: latents `[S, N, D]`, action blocks `[S - 1, 8]` and the
/// low-dimensional state `[S, 7]` (hand, gripper, object).
#[derive(Debug)]
pub struct ExpertEpisode {
    /// The task.
    pub task: String,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// Latent states, standardised.
    pub latents: Tensor,
    /// Action blocks.
    pub actions: Tensor,
    /// Low-dimensional states, row-major `[S, 7]`.
    pub state: Vec<f32>,
}

impl ExpertEpisode {
    /// Control steps (action blocks) `n`; the episode has `n + 1` states.
    pub fn blocks(&self) -> usize {
        self.actions.size()[0] as usize
    }
}

/// The successful expert episodes of `cache` (all splits), standardised with
/// `standardiser`. An episode whose success is not recorded counts as
/// successful only if it ended before the 100-control-step limit (episodes
/// end at success). Refuses a cache without one.
pub fn expert_episodes(
    cache: &LatentCache,
    standardiser: &Standardiser,
) -> Result<Vec<ExpertEpisode>, DiagError> {
    let mut episodes = Vec::new();
    for entry in &cache.index {
        if entry.mode != "expert" {
            continue;
        }
        let succeeded = entry
            .success
            .unwrap_or(entry.states <= plannable_core::protocol::EPISODE_BLOCKS);
        if !succeeded {
            continue;
        }
        let ep = cache.read_episode(entry)?;
        let (latents, actions) = standardiser.episode_tensors(&ep);
        episodes.push(ExpertEpisode {
            task: entry.task.clone(),
            episode_index: entry.episode_index,
            latents,
            actions,
            state: ep.state,
        });
    }
    if episodes.is_empty() {
        return Err(DiagError::Input(format!(
            "{}: the latent cache has no successful expert episode; \
             collect with --expert N and encode it",
            cache.dir.display()
        )));
    }
    Ok(episodes)
}
