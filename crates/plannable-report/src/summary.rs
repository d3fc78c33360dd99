//! `plannable summary`: per-task and pooled success with Wilson 95%
//! intervals, split by task group, for every condition in the given results,
//! written as `PREFIX.md`, `PREFIX.csv`, `PREFIX.json` and, on request, the
//! success chart ([`write_summary`]).

use std::path::{Path, PathBuf};

use crate::chart::success_chart;
use crate::result_folder::ResultFiles;
use crate::table::{pct, Table};
use plannable_results::stats::SuccessRate;
use plannable_results::EpisodeRecord;
use plannable_sim::{Task, TaskGroup};
use serde::Serialize;
use std::collections::BTreeMap;

/// One row: a task, a group, or everything, under one condition.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SuccessRow {
    /// The condition's hash.
    pub condition: String,
    /// A task name, `group:NAME`, or `all`.
    pub scope: String,
    /// Success over the evaluated (not omitted) episodes.
    pub success: SuccessRate,
    /// Episodes omitted because their expert failed.
    pub omitted: u64,
}

/// Every row of a summary, per condition in order of first appearance.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The settings of each condition, by hash.
    pub conditions: BTreeMap<String, serde_json::Value>,
    /// Per-task rows, then per-group rows, then the pooled row, per condition.
    pub rows: Vec<SuccessRow>,
}

#[derive(Default, Clone, Copy)]
struct Counts {
    successes: u64,
    episodes: u64,
    omitted: u64,
}

impl Counts {
    fn add(&mut self, r: &EpisodeRecord) {
        if r.outcome.omitted.is_some() {
            self.omitted += 1;
        } else {
            self.episodes += 1;
            self.successes += u64::from(r.outcome.success);
        }
    }

    fn merge(&mut self, o: Counts) {
        self.successes += o.successes;
        self.episodes += o.episodes;
        self.omitted += o.omitted;
    }
}

fn group_of(task: &str) -> TaskGroup {
    Task::parse(task).map_or(TaskGroup::Other, Task::group)
}

/// Summarises `records` (of one or more conditions). Rows with no evaluated
/// episode are left out; every task's omitted count is still reported.
pub fn summarise(records: &[EpisodeRecord]) -> Summary {
    let mut order: Vec<String> = Vec::new();
    let mut conditions = BTreeMap::new();
    let mut per_task: BTreeMap<String, Vec<(String, Counts)>> = BTreeMap::new();
    for r in records {
        if !conditions.contains_key(&r.condition) {
            order.push(r.condition.clone());
            conditions.insert(r.condition.clone(), r.settings.clone());
        }
        let tasks = per_task.entry(r.condition.clone()).or_default();
        match tasks.iter_mut().find(|(t, _)| *t == r.task) {
            Some((_, c)) => c.add(r),
            None => {
                let mut c = Counts::default();
                c.add(r);
                tasks.push((r.task.clone(), c));
            }
        }
    }
    let mut rows = Vec::new();
    for cond in &order {
        let mut tasks = per_task[cond].clone();
        // Tasks by PROTOCOL.md group (train, held-out, near, new, other), then by name.
        tasks.sort_by(|a, b| (group_of(&a.0), &a.0).cmp(&(group_of(&b.0), &b.0)));
        let mut groups: BTreeMap<TaskGroup, Counts> = BTreeMap::new();
        let mut all = Counts::default();
        for (task, c) in tasks {
            groups.entry(group_of(&task)).or_default().merge(c);
            all.merge(c);
            push_row(&mut rows, cond, task, c);
        }
        for (g, c) in groups {
            push_row(&mut rows, cond, format!("group:{}", g.name()), c);
        }
        push_row(&mut rows, cond, "all".into(), all);
    }
    Summary { conditions, rows }
}

fn push_row(rows: &mut Vec<SuccessRow>, cond: &str, scope: String, c: Counts) {
    if let Ok(success) = SuccessRate::from_counts(c.successes, c.episodes) {
        rows.push(SuccessRow {
            condition: cond.to_string(),
            scope,
            success,
            omitted: c.omitted,
        });
    }
}

impl Summary {
    /// The rows as a table: condition, scope, successes/episodes, rate and
    /// Wilson interval in percent, omitted.
    pub fn table(&self) -> Table {
        let mut t = Table::new(&[
            "condition",
            "scope",
            "solved",
            "success %",
            "wilson 95% low",
            "wilson 95% high",
            "omitted",
        ]);
        for r in &self.rows {
            let s = &r.success;
            t.push(vec![
                r.condition.clone(),
                r.scope.clone(),
                format!("{}/{}", s.successes, s.episodes),
                pct(s.rate),
                pct(s.lower),
                pct(s.upper),
                r.omitted.to_string(),
            ]);
        }
        t
    }

