//! `plannable collect`: rendered Meta-World episodes (scripted expert or
//! random actions) into a LeRobot v3 dataset, in parallel workers, resumable.
//!
//! The collection plan is every (task, mode, episode) in that nesting order.
//! Finished episodes are committed to the dataset strictly in plan order (a
//! result that arrives early waits for its predecessors), so the dataset's
//! episode indices do not depend on `--jobs` or on timing. A rerun of the same
//! command opens the dataset, skips the episodes it already holds (matched by
//! their `plannable/task`, `plannable/mode` and `plannable/episode` columns)
//! and runs the rest; a kill loses at most the episodes in flight.

use crate::episode::{run_episode, EpisodeSpec, Mode, RandomActions, RecordedEpisode};
use plannable_core::protocol::{EPISODE_ENV_STEPS, EVAL_SEED_BASE, OBS_DIM, STATE_DIM};
use plannable_core::Classify;
use plannable_data::columns::{
    ACTION_KEY, DONE_KEY, ENV_STATE_KEY, FPS, IMAGE_KEY, REWARD_KEY, STATE_KEY, SUCCESS_KEY,
};
use plannable_data::lerobot::{
    encode_png_rgb, DatasetError, DatasetInfo, Dtype, Episode, EpisodeBuffer, ExtraValue,
    FeatureSpec, LeRobotWriter,
};
use plannable_sim::{
    AppliedRender, JobError, MetaWorld, Pool, PoolItem, PythonEnv, RenderSettings, SimError, Task,
    WorkerInfo,
};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to collect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// The tasks, in plan order.
    pub tasks: Vec<String>,
    /// Episodes per task for each mode, planned in the map's (the modes')
    /// order. Not part of the dataset's recorded settings (a rerun may raise
    /// them).
    pub episodes: BTreeMap<Mode, u64>,
    /// Episode `e` resets with `seed_base + e`.
    pub seed_base: u64,
    /// Env-step limit per episode.
    pub max_steps: usize,
    /// End an episode at its first success.
    pub stop_on_success: bool,
    /// How random-mode actions are drawn.
    pub random_actions: RandomActions,
    /// Seed of the random-action streams.
    pub action_seed: u64,
    /// Rendering asked for.
    pub render: RenderSettings,
}

impl Default for CollectConfig {
    /// Nothing to collect yet (no task, no episode), with the protocol's
    /// settings: reset seeds from the evaluation base, episodes of the
    /// protocol's length ending at the first success, uniform random actions
    /// from seed 0, the default rendering.
    fn default() -> CollectConfig {
        CollectConfig {
            tasks: Vec::new(),
            episodes: BTreeMap::new(),
            seed_base: EVAL_SEED_BASE,
            max_steps: EPISODE_ENV_STEPS,
            stop_on_success: true,
            random_actions: RandomActions::default(),
            action_seed: 0,
            render: RenderSettings::default(),
        }
    }
}

impl CollectConfig {
    /// The settings a resumed collection must share with the dataset (all but
    /// the episode counts, which a rerun may raise).
    fn fixed_settings(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).expect("config serialises");
        v.as_object_mut().expect("object").remove("episodes");
        v
    }

    /// Every planned episode, in plan order.
    fn plan(&self, tasks: &[Task]) -> Vec<EpisodeSpec> {
        let mut plan = Vec::new();
        for &task in tasks {
            for (&mode, &n) in &self.episodes {
                plan.extend((0..n).map(|e| EpisodeSpec {
                    task,
                    mode,
                    episode: e,
                    seed: self.seed_base + e,
                    max_steps: self.max_steps,
                    stop_on_success: self.stop_on_success,
                    render: true,
                    random_actions: self.random_actions,
                    action_seed: self.action_seed,
                }));
            }
        }
        plan
    }
}

/// What can stop a collection.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The simulator failed (after one retry for a dead worker).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The dataset could not be read or written.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Another process is collecting into the same folder.
    #[error(transparent)]
    Lock(#[from] plannable_core::lock::LockError),
    /// The output folder holds a collection with other settings.
    #[error("{dir} holds a collection with other settings ({what}); collect into a new folder or rerun with the same settings")]
    OtherSettings {
        /// The dataset folder.
        dir: PathBuf,
        /// Which settings differ.
        what: String,
    },
}

