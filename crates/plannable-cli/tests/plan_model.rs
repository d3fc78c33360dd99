//! `plannable plan model` (spelled `plan --critic model` too) end to end on
//! the real Meta-World: the shared tiny checkpoint (collect -> encode with
//! `pixels` -> train, `common::pipeline`), a tiny search budget and short
//! episodes; determinism, resume after a kill, shards, summary and compare;
//! the untrained control and the other targets and feedback modes; the
//! control-step benchmark; and the refusals of bad input.

mod common;

use common::{
    assert_same_outcomes, by_key, error_line, kill_after_episodes, ok, pipeline, plannable,
    refused, stderr, tiny_plan, TINY_SEARCH,
};
use plannable_results::episodes::same_outcome;
use plannable_results::EpisodeRecord;
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Stdio};

/// The tiny search with one libtorch thread per worker and 60-step
/// episodes (reach's expert needs about 52).
const LEARNED: [&str; 4] = ["--threads", "1", "--max-steps", "60"];

/// The checkpoint every test plans with: the shared tiny pipeline's.
fn checkpoint() -> &'static Path {
    &pipeline().checkpoint
}

/// `plan --critic model` on the test checkpoint with the tiny budget, plus `extra`.
fn plan(tasks: &str, extra: &[&str], out: &Path) -> Command {
    plan_with(checkpoint().as_os_str(), tasks, extra, out)
}

/// [`plan`] with another `--checkpoint` value (e.g. `random-init:DIR`).
fn plan_with(spec: &OsStr, tasks: &str, extra: &[&str], out: &Path) -> Command {
    let critic = ["--critic", "model", "--checkpoint"].map(OsStr::new);
    let mut cmd = tiny_plan(&[&critic[..], &[spec]].concat(), tasks, &LEARNED, out);
    cmd.args(extra);
    cmd
}

/// The timing parts of a learned-model episode's record.
const PARTS: [&str; 7] = [
    "encode",
    "encode_demo",
    "localise",
    "predict",
    "cem",
    "reset",
    "execute",
];

/// The timing parts recorded for an episode.
fn timing_parts(r: &EpisodeRecord) -> Vec<&str> {
    r.outcome.timing.iter().map(|(k, _)| k.as_str()).collect()
}

#[test]
fn learned_critic_runs_are_deterministic_resume_after_a_kill_and_shard() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);

    // The reference run: three episodes.
    ok(&mut plan("reach", &["--episodes", "3"], &p("a")));
    let a = by_key(&p("a"));
    assert_eq!(a.len(), 3);
    for r in a.values() {
        assert!(
            r.outcome.omitted.is_none(),
            "the expert succeeds in 60 steps"
        );
        assert!(r.outcome.decisions > 0 && !r.outcome.actions.is_empty());
        assert_eq!(timing_parts(r), PARTS);
        let s = &r.settings;
        assert_eq!(s["critic"], "model");
        assert_eq!(s["budget"], "8x2x1");
        assert_eq!(s["world_model"]["encoder"], "pixels");
        assert_eq!(s["world_model"]["tokens"], "2x4x4");
        assert_eq!(s["world_model"]["predictor"]["kind"], "trained");
        assert_eq!(
            s["world_model"]["checkpoint_sha256"]
                .as_str()
                .unwrap()
                .len(),
            64
        );
        assert_eq!(s["model_loop"]["feedback"], "mpc");
        assert_eq!(s["model_loop"]["observe_every"], 1);
    }

    // The same episodes in lockstep (the two workers in one group, one
    // predictor call per CEM iteration for both): the same condition, the
    // same actions bit for bit (one libtorch thread per job).
    let lockstep =
        ok(plan("reach", &["--episodes", "3", "--lockstep", "2"], &p("l")).stdout(Stdio::piped()));
    assert!(
        String::from_utf8_lossy(&lockstep.stdout).contains("lockstep groups of 2"),
        "{}",
        String::from_utf8_lossy(&lockstep.stdout)
    );
    assert_same_outcomes(&p("a"), &p("l"));
    for (k, r) in by_key(&p("l")) {
        assert_eq!(
            r.settings, a[&k].settings,
            "lockstep is not part of the condition"
        );
    }

    // A rerun appends nothing.
    let before = std::fs::read(p("a")).unwrap();
    let again = ok(plan("reach", &["--episodes", "3"], &p("a")).stdout(Stdio::piped()));
    assert!(String::from_utf8_lossy(&again.stdout).contains("ran 0 episodes (3 already"));
    assert_eq!(std::fs::read(p("a")).unwrap(), before);

    // Killed after its first episode, then resumed: the same outcomes as the
    // reference run (so the same seed gives the same episodes).
    let partial = kill_after_episodes(
        &mut plan("reach", &["--episodes", "3"], &p("b")),
        &p("b"),
        1,
    );
    assert!((1..3).contains(&partial), "killed after {partial}");
    // Resumed with the subcommand spelling: the same condition.
    let mut resume = plannable();
    resume
        .args(["plan", "model", "--checkpoint"])
        .arg(checkpoint())
        .args(TINY_SEARCH)
        .args(LEARNED)
        .args(["--tasks", "reach", "--episodes", "3", "--resume"])
        .arg(p("b"));
    ok(&mut resume);
    assert_same_outcomes(&p("a"), &p("b"));

    // One shard holds exactly its episode of the reference run.
    ok(&mut plan(
        "reach",
        &["--episodes", "3", "--shard", "1/3"],
        &p("s1"),
    ));
    let shard = by_key(&p("s1"));
    assert_eq!(shard.keys().map(|k| k.1).collect::<Vec<_>>(), vec![1]);
    assert!(same_outcome(
        &shard[&("reach".into(), 1)],
        &a[&("reach".into(), 1)]
    ));

    // Summary and compare read learned-critic results like any other.
    let a_path = p("a").display().to_string();
    let summary = ok(plannable().args(["summary", &a_path]));
    assert!(String::from_utf8_lossy(&summary.stdout).contains("| reach |"));
    let cmp = ok(plannable().args(["compare", &a_path, &p("b").display().to_string()]));
    assert!(String::from_utf8_lossy(&cmp.stdout).contains("gains (B solved, A not): 0, losses: 0"));
}

