//! How results reach disk: a diagnostic's `manifest.json`, and the files
//! every result is written as ([`ResultFiles`]): its Markdown tables, its
//! long CSV, its JSON, the per-row CSV of a diagnostic and the figures (SVG
//! plus PNG), each written atomically and listed in the files written.

use std::path::{Path, PathBuf};

use plannable_core::fsutil::{sha256_file, write_atomic};
use plannable_data::latents::LatentCache;
use serde::Serialize;

use crate::chart::svg_to_png;
use crate::table::Table;

/// The `manifest.json` of a diagnostic: the command, the plannable version,
/// the exact settings, the evaluated cache (folder, manifest and the SHA-256
/// of its index), the models measured (with their weights' hashes) and the
/// wall time.
pub fn diagnostic_manifest(
    command: &str,
    config: &impl Serialize,
    cache: &LatentCache,
    models: &impl Serialize,
    seconds: f64,
) -> std::io::Result<serde_json::Value> {
    Ok(serde_json::json!({
        "command": command,
        "plannable_version": env!("CARGO_PKG_VERSION"),
        "config": config,
        "cache": {
            "dir": cache.dir,
            "manifest": cache.manifest,
            "index_sha256": sha256_file(&cache.dir.join("index.json"))?,
        },
        "models": models,
        "seconds": seconds,
    }))
}

/// The files of one result, in `dir`: `NAME.md`, `NAME.csv` and `NAME.json`,
/// then, for a diagnostic, its `manifest.json` and per-row CSV, and any
/// figures.
pub struct ResultFiles<'a> {
    /// The folder the files go into.
    pub dir: &'a Path,
    /// The stem of the main files.
    pub name: &'a str,
    /// The `manifest.json` content (a diagnostic's; none for a summary).
    pub manifest: Option<&'a serde_json::Value>,
    /// The tables, as `NAME.md`.
    pub markdown: String,
    /// The main table in long form, as `NAME.csv`.
    pub long: Table,
    /// The whole result as JSON text, as `NAME.json`.
    pub json: String,
    /// The stem and table of the per-row file (a diagnostic's windows or
    /// transitions).
    pub rows: Option<(&'a str, Table)>,
    /// Each figure's stem and SVG, written as `STEM.svg` and `STEM.png`.
    pub figures: Vec<(&'a str, String)>,
}

impl ResultFiles<'_> {
    /// Writes `manifest.json` (if any), `NAME.md`, `NAME.csv`, `NAME.json`,
    /// the rows' CSV (if any) and the figures; returns the files written.
    pub fn write(&self) -> std::io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(self.dir)?;
        let mut written = Vec::new();
        let file = |ext: &str| self.dir.join(format!("{}.{ext}", self.name));
        if let Some(manifest) = self.manifest {
            write_text(
                self.dir.join("manifest.json"),
                &pretty(manifest),
                &mut written,
            )?;
        }
        write_text(file("md"), &self.markdown, &mut written)?;
        write_text(file("csv"), &self.long.to_csv(), &mut written)?;
        write_text(file("json"), &self.json, &mut written)?;
        if let Some((rows_name, rows)) = &self.rows {
            write_text(
                self.dir.join(format!("{rows_name}.csv")),
                &rows.to_csv(),
                &mut written,
            )?;
        }
        for (stem, svg) in &self.figures {
            let path = self.dir.join(format!("{stem}.svg"));
            write_text(path.clone(), svg, &mut written)?;
            written.push(svg_to_png(&path)?);
        }
        Ok(written)
    }
}

/// Writes `text` to `path` atomically and records it in `written`.
fn write_text(path: PathBuf, text: &str, written: &mut Vec<PathBuf>) -> std::io::Result<()> {
    write_atomic(&path, text.as_bytes())?;
    written.push(path);
    Ok(())
}

/// Pretty JSON with a final newline (a diagnostic's JSON files).
pub fn pretty<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("results serialise") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_the_files_it_lists_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let mut long = Table::new(&["a"]);
        long.push(vec!["1".into()]);
        let manifest = serde_json::json!({"command": "x"});
        let files = ResultFiles {
            dir: &dir.path().join("out"),
            name: "x",
            manifest: Some(&manifest),
            markdown: "# x\n".into(),
            long: long.clone(),
            json: "{}".into(),
            rows: Some(("rows", long)),
            figures: vec![],
        };
        let written = files.write().unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["manifest.json", "x.md", "x.csv", "x.json", "rows.csv"]
        );
        let read = |f: &str| std::fs::read_to_string(dir.path().join("out").join(f)).unwrap();
        assert_eq!(read("x.csv"), "a\n1\n");
        assert_eq!(read("x.json"), "{}");
        assert_eq!(read("manifest.json"), "{\n  \"command\": \"x\"\n}\n");
    }
}
