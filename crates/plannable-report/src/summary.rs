//! `plannable summary`: per-task and pooled success with Wilson 95%
//! intervals, split by task group, for every condition in the given results,
//! with how close the failed episodes came to the goal (the median closest
//! approach and final 7-d distance, from the episodes' traces), written as
//! `PREFIX.md`, `PREFIX.csv`, `PREFIX.json` and, on request, the success
//! chart and the distance-to-goal curves ([`write_summary`]).

use std::path::{Path, PathBuf};

use crate::chart::success_chart;
use crate::line_chart::{LineChart, Series};
use crate::result_folder::ResultFiles;
use crate::table::{pct, Table};
use plannable_results::stats::{quantile_linear, SuccessRate};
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
    /// Median over the failed episodes of their closest approach to the goal
    /// state (7-d distance, metres; `None` without failures or traces).
    pub failed_closest: Option<f64>,
    /// Median over the failed episodes of their final distance to the goal.
    pub failed_final: Option<f64>,
}

/// Every row of a summary, per condition in order of first appearance.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The settings of each condition, by hash.
    pub conditions: BTreeMap<String, serde_json::Value>,
    /// A short readable name of each condition, by hash (critic, encoder,
    /// target, lookahead `L`, rollout horizon `K`).
    pub names: BTreeMap<String, String>,
    /// Per-task rows, then per-group rows, then the pooled row, per condition.
    pub rows: Vec<SuccessRow>,
    /// Per condition, the median 7-d distance to the goal by control step
    /// over its evaluated episodes with traces (an episode that has ended
    /// holds its final distance).
    pub distance_by_step: BTreeMap<String, Vec<f64>>,
}

#[derive(Default, Clone)]
struct Counts {
    successes: u64,
    episodes: u64,
    omitted: u64,
    /// Closest approach and final distance of each failed episode with a trace.
    failed: Vec<(f64, f64)>,
}

impl Counts {
    fn add(&mut self, r: &EpisodeRecord) {
        let o = &r.outcome;
        if o.omitted.is_some() {
            self.omitted += 1;
            return;
        }
        self.episodes += 1;
        self.successes += u64::from(o.success);
        if let (false, Some(closest), Some(last)) =
            (o.success, o.closest_approach(), o.final_distance_to_goal)
        {
            self.failed.push((closest, last));
        }
    }

    fn merge(&mut self, o: &Counts) {
        self.successes += o.successes;
        self.episodes += o.episodes;
        self.omitted += o.omitted;
        self.failed.extend_from_slice(&o.failed);
    }
}

/// The median of `values` (numpy's, the mean of the middle two for an
/// even count); `None` when there are none.
fn median(values: Vec<f64>) -> Option<f64> {
    quantile_linear(&values, 0.5).ok()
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
            groups.entry(group_of(&task)).or_default().merge(&c);
            all.merge(&c);
            push_row(&mut rows, cond, task, c);
        }
        for (g, c) in groups {
            push_row(&mut rows, cond, format!("group:{}", g.name()), c);
        }
        push_row(&mut rows, cond, "all".into(), all);
    }
    let names = conditions
        .iter()
        .map(|(hash, settings)| (hash.clone(), short_name(settings)))
        .collect();
    let distance_by_step = order
        .iter()
        .map(|cond| {
            let curves: Vec<Vec<f64>> = records
                .iter()
                .filter(|r| &r.condition == cond && r.outcome.omitted.is_none())
                .filter_map(|r| distances(&r.outcome))
                .collect();
            (cond.clone(), median_by_step(&curves))
        })
        .collect();
    Summary {
        conditions,
        names,
        rows,
        distance_by_step,
    }
}

/// An episode's distance to the goal at each decision and at its end (none
/// without a trace).
fn distances(o: &plannable_results::EpisodeOutcome) -> Option<Vec<f64>> {
    let last = o.final_distance_to_goal?;
    Some(
        o.trace
            .iter()
            .map(|t| t.distance_to_goal)
            .chain([last])
            .collect(),
    )
}

/// The median over `curves` at each step, a curve that has ended holding
/// its last value.
fn median_by_step(curves: &[Vec<f64>]) -> Vec<f64> {
    let steps = curves.iter().map(Vec::len).max().unwrap_or(0);
    (0..steps)
        .filter_map(|t| {
            median(
                curves
                    .iter()
                    .filter_map(|c| c.get(t).or(c.last()).copied())
                    .collect(),
            )
        })
        .collect()
}

fn push_row(rows: &mut Vec<SuccessRow>, cond: &str, scope: String, c: Counts) {
    if let Ok(success) = SuccessRate::from_counts(c.successes, c.episodes) {
        rows.push(SuccessRow {
            condition: cond.to_string(),
            scope,
            success,
            omitted: c.omitted,
            failed_closest: median(c.failed.iter().map(|f| f.0).collect()),
            failed_final: median(c.failed.iter().map(|f| f.1).collect()),
        });
    }
}

