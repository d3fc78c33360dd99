//! The prediction-error probe (PROTOCOL.md section 4, "Prediction error"):
//! how far, in millimetres, is the object where the world model imagines it?
//!
//! A ridge decoder ([`linalg`]: standardise, PCA to at most 512 dimensions,
//! ridge alpha 1.0) is fitted from a model's standardised latents, flattened
//! over tokens, to the object position, on at most 8000 states of the
//! training split ([`rows`]); models that standardise latents alike (the
//! usual case: the statistics of one training cache) share one decoder. On every validation transition
//! (expert and random episodes) whose object moves more than 5 mm between
//! `t` and `t + L` ([`transitions`]), the predictor rolls the recorded
//! blocks `t .. t + L - 1` out from the real history (all starts of an
//! episode in a few batches, [`crate::rollouts`]); the
//! decoded imagined state is compared with the real object position at
//! `t + L` by Euclidean distance. Beside each model: the decoder applied to
//! the real latent at `t + L` (the decoder's own floor: no model can be
//! decoded more accurately than that), and the no-motion, constant-velocity
//! and predict-the-mean baselines. Errors average within a task, then over
//! tasks with equal weight (like the range).

pub mod linalg;
pub mod rows;
pub mod transitions;

use std::time::Instant;

use plannable_data::latents::{LatentCache, LatentEpisode, Split};
use serde::Serialize;
use tch::{Device, Kind, Tensor};

use crate::episodes::ExpertEpisode;
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use crate::range::aggregate::task_weighted_mean;
use crate::rollouts::{imagine_windows_by_horizon, recorded_blocks, Window};
use linalg::RidgeDecoder;
use rows::{object_position, training_rows};
use transitions::{baseline_errors, distance_mm, transitions, Transition};

/// Start states imagined in one batch.
const REPLAY_BATCH: usize = 64;

/// Every setting of a probe measurement; the default is the protocol's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeConfig {
    /// The target lookaheads `L`.
    pub lookaheads: Vec<usize>,
    /// The most training states the decoder is fitted on.
    pub max_rows: usize,
    /// The most principal components it keeps.
    pub max_components: usize,
    /// The ridge penalty.
    pub alpha: f64,
    /// A transition counts only if the object moves more than this (mm).
    pub min_displacement_mm: f64,
    /// The seed of the decoder's row sample.
    pub seed: u64,
}

impl Default for ProbeConfig {
    fn default() -> ProbeConfig {
        ProbeConfig {
            lookaheads: vec![1, 2, 3, 5, 10, 20],
            max_rows: 8000,
            max_components: 512,
            alpha: 1.0,
            min_displacement_mm: 5.0,
            seed: 0,
        }
    }
}

impl ProbeConfig {
    fn validate(&self) -> Result<(), DiagError> {
        let input = |m: &str| Err(DiagError::Input(m.into()));
        if self.lookaheads.is_empty() || self.lookaheads.contains(&0) {
            return input("--lookahead: give positive lookaheads, e.g. 1,2,3,5,10,20");
        }
        if self.max_rows == 0 {
            return input("--max-rows: the decoder needs at least one training row");
        }
        if self.max_components == 0 {
            return input("--max-components: keep at least one principal component");
        }
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return input("--alpha: the ridge penalty must be a finite number >= 0");
        }
        if !(self.min_displacement_mm.is_finite() && self.min_displacement_mm >= 0.0) {
            return input("--min-displacement: give a displacement in mm >= 0, e.g. 5");
        }
        Ok(())
    }

    fn sorted_lookaheads(&self) -> Vec<usize> {
        let mut l = self.lookaheads.clone();
        l.sort_unstable();
        l.dedup();
        l
    }
}

/// What predicts the object position at `t + L`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Estimate {
    /// The decoder applied to the model's imagined state `t + L`.
    Imagined {
        /// The model's label.
        model: String,
    },
    /// The decoder applied to the real state `t + L` (its own floor).
    DecoderFloor {
        /// The models whose decoder it is (models standardising latents
        /// alike share one).
        models: Vec<String>,
    },
    /// `p_t`.
    NoMotion,
    /// `p_t + L (p_t - p_{t-1})`.
    ConstantVelocity,
    /// The training rows' mean position.
    TrainingMean,
}

impl Estimate {
    /// The label on tables and figures.
    pub fn label(&self) -> String {
        match self {
            Estimate::Imagined { model } => format!("{model}: imagined state, decoded"),
            Estimate::DecoderFloor { models } => {
                format!("{}: real state, decoded (decoder floor)", models.join(", "))
            }
            Estimate::NoMotion => "no-motion baseline".into(),
            Estimate::ConstantVelocity => "constant-velocity baseline".into(),
            Estimate::TrainingMean => "predict-the-mean baseline".into(),
        }
    }

