//! The tables and figure of a prediction-error probe
//! ([`ProbeResult`]), and the result folder that
//! holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `probe.json` (decoders, every curve, task curve and
//! transition), `probe.md` (the tables), `probe.csv` (one row per estimate,
//! task or `all`, and lookahead), `transitions.csv` (one row per validation
//! transition) and the figure `error_by_lookahead` (SVG + PNG).

use std::path::{Path, PathBuf};

use plannable_results::diagnostics::probe::ProbeResult;
use serde::Serialize;

use crate::diagnostic::{self, encoder_label, long_table, lookaheads, point_at, shown_cells};
use crate::line_chart::{LineChart, Series};
use crate::result_folder::{pretty, ResultFiles};
use crate::table::Table;

/// One row per estimate: the mean object-position error (mm) at every
/// lookahead; the last row counts the transitions.
pub fn probe_table<M>(result: &ProbeResult<M>) -> Table {
    let curves = &result.findings.curves;
    let ls = lookaheads(curves);
    let mut header: Vec<String> = vec!["estimate".into(), "kind".into()];
    header.extend(ls.iter().map(|l| format!("L={l}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in curves {
        let mut row = vec![curve.key.label.clone(), curve.key.estimate.kind().into()];
        row.extend(shown_cells(&curve.points, &ls));
        table.push(row);
    }
    if let Some(first) = curves.first() {
        let mut row = vec!["transitions (tasks)".into(), String::new()];
        row.extend(ls.iter().map(|&l| {
            point_at(&first.points, l).map_or_else(
                || "0 (0)".into(),
                |p| format!("{} ({})", p.transitions, p.tasks),
            )
        }));
        table.push(row);
    }
    table
}

/// One row per estimate and task: the error (mm) and transitions at every lookahead.
pub fn task_table<M>(result: &ProbeResult<M>) -> Table {
    let curves = &result.findings.curves;
    let columns = ["estimate", "task"].map(String::from).to_vec();
    diagnostic::task_table(curves, &lookaheads(curves), columns, |curve, task| {
        vec![curve.key.label.clone(), task.task.clone()]
    })
}

/// One row per model's decoder.
pub fn decoder_table<M>(result: &ProbeResult<M>) -> Table {
    let mut table = Table::new(&[
        "models",
        "fitting rows (of training states)",
        "features",
        "components",
        "error on its fitting rows (mm)",
    ]);
    for d in &result.findings.decoders {
        table.push(vec![
            d.models.join(", "),
            format!("{} ({})", d.rows, d.available_rows),
            d.features.to_string(),
            d.components.to_string(),
            format!("{:.2}", d.fit_error_mm),
        ]);
    }
    table
}

/// One row per validation transition: the baselines' errors, then each
/// model's imagined and decoder-floor errors (mm).
pub fn transitions_table<M>(result: &ProbeResult<M>) -> Table {
    let mut header: Vec<String> = [
        "task",
        "mode",
        "episode_index",
        "start",
        "lookahead",
        "displacement_mm",
        "no_motion_mm",
        "constant_velocity_mm",
        "training_mean_mm",
    ]
    .map(String::from)
    .to_vec();
    // The models in the order every transition lists them.
    let models = result.findings.transitions.first().map(|r| &r.models);
    for m in models.into_iter().flatten() {
        header.push(format!("{} imagined_mm", m.model));
        header.push(format!("{} decoder_floor_mm", m.model));
    }
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for r in &result.findings.transitions {
        let mut row = vec![
            r.task.clone(),
            r.mode.clone(),
            r.episode_index.to_string(),
            r.start.to_string(),
            r.lookahead.to_string(),
            format!("{:.4}", r.displacement_mm),
            format!("{:.4}", r.no_motion_mm),
            format!("{:.4}", r.constant_velocity_mm),
            format!("{:.4}", r.training_mean_mm),
        ];
        for m in &r.models {
            row.push(format!("{:.4}", m.imagined_mm));
            row.push(format!("{:.4}", m.decoder_floor_mm));
        }
        table.push(row);
    }
    table
}

/// The error by lookahead: one solid line per model's imagined states, the
/// decoder floors and the baselines dashed; on a log scale when every error
/// is positive (imagined errors can grow by orders of magnitude).
pub fn error_chart<M>(result: &ProbeResult<M>) -> LineChart {
    let series: Vec<Series> = result
        .findings
        .curves
        .iter()
        .map(|c| Series {
            label: c.key.label.clone(),
            points: c
                .points
                .iter()
                .filter_map(|p| p.error_mm.map(|e| (p.lookahead as f64, e)))
                .collect(),
            dashed: c.key.estimate.is_reference(),
        })
        .collect();
    let log_y = series.iter().flat_map(|s| &s.points).all(|p| p.1 > 0.0);
    LineChart {
        title: format!(
            "Object-position error of imagined states ({})",
            encoder_label(result)
        ),
        x_label: "target lookahead L (control steps)".into(),
        y_label: if log_y {
            "mean Euclidean object-position error (mm, log scale)".into()
        } else {
            "mean Euclidean object-position error (mm)".into()
        },
        series,
        log_y,
    }
}

/// The Markdown report: what was measured, then the error, per-task and decoder tables.
pub fn markdown<M>(result: &ProbeResult<M>) -> String {
    let c = &result.config;
    let prose = format!(
        "A ridge decoder (features standardised on its fitting rows, PCA to at most {} \
         components, ridge alpha {}) maps each model's standardised latents to the object \
         position; it is fitted on at most {} training-split states (seed {}). On validation \
         transitions (all modes) whose object moves more than {} mm between t and t + L, the \
         predictor rolls the recorded blocks out L steps from the real history and the \
         imagined state is decoded. Errors: mean Euclidean distance to the real object \
         position at t + L, in mm, tasks weighted equally. References: the decoder on the real \
         latent at t + L (the decoder's floor), no-motion (the position at t), constant \
         velocity (p_t + L (p_t - p_(t-1))) and predict-the-mean (the fitting rows' mean \
         position).",
        c.max_components, c.alpha, c.max_rows, c.seed, c.min_displacement_mm,
    );
    let sections = [
        ("Error (mm)", probe_table(result)),
        ("Per task", task_table(result)),
        ("Decoders", decoder_table(result)),
    ];
    diagnostic::markdown(result, "Prediction-error probe", &prose, &sections)
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_probe_report<M: Serialize>(
    result: &ProbeResult<M>,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    ResultFiles {
        dir,
        name: "probe",
        manifest: Some(manifest),
        markdown: markdown(result),
        long: long_table(&result.findings.curves),
        json: pretty(result),
        rows: Some(("transitions", transitions_table(result))),
        figures: vec![("error_by_lookahead", error_chart(result).to_svg())],
    }
    .write()
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_results::diagnostics::curve::TaskCurve;
    use plannable_results::diagnostics::probe::{
        ErrorCurve, ErrorPoint, Estimate, ProbeConfig, ProbeFindings, ProbeKey,
    };

    fn curve(estimate: Estimate, errors: [Option<f64>; 2]) -> ErrorCurve {
        let points: Vec<ErrorPoint> = [1, 10]
            .iter()
            .zip(errors)
            .map(|(&lookahead, error_mm)| ErrorPoint {
                lookahead,
                error_mm,
                transitions: usize::from(error_mm.is_some()) * 7,
                tasks: usize::from(error_mm.is_some()),
            })
            .collect();
        ErrorCurve {
            key: ProbeKey {
                label: estimate.label(),
                estimate,
            },
            reading: (),
            tasks: vec![TaskCurve {
                task: "push".into(),
                facts: (),
                points: points.clone(),
                reading: (),
            }],
            points,
        }
    }

    fn result() -> ProbeResult<()> {
        let model = || "m".to_string();
        ProbeResult {
            config: ProbeConfig::default(),
            models: vec![],
            encoder: "pixels".into(),
            pretrained: false,
            tokens: "2x4x4".into(),
            findings: ProbeFindings {
                decoders: vec![],
                training_mean_position: [0.0; 3],
                curves: vec![
                    curve(Estimate::Imagined { model: model() }, [None, Some(12.34)]),
                    curve(
                        Estimate::DecoderFloor {
                            models: vec![model(), "n".into()],
                        },
                        [None, Some(3.0)],
                    ),
                    curve(Estimate::ConstantVelocity, [None, Some(20.0)]),
                ],
                transitions: vec![],
            },
            seconds: 0.0,
        }
    }

    #[test]
    fn the_table_says_which_row_is_which() {
        let md = probe_table(&result()).to_markdown();
        assert!(
            md.contains("| m: imagined state, decoded | model (imagined) | - | 12.3 |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| m, n: real state, decoded (decoder floor) | decoder floor (real latent) |"
            ),
            "{md}"
        );
        assert!(
            md.contains("| constant-velocity baseline | baseline |"),
            "{md}"
        );
        assert!(
            md.contains("| transitions (tasks) |  | 0 (0) | 7 (1) |"),
            "{md}"
        );
    }

    #[test]
    fn references_are_dashed_in_the_figure() {
        let chart = error_chart(&result());
        let dashed: Vec<bool> = chart.series.iter().map(|s| s.dashed).collect();
        assert_eq!(dashed, vec![false, true, true]);
        assert_eq!(chart.series[0].points, vec![(10.0, 12.34)]);
        assert!(chart.log_y);
    }
}
