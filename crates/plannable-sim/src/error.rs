//! The simulator room's error type.

use std::path::PathBuf;

/// Everything that can go wrong while naming tasks or driving a worker.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A task or task-set name that is not known.
    #[error("unknown task `{name}`{}", suggestion_text(.suggestions))]
    UnknownTask {
        /// The name as given.
        name: String,
        /// The closest known names.
        suggestions: Vec<String>,
    },
    /// A task list that names no task.
    #[error("the task list `{0}` names no task (expected names such as `door-open` or sets such as `main16`)")]
    EmptyTaskList(String),
    /// The project virtualenv is missing or has no Python.
    #[error("no Python found at {python} (expected the project virtualenv; run `make setup`, or set PLANNABLE_VENV to a virtualenv with metaworld installed)")]
    MissingPython {
        /// The interpreter path that was looked for.
        python: PathBuf,
    },
    /// The worker could not be started at all.
    #[error("could not start the Meta-World worker `{program}`")]
    Spawn {
        /// The program that failed to start.
        program: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A package the worker needs is not installed in the virtualenv.
    #[error("the Meta-World worker cannot start: {0}")]
    MissingPackage(String),
    /// The worker speaks another protocol version.
    #[error("the Meta-World worker speaks protocol {found}, this plannable expects {expected}; reinstall the worker with `make setup`")]
    ProtocolVersion {
        /// The version this build speaks.
        expected: u32,
        /// The version the worker announced.
        found: u32,
    },
    /// The worker process ended (or closed its pipes) unexpectedly.
    #[error("the Meta-World worker (pid {pid}{}) died {status}; its stderr ends with:\n{stderr}", task_text(.task))]
    WorkerDied {
        /// The worker's process id.
        pid: u32,
        /// The task it was running, if any.
        task: Option<String>,
        /// How it ended, e.g. `with exit status 1` or `by signal 9`.
        status: String,
        /// The last lines it wrote to stderr.
        stderr: String,
    },
    /// The environment raised an exception while serving a request.
    #[error("Meta-World failed during `{op}` on {task}: {message}")]
    Env {
        /// The request that failed.
        op: String,
        /// The task of the worker.
        task: String,
        /// The exception as the worker reported it.
        message: String,
    },
    /// The worker rejected a request, or answered something this side cannot read.
    #[error("protocol error during `{op}`: {message}")]
    Protocol {
        /// The request in question.
        op: String,
        /// What was wrong.
        message: String,
    },
}

fn suggestion_text(suggestions: &[String]) -> String {
    if suggestions.is_empty() {
        " (see `plannable tasks` for the 50 Meta-World v3 tasks and the named sets)".to_string()
    } else {
        format!("; did you mean {}?", suggestions.join(", "))
    }
}

fn task_text(task: &Option<String>) -> String {
    task.as_ref()
        .map(|t| format!(", task {t}"))
        .unwrap_or_default()
}

impl plannable_core::Classify for SimError {
    /// A task name, the virtualenv or its packages are the user's to fix; a
    /// worker that dies or fails mid-run is a runtime failure.
    fn is_input_error(&self) -> bool {
        matches!(
            self,
            SimError::UnknownTask { .. }
                | SimError::EmptyTaskList(_)
                | SimError::MissingPython { .. }
                | SimError::MissingPackage(_)
                | SimError::ProtocolVersion { .. }
        )
    }
}
