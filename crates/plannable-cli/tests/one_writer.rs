//! One writer per output: every command that builds or appends to an output
//! refuses at once (exit 2, one sentence naming the output and the holder)
//! while another process holds it, before any work; a writer killed with
//! SIGKILL leaves no lock behind, and the rerun resumes with each episode
//! once.

mod common;

use common::{by_key, error_line, ok, pipeline, plannable, TINY_SEARCH};
use plannable_core::lock::OutputLock;
use plannable_results::episodes::read_records;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

#[test]
fn every_writer_is_refused_while_another_process_holds_its_output() {
    let pipe = pipeline();
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let s = |p: &Path| p.display().to_string();
    let (latents, checkpoint) = (s(&pipe.latents), s(&pipe.checkpoint));
    let cases: Vec<(&str, Vec<String>)> = vec![
        (
            "data",
            vec!["collect", "--tasks", "reach", "--episodes", "1"],
        ),
        ("latents", vec!["encode", "--dataset", &latents]),
        (
            "model",
            vec!["train", "--latents", &latents, "--epochs", "1"],
        ),
        (
            "range",
            vec!["range", "--checkpoint", &checkpoint, "--cache", &latents],
        ),
        (
            "r.jsonl",
            [
                &["plan", "sim", "--tasks", "reach", "--episodes", "1"],
                &TINY_SEARCH[..],
            ]
            .concat(),
        ),
    ]
    .into_iter()
    .map(|(out, args)| (out, args.into_iter().map(String::from).collect()))
    .collect();
    for (name, args) in cases {
        let out = p(name);
        // This test process holds the lock, as another run would.
        let lock = OutputLock::acquire(&out).unwrap();
        let refused = plannable()
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(
            refused.status.code(),
            Some(2),
            "{name}: {}",
            common::stderr(&refused)
        );
        let e = error_line(&refused);
        let want = format!(
            "{} is being written by another process (pid {} on ",
            out.display(),
            std::process::id()
        );
        assert!(e.contains(&want), "{name}: {e}");
        assert!(!out.exists(), "{name}: the refused run wrote nothing");
        drop(lock);
    }
}

#[test]
fn a_writer_killed_with_sigkill_leaves_no_lock_and_the_rerun_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.jsonl");
    let plan = || {
        let mut cmd = plannable();
        cmd.args(["plan", "sim", "--tasks", "reach", "--episodes", "4"])
            .args(TINY_SEARCH)
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        cmd
    };
    let mut first = plan().spawn().unwrap();
    let start = Instant::now();
    while read_records(&out).map_or(0, |r| r.len()) < 1 {
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first run ended early"
        );
        assert!(start.elapsed() < Duration::from_secs(300), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Freeze the first run (SIGSTOP) so that it still holds the lock, alive,
    // whatever the machine's speed: without it the first run could finish
    // its last episodes while the second starts, and the second would
    // find nothing to do instead of being refused.
    signal(first.id(), "STOP");
    let second = plan().output().unwrap();
    assert_eq!(second.status.code(), Some(2));
    let e = error_line(&second);
    assert!(e.contains(&format!("(pid {} on ", first.id())), "{e}");
    first.kill().unwrap(); // SIGKILL: no chance to clean up
    first.wait().unwrap();
    ok(&mut plan());
    let records = by_key(&out);
    assert_eq!(records.len(), 4, "each episode once");
}

/// Sends the signal `name` (`STOP`, `KILL`, ...) to `pid` through the
/// shell's `kill` builtin (the test crate has no libc binding, and a shell
/// is always there).
fn signal(pid: u32, name: &str) {
    let sent = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("kill -{name} {pid}"))
        .status()
        .unwrap();
    assert!(sent.success(), "kill -{name} {pid} failed");
}
