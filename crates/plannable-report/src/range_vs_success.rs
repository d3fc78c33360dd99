//! Closed-loop success grouped by the offline plannable range (PROTOCOL.md
//! sections 4 and 5 side by side): each point is one world model and task,
//! its per-task `P*` at threshold 10 from a `range` folder against the
//! success rate of a closed-loop run of the same trained checkpoint (matched
//! by the weights' SHA-256) on that task. `plannable report` writes it at
//! the top of a results folder when both kinds of result are there.

use crate::line_chart::{LineChart, Series};
use crate::table::{write_figure_and_table, Table};
use plannable_results::EpisodeRecord;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The file stem of the figure and its table.
pub const STEM: &str = "range_vs_closed_loop";
/// The range threshold of the per-task `P*`.
const THRESHOLD: f64 = 10.0;

/// One world model's per-task offline range.
#[derive(Clone, Debug, PartialEq)]
struct OfflineRange {
    /// `ENCODER LABEL` as the figure names it.
    name: String,
    /// `P*` at [`THRESHOLD`] by task.
    p_star: BTreeMap<String, f64>,
}

/// One point of the figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// The world model (`ENCODER LABEL`).
    pub model: String,
    /// The task.
    pub task: String,
    /// Its per-task `P*` at threshold 10.
    pub p_star: f64,
    /// Closed-loop successes and evaluated episodes.
    pub solved: (usize, usize),
    /// The results file.
    pub results: PathBuf,
}

/// The largest lookahead whose percentile is at most the threshold (0 if none).
fn p_star(curve: &[(f64, f64)]) -> f64 {
    curve
        .iter()
        .filter(|(_, q)| *q <= THRESHOLD)
        .map(|(l, _)| *l)
        .fold(0.0, f64::max)
}

/// The trained models of a range folder (`manifest.json` of command
/// `range`), by weights hash, with their per-task `P*` at the first
/// horizon of `range.csv`.
fn offline_ranges(folder: &Path) -> Option<BTreeMap<String, OfflineRange>> {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("manifest.json")).ok()?).ok()?;
    if manifest["command"] != "range" {
        return None;
    }
    let encoder = manifest["cache"]["manifest"]["encoder"]
        .as_str()
        .unwrap_or("?");
    let csv = std::fs::read_to_string(folder.join("range.csv")).ok()?;
    let mut curves: BTreeMap<(String, String), Vec<(f64, f64)>> = BTreeMap::new();
    let mut first_horizon = None;
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let [model, horizon, task, lookahead, percentile, ..] = cells[..] else {
            continue;
        };
        if task == "all" || *first_horizon.get_or_insert(horizon.to_string()) != horizon {
            continue;
        }
        if let (Ok(l), Ok(q)) = (lookahead.parse(), percentile.parse()) {
            curves
                .entry((model.to_string(), task.to_string()))
                .or_default()
                .push((l, q));
        }
    }
    let mut out = BTreeMap::new();
    for model in manifest["models"].as_array()? {
        let (Some(hash), Some(label)) = (model["weights_sha256"].as_str(), model["label"].as_str())
        else {
            continue;
        };
        let p_star = curves
            .iter()
            .filter(|((m, _), _)| m == label)
            .map(|((_, task), curve)| (task.clone(), p_star(curve)))
            .collect();
        out.insert(
            hash.to_string(),
            OfflineRange {
                name: format!("{encoder} {label}"),
                p_star,
            },
        );
    }
    Some(out)
}

/// Every point under `dir`: the range folders' trained models (found among
/// `files`) against the closed-loop `results` (CEM, trained predictor) of
/// the same weights.
pub fn points(
    dir: &Path,
    files: &[PathBuf],
    results: &[(PathBuf, Vec<EpisodeRecord>)],
) -> Vec<Point> {
    let mut ranges = BTreeMap::new();
    for rel in files.iter().filter(|f| f.ends_with("manifest.json")) {
        if let Some(found) = rel.parent().and_then(|f| offline_ranges(&dir.join(f))) {
            ranges.extend(found);
        }
    }
    let mut points = Vec::new();
    if ranges.is_empty() {
        return points;
    }
    for (rel, records) in results {
        let mut by_task: BTreeMap<(&str, &str), (usize, usize)> = BTreeMap::new();
        for r in records.iter().filter(|r| r.outcome.omitted.is_none()) {
            let wm = &r.settings["world_model"];
            let cem = r.settings.get("controller").is_none();
            if !cem || wm["predictor"]["kind"] != "trained" {
                continue;
            }
            let Some(hash) = wm["checkpoint_sha256"]
                .as_str()
                .filter(|h| ranges.contains_key(*h))
            else {
                continue;
            };
            let entry = by_task.entry((hash, r.task.as_str())).or_default();
            entry.0 += usize::from(r.outcome.success);
            entry.1 += 1;
        }
        for ((hash, task), solved) in by_task {
            let range = &ranges[hash];
            if let Some(&p_star) = range.p_star.get(task) {
                points.push(Point {
                    model: range.name.clone(),
                    task: task.to_string(),
                    p_star,
                    solved,
                    results: rel.clone(),
                });
            }
        }
    }
    points
}

