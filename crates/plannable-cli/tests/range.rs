//! `plannable range` through the binary on synthetic latent caches (no
//! simulator needed: the measurement reads only a cache and checkpoints):
//! the result folder, several models on one table, determinism, and the
//! refusals of bad input (settings named by their flags); `plannable
//! report` indexing a range folder.

use plannable_data::synthetic::write_random_walk_cache;
use std::path::Path;
use std::process::{Command, Output};

fn plannable(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plannable"))
        .args(args)
        .output()
        .unwrap()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A tiny predictor trained for one epoch on `cache`.
fn train(cache: &Path, out: &Path) {
    let o = plannable(&[
        "train",
        "--latents",
        path(cache),
        "--out",
        path(out),
        "--width",
        "16",
        "--depth",
        "1",
        "--heads",
        "2",
        "--epochs",
        "1",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn writes_the_result_folder_for_several_models_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    write_random_walk_cache(&cache, &[30, 26, 34, 28, 31], "expert", 1, 6).unwrap();
    let ckpt = dir.path().join("trained");
    train(&cache, &ckpt);
    let run = |out: &Path| {
        let models = format!("trained={},random-init", path(&ckpt));
        let o = plannable(&[
            "range",
            "--checkpoint",
            &models,
            "--cache",
            path(&cache),
            "--out",
            path(out),
            "--lookahead",
            "1,3,10",
            "--candidates",
            "20",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8(o.stdout).unwrap()
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let printed = run(&a);
    run(&b);
    assert!(
        printed.contains("| trained | 5 |") && printed.contains("| random-init | 5 |"),
        "{printed}"
    );
    for file in [
        "manifest.json",
        "range.json",
        "range.md",
        "range.csv",
        "windows.csv",
        "percentile_by_lookahead.svg",
        "percentile_by_lookahead.png",
        "range_vs_task_length.svg",
        "dispersion_by_lookahead.png",
    ] {
        assert!(a.join(file).is_file(), "{file} missing");
    }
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
    let cache = dir.path().join("cache");
    write_random_walk_cache(&cache, &[45, 40], "expert", 1, 4).unwrap();
    let out = dir.path().join("out");
    let o = plannable(&[
        "range",
        "--checkpoint",
        "random-init",
        "--cache",
        path(&cache),
        "--out",
        path(&out),
        "--horizon",
        "5,10,20",
        "--lookahead",
        "1,5",
        "--candidates",
        "10",
        "--score",
        "sqeuclidean",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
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
    let cache = dir.path().join("cache");
    write_random_walk_cache(&cache, &[12, 14], "expert", 1, 6).unwrap();
    let random = dir.path().join("random");
    write_random_walk_cache(&random, &[30], "random", 1, 6).unwrap();
    let other = dir.path().join("other");
    write_random_walk_cache(&other, &[30, 30, 30, 30, 30], "expert", 1, 5).unwrap();
    let other_ckpt = dir.path().join("other-ckpt");
    train(&other, &other_ckpt);
    let out = dir.path().join("out");
    let range = |cache: &Path, checkpoint: &str, extra: &[&str]| {
        let mut args = vec!["range", "--cache", path(cache), "--out", path(&out)];
        args.extend_from_slice(&["--checkpoint", checkpoint]);
        args.extend_from_slice(extra);
        plannable(&args)
    };
    let untrained = |extra: &[&str]| range(&cache, "random-init", extra);
    let both = format!("random-init,{}", path(&other_ckpt));
    let cases: Vec<(Output, &str)> = vec![
        (
            range(&random, "random-init", &[]),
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
        (range(&cache, &both, &[]), "latent_dim"),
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
        (range(&cache, "/nonexistent", &[]), "/nonexistent"),
    ];
    for (o, expected) in cases {
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(expected), "expected `{expected}` in: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
    }
    // Values the command line cannot parse are refused by clap, which names
    // the flag and adds its pointer to --help.
    let unparsed = [
        (
            untrained(&["--alternatives", "perturbed"]),
            "'perturbed' for '--alternatives <ALTERNATIVES>': expected `random` or \
             `perturbed:SIGMA`",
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
            untrained(&["--distance", "l1"]),
            "[possible values: cosine, squared-euclidean]",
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
    let cache = dir.path().join("cache");
    write_random_walk_cache(&cache, &[30, 26], "expert", 1, 4).unwrap();
    let results = dir.path().join("results");
    let out = results.join("range");
    let o = plannable(&[
        "range",
        "--checkpoint",
        "random-init",
        "--cache",
        path(&cache),
        "--out",
        path(&out),
        "--lookahead",
        "1,3",
        "--candidates",
        "10",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = plannable(&["report", path(&results), "--title", "Range <test>"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = std::fs::read_to_string(results.join("index.html")).unwrap();
    assert!(page.contains("<title>Range &lt;test&gt;</title>"));
    assert!(
        page.contains("<img src=\"range/percentile_by_lookahead.png\""),
        "{page}"
    );
    assert!(page.contains("href=\"range/windows.csv\""));

    let missing = dir.path().join("missing");
    let o = plannable(&["report", path(&missing)]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not a folder"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
}
