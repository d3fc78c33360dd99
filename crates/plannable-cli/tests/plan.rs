//! `plannable plan sim` (the default critic, spelled `plan --critic sim`
//! and `plan` too) end to end on the real Meta-World with a tiny search
//! budget: resume after a kill, shards + merge against one run,
//! determinism, and the refusals of bad input.

mod common;

use common::{
    assert_same_outcomes, by_key, kill_after_episodes, plannable, refused, stderr, tiny_plan,
    TINY_SEARCH,
};
use std::path::Path;
use std::process::Command;

/// `plan` with the tiny budget on reach and door-open, plus `extra`.
fn plan(extra: &[&str], out: &Path) -> Command {
    plan_on("reach,door-open", extra, out)
}

fn plan_on(tasks: &str, extra: &[&str], out: &Path) -> Command {
    tiny_plan(&[], tasks, extra, out)
}

#[test]
fn runs_are_deterministic_and_shards_merge_into_the_single_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // The same run in each spelling of the exact-dynamics critic.
    for (name, critic) in [
        ("one", None),
        ("two", Some("sim")),
        ("three", Some("--critic=sim")),
    ] {
        let mut cmd = plannable();
        cmd.arg("plan").args(critic).args(TINY_SEARCH);
        cmd.args(["--tasks", "reach,door-open", "--episodes", "2", "--out"]);
        let out = cmd.arg(p(name)).output().unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
    }
    assert_eq!(by_key(&p("one")).len(), 4);
    assert_same_outcomes(&p("one"), &p("two"));
    assert_same_outcomes(&p("one"), &p("three"));
    assert_eq!(
        by_key(&p("one")).values().next().unwrap().condition,
        by_key(&p("three")).values().next().unwrap().condition
    );
    let actions =
        |path: &Path| -> usize { by_key(path).values().map(|r| r.outcome.actions.len()).sum() };
    assert!(actions(&p("one")) > 0, "episodes execute actions");

    for shard in ["0/3", "1/3", "2/3"] {
        let out = plan(
            &["--episodes", "2", "--shard", shard],
            &p(&format!("s{}", &shard[..1])),
        )
        .output()
        .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let merged = plannable()
        .args(["merge", "--out"])
        .arg(p("merged"))
        .args([p("s0"), p("s1"), p("s2")])
        .output()
        .unwrap();
    assert!(merged.status.success(), "{}", stderr(&merged));
    assert_same_outcomes(&p("one"), &p("merged"));

    let cli = |args: &[&str]| plannable().args(args).output().unwrap();
    let one = p("one").display().to_string();
    let summary = cli(&["summary", &one, "--plot"]);
    assert!(summary.status.success(), "{}", stderr(&summary));
    let table = String::from_utf8_lossy(&summary.stdout);
    assert!(
        table.contains("| reach |") && table.contains("| all |"),
        "{table}"
    );
    for ext in ["md", "csv", "json", "svg", "png"] {
        assert!(p(&format!("one.summary.{ext}")).is_file(), "summary.{ext}");
    }
    let cmp_json = p("cmp.json").display().to_string();
    let two = p("two").display().to_string();
    let cmp = cli(&["compare", &one, &two, "--out", &cmp_json]);
    assert!(cmp.status.success(), "{}", stderr(&cmp));
    let printed = String::from_utf8_lossy(&cmp.stdout);
    assert!(printed.contains("gains (B solved, A not): 0, losses: 0"));
    let md = std::fs::read_to_string(p("cmp.md")).unwrap();
    assert!(
        md.contains("gains (B solved, A not): 0") && md.contains("| reach |"),
        "{md}"
    );
    assert!(p("cmp.json").is_file());

    // Nothing in common with a run of other episodes: a clear refusal.
    let other = p("other");
    assert!(plan_on("drawer-close", &["--episodes", "1"], &other)
        .status()
        .unwrap()
        .success());
    let line = refused(plannable().args(["compare", &one, &other.display().to_string()]));
    assert!(line.contains("share no"), "{line}");
}

#[test]
fn a_killed_run_resumes_with_every_episode_exactly_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.jsonl");
    let partial = kill_after_episodes(&mut plan(&["--episodes", "6"], &out), &out, 2);
    assert!((2..12).contains(&partial), "killed after {partial}");
    let rerun = plannable()
        .arg("plan")
        .args(TINY_SEARCH)
        .args(["--tasks", "reach,door-open", "--episodes", "6", "--resume"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(rerun.status.success(), "{}", stderr(&rerun));
    assert_eq!(by_key(&out).len(), 12);
    let reference = dir.path().join("ref.jsonl");
    assert!(plan(&["--episodes", "6"], &reference)
        .status()
        .unwrap()
        .success());
    assert_same_outcomes(&out, &reference);
}

#[test]
fn bad_inputs_are_refused_with_one_sentence_and_no_data_lost() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.jsonl");
    assert!(plan_on("reach", &["--episodes", "1"], &out)
        .status()
        .unwrap()
        .success());
    let before = std::fs::read(&out).unwrap();

    // A results file of another condition (another lookahead) passed to --resume.
    let line = refused(
        plannable()
            .arg("plan")
            .args(TINY_SEARCH)
            .args(["--episodes", "1", "--tasks", "reach"])
            .args(["--lookahead", "20", "--resume"])
            .arg(&out),
    );
    assert!(line.contains("condition"), "{line}");
    assert_eq!(std::fs::read(&out).unwrap(), before);

    // A malformed line.
    let broken = dir.path().join("broken.jsonl");
    std::fs::write(&broken, [before.clone(), b"{oops}\n".to_vec()].concat()).unwrap();
    let line = refused(&mut plan_on("reach", &["--episodes", "1"], &broken));
    assert!(line.contains("line 2"), "{line}");

    let line = refused(&mut plan(&["--shard", "3/2"], &dir.path().join("s.jsonl")));
    assert!(line.contains("--shard") && line.contains("3/2"), "{line}");

    let line = refused(&mut plan(
        &["--critic", "oracle"],
        &dir.path().join("c.jsonl"),
    ));
    assert!(
        line.contains("'oracle'") && line.contains("--critic"),
        "{line}"
    );
    assert!(!dir.path().join("s.jsonl").exists() && !dir.path().join("c.jsonl").exists());
}
