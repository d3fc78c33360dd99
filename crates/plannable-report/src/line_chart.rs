//! Line charts as SVG: several named series over a shared x axis (loss
//! curves now; percentile-by-lookahead curves later), with an optional
//! horizontal reference line.

use crate::chart::{escape, svg_start, PALETTE};
use std::fmt::Write;

/// One named series of (x, y) points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The legend label.
    pub label: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
    /// Draw dashed (e.g. a baseline).
    pub dashed: bool,
}

/// What the chart shows.
#[derive(Clone, Debug, PartialEq)]
pub struct LineChart {
    /// Title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Draw the y axis on a log scale (all values must be positive).
    pub log_y: bool,
}

const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;
const LEGEND_LINE: f64 = 16.0;

/// The y value as drawn (log10 on a log axis).
fn ty(log_y: bool, y: f64) -> f64 {
    if log_y {
        y.max(f64::MIN_POSITIVE).log10()
    } else {
        y
    }
}

impl LineChart {
    /// The chart as an SVG document: each series a line through its points,
    /// every point marked.
    pub fn to_svg(&self) -> String {
        self.render(true, None)
    }

    /// [`LineChart::to_svg`] with the y axis spanning `lo..=hi` (e.g. 0 to
    /// 100 for percentiles) whatever the data; linear axes only.
    pub fn to_svg_with_y(&self, lo: f64, hi: f64) -> String {
        self.render(true, Some((lo, hi)))
    }

    /// The chart as a scatter plot: the points of each series marked, not joined.
    pub fn to_scatter_svg(&self) -> String {
        self.render(false, None)
    }

    /// [`LineChart::to_scatter_svg`] with the y axis from `lo` to `hi`.
    pub fn to_scatter_svg_with_y(&self, lo: f64, hi: f64) -> String {
        self.render(false, Some((lo, hi)))
    }

    fn render(&self, lines: bool, y_range: Option<(f64, f64)>) -> String {
        let pts = || self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
        let (mut y0, mut y1) = y_range.unwrap_or_else(|| {
            pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                let y = ty(self.log_y, p.1);
                (a.min(y), b.max(y))
            })
        });
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            y1 = y0 + 1.0;
        }
        let legend = LEGEND_LINE * self.series.len() as f64;
        let height = H + legend;
        let px = |x: f64| LEFT + (W - LEFT - RIGHT) * (x - x0) / (x1 - x0);
        let py = |y: f64| TOP + (H - TOP - BOTTOM) * (1.0 - (ty(self.log_y, y) - y0) / (y1 - y0));
        let mut svg = svg_start(W, height, &self.title, (LEFT, 22.0));
        for t in y_ticks(y0, y1, self.log_y) {
            let value = if self.log_y { 10f64.powf(t) } else { t };
            let y = TOP + (H - TOP - BOTTOM) * (1.0 - (t - y0) / (y1 - y0));
            let _ = writeln!(
                svg,
                r##"<line x1="{LEFT}" x2="{:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.0}" y="{:.1}" text-anchor="end">{}</text>"##,
                W - RIGHT,
                LEFT - 6.0,
                y + 4.0,
                format_tick(value)
            );
        }
        for xt in self.x_ticks(x0, x1) {
            let _ = writeln!(
                svg,
                r#"<text x="{:.1}" y="{:.0}" text-anchor="middle">{}</text>"#,
                px(xt),
                H - BOTTOM + 16.0,
                format_tick(xt)
            );
        }
        let _ = writeln!(
            svg,
            r#"<text x="{:.0}" y="{:.0}" text-anchor="middle">{}</text>"#,
            (LEFT + W - RIGHT) / 2.0,
            H - BOTTOM + 34.0,
            escape(&self.x_label)
        );
        let _ = writeln!(
            svg,
            r#"<text transform="translate(16 {:.0}) rotate(-90)" text-anchor="middle">{}</text>"#,
            (TOP + H - BOTTOM) / 2.0,
            escape(&self.y_label)
        );
        for (i, s) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let dash = if s.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let path: Vec<String> = s
                .points
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    format!(
                        "{}{:.1} {:.1}",
                        if k == 0 { 'M' } else { 'L' },
                        px(p.0),
                        py(p.1)
                    )
                })
                .collect();
            if lines {
                let _ = writeln!(
                    svg,
                    r#"<path d="{}" fill="none" stroke="{colour}" stroke-width="2"{dash}><title>{}</title></path>"#,
                    path.join(""),
                    escape(&s.label)
                );
            }
            for p in &s.points {
                let _ = writeln!(
                    svg,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{colour}"/>"#,
                    px(p.0),
                    py(p.1)
                );
            }
            let ly = H + LEGEND_LINE * i as f64;
            let _ = writeln!(
                svg,
                r#"<line x1="{LEFT}" x2="{:.0}" y1="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="2"{dash}/><text x="{:.0}" y="{:.1}">{}</text>"#,
                LEFT + 24.0,
                ly - 4.0,
                ly - 4.0,
                LEFT + 30.0,
                ly,
                escape(&s.label)
            );
        }
        svg.push_str("</svg>\n");
        svg
    }
}

