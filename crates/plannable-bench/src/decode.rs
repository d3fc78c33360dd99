//! The decode benchmark (`plannable bench decode`): frames/s of
//! [`LeRobotDataset::read_frames`] (the system `ffmpeg`, one call per
//! episode and camera) over every video camera and episode of a dataset,
//! beside PyAV decoding the same spans in-process the way LeRobot's pyav
//! path does (`python -m plannable_tools.bench_decode`), round by round.

use crate::encoder::{run_module, BenchError};
use plannable_data::lerobot::{DatasetError, Dtype, LeRobotDataset};
use plannable_encoders::python_tools::PythonTools;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// The Python module of the reference side (in `plannable_tools`).
const MODULE: &str = "bench_decode";

/// One side's timed decoding.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DecodeTiming {
    /// Frames decoded (to RGB) in the timed passes.
    pub frames: usize,
    /// Episode spans decoded (episodes x video cameras x repeats).
    pub spans: usize,
    /// Wall time of the timed passes, seconds.
    pub seconds: f64,
}

impl DecodeTiming {
    /// Frames per second.
    pub fn frames_per_second(&self) -> f64 {
        self.frames as f64 / self.seconds.max(1e-12)
    }
}

/// The video cameras of `ds` (image features are PNG/JPEG, not timed here).
pub fn video_cameras(ds: &LeRobotDataset) -> Vec<String> {
    ds.cameras()
        .iter()
        .filter(|f| f.dtype == Dtype::Video)
        .map(|f| f.name.clone())
        .collect()
}

/// Decodes every episode of every video camera of `ds` once untimed, then
/// `repeats` times timed.
pub fn time_read_frames(ds: &LeRobotDataset, repeats: usize) -> Result<DecodeTiming, DatasetError> {
    let cameras = video_cameras(ds);
    let pass = || -> Result<usize, DatasetError> {
        let mut frames = 0;
        for meta in ds.episodes() {
            for camera in &cameras {
                frames += ds.read_frames(meta.episode_index, camera)?.len();
            }
        }
        Ok(frames)
    };
    pass()?;
    let start = Instant::now();
    let mut frames = 0;
    for _ in 0..repeats {
        frames += pass()?;
    }
    Ok(DecodeTiming {
        frames,
        spans: repeats * ds.episodes().len() * cameras.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// PyAV on the same dataset, `repeats` timed passes after one untimed.
pub fn time_pyav(
    tools: &PythonTools,
    dataset: &Path,
    repeats: usize,
) -> Result<DecodeTiming, BenchError> {
    let (dataset, repeats) = (dataset.to_string_lossy(), repeats.to_string());
    let stdout = run_module(
        tools,
        MODULE,
        "time",
        &["--dataset", &dataset, "--repeats", &repeats],
    )?;
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).map_err(|_| BenchError::Output(MODULE, stdout.trim().to_string()))
}
