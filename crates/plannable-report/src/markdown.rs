//! The Markdown that plannable writes, as HTML: headings, paragraphs,
//! bullet lists and pipe tables (the first row the header, the `|---|` row
//! dropped), with `code` spans. Only that subset: the result pages are
//! generated, not written by hand. Every piece of text is escaped.

use crate::chart::escape;
use std::fmt::Write;

/// `text` (plannable's Markdown) as an HTML fragment; `# ` headings become
/// `<h3>`, deeper ones `<h4>`, so the fragment sits under a page's `<h2>`.
pub fn to_html(text: &str) -> String {
    let mut html = String::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim_end();
        if line.trim().is_empty() {
            i += 1;
        } else if let Some(heading) = line.strip_prefix("# ") {
            let _ = writeln!(html, "<h3>{}</h3>", inline(heading));
            i += 1;
        } else if line.starts_with("##") {
            let _ = writeln!(
                html,
                "<h4>{}</h4>",
                inline(line.trim_start_matches('#').trim())
            );
            i += 1;
        } else if line.starts_with('|') {
            let end = run_end(&lines, i, |l| l.starts_with('|'));
            table(&mut html, &lines[i..end]);
            i = end;
        } else if line.starts_with("- ") {
            let end = run_end(&lines, i, |l| l.starts_with("- "));
            html.push_str("<ul>\n");
            for item in &lines[i..end] {
                let _ = writeln!(html, "<li>{}</li>", inline(&item[2..]));
            }
            html.push_str("</ul>\n");
            i = end;
        } else {
            let end = run_end(&lines, i, |l| {
                !l.trim().is_empty() && !l.starts_with(['#', '|']) && !l.starts_with("- ")
            });
            let text: Vec<&str> = lines[i..end].iter().map(|l| l.trim()).collect();
            let _ = writeln!(html, "<p>{}</p>", inline(&text.join(" ")));
            i = end;
        }
    }
    html
}

/// The index after the run of lines from `start` that satisfy `keep`.
fn run_end(lines: &[&str], start: usize, keep: impl Fn(&str) -> bool) -> usize {
    start + lines[start..].iter().take_while(|l| keep(l)).count()
}

/// A pipe table: the first row is the header, a `|---|` row is dropped.
fn table(html: &mut String, rows: &[&str]) {
    html.push_str("<table>\n");
    for (k, row) in rows.iter().enumerate() {
        let cells = cells(row);
        if cells
            .iter()
            .all(|c| !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':')))
        {
            continue;
        }
        let tag = if k == 0 { "th" } else { "td" };
        html.push_str("<tr>");
        for cell in cells {
            let _ = write!(html, "<{tag}>{}</{tag}>", inline(cell));
        }
        html.push_str("</tr>\n");
    }
    html.push_str("</table>\n");
}

/// The cells of `| a | b |`, trimmed.
fn cells(row: &str) -> Vec<&str> {
    let inner = row.trim().trim_start_matches('|').trim_end_matches('|');
    inner.split('|').map(str::trim).collect()
}

/// Escaped text with `code` spans.
fn inline(text: &str) -> String {
    let mut out = String::new();
    for (k, piece) in text.split('`').enumerate() {
        if k % 2 == 1 {
            let _ = write!(out, "<code>{}</code>", escape(piece));
        } else {
            out.push_str(&escape(piece));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_headings_lists_and_paragraphs_become_html() {
        let md = "# Plannable range\n\nEncoder: `thumbnail` <not pretrained>,\npooled.\n\n\
                  ## Range\n\n| model | L=1 |\n|---|---:|\n| trained | 14.8 |\n| a<b | 1 |\n\n\
                  Conditions:\n- 365537707342 (sim): critic sim\n- ff95 (model)\n";
        let html = to_html(md);
        assert_eq!(
            html,
            "<h3>Plannable range</h3>\n\
             <p>Encoder: <code>thumbnail</code> &lt;not pretrained&gt;, pooled.</p>\n\
             <h4>Range</h4>\n\
             <table>\n<tr><th>model</th><th>L=1</th></tr>\n<tr><td>trained</td><td>14.8</td></tr>\n\
             <tr><td>a&lt;b</td><td>1</td></tr>\n</table>\n\
             <p>Conditions:</p>\n\
             <ul>\n<li>365537707342 (sim): critic sim</li>\n<li>ff95 (model)</li>\n</ul>\n"
        );
    }
}
