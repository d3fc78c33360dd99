//! The tables and figure of an action-identification measurement
//! ([`IdentifyResult`]), and the result folder that holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `identify.json` (every curve, task curve and window),
//! `identify.md` (the tables), `identify.csv` (one row per model, protocol,
//! task or `all`, and lookahead), `windows.csv` (one row per window,
//! protocol and lookahead) and the figure `identification_by_lookahead`
//! (SVG + PNG).

use std::path::{Path, PathBuf};

use plannable_results::diagnostics::identify::IdentifyResult;
use serde::Serialize;

use crate::diagnostic::{self, encoder_label, long_table, lookaheads, shown_cells};
use crate::line_chart::{LineChart, Series};
use crate::result_folder::{pretty, ResultFiles};
use crate::table::Table;

/// One row per model and protocol: the top-1 identification rate (%) at
/// every lookahead.
pub fn identify_table<M>(result: &IdentifyResult<M>) -> Table {
    let curves = &result.findings.curves;
    let ls = lookaheads(curves);
    let mut header: Vec<String> = vec!["model".into(), "protocol".into(), "K".into()];
    header.extend(ls.iter().map(|l| format!("L={l}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in curves {
        let mut row = vec![
            curve.key.model.clone(),
            curve.key.protocol.name().into(),
            curve.key.horizon_cell(),
        ];
        row.extend(shown_cells(&curve.points, &ls));
        table.push(row);
    }
    table
}

/// One row per model, protocol and task: the rate (%) and the number of
/// windows at every lookahead.
pub fn task_table<M>(result: &IdentifyResult<M>) -> Table {
    let curves = &result.findings.curves;
    let columns = ["model", "protocol", "task"].map(String::from).to_vec();
    diagnostic::task_table(curves, &lookaheads(curves), columns, |curve, task| {
        vec![
            curve.key.model.clone(),
            curve.key.protocol.name().into(),
            task.task.clone(),
        ]
    })
}

/// One row per window, protocol and lookahead.
pub fn windows_table<M>(result: &IdentifyResult<M>) -> Table {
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
    for w in &result.findings.windows {
        table.push(vec![
            w.model.clone(),
            w.protocol.name().into(),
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
pub fn identification_chart<M>(result: &IdentifyResult<M>) -> LineChart {
    let curves = &result.findings.curves;
    let ls = lookaheads(curves);
    let mut series: Vec<Series> = curves
        .iter()
        .map(|c| Series {
            label: c.key.label(),
            points: c
                .points
                .iter()
                .filter_map(|p| p.rate.map(|r| (p.lookahead as f64, 100.0 * r)))
                .collect(),
            dashed: false,
        })
        .collect();
    if let (Some(lo), Some(hi)) = (ls.first(), ls.last()) {
        let chance = 100.0 * result.findings.chance;
        series.push(Series {
            label: format!("chance (1/{})", result.config.alternatives + 1),
            points: vec![(*lo as f64, chance), (*hi as f64, chance)],
            dashed: true,
        });
    }
    LineChart {
        title: format!(
            "Action identification by target lookahead ({})",
            encoder_label(result)
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: "recorded sequence ranked first (%)".into(),
        series,
        log_y: false,
    }
}

/// The Markdown report: what was measured, then the rate and per-task tables.
pub fn markdown<M>(result: &IdentifyResult<M>) -> String {
    let c = &result.config;
    let prose = format!(
        "At each window the recorded action sequence competes with {} alternatives uniform in \
         [-1, 1] (seed {}); each is imagined from the real history and compared with the real \
         encoded state L control steps ahead by the mean squared distance over the \
         standardised latent. Unrolled: K = L, the imagined state L. Fixed: a {}-step rollout, \
         the closest of its imagined states (the goal moves with L). A window counts as \
         identified only if the recorded sequence is strictly closer than every alternative \
         (ties fail); chance {:.2}%. Rates in percent, tasks weighted equally.",
        c.alternatives,
        c.seed,
        c.fixed_horizon,
        100.0 * result.findings.chance,
    );
    let sections = [
        ("Identification rate (%)", identify_table(result)),
        ("Per task", task_table(result)),
    ];
    diagnostic::markdown(result, "Action identification", &prose, &sections)
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_identify_report<M: Serialize>(
    result: &IdentifyResult<M>,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    ResultFiles {
        dir,
        name: "identify",
        manifest: Some(manifest),
        markdown: markdown(result),
        long: long_table(&result.findings.curves),
        json: pretty(result),
        rows: Some(("windows", windows_table(result))),
        figures: vec![(
            "identification_by_lookahead",
            identification_chart(result).to_svg(),
        )],
    }
    .write()
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_results::diagnostics::curve::TaskCurve;
    use plannable_results::diagnostics::identify::{
        IdentifyConfig, IdentifyCurve, IdentifyFindings, IdentifyKey, IdentifyPoint, Protocol,
    };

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
            key: IdentifyKey {
                model: "m".into(),
                protocol,
                horizon,
            },
            reading: (),
            tasks: vec![TaskCurve {
                task: "reach".into(),
                facts: (),
                points: points.clone(),
                reading: (),
            }],
            points,
        }
    }

    fn result() -> IdentifyResult<()> {
        IdentifyResult {
            config: IdentifyConfig::default(),
            models: vec![],
            encoder: "pixels".into(),
            pretrained: false,
            tokens: "2x4x4".into(),
            findings: IdentifyFindings {
                chance: 1.0 / 16.0,
                curves: vec![
                    curve(Protocol::Unrolled, None, [Some(1.0), Some(0.25)]),
                    curve(Protocol::Fixed, Some(5), [Some(0.5), None]),
                ],
                windows: vec![],
            },
            seconds: 0.0,
        }
    }

    #[test]
    fn tables_show_percent_and_missing_windows() {
        let r = result();
        let md = identify_table(&r).to_markdown();
        assert!(md.contains("| m | unrolled | L | 100.0 | 25.0 |"), "{md}");
        assert!(md.contains("| m | fixed | 5 | 50.0 | - |"), "{md}");
        let tasks = task_table(&r).to_markdown();
        assert!(
            tasks.contains("| m | unrolled | reach | 100.0 (4) | 25.0 (4) |")
                && tasks.contains("| m | fixed | reach | 50.0 (4) | - (0) |"),
            "{tasks}"
        );
        // Long form: 2 curves x 2 lookaheads x (all + 1 task).
        let long = long_table(&r.findings.curves);
        assert_eq!(long.rows.len(), 8);
        assert_eq!(
            long.to_csv().lines().take(2).collect::<Vec<_>>(),
            [
                "model,protocol,horizon,task,lookahead,rate,windows,tasks",
                "m,unrolled,L,all,1,1.000000,4,1"
            ]
        );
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
