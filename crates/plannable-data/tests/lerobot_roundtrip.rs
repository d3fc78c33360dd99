//! Writes small LeRobot v3.0 datasets and reads them back with the Rust reader and with an
//! independent pyarrow reader (`tests/read_lerobot.py`, run with the project's virtualenv).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use plannable_data::lerobot::{
    decode_png_rgb, encode_png_rgb, ColumnData, DatasetError, DatasetInfo, Dtype, Episode,
    EpisodeBuffer, ExtraValue, FeatureSpec, LeRobotDataset, LeRobotWriter,
};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};

const IMAGE: &str = "observation.image";
const ENV_STATE: &str = "observation.environment_state";
const STATE: &str = "observation.state";
const ACTION: &str = "action";
const REWARD: &str = "next.reward";
const SUCCESS: &str = "next.success";
const SIDE: usize = 8;

fn info() -> DatasetInfo {
    DatasetInfo::new(10, Some("sawyer".into()))
        .with_feature(FeatureSpec::image(IMAGE, SIDE, SIDE))
        .with_feature(FeatureSpec::vector(ENV_STATE, Dtype::Float64, 39))
        .with_feature(
            FeatureSpec::vector(STATE, Dtype::Float32, 7)
                .with_names(["x", "y", "z", "g", "px", "py", "pz"]),
        )
        .with_feature(
            FeatureSpec::vector(ACTION, Dtype::Float32, 4).with_names(["dx", "dy", "dz", "grip"]),
        )
        .with_feature(FeatureSpec::scalar(REWARD, Dtype::Float32))
        .with_feature(FeatureSpec::scalar(SUCCESS, Dtype::Bool))
        .with_plannable(
            json!({"render": {"camera": "corner", "size": SIDE, "flip": true}, "seed_base": 10000}),
        )
}

/// A deterministic RGB frame for (episode, frame).
fn rgb(episode: usize, t: usize) -> Vec<u8> {
    (0..SIDE * SIDE * 3)
        .map(|i| ((i * 7 + t * 31 + episode * 101) % 256) as u8)
        .collect()
}