    /// One line per condition: its hash and a short description of its settings.
    pub fn legend(&self) -> String {
        self.conditions
            .iter()
            .map(|(hash, settings)| {
                format!("- {hash}: {}\n", crate::chart::describe_condition(settings))
            })
            .collect()
    }

    /// The Markdown page: the table, then the legend of the conditions.
    pub fn markdown(&self) -> String {
        format!(
            "{}\nConditions:\n{}",
            self.table().to_markdown(),
            self.legend()
        )
    }

    /// The per-task rows of one condition (no groups, no pooled row).
    pub fn task_rows(&self, condition: &str) -> Vec<&SuccessRow> {
        self.rows
            .iter()
            .filter(|r| {
                r.condition == condition && !r.scope.starts_with("group:") && r.scope != "all"
            })
            .collect()
    }
}

/// Writes `summary` beside `prefix`: `PREFIX.md` (the Markdown page),
/// `PREFIX.csv` (the table), `PREFIX.json` (the rows and the conditions'
/// settings) and, with `plot`, the success chart as `PREFIX.svg` and `.png`;
/// returns the files written.
pub fn write_summary(
    summary: &Summary,
    prefix: &Path,
    plot: bool,
) -> std::io::Result<Vec<PathBuf>> {
    let name = prefix
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let chart = || success_chart(summary, "Success per task (Wilson 95% intervals)");
    ResultFiles {
        dir: prefix.parent().unwrap_or(Path::new("")),
        name: &name,
        manifest: None,
        markdown: summary.markdown(),
        long: summary.table(),
        json: serde_json::to_string_pretty(summary).expect("summaries serialise"),
        rows: None,
        figures: plot.then(|| (&*name, chart())).into_iter().collect(),
    }
    .write()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use plannable_results::EpisodeOutcome;

    pub(crate) fn record(
        cond: &str,
        task: &str,
        episode: u64,
        success: bool,
        omitted: bool,
    ) -> EpisodeRecord {
        EpisodeRecord {
            condition: cond.into(),
            settings: serde_json::json!({"c": cond}),
            task: task.into(),
            episode,
            seed: 10_000 + episode,
            outcome: EpisodeOutcome {
                omitted: omitted.then(|| "expert failed".to_string()),
                success,
                steps: 10,
                decisions: 5,
                expert_steps: 40,
                wall_s: 1.0,
                plan_s_per_decision: 0.1,
                ..EpisodeOutcome::not_started(40)
            },
        }
    }

    #[test]
    fn groups_pool_tasks_and_omitted_episodes_are_not_evaluated() {
        let records = vec![
            record("a", "reach", 0, true, false),
            record("a", "reach", 1, false, false),
            record("a", "push", 0, true, false),
            record("a", "push", 1, false, true),
            record("a", "sweep", 0, true, false),
        ];
        let s = summarise(&records);
        let scope = |name: &str| s.rows.iter().find(|r| r.scope == name).unwrap();
        assert_eq!(scope("reach").success.episodes, 2);
        assert_eq!(
            (scope("push").success.episodes, scope("push").omitted),
            (1, 1)
        );
        assert_eq!(scope("group:held-out").success.successes, 1);
        assert_eq!(scope("group:other").success.episodes, 1);
        let all = scope("all");
        assert_eq!(
            (all.success.successes, all.success.episodes, all.omitted),
            (3, 4, 1)
        );
        assert!(all.success.lower < 0.75 && all.success.upper > 0.75);
        let order: Vec<&str> = s.task_rows("a").iter().map(|r| r.scope.as_str()).collect();
        assert_eq!(
            order,
            ["reach", "push", "sweep"],
            "by protocol group, then name"
        );
        let md = s.table().to_markdown();
        assert!(md.contains("| a | all | 3/4 | 75.0 |"), "{md}");
    }

    #[test]
    fn the_summary_is_written_beside_its_prefix() {
        let dir = tempfile::tempdir().unwrap();
        let s = summarise(&[record("a", "reach", 0, true, false)]);
        let prefix = dir.path().join("run.summary");
        let written = write_summary(&s, &prefix, false).unwrap();
        let with = |ext: &str| dir.path().join(format!("run.summary.{ext}"));
        assert_eq!(written, [with("md"), with("csv"), with("json")]);
        let read = |ext: &str| std::fs::read_to_string(with(ext)).unwrap();
        assert_eq!(read("md"), s.markdown());
        assert!(
            read("md").contains("\nConditions:\n- a: "),
            "{}",
            read("md")
        );
        assert_eq!(read("csv"), s.table().to_csv());
        assert_eq!(read("json"), serde_json::to_string_pretty(&s).unwrap());
    }
}
