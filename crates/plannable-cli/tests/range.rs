//! `plannable range` through the binary on synthetic latent caches (no
//! simulator needed: the measurement reads only a cache and checkpoints):
//! the result folder, several models on one table, determinism, and the
//! refusals of bad input (settings named by their flags); `plannable
//! report` indexing a range folder.

mod common;

use common::{assert_result_folder, plannable, stderr, train_tiny};
use plannable_data::synthetic::write_random_walk_cache;
use std::path::{Path, PathBuf};
use std::process::Output;

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A synthetic cache of random-walk episodes of `lengths` blocks (`mode`
/// `expert` or `random`), pooled latents of width `dim`, in `dir/name`.
fn cache_in(dir: &Path, name: &str, lengths: &[usize], mode: &str, dim: usize) -> PathBuf {
    let cache = dir.join(name);
    write_random_walk_cache(&cache, lengths, mode, 1, dim).unwrap();
    cache
}

/// The stderr of a command refused as bad input: exit status 2, one line.
fn one_sentence(o: &Output) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
    err
}

/// A tiny predictor trained for one epoch on `cache`.
fn train(cache: &Path, out: &Path) {
    train_tiny(cache, out, &["--epochs", "1", "--threads", "1"]);
}

/// `plannable range` of `checkpoint` on `cache` into `out`, plus `extra`.
fn range(checkpoint: &str, cache: &Path, out: &Path, extra: &[&str]) -> Output {
    plannable()
        .args(["range", "--checkpoint", checkpoint, "--cache", path(cache)])
        .args(["--out", path(out)])
        .args(extra)
        .output()
        .unwrap()
}