/// Episode `e` with `length` frames of deterministic values, built frame by frame.
fn make_episode(e: usize, task: &str, length: usize) -> Episode {
    let mut buffer = EpisodeBuffer::new(&info(), task);
    for t in 0..length {
        let x = (e * 100 + t) as f64;
        let png = encode_png_rgb(SIDE as u32, SIDE as u32, &rgb(e, t)).unwrap();
        buffer.push_image(IMAGE, png).unwrap();
        buffer
            .push_f64(
                ENV_STATE,
                &(0..39)
                    .map(|d| (x + d as f64 * 0.1).sin() * 1e3)
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        buffer
            .push_f32(
                STATE,
                &(0..7)
                    .map(|d| (x * 0.3 + d as f64).cos() as f32)
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        buffer
            .push_f32(
                ACTION,
                &(0..4)
                    .map(|d| ((x + d as f64) * 0.7).sin() as f32)
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        buffer.push_f32(REWARD, &[(x * 0.01) as f32]).unwrap();
        buffer
            .push_bool(SUCCESS, &[t + 1 == length && e != 1])
            .unwrap();
        buffer.end_frame().unwrap();
    }
    buffer.set_extra("plannable/seed", 10_000 + e as i64);
    buffer.set_extra(
        "plannable/mode",
        if e.is_multiple_of(2) {
            "expert"
        } else {
            "random"
        },
    );
    buffer.set_extra("plannable/expert_success", e != 1);
    buffer.set_extra("plannable/return", e as f64 * 1.5 + 0.25);
    buffer.finish().unwrap()
}

fn three_episodes() -> Vec<Episode> {
    vec![
        make_episode(0, "reach the goal", 5),
        make_episode(1, "push the puck", 3),
        make_episode(2, "reach the goal", 4),
    ]
}

/// The JSON value the checker expects for an extra, with its parquet type.
fn extra_json(value: &ExtraValue) -> Value {
    let value_json = match value {
        ExtraValue::String(s) => json!(s),
        ExtraValue::Int64(i) => json!(i),
        ExtraValue::Bool(b) => json!(b),
        ExtraValue::Float64(f) => json!(f),
    };
    json!({"type": value.type_name(), "value": value_json})
}

/// One column's frames as the checker expects them.
fn column_json(column: &ColumnData) -> Value {
    let rows = |values: Vec<Value>| -> Value {
        let width = column.width();
        Value::Array(
            values
                .chunks(width)
                .map(|c| Value::Array(c.to_vec()))
                .collect(),
        )
    };
    match column {
        ColumnData::Float32 { values, .. } => {
            rows(values.iter().map(|&v| json!(f64::from(v))).collect())
        }
        ColumnData::Float64 { values, .. } => rows(values.iter().map(|&v| json!(v)).collect()),
        ColumnData::Int64 { values, .. } => rows(values.iter().map(|&v| json!(v)).collect()),
        ColumnData::Bool { values, .. } => rows(values.iter().map(|&v| json!(v)).collect()),
        ColumnData::Image(images) => json!({
            "png_sha256": images.iter().map(|png| format!("{:x}", Sha256::digest(png))).collect::<Vec<_>>(),
            "rgb": images.iter().map(|png| decode_png_rgb(png).unwrap().data).collect::<Vec<_>>(),
        }),
    }
}

/// The expectations file of tests/read_lerobot.py for `episodes` written in order.
fn expectations(info: &DatasetInfo, tasks: &[&str], episodes: &[Episode]) -> Value {
    let features: Vec<Value> = info
        .features
        .iter()
        .map(|f| json!({"name": f.name, "dtype": f.dtype.to_string(), "shape": f.shape, "names": f.names}))
        .collect();
    let episodes: Vec<Value> = episodes
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let columns: BTreeMap<&String, Value> = e.columns.iter().map(|(k, c)| (k, column_json(c))).collect();
            let extras: BTreeMap<&String, Value> = e.extras.iter().map(|(k, v)| (k, extra_json(v))).collect();
            json!({"episode_index": i, "task": e.task, "length": e.length, "columns": columns, "extras": extras})
        })
        .collect();
    json!({
        "fps": info.fps, "robot_type": info.robot_type, "plannable": info.plannable,
        "features": features, "tasks": tasks, "episodes": episodes,
    })
}

/// Runs the pyarrow checker on `dir`; panics with its output unless it passes.
fn run_python_checker(dir: &Path, expect: &Value) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let workspace = fs::canonicalize(root.join("../..")).unwrap();
    let python = workspace.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing; the project's virtualenv (with pyarrow and numpy) is required",
        python.display()
    );
    let expect_path = dir.parent().unwrap().join("expectations.json");
    fs::write(&expect_path, serde_json::to_vec_pretty(expect).unwrap()).unwrap();
    let output = Command::new(&python)
        .arg(root.join("tests/read_lerobot.py"))
        .arg(dir)
        .arg(&expect_path)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(output.status.success(), "read_lerobot.py failed:\n{text}");
    println!("{text}");
}

/// Checks every column of every episode read back by the Rust reader against `episodes`.
fn check_with_rust_reader(dir: &Path, tasks: &[&str], episodes: &[Episode]) {
    let dataset = LeRobotDataset::open(dir).unwrap();
    assert_eq!(dataset.info(), &info());
    assert_eq!(dataset.tasks(), tasks);
    assert_eq!(dataset.episodes().len(), episodes.len());
    let mut first = 0;
    for (i, episode) in episodes.iter().enumerate() {
        let data = dataset.read_episode(i as u64).unwrap();
        assert_eq!(data.meta.episode_index, i as u64);
        assert_eq!(data.meta.tasks, vec![episode.task.clone()]);
        assert_eq!(
            (data.meta.dataset_from_index, data.meta.length),
            (first, episode.length as u64)
        );
        assert_eq!(data.meta.extras, episode.extras);
        for (name, column) in &episode.columns {
            assert_eq!(data.column(name), Some(column), "episode {i} column {name}");
        }
        let n = episode.length as i64;
        let task_index = tasks.iter().position(|t| *t == episode.task).unwrap() as i64;
        let ints = |name: &str| data.column(name).unwrap().as_i64().unwrap().to_vec();
        assert_eq!(ints("frame_index"), (0..n).collect::<Vec<_>>());
        assert_eq!(ints("episode_index"), vec![i as i64; n as usize]);
        assert_eq!(
            ints("index"),
            (first as i64..first as i64 + n).collect::<Vec<_>>()
        );
        assert_eq!(ints("task_index"), vec![task_index; n as usize]);
        let timestamps = data.column("timestamp").unwrap().as_f32().unwrap().to_vec();
        assert_eq!(
            timestamps,
            (0..n).map(|t| t as f32 / 10.0).collect::<Vec<_>>()
        );
        let image = decode_png_rgb(&data.column(IMAGE).unwrap().as_images().unwrap()[0]).unwrap();
        assert_eq!(
            (image.width, image.height, image.data),
            (SIDE as u32, SIDE as u32, rgb(i, 0))
        );
        assert_eq!(data.meta.stats[REWARD].count, episode.length as u64);
        first += episode.length as u64;
    }
    let stats = dataset.stats().unwrap();
    assert_eq!(stats["index"].count, first);
    assert_eq!(
        (stats["index"].min[0], stats["index"].max[0]),
        (0.0, (first - 1) as f64)
    );
    assert_eq!(stats[IMAGE].mean.len(), 3);
    assert!(matches!(
        dataset.read_episode(episodes.len() as u64),
        Err(DatasetError::EpisodeNotFound { .. })
    ));
}