impl JobError for CollectError {
    fn worker_died(&self) -> bool {
        matches!(self, CollectError::Sim(e) if e.worker_died())
    }
}

impl Classify for CollectError {
    fn is_input_error(&self) -> bool {
        match self {
            CollectError::OtherSettings { .. } => true,
            CollectError::Dataset(e) => e.is_input_error(),
            CollectError::Lock(e) => e.is_input_error(),
            CollectError::Sim(e) => e.is_input_error(),
        }
    }
}

/// Throughput and counts of one `collect` run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CollectReport {
    /// Episodes planned in total.
    pub planned: usize,
    /// Episodes already in the dataset before this run.
    pub skipped: usize,
    /// Episodes collected by this run.
    pub collected: usize,
    /// Expert episodes of this run that did not succeed.
    pub expert_failures: usize,
    /// Env steps simulated by this run.
    pub env_steps: usize,
    /// Frames rendered by this run.
    pub frames: usize,
    /// Wall time of this run in seconds.
    pub seconds: f64,
}

impl CollectReport {
    /// Episodes per second of this run.
    pub fn episodes_per_second(&self) -> f64 {
        self.collected as f64 / self.seconds.max(1e-9)
    }
    /// Env steps per second of this run.
    pub fn env_steps_per_second(&self) -> f64 {
        self.env_steps as f64 / self.seconds.max(1e-9)
    }
    /// Frames per second of this run.
    pub fn frames_per_second(&self) -> f64 {
        self.frames as f64 / self.seconds.max(1e-9)
    }
}

/// The dataset schema of a collection.
pub fn dataset_info(
    cfg: &CollectConfig,
    render: &AppliedRender,
    worker: &WorkerInfo,
) -> DatasetInfo {
    let h = render.height as usize;
    let w = render.width as usize;
    DatasetInfo::new(FPS, Some("sawyer".to_string()))
        .with_feature(FeatureSpec::image(IMAGE_KEY, h, w))
        .with_feature(
            FeatureSpec::vector(STATE_KEY, Dtype::Float32, STATE_DIM).with_names([
                "hand_x", "hand_y", "hand_z", "gripper", "obj_x", "obj_y", "obj_z",
            ]),
        )
        .with_feature(FeatureSpec::vector(ENV_STATE_KEY, Dtype::Float64, OBS_DIM))
        .with_feature(
            FeatureSpec::vector(ACTION_KEY, Dtype::Float32, 4).with_names(["dx", "dy", "dz", "grip"]),
        )
        .with_feature(FeatureSpec::scalar(REWARD_KEY, Dtype::Float32))
        .with_feature(FeatureSpec::scalar(SUCCESS_KEY, Dtype::Bool))
        .with_feature(FeatureSpec::scalar(DONE_KEY, Dtype::Bool))
        .with_plannable(serde_json::json!({
            "collection": cfg.fixed_settings(),
            "render": render,
            "worker": {
                "python": worker.python,
                "metaworld": worker.metaworld,
                "mujoco": worker.mujoco,
                "gymnasium": worker.gymnasium,
                "numpy": worker.numpy,
            },
            "frame_layout": "frame i holds observation i; action, next.reward and next.success of frame i belong to action i; the final frame holds the last observation with a zero action, reward 0, the final success flag and next.done = true",
        }))
}