/// What a command that must succeed printed.
fn printed(o: Output) -> String {
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn writes_the_result_folder_for_several_models_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let cache = cache_in(dir.path(), "cache", &[30, 26, 34, 28, 31], "expert", 6);
    let ckpt = dir.path().join("trained");
    train(&cache, &ckpt);
    let models = format!("trained={},random-init", path(&ckpt));
    let run = |out: &Path| {
        let extra = ["--lookahead", "1,3,10", "--candidates", "20"];
        printed(range(&models, &cache, out, &extra))
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let printed = run(&a);
    run(&b);
    assert!(
        printed.contains("| trained | 5 |") && printed.contains("| random-init | 5 |"),
        "{printed}"
    );
    let figures = [
        "percentile_by_lookahead",
        "range_vs_task_length",
        "dispersion_by_lookahead",
    ];
    assert_result_folder(&a, "range", "windows", &figures);
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    assert_eq!(read(&a, "windows.csv"), read(&b, "windows.csv"));
    assert_eq!(read(&a, "range.csv"), read(&b, "range.csv"));
    let md = read(&a, "range.md");
    assert!(
        md.contains("synthetic (not pretrained)") && md.contains("P*@10"),
        "{md}"
    );
    // Long CSV: 2 models x 3 lookaheads x (all + 2 tasks).
    assert_eq!(read(&a, "range.csv").lines().count(), 1 + 2 * 3 * 3);
    let json: serde_json::Value = serde_json::from_str(&read(&a, "range.json")).unwrap();
    assert_eq!(json["curves"].as_array().unwrap().len(), 2);
}

#[test]
fn a_horizon_sweep_draws_the_family_of_curves() {
    let dir = tempfile::tempdir().unwrap();
    let cache = cache_in(dir.path(), "cache", &[45, 40], "expert", 4);
    let out = dir.path().join("out");
    printed(range(
        "random-init",
        &cache,
        &out,
        &[
            "--horizon",
            "5,10,20",
            "--lookahead",
            "1,5",
            "--candidates",
            "10",
            "--score",
            "sqeuclidean",
        ],
    ));
    assert!(out.join("horizon_sweep.svg").is_file());
    let svg = std::fs::read_to_string(out.join("horizon_sweep.svg")).unwrap();
    assert!(svg.contains("random-init, K=20"), "one curve per horizon");
    // `--score`, the flag's old name, still sets the distance.
    let md = std::fs::read_to_string(out.join("range.md")).unwrap();
    assert!(
        md.contains("min over the rollout of squared-euclidean"),
        "{md}"
    );
}

#[test]
fn bad_inputs_are_refused_with_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let cache = cache_in(dir.path(), "cache", &[12, 14], "expert", 6);
    let random = cache_in(dir.path(), "random", &[30], "random", 6);
    let other = cache_in(dir.path(), "other", &[30, 30, 30, 30, 30], "expert", 5);
    let other_ckpt = dir.path().join("other-ckpt");
    train(&other, &other_ckpt);
    let out = dir.path().join("out");
    let untrained = |extra: &[&str]| range("random-init", &cache, &out, extra);
    let both = format!("random-init,{}", path(&other_ckpt));
    let cases: Vec<(Output, &str)> = vec![
        (
            range("random-init", &random, &out, &[]),
            "no successful expert episode",
        ),
        (
            untrained(&["--lookahead", "15,20"]),
            "--lookahead 15,20 is longer than every expert episode",
        ),
        (
            untrained(&["--thresholds", "10,150"]),
            "--thresholds 150 is not a percentile in (0, 100]",
        ),
        (range(&both, &cache, &out, &[]), "latent_dim"),
        (
            untrained(&["--horizon", "0"]),
            "--horizon must list positive rollout horizons",
        ),
        (
            untrained(&["--horizon", "20"]),
            "--horizon 20 leaves no window",
        ),
        (
            untrained(&["--alternatives", "perturbed:0"]),
            "--alternatives perturbed:0 needs a noise std SIGMA > 0",
        ),
        (
            untrained(&["--distance", "cosine", "--candidates", "0"]),
            "--candidates must be at least 1",
        ),
        (range("/nonexistent", &cache, &out, &[]), "/nonexistent"),
    ];
    for (o, expected) in cases {
        let err = one_sentence(&o);
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
    }
    // Values the command line cannot parse are refused by clap, which names
    // the flag and adds its pointer to --help.
    let unparsed = [
        (
            untrained(&["--alternatives", "perturbed"]),
            "'perturbed' for '--alternatives <ALTERNATIVES>': expected `random`, \
             `perturbed:SIGMA` (e.g. perturbed:0.25) or `gaussian-matched`",
        ),
        (
            untrained(&["--horizon", "5,x"]),
            "'5,x' for '--horizon <HORIZON>': expected `matched` or a list like 5,10,20",
        ),
        (
            untrained(&["--lookahead", "1,x"]),
            "'x' for '--lookahead <LOOKAHEAD>'",
        ),
        (
            untrained(&["--distance", "l2"]),
            "[possible values: cosine, squared-euclidean, l1]",
        ),
    ];
    for (o, expected) in unparsed {
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.starts_with("error: invalid value"), "{err}");
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
        assert!(
            err.trim_end()
                .ends_with("\n\nFor more information, try '--help'."),
            "{err}"
        );
    }
}

#[test]
fn report_indexes_a_results_folder_and_refuses_a_missing_one() {
    let dir = tempfile::tempdir().unwrap();
    let cache = cache_in(dir.path(), "cache", &[30, 26], "expert", 4);
    let results = dir.path().join("results");
    let out = results.join("range");
    let extra = ["--lookahead", "1,3", "--candidates", "10"];
    printed(range("random-init", &cache, &out, &extra));
    let report = |args: &[&str]| plannable().arg("report").args(args).output().unwrap();
    printed(report(&[path(&results), "--title", "Range <test>"]));
    let page = std::fs::read_to_string(results.join("index.html")).unwrap();
    assert!(page.contains("<title>Range &lt;test&gt;</title>"));
    assert!(
        page.contains("<img src=\"range/percentile_by_lookahead.png\""),
        "{page}"
    );
    assert!(page.contains("href=\"range/windows.csv\""));

    let missing = dir.path().join("missing");
    let err = one_sentence(&report(&[path(&missing)]));
    assert!(err.contains("not a folder"), "{err}");
}
