//! The tables and figures of a plannable-range measurement
//! ([`RangeResult`]), and the result folder that holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `range.json` (every curve, task curve and window), `range.md`
//! (the tables), `range.csv` (one row per model, horizon, task or `all`, and
//! lookahead), `windows.csv` (one row per window and lookahead), and the
//! figures `percentile_by_lookahead`, `range_vs_task_length`,
//! `dispersion_by_lookahead` and, for a K sweep, `horizon_sweep` (each SVG +
//! PNG).

use std::path::{Path, PathBuf};

use plannable_results::diagnostics::curve::cell;
use plannable_results::diagnostics::range::{
    Demonstrations, Horizons, PercentilePoint, RangeCurve, RangeResult,
};
use serde::Serialize;

use crate::diagnostic::{self, encoder_label, long_table, shown_cells};
use crate::line_chart::{LineChart, Series};
use crate::result_folder::{pretty, ResultFiles};
use crate::table::Table;

fn several_horizons<M>(result: &RangeResult<M>) -> bool {
    let mut ks: Vec<Option<usize>> = result
        .findings
        .curves
        .iter()
        .map(|c| c.key.horizon)
        .collect();
    ks.dedup();
    ks.len() > 1
}

/// One row per model and horizon: the aggregate percentile at every
/// lookahead and `P*` at every threshold.
pub fn range_table<M>(result: &RangeResult<M>) -> Table {
    curves_table(result, &[], |_| &result.findings.curves)
}

/// One row per sweep, model and horizon (under `--episodes --seeds`): each
/// sweep's own curve, of which the range table shows the mean.
pub fn sweeps_table<M>(result: &RangeResult<M>) -> Table {
    let sweeps = &result.findings.sweeps;
    let mut table = curves_table(result, &["seed"], |_| &[]);
    for sweep in sweeps {
        let rows = curves_table(result, &["seed"], |_| &sweep.curves).rows;
        table.rows.extend(rows.into_iter().map(|mut row| {
            row[0] = sweep.seed.to_string();
            row
        }));
    }
    table
}

