//! Append-only JSONL results: one line per finished episode, keyed by
//! (condition, task, episode). A rerun skips keys already present, so an
//! interrupted run resumes with nothing lost or duplicated; `--shard i/n`
//! splits a run deterministically and [`merge`] puts the shards together.

use plannable_core::lock::OutputLock;
use plannable_core::protocol::ACTION_DIM;
use plannable_core::Classify;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// What went wrong with a results file.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// The file could not be read or written.
    #[error("cannot {action} {path}")]
    Io {
        /// What was attempted.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A line is not a result record.
    #[error(
        "{path} line {line} is not a plannable result record ({reason}); remove or fix that line"
    )]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parse error.
        reason: String,
    },
    /// The file holds results of another condition.
    #[error("{path} holds results of condition {found}, not of this run's condition {expected}; write to another file (or run `plannable merge` only on shards of one condition)")]
    OtherCondition {
        /// The file.
        path: PathBuf,
        /// The condition found in the file.
        found: String,
        /// The condition of this run.
        expected: String,
    },
    /// A file holds the same episode twice (two runs wrote to it).
    #[error("{path} holds {task} episode {episode} twice (lines {first_line} and {line}): two runs wrote to this file; keep one of the two lines")]
    Duplicate {
        /// The file.
        path: PathBuf,
        /// The task.
        task: String,
        /// The episode.
        episode: u64,
        /// The line of its first record (1-based).
        first_line: usize,
        /// The line of the second.
        line: usize,
    },
    /// Two files to merge hold the same episode.
    #[error("{task} episode {episode} is in both {} line {first_line} and {} line {line}: the files overlap; merge the shards of one run (--shard i/n, i = 0..n-1) once each", first.display(), path.display())]
    Overlap {
        /// The file that held it first.
        first: PathBuf,
        /// Its line there.
        first_line: usize,
        /// The later file.
        path: PathBuf,
        /// Its line there.
        line: usize,
        /// The task.
        task: String,
        /// The episode.
        episode: u64,
    },
    /// Another process is appending to the same file.
    #[error(transparent)]
    Lock(#[from] plannable_core::lock::LockError),
    /// A `--shard` value that is not `i/n` with `0 <= i < n`.
    #[error("the shard `{0}` is not of the form i/n with 0 <= i < n (e.g. 0/4 ... 3/4)")]
    BadShard(String),
    /// Nothing to work on.
    #[error("{0}")]
    Empty(String),
}

impl Classify for ResultsError {
    fn is_input_error(&self) -> bool {
        match self {
            ResultsError::Io { .. } => false,
            ResultsError::Lock(e) => e.is_input_error(),
            _ => true,
        }
    }
}

type Result<T> = std::result::Result<T, ResultsError>;

/// A condition: the full settings of a run, and their stable hash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    /// 12 hex digits of the SHA-256 of the settings' canonical JSON.
    pub hash: String,
    /// The settings, as recorded.
    pub settings: serde_json::Value,
}

impl Condition {
    /// The condition of `settings` (any serialisable settings struct).
    pub fn of(settings: &impl Serialize) -> Condition {
        let settings = canonical(serde_json::to_value(settings).expect("settings serialise"));
        let digest = Sha256::digest(settings.to_string().as_bytes());
        let hash = digest[..6].iter().map(|b| format!("{b:02x}")).collect();
        Condition { hash, settings }
    }
}

/// Objects with sorted keys, so the hash does not depend on field order.
fn canonical(v: serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(map) => {
            let sorted: BTreeMap<String, serde_json::Value> =
                map.into_iter().map(|(k, v)| (k, canonical(v))).collect();
            serde_json::Value::Object(sorted.into_iter().collect())
        }
        serde_json::Value::Array(a) => {
            serde_json::Value::Array(a.into_iter().map(canonical).collect())
        }
        other => other,
    }
}

