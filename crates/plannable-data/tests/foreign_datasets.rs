//! Reading LeRobot datasets written by LeRobot itself: the Bridge-shaped fixtures of
//! `tests/fixtures/bridge-v30` (LeRobot 0.4.4's writer, v3.0, AV1 videos) and
//! `tests/fixtures/bridge-v21` (the same dataset in the v2.1 layout), made by
//! `scripts/fixtures/make_bridge_fixture.py`; and the errors of broken copies of them.
//!
//! The video tests need the system `ffmpeg`/`ffprobe` (Debian `ffmpeg`, with libdav1d).

use std::fs;
use std::path::{Path, PathBuf};

use plannable_core::Classify;
use plannable_data::lerobot::{decode_png_rgb, DatasetError, Dtype, LeRobotDataset, RgbImage};

const CAMERAS: [&str; 2] = ["observation.images.image_0", "observation.images.image_1"];
const LENGTHS: [u64; 6] = [16, 20, 14, 18, 15, 17];
const TASKS: [&str; 3] = [
    "put the spoon in the pot",
    "open the drawer",
    "move the cloth to the left",
];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The frame LeRobot's own loader (torchcodec over the system FFmpeg) decoded for a row.
fn reference(camera: &str, episode: u64, frame: usize) -> RgbImage {
    let path = fixture("bridge-v30/reference")
        .join(camera)
        .join(format!("episode_{episode:06}"))
        .join(format!("frame_{frame:03}.png"));
    decode_png_rgb(&fs::read(&path).unwrap()).unwrap()
}

