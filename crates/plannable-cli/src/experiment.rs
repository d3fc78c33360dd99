//! Experiment files (`experiments/*.toml`): one experiment of PROTOCOL.md
//! as its stages (each a `plannable` command line) and its scale profiles
//! (`demo`: minutes on 2 cores; `cpu`: about an hour on 2 cores; `paper`:
//! the protocol's full counts). `plannable run` executes one; see
//! docs/experiments.md for the format.
//!
//! ```toml
//! name = "exact-lookahead"
//! title = "Exact dynamics: L = 5 against L = 20"
//! [scale.demo]
//! tasks = "reach"
//! episodes = "2"
//! [[stage]]
//! name = "L5"
//! args = ["plan", "sim", "--tasks", "{tasks}", "--episodes", "{episodes}", "--out", "{out}/L5.jsonl"]
//! minutes = { demo = 1, cpu = 20, paper = 600 }
//! ```
//!
//! `{NAME}` in a stage's arguments is the scale's value of `NAME`, `{out}`
//! the run's output folder, `{scale}` the scale's name. A stage with
//! `done_when = PATH` is skipped once PATH exists; the others rerun, and the
//! commands resume where they stopped. A stage whose command is `plan` runs
//! as shards of a Slurm array (`--shard i/n`, merged afterwards).

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The scales every experiment file defines.
pub const SCALES: [&str; 3] = ["demo", "cpu", "paper"];

/// One stage: a `plannable` command line.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// Its name, unique in the file.
    pub name: String,
    /// The command line after `plannable`, with `{NAME}` placeholders.
    pub args: Vec<String>,
    /// Skip the stage once this path exists.
    #[serde(default)]
    pub done_when: Option<String>,
    /// Estimated minutes at each scale (as measured or expected by the
    /// file's author; printed in the plan).
    #[serde(default)]
    pub minutes: BTreeMap<String, f64>,
}

/// An experiment file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Its short name (the default output folder is `out/NAME-SCALE`).
    pub name: String,
    /// What it measures, in a line.
    pub title: String,
    /// Where PROTOCOL.md specifies it.
    #[serde(default)]
    pub protocol: Option<String>,
    /// The values of each scale.
    pub scale: BTreeMap<String, BTreeMap<String, toml::Value>>,
    /// The stages, in order.
    pub stage: Vec<Stage>,
}

/// A stage ready to run at one scale.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedStage {
    /// Its name.
    pub name: String,
    /// The command line after `plannable`.
    pub args: Vec<String>,
    /// Skip it once this exists.
    pub done_when: Option<PathBuf>,
    /// Its estimated minutes at this scale.
    pub minutes: Option<f64>,
}

impl PlannedStage {
    /// Whether it runs as Slurm array shards (a closed-loop `plan`).
    pub fn shardable(&self) -> bool {
        self.args.first().is_some_and(|a| a == "plan")
    }

    /// The value of `--out` in its arguments.
    pub fn out(&self) -> Option<&str> {
        let at = self.args.iter().position(|a| a == "--out")?;
        self.args.get(at + 1).map(String::as_str)
    }
}

/// What is wrong with an experiment file, one sentence naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The file could not be read.
    #[error("cannot read the experiment file {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid experiment.
    #[error("{} is not an experiment file: {reason}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What was expected.
        reason: String,
    },
}

impl plannable_core::Classify for ExperimentError {
    fn is_input_error(&self) -> bool {
        true
    }
}

