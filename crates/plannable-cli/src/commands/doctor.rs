//! `plannable doctor`: what this installation has, and how to fix what it lacks.

use crate::exit::{CliResult, Failure};
use plannable_model::TorchInfo;
use plannable_sim::{Env, MetaWorld, PythonEnv, RenderSettings, Task};
use std::path::Path;

/// One line of the report.
fn line(ok: bool, what: &str, detail: &str) {
    println!(
        "{} {what:<12} {detail}",
        if ok { "ok     " } else { "MISSING" }
    );
}

/// Prints what was found; fails when anything needed is missing.
pub fn run(venv: Option<&Path>) -> CliResult {
    let mut missing = 0;
    println!("plannable {}", env!("CARGO_PKG_VERSION"));
    let torch = TorchInfo::probe();
    line(
        true,
        "libtorch",
        &format!("{} ({})", torch.version, torch.lib_dir.display()),
    );
    line(
        true,
        "cuda",
        &if torch.cuda_available {
            format!("available, {} device(s)", torch.cuda_devices)
        } else {
            "not available (CPU only; --device cuda needs an NVIDIA GPU and driver)".to_string()
        },
    );
    match PythonEnv::discover(venv) {
        Err(e) => {
            line(false, "virtualenv", &e.to_string());
            missing += 1;
        }
        Ok(python) => {
            line(true, "virtualenv", &python.venv.display().to_string());
            missing += check_worker(&python);
        }
    }
    if missing > 0 {
        return Err(Failure::runtime(anyhow::anyhow!(
            "{missing} required part(s) missing; run `make setup` to install them"
        )));
    }
    println!("everything plannable needs is here");
    Ok(())
}

/// Checks the worker's packages and each GL backend; returns how many are missing.
fn check_worker(python: &PythonEnv) -> usize {
    let env = match MetaWorld::spawn(python) {
        Ok(env) => env,
        Err(e) => {
            line(false, "worker", &e.to_string());
            return 1;
        }
    };
    let info = env.info().clone();
    line(true, "python", &info.python);
    line(true, "metaworld", &info.metaworld);
    line(true, "mujoco", &info.mujoco);
    line(true, "gymnasium", &info.gymnasium);
    line(true, "numpy", &info.numpy);
    let _ = env.close();
    let mut working = Vec::new();
    for gl in ["egl", "osmesa"] {
        match render_once(&python.with_gl(gl)) {
            Ok(()) => {
                line(
                    true,
                    &format!("gl {gl}"),
                    "renders 256x256 from the corner camera",
                );
                working.push(gl);
            }
            Err(e) => line(
                false,
                &format!("gl {gl}"),
                &format!(
                    "{} (fix: apt-get install {})",
                    first_line(&e.message()),
                    if gl == "egl" {
                        "libegl1 libgl1"
                    } else {
                        "libosmesa6"
                    }
                ),
            ),
        }
    }
    if working.is_empty() {
        1
    } else {
        line(
            true,
            "gl backend",
            &format!("{} (set MUJOCO_GL to choose)", python.gl),
        );
        0
    }
}

fn render_once(python: &PythonEnv) -> CliResult {
    let task = Task::parse("reach")?;
    let mut env = MetaWorld::spawn(python)?;
    env.make(task, Some(&RenderSettings::default()))?;
    env.reset(0, false)?;
    let frame = env.render()?;
    if frame.rgb.iter().all(|&b| b == 0) {
        return Err(Failure::runtime(anyhow::anyhow!(
            "the rendered frame is all black"
        )));
    }
    env.close()?;
    Ok(())
}

fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or(s)
}