/// `dir` holds `episodes` of `tasks`, as the Rust reader and pyarrow read it.
fn check_read_back(dir: &Path, tasks: &[&str], episodes: &[Episode]) {
    check_with_rust_reader(dir, tasks, episodes);
    run_python_checker(dir, &expectations(&info(), tasks, episodes));
}

/// A new dataset (`info()`) in the folder `dataset` of a temporary folder,
/// and its writer.
fn new_dataset() -> (tempfile::TempDir, PathBuf, LeRobotWriter) {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("dataset");
    let writer = LeRobotWriter::create(&dir, info()).unwrap();
    (root, dir, writer)
}

#[test]
fn episodes_round_trip_through_rust_and_pyarrow() {
    let (_root, dir, mut writer) = new_dataset();
    let episodes = three_episodes();
    for (i, episode) in episodes.iter().enumerate() {
        let meta = writer.write_episode(episode).unwrap();
        assert_eq!(meta.episode_index, i as u64);
    }
    assert_eq!(writer.total_frames(), 12);
    let tasks = ["reach the goal", "push the puck"];
    check_read_back(&dir, &tasks, &episodes);
}

#[test]
fn resume_skips_complete_episodes_and_cleans_an_interrupted_write() {
    let (_root, dir, mut writer) = new_dataset();
    let episodes = three_episodes();
    writer.write_episode(&episodes[0]).unwrap();
    writer.write_episode(&episodes[1]).unwrap();
    // Crash while committing a third episode with a new task: its data file, episode record
    // and task exist, but meta/info.json (the commit point) and meta/stats.json do not count it.
    let committed_info = fs::read(dir.join("meta/info.json")).unwrap();
    let committed_stats = fs::read(dir.join("meta/stats.json")).unwrap();
    writer
        .write_episode(&make_episode(7, "open the drawer", 6))
        .unwrap();
    drop(writer);
    fs::write(dir.join("meta/info.json"), committed_info).unwrap();
    fs::write(dir.join("meta/stats.json"), committed_stats).unwrap();
    let stray_data = dir.join("data/chunk-000/.file-003.parquet.partial");
    let stray_meta = dir.join("meta/.stats.json.partial");
    fs::write(&stray_data, b"half a parquet file").unwrap();
    fs::write(&stray_meta, b"{").unwrap();

    let mut writer = LeRobotWriter::open(&dir, info()).unwrap();
    let done: Vec<u64> = writer
        .completed_episodes()
        .iter()
        .map(|e| e.episode_index)
        .collect();
    assert_eq!(done, vec![0, 1]);
    assert_eq!(writer.total_frames(), 8);
    assert!(
        !stray_data.exists() && !stray_meta.exists(),
        "temporary files were not removed"
    );
    assert!(
        !dir.join("data/chunk-000/file-002.parquet").exists(),
        "the uncommitted data file was kept"
    );
    let records = LeRobotDataset::open(&dir).unwrap();
    assert_eq!(records.episodes().len(), 2);

    let meta = writer.write_episode(&episodes[2]).unwrap();
    assert_eq!((meta.episode_index, meta.dataset_from_index), (2, 8));
    // The interrupted episode's task stays in the task table (indices never change).
    let tasks = ["reach the goal", "push the puck", "open the drawer"];
    assert_eq!(writer.tasks(), tasks);
    check_read_back(&dir, &tasks, &episodes);
}

