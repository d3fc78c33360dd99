//! A reader that closes the pipe early (`plannable tasks | head -1`) ends the
//! command quietly with 141 (128 + SIGPIPE), as Unix tools end, instead of a
//! panic and its backtrace.

mod common;

use common::{plannable, stderr};
use std::process::Stdio;

#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader); // closed before the command writes a byte
    let out = plannable()
        .arg("tasks")
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(141), "{}", stderr(&out));
    assert_eq!(stderr(&out), "", "no panic message");
    // With a reader, the same command prints its table and succeeds.
    let out = plannable().arg("tasks").output().unwrap();
    assert!(out.status.success() && !out.stdout.is_empty());
}
