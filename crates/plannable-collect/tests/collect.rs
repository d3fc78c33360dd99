//! `collect` on the real Meta-World: the dataset it writes is checked by an
//! independent reader that replays every episode in the simulator; reruns
//! resume; the same settings give the same bytes; a folder holding another
//! collection is refused untouched.

use plannable_collect::Mode;
use plannable_collect::{collect, CollectConfig, CollectError};
use plannable_core::Classify;
use plannable_data::lerobot::LeRobotDataset;
use plannable_sim::{parse_task_list, PythonEnv};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

fn python() -> PythonEnv {
    PythonEnv::discover(None).expect("the project virtualenv (make setup)")
}

fn config(tasks: &str, expert: u64, random: u64) -> CollectConfig {
    let tasks = parse_task_list(tasks).unwrap();
    CollectConfig {
        tasks: tasks.iter().map(|t| t.name().to_string()).collect(),
        episodes: BTreeMap::from([(Mode::Expert, expert), (Mode::Random, random)]),
        seed_base: 0,
        max_steps: 24,
        ..CollectConfig::default()
    }
}

fn run(cfg: &CollectConfig, dir: &Path) -> Result<plannable_collect::CollectReport, CollectError> {
    let tasks = parse_task_list(&cfg.tasks.join(",")).unwrap();
    collect(&python(), &tasks, cfg, dir, 2, |_, _| {})
}

/// Runs `check_collected.py` (pyarrow + a fresh Meta-World replay) on `dir`.
fn independent_check(dir: &Path) {
    let py = python();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_collected.py");
    let out = Command::new(&py.python)
        .arg(script)
        .arg(dir)
        .env("MUJOCO_GL", &py.gl)
        .env("PYTHONPATH", PythonEnv::source_root().join("python"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "independent check failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("0 mismatches"), "{stdout}");
}

#[test]
fn a_collected_dataset_replays_exactly_and_reruns_resume() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let first = run(&config("reach,door-open", 1, 1), &ds).unwrap();
    assert_eq!((first.planned, first.collected, first.skipped), (4, 4, 0));
    assert!(first.env_steps > 0 && first.frames == first.env_steps + 4);

    let more = run(&config("reach,door-open", 2, 1), &ds).unwrap();
    assert_eq!((more.planned, more.collected, more.skipped), (6, 2, 4));
    let again = run(&config("reach,door-open", 2, 1), &ds).unwrap();
    assert_eq!((again.collected, again.skipped), (0, 6));

    let read = LeRobotDataset::open(&ds).unwrap();
    assert_eq!(read.episodes().len(), 6);
    assert_eq!(read.tasks(), ["reach".to_string(), "door-open".to_string()]);
    independent_check(&ds);
}

#[test]
fn the_same_settings_give_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config("reach", 1, 1);
    for name in ["a", "b"] {
        run(&cfg, &dir.path().join(name)).unwrap();
    }
    for file in [
        "data/chunk-000/file-000.parquet",
        "data/chunk-000/file-001.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
    ] {
        let a = std::fs::read(dir.path().join("a").join(file)).unwrap();
        let b = std::fs::read(dir.path().join("b").join(file)).unwrap();
        assert!(a == b, "{file} differs between two identical runs");
    }
}

#[test]
fn a_folder_holding_another_task_set_is_refused_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    run(&config("reach", 1, 0), &ds).unwrap();
    let info_before = std::fs::read(ds.join("meta/info.json")).unwrap();
    let err = run(&config("door-open", 1, 0), &ds).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, CollectError::OtherSettings { .. }), "{msg}");
    assert!(err.is_input_error());
    assert!(msg.contains(&ds.display().to_string()), "{msg}");
    assert!(msg.contains("tasks"), "{msg}");
    assert_eq!(
        std::fs::read(ds.join("meta/info.json")).unwrap(),
        info_before
    );
    assert_eq!(LeRobotDataset::open(&ds).unwrap().episodes().len(), 1);
}