/// Rows of `curves(result)` with the `first` columns (left empty) before
/// model, horizon, the percentile at every lookahead and `P*` at every
/// threshold.
fn curves_table<'a, M>(
    result: &'a RangeResult<M>,
    first: &[&str],
    curves: impl Fn(&'a RangeResult<M>) -> &'a [RangeCurve],
) -> Table {
    let lookaheads = &result.config.lookaheads;
    let mut header: Vec<String> = first.iter().map(|c| c.to_string()).collect();
    header.extend(["model".into(), "K".into()]);
    header.extend(lookaheads.iter().map(|l| format!("L={l}")));
    header.extend(result.config.thresholds.iter().map(|t| format!("P*@{t}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in curves(result) {
        let mut row = vec![String::new(); first.len()];
        row.extend([curve.key.model.clone(), curve.key.horizon_cell()]);
        row.extend(shown_cells(&curve.points, lookaheads));
        row.extend(curve.reading.ranges.iter().map(|r| r.label()));
        table.push(row);
    }
    table
}

/// One row per model, horizon and task: the task's length, its `P*` at the
/// middle threshold (10 by default) and its percentile (valid windows) at
/// every lookahead.
pub fn task_table<M>(result: &RangeResult<M>) -> Table {
    let threshold = middle_threshold(result);
    let columns = ["model", "K", "task", "expert blocks"]
        .map(String::from)
        .into_iter()
        .chain([format!("P*@{threshold}")])
        .collect();
    diagnostic::task_table(
        &result.findings.curves,
        &result.config.lookaheads,
        columns,
        |curve, task| {
            vec![
                curve.key.model.clone(),
                curve.key.horizon_cell(),
                task.task.clone(),
                format!("{:.1}", task.facts.expert_blocks),
                task.reading
                    .at(threshold)
                    .map_or_else(|| "-".into(), |r| r.label()),
            ]
        },
    )
}

/// The threshold of the per-task columns and figures: the middle one given
/// (10 for the protocol's 5, 10, 20).
fn middle_threshold<M>(result: &RangeResult<M>) -> f64 {
    let t = &result.config.thresholds;
    t[t.len() / 2]
}

/// One row per model, horizon and lookahead: dispersion, contrast, windows, tasks.
pub fn dispersion_table<M>(result: &RangeResult<M>) -> Table {
    let mut table = Table::new(&[
        "model",
        "K",
        "L",
        "expert percentile",
        "dispersion (mean-min)/mean",
        "contrast (alt-expert)/alt",
        "windows",
        "tasks",
    ]);
    for curve in &result.findings.curves {
        for p in &curve.points {
            table.push(vec![
                curve.key.model.clone(),
                curve.key.horizon_cell(),
                p.lookahead.to_string(),
                cell(p.percentile, 1),
                cell(p.dispersion, 4),
                cell(p.contrast, 4),
                p.windows.to_string(),
                p.tasks.to_string(),
            ]);
        }
    }
    table
}

/// One row per window and lookahead.
pub fn windows_table<M>(result: &RangeResult<M>) -> Table {
    let mut table = Table::new(&[
        "model",
        "horizon",
        "task",
        "episode_index",
        "start",
        "blocks",
        "lookahead",
        "percentile",
        "expert_score",
        "alternative_mean",
        "min_score",
        "dispersion",
        "contrast",
    ]);
    for w in &result.findings.windows {
        let s = &w.scores;
        table.push(vec![
            w.model.clone(),
            w.horizon.to_string(),
            w.task.clone(),
            w.episode_index.to_string(),
            w.start.to_string(),
            w.blocks.to_string(),
            w.lookahead.to_string(),
            format!("{}", s.percentile),
            format!("{:.6}", s.expert_score),
            format!("{:.6}", s.alternative_mean),
            format!("{:.6}", s.min_score),
            format!("{:.6}", s.dispersion),
            format!("{:.6}", s.contrast),
        ]);
    }
    table
}

fn series_of(curve: &RangeCurve, label: String, f: fn(&PercentilePoint) -> Option<f64>) -> Series {
    Series {
        label,
        points: curve
            .points
            .iter()
            .filter_map(|p| f(p).map(|y| (p.lookahead as f64, y)))
            .collect(),
        dashed: false,
    }
}

fn threshold_line<M>(result: &RangeResult<M>, threshold: f64) -> Series {
    let (lo, hi) = result
        .config
        .lookaheads
        .iter()
        .fold((usize::MAX, 0), |(a, b), l| (a.min(*l), b.max(*l)));
    Series {
        label: format!("threshold {threshold}"),
        points: vec![(lo as f64, threshold), (hi as f64, threshold)],
        dashed: true,
    }
}

/// The expert percentile by lookahead, one line per model (at the first
/// horizon measured), with the `P*` threshold line; lower is better.
pub fn percentile_chart<M>(result: &RangeResult<M>) -> LineChart {
    let curves = &result.findings.curves;
    let first = curves.first().and_then(|c| c.key.horizon);
    percentile_lines(
        result,
        curves.iter().filter(|c| c.key.horizon == first),
        false,
        format!(
            "Expert percentile by target lookahead ({}, K = {})",
            encoder_label(result),
            first.map_or_else(|| "L".into(), |k| k.to_string())
        ),
        "expert percentile (lower is better; chance 50)",
    )
}

/// Every model at every horizon: the K-sweep family of curves.
pub fn horizon_sweep_chart<M>(result: &RangeResult<M>) -> LineChart {
    percentile_lines(
        result,
        result.findings.curves.iter(),
        true,
        format!(
            "Expert percentile by rollout horizon K ({})",
            encoder_label(result)
        ),
        "expert percentile (lower is better)",
    )
}

/// The expert percentile by lookahead of `curves` (labelled with their
/// horizon or not), with the `P*` threshold line at the middle threshold.
fn percentile_lines<'a, M>(
    result: &RangeResult<M>,
    curves: impl Iterator<Item = &'a RangeCurve>,
    with_horizon: bool,
    title: String,
    y_label: &str,
) -> LineChart {
    let mut series: Vec<Series> = curves
        .map(|c| series_of(c, c.key.label(with_horizon), |p| p.percentile))
        .collect();
    series.push(threshold_line(result, middle_threshold(result)));
    LineChart {
        title,
        x_label: "target lookahead L (control steps)".into(),
        y_label: y_label.into(),
        series,
        log_y: false,
    }
}

/// The score dispersion by lookahead, one line per curve.
pub fn dispersion_chart<M>(result: &RangeResult<M>) -> LineChart {
    let several = several_horizons(result);
    LineChart {
        title: format!(
            "Score dispersion by target lookahead ({})",
            encoder_label(result)
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "(mean - min) / mean of the candidates' J".into(),
        series: result
            .findings
            .curves
            .iter()
            .map(|c| series_of(c, c.key.label(several), |p| p.dispersion))
            .collect(),
        log_y: false,
    }
}

/// The "why" beside the expert ranking: along the observed demonstrations
/// (encoded states, no predictor), the mean distance to the target `k`
/// blocks after the window's start, relative to the distance at its start,
/// one line per lookahead `L` (the first model's standardisation, its first
/// horizon's windows). A line that does not fall towards 0 at `k = L` says
/// the encoder's geometry, not the predictor, limits the range. `None`
/// when the windows carry no such distances.
pub fn observed_approach_chart<M>(result: &RangeResult<M>) -> Option<LineChart> {
    let first = result.findings.windows.first()?;
    let (model, horizon) = (&first.model, first.horizon);
    let mut by_lookahead: std::collections::BTreeMap<usize, Vec<(f64, usize)>> =
        std::collections::BTreeMap::new();
    for w in result.findings.windows.iter().filter(|w| {
        &w.model == model && w.horizon == horizon && w.observed_approach.len() == w.lookahead + 1
    }) {
        let sums = by_lookahead
            .entry(w.lookahead)
            .or_insert_with(|| vec![(0.0, 0); w.lookahead + 1]);
        for (s, d) in sums.iter_mut().zip(&w.observed_approach) {
            s.0 += d;
            s.1 += 1;
        }
    }
    if by_lookahead.is_empty() {
        return None;
    }
    Some(LineChart {
        title: format!(
            "Observed distance to the target ({})",
            encoder_label(result)
        ),
        x_label: "blocks k after the window's start".into(),
        y_label: "distance to the target / distance at k = 0".into(),
        series: by_lookahead
            .into_iter()
            .map(|(l, sums)| Series {
                label: format!("L = {l}"),
                points: sums
                    .iter()
                    .enumerate()
                    .map(|(k, (s, n))| (k as f64, s / (*n).max(1) as f64))
                    .collect(),
                dashed: false,
            })
            .collect(),
        log_y: false,
    })
}

/// Each task's `P*` (middle threshold, first horizon) against its expert
/// episode length, one point per task and model.
pub fn task_length_chart<M>(result: &RangeResult<M>) -> LineChart {
    let threshold = middle_threshold(result);
    let curves = &result.findings.curves;
    let first = curves.first().and_then(|c| c.key.horizon);
    let series = curves
        .iter()
        .filter(|c| c.key.horizon == first)
        .map(|c| Series {
            label: c.key.label(false),
            points: c
                .tasks
                .iter()
                .filter_map(|t| {
                    let r = t.reading.at(threshold)?;
                    Some((t.facts.expert_blocks, r.lookahead as f64))
                })
                .collect(),
            dashed: false,
        })
        .collect();
    LineChart {
        title: format!("Per-task plannable range P*@{threshold} against task length"),
        x_label: "mean expert episode length (control steps)".into(),
        y_label: format!("P*@{threshold} (control steps)"),
        series,
        log_y: false,
    }
}

/// The Markdown report: settings, then the range, per-task and dispersion tables.
pub fn markdown<M>(result: &RangeResult<M>) -> String {
    let c = &result.config;
    let horizons = match &c.horizons {
        Horizons::List(ks) => ks
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        Horizons::Matched => "K = L".into(),
    };
    let prose = format!(
        "Alternatives: {} x {}; rollout horizon K: {horizons}; score J: min over the rollout of \
         {}; windows: {}; seed {}. Expert percentile: the share of alternatives scoring \
         strictly better than the expert (lower is better, chance 50). P*: the largest \
         lookahead whose task-averaged percentile is at most the threshold (`>= L`: the \
         farthest lookahead passed, right-censored).",
        c.candidates,
        c.alternatives,
        c.distance.name(),
        if c.fixed_windows {
            "the same at every lookahead"
        } else {
            "every valid window at each lookahead"
        },
        c.seed,
    ) + &demonstrations_prose(result);
    let mut sections = vec![("Range", range_table(result))];
    if !result.findings.sweeps.is_empty() {
        sections.push(("Sweeps", sweeps_table(result)));
    }
    sections.extend([
        ("Per task", task_table(result)),
        ("Dispersion and contrast", dispersion_table(result)),
    ]);
    diagnostic::markdown(result, "Plannable range", &prose, &sections)
}

/// What the measured episodes were, the sweeps and the recorded action
/// scale, in words (empty for a Meta-World measurement of every episode).
fn demonstrations_prose<M>(result: &RangeResult<M>) -> String {
    let f = &result.findings;
    let mut out = String::new();
    if f.demonstrations == Demonstrations::AllNoSuccessFilter {
        out += " Demonstrations: every episode (the dataset records no success, so no success \
                filter was applied).";
    }
    if let Some(sweeps) = &result.config.sweeps {
        out += &format!(
            " Sweeps: {} episodes drawn per seed, seeds {}; the range table is the mean of the \
             sweeps' curves.",
            sweeps.episodes,
            sweeps
                .seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for scale in &f.action_scales {
        let fmt = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        out += &format!(
            " Gaussian-matched alternatives of {}: per-dimension mean [{}] and std [{}] of {} \
             recorded training blocks.",
            scale.model,
            fmt(&scale.mean),
            fmt(&scale.std),
            scale.blocks
        );
    }
    out
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_range_report<M: Serialize>(
    result: &RangeResult<M>,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    let mut figures = vec![
        (
            "percentile_by_lookahead",
            percentile_chart(result).to_svg_with_y(0.0, 100.0),
        ),
        (
            "range_vs_task_length",
            task_length_chart(result).to_scatter_svg(),
        ),
        ("dispersion_by_lookahead", dispersion_chart(result).to_svg()),
    ];
    if let Some(chart) = observed_approach_chart(result) {
        figures.push(("target_distance_along_demonstrations", chart.to_svg()));
    }
    if several_horizons(result) {
        figures.push((
            "horizon_sweep",
            horizon_sweep_chart(result).to_svg_with_y(0.0, 100.0),
        ));
    }
    ResultFiles {
        dir,
        name: "range",
        manifest: Some(manifest),
        markdown: markdown(result),
        long: long_table(&result.findings.curves),
        json: pretty(result),
        rows: Some(("windows", windows_table(result))),
        figures,
    }
    .write()
}
