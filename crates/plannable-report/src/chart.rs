//! Figures as SVG: a grouped bar chart of success per task with Wilson 95%
//! error bars, one bar colour per condition, readable without the table.

use crate::summary::Summary;
use std::fmt::Write;

/// Colour-blind-safe palette (Okabe-Ito), one per condition.
pub(crate) const PALETTE: [&str; 6] = [
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00",
];

const MARGIN_LEFT: f64 = 60.0;
const MARGIN_TOP: f64 = 40.0;
const PLOT_HEIGHT: f64 = 260.0;
const LABEL_SPACE: f64 = 110.0;
const LEGEND_LINE: f64 = 18.0;
const BAR_WIDTH: f64 = 18.0;
const GROUP_GAP: f64 = 14.0;
/// Wide enough for the title and the legend.
const MIN_WIDTH: f64 = 620.0;

/// `s` escaped for SVG text.
pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The opening of an SVG figure of `width` x `height` pixels: the document
/// element, a white background and the bold `title` at `at` (x, y).
pub(crate) fn svg_start(width: f64, height: f64, title: &str, at: (f64, f64)) -> String {
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="DejaVu Sans, Arial, sans-serif" font-size="11">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        svg,
        r#"<text x="{:.0}" y="{:.0}" font-size="13" font-weight="bold">{}</text>"#,
        at.0,
        at.1,
        escape(title)
    );
    svg
}

