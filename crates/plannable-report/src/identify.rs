//! The tables and figure of an action-identification measurement
//! ([`plannable_eval::identify::IdentifyResult`]), and the result folder
//! that holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `identify.json` (every curve, task curve and window),
//! `identify.md` (the tables), `identify.csv` (one row per model, protocol,
//! task or `all`, and lookahead), `windows.csv` (one row per window,
//! protocol and lookahead) and the figure `identification_by_lookahead`
//! (SVG + PNG).

use std::path::{Path, PathBuf};

use plannable_eval::identify::{IdentifyCurve, IdentifyPoint, IdentifyResult, Protocol};

use crate::line_chart::{LineChart, Series};
use crate::result_folder::{cell, encoder_label, write_figure, ResultFiles};
use crate::table::Table;

fn protocol_name(protocol: Protocol) -> &'static str {
    match protocol {
        Protocol::Unrolled => "unrolled",
        Protocol::Fixed => "fixed",
    }
}

fn horizon_cell(curve: &IdentifyCurve) -> String {
    curve.horizon.map_or_else(|| "L".into(), |k| k.to_string())
}

/// A rate in percent with one decimal, `-` without windows.
fn percent(point: Option<&IdentifyPoint>) -> String {
    cell(point.and_then(|p| p.rate).map(|r| 100.0 * r), 1)
}

fn point_at(points: &[IdentifyPoint], lookahead: usize) -> Option<&IdentifyPoint> {
    points.iter().find(|p| p.lookahead == lookahead)
}

fn lookaheads(result: &IdentifyResult) -> Vec<usize> {
    result
        .curves
        .first()
        .map(|c| c.points.iter().map(|p| p.lookahead).collect())
        .unwrap_or_default()
}