#[test]
fn open_refuses_different_settings_and_create_refuses_an_existing_dataset() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("dataset");
    LeRobotWriter::create(&dir, info()).unwrap();
    let mut other = info();
    other.features[3] = FeatureSpec::vector(ACTION, Dtype::Float32, 3);
    let err = LeRobotWriter::open(&dir, other).unwrap_err();
    assert!(
        matches!(err, DatasetError::SettingsMismatch { .. }),
        "{err}"
    );
    assert!(
        err.to_string().contains(&dir.display().to_string()),
        "{err}"
    );
    assert!(err.to_string().contains("features"), "{err}");
    let err =
        LeRobotWriter::open(&dir, info().with_plannable(json!({"render": "other"}))).unwrap_err();
    assert!(err.to_string().contains("plannable settings"), "{err}");
    let err = LeRobotWriter::create(&dir, info()).unwrap_err();
    assert!(matches!(err, DatasetError::AlreadyExists { .. }), "{err}");
    LeRobotWriter::open(&dir, info()).unwrap();
}

#[test]
fn reader_errors_name_the_file() {
    let (root, dir, mut writer) = new_dataset();
    let err = LeRobotDataset::open(root.path()).unwrap_err();
    assert!(matches!(err, DatasetError::MissingInfo { .. }));
    assert!(err.to_string().contains("meta/info.json"), "{err}");

    writer
        .write_episode(&make_episode(0, "reach the goal", 3))
        .unwrap();
    let info_path = dir.join("meta/info.json");
    let text = fs::read_to_string(&info_path).unwrap();

    // v2.0 and v2.1 are read too (tests/foreign_datasets.rs); v1.6 is not.
    fs::write(&info_path, text.replace("\"v3.0\"", "\"v1.6\"")).unwrap();
    let err = LeRobotDataset::open(&dir).unwrap_err();
    assert!(matches!(err, DatasetError::WrongVersion { .. }), "{err}");
    assert!(
        err.to_string().contains(&info_path.display().to_string()),
        "{err}"
    );

    let extra = r#""features": {
        "extra.feature": {"dtype": "float32", "shape": [1], "names": null},"#;
    fs::write(&info_path, text.replace(r#""features": {"#, extra)).unwrap();
    let data_file = dir.join("data/chunk-000/file-000.parquet");
    let err = LeRobotDataset::open(&dir)
        .unwrap()
        .read_episode(0)
        .unwrap_err();
    assert!(
        matches!(err, DatasetError::MissingColumn { ref column, .. } if column == "extra.feature"),
        "{err}"
    );
    assert!(
        err.to_string().contains(&data_file.display().to_string()),
        "{err}"
    );
    fs::write(&info_path, &text).unwrap();

    let bytes = fs::read(&data_file).unwrap();
    fs::write(&data_file, &bytes[..bytes.len() / 2]).unwrap();
    let err = LeRobotDataset::open(&dir)
        .unwrap()
        .read_episode(0)
        .unwrap_err();
    assert!(matches!(err, DatasetError::Parquet { .. }), "{err}");
    assert!(
        err.to_string().contains(&data_file.display().to_string()),
        "{err}"
    );

    let records = dir.join("meta/episodes/chunk-000/file-000.parquet");
    fs::write(&records, b"PAR1 garbage").unwrap();
    let err = LeRobotDataset::open(&dir).unwrap_err();
    assert!(
        err.to_string().contains(&records.display().to_string()),
        "{err}"
    );
}

#[test]
fn write_episode_rejects_episodes_that_do_not_match() {
    let root = tempfile::tempdir().unwrap();
    let mut writer = LeRobotWriter::create(root.path().join("d"), info()).unwrap();
    let mut wrong = make_episode(0, "reach the goal", 2);
    wrong.columns.remove(REWARD);
    assert!(matches!(
        writer.write_episode(&wrong),
        Err(DatasetError::EpisodeMismatch { .. })
    ));
    let mut big_image = make_episode(0, "reach the goal", 2);
    if let Some(ColumnData::Image(images)) = big_image.columns.get_mut(IMAGE) {
        images[1] = encode_png_rgb(4, 4, &[0; 48]).unwrap();
    }
    let err = writer.write_episode(&big_image).unwrap_err();
    assert!(err.to_string().contains("frame 1"), "{err}");
    writer
        .write_episode(&make_episode(0, "reach the goal", 2))
        .unwrap();
    let mut retyped = make_episode(1, "reach the goal", 2);
    retyped
        .extras
        .insert("plannable/seed".into(), ExtraValue::from("ten thousand"));
    assert!(writer.write_episode(&retyped).is_err());
    assert_eq!(writer.completed_episodes().len(), 1);
}