#[test]
fn the_untrained_control_other_targets_and_feedback_modes_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let control = [
        "--episodes",
        "1",
        "--init-seed",
        "3",
        "--target",
        "goal-image",
        "--goal-reset",
        "other",
        "--observe-every",
        "3",
    ];
    let untrained = format!("random-init:{}", checkpoint().display());
    ok(&mut plan_with(
        untrained.as_ref(),
        "reach",
        &control,
        &p("control"),
    ));
    let imagination = [
        "--episodes",
        "1",
        "--feedback",
        "none",
        "--target",
        "goal-image",
        "--distance",
        "squared-euclidean",
    ];
    ok(&mut plan("reach", &imagination, &p("none")));
    let (control, none) = (by_key(&p("control")), by_key(&p("none")));
    let (c, n) = (
        control.values().next().unwrap(),
        none.values().next().unwrap(),
    );
    assert_ne!(c.condition, n.condition);
    assert_eq!(
        c.settings["world_model"]["predictor"],
        serde_json::json!({"kind": "random-init", "seed": 3})
    );
    assert_eq!(
        c.settings["target"],
        serde_json::json!({"kind": "goal", "reset": "other"})
    );
    assert_eq!(c.settings["model_loop"]["observe_every"], 3);
    assert_eq!(n.settings["model_loop"]["feedback"], "none");
    assert_eq!(n.settings["model_loop"]["distance"], "squared-euclidean");
    for r in [c, n] {
        assert!(r.outcome.omitted.is_none() && r.outcome.decisions > 0);
        assert_eq!(timing_parts(r), PARTS);
    }
    let seconds =
        |r: &EpisodeRecord, part: &str| r.outcome.timing.iter().find(|(k, _)| k == part).unwrap().1;
    assert_eq!(seconds(n, "localise"), 0.0, "a goal needs no localisation");
}

