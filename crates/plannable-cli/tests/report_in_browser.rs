//! `plannable report` in a real browser: the index.html of a small results
//! folder (a closed-loop run, its summary with figures) opened in Debian's
//! headless Chromium through the DevTools protocol
//! (tests/browser_check.py): it loads, every image loads, no console or
//! log errors, tables are HTML tables and the page opens with the
//! headline results.

mod common;

use common::{ok, plannable, tiny_plan};
use std::path::Path;

#[test]
fn the_report_renders_in_headless_chromium_with_every_image_and_no_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    ok(&mut tiny_plan(
        &[],
        "reach",
        &["--episodes", "2", "--max-steps", "60"],
        &out.join("plan/sim.jsonl"),
    ));
    ok(plannable()
        .arg("summary")
        .arg(out.join("plan/sim.jsonl"))
        .arg("--plot")
        .arg("--out")
        .arg(out.join("plan/summary")));
    ok(plannable()
        .arg("report")
        .arg(&out)
        .args(["--title", "browser check"]));
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser_check.py");
    let checked = std::process::Command::new(&python)
        .arg(&script)
        .arg(out.join("index.html"))
        .output()
        .unwrap();
    assert!(
        checked.status.success(),
        "the browser check failed (chromium-headless-shell and the virtualenv come from scripts/setup.sh): {}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let page: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(page["loaded"], true, "{page}");
    assert_eq!(page["errors"], serde_json::json!([]), "{page}");
    assert_eq!(page["broken"], serde_json::json!([]), "{page}");
    assert!(
        page["images"].as_u64().unwrap() >= 2,
        "the summary's figures: {page}"
    );
    assert!(page["tables"].as_u64().unwrap() >= 2, "{page}");
    assert_eq!(
        page["pre"], 0,
        "no table shown as preformatted text: {page}"
    );
    assert_eq!(page["title"], "browser check");
    assert_eq!(page["headings"][0], "Closed-loop success", "{page}");
}