/// Writes the figure (SVG, PNG), its table (Markdown, CSV) into `dir` when
/// there are points; returns whether it did.
pub fn write(
    dir: &Path,
    files: &[PathBuf],
    results: &[(PathBuf, Vec<EpisodeRecord>)],
) -> std::io::Result<bool> {
    let points = points(dir, files, results);
    if points.is_empty() {
        return Ok(false);
    }
    let mut table = Table::new(&[
        "world model",
        "task",
        "P*@10",
        "solved",
        "success %",
        "results",
    ]);
    let mut series: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for p in &points {
        let rate = 100.0 * p.solved.0 as f64 / p.solved.1.max(1) as f64;
        table.push(vec![
            p.model.clone(),
            p.task.clone(),
            format!("{}", p.p_star),
            format!("{}/{}", p.solved.0, p.solved.1),
            format!("{rate:.1}"),
            p.results.display().to_string(),
        ]);
        series
            .entry(format!("{} ({})", p.model, p.results.display()))
            .or_default()
            .push((p.p_star, rate));
    }
    let chart = LineChart {
        title: "Closed-loop success by offline range (per model and task)".into(),
        x_label: "per-task plannable range P* at threshold 10 (control steps)".into(),
        y_label: "closed-loop success %".into(),
        series: series
            .into_iter()
            .map(|(label, mut points)| {
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    label,
                    points,
                    dashed: false,
                }
            })
            .collect(),
        log_y: false,
    };
    write_figure_and_table(
        dir,
        STEM,
        &chart.to_scatter_svg_with_y(0.0, 100.0),
        "Closed-loop success by offline plannable range",
        "Each row pairs a trained world model's per-task P* (threshold 10, from its range folder) with the closed-loop success of the same weights on that task.",
        &table,
    )?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A range folder (two models, two tasks) and a closed-loop results
    /// file of the trained one and of its untrained control.
    fn folder() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let range = dir.path().join("range");
        std::fs::create_dir_all(&range).unwrap();
        let manifest = serde_json::json!({"command": "range",
            "cache": {"manifest": {"encoder": "thumbnail"}},
            "models": [{"label": "trained", "weights_sha256": "abc"},
                       {"label": "random-init", "weights_sha256": null}]});
        std::fs::write(range.join("manifest.json"), manifest.to_string()).unwrap();
        let csv = "model,horizon,task,lookahead,percentile,dispersion,contrast,windows,tasks\n\
                   trained,5,all,1,3,0,0,9,2\n\
                   trained,5,reach,1,3,0,0,9,1\ntrained,5,reach,5,8,0,0,9,1\ntrained,5,reach,10,30,0,0,9,1\n\
                   trained,5,push,1,20,0,0,9,1\ntrained,5,push,5,30,0,0,9,1\n\
                   trained,10,reach,1,0,0,0,9,1\ntrained,10,reach,20,0,0,0,9,1\n\
                   random-init,5,reach,1,50,0,0,9,1\n";
        std::fs::write(range.join("range.csv"), csv).unwrap();
        for (name, kind) in [("trained", "trained"), ("untrained", "random-init")] {
            let settings = serde_json::json!({"critic": "model",
                "world_model": {"checkpoint_sha256": "abc", "predictor": {"kind": kind}}});
            let path = dir.path().join(format!("plan/{name}.jsonl"));
            let episodes = [("reach", 0, true), ("reach", 1, false), ("push", 0, false)];
            crate::write_test_results(&path, &settings, &episodes);
        }
        dir
    }

    #[test]
    fn each_trained_model_and_task_pairs_its_range_with_its_success() {
        let dir = folder();
        let files = crate::html::files_under(dir.path()).unwrap();
        let results = crate::html::results_files(dir.path(), &files);
        let mut got: Vec<(String, f64, (usize, usize))> = points(dir.path(), &files, &results)
            .into_iter()
            .map(|p| (p.task, p.p_star, p.solved))
            .collect();
        got.sort_by(|a, b| a.0.cmp(&b.0));
        // reach: P* 5 at K = 5 (the first horizon; K = 10 is ignored), 1 of
        // 2 solved; push: P* 0; the untrained run matches no range model.
        assert_eq!(
            got,
            vec![("push".into(), 0.0, (0, 1)), ("reach".into(), 5.0, (1, 2))]
        );
        assert!(write(dir.path(), &files, &results).unwrap());
        let md = std::fs::read_to_string(dir.path().join(format!("{STEM}.md"))).unwrap();
        assert!(
            md.contains("| thumbnail trained | reach | 5 | 1/2 | 50.0 | plan/trained.jsonl |"),
            "{md}"
        );
        assert!(dir.path().join(format!("{STEM}.png")).is_file());
    }

    #[test]
    fn p_star_is_the_largest_lookahead_under_the_threshold() {
        assert_eq!(
            p_star(&[(1.0, 14.0), (2.0, 4.0), (5.0, 0.5), (10.0, 13.0)]),
            5.0
        );
        assert_eq!(p_star(&[(1.0, 30.0), (2.0, 40.0)]), 0.0);
        assert_eq!(p_star(&[(1.0, 3.0), (20.0, 9.9)]), 20.0);
    }
}