impl Experiment {
    /// Reads and checks `path` (every scale defined, stage names unique).
    pub fn read(path: &Path) -> Result<Experiment, ExperimentError> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |reason: String| ExperimentError::Invalid {
            path: path.to_path_buf(),
            reason,
        };
        let exp: Experiment = toml::from_str(&text)
            .map_err(|e| invalid(e.message().to_string() + &line_of(&text, e.span())))?;
        for scale in SCALES {
            if !exp.scale.contains_key(scale) {
                return Err(invalid(format!("it defines no [scale.{scale}]")));
            }
        }
        let mut names = std::collections::BTreeSet::new();
        for stage in &exp.stage {
            if !names.insert(&stage.name) {
                return Err(invalid(format!("two stages are named {:?}", stage.name)));
            }
            if stage.args.is_empty() {
                return Err(invalid(format!("stage {:?} has no args", stage.name)));
            }
        }
        if exp.stage.is_empty() {
            return Err(invalid("it has no [[stage]]".into()));
        }
        Ok(exp)
    }

    /// The stages at `scale` writing under `out`, every placeholder filled.
    pub fn plan(&self, scale: &str, out: &Path) -> Result<Vec<PlannedStage>, String> {
        let values = self.scale.get(scale).ok_or_else(|| {
            format!(
                "no scale {scale:?}: the file defines {}",
                self.scale.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })?;
        let mut vars: BTreeMap<String, String> = values
            .iter()
            .map(|(k, v)| {
                let text = match v {
                    toml::Value::String(s) => Ok(s.clone()),
                    toml::Value::Integer(i) => Ok(i.to_string()),
                    toml::Value::Float(f) => Ok(f.to_string()),
                    toml::Value::Boolean(b) => Ok(b.to_string()),
                    _ => Err(format!(
                        "[scale.{scale}] {k} is neither a string, a number nor a boolean"
                    )),
                };
                text.map(|t| (k.clone(), t))
            })
            .collect::<Result<_, _>>()?;
        vars.insert("out".into(), out.display().to_string());
        vars.insert("scale".into(), scale.to_string());
        self.stage
            .iter()
            .map(|stage| {
                let fill = |text: &str| {
                    fill(text, &vars).map_err(|name| {
                        format!(
                            "stage {:?} uses {{{name}}}, which [scale.{scale}] does not define",
                            stage.name
                        )
                    })
                };
                Ok(PlannedStage {
                    name: stage.name.clone(),
                    args: stage
                        .args
                        .iter()
                        .map(|a| fill(a))
                        .collect::<Result<_, _>>()?,
                    done_when: stage
                        .done_when
                        .as_deref()
                        .map(fill)
                        .transpose()?
                        .map(PathBuf::from),
                    minutes: stage.minutes.get(scale).copied(),
                })
            })
            .collect()
    }
}

/// ` (line N)` for a TOML error's span.
fn line_of(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    span.map_or_else(String::new, |s| {
        format!(
            " (line {})",
            text[..s.start.min(text.len())].lines().count().max(1)
        )
    })
}

/// `text` with every `{NAME}` replaced by `vars[NAME]`; the error is the
/// first undefined name.
fn fill(text: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        let Some(close) = after.find('}') else {
            out.push_str(&rest[open..]);
            return Ok(out);
        };
        let name = &after[..close];
        out.push_str(vars.get(name).ok_or_else(|| name.to_string())?);
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.toml");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    const FILE: &str = r#"
name = "x"
title = "t"
[scale.demo]
tasks = "reach"
episodes = 2
[scale.cpu]
tasks = "train13"
episodes = 5
[scale.paper]
tasks = "main16"
episodes = 20
[[stage]]
name = "a"
args = ["plan", "sim", "--tasks", "{tasks}", "--episodes", "{episodes}", "--out", "{out}/a.jsonl"]
done_when = "{out}/a.done"
minutes = { demo = 1.5 }
"#;

    #[test]
    fn placeholders_take_the_scales_values() {
        let (_d, path) = write(FILE);
        let exp = Experiment::read(&path).unwrap();
        let plan = exp.plan("cpu", Path::new("o")).unwrap();
        assert_eq!(
            plan[0].args,
            [
                "plan",
                "sim",
                "--tasks",
                "train13",
                "--episodes",
                "5",
                "--out",
                "o/a.jsonl"
            ]
        );
        assert_eq!(plan[0].done_when.as_deref(), Some(Path::new("o/a.done")));
        assert_eq!(plan[0].minutes, None);
        assert_eq!(
            exp.plan("demo", Path::new("o")).unwrap()[0].minutes,
            Some(1.5)
        );
        assert!(plan[0].shardable());
        assert_eq!(plan[0].out(), Some("o/a.jsonl"));
        let err = exp.plan("huge", Path::new("o")).unwrap_err();
        assert!(err.contains("cpu, demo, paper"), "{err}");
    }

    #[test]
    fn bad_files_are_refused_naming_the_file_and_the_problem() {
        let (_d, path) = write(&FILE.replace("[scale.cpu]", "[scale.laptop]"));
        let err = Experiment::read(&path).unwrap_err().to_string();
        assert!(
            err.contains("e.toml") && err.contains("[scale.cpu]"),
            "{err}"
        );
        let (_d, path) = write(&FILE.replace("done_when", "when_done"));
        let err = Experiment::read(&path).unwrap_err().to_string();
        assert!(err.contains("when_done") && err.contains("line"), "{err}");
        let (_d, path) = write(&FILE.replace("{episodes}", "{epsiodes}"));
        let exp = Experiment::read(&path).unwrap();
        let err = exp.plan("demo", Path::new("o")).unwrap_err();
        assert!(
            err.contains("{epsiodes}") && err.contains("[scale.demo]"),
            "{err}"
        );
        let err = Experiment::read(Path::new("/no/such.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/no/such.toml"), "{err}");
    }
}
