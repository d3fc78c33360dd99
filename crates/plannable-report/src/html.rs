//! One HTML page for a folder of results: `index.html` shows every figure,
//! every episode video (MP4, as `plan --video` writes them) and every
//! Markdown table found under the folder, grouped by subfolder, and links
//! every other result file (CSV, JSON, JSONL). The page refers to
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
fn files_under(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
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
    Ok(sections)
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

/// The page for `dir`, titled `title`.
pub fn index_page(dir: &Path, title: &str) -> std::io::Result<String> {
    let mut html = String::new();
    let _ = writeln!(
        html,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{0}</title>\n\
         <style>body{{font-family:DejaVu Sans,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}\
         img,video{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}}pre{{background:#f6f6f6;padding:0.8em;overflow-x:auto}}\
         h2{{border-bottom:1px solid #ccc}}</style></head><body>\n<h1>{0}</h1>",
        escape(title)
    );
    let sections = sections(dir)?;
    let _ = writeln!(html, "<ul>");
    for (folder, _) in &sections {
        let name = section_name(folder);
        let _ = writeln!(html, "<li><a href=\"#{0}\">{0}</a></li>", escape(&name));
    }
    let _ = writeln!(html, "</ul>");
    for (folder, s) in &sections {
        let name = section_name(folder);
        let _ = writeln!(html, "<h2 id=\"{0}\">{0}</h2>", escape(&name));
        for f in &s.figures {
            let _ = writeln!(
                html,
                "<p><a href=\"{0}\"><img src=\"{0}\" alt=\"{0}\"></a></p>",
                href(f)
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
                "<p><a href=\"{}\">{}</a></p>\n<pre>{}</pre>",
                href(f),
                href(f),
                escape(text)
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

fn section_name(folder: &Path) -> String {
    if folder.as_os_str().is_empty() {
        ".".into()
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
        assert!(page.contains("| a &lt;b&gt; |"), "tables escaped");
        assert!(page.contains("<video src=\"watch/reach-e0.mp4\" controls"));
        assert_eq!(page.matches("<video").count(), 1, "{page}");
        assert!(page.contains("href=\"range/range.csv\""));
        assert!(
            !page.contains("info.json"),
            "dataset bookkeeping is not linked"
        );
        assert!(!page.contains("id=\"dataset/meta\""));
        assert_eq!(
            page.matches("id=\".\"").count(),
            1,
            "one section per folder"
        );
    }
}