    /// Whether this is a reference rather than a model's prediction.
    pub fn is_reference(&self) -> bool {
        !matches!(self, Estimate::Imagined { .. })
    }

    /// This estimate's error on a transition.
    pub fn error_mm(&self, r: &TransitionRecord) -> f64 {
        let of = |model: &str| {
            r.models
                .iter()
                .find(|m| m.model == model)
                .expect("every model measures every transition")
        };
        match self {
            Estimate::Imagined { model } => of(model).imagined_mm,
            Estimate::DecoderFloor { models } => of(&models[0]).decoder_floor_mm,
            Estimate::NoMotion => r.no_motion_mm,
            Estimate::ConstantVelocity => r.constant_velocity_mm,
            Estimate::TrainingMean => r.training_mean_mm,
        }
    }
}

/// One model's errors on one transition.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelErrors {
    /// The model's label.
    pub model: String,
    /// The decoded imagined state's error, mm.
    pub imagined_mm: f64,
    /// The decoded real state's error, mm.
    pub decoder_floor_mm: f64,
}

/// One validation transition's errors.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionRecord {
    /// The task.
    pub task: String,
    /// Expert or random.
    pub mode: String,
    /// The dataset's episode index.
    pub episode_index: u64,
    /// The start state `t`.
    pub start: usize,
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// How far the object moves from `t` to `t + L`, mm.
    pub displacement_mm: f64,
    /// The no-motion baseline's error, mm.
    pub no_motion_mm: f64,
    /// The constant-velocity baseline's error, mm.
    pub constant_velocity_mm: f64,
    /// The predict-the-mean baseline's error, mm.
    pub training_mean_mm: f64,
    /// Per model, in the order measured.
    pub models: Vec<ModelErrors>,
}

/// One point of an error curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorPoint {
    /// The target lookahead `L`.
    pub lookahead: usize,
    /// The mean Euclidean error in mm (`None` without a transition).
    pub error_mm: Option<f64>,
    /// Transitions measured.
    pub transitions: usize,
    /// Tasks with a transition.
    pub tasks: usize,
}

/// One task's error curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskErrors {
    /// The task.
    pub task: String,
    /// By lookahead.
    pub points: Vec<ErrorPoint>,
}

/// One estimate's error by lookahead.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorCurve {
    /// What predicts.
    pub estimate: Estimate,
    /// Its label.
    pub label: String,
    /// Over tasks with equal weight.
    pub points: Vec<ErrorPoint>,
    /// Per task.
    pub tasks: Vec<TaskErrors>,
}

/// A fitted decoder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DecoderInfo {
    /// The models whose standardised latents it reads (models with the same
    /// standardisation share one decoder).
    pub models: Vec<String>,
    /// The training states it was fitted on.
    pub rows: usize,
    /// The training states there were to draw from.
    pub available_rows: usize,
    /// Input features (tokens x width).
    pub features: usize,
    /// Principal components kept.
    pub components: usize,
    /// Its mean Euclidean error on its own fitting rows, mm.
    pub fit_error_mm: f64,
}

/// Everything a probe measurement produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeResult {
    /// The settings.
    pub config: ProbeConfig,
    /// The models measured.
    pub models: Vec<ModelInfo>,
    /// The encoder of the evaluated cache.
    pub encoder: String,
    /// Whether that encoder is pretrained.
    pub pretrained: bool,
    /// The cache's token reduction.
    pub tokens: String,
    /// The decoders, one per distinct standardisation of the models.
    pub decoders: Vec<DecoderInfo>,
    /// The predict-the-mean baseline's position (metres).
    pub training_mean_position: [f64; 3],
    /// Per model its imagined curve, per decoder its floor, then the baselines.
    pub curves: Vec<ErrorCurve>,
    /// Every measured transition.
    pub transitions: Vec<TransitionRecord>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Measures the probe for every model on `cache`, the linear algebra on