impl LineChart {
    /// The data's own x values when there are few (lookaheads, epochs),
    /// else five evenly spaced ticks.
    fn x_ticks(&self, x0: f64, x1: f64) -> Vec<f64> {
        let mut xs: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        if (1..=12).contains(&xs.len()) {
            xs
        } else {
            (0..=4)
                .map(|i| x0 + (x1 - x0) * f64::from(i) / 4.0)
                .collect()
        }
    }
}

/// Y ticks on round values (1, 2 or 5 times a power of ten apart, four to
/// seven of them) inside `y0..=y1`; on a log axis, five evenly spaced exponents.
fn y_ticks(y0: f64, y1: f64, log_y: bool) -> Vec<f64> {
    if log_y {
        return (0..=4)
            .map(|i| y0 + (y1 - y0) * f64::from(i) / 4.0)
            .collect();
    }
    let raw = (y1 - y0) / 4.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw / 1.5)
        .unwrap_or(10.0 * magnitude);
    let first = (y0 / step).ceil() as i64;
    let last = (y1 / step + 1e-9).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn format_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1000.0 || v.abs() < 0.01 {
        format!("{v:.1e}")
    } else {
        format!("{}", (v * 1000.0).round() / 1000.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y_ticks_are_round_numbers_inside_the_range() {
        assert_eq!(
            y_ticks(0.0, 100.0, false),
            vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]
        );
        assert_eq!(
            y_ticks(0.13, 0.97, false),
            vec![0.2, 0.4, 0.6000000000000001, 0.8]
        );
    }

    #[test]
    fn one_path_and_legend_entry_per_series() {
        let chart = LineChart {
            title: "loss <curve>".into(),
            x_label: "epoch".into(),
            y_label: "loss".into(),
            series: vec![
                Series {
                    label: "train".into(),
                    points: vec![(1.0, 2.0), (2.0, 1.0), (3.0, 0.5)],
                    dashed: false,
                },
                Series {
                    label: "no motion".into(),
                    points: vec![(1.0, 0.8), (3.0, 0.8)],
                    dashed: true,
                },
            ],
            log_y: true,
        };
        let svg = chart.to_svg();
        assert_eq!(svg.matches("<path").count(), 2);
        assert_eq!(
            svg.matches("stroke-dasharray").count(),
            2,
            "path and legend of the dashed series"
        );
        assert!(svg.contains("loss &lt;curve&gt;"));
        assert!(
            svg.contains("M70.0 "),
            "the first point sits on the left edge"
        );
        assert_eq!(svg.matches("<circle").count(), 5, "every point marked");
        assert!(
            svg.contains(">1</text>") && svg.contains(">3</text>"),
            "x ticks at the data"
        );
        let scatter = chart.to_scatter_svg();
        assert_eq!(scatter.matches("<path").count(), 0);
        assert_eq!(scatter.matches("<circle").count(), 5);
    }
}
