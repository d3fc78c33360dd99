//! What every diagnostic's result folder is written with: its
//! `manifest.json`, atomic text files collected into the list of files
//! written, figures as SVG plus PNG, pretty JSON, and the cells and labels
//! its tables share.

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

/// What every diagnostic's folder holds besides its figures.
pub struct ResultFiles<'a, R: Serialize> {
    /// The `manifest.json` content.
    pub manifest: &'a serde_json::Value,
    /// The files' stem: `NAME.json`, `NAME.md`, `NAME.csv`.
    pub name: &'a str,
    /// The whole result, as `NAME.json`.
    pub result: &'a R,
    /// The tables, as `NAME.md`.
    pub markdown: String,
    /// The curves in long form, as `NAME.csv`.
    pub long: Table,
    /// The stem and table of the per-row file (windows, transitions).
    pub rows: (&'a str, Table),
}

impl<R: Serialize> ResultFiles<'_, R> {
    /// Creates `dir` and writes `manifest.json`, `NAME.json`, `NAME.md`,
    /// `NAME.csv` and the rows' CSV; returns the files written, for the
    /// figures to be added to.
    pub fn write(&self, dir: &Path) -> std::io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)?;
        let mut written = Vec::new();
        let name = self.name;
        write_text(
            dir.join("manifest.json"),
            &pretty(self.manifest),
            &mut written,
        )?;
        write_text(
            dir.join(format!("{name}.json")),
            &pretty(self.result),
            &mut written,
        )?;
        write_text(dir.join(format!("{name}.md")), &self.markdown, &mut written)?;
        write_text(
            dir.join(format!("{name}.csv")),
            &self.long.to_csv(),
            &mut written,
        )?;
        let (rows_name, rows) = &self.rows;
        write_text(
            dir.join(format!("{rows_name}.csv")),
            &rows.to_csv(),
            &mut written,
        )?;
        Ok(written)
    }
}

/// Writes `text` to `path` atomically and records it in `written`.
pub fn write_text(path: PathBuf, text: &str, written: &mut Vec<PathBuf>) -> std::io::Result<()> {
    write_atomic(&path, text.as_bytes())?;
    written.push(path);
    Ok(())
}

/// Writes `DIR/NAME.svg` and its PNG rendering, recording both in `written`.
pub fn write_figure(
    dir: &Path,
    name: &str,
    svg: &str,
    written: &mut Vec<PathBuf>,
) -> std::io::Result<()> {
    let path = dir.join(format!("{name}.svg"));
    write_text(path.clone(), svg, written)?;
    written.push(svg_to_png(&path)?);
    Ok(())
}

/// Pretty JSON with a final newline.
pub fn pretty<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("results serialise") + "\n"
}

/// A value with `digits` decimals, or `-` where there is none.
pub fn cell(value: Option<f64>, digits: usize) -> String {
    value.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

/// The encoder of a cache as titles name it, flagged when it is not a
/// pretrained encoder: `pixels (not pretrained), 2x4x4`.
pub fn encoder_label(encoder: &str, pretrained: bool, tokens: &str) -> String {
    if pretrained {
        format!("{encoder}, {tokens}")
    } else {
        format!("{encoder} (not pretrained), {tokens}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_and_labels() {
        assert_eq!(cell(Some(1.234_56), 2), "1.23");
        assert_eq!(cell(None, 2), "-");
        assert_eq!(
            encoder_label("pixels", false, "2x4x4"),
            "pixels (not pretrained), 2x4x4"
        );
        assert_eq!(encoder_label("vjepa2", true, "pooled"), "vjepa2, pooled");
    }
}
