//! The tables and figures of a plannable-range measurement
//! ([`plannable_eval::range::RangeResult`]), and the result folder that
//! holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `range.json` (every curve, task curve and window), `range.md`
//! (the tables), `range.csv` (one row per model, horizon, task or `all`, and
//! lookahead), `windows.csv` (one row per window and lookahead), and the
//! figures `percentile_by_lookahead`, `range_vs_task_length`,
//! `dispersion_by_lookahead` and, for a K sweep, `horizon_sweep` (each SVG +
//! PNG).

use std::path::{Path, PathBuf};

use plannable_eval::range::{Curve, CurvePoint, RangeResult};

use crate::line_chart::{LineChart, Series};
use crate::result_folder::{cell, encoder_label, write_figure, ResultFiles};
use crate::table::Table;

fn several_horizons(result: &RangeResult) -> bool {
    let mut ks: Vec<Option<usize>> = result.curves.iter().map(|c| c.horizon).collect();
    ks.dedup();
    ks.len() > 1
}

fn horizon_cell(curve: &Curve) -> String {
    curve.horizon.map_or_else(|| "L".into(), |k| k.to_string())
}

/// One row per model and horizon: the aggregate percentile at every
/// lookahead and `P*` at every threshold.
pub fn range_table(result: &RangeResult) -> Table {
    let lookaheads = &result.config.lookaheads;
    let mut header: Vec<String> = vec!["model".into(), "K".into()];
    header.extend(lookaheads.iter().map(|l| format!("L={l}")));
    header.extend(result.config.thresholds.iter().map(|t| format!("P*@{t}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        let mut row = vec![curve.model.clone(), horizon_cell(curve)];
        row.extend(
            points_at(&curve.points, lookaheads).map(|p| cell(p.and_then(|p| p.percentile), 1)),
        );
        row.extend(curve.ranges.iter().map(|r| r.label()));
        table.push(row);
    }
    table
}

fn points_at<'a>(
    points: &'a [CurvePoint],
    lookaheads: &'a [usize],
) -> impl Iterator<Item = Option<&'a CurvePoint>> + 'a {
    lookaheads
        .iter()
        .map(move |l| points.iter().find(|p| p.lookahead == *l))
}

/// One row per model, horizon and task: the task's length, its `P*` at the
/// middle threshold (10 by default) and its percentile (valid windows) at
/// every lookahead.
pub fn task_table(result: &RangeResult) -> Table {
    let lookaheads = &result.config.lookaheads;
    let threshold = middle_threshold(result);
    let mut header: Vec<String> = vec![
        "model".into(),
        "K".into(),
        "task".into(),
        "expert blocks".into(),
        format!("P*@{threshold}"),
    ];
    header.extend(lookaheads.iter().map(|l| format!("L={l} (windows)")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        for task in &curve.tasks {
            let range = task
                .ranges
                .iter()
                .find(|r| r.threshold == threshold)
                .map_or_else(|| "-".into(), |r| r.label());
            let mut row = vec![
                curve.model.clone(),
                horizon_cell(curve),
                task.task.clone(),
                format!("{:.1}", task.expert_blocks),
                range,
            ];
            row.extend(points_at(&task.points, lookaheads).map(|p| match p {
                Some(p) if p.windows > 0 => format!("{} ({})", cell(p.percentile, 1), p.windows),
                _ => "- (0)".into(),
            }));
            table.push(row);
        }
    }
    table
}

/// The threshold of the per-task columns and figures: the middle one given
/// (10 for the protocol's 5, 10, 20).
fn middle_threshold(result: &RangeResult) -> f64 {
    let t = &result.config.thresholds;
    t[t.len() / 2]
}

/// One row per model, horizon and lookahead: dispersion, contrast, windows, tasks.
pub fn dispersion_table(result: &RangeResult) -> Table {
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
    for curve in &result.curves {
        for p in &curve.points {
            table.push(vec![
                curve.model.clone(),
                horizon_cell(curve),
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

/// Every curve point, aggregate (`task` = `all`) and per task, in long form.
pub fn long_table(result: &RangeResult) -> Table {
    let mut table = Table::new(&[
        "model",
        "horizon",
        "task",
        "lookahead",
        "percentile",
        "dispersion",
        "contrast",
        "windows",
        "tasks",
    ]);
    let mut push = |curve: &Curve, task: &str, p: &CurvePoint| {
        table.push(vec![
            curve.model.clone(),
            horizon_cell(curve),
            task.to_string(),
            p.lookahead.to_string(),
            cell(p.percentile, 4),
            cell(p.dispersion, 6),
            cell(p.contrast, 6),
            p.windows.to_string(),
            p.tasks.to_string(),
        ]);
    };
    for curve in &result.curves {
        for p in &curve.points {
            push(curve, "all", p);
        }
        for task in &curve.tasks {
            for p in &task.points {
                push(curve, &task.task, p);
            }
        }
    }
    table
}

/// One row per window and lookahead.
pub fn windows_table(result: &RangeResult) -> Table {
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
    for w in &result.windows {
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

fn series_of(curve: &Curve, label: String, f: fn(&CurvePoint) -> Option<f64>) -> Series {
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

fn threshold_line(result: &RangeResult, threshold: f64) -> Series {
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
pub fn percentile_chart(result: &RangeResult) -> LineChart {
    let first = result.curves.first().and_then(|c| c.horizon);
    let mut series: Vec<Series> = result
        .curves
        .iter()
        .filter(|c| c.horizon == first)
        .map(|c| series_of(c, c.label(false), |p| p.percentile))
        .collect();
    series.push(threshold_line(result, middle_threshold(result)));
    LineChart {
        title: format!(
            "Expert percentile by target lookahead ({}, K = {})",
            encoder(result),
            first.map_or_else(|| "L".into(), |k| k.to_string())
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "expert percentile (lower is better; chance 50)".into(),
        series,
        log_y: false,
    }
}

/// Every model at every horizon: the K-sweep family of curves.
pub fn horizon_sweep_chart(result: &RangeResult) -> LineChart {
    let mut series: Vec<Series> = result
        .curves
        .iter()
        .map(|c| series_of(c, c.label(true), |p| p.percentile))
        .collect();
    series.push(threshold_line(result, middle_threshold(result)));
    LineChart {
        title: format!(
            "Expert percentile by rollout horizon K ({})",
            encoder(result)
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "expert percentile (lower is better)".into(),
        series,
        log_y: false,
    }
}

/// The score dispersion by lookahead, one line per curve.
pub fn dispersion_chart(result: &RangeResult) -> LineChart {
    let several = several_horizons(result);
    LineChart {
        title: format!("Score dispersion by target lookahead ({})", encoder(result)),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "(mean - min) / mean of the candidates' J".into(),
        series: result
            .curves
            .iter()
            .map(|c| series_of(c, c.label(several), |p| p.dispersion))
            .collect(),
        log_y: false,
    }
}

/// Each task's `P*` (middle threshold, first horizon) against its expert
/// episode length, one point per task and model.
pub fn task_length_chart(result: &RangeResult) -> LineChart {
    let threshold = middle_threshold(result);
    let first = result.curves.first().and_then(|c| c.horizon);
    let series = result
        .curves
        .iter()
        .filter(|c| c.horizon == first)
        .map(|c| Series {
            label: c.label(false),
            points: c
                .tasks
                .iter()
                .filter_map(|t| {
                    let r = t.ranges.iter().find(|r| r.threshold == threshold)?;
                    Some((t.expert_blocks, r.lookahead as f64))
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

/// The evaluated cache's encoder, as titles name it.
fn encoder(result: &RangeResult) -> String {
    encoder_label(&result.encoder, result.pretrained, &result.tokens)
}

/// The Markdown report: settings, then the range, per-task and dispersion tables.
pub fn markdown(result: &RangeResult) -> String {
    let c = &result.config;
    let horizons = match &c.horizons {
        plannable_eval::range::Horizons::List(ks) => ks
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        plannable_eval::range::Horizons::Matched => "K = L".into(),
    };
    format!(
        "# Plannable range\n\n\
         Encoder: {}. Alternatives: {} x {}; rollout horizon K: {horizons}; score J: min over \
         the rollout of {}; windows: {}; seed {}. Expert percentile: the share of alternatives \
         scoring strictly better than the expert (lower is better, chance 50). P*: the largest \
         lookahead whose task-averaged percentile is at most the threshold (`>= L`: the \
         farthest lookahead passed, right-censored).\n\n\
         ## Range\n\n{}\n## Per task\n\n{}\n## Dispersion and contrast\n\n{}",
        encoder(result),
        c.candidates,
        c.alternatives.label(),
        c.distance.name(),
        if c.fixed_windows {
            "the same at every lookahead"
        } else {
            "every valid window at each lookahead"
        },
        c.seed,
        range_table(result).to_markdown(),
        task_table(result).to_markdown(),
        dispersion_table(result).to_markdown(),
    )
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_range_report(
    result: &RangeResult,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    let mut written = ResultFiles {
        manifest,
        name: "range",
        result,
        markdown: markdown(result),
        long: long_table(result),
        rows: ("windows", windows_table(result)),
    }
    .write(dir)?;
    write_figure(
        dir,
        "percentile_by_lookahead",
        &percentile_chart(result).to_svg_with_y(0.0, 100.0),
        &mut written,
    )?;
    write_figure(
        dir,
        "range_vs_task_length",
        &task_length_chart(result).to_scatter_svg(),
        &mut written,
    )?;
    write_figure(
        dir,
        "dispersion_by_lookahead",
        &dispersion_chart(result).to_svg(),
        &mut written,
    )?;
    if several_horizons(result) {
        write_figure(
            dir,
            "horizon_sweep",
            &horizon_sweep_chart(result).to_svg_with_y(0.0, 100.0),
            &mut written,
        )?;
    }
    Ok(written)
}