/// Builds the dataset episode of a recorded run (PNG-encodes every frame).
pub fn to_dataset_episode(
    rec: &RecordedEpisode,
    info: &DatasetInfo,
) -> Result<Episode, DatasetError> {
    let mut buf = EpisodeBuffer::new(info, rec.spec.task.name());
    let n = rec.actions.len();
    for (i, obs) in rec.obs.iter().enumerate() {
        let frame = &rec.frames[i];
        buf.push_image(
            IMAGE_KEY,
            encode_png_rgb(frame.width, frame.height, &frame.rgb)?,
        )?;
        let state: Vec<f32> = obs.state7().iter().map(|&v| v as f32).collect();
        buf.push_f32(STATE_KEY, &state)?;
        buf.push_f64(ENV_STATE_KEY, &obs.0)?;
        let (action, reward, success) = if i < n {
            (rec.actions[i], rec.reward[i] as f32, rec.success[i])
        } else {
            ([0.0; 4], 0.0, rec.success.last().copied().unwrap_or(false))
        };
        buf.push_f32(ACTION_KEY, &action)?;
        buf.push_f32(REWARD_KEY, &[reward])?;
        buf.push_bool(SUCCESS_KEY, &[success])?;
        buf.push_bool(DONE_KEY, &[i == n])?;
        buf.end_frame()?;
    }
    let s = &rec.spec;
    buf.set_extra("plannable/task", s.task.name());
    buf.set_extra("plannable/mode", s.mode.name());
    buf.set_extra("plannable/episode", s.episode as i64);
    buf.set_extra("plannable/seed", s.seed as i64);
    buf.set_extra("plannable/success", rec.succeeded());
    buf.set_extra(
        "plannable/expert_success",
        ExtraValue::Bool(s.mode == Mode::Expert && rec.succeeded()),
    );
    buf.set_extra("plannable/env_steps", n as i64);
    buf.finish()
}

struct Planned(EpisodeSpec);

impl PoolItem for Planned {
    fn task(&self) -> Task {
        self.0.task
    }
}

/// Runs (or resumes) a collection into `dir`; `on_episode` is called after
/// each committed episode with (done, total) for progress.
pub fn collect(
    python: &PythonEnv,
    tasks: &[Task],
    cfg: &CollectConfig,
    dir: &Path,
    jobs: usize,
    mut on_episode: impl FnMut(usize, usize),
) -> Result<CollectReport, CollectError> {
    let start = Instant::now();
    let _writer = plannable_core::lock::OutputLock::acquire(dir)?;
    let (render, worker) = probe_worker(python, tasks[0], &cfg.render)?;
    let info = dataset_info(cfg, &render, &worker);
    let mut writer = open_or_create(dir, info, cfg)?;
    let done: HashSet<(String, String, u64)> = writer
        .completed_episodes()
        .iter()
        .filter_map(|m| episode_key(&m.extras))
        .collect();
    let plan = cfg.plan(tasks);
    let planned = plan.len();
    let todo: Vec<Planned> = plan
        .into_iter()
        .filter(|s| {
            !done.contains(&(
                s.task.name().to_string(),
                s.mode.name().to_string(),
                s.episode,
            ))
        })
        .map(Planned)
        .collect();
    let mut report = CollectReport {
        planned,
        skipped: planned - todo.len(),
        ..CollectReport::default()
    };
    on_episode(report.skipped, planned);
    let pool = Pool::new(python.clone(), Some(cfg.render.clone()), jobs);
    let info = writer.info().clone();
    let mut waiting: BTreeMap<usize, (Episode, RecordedStats)> = BTreeMap::new();
    let mut next = 0;
    let mut failure: Option<CollectError> = None;
    pool.run(
        todo,
        |env: &mut MetaWorld, item: &Planned| {
            let rec = run_episode(env, &item.0)?;
            let stats = RecordedStats::of(&rec);
            Ok::<_, CollectError>((to_dataset_episode(&rec, &info)?, stats))
        },
        |i, _, result| {
            match result {
                Ok(done) => {
                    waiting.insert(i, done);
                }
                Err(e) => {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
            }
            while let Some((episode, stats)) = waiting.remove(&next) {
                if let Err(e) = writer.write_episode(&episode) {
                    failure = Some(e.into());
                    return ControlFlow::Break(());
                }
                next += 1;
                report.collected += 1;
                report.env_steps += stats.env_steps;
                report.frames += stats.frames;
                report.expert_failures += stats.expert_failed as usize;
                on_episode(report.skipped + report.collected, planned);
            }
            ControlFlow::Continue(())
        },
    );
    report.seconds = start.elapsed().as_secs_f64();
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// The counts of a recorded episode that the report needs after the episode
/// itself has been converted.
struct RecordedStats {
    env_steps: usize,
    frames: usize,
    expert_failed: bool,
}

impl RecordedStats {
    fn of(rec: &RecordedEpisode) -> RecordedStats {
        RecordedStats {
            env_steps: rec.actions.len(),
            frames: rec.frames.len(),
            expert_failed: rec.spec.mode == Mode::Expert && !rec.succeeded(),
        }
    }
}

/// Starts one worker to learn the applied render settings and versions (and to
/// fail early, before any folder is touched, if the virtualenv is broken).
fn probe_worker(
    python: &PythonEnv,
    task: Task,
    render: &RenderSettings,
) -> Result<(AppliedRender, WorkerInfo), SimError> {
    let env = MetaWorld::open(python, task, Some(render))?;
    let applied = env
        .applied_render()
        .cloned()
        .ok_or_else(|| SimError::Protocol {
            op: "make".into(),
            message: "the worker applied no render settings".into(),
        })?;
    let info = env.info().clone();
    env.close()?;
    Ok((applied, info))
}

fn open_or_create(
    dir: &Path,
    info: DatasetInfo,
    cfg: &CollectConfig,
) -> Result<LeRobotWriter, CollectError> {
    if !dir.join("meta").join("info.json").exists() {
        return Ok(LeRobotWriter::create(dir, info)?);
    }
    match LeRobotWriter::open(dir, info) {
        Ok(w) => Ok(w),
        Err(DatasetError::SettingsMismatch { what, .. }) => Err(CollectError::OtherSettings {
            dir: dir.to_path_buf(),
            what: describe_difference(dir, cfg).unwrap_or(what),
        }),
        Err(e) => Err(e.into()),
    }
}

/// Names the collection setting that differs from the dataset's, if it can.
fn describe_difference(dir: &Path, cfg: &CollectConfig) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("meta").join("plannable.json")).ok()?;
    let stored: serde_json::Value = serde_json::from_str(&text).ok()?;
    let stored = stored.get("collection")?.as_object()?.clone();
    let wanted = cfg.fixed_settings();
    let wanted = wanted.as_object()?;
    let diffs: Vec<String> = wanted
        .iter()
        .filter(|(k, v)| stored.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k}: the folder has {}, this run asks for {v}",
                stored.get(k).map_or("nothing".into(), |s| s.to_string())
            )
        })
        .collect();
    (!diffs.is_empty()).then(|| diffs.join("; "))
}

