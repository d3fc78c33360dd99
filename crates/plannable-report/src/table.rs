//! A table of strings that renders as Markdown and CSV.

use serde::Serialize;

/// Rows of cells under a header.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows, each as long as the header.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(header: &[&str]) -> Table {
        Table {
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row (panics if its length differs from the header's).
    pub fn push(&mut self, row: Vec<String>) {
        assert_eq!(row.len(), self.header.len(), "row width");
        self.rows.push(row);
    }

    /// GitHub-flavoured Markdown.
    pub fn to_markdown(&self) -> String {
        let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
        let mut out = line(&self.header);
        out.push_str(&format!("|{}\n", "---|".repeat(self.header.len())));
        for r in &self.rows {
            out.push_str(&line(r));
        }
        out
    }

    /// RFC 4180 CSV (cells with commas, quotes or newlines quoted).
    pub fn to_csv(&self) -> String {
        let cell = |c: &String| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        };
        let line = |cells: &[String]| cells.iter().map(cell).collect::<Vec<_>>().join(",") + "\n";
        let mut out = line(&self.header);
        for r in &self.rows {
            out.push_str(&line(r));
        }
        out
    }
}

/// A rate as a percentage with one decimal, e.g. `62.5`.
/// Writes a figure and its data beside each other in `dir`: `STEM.svg` (and
/// its PNG), `STEM.md` (a heading, an introduction, the table) and
/// `STEM.csv`.
pub fn write_figure_and_table(
    dir: &std::path::Path,
    stem: &str,
    svg: &str,
    heading: &str,
    intro: &str,
    table: &Table,
) -> std::io::Result<()> {
    use plannable_core::fsutil::write_atomic;
    let svg_path = dir.join(format!("{stem}.svg"));
    write_atomic(&svg_path, svg.as_bytes())?;
    crate::chart::svg_to_png(&svg_path)?;
    let md = format!("# {heading}\n\n{intro}\n\n{}", table.to_markdown());
    write_atomic(&dir.join(format!("{stem}.md")), md.as_bytes())?;
    write_atomic(&dir.join(format!("{stem}.csv")), table.to_csv().as_bytes())
}

pub fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_markdown_and_quoted_csv() {
        let mut t = Table::new(&["task", "note"]);
        t.push(vec!["reach".into(), "a, \"b\"".into()]);
        assert_eq!(
            t.to_markdown(),
            "| task | note |\n|---|---|\n| reach | a, \"b\" |\n"
        );
        assert_eq!(t.to_csv(), "task,note\nreach,\"a, \"\"b\"\"\"\n");
        assert_eq!(pct(0.625), "62.5");
    }
}
