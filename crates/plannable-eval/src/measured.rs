//! The models a diagnostic measures: trained checkpoints (or the untrained
//! `random-init` control) opened through [`TrainedModel`], labelled, and
//! checked to have been trained on latents like the evaluated cache's.

use std::path::{Path, PathBuf};

use plannable_data::latents::{CacheManifest, LatentCache};
use plannable_model::{
    Checkpoint, ModelSpec, Predictor, PredictorChoice, PredictorConfig, Standardiser, TrainedModel,
};
use serde::Serialize;
use tch::Device;

use plannable_encoders::vjepa2_ac::is_vjepa2_ac_folder;
use tch::Tensor;

use crate::episodes::ExpertEpisode;
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::released::ReleasedModel;

/// What a result file says about one measured model.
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

/// A labelled predictor ready to imagine futures of one cache's latents.
#[derive(Debug)]
pub struct MeasuredModel {
    /// Identity and shape.
    pub info: ModelInfo,
    /// The predictor.
    pub checkpoint: Checkpoint,
    /// The statistics latents are standardised with (the training cache's).
    pub standardiser: Standardiser,
}

impl MeasuredModel {
    /// The predictor.
    pub fn predictor(&self) -> &Predictor {
        &self.checkpoint.predictor
    }

    /// A checkpoint opened for measurement on `cache`: refused if it was
    /// trained on latents of another encoder, weights or token reduction.
    fn of_trained(
        label: String,
        model: TrainedModel,
        cache: &LatentCache,
    ) -> Result<MeasuredModel, DiagError> {
        check_same_latents(&model.dir, model.trained_on(), &cache.manifest, &cache.dir)?;
        let trained = model.choice == PredictorChoice::Trained;
        let config = model.checkpoint.predictor.config().clone();
        Ok(MeasuredModel {
            info: ModelInfo {
                label,
                checkpoint: trained.then(|| model.dir.clone()),
                weights_sha256: trained.then(|| model.weights_sha256.clone()),
                parameters: model.checkpoint.predictor.parameter_count(),
                config,
            },
            checkpoint: model.checkpoint,
            standardiser: model.standardiser,
        })
    }
}

/// Splits `label=spec` into its parts; a bare checkpoint folder is labelled
/// by its folder name, `random-init` (with or without `:DIR`) by itself.
pub fn parse_labelled(text: &str) -> Result<(String, ModelSpec), DiagError> {
    let (label, spec) = match text.split_once('=') {
        Some((label, spec)) => (Some(label.to_string()), spec),
        None => (None, text),
    };
    let spec: ModelSpec = spec
        .parse()
        .map_err(|e: plannable_model::ModelSpecError| DiagError::Input(e.to_string()))?;
    let label = label.unwrap_or_else(|| match &spec {
        ModelSpec::Trained(dir) => dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        ModelSpec::RandomInit { .. } => plannable_model::RANDOM_INIT.to_string(),
    });
    Ok((label, spec))
}

/// Loads every model of `specs` (each `[LABEL=]DIR`, `[LABEL=]random-init`
/// or `[LABEL=]random-init:DIR`) for evaluation on `cache`. The untrained
/// control takes the shape and statistics of its `DIR`, else of the first
/// checkpoint folder in `specs`; with none at all, the protocol's baseline
/// shape for the cache's latents and the cache's own statistics. Its
/// weights are drawn from `init_seed`. Refuses checkpoints trained on other
/// latents than the cache's; labels must be distinct.
pub fn load_models(
    specs: &[String],
    cache: &LatentCache,
    init_seed: u64,
    device: Device,
) -> Result<Vec<DiagnosticModel>, DiagError> {
    if specs.is_empty() {
        return Err(DiagError::Input(
            "give at least one checkpoint folder (or random-init)".into(),
        ));
    }
    let parsed = specs
        .iter()
        .map(|s| parse_labelled(s))
        .collect::<Result<Vec<_>, _>>()?;
    for (i, (label, _)) in parsed.iter().enumerate() {
        if parsed[..i].iter().any(|(l, _)| l == label) {
            return Err(DiagError::Input(format!(
                "two models are labelled `{label}`; name them with LABEL=DIR"
            )));
        }
    }
    let first_folder: Option<PathBuf> = parsed.iter().find_map(|(_, spec)| match spec {
        ModelSpec::Trained(dir) if !is_vjepa2_ac_folder(dir) => Some(dir.clone()),
        _ => None,
    });
    parsed
        .into_iter()
        .map(|(label, spec)| {
            if let ModelSpec::Trained(dir) = &spec {
                if is_vjepa2_ac_folder(dir) {
                    let model = ReleasedModel::open(label, dir, cache, device)?;
                    return Ok(DiagnosticModel::Released(Box::new(model)));
                }
            }
            let (dir, choice) = match spec {
                ModelSpec::Trained(dir) => (Some(dir), PredictorChoice::Trained),
                ModelSpec::RandomInit { shape_of } => (
                    shape_of.or_else(|| first_folder.clone()),
                    PredictorChoice::RandomInit { seed: init_seed },
                ),
            };
            let measured = match dir {
                Some(dir) => {
                    let model = TrainedModel::open(&dir, choice, device)?;
                    MeasuredModel::of_trained(label, model, cache)
                }
                None => baseline_random_init(label, cache, init_seed, device),
            };
            measured.map(|m| DiagnosticModel::Trained(Box::new(m)))
        })
        .collect()
}