fn episode_key(extras: &BTreeMap<String, ExtraValue>) -> Option<(String, String, u64)> {
    let task = extras.get("plannable/task")?.as_str()?.to_string();
    let mode = extras.get("plannable/mode")?.as_str()?.to_string();
    let episode = extras.get("plannable/episode")?.as_i64()? as u64;
    Some((task, mode, episode))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> CollectConfig {
        CollectConfig {
            tasks: vec!["reach".into()],
            episodes: BTreeMap::from([(Mode::Random, 1), (Mode::Expert, 2)]),
            seed_base: 7,
            max_steps: 24,
            ..CollectConfig::default()
        }
    }

    #[test]
    fn expert_episodes_are_planned_before_random_ones_per_task() {
        let plan = config().plan(&[Task::parse("reach").unwrap()]);
        let order: Vec<(Mode, u64, u64)> =
            plan.iter().map(|s| (s.mode, s.episode, s.seed)).collect();
        assert_eq!(
            order,
            [
                (Mode::Expert, 0, 7),
                (Mode::Expert, 1, 8),
                (Mode::Random, 0, 7)
            ]
        );
    }

    #[test]
    fn modes_keep_their_names_in_the_recorded_settings() {
        let cfg = config();
        let json = serde_json::to_value(&cfg).unwrap();
        assert_eq!(
            json["episodes"],
            serde_json::json!({"expert": 2, "random": 1})
        );
        assert_eq!(json["random_actions"], "uniform");
        let back: CollectConfig = serde_json::from_value(json).unwrap();
        assert_eq!(back, cfg);
        assert_eq!(
            serde_json::to_value(Mode::Random).unwrap(),
            Mode::Random.name()
        );
    }
}
