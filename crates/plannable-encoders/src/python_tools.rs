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
    pub fn module(&self, module: &str) -> Command {
        plannable_core::python::module_command(
            &self.python,
            &format!("plannable_tools.{module}"),
            Some(&self.path),
        )
    }
}
