//! `plannable bench lockstep` on a small model at the protocol's 100
//! candidates (one iteration): a row per group size, each deciding what one
//! episode decides alone (with and without an encoder in the loop), and
//! usage errors for an unknown size preset and an encoder without weights.
//! (With 8 candidates per episode the batched rows are not bit-identical on
//! the development CPU: docs/plan.md.)

mod common;

use common::{ok, plannable, refused};

/// `plannable bench lockstep` for M = 1 and 3 on 16-wide latents with
/// `args`: its stdout and its JSON rows.
fn bench_rows(args: &[&str]) -> (String, Vec<serde_json::Value>) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("lockstep.json");
    let out = ok(plannable()
        .args([
            "bench",
            "lockstep",
            "--lockstep",
            "1,3",
            "--latent-dim",
            "16",
        ])
        .args(args)
        .arg("--out")
        .arg(&json));
    let rows = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (String::from_utf8_lossy(&out.stdout).into_owned(), rows)
}

#[test]
fn every_group_size_gets_a_row_that_decides_as_one_episode_alone() {
    let (text, rows) = bench_rows(&[
        "--candidates",
        "100",
        "--iterations",
        "1",
        "--horizon",
        "2",
        "--decisions",
        "1",
    ]);
    assert!(text.contains("load average"), "{text}");
    let sizes: Vec<u64> = rows
        .iter()
        .map(|r| r["lockstep"].as_u64().unwrap())
        .collect();
    assert_eq!(sizes, vec![1, 3]);
    for r in &rows {
        assert_eq!(r["same_decisions"], true, "{r}");
        assert!(r["decisions_per_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    // Three episodes' 100 candidates go through one call.
    assert_eq!(rows[1]["rows_per_call"], 300, "{}", rows[1]);
}

/// With an encoder, every decision's observation of the group's episodes
/// goes through one encoder call, and episode 0 still decides and encodes
/// as alone.
#[test]
fn with_an_encoder_the_group_encodes_in_one_call_per_decision() {
    let (_, rows) = bench_rows(&[
        "--encoder",
        "thumbnail",
        "--candidates",
        "10",
        "--iterations",
        "1",
        "--horizon",
        "2",
        "--decisions",
        "2",
    ]);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["same_decisions"], true, "{r}");
        assert_eq!(r["encoder_calls_per_decision"], 1.0, "{r}");
    }
}

#[test]
fn an_unknown_size_is_a_usage_error() {
    let line = refused(plannable().args(["bench", "lockstep", "--size", "7m"]));
    assert!(line.contains("--size 7m"), "{line}");
    // An encoder that needs weights, without them.
    let line = refused(plannable().args(["bench", "lockstep", "--encoder", "dinov2"]));
    assert!(
        line.contains("dinov2") && line.contains("weights"),
        "{line}"
    );
}
