//! `plannable run FILE --slurm`: an experiment as a chain of Slurm jobs.
//! Each stage is one sbatch script; a closed-loop `plan` stage is a job
//! array whose task `i` runs `--shard i/n` into its own results file,
//! followed by a job merging the shards into the stage's results file.
//! `submit.sh` submits them in order, each depending on the one before
//! (`--dependency=afterok`), and prints the job ids.

use crate::experiment::PlannedStage;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The Slurm settings of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmSettings {
    /// `--partition`, if any.
    pub partition: Option<String>,
    /// `--gpus-per-task`, if any.
    pub gpus_per_task: Option<u32>,
    /// `--cpus-per-task`.
    pub cpus_per_task: u32,
    /// `--time` of every job.
    pub time: String,
    /// Array tasks of each `plan` stage.
    pub shards: usize,
    /// The `plannable` binary the jobs run.
    pub binary: PathBuf,
    /// The folder the jobs start in (the checkout).
    pub workdir: PathBuf,
}

/// `text` quoted for a POSIX shell.
pub fn shell_quote(text: &str) -> String {
    if !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

/// One job's script: the header, then `command` (already quoted).
fn job_script(s: &SlurmSettings, job: &str, logs: &Path, command: &str) -> String {
    let mut text = String::from("#!/usr/bin/env bash\n");
    let _ = writeln!(text, "#SBATCH --job-name={job}");
    let _ = writeln!(text, "#SBATCH --cpus-per-task={}", s.cpus_per_task);
    let _ = writeln!(text, "#SBATCH --time={}", s.time);
    if let Some(p) = &s.partition {
        let _ = writeln!(text, "#SBATCH --partition={p}");
    }
    if let Some(g) = s.gpus_per_task {
        let _ = writeln!(text, "#SBATCH --gpus-per-task={g}");
    }
    let _ = writeln!(text, "#SBATCH --output={}/%x-%A_%a.log", logs.display());
    text.push_str("set -euo pipefail\n");
    let _ = writeln!(text, "cd {}", shell_quote(&s.workdir.display().to_string()));
    text.push_str(command);
    text.push('\n');
    text
}

/// The shard results file of shard `i` of `out` (`X.jsonl` -> `X.shard-i.jsonl`).
fn shard_file(out: &str, i: &str) -> String {
    match out.strip_suffix(".jsonl") {
        Some(stem) => format!("{stem}.shard-{i}.jsonl"),
        None => format!("{out}.shard-{i}"),
    }
}

/// Writes one script per job and `submit.sh` into `dir`; returns the path
/// of `submit.sh`.
pub fn write_slurm(
    dir: &Path,
    experiment: &str,
    stages: &[PlannedStage],
    s: &SlurmSettings,
) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let binary = shell_quote(&s.binary.display().to_string());
    let quoted = |args: &[String]| {
        args.iter()
            .map(|a| shell_quote(a))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut submit = String::from(
        "#!/usr/bin/env bash\n# Submits the experiment's jobs in order, each after the one before succeeded.\nset -euo pipefail\ncd \"$(dirname \"$0\")\"\nprev=\"\"\nsubmit() {\n  local id\n  if [ -n \"$prev\" ]; then\n    id=$(sbatch --parsable --dependency=afterok:\"$prev\" \"$@\")\n  else\n    id=$(sbatch --parsable \"$@\")\n  fi\n  prev=${id%%;*}\n  echo \"submitted $prev: $*\"\n}\n",
    );
    for (n, stage) in stages.iter().enumerate() {
        let job = format!("plannable-{experiment}-{}", stage.name);
        let file = format!("{:02}-{}.sbatch", n + 1, stage.name);
        match stage.out().filter(|_| stage.shardable()) {
            Some(out) => {
                // Already shell words: the shard's results file and `i/n`
                // expand in the job, the rest is quoted.
                let mut words: Vec<String> = stage.args.iter().map(|a| shell_quote(a)).collect();
                let at = stage
                    .args
                    .iter()
                    .position(|a| a == "--out")
                    .expect("an --out")
                    + 1;
                words[at] = format!("\"{}\"", shard_file(out, "$i"));
                words.extend(["--shard".into(), "\"$i/$n\"".into()]);
                let command = format!(
                    "n={}\ni=${{SLURM_ARRAY_TASK_ID:-0}}\n{binary} {}",
                    s.shards,
                    words.join(" ")
                );
                std::fs::write(dir.join(&file), job_script(s, &job, &logs, &command))?;
                let _ = writeln!(submit, "submit --array=0-{} {file}", s.shards - 1);
                let shards: Vec<String> = (0..s.shards)
                    .map(|i| shard_file(out, &i.to_string()))
                    .collect();
                let merge = format!(
                    "{binary} merge {} --out {}",
                    quoted(&shards),
                    shell_quote(out)
                );
                let merge_file = format!("{:02}-{}-merge.sbatch", n + 1, stage.name);
                std::fs::write(
                    dir.join(&merge_file),
                    job_script(s, &format!("{job}-merge"), &logs, &merge),
                )?;
                let _ = writeln!(submit, "submit {merge_file}");
            }
            None => {
                let command = format!("{binary} {}", quoted(&stage.args));
                std::fs::write(dir.join(&file), job_script(s, &job, &logs, &command))?;
                let _ = writeln!(submit, "submit {file}");
            }
        }
    }
    let path = dir.join("submit.sh");
    std::fs::write(&path, submit)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))?;
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_are_quoted_only_when_the_shell_needs_it() {
        assert_eq!(shell_quote("out/a.jsonl"), "out/a.jsonl");
        assert_eq!(shell_quote("two words"), "'two words'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shard_file("r/L5.jsonl", "3"), "r/L5.shard-3.jsonl");
    }
}
