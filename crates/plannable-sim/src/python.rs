//! Finding the project virtualenv and the worker package.

use crate::error::SimError;
use std::path::{Path, PathBuf};

/// The repository this binary was built from: its `.venv/` and `python/` are
/// the defaults.
const SOURCE_ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// The Python interpreter the workers run in, and how to start them.
#[derive(Clone, Debug)]
pub struct PythonEnv {
    /// The virtualenv folder.
    pub venv: PathBuf,
    /// Its interpreter, `<venv>/bin/python`.
    pub python: PathBuf,
    /// A folder holding the `plannable_metaworld` package, put on `PYTHONPATH`
    /// (the checkout's `python/`), if it exists.
    pub worker_path: Option<PathBuf>,
    /// The MuJoCo GL backend (`MUJOCO_GL`): `egl` unless the environment says otherwise.
    pub gl: String,
}

impl PythonEnv {
    /// The virtualenv named by `venv`, else by `PLANNABLE_VENV`, else the
    /// checkout's `.venv/`. Fails with a sentence naming the path and the fix
    /// when it holds no interpreter.
    pub fn discover(venv: Option<&Path>) -> Result<PythonEnv, SimError> {
        let venv = match venv {
            Some(v) => v.to_path_buf(),
            None => match std::env::var_os("PLANNABLE_VENV") {
                Some(v) => PathBuf::from(v),
                None => Self::source_root().join(".venv"),
            },
        };
        let python = venv.join("bin").join("python");
        if !python.exists() {
            return Err(SimError::MissingPython { python });
        }
        let worker_path = Some(Self::source_root().join("python"))
            .filter(|p| p.join("plannable_metaworld").is_dir());
        let gl = std::env::var("MUJOCO_GL").unwrap_or_else(|_| "egl".to_string());
        Ok(PythonEnv {
            venv,
            python,
            worker_path,
            gl,
        })
    }

    /// The checkout this binary was built from.
    pub fn source_root() -> PathBuf {
        let root = PathBuf::from(SOURCE_ROOT);
        root.canonicalize().unwrap_or(root)
    }

    /// The same interpreter with another GL backend.
    pub fn with_gl(&self, gl: &str) -> PythonEnv {
        PythonEnv {
            gl: gl.to_string(),
            ..self.clone()
        }
    }

    /// A command that starts one worker: `python -m plannable_metaworld` with
    /// the GL backend, single-threaded numeric libraries (workers run in
    /// parallel) and unbuffered output.
    pub fn worker_command(&self) -> std::process::Command {
        let mut cmd = plannable_core::python::module_command(
            &self.python,
            "plannable_metaworld",
            self.worker_path.as_deref(),
        );
        cmd.env("MUJOCO_GL", &self.gl)
            .env("PYOPENGL_PLATFORM", &self.gl)
            .env("PYTHONUNBUFFERED", "1")
            .env("OMP_NUM_THREADS", "1")
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("MKL_NUM_THREADS", "1");
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_venv_names_the_path_and_the_fix() {
        let err = PythonEnv::discover(Some(Path::new("/nonexistent/venv"))).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/nonexistent/venv/bin/python"), "{msg}");
        assert!(msg.contains("make setup"), "{msg}");
    }
}
