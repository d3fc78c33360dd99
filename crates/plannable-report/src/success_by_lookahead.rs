//! Learned against exact success by target lookahead (PROTOCOL.md section
//! 5): every closed-loop results file under a folder, grouped by its
//! condition's short name without the lookahead, one line per group over
//! the subgoal lookaheads `L` it was run at. `plannable report` writes it at
//! the top of a results folder when some group has two lookaheads or more.

use crate::line_chart::{LineChart, Series};
use crate::summary::short_name;
use crate::table::{write_figure_and_table, Table};
use plannable_results::EpisodeRecord;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The file stem of the figure and its table.
pub const STEM: &str = "success_by_lookahead";

/// Successes and evaluated episodes by group and lookahead.
pub type Grouped = BTreeMap<String, BTreeMap<u64, (usize, usize)>>;

/// A condition's short name without its `L=N`, and its subgoal lookahead.
fn group_of(settings: &serde_json::Value) -> Option<(String, u64)> {
    let lookahead = settings["target"]["lookahead"].as_u64()?;
    let name = short_name(settings).replace(&format!(" L={lookahead}"), "");
    Some((name, lookahead))
}

/// The successes of every closed-loop run of `results`, grouped.
pub fn grouped(results: &[(PathBuf, Vec<EpisodeRecord>)]) -> Grouped {
    let mut out = Grouped::new();
    for (_, records) in results {
        for r in records.iter().filter(|r| r.outcome.omitted.is_none()) {
            if let Some((group, lookahead)) = group_of(&r.settings) {
                let cell = out.entry(group).or_default().entry(lookahead).or_default();
                cell.0 += usize::from(r.outcome.success);
                cell.1 += 1;
            }
        }
    }
    out
}

/// Writes the figure (SVG, PNG) and its table (Markdown, CSV) into `dir`
/// when some group was run at two lookaheads or more; returns whether it did.
pub fn write(dir: &Path, results: &[(PathBuf, Vec<EpisodeRecord>)]) -> std::io::Result<bool> {
    let groups = grouped(results);
    if groups.values().all(|by_l| by_l.len() < 2) {
        return Ok(false);
    }
    let mut table = Table::new(&["condition", "L", "solved", "success %"]);
    let mut series = Vec::new();
    for (group, by_l) in &groups {
        let mut points = Vec::new();
        for (l, (solved, n)) in by_l {
            let rate = 100.0 * *solved as f64 / (*n).max(1) as f64;
            table.push(vec![
                group.clone(),
                l.to_string(),
                format!("{solved}/{n}"),
                format!("{rate:.1}"),
            ]);
            points.push((*l as f64, rate));
        }
        series.push(Series {
            label: group.clone(),
            points,
            dashed: group.starts_with("sim"),
        });
    }
    let chart = LineChart {
        title: "Closed-loop success by target lookahead".into(),
        x_label: "subgoal lookahead L (control steps)".into(),
        y_label: "success %".into(),
        series,
        log_y: false,
    };
    write_figure_and_table(
        dir,
        STEM,
        &chart.to_svg_with_y(0.0, 100.0),
        "Closed-loop success by target lookahead",
        "Every closed-loop run under this folder, by its condition without the lookahead (dashed: exact dynamics).",
        &table,
    )?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_group_by_condition_without_the_lookahead() {
        let dir = tempfile::tempdir().unwrap();
        for (name, critic, lookahead, successes) in [
            ("sim-L5", "sim", 5, [true, true]),
            ("sim-L20", "sim", 20, [true, false]),
            ("model-L5", "model", 5, [false, false]),
        ] {
            let settings = serde_json::json!({"critic": critic, "cem": {"horizon": 5},
                "target": {"kind": "subgoal", "lookahead": lookahead},
                "world_model": {"encoder": "state", "tokens": "pooled", "predictor": {"kind": "trained"}}});
            let path = dir.path().join(format!("{name}.jsonl"));
            let episodes: Vec<(&str, u64, bool)> = successes
                .into_iter()
                .enumerate()
                .map(|(e, s)| ("reach", e as u64, s))
                .collect();
            crate::write_test_results(&path, &settings, &episodes);
        }
        let files = crate::html::files_under(dir.path()).unwrap();
        let results = crate::html::results_files(dir.path(), &files);
        let groups = grouped(&results);
        assert_eq!(
            groups["sim state subgoal K=5"],
            BTreeMap::from([(5, (2, 2)), (20, (1, 2))])
        );
        assert_eq!(
            groups["model state subgoal K=5"],
            BTreeMap::from([(5, (0, 2))])
        );
        assert!(write(dir.path(), &results).unwrap());
        assert!(dir.path().join(format!("{STEM}.png")).is_file());
    }
}