/// A model a diagnostic measures: a plannable checkpoint (or its untrained
/// control), or a released world model with its own predictor.
pub enum DiagnosticModel {
    /// A checkpoint of `plannable train`, or `random-init`.
    Trained(Box<MeasuredModel>),
    /// The released V-JEPA 2-AC (a `convert-weights --encoder vjepa2-ac` folder).
    Released(Box<ReleasedModel>),
}

impl std::fmt::Debug for DiagnosticModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self {
            DiagnosticModel::Trained(_) => "Trained",
            DiagnosticModel::Released(_) => "Released",
        };
        f.debug_tuple(kind).field(&self.info().label).finish()
    }
}

impl DiagnosticModel {
    fn imaginer(&self) -> &dyn Imaginer {
        match self {
            DiagnosticModel::Trained(m) => m.as_ref(),
            DiagnosticModel::Released(m) => m.as_ref(),
        }
    }
}

impl Imaginer for DiagnosticModel {
    fn imagine(&self, episode: &ExpertEpisode, start: usize, candidates: &Tensor) -> Tensor {
        self.imaginer().imagine(episode, start, candidates)
    }

    fn imagine_windows(
        &self,
        episode: &ExpertEpisode,
        starts: &[usize],
        candidates: &Tensor,
    ) -> Tensor {
        self.imaginer().imagine_windows(episode, starts, candidates)
    }

    fn history(&self) -> usize {
        self.imaginer().history()
    }

    fn info(&self) -> &ModelInfo {
        self.imaginer().info()
    }

    fn standardiser(&self) -> &Standardiser {
        self.imaginer().standardiser()
    }

    fn demonstrations(&self, cache: &LatentCache) -> Result<Vec<ExpertEpisode>, DiagError> {
        self.imaginer().demonstrations(cache)
    }
}

/// The untrained control with no checkpoint to copy: the protocol's
/// baseline shape for the cache's latents, standardised with the cache's
/// statistics.
fn baseline_random_init(
    label: String,
    cache: &LatentCache,
    seed: u64,
    device: Device,
) -> Result<MeasuredModel, DiagError> {
    let m = &cache.manifest;
    let config = PredictorConfig {
        action_dim: m.block_dim(),
        ..PredictorConfig::baseline(m.dim, m.tokens_per_state)
    };
    let checkpoint = Checkpoint::random_init(config.clone(), seed as i64, device)
        .map_err(|e| DiagError::Input(format!("random-init: {e}")))?;
    Ok(MeasuredModel {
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
        (
            "latent_dim",
            trained.dim.to_string(),
            evaluated.dim.to_string(),
        ),
        (
            "tokens_per_state",
            trained.tokens_per_state.to_string(),
            evaluated.tokens_per_state.to_string(),
        ),
        (
            "action dimension",
            trained.action_dim.to_string(),
            evaluated.action_dim.to_string(),
        ),
        (
            "steps per action block",
            trained.env_steps_per_state.to_string(),
            evaluated.env_steps_per_state.to_string(),
        ),
        (
            "state dimension",
            trained.state_dim.to_string(),
            evaluated.state_dim.to_string(),
        ),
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
