//! `plannable run`: every experiment file of `experiments/` is a valid plan
//! at every scale (its commands parse as the CLI parses them); bad files are
//! refused naming the file and the stage; `--slurm` writes scripts bash
//! accepts, whose submission chains the stages (checked with a stand-in
//! `sbatch` that records its arguments: no Slurm controller runs here); a
//! real run executes its stages in order, skips finished ones and stops at
//! a failing one.

mod common;

use common::{ok, plannable, refused, stderr};
use std::path::{Path, PathBuf};

fn experiments() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_experiment_file_is_a_valid_plan_at_every_scale() {
    let files = experiments();
    assert!(files.len() >= 8, "{files:?}");
    for file in &files {
        for scale in ["demo", "cpu", "paper"] {
            let out = ok(plannable()
                .arg("run")
                .arg(file)
                .args(["--scale", scale, "--dry-run"]));
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(text.contains(&format!("scale {scale}")), "{text}");
            assert!(text.contains("estimated"), "{text}");
            assert!(
                !text.contains("no estimate"),
                "{}: a stage without an estimate",
                file.display()
            );
        }
    }
}

#[test]
fn bad_experiment_files_are_refused_naming_the_file_and_the_stage() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    let text = r#"
name = "bad"
title = "t"
[scale.demo]
tasks = "reach"
[scale.cpu]
tasks = "reach"
[scale.paper]
tasks = "reach"
[[stage]]
name = "gate"
args = ["gate", "--tasks", "{tasks}", "--episodez", "1", "--out", "{out}/gate.json"]
"#;
    std::fs::write(&file, text).unwrap();
    let line = refused(plannable().arg("run").arg(&file).arg("--dry-run"));
    assert!(
        line.contains("bad.toml") && line.contains("\"gate\"") && line.contains("--episodez"),
        "{line}"
    );
    std::fs::write(&file, text.replace("[scale.cpu]", "[scale.laptop]")).unwrap();
    let line = refused(plannable().arg("run").arg(&file).arg("--dry-run"));
    assert!(
        line.contains("bad.toml") && line.contains("[scale.cpu]"),
        "{line}"
    );
}

#[test]
fn slurm_scripts_parse_and_submit_the_stages_as_a_dependency_chain() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/exact-lookahead.toml");
    ok(plannable()
        .arg("run")
        .arg(&file)
        .args([
            "--scale",
            "paper",
            "--slurm",
            "--shards",
            "4",
            "--partition",
            "gpu",
            "--out",
        ])
        .arg(&out));
    let slurm = out.join("slurm");
    let mut scripts: Vec<PathBuf> = std::fs::read_dir(&slurm)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    scripts.sort();
    // 4 plan stages (array + merge each) and 5 others, plus submit.sh.
    assert_eq!(scripts.len(), 4 * 2 + 5 + 1, "{scripts:?}");
    for script in &scripts {
        let check = std::process::Command::new("bash")
            .arg("-n")
            .arg(script)
            .output()
            .unwrap();
        assert!(
            check.status.success(),
            "{}: {}",
            script.display(),
            stderr(&check)
        );
    }
    let array = std::fs::read_to_string(slurm.join("01-L5-K5.sbatch")).unwrap();
    assert!(array.contains("#SBATCH --partition=gpu"), "{array}");
    assert!(
        array.contains("--shard \"$i/$n\"") && array.contains("L5-K5.shard-$i.jsonl"),
        "{array}"
    );
    // A stand-in sbatch records its arguments and answers job ids.
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let log = dir.path().join("sbatch.log");
    let fake = format!(
        "#!/usr/bin/env bash\necho \"$*\" >> {}\necho $(( $(wc -l < {}) + 100 ))\n",
        log.display(),
        log.display()
    );
    std::fs::write(bin.join("sbatch"), fake).unwrap();
    std::process::Command::new("chmod")
        .arg("+x")
        .arg(bin.join("sbatch"))
        .status()
        .unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    let submitted = std::process::Command::new("bash")
        .arg(slurm.join("submit.sh"))
        .env("PATH", path)
        .output()
        .unwrap();
    assert!(submitted.status.success(), "{}", stderr(&submitted));
    let calls: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(calls.len(), 13);
    assert_eq!(calls[0], "--parsable --array=0-3 01-L5-K5.sbatch");
    assert_eq!(
        calls[1],
        "--parsable --dependency=afterok:101 01-L5-K5-merge.sbatch"
    );
    assert!(
        calls[2].starts_with("--parsable --dependency=afterok:102 --array=0-3 02-"),
        "{calls:?}"
    );
    assert_eq!(
        calls[12],
        "--parsable --dependency=afterok:112 09-report.sbatch"
    );
    let merge = std::fs::read_to_string(slurm.join("01-L5-K5-merge.sbatch")).unwrap();
    assert!(
        merge.contains(" merge ") && merge.contains("L5-K5.shard-3.jsonl"),
        "{merge}"
    );
}

#[test]
fn a_run_executes_its_stages_in_order_skips_finished_ones_and_stops_at_a_failure() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("small.toml");
    let out = dir.path().join("out");
    let text = r#"
name = "small"
title = "the expert gate, then a summary of a missing file"
[scale.demo]
tasks = "reach"
[scale.cpu]
tasks = "reach"
[scale.paper]
tasks = "reach"
[[stage]]
name = "gate"
args = ["gate", "--tasks", "{tasks}", "--episodes", "1", "--out", "{out}/gate.json"]
done_when = "{out}/gate.json"
minutes = { demo = 0.1, cpu = 0.1, paper = 0.1 }
"#;
    std::fs::write(&file, text).unwrap();
    let run = || {
        let mut cmd = plannable();
        cmd.arg("run").arg(&file).arg("--out").arg(&out);
        cmd
    };
    let first = ok(&mut run());
    assert!(out.join("gate.json").is_file());
    assert!(String::from_utf8_lossy(&first.stdout).contains("finished"));
    let second = ok(&mut run());
    assert!(String::from_utf8_lossy(&second.stdout).contains("== 1/1 gate: done, skipped"));
    let failing = format!(
        "{text}\n[[stage]]\nname = \"summary\"\nargs = [\"summary\", \"{{out}}/missing.jsonl\"]\nminutes = {{ demo = 0.1, cpu = 0.1, paper = 0.1 }}\n"
    );
    std::fs::write(&file, failing).unwrap();
    let failed = run().output().unwrap();
    assert_eq!(failed.status.code(), Some(1), "{}", stderr(&failed));
    let text = stderr(&failed);
    let last = text.lines().rfind(|l| l.starts_with("error:")).unwrap();
    assert!(
        last.contains("stage \"summary\"") && last.contains("small.toml"),
        "{text}"
    );
}