/// `device`, calling `on_progress(done, total)` after each validation episode.
pub fn run_probe<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &ProbeConfig,
    device: Device,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<ProbeResult, DiagError> {
    cfg.validate()?;
    let started = Instant::now();
    let lookaheads = cfg.sorted_lookaheads();
    let validation: Vec<_> = cache
        .index
        .iter()
        .filter(|e| e.split == Split::Validation)
        .collect();
    check_validation(cache, &validation, &lookaheads)?;
    let rows = training_rows(cache, cfg.max_rows, cfg.seed)?;
    let training_mean = rows.mean_position();
    let (decoders, decoder_info, decoder_of) = fit_decoders(models, &rows, cfg, device);
    let history = models.iter().map(|m| m.history()).max().unwrap_or(1);
    let first_start = history.max(2) - 1;
    let mut records = Vec::new();
    for (i, entry) in validation.iter().enumerate() {
        let ep = cache.read_episode(entry)?;
        let n = entry.states - 1;
        let found = transitions(
            &ep.state,
            n,
            first_start,
            &lookaheads,
            cfg.min_displacement_mm,
        );
        let per_model: Vec<Vec<ModelErrors>> = models
            .iter()
            .zip(&decoder_of)
            .map(|(m, &d)| model_errors(m, &decoders[d], &ep, &found))
            .collect();
        for (j, tr) in found.iter().enumerate() {
            let b = baseline_errors(&ep.state, *tr, training_mean);
            records.push(TransitionRecord {
                task: entry.task.clone(),
                mode: entry.mode.clone(),
                episode_index: entry.episode_index,
                start: tr.start,
                lookahead: tr.lookahead,
                displacement_mm: tr.displacement_mm,
                no_motion_mm: b.no_motion_mm,
                constant_velocity_mm: b.constant_velocity_mm,
                training_mean_mm: b.training_mean_mm,
                models: per_model.iter().map(|errors| errors[j].clone()).collect(),
            });
        }
        on_progress(i + 1, validation.len());
    }
    if records.is_empty() {
        return Err(DiagError::Input(format!(
            "{}: no validation transition moves the object more than {} mm within any \
             --lookahead; the probe needs validation episodes in which the object moves \
             (or a lower --min-displacement)",
            cache.dir.display(),
            cfg.min_displacement_mm
        )));
    }
    let mut estimates: Vec<Estimate> = models
        .iter()
        .map(|m| Estimate::Imagined {
            model: m.info().label.clone(),
        })
        .collect();
    estimates.extend(decoder_info.iter().map(|d| Estimate::DecoderFloor {
        models: d.models.clone(),
    }));
    estimates.extend([
        Estimate::NoMotion,
        Estimate::ConstantVelocity,
        Estimate::TrainingMean,
    ]);
    let curves = estimates
        .into_iter()
        .map(|e| curve_of(e, &lookaheads, &records))
        .collect();
    Ok(ProbeResult {
        config: cfg.clone(),
        models: models.iter().map(|m| m.info().clone()).collect(),
        encoder: cache.manifest.encoder.clone(),
        pretrained: cache.manifest.pretrained,
        tokens: cache.manifest.tokens.clone(),
        decoders: decoder_info,
        training_mean_position: training_mean,
        curves,
        transitions: records,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Refuses a cache without validation episodes, or lookaheads longer than all of them.
fn check_validation(
    cache: &LatentCache,
    validation: &[&plannable_data::latents::EpisodeEntry],
    lookaheads: &[usize],
) -> Result<(), DiagError> {
    let Some(longest) = validation.iter().map(|e| e.states - 1).max() else {
        return Err(DiagError::Input(format!(
            "{}: the latent cache has no validation episode (every fifth episode of a task \
             validates); collect at least 5 episodes of a task",
            cache.dir.display()
        )));
    };
    if lookaheads[0] > longest {
        return Err(DiagError::Input(format!(
            "--lookahead: every lookahead is longer than every validation episode of {} \
             (the longest has {longest} control steps)",
            cache.dir.display()
        )));
    }
    Ok(())
}

/// Fits one decoder per distinct standardisation of the models' latents
/// (a model standardising exactly like an earlier one shares its decoder);
/// returns the decoders, what the results say about them, and each model's
/// decoder.
fn fit_decoders<M: Imaginer>(
    models: &[M],
    rows: &rows::TrainingRows,
    cfg: &ProbeConfig,
    device: Device,
) -> (Vec<RidgeDecoder>, Vec<DecoderInfo>, Vec<usize>) {
    let (mut decoders, mut info, mut decoder_of) =
        (Vec::new(), Vec::<DecoderInfo>::new(), Vec::new());
    // A per-dimension affine map is fixed by its images of 0 and 1.
    let probe = Tensor::stack(
        &[
            rows.latents.get(0).zeros_like(),
            rows.latents.get(0).ones_like(),
        ],
        0,
    );
    let mut keys: Vec<Tensor> = Vec::new();
    for model in models {
        let label = model.info().label.clone();
        let key = model.standardiser().apply(&probe);
        if let Some(d) = keys.iter().position(|k| k.equal(&key)) {
            info[d].models.push(label);
            decoder_of.push(d);
            continue;
        }
        let x = model
            .standardiser()
            .apply(&rows.latents)
            .reshape([rows.count() as i64, -1])
            .to_device(device);
        let decoder = RidgeDecoder::fit(&x, &rows.positions, cfg.max_components, cfg.alpha);
        let fitted = positions_of(&decoder.predict(&x));
        let truth = positions_of(&rows.positions);
        let fit_error_mm = fitted
            .iter()
            .zip(&truth)
            .map(|(a, b)| distance_mm(*a, *b))
            .sum::<f64>()
            / truth.len() as f64;
        info.push(DecoderInfo {
            models: vec![label],
            rows: rows.count(),
            available_rows: rows.available,
            features: x.size()[1] as usize,
            components: decoder.components(),
            fit_error_mm,
        });
        decoder_of.push(decoders.len());
        decoders.push(decoder);
        keys.push(key);
    }
    (decoders, info, decoder_of)
}

/// `[R, 3]` positions as rows.
fn positions_of(t: &Tensor) -> Vec<[f64; 3]> {
    let v: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).reshape([-1])).expect("f64 positions");
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// One model's errors on an episode's transitions, in their order.
fn model_errors(
    model: &impl Imaginer,
    decoder: &RidgeDecoder,
    ep: &LatentEpisode,
    found: &[Transition],
) -> Vec<ModelErrors> {
    if found.is_empty() {
        return Vec::new();
    }
    let (latents, actions) = model.standardiser().episode_tensors(ep);
    // The episode as imaginers read it (a validation episode of any mode).
    let episode = ExpertEpisode {
        task: ep.entry.task.clone(),
        episode_index: ep.entry.episode_index,
        latents,
        actions,
        state: ep.state.clone(),
    };
    // One window per start, as long as its farthest lookahead (transitions
    // are ordered by start, then lookahead).
    let mut windows: Vec<Window> = Vec::new();
    for t in found {
        match windows.last_mut() {
            Some(w) if w.start == t.start => w.horizon = t.lookahead,
            _ => windows.push(Window {
                start: t.start,
                horizon: t.lookahead,
            }),
        }
    }
    let imagined = imagine_windows_by_horizon(model, &episode, &windows, 1, REPLAY_BATCH, |w| {
        recorded_blocks(&episode, w)
    });
    let endpoints: Vec<Tensor> = found
        .iter()
        .map(|t| {
            let w = windows
                .iter()
                .position(|w| w.start == t.start)
                .expect("a window per start");
            imagined[w]
                .get(0)
                .get(t.lookahead as i64 - 1)
                .to_device(Device::Cpu)
        })
        .collect();
    let flat = |t: Tensor| t.reshape([found.len() as i64, -1]);
    let imagined = positions_of(&decoder.predict(&flat(Tensor::stack(&endpoints, 0))));
    let targets: Vec<i64> = found
        .iter()
        .map(|t| (t.start + t.lookahead) as i64)
        .collect();
    let real = episode
        .latents
        .index_select(0, &Tensor::from_slice(&targets));
    let floor = positions_of(&decoder.predict(&flat(real)));
    found
        .iter()
        .zip(imagined.iter().zip(&floor))
        .map(|(t, (im, fl))| {
            let truth = object_position(&ep.state, t.start + t.lookahead);
            ModelErrors {
                model: model.info().label.clone(),
                imagined_mm: distance_mm(*im, truth),
                decoder_floor_mm: distance_mm(*fl, truth),
            }
        })
        .collect()
}

fn point_of(lookahead: usize, estimate: &Estimate, records: &[&TransitionRecord]) -> ErrorPoint {
    let (_, counts, error_mm) = task_weighted_mean(
        records
            .iter()
            .map(|r| (r.task.as_str(), estimate.error_mm(r))),
    );
    ErrorPoint {
        lookahead,
        error_mm,
        transitions: records.len(),
        tasks: counts.len(),
    }
}

fn curve_of(estimate: Estimate, lookaheads: &[usize], records: &[TransitionRecord]) -> ErrorCurve {
    let points_for = |task: Option<&str>| -> Vec<ErrorPoint> {
        lookaheads
            .iter()
            .map(|&l| {
                let at: Vec<&TransitionRecord> = records
                    .iter()
                    .filter(|r| r.lookahead == l && task.is_none_or(|t| r.task == t))
                    .collect();
                point_of(l, &estimate, &at)
            })
            .collect()
    };
    let mut tasks: Vec<&str> = records.iter().map(|r| r.task.as_str()).collect();
    tasks.sort_unstable();
    tasks.dedup();
    ErrorCurve {
        label: estimate.label(),
        points: points_for(None),
        tasks: tasks
            .into_iter()
            .map(|task| TaskErrors {
                task: task.to_string(),
                points: points_for(Some(task)),
            })
            .collect(),
        estimate,
    }
}