/// What one closed-loop episode did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    /// Why the episode was omitted from every condition (its expert failed), if it was.
    pub omitted: Option<String>,
    /// Whether the task was solved.
    pub success: bool,
    /// Env actions executed (up to and including the successful one).
    pub steps: usize,
    /// Planning decisions made.
    pub decisions: usize,
    /// Env steps the expert demonstration took.
    pub expert_steps: usize,
    /// Wall time of the whole episode, seconds.
    pub wall_s: f64,
    /// Mean planning time per decision, seconds.
    pub plan_s_per_decision: f64,
    /// Time by part, seconds: the controller's (e.g. `simulate`, `ipc`,
    /// `encode`, `predict`, `cem`), then the loop's `reset` and `execute`
    /// (the executed env steps with their frames: simulator and IPC).
    pub timing: Vec<(String, f64)>,
    /// The executed env actions.
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// What each control step saw and chose, one entry per decision (empty
    /// in files written before traces were recorded).
    #[serde(default)]
    pub trace: Vec<StepTrace>,
    /// Euclidean distance of the final 7-d state to the goal state (`None`
    /// for an omitted episode, and in files written before traces).
    #[serde(default)]
    pub final_distance_to_goal: Option<f64>,
}

/// One control step of a closed-loop episode: how far the state was from
/// the goal and from the current target, where the target was, and what the
/// chosen plan was expected to score. Distances are Euclidean in the 7-d
/// state (hand position, gripper opening, object position); the goal state is
/// the final state of the episode's own expert demonstration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepTrace {
    /// Distance of the state at this decision to the goal state.
    pub distance_to_goal: f64,
    /// Distance of the state to the 7-d state of the targeted point.
    pub distance_to_target: f64,
    /// The demonstration point the state was localised at (subgoals; `None`
    /// for goals).
    pub localised: Option<usize>,
    /// The targeted demonstration point.
    pub target: usize,
    /// The chosen plan's predicted score `J`: the lowest score of the last
    /// CEM iteration, in the critic's own units.
    pub score: f64,
    /// With selection among a policy's proposals, the chosen one's index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proposal: Option<usize>,
}

impl EpisodeOutcome {
    /// The closest the episode came to the goal state: the least distance
    /// over its decisions and its final state (`None` without a trace).
    pub fn closest_approach(&self) -> Option<f64> {
        self.trace
            .iter()
            .map(|t| t.distance_to_goal)
            .chain(self.final_distance_to_goal)
            .reduce(f64::min)
    }
}

impl EpisodeOutcome {
    /// An episode whose expert demonstration took `expert_steps` env steps,
    /// with nothing done yet.
    pub fn not_started(expert_steps: usize) -> EpisodeOutcome {
        EpisodeOutcome {
            omitted: None,
            success: false,
            steps: 0,
            decisions: 0,
            expert_steps,
            wall_s: 0.0,
            plan_s_per_decision: 0.0,
            timing: Vec::new(),
            actions: Vec::new(),
            trace: Vec::new(),
            final_distance_to_goal: None,
        }
    }

    /// The outcome of an episode whose expert failed: omitted from every
    /// condition alike, for `reason`.
    pub fn omitted(reason: String, expert_steps: usize) -> EpisodeOutcome {
        EpisodeOutcome {
            omitted: Some(reason),
            ..EpisodeOutcome::not_started(expert_steps)
        }
    }
}

/// One line of a results file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The condition's hash.
    pub condition: String,
    /// The condition's full settings.
    pub settings: serde_json::Value,
    /// The task.
    pub task: String,
    /// Episode number `e`.
    pub episode: u64,
    /// Its reset seed.
    pub seed: u64,
    /// What happened.
    #[serde(flatten)]
    pub outcome: EpisodeOutcome,
}

impl EpisodeRecord {
    /// The (task, episode) key that pairs episodes across conditions.
    pub fn key(&self) -> (String, u64) {
        (self.task.clone(), self.episode)
    }
}

/// Reads every record of a results file, checking each line; a file that
/// holds an episode twice is refused ([`ResultsError::Duplicate`]), so
/// nothing downstream counts it twice.
pub fn read_records(path: &Path) -> Result<Vec<EpisodeRecord>> {
    Ok(read_numbered_records(path)?
        .into_iter()
        .map(|(_, r)| r)
        .collect())
}

