//! What the CLI's test files share: the binary, its stderr and its one
//! `error:` line; the tiny pipeline (collect -> encode with `pixels` ->
//! train) and one tiny checkpoint made through it, built once per test
//! binary; and the planner tests' reading and comparison of results files.

// Each test binary compiles this module and uses only some of it.
#![allow(dead_code)]

use plannable_results::episodes::{read_records, same_outcome};
use plannable_results::EpisodeRecord;
use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// A fast search for the planner tests: 8 candidates x 2 blocks x 1
/// iteration, 2 elites, on two workers.
pub const TINY_SEARCH: [&str; 10] = [
    "--candidates",
    "8",
    "--elites",
    "2",
    "--iterations",
    "1",
    "--horizon",
    "2",
    "--jobs",
    "2",
];

/// `plannable plan` with `critic` (its flags; none for the default critic)
/// and the tiny search on `tasks`, plus `extra`, writing `out`; its stdout
/// discarded, its stderr kept.
pub fn tiny_plan(critic: &[&OsStr], tasks: &str, extra: &[&str], out: &Path) -> Command {
    let mut cmd = plannable();
    cmd.arg("plan")
        .args(critic)
        .args(TINY_SEARCH)
        .args(["--tasks", tasks])
        .args(extra)
        .arg("--out")
        .arg(out);
    cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    cmd
}

/// The `plannable` binary under test.
pub fn plannable() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plannable"))
}

/// What a command wrote to stderr.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `cmd`, which must succeed, and returns its output.
pub fn ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {}", stderr(&out));
    out
}

/// The one `error:` line a refused command printed (there must be exactly one).
pub fn error_line(out: &Output) -> String {
    let text = stderr(out);
    let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "expected one error line in:\n{text}");
    errors[0].to_string()
}

/// Runs `cmd`, which must be refused as bad input (exit status 2), and
/// returns its one `error:` line.
pub fn refused(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{cmd:?}: {}", stderr(&out));
    error_line(&out)
}

/// `dir` holds a diagnostic's result folder: `manifest.json`, `NAME.json`,
/// `NAME.md`, `NAME.csv`, the per-row `ROWS.csv` and each of `figures` as
/// SVG and PNG.
pub fn assert_result_folder(dir: &Path, name: &str, rows: &str, figures: &[&str]) {
    let mut files = vec!["manifest.json".to_string(), format!("{rows}.csv")];
    files.extend(["json", "md", "csv"].map(|ext| format!("{name}.{ext}")));
    for figure in figures {
        files.extend(["svg", "png"].map(|ext| format!("{figure}.{ext}")));
    }
    for file in files {
        assert!(dir.join(&file).is_file(), "{file} missing");
    }
}

/// The tiny pipeline's folders: 5 collected expert reach episodes of 24 env
/// steps, their `pixels` 2x4x4 cache (the fifth episode validating), and a
/// 2-epoch predictor of width 32 trained on it, with what its training
/// printed.
pub struct Pipeline {
    /// The latent cache.
    pub latents: PathBuf,
    /// The checkpoint folder.
    pub checkpoint: PathBuf,
    /// The training command's stdout.
    pub train_stdout: String,
}

/// The tiny pipeline, run through the binary the first time a test of this
/// binary asks for it (in the target's scratch folder, one per test binary).
pub fn pipeline() -> &'static Pipeline {
    static PIPELINE: OnceLock<Pipeline> = OnceLock::new();
    PIPELINE.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("{}-pipeline", env!("CARGO_CRATE_NAME")));
        let _ = std::fs::remove_dir_all(&dir);
        let (dataset, latents, checkpoint) =
            (dir.join("ds"), dir.join("latents"), dir.join("model"));
        collect_and_encode("reach", &["--max-steps", "24"], &dataset, &latents);
        let train = train_tiny(&latents, &checkpoint, &["--epochs", "2", "--h-train", "2"]);
        Pipeline {
            latents,
            checkpoint,
            train_stdout: String::from_utf8_lossy(&train.stdout).into_owned(),
        }
    })
}

/// Collects 5 expert episodes of `task` (seed base 0, `collect_extra` added)
/// into `dataset` and encodes them with `pixels` at 2x4x4 tokens into
/// `latents` (the fifth episode validating); both must succeed.
pub fn collect_and_encode(task: &str, collect_extra: &[&str], dataset: &Path, latents: &Path) {
    ok(plannable()
        .args(["collect", "--tasks", task, "--mode", "expert"])
        .args(["--episodes", "5", "--seed-base", "0"])
        .args(collect_extra)
        .arg("--out")
        .arg(dataset));
    ok(plannable()
        .args(["encode", "--encoder", "pixels", "--tokens", "2x4x4"])
        .arg("--dataset")
        .arg(dataset)
        .arg("--out")
        .arg(latents));
}

/// `plannable train` of a predictor of width 32, one block and two heads on
/// `latents` into `out`, with `extra` flags.
pub fn train_tiny_cmd(latents: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = plannable();
    cmd.args(["train", "--width", "32", "--depth", "1", "--heads", "2"])
        .args(extra)
        .arg("--latents")
        .arg(latents)
        .arg("--out")
        .arg(out);
    cmd
}

/// Trains a predictor of width 32, one block and two heads on `latents` into
/// `out`, with `extra` flags; it must succeed.
pub fn train_tiny(latents: &Path, out: &Path, extra: &[&str]) -> Output {
    ok(&mut train_tiny_cmd(latents, out, extra))
}

/// Runs the planner command `cmd` until its results file `out` holds `n`
/// episodes, kills it, and returns how many the file holds then.
pub fn kill_after_episodes(cmd: &mut Command, out: &Path, n: usize) -> usize {
    let mut child = cmd.spawn().unwrap();
    let start = Instant::now();
    while read_records(out).map(|r| r.len()).unwrap_or(0) < n {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before the kill"
        );
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    read_records(out).unwrap().len()
}

/// How many episodes a results file holds (0 while it does not exist).
pub fn by_key_or_empty(path: &Path) -> usize {
    read_records(path).map(|r| r.len()).unwrap_or(0)
}

/// The records of a results file by (task, episode); no episode may appear twice.
pub fn by_key(path: &Path) -> BTreeMap<(String, u64), EpisodeRecord> {
    let records = read_records(path).unwrap();
    let n = records.len();
    let map: BTreeMap<_, _> = records.into_iter().map(|r| (r.key(), r)).collect();
    assert_eq!(map.len(), n, "{} holds an episode twice", path.display());
    map
}

/// Two results files hold the same episodes with the same outcomes.
pub fn assert_same_outcomes(a: &Path, b: &Path) {
    let (a, b) = (by_key(a), by_key(b));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (k, ra) in &a {
        assert!(same_outcome(ra, &b[k]), "{k:?} differs");
    }
}
