//! Results files are read from outside (a user's disk, a merge of shards
//! from elsewhere): `read_records` and `ResultsFile::open` return an error or
//! records for any bytes, and never panic or hang. Cases per property:
//! `PROPTEST_CASES` or 2,000 (docs/architecture.md, "Parsers of outside bytes").

#[path = "../../plannable-core/tests/support/outside_bytes.rs"]
mod outside_bytes;
#[path = "../../plannable-core/tests/support/wrong_json.rs"]
mod wrong_json;

use plannable_results::{read_records, Condition, EpisodeOutcome, ResultsFile, StepTrace};
use proptest::prelude::*;

fn condition() -> Condition {
    Condition::of(&serde_json::json!({"planner": "cem", "samples": 300, "seed": 7}))
}

/// A results file of three episodes, written by the crate's own writer
/// (once: each append is synced to disk).
fn valid_file() -> Vec<u8> {
    static FILE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    FILE.get_or_init(write_valid_file).clone()
}

fn write_valid_file() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("results.jsonl");
    let mut file = ResultsFile::open(&path, condition()).unwrap();
    for episode in 0..3u64 {
        let mut outcome = EpisodeOutcome::not_started(120);
        outcome.success = episode != 1;
        outcome.steps = 2;
        outcome.decisions = 1;
        outcome.wall_s = 1.5;
        outcome.timing = vec![("cem".into(), 0.25), ("execute".into(), 1.0)];
        outcome.actions = vec![[0.1, -0.2, 0.3, 1.0], [0.0; 4]];
        outcome.trace = vec![StepTrace {
            distance_to_goal: 0.5,
            distance_to_target: 0.25,
            localised: Some(3),
            target: 4,
            score: -1.0,
            proposal: Some(2),
        }];
        outcome.final_distance_to_goal = Some(0.125);
        file.append("reach", episode, 1000 + episode, outcome)
            .unwrap();
    }
    std::fs::read(&path).unwrap()
}

/// One valid line as JSON, to make wrong-shaped lines of.
fn valid_line() -> serde_json::Value {
    let file = valid_file();
    let line = file.split(|&b| b == b'\n').next().unwrap();
    serde_json::from_slice(line).unwrap()
}

thread_local! {
    /// One scratch folder for every case of a test, removed when its thread
    /// ends; in memory where there is /dev/shm, as the writer's lock is synced.
    static SCRATCH: tempfile::TempDir = outside_bytes::scratch_dir();
}

/// Reads `bytes` as the file `name` both ways; any result but a panic passes.
fn read_both(name: &str, bytes: &[u8]) {
    let path = SCRATCH.with(|d| d.path().join(name));
    std::fs::write(&path, bytes).unwrap();
    let _ = read_records(&path);
    std::fs::write(&path, bytes).unwrap();
    let _ = ResultsFile::open(&path, condition());
}

proptest! {
    #![proptest_config(outside_bytes::config())]

    #[test]
    fn results_files_of_any_bytes_are_read_or_refused(bytes in outside_bytes::around(valid_file())) {
        read_both("any.jsonl", &bytes);
    }

    #[test]
    fn results_lines_of_the_wrong_shape_are_refused(line in wrong_json::wrong_json(valid_line())) {
        let mut bytes = valid_file();
        bytes.extend_from_slice(&line);
        bytes.push(b'\n');
        read_both("wrong.jsonl", &bytes);
    }
}

#[test]
fn the_examples_are_valid() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("results.jsonl");
    std::fs::write(&path, valid_file()).unwrap();
    assert_eq!(read_records(&path).unwrap().len(), 3);
    assert_eq!(ResultsFile::open(&path, condition()).unwrap().len(), 3);
}
