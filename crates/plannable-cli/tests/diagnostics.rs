//! `plannable identify` and `plannable probe` through the binary, on one
//! tiny real pipeline shared by the tests of this file (collect five
//! rendered expert push episodes, encode them with `pixels`, train a tiny
//! predictor for one epoch): the result folders, determinism, and the
//! refusals of bad input (exit status 2 and one error line).

mod common;

use common::{assert_result_folder, collect_and_encode, ok, plannable, refused, train_tiny};
use plannable_data::synthetic::write_random_walk_cache;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// What `plannable ARGS` printed; it must succeed.
fn stdout(args: &[&str]) -> String {
    String::from_utf8_lossy(&ok(plannable().args(args)).stdout).into_owned()
}

/// The shared pipeline's folder: `latents/` (5 expert push episodes, the
/// fifth validating) and `model/` (a predictor trained on them).
struct Pipeline {
    dir: tempfile::TempDir,
}

impl Pipeline {
    fn path(&self, name: &str) -> String {
        self.dir.path().join(name).display().to_string()
    }
}

fn pipeline() -> &'static Pipeline {
    static PIPELINE: OnceLock<Pipeline> = OnceLock::new();
    PIPELINE.get_or_init(|| {
        let p = Pipeline {
            dir: tempfile::tempdir().unwrap(),
        };
        let path = |name: &str| p.dir.path().join(name);
        collect_and_encode("push", &[], &path("ds"), &path("latents"));
        let epoch = ["--epochs", "1", "--threads", "1"];
        train_tiny(&path("latents"), &path("model"), &epoch);
        p
    })
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"))
}

#[test]
fn identify_writes_its_result_folder_deterministically() {
    let p = pipeline();
    let models = format!("trained={},random-init", p.path("model"));
    let run = |out: &str| {
        stdout(&[
            "identify",
            "--checkpoint",
            &models,
            "--cache",
            &p.path("latents"),
            "--out",
            out,
            "--lookahead",
            "1,5,10",
        ])
    };
    let (a, b) = (
        p.dir.path().join("identify-a"),
        p.dir.path().join("identify-b"),
    );
    let printed = run(a.to_str().unwrap());
    run(b.to_str().unwrap());
    assert!(printed.contains("chance 6.25%"), "{printed}");
    for row in [
        "| trained | unrolled | L |",
        "| trained | fixed | 5 |",
        "| random-init | unrolled | L |",
    ] {
        assert!(printed.contains(row), "{row} in {printed}");
    }
    assert_result_folder(&a, "identify", "windows", &["identification_by_lookahead"]);
    assert_eq!(read(&a, "windows.csv"), read(&b, "windows.csv"));
    assert_eq!(read(&a, "identify.csv"), read(&b, "identify.csv"));
    assert!(read(&a, "identification_by_lookahead.svg").contains("chance (1/16)"));
    let manifest: serde_json::Value = serde_json::from_str(&read(&a, "manifest.json")).unwrap();
    assert_eq!(manifest["command"], "identify");
    assert_eq!(manifest["config"]["alternatives"], 15);
    assert_eq!(manifest["config"]["fixed_horizon"], 5);
    assert!(manifest["cache"]["index_sha256"].is_string());
    assert!(manifest["models"][0]["weights_sha256"].is_string());
    // 2 models x 2 protocols x 3 lookaheads x (all + push).
    assert_eq!(read(&a, "identify.csv").lines().count(), 1 + 2 * 2 * 3 * 2);
}

#[test]
fn probe_writes_its_result_folder_with_the_baselines() {
    let p = pipeline();
    let out = p.dir.path().join("probe");
    let printed = stdout(&[
        "probe",
        "--checkpoint",
        &format!("trained={},random-init", p.path("model")),
        "--cache",
        &p.path("latents"),
        "--out",
        out.to_str().unwrap(),
        "--lookahead",
        "1,5,10",
    ]);
    for row in [
        "| trained: imagined state, decoded | model (imagined) |",
        "| random-init: imagined state, decoded | model (imagined) |",
        // The checkpoint keeps its cache's statistics: one shared decoder.
        "| trained, random-init: real state, decoded (decoder floor) | decoder floor (real latent) |",
        "| no-motion baseline | baseline |",
        "| constant-velocity baseline | baseline |",
        "| predict-the-mean baseline | baseline |",
        "| transitions (tasks) |",
    ] {
        assert!(printed.contains(row), "{row} in {printed}");
    }
    assert_result_folder(&out, "probe", "transitions", &["error_by_lookahead"]);
    let json: serde_json::Value = serde_json::from_str(&read(&out, "probe.json")).unwrap();
    // 4 training episodes: all their states fit the decoder (fewer than 8000).
    let decoder = &json["decoders"][0];
    assert_eq!(decoder["rows"], decoder["available_rows"]);
    assert_eq!(decoder["features"], 32 * 48);
    // Every transition moves the object more than 5 mm.
    let transitions = json["transitions"].as_array().unwrap();
    assert!(!transitions.is_empty());
    assert!(transitions
        .iter()
        .all(|t| t["displacement_mm"].as_f64().unwrap() > 5.0));
    assert!(read(&out, "probe.md").contains("## Decoders"));
}

#[test]
fn bad_input_is_refused_in_one_sentence() {
    let p = pipeline();
    let out = p.dir.path().join("refused");
    let out = out.to_str().unwrap();
    let (cache, model) = (p.path("latents"), p.path("model"));
    // A cache of random episodes only, whose objects never move.
    let random: PathBuf = p.dir.path().join("random-walk");
    write_random_walk_cache(&random, &[30, 30, 30, 30, 30], "random", 1, 4).unwrap();
    let random = random.to_str().unwrap();
    let refused = |command: &str, checkpoint: &str, cache: &str, extra: &[&str]| {
        let mut args = vec![
            command,
            "--checkpoint",
            checkpoint,
            "--cache",
            cache,
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        refused(plannable().args(args))
    };
    let cases = [
        (
            refused("probe", &model, &cache, &["--lookahead", "500"]),
            "--lookahead 500 is longer than every validation episode",
        ),
        (
            refused("probe", &model, &cache, &["--min-displacement=-1"]),
            "--min-displacement -1 is not a displacement in mm",
        ),
        (
            refused("identify", &model, &cache, &["--lookahead", "1,x"]),
            "'x' for '--lookahead <LOOKAHEAD>'",
        ),
        (
            refused("identify", &model, &cache, &["--alternatives", "0"]),
            "--alternatives must be at least 1",
        ),
        (
            refused("probe", &model, "/nonexistent/cache", &[]),
            "/nonexistent/cache/manifest.json",
        ),
        (
            refused("identify", "random-init", random, &[]),
            "no successful expert episode",
        ),
        (
            refused("probe", "random-init", random, &[]),
            "no validation transition moves the object more than 5 mm",
        ),
    ];
    for (line, expected) in &cases {
        assert!(line.contains(expected), "expected `{expected}` in: {line}");
    }
    // The library's refusal names no flag; the command line adds the one to change.
    assert!(
        cases[6]
            .0
            .ends_with("; lower --min-displacement to count smaller motions"),
        "{}",
        cases[6].0
    );
    assert!(
        !Path::new(out).exists(),
        "nothing is written for refused input"
    );
}
