//! Starting a module of the project's Python (`python -m NAME`) with the
//! checkout's `python/` folder first on `PYTHONPATH`: the Meta-World
//! worker, the weight converter and the benchmarks' reference sides all
//! start this way.

use std::path::Path;
use std::process::Command;

/// `python -m module`, with `first_on_path` (if any) put before the
/// inherited `PYTHONPATH`.
pub fn module_command(python: &Path, module: &str, first_on_path: Option<&Path>) -> Command {
    let mut cmd = Command::new(python);
    cmd.arg("-m").arg(module);
    if let Some(path) = first_on_path {
        let mut paths = vec![path.to_path_buf()];
        if let Some(existing) = std::env::var_os("PYTHONPATH") {
            paths.extend(std::env::split_paths(&existing));
        }
        cmd.env(
            "PYTHONPATH",
            std::env::join_paths(paths).expect("paths without separators"),
        );
    }
    cmd
}
