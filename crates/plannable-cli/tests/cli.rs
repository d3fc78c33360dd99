//! The `plannable` binary as a user meets it: exit codes and one-sentence
//! errors for bad input, and collections that survive a kill of the whole
//! command or of one of its workers.

mod common;

use common::{error_line, pipeline, plannable, refused, stderr, train_tiny_cmd};
use plannable_data::lerobot::{ExtraValue, LeRobotDataset};
use std::collections::HashSet;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    plannable().args(args).output().unwrap()
}

/// The one `error:` line of `plannable ARGS`, which must be refused as bad input.
fn usage_error(args: &[&str]) -> String {
    refused(plannable().args(args))
}

#[test]
fn an_unknown_task_is_a_usage_error_with_close_matches() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("ds");
    let line = usage_error(&[
        "collect",
        "--tasks",
        "dor-open",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        line.contains("unknown task `dor-open`") && line.contains("door-open"),
        "{line}"
    );
    assert!(
        !out_dir.exists(),
        "nothing may be created for a bad command"
    );
}

#[test]
fn a_missing_virtualenv_names_the_path_and_the_fix() {
    let line = usage_error(&["--venv", "/nonexistent/venv", "gate", "--tasks", "reach"]);
    assert!(
        line.contains("/nonexistent/venv/bin/python") && line.contains("make setup"),
        "{line}"
    );
}

#[test]
fn a_virtualenv_without_metaworld_is_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("bin")).unwrap();
    std::os::unix::fs::symlink("/usr/bin/python3", dir.path().join("bin/python")).unwrap();
    let line = usage_error(&[
        "--venv",
        dir.path().to_str().unwrap(),
        "gate",
        "--tasks",
        "reach",
    ]);
    assert!(line.contains("not installed"), "{line}");
}

#[test]
fn an_unknown_mode_and_a_bad_pass_rate_are_usage_errors() {
    let out = run(&[
        "collect",
        "--tasks",
        "reach",
        "--mode",
        "teleop",
        "--out",
        "/tmp/never",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let line = error_line(&out);
    assert!(
        line.contains("'teleop'") && line.contains("--mode"),
        "{line}"
    );
    assert!(stderr(&out).contains("[possible values: expert, random]"));
    let line = usage_error(&["gate", "--tasks", "reach", "--pass-rate", "1.5"]);
    assert!(line.contains("--pass-rate"));
}

#[test]
fn an_unwritable_output_folder_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let target = file.join("ds");
    let out = run(&[
        "collect",
        "--tasks",
        "reach",
        "--episodes",
        "1",
        "--max-steps",
        "2",
        "--out",
        target.to_str().unwrap(),
    ]);
    assert_ne!(out.status.code(), Some(0));
    let line = error_line(&out);
    assert!(line.contains(&file.display().to_string()), "{line}");
    assert_eq!(std::fs::read(&file).unwrap(), b"not a folder");
}

#[test]
fn tasks_lists_every_task_and_set() {
    let out = run(&["tasks"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().filter(|l| l.starts_with("  ")).count(), 50 + 8);
    assert!(text.contains("main16") && text.contains("window-open"));
}

fn collect_cmd(out_dir: &Path, episodes: &str) -> Command {
    let mut cmd = plannable();
    cmd.args([
        "collect",
        "--tasks",
        "reach",
        "--mode",
        "random",
        "--episodes",
        episodes,
        "--max-steps",
        "40",
        "--seed-base",
        "0",
        "--jobs",
        "1",
        "--out",
    ])
    .arg(out_dir)
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    cmd
}

fn committed_episodes(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("meta/info.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["total_episodes"].as_u64())
        .unwrap_or(0)
}

/// A collection of `episodes` into `dir`, started and left running once it
/// has committed `n` episodes (it must not end before).
fn collecting(dir: &Path, episodes: &str, n: u64) -> Child {
    let mut child = collect_cmd(dir, episodes).spawn().unwrap();
    let start = Instant::now();
    while committed_episodes(dir) < n {
        assert!(child.try_wait().unwrap().is_none(), "collect ended early");
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

/// Every episode once, numbered 0..n, with its data file present.
fn assert_complete(dir: &Path, n: i64) {
    let ds = LeRobotDataset::open(dir).unwrap();
    let episodes: HashSet<i64> = ds
        .episodes()
        .iter()
        .map(|m| match m.extras["plannable/episode"] {
            ExtraValue::Int64(e) => e,
            ref other => panic!("plannable/episode is {other:?}"),
        })
        .collect();
    assert_eq!(
        ds.episodes().len() as i64,
        n,
        "duplicated or missing episodes"
    );
    assert_eq!(episodes, (0..n).collect());
    for m in ds.episodes() {
        ds.read_episode(m.episode_index).unwrap();
    }
}

#[test]
fn a_killed_collection_resumes_with_nothing_lost_or_duplicated() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let mut child = collecting(&ds, "6", 2);
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = committed_episodes(&ds);
    assert!((2..6).contains(&partial), "killed after {partial} episodes");
    let out = collect_cmd(&ds, "6").output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_complete(&ds, 6);
}

#[test]
fn a_worker_killed_mid_episode_is_restarted_and_the_episode_retried() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let child = collecting(&ds, "3", 1);
    // The command's only worker is its child process running the worker module.
    let status = Command::new("pkill")
        .args([
            "-9",
            "-P",
            &child.id().to_string(),
            "-f",
            "plannable_metaworld",
        ])
        .status()
        .unwrap();
    assert!(status.success(), "no worker to kill");
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("retrying once"),
        "the restart is reported: {err}"
    );
    assert_complete(&ds, 3);
}

/// collect -> encode -> train through the binary, on a tiny real collection.
#[test]
fn collect_encode_and_train_end_to_end() {
    let p = pipeline();
    assert!(p.train_stdout.contains("no-motion baseline"));
    for file in [
        "model.safetensors",
        "config.json",
        "train_log.jsonl",
        "loss_curve.svg",
        "loss_curve.png",
    ] {
        assert!(p.checkpoint.join(file).is_file(), "{file}");
    }
    let log = std::fs::read_to_string(p.checkpoint.join("train_log.jsonl")).unwrap();
    assert!((1..=2).contains(&log.lines().count()), "{log}");

    let dir = tempfile::tempdir().unwrap();
    let model2 = dir.path().join("model2");
    let line = refused(&mut train_tiny_cmd(
        &p.latents,
        &model2,
        &["--h-train", "100"],
    ));
    assert!(line.contains("--h-train"), "{line}");
}