/// A copy of a fixture in a temporary folder, to break.
fn copy_of(name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(name);
    copy_dir(&fixture(name), &dir);
    (tmp, dir)
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn both_fixtures_open_with_their_version_fps_cameras_and_episodes() {
    for (name, version) in [("bridge-v30", "v3.0"), ("bridge-v21", "v2.1")] {
        let ds = LeRobotDataset::open(fixture(name)).unwrap();
        assert_eq!(ds.codebase_version(), version);
        assert_eq!(ds.fps(), 5.0);
        assert_eq!(ds.info().robot_type.as_deref(), Some("widowx"));
        let cameras: Vec<&str> = ds.cameras().iter().map(|f| f.name.as_str()).collect();
        assert_eq!(cameras, CAMERAS, "{name}");
        for camera in ds.cameras() {
            assert_eq!(camera.dtype, Dtype::Video);
            assert_eq!(camera.shape, [256, 256, 3]);
            let video = ds.video_info(&camera.name).unwrap();
            assert_eq!(video.codec.as_deref(), Some("av1"));
            assert_eq!(video.pix_fmt.as_deref(), Some("yuv420p"));
            assert_eq!((video.height, video.width), (Some(256), Some(256)));
        }
        let lengths: Vec<u64> = ds.episodes().iter().map(|e| e.length).collect();
        assert_eq!(lengths, LENGTHS, "{name}");
        assert_eq!(ds.total_frames(), LENGTHS.iter().sum::<u64>());
        assert_eq!(ds.tasks(), TASKS, "{name}");
        let tasks: Vec<&str> = ds.episodes().iter().map(|e| e.tasks[0].as_str()).collect();
        assert_eq!(
            tasks,
            [TASKS[0], TASKS[1], TASKS[0], TASKS[2], TASKS[1], TASKS[0]],
            "{name}"
        );
    }
}

#[test]
fn state_is_8_d_and_action_7_d_the_next_states_difference_in_both_versions() {
    let mut per_version = Vec::new();
    for name in ["bridge-v30", "bridge-v21"] {
        let ds = LeRobotDataset::open(fixture(name)).unwrap();
        let state = ds.info().feature("observation.state").unwrap();
        assert_eq!(state.shape, [8]);
        assert_eq!(
            state.names.as_deref().unwrap(),
            ["x", "y", "z", "roll", "pitch", "yaw", "pad", "gripper"]
        );
        let mut columns = Vec::new();
        let mut actions = Vec::new();
        for e in 0..LENGTHS.len() as u64 {
            let episode = ds.read_episode(e).unwrap();
            let state = episode.column("observation.state").unwrap();
            let action = episode.column("action").unwrap();
            assert_eq!((state.width(), action.width()), (8, 7));
            assert_eq!(state.frames() as u64, LENGTHS[e as usize]);
            assert_eq!(
                action.as_f32().unwrap().len(),
                7 * LENGTHS[e as usize] as usize
            );
            // The script's actions: xyz and roll/pitch/yaw of the next state minus this
            // one's, the gripper of the next state (0 or 1); pad 0. The last frame's action
            // leads to a state the script dropped, so it is a real move too, not zeros.
            let (s, a) = (state.as_f32().unwrap(), action.as_f32().unwrap());
            let frames = state.frames();
            for t in 0..frames {
                let (st, at) = (&s[8 * t..8 * t + 8], &a[7 * t..7 * t + 7]);
                assert_eq!(st[6], 0.0, "pad, episode {e} frame {t}");
                assert!(st[7] == 0.0 || st[7] == 1.0, "gripper {st:?}");
                assert!(at[6] == 0.0 || at[6] == 1.0, "gripper action {at:?}");
                assert!(at[..3].iter().any(|v| v.abs() > 1e-4), "{e} {t}: {at:?}");
                if t + 1 < frames {
                    let next = &s[8 * (t + 1)..8 * (t + 2)];
                    for d in 0..6 {
                        let diff = next[d] - st[d];
                        assert!((at[d] - diff).abs() < 1e-6, "{e} {t} {d}: {at:?}");
                    }
                    assert_eq!(at[6], next[7], "episode {e} frame {t}");
                }
            }
            actions.extend_from_slice(a);
            assert!(episode.column("observation.images.image_0").is_none());
            columns.push(episode.columns);
        }
        // Every action dimension varies over the dataset (the alternatives of `range
        // --alternatives gaussian-matched` are drawn from its per-dimension std).
        for d in 0..7 {
            let values: Vec<f32> = actions.iter().skip(d).step_by(7).copied().collect();
            let mean = values.iter().sum::<f32>() / values.len() as f32;
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / values.len() as f32;
            assert!(
                var.sqrt() > 1e-3,
                "{name}: action dimension {d} has std {}",
                var.sqrt()
            );
        }
        per_version.push(columns);
    }
    assert_eq!(per_version[0], per_version[1]);
}

#[test]
fn video_frames_equal_lerobots_decoded_frames_exactly() {
    // Same decoder (libdav1d) and the same RGB conversion (the system libswscale, which
    // torchcodec links) give identical bytes, so the comparison is exact.
    for name in ["bridge-v30", "bridge-v21"] {
        let ds = LeRobotDataset::open(fixture(name)).unwrap();
        for camera in CAMERAS {
            for e in 0..LENGTHS.len() as u64 {
                let frames = ds.read_frames(e, camera).unwrap();
                assert_eq!(frames.len() as u64, LENGTHS[e as usize]);
                for (t, frame) in frames.iter().enumerate() {
                    let want = reference(camera, e, t);
                    assert_eq!((frame.width, frame.height), (256, 256));
                    let max_diff = frame
                        .data
                        .iter()
                        .zip(&want.data)
                        .map(|(a, b)| a.abs_diff(*b))
                        .max()
                        .unwrap();
                    assert_eq!(max_diff, 0, "{name} {camera} episode {e} frame {t}");
                }
                assert_ne!(frames[0].data, frames[frames.len() - 1].data);
            }
        }
    }
}

fn assert_input_error(err: &DatasetError, needles: &[&str]) {
    assert!(err.is_input_error(), "{err}");
    let text = err.to_string();
    for needle in needles {
        assert!(text.contains(needle), "{needle:?} not in: {text}");
    }
}

#[test]
fn unsupported_versions_are_refused_naming_the_supported_ones() {
    let (_tmp, dir) = copy_of("bridge-v21");
    let info = dir.join("meta/info.json");
    let text = fs::read_to_string(&info).unwrap();
    fs::write(&info, text.replace("\"v2.1\"", "\"v1.6\"")).unwrap();
    let err = LeRobotDataset::open(&dir).unwrap_err();
    assert!(matches!(err, DatasetError::WrongVersion { .. }), "{err}");
    assert_input_error(&err, &["\"v1.6\"", "v2.0, v2.1 and v3.0", "meta/info.json"]);
}

#[test]
fn missing_data_and_video_files_are_named() {
    for name in ["bridge-v30", "bridge-v21"] {
        let (_tmp, dir) = copy_of(name);
        let ds = LeRobotDataset::open(&dir).unwrap();
        let video = match name {
            "bridge-v30" => dir.join("videos/observation.images.image_1/chunk-000/file-000.mp4"),
            _ => dir.join("videos/chunk-000/observation.images.image_1/episode_000002.mp4"),
        };
        fs::remove_file(&video).unwrap();
        let err = ds.read_frames(2, CAMERAS[1]).unwrap_err();
        assert!(matches!(err, DatasetError::MissingFile { .. }), "{err}");
        assert_input_error(
            &err,
            &[&video.display().to_string(), "episode 2", "does not exist"],
        );

        let data = match name {
            "bridge-v30" => dir.join("data/chunk-000/file-000.parquet"),
            _ => dir.join("data/chunk-000/episode_000002.parquet"),
        };
        fs::remove_file(&data).unwrap();
        for err in [
            ds.read_episode(2).unwrap_err(),
            ds.read_frames(2, CAMERAS[0]).unwrap_err(),
        ] {
            assert!(matches!(err, DatasetError::MissingFile { .. }), "{err}");
            assert_input_error(
                &err,
                &[&data.display().to_string(), "data file of episode 2"],
            );
        }
    }
}

#[test]
fn an_unknown_camera_lists_the_cameras_present() {
    let ds = LeRobotDataset::open(fixture("bridge-v30")).unwrap();
    let err = ds.read_frames(0, "observation.images.wrist").unwrap_err();
    assert!(matches!(err, DatasetError::UnknownCamera { .. }), "{err}");
    assert_input_error(
        &err,
        &["\"observation.images.wrist\"", CAMERAS[0], CAMERAS[1]],
    );
    let err = ds.read_frames(0, "action").unwrap_err();
    assert!(matches!(err, DatasetError::UnknownCamera { .. }), "{err}");
}

/// Rewrites one column of the v3.0 episodes file through the Rust parquet crate, to move an
/// episode's video span.
fn shift_from_timestamp(dir: &Path, episode: usize, camera: &str, by: f64) {
    use arrow_array::{cast::AsArray, types::Float64Type, Float64Array, RecordBatch};
    use std::sync::Arc;
    let path = dir.join("meta/episodes/chunk-000/file-000.parquet");
    let file = fs::File::open(&path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap();
    let batches: Vec<RecordBatch> = reader.map(|b| b.unwrap()).collect();
    assert_eq!(batches.len(), 1);
    let batch = &batches[0];
    let name = format!("videos/{camera}/from_timestamp");
    let index = batch.schema().index_of(&name).unwrap();
    let old = batch.column(index).as_primitive::<Float64Type>();
    let shifted: Float64Array = (0..old.len())
        .map(|i| old.value(i) + if i == episode { by } else { 0.0 })
        .collect();
    let mut columns = batch.columns().to_vec();
    columns[index] = Arc::new(shifted);
    let batch = RecordBatch::try_new(batch.schema(), columns).unwrap();
    let out = fs::File::create(&path).unwrap();
    let mut writer = parquet::arrow::ArrowWriter::try_new(out, batch.schema(), None).unwrap();
    writer.write(&batch).unwrap();
    writer.close().unwrap();
}

#[test]
fn timestamps_outside_the_video_or_between_frames_are_errors() {
    let (_tmp, dir) = copy_of("bridge-v30");
    // The last episode moved 10 s later: its times lie past the file's last frame.
    shift_from_timestamp(&dir, 5, CAMERAS[0], 10.0);
    // The first episode moved by half a frame: every query falls between two frames.
    shift_from_timestamp(&dir, 0, CAMERAS[1], 0.1);
    let ds = LeRobotDataset::open(&dir).unwrap();
    let video0 = dir.join("videos/observation.images.image_0/chunk-000/file-000.mp4");
    let err = ds.read_frames(5, CAMERAS[0]).unwrap_err();
    assert!(
        matches!(err, DatasetError::TimestampOutsideVideo { .. }),
        "{err}"
    );
    assert_input_error(&err, &[&video0.display().to_string(), "outside the video"]);

    let video1 = dir.join("videos/observation.images.image_1/chunk-000/file-000.mp4");
    let err = ds.read_frames(0, CAMERAS[1]).unwrap_err();
    let DatasetError::FrameTimestamp {
        timestamp, nearest, ..
    } = err
    else {
        panic!("{err}");
    };
    assert!((timestamp - 0.1).abs() < 1e-6, "{timestamp}");
    assert!(
        (nearest - 0.0).abs() < 1e-9 || (nearest - 0.2).abs() < 1e-9,
        "{nearest}"
    );
    assert_input_error(
        &err,
        &[&video1.display().to_string(), "0.0001 s", "0.100000"],
    );
    // The other camera of the same episode is untouched.
    assert_eq!(ds.read_frames(0, CAMERAS[0]).unwrap().len(), 16);
}
