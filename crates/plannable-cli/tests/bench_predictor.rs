//! `plannable bench predictor --quick`: every case of the table is measured
//! on both sides (Rust and the PyTorch reference) with finite positive times,
//! and the reference is checked against the Rust rollout. No speed targets.

mod common;

use common::{plannable, refused, stderr};

/// The numeric cells of a Markdown table row (every cell after the first).
fn numbers(row: &str) -> Vec<f64> {
    row.trim_matches('|')
        .split('|')
        .skip(1)
        .map(|cell| {
            cell.trim()
                .parse::<f64>()
                .unwrap_or_else(|e| panic!("`{cell}` in `{row}`: {e}"))
        })
        .collect()
}

#[test]
fn the_quick_benchmark_fills_every_row_on_both_sides() {
    let out = plannable()
        .args(["bench", "predictor", "--quick", "--threads", "1"])
        .args(["--precision", "fp32,bf16"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", stderr(&out));
    let rows = |latents: &str| -> Vec<Vec<f64>> {
        stdout
            .lines()
            .filter(|l| l.starts_with(&format!("| {latents} |")))
            .map(numbers)
            .collect()
    };
    for latents in ["pooled (1 x 1024)", "32 tokens x 1024"] {
        let rows = rows(latents);
        // Decisions at K = 5 and 30 (K, GFLOP, PyTorch re-running ms,
        // PyTorch KV-cached ms and GFLOP/s, then per Rust precision ms,
        // GFLOP/s and the ratios to both references), then the training
        // step (Rust ms and samples/s, PyTorch ms and samples/s, ratio).
        assert_eq!(rows.len(), 3, "{latents}:\n{stdout}");
        assert_eq!((rows[0][0], rows[1][0]), (5.0, 30.0), "{stdout}");
        assert_eq!((rows[0].len(), rows[2].len()), (5 + 2 * 4, 5), "{stdout}");
        for value in rows.iter().flatten() {
            assert!(value.is_finite() && *value > 0.0, "{latents}:\n{stdout}");
        }
    }
    let checks: Vec<&str> = stdout.lines().filter(|l| l.starts_with("- ")).collect();
    assert_eq!(checks.len(), 2, "{stdout}");
    for check in checks {
        let gap: f64 = check[2..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(gap < 1e-3, "the reference is not the same model: {check}");
    }
}

#[test]
fn zero_threads_is_a_usage_error() {
    let line = refused(plannable().args(["bench", "predictor", "--quick", "--threads", "0"]));
    assert!(line.contains("--threads") && line.contains("'0'"), "{line}");
}
