//! One HTML page for a folder of results: `index.html` shows every figure,
//! every episode video (MP4, as `plan --video` writes them) and every
//! Markdown page found under the folder (its tables as HTML tables), grouped
//! by subfolder in the pipeline's order (data, latents, predictors, the
//! diagnostics, planning, videos; anything else after, alphabetically), and
//! links every other result file (CSV, JSON, JSONL). The page refers to
//! the files by relative paths, so the folder can be moved or served as is.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::chart::escape;

/// What the page shows of one subfolder.
#[derive(Debug, Default, PartialEq)]
struct Section {
    figures: Vec<PathBuf>,
    videos: Vec<PathBuf>,
    tables: Vec<(PathBuf, String)>,
    files: Vec<PathBuf>,
}

/// Result files worth linking.
const LINKED: [&str; 4] = ["csv", "json", "jsonl", "txt"];

/// The files under `dir` (recursively), relative to it, sorted.
pub fn files_under(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d)? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else if let Ok(rel) = path.strip_prefix(dir) {
                out.push(rel.to_path_buf());
            }
        }
    }
    out.sort();
    Ok(out)
}

fn extension(path: &Path) -> &str {
    path.extension().and_then(|e| e.to_str()).unwrap_or("")
}

/// Groups the result files of `dir` by their folder. A figure is shown as
/// its PNG when there is one, else as its SVG. The bookkeeping and the
/// camera videos of datasets and latent caches are left out.
fn sections(dir: &Path) -> std::io::Result<Vec<(PathBuf, Section)>> {
    let files = files_under(dir)?;
    let mut sections: BTreeMap<PathBuf, Section> = BTreeMap::new();
    for rel in &files {
        let folder = rel.parent().map(Path::to_path_buf).unwrap_or_default();
        let section = sections.entry(folder).or_default();
        match extension(rel) {
            "png" => section.figures.push(rel.clone()),
            "svg" if !files.contains(&rel.with_extension("png")) => {
                section.figures.push(rel.clone())
            }
            "mp4" if !is_data_folder(rel) => section.videos.push(rel.clone()),
            "md" => section
                .tables
                .push((rel.clone(), std::fs::read_to_string(dir.join(rel))?)),
            ext if LINKED.contains(&ext) && !is_data_folder(rel) => section.files.push(rel.clone()),
            _ => {}
        }
    }
    let mut sections: Vec<(PathBuf, Section)> = sections.into_iter().collect();
    sections.retain(|(_, s)| *s != Section::default());
    sections.sort_by_key(|(folder, _)| (stage_rank(folder), folder.clone()));
    Ok(sections)
}

/// Where a folder's results come in the pipeline, by the start of its
/// first component (the names the demo and the docs use).
const STAGE_ORDER: [&str; 10] = [
    "",
    "gate",
    "data",
    "latents",
    "predictor",
    "range",
    "identify",
    "probe",
    "plan",
    "watch",
];

fn stage_rank(folder: &Path) -> usize {
    let first = folder
        .components()
        .next()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .unwrap_or_default();
    if first.is_empty() {
        return 0;
    }
    STAGE_ORDER
        .iter()
        .skip(1)
        .position(|stage| first.starts_with(stage))
        .map_or(STAGE_ORDER.len(), |k| k + 1)
}

/// Folders of the collection and encoding stages (their JSON is bookkeeping).
fn is_data_folder(rel: &Path) -> bool {
    rel.components().any(|c| {
        let c = c.as_os_str().to_string_lossy();
        c == "meta" || c == "data" || c == "episodes" || c == "videos"
    })
}

fn href(rel: &Path) -> String {
    escape(&rel.to_string_lossy())
}

/// The closed-loop results files among `files` (relative to `dir`), read
/// once for every figure that spans them; files that do not read as
/// results files are left out.
pub fn results_files(
    dir: &Path,
    files: &[PathBuf],
) -> Vec<(PathBuf, Vec<plannable_results::EpisodeRecord>)> {
    files
        .iter()
        .filter(|f| extension(f) == "jsonl")
        .filter_map(|rel| {
            let records = plannable_results::episodes::read_records(&dir.join(rel)).ok()?;
            Some((rel.clone(), records))
        })
        .collect()
}

/// Writes the figures that span the folder's results (closed-loop success
/// by offline range, [`crate::range_vs_success`]; by target lookahead,
/// [`crate::success_by_lookahead`]), then `index.html`; returns the page's
/// path.
pub fn write_report(dir: &Path, title: &str) -> std::io::Result<PathBuf> {
    let files = files_under(dir)?;
    let results = results_files(dir, &files);
    crate::range_vs_success::write(dir, &files, &results)?;
    crate::success_by_lookahead::write(dir, &results)?;
    let path = dir.join("index.html");
    plannable_core::fsutil::write_atomic(&path, index_page(dir, title)?.as_bytes())?;
    Ok(path)
}