/// A setting's value as text, `?` where it is absent.
fn shown(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "?".into(),
        v => v.to_string(),
    }
}

/// A condition's short readable name: the critic (with the encoder and an
/// untrained predictor for a learned one), the target with its lookahead `L`,
/// the rollout horizon `K`, and the feedback when it is not MPC every step;
/// e.g. `sim subgoal L=5 K=5`, `model pixels subgoal L=20 K=5`, `model state
/// goal K=5 random-init none`.
pub fn short_name(settings: &serde_json::Value) -> String {
    let controller = &settings["controller"];
    let mut parts: Vec<String> = match settings["critic"].as_str() {
        // The policy alone: no critic chooses.
        Some("none") => vec![],
        critic => vec![critic.unwrap_or("?").to_string()],
    };
    let (wm, lp) = (&settings["world_model"], &settings["model_loop"]);
    if let Some(encoder) = wm["encoder"].as_str() {
        parts.push(encoder.to_string());
        if wm["tokens"].as_str().is_some_and(|t| t != "pooled") {
            parts.push(wm["tokens"].as_str().unwrap_or_default().to_string());
        }
    }
    parts.push(match settings["target"]["kind"].as_str() {
        Some("subgoal") => format!("subgoal L={}", shown(&settings["target"]["lookahead"])),
        Some("goal") if settings["target"]["reset"] == "other" => "goal (other reset)".into(),
        Some("goal") => "goal".into(),
        _ => "?".into(),
    });
    match controller["kind"].as_str() {
        Some("select") => parts.push(format!("select N={}", shown(&controller["num_proposals"]))),
        Some("policy") => parts.insert(
            0,
            format!(
                "policy alone ({})",
                shown(&controller["baseline"]).trim_matches('"')
            ),
        ),
        _ => parts.push(format!("K={}", shown(&settings["cem"]["horizon"]))),
    }
    if controller["temperature"].as_f64().is_some_and(|t| t != 1.0) {
        parts.push(format!("T={}", controller["temperature"]));
    }
    if let Some(n) = controller["observe_every"].as_u64() {
        if settings["critic"] != "model" {
            parts.push(format!("observe every {n}"));
        }
    }
    if wm["predictor"]["kind"] == "random-init" {
        parts.push("random-init".into());
    }
    match (lp["feedback"].as_str(), lp["observe_every"].as_u64()) {
        (Some("mpc"), Some(n)) if n > 1 => parts.push(format!("observe every {n}")),
        (Some("none"), _) => parts.push("imagination".into()),
        _ => {}
    }
    parts.join(" ")
}

impl Summary {
    /// The rows as a table: condition, scope, successes/episodes, rate and
    /// Wilson interval in percent, omitted.
    pub fn table(&self) -> Table {
        let mut t = Table::new(&[
            "condition",
            "name",
            "scope",
            "solved",
            "success %",
            "wilson 95% low",
            "wilson 95% high",
            "omitted",
            "failed: median closest to goal (m)",
            "failed: median final to goal (m)",
        ]);
        let metres = |d: Option<f64>| d.map_or_else(|| "-".to_string(), |d| format!("{d:.3}"));
        for r in &self.rows {
            let s = &r.success;
            t.push(vec![
                r.condition.clone(),
                self.names.get(&r.condition).cloned().unwrap_or_default(),
                r.scope.clone(),
                format!("{}/{}", s.successes, s.episodes),
                pct(s.rate),
                pct(s.lower),
                pct(s.upper),
                r.omitted.to_string(),
                metres(r.failed_closest),
                metres(r.failed_final),
            ]);
        }
        t
    }