#[test]
fn the_control_step_benchmark_reports_the_share_of_each_part() {
    let bench = |extra: &[&str]| {
        let out = ok(plannable()
            .args(["bench", "control-step", "--task", "reach", "--steps", "2"])
            .args(["--candidates", "8", "--elites", "2", "--horizon", "2"])
            .args(["--iterations", "1", "--threads", "1"])
            .args(extra));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let table = bench(&["--tokens", "pooled"]);
    assert!(
        table.contains("| encode | localise | predict | cem | execute | other |"),
        "{table}"
    );
    assert!(
        table.contains("| baseline (untrained) | 256x4x4 | pixels | pooled | 1 x 48 |"),
        "{table}"
    );
    // A trained checkpoint is measured as plan loads it: its own pooling and size.
    let ckpt = checkpoint().display().to_string();
    let table = bench(&["--checkpoint", &ckpt]);
    let want = format!("| {ckpt} | 32x1x2 | pixels | 2x4x4 | 32 x 48 |");
    assert!(table.contains(&want), "{want} in {table}");
}

#[test]
fn bad_inputs_are_refused_with_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let with_checkpoint = |ckpt: &Path, extra: &[&str]| {
        let mut cmd = plannable();
        cmd.args([
            "plan",
            "--critic",
            "model",
            "--tasks",
            "reach",
            "--checkpoint",
        ])
        .arg(ckpt)
        .args(extra)
        .arg("--out")
        .arg(p("r.jsonl"));
        cmd
    };

    // A folder that is not a checkpoint.
    let empty = p("empty");
    std::fs::create_dir_all(&empty).unwrap();
    // A checkpoint whose encoder this build lacks, or that needs weights.
    let copy = |name: &str, encoder: &str, sha: Option<&str>| {
        let to = p(name);
        std::fs::create_dir_all(&to).unwrap();
        for f in ["model.safetensors", "stats.safetensors"] {
            std::fs::copy(checkpoint().join(f), to.join(f)).unwrap();
        }
        let text = std::fs::read_to_string(checkpoint().join("config.json")).unwrap();
        let mut config: serde_json::Value = serde_json::from_str(&text).unwrap();
        config["training"]["latents"]["encoder"] = encoder.into();
        config["training"]["latents"]["weights_sha256"] = sha.into();
        std::fs::write(to.join("config.json"), config.to_string()).unwrap();
        to
    };
    let unknown = copy("unknown", "clip-vitl14", None);
    let weighted = copy("weighted", "dinov2-vitl14", Some("ab12"));
    let no_weights = p("no-such-weights").display().to_string();
    // Each checkpoint with its flags, and what the error line must say.
    let cases: [(&Path, &[&str], &[&str]); 10] = [
        (&empty, &[], &["is not a predictor checkpoint"]),
        (
            &unknown,
            &[],
            &["`clip-vitl14`, which this build does not have"],
        ),
        (&weighted, &[], &["--encoder-weights"]),
        (
            &weighted,
            &["--encoder-weights", &no_weights],
            &["--encoder-weights", "no-such-weights"],
        ),
        (
            checkpoint(),
            &["--encoder-weights", "/tmp"],
            &["weight-free"],
        ),
        // Bad flag values and combinations.
        (
            checkpoint(),
            &["--observe-every", "0"],
            &["--observe-every 0"],
        ),
        (
            checkpoint(),
            &["--feedback", "none", "--observe-every", "5"],
            &["applies to --feedback mpc"],
        ),
        (
            checkpoint(),
            &["--target", "goal-image", "--goal-reset", "previous"],
            &["'previous'", "--goal-reset"],
        ),
        (
            checkpoint(),
            &["--goal-reset", "other"],
            &["--goal-reset applies to --target goal-image"],
        ),
        (
            checkpoint(),
            &["--lockstep", "3", "--jobs", "4"],
            &["--jobs 4 is not a multiple of --lockstep 3"],
        ),
    ];
    for (ckpt, extra, expected) in cases {
        let e = refused(&mut with_checkpoint(ckpt, extra));
        for part in expected {
            assert!(e.contains(part), "{part} in {e}");
        }
    }
    let missing = plannable()
        .args(["plan", "--critic", "model", "--tasks", "reach", "--out"])
        .arg(p("r.jsonl"))
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    let e = error_line(&missing);
    assert!(e.contains("required arguments were not provided"), "{e}");
    assert!(
        stderr(&missing).contains("--checkpoint <DIR|random-init:DIR>"),
        "{}",
        stderr(&missing)
    );
    let e = refused(
        plannable()
            .args([
                "plan",
                "--critic",
                "sim",
                "--tasks",
                "reach",
                "--feedback",
                "none",
                "--out",
            ])
            .arg(p("r.jsonl")),
    );
    assert!(e.contains("unexpected argument '--feedback'"), "{e}");
    assert!(!p("r.jsonl").exists(), "a refused run writes nothing");
}