/// [`read_records`] with each record's 1-based line number.
fn read_numbered_records(path: &Path) -> Result<Vec<(usize, EpisodeRecord)>> {
    let file = File::open(path).map_err(|source| ResultsError::Io {
        action: "read",
        path: path.to_path_buf(),
        source,
    })?;
    let mut records = Vec::new();
    let mut first_lines: HashMap<(String, String, u64), usize> = HashMap::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| ResultsError::Io {
            action: "read",
            path: path.to_path_buf(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let record: EpisodeRecord =
            serde_json::from_str(&line).map_err(|e| ResultsError::Malformed {
                path: path.to_path_buf(),
                line: i + 1,
                reason: e.to_string(),
            })?;
        let key = (
            record.condition.clone(),
            record.task.clone(),
            record.episode,
        );
        if let Some(&first_line) = first_lines.get(&key) {
            return Err(ResultsError::Duplicate {
                path: path.to_path_buf(),
                task: record.task,
                episode: record.episode,
                first_line,
                line: i + 1,
            });
        }
        first_lines.insert(key, i + 1);
        records.push((i + 1, record));
    }
    Ok(records)
}

/// An open, append-only results file of one condition.
pub struct ResultsFile {
    path: PathBuf,
    file: File,
    _writer: OutputLock,
    condition: Condition,
    done: HashSet<(String, u64)>,
}

impl ResultsFile {
    /// Opens (or creates) `path` for `condition`. A final line without its
    /// newline is the torn write of a killed run: it is cut off (the episode
    /// reruns). Any other unreadable line, or a record of another condition,
    /// is an error and the file is left as it is. The file is locked for
    /// this writer first ([`OutputLock`]): a second writer is refused.
    pub fn open(path: &Path, condition: Condition) -> Result<ResultsFile> {
        let io = |action, source| ResultsError::Io {
            action,
            path: path.to_path_buf(),
            source,
        };
        let writer = OutputLock::acquire(path)?;
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(path)
            .map_err(|e| io("open", e))?;
        cut_torn_line(&mut file).map_err(|e| io("repair", e))?;
        let mut done = HashSet::new();
        for r in read_records(path)? {
            if r.condition != condition.hash {
                return Err(ResultsError::OtherCondition {
                    path: path.to_path_buf(),
                    found: r.condition,
                    expected: condition.hash,
                });
            }
            done.insert(r.key());
        }
        Ok(ResultsFile {
            path: path.to_path_buf(),
            file,
            _writer: writer,
            condition,
            done,
        })
    }

    /// Whether the file already holds this episode.
    pub fn contains(&self, task: &str, episode: u64) -> bool {
        self.done.contains(&(task.to_string(), episode))
    }

    /// The number of episodes held.
    pub fn len(&self) -> usize {
        self.done.len()
    }

    /// Whether no episode is held yet.
    pub fn is_empty(&self) -> bool {
        self.done.is_empty()
    }

    /// The condition of the file.
    pub fn condition(&self) -> &Condition {
        &self.condition
    }

    /// Appends one finished episode durably (one line, flushed and synced).
    pub fn append(
        &mut self,
        task: &str,
        episode: u64,
        seed: u64,
        outcome: EpisodeOutcome,
    ) -> Result<()> {
        let record = EpisodeRecord {
            condition: self.condition.hash.clone(),
            settings: self.condition.settings.clone(),
            task: task.to_string(),
            episode,
            seed,
            outcome,
        };
        let mut line = serde_json::to_string(&record).expect("records serialise");
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.sync_data())
            .map_err(|source| ResultsError::Io {
                action: "append to",
                path: self.path.clone(),
                source,
            })?;
        self.done.insert(record.key());
        Ok(())
    }
}

/// Truncates a final line that lacks its newline.
fn cut_torn_line(file: &mut File) -> std::io::Result<()> {
    let len = file.seek(SeekFrom::End(0))?;
    if len == 0 {
        return Ok(());
    }
    let mut content = Vec::new();
    file.seek(SeekFrom::Start(0))?;
    std::io::Read::read_to_end(file, &mut content)?;
    if content.last() == Some(&b'\n') {
        return Ok(());
    }
    let keep = content
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    tracing::warn!("cutting an unfinished last line (an interrupted write) off the results file");
    file.set_len(keep as u64)?;
    Ok(())
}