    /// One line per condition: its hash and a short description of its settings.
    pub fn legend(&self) -> String {
        self.conditions
            .iter()
            .map(|(hash, settings)| {
                format!(
                    "- {hash} ({}): {}\n",
                    self.names.get(hash).map_or("", String::as_str),
                    crate::chart::describe_condition(settings)
                )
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

    /// The median distance to the goal by control step, one line per
    /// condition, labelled by its short name.
    pub fn distance_chart(&self) -> LineChart {
        LineChart {
            title: "Distance to the goal state (median over episodes)".into(),
            x_label: "control step".into(),
            y_label: "7-d distance to the goal (m)".into(),
            series: self
                .distance_by_step
                .iter()
                .map(|(cond, curve)| Series {
                    label: self
                        .names
                        .get(cond)
                        .cloned()
                        .unwrap_or_else(|| cond.clone()),
                    points: curve
                        .iter()
                        .enumerate()
                        .map(|(t, &d)| (t as f64, d))
                        .collect(),
                    dashed: false,
                })
                .collect(),
            log_y: false,
        }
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
    let distance_stem = format!("{name}-distance");
    ResultFiles {
        dir: prefix.parent().unwrap_or(Path::new("")),
        name: &name,
        manifest: None,
        markdown: summary.markdown(),
        long: summary.table(),
        json: serde_json::to_string_pretty(summary).expect("summaries serialise"),
        rows: None,
        figures: if plot && summary.distance_by_step.values().any(|c| !c.is_empty()) {
            vec![
                (&*name, chart()),
                (&distance_stem, summary.distance_chart().to_svg()),
            ]
        } else {
            plot.then(|| (&*name, chart())).into_iter().collect()
        },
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
        assert!(md.contains("| a | ? ? K=? | all | 3/4 | 75.0 |"), "{md}");
    }

    /// A record of `cond` whose trace approached the goal as `distances`
    /// (one per decision) and ended `last` away.
    fn traced(
        cond: &str,
        episode: u64,
        success: bool,
        distances: &[f64],
        last: f64,
    ) -> EpisodeRecord {
        let mut r = record(cond, "reach", episode, success, false);
        r.outcome.trace = distances
            .iter()
            .map(|&d| plannable_results::StepTrace {
                distance_to_goal: d,
                distance_to_target: d / 2.0,
                localised: Some(0),
                target: 5,
                score: 0.1,
                proposal: None,
            })
            .collect();
        r.outcome.final_distance_to_goal = Some(last);
        r
    }

    #[test]
    fn failed_episodes_report_their_median_closest_approach_and_final_distance() {
        let records = vec![
            traced("a", 0, false, &[0.5, 0.2, 0.3], 0.4),
            traced("a", 1, false, &[0.6, 0.1], 0.3),
            traced("a", 2, false, &[0.9, 0.8, 0.7, 0.6], 0.6),
            traced("a", 3, true, &[0.3], 0.01),
        ];
        let s = summarise(&records);
        let all = s.rows.iter().find(|r| r.scope == "all").unwrap();
        // Closest approaches 0.2, 0.1, 0.6; finals 0.4, 0.3, 0.6; the solved
        // episode does not count.
        assert_eq!(all.failed_closest, Some(0.2));
        assert_eq!(all.failed_final, Some(0.4));
        // By step, over all four: an ended episode holds its final distance.
        let curve = &s.distance_by_step["a"];
        assert_eq!(curve.len(), 5);
        assert_eq!(curve[0], (0.5 + 0.6) / 2.0);
        assert_eq!(curve[4], (0.4 + 0.3) / 2.0, "0.01 0.3 0.4 0.6 held");
        assert!(s.table().to_markdown().contains("| 0.200 | 0.400 |"));
        let untraced = summarise(&[record("b", "reach", 0, false, false)]);
        assert_eq!(untraced.rows[0].failed_closest, None);
        assert!(untraced.distance_by_step["b"].is_empty());
    }

    #[test]
    fn conditions_get_short_readable_names() {
        let sim = serde_json::json!({"critic": "sim", "target": {"kind": "subgoal", "lookahead": 5},
                                     "cem": {"horizon": 5}});
        assert_eq!(short_name(&sim), "sim subgoal L=5 K=5");
        let model = serde_json::json!({"critic": "model",
            "world_model": {"encoder": "pixels", "tokens": "2x4x4", "predictor": {"kind": "random-init", "seed": 0}},
            "model_loop": {"feedback": "none", "observe_every": 1},
            "target": {"kind": "goal", "reset": "other"}, "cem": {"horizon": 20}});
        assert_eq!(
            short_name(&model),
            "model pixels 2x4x4 goal (other reset) K=20 random-init imagination"
        );
        let select = serde_json::json!({"critic": "model",
            "world_model": {"encoder": "state", "tokens": "pooled", "predictor": {"kind": "trained"}},
            "model_loop": {"feedback": "mpc", "observe_every": 5},
            "controller": {"kind": "select", "num_proposals": 8, "temperature": 1.5, "observe_every": 5},
            "target": {"kind": "subgoal", "lookahead": 5}, "cem": {"horizon": 5}});
        assert_eq!(
            short_name(&select),
            "model state subgoal L=5 select N=8 T=1.5 observe every 5"
        );
        let alone = serde_json::json!({"critic": "none",
            "controller": {"kind": "policy", "baseline": "per-step", "temperature": 1.0},
            "target": {"kind": "subgoal", "lookahead": 5}, "cem": {"horizon": 5}});
        assert_eq!(short_name(&alone), "policy alone (per-step) subgoal L=5");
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
            read("md").contains("\nConditions:\n- a (? ? K=?): "),
            "{}",
            read("md")
        );
        assert_eq!(read("csv"), s.table().to_csv());
        assert_eq!(read("json"), serde_json::to_string_pretty(&s).unwrap());
    }
}
