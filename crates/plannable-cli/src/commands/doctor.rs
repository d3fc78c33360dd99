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
    let cpu = plannable_core::cpu::detect();
    line(
        true,
        "cpu",
        cpu.line().strip_prefix("CPU: ").unwrap_or_default(),
    );
    line(
        true,
        "matmul",
        &plannable_bench::matmul::measure()
            .line()
            .replacen("matmul peak ", "peak ", 1),
    );
    if !cpu.has_fast_bf16() {
        println!(
            "        {:<12} no AMX-BF16 or AVX512-BF16: --precision bf16 is emulated here and usually slower than fp32",
            ""
        );
    }
    match PythonEnv::discover(venv) {
        Err(e) => {
            line(false, "virtualenv", &e.to_string());
            missing += 1;
        }
        Ok(python) => {
            line(true, "virtualenv", &python.venv.display().to_string());
            missing += check_worker(&python);
            check_bench_references(&python);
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

/// The reference side of `plannable bench encoder` (optional: nothing
/// else needs it): the versions of transformers and torchvision, or which
/// are missing and the command that installs them.
fn check_bench_references(python: &PythonEnv) {
    let script = "import importlib.util, importlib.metadata as m\n\
                  for p in ('transformers', 'torchvision'):\n    \
                  print(p, m.version(p) if importlib.util.find_spec(p) else 'missing')";
    let out = std::process::Command::new(&python.python)
        .args(["-c", script])
        .output();
    let Some(out) = out.ok().filter(|o| o.status.success()) else {
        line(
            false,
            "bench references",
            "could not ask the virtualenv's python",
        );
        return;
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let found: Vec<&str> = text.lines().collect();
    let absent: Vec<&str> = found
        .iter()
        .filter(|l| l.ends_with(" missing"))
        .map(|l| l.split(' ').next().unwrap_or_default())
        .collect();
    if absent.is_empty() {
        line(true, "bench references", &found.join(", "));
    } else {
        line(
            false,
            "bench references",
            &format!(
                "{} missing (only `plannable bench encoder` needs them; `make bench-setup` installs them)",
                absent.join(" and ")
            ),
        );
    }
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