/// A deterministic slice of a run: item `k` belongs to shard `k mod count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole run.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `i/n`.
    pub fn parse(spec: &str) -> Result<Shard> {
        let bad = || ResultsError::BadShard(spec.to_string());
        let (i, n) = spec.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The items of this shard, in order.
    pub fn select<T>(&self, items: Vec<T>) -> Vec<T> {
        items
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % self.count == self.index)
            .map(|(_, t)| t)
            .collect()
    }
}

/// Combines results files of one condition (e.g. shards) into `out`, ordered
/// by task then episode; refuses mixed conditions and files that share an
/// episode (overlapping shards, or one file given twice). Returns the number
/// of records written.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<usize> {
    let mut condition: Option<String> = None;
    let mut merged: BTreeMap<(String, u64), (&Path, usize, EpisodeRecord)> = BTreeMap::new();
    for path in inputs {
        for (line, r) in read_numbered_records(path)? {
            match &condition {
                None => condition = Some(r.condition.clone()),
                Some(c) if *c != r.condition => {
                    return Err(ResultsError::OtherCondition {
                        path: path.clone(),
                        found: r.condition,
                        expected: c.clone(),
                    })
                }
                Some(_) => {}
            }
            if let Some((first, first_line, _)) = merged.get(&r.key()) {
                return Err(ResultsError::Overlap {
                    first: first.to_path_buf(),
                    first_line: *first_line,
                    path: path.clone(),
                    line,
                    task: r.task,
                    episode: r.episode,
                });
            }
            merged.insert(r.key(), (path, line, r));
        }
    }
    if merged.is_empty() {
        return Err(ResultsError::Empty(
            "the files to merge hold no results".into(),
        ));
    }
    let mut text = String::new();
    for (_, _, r) in merged.values() {
        text.push_str(&serde_json::to_string(r).expect("records serialise"));
        text.push('\n');
    }
    plannable_core::fsutil::write_atomic(out, text.as_bytes()).map_err(|source| {
        ResultsError::Io {
            action: "write",
            path: out.to_path_buf(),
            source,
        }
    })?;
    Ok(merged.len())
}