/// The page for `dir`, titled `title`.
pub fn index_page(dir: &Path, title: &str) -> std::io::Result<String> {
    let mut html = String::new();
    let _ = writeln!(
        html,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{0}</title>\n\
         <style>body{{font-family:DejaVu Sans,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}\
         img,video{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}}\
         table{{border-collapse:collapse;margin:0.5em 0;font-size:0.9em}}th,td{{border:1px solid #ccc;padding:0.2em 0.5em;text-align:left}}\
         th{{background:#f0f0f0}}p.source{{font-size:0.8em;color:#666}}\
         h2{{border-bottom:1px solid #ccc}}</style></head><body>\n<h1>{0}</h1>",
        escape(title)
    );
    let sections = sections(dir)?;
    html.push_str(&headline(dir, &sections));
    let _ = writeln!(html, "<ul>");
    for (folder, _) in &sections {
        let name = escape(&section_name(folder));
        let _ = writeln!(html, "<li><a href=\"#{}\">{name}</a></li>", anchor(&name));
    }
    let _ = writeln!(html, "</ul>");
    for (folder, s) in &sections {
        let name = escape(&section_name(folder));
        let _ = writeln!(html, "<h2 id=\"{}\">{name}</h2>", anchor(&name));
        for f in &s.figures {
            let data: Vec<String> = figure_data(f, &s.files)
                .iter()
                .map(|d| format!("<a href=\"{0}\">{0}</a>", href(d)))
                .collect();
            let _ = writeln!(
                html,
                "<p><a href=\"{0}\"><img src=\"{0}\" alt=\"{0}\"></a>{1}</p>",
                href(f),
                if data.is_empty() {
                    String::new()
                } else {
                    format!(
                        "<br><span class=\"source\">data: {}</span>",
                        data.join(" · ")
                    )
                }
            );
        }
        for f in &s.videos {
            let _ = writeln!(
                html,
                "<p><a href=\"{0}\">{0}</a><br><video src=\"{0}\" controls preload=\"metadata\"></video></p>",
                href(f)
            );
        }
        for (f, text) in &s.tables {
            let _ = writeln!(
                html,
                "<p class=\"source\"><a href=\"{0}\">{0}</a></p>\n{1}",
                href(f),
                crate::markdown::to_html(text)
            );
        }
        if !s.files.is_empty() {
            let links: Vec<String> = s
                .files
                .iter()
                .map(|f| format!("<a href=\"{0}\">{0}</a>", href(f)))
                .collect();
            let _ = writeln!(html, "<p>Files: {}</p>", links.join(" · "));
        }
    }
    html.push_str("</body></html>\n");
    Ok(html)
}

/// The data behind a figure: the CSV of the same name beside it, else every
/// CSV of its folder.
fn figure_data<'a>(figure: &Path, files: &'a [PathBuf]) -> Vec<&'a PathBuf> {
    let csvs: Vec<&PathBuf> = files.iter().filter(|f| extension(f) == "csv").collect();
    let same: Vec<&PathBuf> = csvs
        .iter()
        .copied()
        .filter(|c| c.with_extension("") == figure.with_extension(""))
        .collect();
    if same.is_empty() {
        csvs
    } else {
        same
    }
}

/// The numbers a reader came for, first: the pooled (`all`) success of
/// every condition of every `plannable summary` JSON under the folder, with
/// its Wilson interval, named by the summary's short names (the hash in the
/// tooltip). Empty when there is none.
fn headline(dir: &Path, sections: &[(PathBuf, Section)]) -> String {
    let mut rows = String::new();
    for rel in sections
        .iter()
        .flat_map(|(_, s)| &s.files)
        .filter(|f| f.to_string_lossy().ends_with("summary.json"))
    {
        let Ok(text) = std::fs::read_to_string(dir.join(rel)) else {
            continue;
        };
        let Ok(summary) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        let pooled = summary["rows"].as_array().into_iter().flatten();
        for row in pooled.filter(|r| r["scope"] == "all") {
            let hash = row["condition"].as_str().unwrap_or_default();
            let name = summary["names"][hash].as_str().unwrap_or(hash);
            let s = &row["success"];
            let pct = |key: &str| 100.0 * s[key].as_f64().unwrap_or(f64::NAN);
            let _ = writeln!(
                rows,
                "<tr><td title=\"{hash}\">{name}</td><td>{}/{}</td><td>{:.1}</td><td>[{:.1}, {:.1}]</td><td><a href=\"{file}\">{file}</a></td></tr>",
                s["successes"],
                s["episodes"],
                pct("rate"),
                pct("lower"),
                pct("upper"),
                hash = escape(hash),
                name = escape(name),
                file = href(rel)
            );
        }
    }
    if rows.is_empty() {
        return String::new();
    }
    format!(
        "<h2 id=\"headline\">Closed-loop success</h2>\n<table>\n<tr><th>condition</th><th>solved</th><th>success %</th><th>Wilson 95%</th><th>summary</th></tr>\n{rows}</table>\n"
    )
}

/// An element id for a section name (no spaces).
fn anchor(name: &str) -> String {
    name.replace(' ', "-")
}

fn section_name(folder: &Path) -> String {
    if folder.as_os_str().is_empty() {
        "top level".into()
    } else {
        folder.to_string_lossy().into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shows_figures_and_tables_and_links_results() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir_all(d.join("range")).unwrap();
        std::fs::create_dir_all(d.join("dataset/meta")).unwrap();
        std::fs::write(d.join("range/curve.svg"), "<svg/>").unwrap();
        std::fs::write(d.join("range/curve.png"), "png").unwrap();
        std::fs::write(d.join("range/only.svg"), "<svg/>").unwrap();
        std::fs::write(d.join("range/range.md"), "| a <b> |\n").unwrap();
        std::fs::write(d.join("range/range.csv"), "a\n").unwrap();
        std::fs::write(d.join("dataset/meta/info.json"), "{}").unwrap();
        std::fs::create_dir_all(d.join("dataset/videos/chunk-000")).unwrap();
        std::fs::write(d.join("dataset/videos/chunk-000/file-000.mp4"), "").unwrap();
        std::fs::create_dir_all(d.join("watch")).unwrap();
        std::fs::write(d.join("watch/reach-e0.mp4"), "").unwrap();
        std::fs::write(d.join("watch/.reach-e1.mp4.partial"), "").unwrap();
        std::fs::write(d.join("a.json"), "{}").unwrap();
        std::fs::write(d.join("z.md"), "z").unwrap();
        let page = index_page(d, "Demo").unwrap();
        assert!(page.contains("<img src=\"range/curve.png\""));
        assert!(
            !page.contains("<img src=\"range/curve.svg\""),
            "PNG preferred"
        );
        assert!(page.contains("<img src=\"range/only.svg\""));
        assert!(
            page.contains("<table>\n<tr><th>a &lt;b&gt;</th></tr>\n</table>"),
            "tables as HTML, escaped"
        );
        assert!(page.contains("<video src=\"watch/reach-e0.mp4\" controls"));
        assert_eq!(page.matches("<video").count(), 1, "{page}");
        assert!(page.contains("href=\"range/range.csv\""));
        assert!(
            page.contains("<img src=\"range/curve.png\" alt=\"range/curve.png\"></a><br><span class=\"source\">data: <a href=\"range/range.csv\">"),
            "a figure links its data: {page}"
        );
        assert!(
            !page.contains("info.json"),
            "dataset bookkeeping is not linked"
        );
        assert!(!page.contains("id=\"dataset/meta\""));
        assert_eq!(
            page.matches("id=\"top-level\"").count(),
            1,
            "one section per folder"
        );
        // The headline: the pooled row of each summary's condition, by name.
        std::fs::create_dir_all(d.join("plan")).unwrap();
        let summary = serde_json::json!({
            "names": {"abc": "sim subgoal L=5 K=5"},
            "rows": [
                {"condition": "abc", "scope": "reach", "success": {"successes": 1, "episodes": 2, "rate": 0.5, "lower": 0.1, "upper": 0.9}},
                {"condition": "abc", "scope": "all", "success": {"successes": 3, "episodes": 4, "rate": 0.75, "lower": 0.3, "upper": 0.95}}
            ]
        });
        std::fs::write(d.join("plan/summary.json"), summary.to_string()).unwrap();
        let page = index_page(d, "Demo").unwrap();
        assert!(page.contains("<tr><td title=\"abc\">sim subgoal L=5 K=5</td><td>3/4</td><td>75.0</td><td>[30.0, 95.0]</td><td><a href=\"plan/summary.json\">plan/summary.json</a></td></tr>"), "{page}");
        assert_eq!(page.matches("<td title=").count(), 1, "only the pooled row");
        assert!(page.find("id=\"headline\"").unwrap() < page.find("id=\"top-level\"").unwrap());
        // The pipeline's order: the top level, then range, then the videos.
        let at = |id: &str| page.find(&format!("<h2 id=\"{id}\">")).unwrap();
        assert!(
            at("top-level") < at("range") && at("range") < at("watch"),
            "{page}"
        );
    }
}
