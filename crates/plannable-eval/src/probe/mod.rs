//! The prediction-error probe (PROTOCOL.md section 4, "Prediction error"):
//! how far, in millimetres, is the object where the world model imagines it?
//!
//! A ridge decoder ([`linalg`]: standardise, PCA to at most 512 dimensions,
//! ridge alpha 1.0) is fitted from a model's standardised latents, flattened
//! over tokens, to the object position, on at most 8000 states of the
//! training split ([`rows`]); models that standardise latents alike (the
//! usual case: the statistics of one training cache) share one decoder. On
//! every validation transition (expert and random episodes) whose object
//! moves more than 5 mm between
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

use plannable_core::protocol::STATE_DIM;
use plannable_core::InvalidSetting;
use plannable_data::latents::{EpisodeEntry, LatentCache, LatentEpisode, Split};
use plannable_results::diagnostics::curve::{curve_of, tasks_of};
use plannable_results::diagnostics::probe::{
    DecoderInfo, ErrorCurve, ErrorPoint, Estimate, ModelErrors, ProbeConfig, ProbeFindings,
    ProbeKey, ProbeResult, TransitionRecord,
};
use plannable_results::diagnostics::{increasing, list};
use tch::{Device, Kind, Tensor};

use crate::episodes::ExpertEpisode;
use crate::error::DiagError;
use crate::imagine::Imaginer;
use crate::measured::ModelInfo;
use crate::rollouts::{imagine_windows_by_horizon, recorded_blocks, Window};
use linalg::RidgeDecoder;
use rows::{object_position, training_rows};
use transitions::{baseline_errors, distance_mm, transitions, Transition};

/// Start states imagined in one batch.
const REPLAY_BATCH: usize = 64;

/// Measures the probe for every model on `cache`, the linear algebra on
/// `device`, calling `on_progress(done, total)` after each validation episode.
pub fn run_probe<M: Imaginer>(
    cache: &LatentCache,
    models: &[M],
    cfg: &ProbeConfig,
    device: Device,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<ProbeResult<ModelInfo>, DiagError> {
    cfg.validate()?;
    if !cache.manifest.success_labels || cache.manifest.state_dim != STATE_DIM {
        return Err(DiagError::Input(format!(
            "{}: the probe decodes Meta-World's object position from the 7-d simulator state; \
             this cache's dataset records a {}-d state without an object position",
            cache.dir.display(),
            cache.manifest.state_dim
        )));
    }
    let started = Instant::now();
    let lookaheads = increasing(&cfg.lookaheads);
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
        return Err(DiagError::NoMovingObject {
            cache: cache.dir.clone(),
            min_displacement_mm: cfg.min_displacement_mm,
        });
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
        .map(|e| estimate_curve(e, &lookaheads, &records))
        .collect();
    Ok(ProbeResult {
        config: cfg.clone(),
        models: models.iter().map(|m| m.info().clone()).collect(),
        encoder: cache.manifest.encoder.clone(),
        pretrained: cache.manifest.pretrained,
        tokens: cache.manifest.tokens.clone(),
        findings: ProbeFindings {
            decoders: decoder_info,
            training_mean_position: training_mean,
            curves,
            transitions: records,
        },
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Refuses a cache without validation episodes, or lookaheads longer than all of them.
fn check_validation(
    cache: &LatentCache,
    validation: &[&EpisodeEntry],
    lookaheads: &[usize],
) -> Result<(), DiagError> {
    let Some(longest) = validation.iter().map(|e| e.states - 1).max() else {
        return Err(DiagError::NoValidationEpisode {
            cache: cache.dir.clone(),
        });
    };
    if lookaheads[0] > longest {
        return Err(InvalidSetting::new(
            "lookaheads",
            format!(
                "{} is longer than every validation episode of {} (the longest has {longest} \
                 control steps)",
                list(lookaheads),
                cache.dir.display()
            ),
        )
        .into());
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
        split: ep.entry.split,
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

/// The curve of `estimate` over the transitions, with a task curve for every
/// task measured.
fn estimate_curve(
    estimate: Estimate,
    lookaheads: &[usize],
    records: &[TransitionRecord],
) -> ErrorCurve {
    let records: Vec<&TransitionRecord> = records.iter().collect();
    let tasks = tasks_of(&records).into_iter().map(|t| (t, ())).collect();
    let key = ProbeKey {
        label: estimate.label(),
        estimate: estimate.clone(),
    };
    curve_of(
        key,
        lookaheads,
        tasks,
        &records,
        |l, at| ErrorPoint::of(l, &estimate, at),
        |_| (),
    )
}