/// Two records of one episode agree on everything but timing.
pub fn same_outcome(a: &EpisodeRecord, b: &EpisodeRecord) -> bool {
    let (x, y) = (&a.outcome, &b.outcome);
    a.seed == b.seed
        && x.omitted == y.omitted
        && x.success == y.success
        && x.steps == y.steps
        && x.actions == y.actions
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(success: bool) -> EpisodeOutcome {
        EpisodeOutcome {
            omitted: None,
            success,
            steps: 10,
            decisions: 5,
            expert_steps: 40,
            wall_s: 1.0,
            plan_s_per_decision: 0.1,
            timing: vec![("simulate".into(), 0.5)],
            actions: vec![[0.5, -0.5, 0.0, 1.0]],
            ..EpisodeOutcome::not_started(40)
        }
    }

    #[test]
    fn the_condition_hash_is_stable_and_sensitive() {
        let a = Condition::of(&serde_json::json!({"b": 1, "a": {"y": 2, "x": 3}}));
        let b = Condition::of(&serde_json::json!({"a": {"x": 3, "y": 2}, "b": 1}));
        let c = Condition::of(&serde_json::json!({"a": {"x": 3, "y": 2}, "b": 2}));
        assert_eq!(a.hash, b.hash, "key order does not matter");
        assert_ne!(a.hash, c.hash);
        assert_eq!(a.hash.len(), 12);
    }

    #[test]
    fn reopening_skips_done_episodes_and_cuts_a_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let cond = Condition::of(&serde_json::json!({"critic": "sim"}));
        let mut f = ResultsFile::open(&path, cond.clone()).unwrap();
        f.append("reach", 0, 10_000, outcome(true)).unwrap();
        drop(f);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"condition\": \"abc\", \"tas");
        std::fs::write(&path, &text).unwrap();
        let f = ResultsFile::open(&path, cond).unwrap();
        assert!(f.contains("reach", 0) && !f.contains("reach", 1));
        assert_eq!(read_records(&path).unwrap().len(), 1);
    }

    #[test]
    fn another_condition_and_malformed_lines_are_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let a = Condition::of(&serde_json::json!({"lookahead": 5}));
        let b = Condition::of(&serde_json::json!({"lookahead": 20}));
        ResultsFile::open(&path, a.clone())
            .unwrap()
            .append("reach", 0, 1, outcome(true))
            .unwrap();
        let before = std::fs::read(&path).unwrap();
        let err = ResultsFile::open(&path, b).err().unwrap();
        assert!(matches!(err, ResultsError::OtherCondition { .. }), "{err}");
        assert!(err.to_string().contains(&path.display().to_string()));
        assert_eq!(std::fs::read(&path).unwrap(), before);

        std::fs::write(&path, [before.clone(), b"not json\n".to_vec()].concat()).unwrap();
        let err = ResultsFile::open(&path, a).err().unwrap();
        assert!(err.to_string().contains("line 2"), "{err}");
    }

    #[test]
    fn shards_partition_the_items() {
        let items: Vec<usize> = (0..10).collect();
        let s0 = Shard::parse("0/3").unwrap().select(items.clone());
        let s1 = Shard::parse("1/3").unwrap().select(items.clone());
        let s2 = Shard::parse("2/3").unwrap().select(items.clone());
        assert_eq!(s0, vec![0, 3, 6, 9]);
        let mut all = [s0, s1, s2].concat();
        all.sort();
        assert_eq!(all, items);
        for bad in ["3/2", "2/2", "1", "a/b", "0/0"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_file_holding_an_episode_twice_is_refused_naming_both_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let cond = Condition::of(&serde_json::json!({"critic": "sim"}));
        let mut f = ResultsFile::open(&path, cond.clone()).unwrap();
        f.append("reach", 0, 10_000, outcome(true)).unwrap();
        f.append("reach", 1, 10_001, outcome(true)).unwrap();
        drop(f);
        let text = std::fs::read_to_string(&path).unwrap();
        let first = text.lines().next().unwrap();
        std::fs::write(&path, format!("{text}{first}\n")).unwrap();
        let err = read_records(&path).unwrap_err();
        assert!(err.is_input_error());
        assert_eq!(
            err.to_string(),
            format!("{} holds reach episode 0 twice (lines 1 and 3): two runs wrote to this file; keep one of the two lines", path.display())
        );
        assert!(matches!(
            ResultsFile::open(&path, cond).err().unwrap(),
            ResultsError::Duplicate {
                first_line: 1,
                line: 3,
                ..
            }
        ));
    }

    #[test]
    fn merge_refuses_mixed_conditions_and_overlaps() {
        let dir = tempfile::tempdir().unwrap();
        let a = Condition::of(&serde_json::json!({"k": 1}));
        let b = Condition::of(&serde_json::json!({"k": 2}));
        let p = |n: &str| dir.path().join(n);
        ResultsFile::open(&p("a0"), a.clone())
            .unwrap()
            .append("reach", 0, 1, outcome(true))
            .unwrap();
        ResultsFile::open(&p("a1"), a.clone())
            .unwrap()
            .append("reach", 1, 2, outcome(false))
            .unwrap();
        ResultsFile::open(&p("b"), b)
            .unwrap()
            .append("reach", 2, 3, outcome(true))
            .unwrap();
        ResultsFile::open(&p("a_conflict"), a)
            .unwrap()
            .append("reach", 0, 1, outcome(false))
            .unwrap();
        assert_eq!(merge(&[p("a1"), p("a0")], &p("m")).unwrap(), 2);
        let merged = read_records(&p("m")).unwrap();
        assert_eq!(
            merged.iter().map(|r| r.episode).collect::<Vec<_>>(),
            vec![0, 1]
        );
        assert!(matches!(
            merge(&[p("a0"), p("b")], &p("x")),
            Err(ResultsError::OtherCondition { .. })
        ));
        assert!(matches!(
            merge(&[p("a0"), p("a_conflict")], &p("x")),
            Err(ResultsError::Overlap { .. })
        ));
        // The same episode with the same outcome is an overlap too: the
        // merged file would count it twice otherwise.
        let err = merge(&[p("a0"), p("a1"), p("a0")], &p("x")).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("reach episode 0 is in both {} line 1 and {} line 1: the files overlap; merge the shards of one run (--shard i/n, i = 0..n-1) once each", p("a0").display(), p("a0").display())
        );
        assert!(!p("x").exists(), "a refused merge writes nothing");
    }
}
