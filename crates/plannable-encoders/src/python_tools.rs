//! Running plannable's Python tools (`python/plannable_tools`: the weight
//! converter, the reference side of the encoder benchmark) with the project
//! virtualenv's interpreter.

use std::path::PathBuf;
use std::process::Command;

/// An interpreter and the folder holding the `plannable_tools` package.
#[derive(Clone, Debug)]
pub struct PythonTools {
    /// The interpreter (the virtualenv's `bin/python`).
    pub python: PathBuf,
    /// The folder holding `plannable_tools` (the checkout's `python/`), put
    /// first on `PYTHONPATH`.
    pub path: PathBuf,
}

impl PythonTools {
    /// `python -m plannable_tools.{module}`.
    pub(crate) fn module(&self, module: &str) -> Command {
        let mut cmd = Command::new(&self.python);
        cmd.arg("-m").arg(format!("plannable_tools.{module}"));
        let mut paths = vec![self.path.clone()];
        if let Some(existing) = std::env::var_os("PYTHONPATH") {
            paths.extend(std::env::split_paths(&existing));
        }
        cmd.env(
            "PYTHONPATH",
            std::env::join_paths(paths).expect("paths without separators"),
        );
        cmd
    }
}
