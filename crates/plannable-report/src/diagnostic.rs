//! What the reports of the three diagnostics share, written once for any
//! [`Curve`]: the point at a lookahead, the lookaheads measured, the long
//! table (`NAME.csv`), the per-task table, the cells of a curve's summary
//! row, the encoder's label and the Markdown page. `range`, `identify` and
//! `probe` add only their own tables, figures and prose.

use plannable_results::diagnostics::curve::{cell, Curve, CurveKey, Point, TaskCurve};
use plannable_results::diagnostics::DiagnosticResult;

use crate::table::Table;

/// The point of `points` at `lookahead`, if there is one.
pub fn point_at<P: Point>(points: &[P], lookahead: usize) -> Option<&P> {
    points.iter().find(|p| p.lookahead() == lookahead)
}

/// The lookaheads of a result's curves (every curve has a point at each of
/// its first curve's).
pub fn lookaheads<K, P: Point>(curves: &[Curve<K, P>]) -> Vec<usize> {
    curves
        .first()
        .map(|c| c.points.iter().map(Point::lookahead).collect())
        .unwrap_or_default()
}

/// Every curve point, aggregate (`task` = `all`) and per task, in long form:
/// the curve's key, the task, the lookahead and the point's own columns.
pub fn long_table<K: CurveKey, P: Point>(curves: &[Curve<K, P>]) -> Table {
    let mut header: Vec<&str> = K::columns().to_vec();
    header.extend(["task", "lookahead"]);
    header.extend(P::columns());
    let mut table = Table::new(&header);
    for curve in curves {
        let mut push = |task: &str, p: &P| {
            let mut row = curve.key.cells();
            row.extend([task.to_string(), p.lookahead().to_string()]);
            row.extend(p.cells());
            table.push(row);
        };
        for p in &curve.points {
            push("all", p);
        }
        for task in &curve.tasks {
            for p in &task.points {
                push(&task.task, p);
            }
        }
    }
    table
}

/// The shown value of `points` at every one of `lookaheads`, with one
/// decimal, `-` where there is none: a curve's cells in a summary table.
pub fn shown_cells<P: Point>(points: &[P], lookaheads: &[usize]) -> Vec<String> {
    lookaheads
        .iter()
        .map(|&l| cell(point_at(points, l).and_then(Point::shown), 1))
        .collect()
}

/// One row per curve and task: `columns` head what `leading(curve, task)`
/// gives (the curve's name, the task and anything else said about it), then
/// at every one of `lookaheads` the shown value and its count, `- (0)`
/// without records.
pub fn task_table<K, P: Point>(
    curves: &[Curve<K, P>],
    lookaheads: &[usize],
    columns: Vec<String>,
    leading: impl Fn(&Curve<K, P>, &TaskCurve<P>) -> Vec<String>,
) -> Table {
    let mut header = columns;
    header.extend(lookaheads.iter().map(|l| format!("L={l} ({})", P::COUNTED)));
    let mut table = Table::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
    for curve in curves {
        for task in &curve.tasks {
            let mut row = leading(curve, task);
            row.extend(lookaheads.iter().map(|&l| {
                let p = point_at(&task.points, l);
                format!(
                    "{} ({})",
                    cell(p.and_then(Point::shown), 1),
                    p.map_or(0, Point::count)
                )
            }));
            table.push(row);
        }
    }
    table
}

/// The evaluated cache's encoder as titles name it, flagged when it is not
/// a pretrained encoder: `pixels (not pretrained), 2x4x4`.
pub fn encoder_label<C, F, M>(result: &DiagnosticResult<C, F, M>) -> String {
    if result.pretrained {
        format!("{}, {}", result.encoder, result.tokens)
    } else {
        format!("{} (not pretrained), {}", result.encoder, result.tokens)
    }
}

/// A diagnostic's Markdown page: `title`, the encoder and `prose` (what was
/// measured and how to read it), then each table under its heading.
pub fn markdown<C, F, M>(
    result: &DiagnosticResult<C, F, M>,
    title: &str,
    prose: &str,
    sections: &[(&str, Table)],
) -> String {
    let tables: Vec<String> = sections
        .iter()
        .map(|(heading, table)| format!("## {heading}\n\n{}", table.to_markdown()))
        .collect();
    format!(
        "# {title}\n\nEncoder: {}. {prose}\n\n{}",
        encoder_label(result),
        tables.join("\n")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(pretrained: bool) -> DiagnosticResult<(), (), ()> {
        DiagnosticResult {
            config: (),
            models: vec![],
            encoder: if pretrained { "vjepa2" } else { "pixels" }.into(),
            pretrained,
            tokens: if pretrained { "pooled" } else { "2x4x4" }.into(),
            findings: (),
            seconds: 0.0,
        }
    }

    #[test]
    fn the_page_names_the_encoder_and_heads_each_table() {
        assert_eq!(
            encoder_label(&result(false)),
            "pixels (not pretrained), 2x4x4"
        );
        assert_eq!(encoder_label(&result(true)), "vjepa2, pooled");
        let mut t = Table::new(&["a"]);
        t.push(vec!["1".into()]);
        let md = markdown(&result(true), "T", "Prose.", &[("A", t.clone()), ("B", t)]);
        assert_eq!(
            md,
            "# T\n\nEncoder: vjepa2, pooled. Prose.\n\n## A\n\n| a |\n|---|\n| 1 |\n\n## B\n\n| a |\n|---|\n| 1 |\n"
        );
    }
}
