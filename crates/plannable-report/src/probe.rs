//! The tables and figure of a prediction-error probe
//! ([`plannable_eval::probe::ProbeResult`]), and the result folder that
//! holds them.
//!
//! The folder: `manifest.json` (what was measured, with the inputs'
//! identities), `probe.json` (decoders, every curve, task curve and
//! transition), `probe.md` (the tables), `probe.csv` (one row per estimate,
//! task or `all`, and lookahead), `transitions.csv` (one row per validation
//! transition) and the figure `error_by_lookahead` (SVG + PNG).

use std::path::{Path, PathBuf};

use plannable_eval::probe::{ErrorCurve, ErrorPoint, Estimate, ProbeResult};

use crate::line_chart::{LineChart, Series};
use crate::result_folder::{cell, encoder_label, write_figure, ResultFiles};
use crate::table::Table;

/// What kind of estimate a curve is, for the tables' `kind` column.
fn kind(estimate: &Estimate) -> &'static str {
    match estimate {
        Estimate::Imagined { .. } => "model (imagined)",
        Estimate::DecoderFloor { .. } => "decoder floor (real latent)",
        _ => "baseline",
    }
}

fn lookaheads(result: &ProbeResult) -> Vec<usize> {
    result
        .curves
        .first()
        .map(|c| c.points.iter().map(|p| p.lookahead).collect())
        .unwrap_or_default()
}

fn point_at(points: &[ErrorPoint], lookahead: usize) -> Option<&ErrorPoint> {
    points.iter().find(|p| p.lookahead == lookahead)
}

fn mm(point: Option<&ErrorPoint>) -> String {
    cell(point.and_then(|p| p.error_mm), 1)
}

/// One row per estimate: the mean object-position error (mm) at every
/// lookahead; the last row counts the transitions.
pub fn probe_table(result: &ProbeResult) -> Table {
    let ls = lookaheads(result);
    let mut header: Vec<String> = vec!["estimate".into(), "kind".into()];
    header.extend(ls.iter().map(|l| format!("L={l}")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        let mut row = vec![curve.label.clone(), kind(&curve.estimate).into()];
        row.extend(ls.iter().map(|&l| mm(point_at(&curve.points, l))));
        table.push(row);
    }
    if let Some(first) = result.curves.first() {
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
pub fn task_table(result: &ProbeResult) -> Table {
    let ls = lookaheads(result);
    let mut header: Vec<String> = vec!["estimate".into(), "task".into()];
    header.extend(ls.iter().map(|l| format!("L={l} (transitions)")));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in &result.curves {
        for task in &curve.tasks {
            let mut row = vec![curve.label.clone(), task.task.clone()];
            row.extend(ls.iter().map(|&l| {
                let p = point_at(&task.points, l);
                format!("{} ({})", mm(p), p.map_or(0, |p| p.transitions))
            }));
            table.push(row);
        }
    }
    table
}

/// One row per model's decoder.
pub fn decoder_table(result: &ProbeResult) -> Table {
    let mut table = Table::new(&[
        "models",
        "fitting rows (of training states)",
        "features",
        "components",
        "error on its fitting rows (mm)",
    ]);
    for d in &result.decoders {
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

/// Every curve point, aggregate (`task` = `all`) and per task, in long form.
pub fn long_table(result: &ProbeResult) -> Table {
    let mut table = Table::new(&[
        "estimate",
        "kind",
        "task",
        "lookahead",
        "error_mm",
        "transitions",
        "tasks",
    ]);
    let mut push = |curve: &ErrorCurve, task: &str, p: &ErrorPoint| {
        table.push(vec![
            curve.label.clone(),
            kind(&curve.estimate).into(),
            task.to_string(),
            p.lookahead.to_string(),
            cell(p.error_mm, 4),
            p.transitions.to_string(),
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

/// One row per validation transition: the baselines' errors, then each
/// model's imagined and decoder-floor errors (mm).
pub fn transitions_table(result: &ProbeResult) -> Table {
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
    for m in &result.models {
        header.push(format!("{} imagined_mm", m.label));
        header.push(format!("{} decoder_floor_mm", m.label));
    }
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for r in &result.transitions {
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
pub fn error_chart(result: &ProbeResult) -> LineChart {
    let series: Vec<Series> = result
        .curves
        .iter()
        .map(|c| Series {
            label: c.label.clone(),
            points: c
                .points
                .iter()
                .filter_map(|p| p.error_mm.map(|e| (p.lookahead as f64, e)))
                .collect(),
            dashed: c.estimate.is_reference(),
        })
        .collect();
    let log_y = series.iter().flat_map(|s| &s.points).all(|p| p.1 > 0.0);
    LineChart {
        title: format!(
            "Object-position error of imagined states ({})",
            encoder_label(&result.encoder, result.pretrained, &result.tokens)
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
pub fn markdown(result: &ProbeResult) -> String {
    let c = &result.config;
    format!(
        "# Prediction-error probe\n\n\
         Encoder: {}. A ridge decoder (features standardised on its fitting rows, PCA to at \
         most {} components, ridge alpha {}) maps each model's standardised latents to the \
         object position; it is fitted on at most {} training-split states (seed {}). On \
         validation transitions (all modes) whose object moves more than {} mm between t and \
         t + L, the predictor rolls the recorded blocks out L steps from the real history and \
         the imagined state is decoded. Errors: mean Euclidean distance to the real object \
         position at t + L, in mm, tasks weighted equally. References: the decoder on the real \
         latent at t + L (the decoder's floor), no-motion (the position at t), constant \
         velocity (p_t + L (p_t - p_(t-1))) and predict-the-mean (the fitting rows' mean \
         position).\n\n## Error (mm)\n\n{}\n## Per task\n\n{}\n## Decoders\n\n{}",
        encoder_label(&result.encoder, result.pretrained, &result.tokens),
        c.max_components,
        c.alpha,
        c.max_rows,
        c.seed,
        c.min_displacement_mm,
        probe_table(result).to_markdown(),
        task_table(result).to_markdown(),
        decoder_table(result).to_markdown(),
    )
}

/// Writes the result folder (see the module documentation) into `dir`,
/// `manifest` as its `manifest.json`; returns the files written.
pub fn write_probe_report(
    result: &ProbeResult,
    manifest: &serde_json::Value,
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    let mut written = ResultFiles {
        manifest,
        name: "probe",
        result,
        markdown: markdown(result),
        long: long_table(result),
        rows: ("transitions", transitions_table(result)),
    }
    .write(dir)?;
    write_figure(
        dir,
        "error_by_lookahead",
        &error_chart(result).to_svg(),
        &mut written,
    )?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_eval::probe::{ProbeConfig, TaskErrors};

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
            label: estimate.label(),
            estimate,
            tasks: vec![TaskErrors {
                task: "push".into(),
                points: points.clone(),
            }],
            points,
        }
    }

    fn result() -> ProbeResult {
        let model = || "m".to_string();
        ProbeResult {
            config: ProbeConfig::default(),
            models: vec![],
            encoder: "pixels".into(),
            pretrained: false,
            tokens: "2x4x4".into(),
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
