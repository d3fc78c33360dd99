//! `plannable bench control-step`: the wall time of one learned-model
//! control step — encode the new observation, plan (CEM through the
//! KV-cached rollout), execute the block with its frames — and the share of
//! each part, for an encoder and token pooling with the baseline predictor
//! (width 256, 4 blocks, 4 heads; untrained, unit statistics: weights and
//! values do not change the time), or for trained checkpoints as `plan
//! model` loads them (their own encoder or privileged state, their own
//! predictor size; nothing is rendered for a state critic).

use crate::predictor::rollout_flops;
use plannable_encoders::zoo::{self, ZooError};
use plannable_encoders::{TokenSpec, TokenSpecError};
use plannable_model::{Checkpoint, Distance, PredictorChoice, PredictorConfig};
use plannable_plan::cem::{Cem, CemConfig};
use plannable_plan::closed_loop::{
    record_demonstration, run_closed_loop, Demonstrations, LoopConfig, PlanEpisode,
};
use plannable_plan::live_encoder::LiveEncoder;
use plannable_plan::model_planner::{Feedback, ModelLoopConfig, ModelPlanError, ModelPlanner};
use plannable_plan::select::Search;
use plannable_plan::targets::TargetSpec;
use plannable_plan::world_model::{LiveWorldModel, WorldModelError, WorldModelSpec, ENCODE_BATCH};
use plannable_sim::{MetaWorld, PythonEnv, RenderSettings, SimError, Task};
use serde::Serialize;
use std::path::PathBuf;
use tch::Device;

/// What to measure.
#[derive(Clone, Debug)]
pub struct ControlStepBenchConfig {
    /// The task the steps run on (episode 0's reset, seed 10000).
    pub task: Task,
    /// The encoder, by its zoo name.
    pub encoder: String,
    /// Its weights, if it has any.
    pub encoder_weights: Option<PathBuf>,
    /// The token poolings to measure, one row each.
    pub tokens: Vec<TokenSpec>,
    /// Trained checkpoints to measure instead, one row each (`encoder`,
    /// `encoder_weights` naming the weights of a pretrained encoder's
    /// checkpoint, and `tokens` then do not apply).
    pub checkpoints: Vec<PathBuf>,
    /// The CEM search of every decision.
    pub cem: CemConfig,
    /// Control steps timed per row (after two warm-up steps).
    pub steps: usize,
    /// Where the encoder and the predictor run.
    pub device: Device,
    /// libtorch intra-op threads (`None`: libtorch's default).
    pub threads: Option<usize>,
}

/// One measured world model.
#[derive(Clone, Debug, Serialize)]
pub struct ControlStepRow {
    /// The predictor measured: `baseline (untrained)` or the checkpoint folder.
    pub model: String,
    /// The predictor's width x blocks x heads.
    pub predictor: String,
    /// The encoder as it names itself.
    pub encoder: String,
    /// The token pooling.
    pub tokens: String,
    /// Tokens per latent state.
    pub tokens_per_state: usize,
    /// Width of a token.
    pub latent_dim: usize,
    /// The CEM budget, candidates x rollout steps x iterations.
    pub budget: String,
    /// libtorch's intra-op threads.
    pub threads: i32,
    /// Control steps timed.
    pub steps: usize,
    /// Mean wall time of one control step (the episode's reset left out), milliseconds.
    pub ms_per_step: f64,
    /// The predictor's achieved rate in its rollouts: analytic FLOPs of the
    /// decisions ([`rollout_flops`] x iterations) over the `predict` time, GFLOP/s.
    pub predict_gflop_per_s: f64,
    /// Share of the control steps' wall time by part: `encode`, `localise`,
    /// `predict`, `cem`, `execute` (simulator, rendering and IPC) and
    /// `other` (the rest: latent history, frame bookkeeping, the loop).
    pub shares: Vec<(String, f64)>,
}