/// One row per model and protocol: the top-1 identification rate (%) at
/// every lookahead.
pub fn identify_table(result: &IdentifyResult) -> Table {
    let ls = lookaheads(result);
    let mut header: Vec<String> = vec!["model".into(), "protocol".into(), "K".into()];
    header.extend(ls.iter().map(|l| format!("L={l}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        let mut row = vec![
            curve.model.clone(),
            protocol_name(curve.protocol).into(),
            horizon_cell(curve),
        ];
        row.extend(ls.iter().map(|&l| percent(point_at(&curve.points, l))));
        table.push(row);
    }
    table
}

/// One row per model, protocol and task: the rate (%) and the number of
/// windows at every lookahead.
pub fn task_table(result: &IdentifyResult) -> Table {
    let ls = lookaheads(result);
    let mut header: Vec<String> = vec!["model".into(), "protocol".into(), "task".into()];
    header.extend(ls.iter().map(|l| format!("L={l} (windows)")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        for task in &curve.tasks {
            let mut row = vec![
                curve.model.clone(),
                protocol_name(curve.protocol).into(),
                task.task.clone(),
            ];
            row.extend(ls.iter().map(|&l| {
                let p = point_at(&task.points, l);
                format!("{} ({})", percent(p), p.map_or(0, |p| p.windows))
            }));
            table.push(row);
        }
    }
    table
}

/// Every curve point, aggregate (`task` = `all`) and per task, in long form.
pub fn long_table(result: &IdentifyResult) -> Table {
    let mut table = Table::new(&[
        "model",
        "protocol",
        "horizon",
        "task",
        "lookahead",
        "rate",
        "windows",
        "tasks",
    ]);
    let mut push = |curve: &IdentifyCurve, task: &str, p: &IdentifyPoint| {
        table.push(vec![
            curve.model.clone(),
            protocol_name(curve.protocol).into(),
            horizon_cell(curve),
            task.to_string(),
            p.lookahead.to_string(),
            cell(p.rate, 6),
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

/// One row per window, protocol and lookahead.
pub fn windows_table(result: &IdentifyResult) -> Table {
    let mut table = Table::new(&[
        "model",
        "protocol",
        "horizon",
        "task",
        "episode_index",
        "start",
        "blocks",
        "lookahead",
        "recorded_mse",
        "best_alternative_mse",
        "rank",
        "identified",
    ]);
    for w in &result.windows {
        table.push(vec![
            w.model.clone(),
            protocol_name(w.protocol).into(),
            w.horizon.to_string(),
            w.task.clone(),
            w.episode_index.to_string(),
            w.start.to_string(),
            w.blocks.to_string(),
            w.lookahead.to_string(),
            format!("{:.6e}", w.recorded_mse),
            format!("{:.6e}", w.best_alternative_mse),
            w.rank.to_string(),
            w.identified.to_string(),
        ]);
    }
    table
}

/// The identification rate by lookahead, one line per model and protocol,
/// with the chance line `1 / (M + 1)` dashed.
pub fn identification_chart(result: &IdentifyResult) -> LineChart {
    let ls = lookaheads(result);
    let mut series: Vec<Series> = result
        .curves
        .iter()
        .map(|c| Series {
            label: c.label(),
            points: c
                .points
                .iter()
                .filter_map(|p| p.rate.map(|r| (p.lookahead as f64, 100.0 * r)))
                .collect(),
            dashed: false,
        })
        .collect();
    if let (Some(lo), Some(hi)) = (ls.first(), ls.last()) {
        let chance = 100.0 * result.chance;
        series.push(Series {
            label: format!("chance (1/{})", result.config.alternatives + 1),
            points: vec![(*lo as f64, chance), (*hi as f64, chance)],
            dashed: true,
        });
    }
    LineChart {
        title: format!(
            "Action identification by target lookahead ({})",
            encoder_label(&result.encoder, result.pretrained, &result.tokens)
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "recorded sequence ranked first (%)".into(),
        series,
        log_y: false,
    }
}

/// The Markdown report: what was measured, then the rate and per-task tables.
pub fn markdown(result: &IdentifyResult) -> String {
    let c = &result.config;
    format!(
        "# Action identification\n\n\
         Encoder: {}. At each window the recorded action sequence competes with {} \
         alternatives uniform in [-1, 1] (seed {}); each is imagined from the real history and \
         compared with the real encoded state L control steps ahead by the mean squared \
         distance over the standardised latent. Unrolled: K = L, the imagined state L. Fixed: \
         a {}-step rollout, the closest of its imagined states (the goal moves with L). A \
         window counts as identified only if the recorded sequence is strictly closer than \
         every alternative (ties fail); chance {:.2}%. Rates in percent, tasks weighted \
         equally.\n\n## Identification rate (%)\n\n{}\n## Per task\n\n{}",
        encoder_label(&result.encoder, result.pretrained, &result.tokens),
        c.alternatives,
        c.seed,
        c.fixed_horizon,
        100.0 * result.chance,
        identify_table(result).to_markdown(),
        task_table(result).to_markdown(),
    )
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_identify_report(
    result: &IdentifyResult,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    let mut written = ResultFiles {
        manifest,
        name: "identify",
        result,
        markdown: markdown(result),
        long: long_table(result),
        rows: ("windows", windows_table(result)),
    }
    .write(dir)?;
    write_figure(
        dir,
        "identification_by_lookahead",
        &identification_chart(result).to_svg(),
        &mut written,
    )?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_eval::identify::{IdentifyConfig, TaskIdentify};

    fn curve(protocol: Protocol, horizon: Option<usize>, rates: [Option<f64>; 2]) -> IdentifyCurve {
        let points: Vec<IdentifyPoint> = [1, 20]
            .iter()
            .zip(rates)
            .map(|(&lookahead, rate)| IdentifyPoint {
                lookahead,
                rate,
                windows: usize::from(rate.is_some()) * 4,
                tasks: usize::from(rate.is_some()),
            })
            .collect();
        IdentifyCurve {
            model: "m".into(),
            protocol,
            horizon,
            tasks: vec![TaskIdentify {
                task: "reach".into(),
                points: points.clone(),
            }],
            points,
        }
    }

    fn result() -> IdentifyResult {
        IdentifyResult {
            config: IdentifyConfig::default(),
            models: vec![],
            encoder: "pixels".into(),
            pretrained: false,
            tokens: "2x4x4".into(),
            chance: 1.0 / 16.0,
            curves: vec![
                curve(Protocol::Unrolled, None, [Some(1.0), Some(0.25)]),
                curve(Protocol::Fixed, Some(5), [Some(0.5), None]),
            ],
            windows: vec![],
            seconds: 0.0,
        }
    }

    #[test]
    fn tables_show_percent_and_missing_windows() {
        let r = result();
        let md = identify_table(&r).to_markdown();
        assert!(md.contains("| m | unrolled | L | 100.0 | 25.0 |"), "{md}");
        assert!(md.contains("| m | fixed | 5 | 50.0 | - |"), "{md}");
        assert!(task_table(&r).to_markdown().contains("- (0)"));
        // Long form: 2 curves x 2 lookaheads x (all + 1 task).
        assert_eq!(long_table(&r).rows.len(), 8);
        assert!(markdown(&r).contains("chance 6.25%"));
    }

    #[test]
    fn the_figure_has_one_line_per_curve_and_a_dashed_chance_line() {
        let chart = identification_chart(&result());
        let chance = chart.series.last().unwrap();
        assert!(chance.dashed && chance.label == "chance (1/16)");
        assert_eq!(chance.points, vec![(1.0, 6.25), (20.0, 6.25)]);
        // The fixed curve has no point at L = 20.
        assert_eq!(chart.series[1].points, vec![(1.0, 50.0)]);
        let svg = chart.to_svg();
        assert_eq!(svg.matches("<path").count(), 3);
        assert!(svg.contains("not pretrained"));
    }
}