/// The success-per-task bar chart of a summary: per-task rows and the pooled
/// row (`all`), every condition side by side, with Wilson error bars.
pub fn success_chart(summary: &Summary, title: &str) -> String {
    let conditions: Vec<&String> = {
        let mut seen = Vec::new();
        for r in &summary.rows {
            if !seen.contains(&&r.condition) {
                seen.push(&r.condition);
            }
        }
        seen
    };
    let mut scopes: Vec<&str> = Vec::new();
    for r in &summary.rows {
        if !r.scope.starts_with("group:") && !scopes.contains(&r.scope.as_str()) {
            scopes.push(&r.scope);
        }
    }
    // The pooled bar last.
    scopes.sort_by_key(|s| *s == "all");
    let group_width = conditions.len() as f64 * BAR_WIDTH + GROUP_GAP;
    let width = (MARGIN_LEFT + scopes.len() as f64 * group_width + 20.0).max(MIN_WIDTH);
    let height = MARGIN_TOP + PLOT_HEIGHT + LABEL_SPACE + LEGEND_LINE * conditions.len() as f64;
    let y = |rate: f64| MARGIN_TOP + PLOT_HEIGHT * (1.0 - rate);
    let mut svg = svg_start(width, height, title, (MARGIN_LEFT, 20.0));
    for tick in 0..=5 {
        let rate = f64::from(tick) / 5.0;
        let _ = writeln!(
            svg,
            r##"<line x1="{MARGIN_LEFT}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/><text x="{:.0}" y="{:.1}" text-anchor="end">{:.0}%</text>"##,
            width - 20.0,
            y(rate),
            y(rate),
            MARGIN_LEFT - 6.0,
            y(rate) + 4.0,
            100.0 * rate
        );
    }
    let _ = writeln!(
        svg,
        r#"<text transform="translate(16 {:.0}) rotate(-90)" text-anchor="middle">success (Wilson 95%)</text>"#,
        MARGIN_TOP + PLOT_HEIGHT / 2.0
    );
    for (gi, scope) in scopes.iter().enumerate() {
        let gx = MARGIN_LEFT + gi as f64 * group_width + GROUP_GAP / 2.0;
        for (ci, cond) in conditions.iter().enumerate() {
            let Some(row) = summary
                .rows
                .iter()
                .find(|r| r.scope == *scope && r.condition == **cond)
            else {
                continue;
            };
            let s = &row.success;
            let x = gx + ci as f64 * BAR_WIDTH;
            let colour = PALETTE[ci % PALETTE.len()];
            let _ = writeln!(
                svg,
                r#"<rect x="{x:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{colour}"><title>{} {}: {}/{}</title></rect>"#,
                y(s.rate),
                BAR_WIDTH - 2.0,
                PLOT_HEIGHT * s.rate,
                escape(scope),
                cond,
                s.successes,
                s.episodes
            );
            let cx = x + (BAR_WIDTH - 2.0) / 2.0;
            let _ = writeln!(
                svg,
                r#"<path d="M{cx:.1} {:.1}V{:.1}M{:.1} {:.1}h6M{:.1} {:.1}h6" stroke="black" stroke-width="1"/>"#,
                y(s.upper),
                y(s.lower),
                cx - 3.0,
                y(s.upper),
                cx - 3.0,
                y(s.lower)
            );
        }
        let lx = gx + conditions.len() as f64 * BAR_WIDTH / 2.0;
        let ly = MARGIN_TOP + PLOT_HEIGHT + 10.0;
        let _ = writeln!(
            svg,
            r#"<text transform="translate({lx:.1} {ly:.1}) rotate(45)">{}</text>"#,
            escape(scope)
        );
    }
    for (ci, cond) in conditions.iter().enumerate() {
        let ly = MARGIN_TOP + PLOT_HEIGHT + LABEL_SPACE + LEGEND_LINE * ci as f64;
        // The short readable name; the Markdown legend has the full description.
        let label = match summary.names.get(*cond) {
            Some(name) => name.clone(),
            None => summary
                .conditions
                .get(*cond)
                .map(describe_condition)
                .unwrap_or_default(),
        };
        let _ = writeln!(
            svg,
            r#"<rect x="{MARGIN_LEFT}" y="{:.1}" width="12" height="12" fill="{}"/><text x="{:.0}" y="{:.1}">{} {}</text>"#,
            ly - 10.0,
            PALETTE[ci % PALETTE.len()],
            MARGIN_LEFT + 18.0,
            ly,
            cond,
            escape(&label)
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// A short description of a condition's settings for a legend; a learned
/// critic is named with its encoder, tokens, predictor kind and feedback.
pub fn describe_condition(settings: &serde_json::Value) -> String {
    let critic = match settings["critic"].as_str().unwrap_or("?") {
        "model" => {
            let (wm, lp) = (&settings["world_model"], &settings["model_loop"]);
            let feedback = match (lp["feedback"].as_str(), lp["observe_every"].as_u64()) {
                (Some("mpc"), Some(n)) if n > 1 => format!("observe every {n}"),
                (Some(f), _) => f.to_string(),
                _ => "?".into(),
            };
            format!(
                "model ({} {}, {} predictor, {feedback})",
                wm["encoder"].as_str().unwrap_or("?"),
                wm["tokens"].as_str().unwrap_or("?"),
                wm["predictor"]["kind"].as_str().unwrap_or("?"),
            )
        }
        other => other.to_string(),
    };
    let target = match settings["target"]["kind"].as_str() {
        Some("subgoal") => format!("subgoal L={}", settings["target"]["lookahead"]),
        Some("goal") => format!(
            "goal ({} reset)",
            settings["target"]["reset"].as_str().unwrap_or("?")
        ),
        _ => "?".into(),
    };
    let budget = settings["budget"].as_str().unwrap_or("?");
    let controller = &settings["controller"];
    match controller["kind"].as_str() {
        Some(kind) => format!(
            "critic {critic}, {target}, {} {budget} of {} at temperature {}",
            if kind == "select" {
                "selecting among"
            } else {
                ""
            },
            controller["policy"]["source"].as_str().unwrap_or("?"),
            controller["temperature"]
        )
        .replace(",  ", ", "),
        None => format!("critic {critic}, {target}, CEM {budget}"),
    }
}

/// Renders an SVG file to PNG beside it with `rsvg-convert` (Debian package
/// `librsvg2-bin`, installed by `make setup`); returns the PNG's path.
pub fn svg_to_png(svg: &std::path::Path) -> std::io::Result<std::path::PathBuf> {
    let png = svg.with_extension("png");
    let out = std::process::Command::new("rsvg-convert")
        .args(["--zoom", "2", "--background-color", "white", "-o"])
        .arg(&png)
        .arg(svg)
        .output()
        .map_err(|e| {
            std::io::Error::new(
                e.kind(),
                format!(
                    "cannot run rsvg-convert to write {} ({e}); install librsvg2-bin (make setup)",
                    png.display()
                ),
            )
        })?;
    if !out.status.success() {
        return Err(std::io::Error::other(format!(
            "rsvg-convert failed on {}: {}",
            svg.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::summarise;
    use crate::summary::tests::record;

    #[test]
    fn learned_critics_are_described_by_encoder_predictor_and_feedback() {
        let settings = serde_json::json!({
            "critic": "model", "budget": "100x5x3",
            "target": {"kind": "subgoal", "lookahead": 5},
            "world_model": {"encoder": "pixels", "tokens": "pooled", "predictor": {"kind": "random-init"}},
            "model_loop": {"feedback": "mpc", "observe_every": 5},
        });
        assert_eq!(
            describe_condition(&settings),
            "critic model (pixels pooled, random-init predictor, observe every 5), subgoal L=5, CEM 100x5x3"
        );
        let sim = serde_json::json!({"critic": "sim", "budget": "100x5x3", "target": {"kind": "goal", "reset": "other"}});
        assert_eq!(
            describe_condition(&sim),
            "critic sim, goal (other reset), CEM 100x5x3"
        );
    }

    #[test]
    fn one_bar_and_error_bar_per_task_and_condition_plus_pooled() {
        let records = vec![
            record("a", "reach", 0, true, false),
            record("a", "push", 0, false, false),
            record("b", "reach", 0, true, false),
        ];
        let svg = success_chart(&summarise(&records), "success <per task>");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // a: reach, push, all; b: reach, all.
        assert_eq!(svg.matches("<title>").count(), 5);
        assert_eq!(svg.matches("<path").count(), 5);
        assert!(svg.contains("success &lt;per task&gt;"));
        assert!(
            svg.find(">reach<").unwrap() < svg.find(">all<").unwrap(),
            "pooled bar last"
        );
    }
}