/// What can stop the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum ControlStepBenchError {
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The encoder could not be loaded.
    #[error(transparent)]
    Encoder(#[from] ZooError),
    /// A pooling does not fit the encoder.
    #[error(transparent)]
    Tokens(#[from] TokenSpecError),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] ModelPlanError),
    /// A checkpoint could not be loaded.
    #[error(transparent)]
    Model(#[from] WorldModelError),
}

impl plannable_core::Classify for ControlStepBenchError {
    fn is_input_error(&self) -> bool {
        match self {
            ControlStepBenchError::Sim(e) => e.is_input_error(),
            ControlStepBenchError::Encoder(e) => e.is_input_error(),
            ControlStepBenchError::Tokens(_) => true,
            ControlStepBenchError::Plan(e) => e.is_input_error(),
            ControlStepBenchError::Model(e) => e.is_input_error(),
        }
    }
}

/// The untrained baseline world model on `cfg`'s encoder with `tokens`.
fn baseline_model(
    cfg: &ControlStepBenchConfig,
    tokens: TokenSpec,
) -> Result<LiveWorldModel, ControlStepBenchError> {
    let loaded = zoo::load(&cfg.encoder, cfg.encoder_weights.as_deref(), cfg.device)?;
    let (grid, dim) = loaded.encoder.output_shape();
    tokens.check(grid)?;
    let predictor = PredictorConfig::baseline(dim, tokens.tokens());
    let checkpoint = Checkpoint::random_init(predictor, 0, cfg.device)
        .expect("the baseline configuration is valid");
    let encoder = LiveEncoder::unstandardised(loaded.encoder, tokens, cfg.device, ENCODE_BATCH);
    Ok(LiveWorldModel {
        encoder,
        checkpoint,
    })
}

/// The world models `cfg` measures, each with its label and pooling: the
/// trained checkpoints when there are any, else the untrained baseline on
/// each pooling.
fn models(
    cfg: &ControlStepBenchConfig,
) -> Result<Vec<(String, String, LiveWorldModel)>, ControlStepBenchError> {
    if cfg.checkpoints.is_empty() {
        return cfg
            .tokens
            .iter()
            .map(|&tokens| {
                let model = baseline_model(cfg, tokens)?;
                Ok(("baseline (untrained)".into(), tokens.to_string(), model))
            })
            .collect();
    }
    cfg.checkpoints
        .iter()
        .map(|dir| {
            let spec = WorldModelSpec {
                checkpoint: dir.clone(),
                predictor: PredictorChoice::Trained,
                encoder_weights: cfg.encoder_weights.clone(),
                device: cfg.device,
                precision: Default::default(),
            };
            let (model, identity) = LiveWorldModel::load(&spec)?;
            Ok((dir.display().to_string(), identity.tokens, model))
        })
        .collect()
}

/// Times `cfg.steps` MPC control steps (subgoal L = 5, observations every
/// step) for each world model (see [`ControlStepBenchConfig::checkpoints`]),
/// after two warm-up steps.
pub fn bench_control_step(
    python: &PythonEnv,
    cfg: &ControlStepBenchConfig,
) -> Result<Vec<ControlStepRow>, ControlStepBenchError> {
    if let Some(threads) = cfg.threads {
        tch::set_num_threads(threads as i32);
    }
    let ep = PlanEpisode {
        task: cfg.task,
        episode: 0,
        seed: 10_000,
    };
    let target = TargetSpec::Subgoal { lookahead: 5 };
    let model_loop = ModelLoopConfig {
        feedback: Feedback::Mpc,
        observe_every: 1,
        distance: Distance::Cosine,
    };
    let mut rows = Vec::new();
    for (label, tokens, model) in models(cfg)? {
        let render = model.encoder.needs_frames();
        let mut env = MetaWorld::open(
            python,
            cfg.task,
            render.then(RenderSettings::default).as_ref(),
        )?;
        let demos = Demonstrations {
            own: record_demonstration(&mut env, cfg.task, ep.seed, 200, render)?,
            other: None,
        };
        let mut outcome = None;
        for steps in [2, cfg.steps] {
            let loop_cfg = LoopConfig {
                max_steps: 2 * steps,
                plan_seed: 0,
            };
            let mut planner = ModelPlanner::new(
                &model,
                Search::Cem(Cem::new(cfg.cem.clone())),
                target.clone(),
                model_loop.clone(),
                &demos,
                &loop_cfg,
                &ep,
            )?;
            outcome = Some(run_closed_loop(
                &mut env,
                &ep,
                &demos.own,
                &loop_cfg,
                &mut planner,
                None,
            )?);
        }
        let outcome = outcome.expect("the timed run ran");
        let seconds = |part: &str| {
            outcome
                .timing
                .iter()
                .find(|(p, _)| p == part)
                .map_or(0.0, |(_, s)| *s)
        };
        // The control steps' time: the episode but its reset (the first
        // observation's encoding stays in: one encoding per control step).
        let wall = (outcome.wall_s - seconds("reset")).max(1e-9);
        let mut shares: Vec<(String, f64)> = outcome
            .timing
            .iter()
            .filter(|(part, _)| part != "encode_demo" && part != "reset")
            .map(|(part, s)| (part.clone(), s / wall))
            .collect();
        let counted: f64 = shares.iter().map(|(_, s)| s).sum();
        shares.push(("other".into(), (1.0 - counted).max(0.0)));
        let predictor = model.checkpoint.predictor.config();
        let c = &cfg.cem;
        let flops = (outcome.decisions * c.iterations) as f64
            * rollout_flops(predictor, predictor.history, c.horizon, c.candidates);
        rows.push(ControlStepRow {
            model: label,
            predictor: format!(
                "{}x{}x{}",
                predictor.width, predictor.depth, predictor.heads
            ),
            encoder: model.encoder.name().to_string(),
            tokens,
            tokens_per_state: predictor.tokens_per_state,
            latent_dim: predictor.latent_dim,
            budget: cfg.cem.budget(),
            threads: tch::get_num_threads(),
            steps: outcome.decisions,
            ms_per_step: wall * 1e3 / outcome.decisions.max(1) as f64,
            predict_gflop_per_s: flops / seconds("predict").max(1e-9) / 1e9,
            shares,
        });
    }
    Ok(rows)
}
