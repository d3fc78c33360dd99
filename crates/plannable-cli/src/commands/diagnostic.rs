//! What the offline diagnostics (`range`, `identify`, `probe`) share on the
//! command line: the models, the cache, the result folder, the seed and the
//! device, opened the same way; the run around a measurement (its progress
//! bar, then the result folder with its manifest); and how a refused setting
//! names its flag.

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::ProgressBar;
use plannable_core::lock::OutputLock;
use plannable_core::InvalidSetting;
use plannable_data::latents::LatentCache;
use plannable_eval::error::DiagError;
use plannable_eval::measured::{load_models, DiagnosticModel, ModelInfo};
use plannable_model::{parse_device, Precision};
use plannable_report::result_folder::diagnostic_manifest;
use plannable_results::diagnostics::DiagnosticResult;
use serde::Serialize;

use crate::exit::{flag, CliResult, Failure, UsageError, WithContext};
use crate::progress;

/// The inputs of a diagnostic.
#[derive(Args)]
pub struct DiagnosticInputs {
    /// A predictor checkpoint folder (written by `plannable train`), as DIR
    /// or LABEL=DIR, or `random-init` for the untrained control (shaped like
    /// the first checkpoint folder given, else the baseline; `random-init:DIR`
    /// names the checkpoint to copy). Repeat (or separate with commas) to put
    /// several on the same axes.
    #[arg(
        long = "checkpoint",
        required = true,
        value_delimiter = ',',
        value_name = "[LABEL=]DIR"
    )]
    pub checkpoints: Vec<String>,
    /// The latent cache measured (written by `plannable encode`).
    #[arg(long, value_name = "DIR")]
    pub cache: PathBuf,
    /// The result folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the diagnostic's random draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the random-init predictor's weights.
    #[arg(long, default_value_t = 0)]
    pub init_seed: u64,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Arithmetic of the plannable predictors' rollouts: fp32, or bf16
    /// matmuls and attention (layer norms, softmax, the score and the
    /// latents stay f32); recorded as `predictor_precision` in manifest.json.
    #[arg(long, value_name = "fp32|bf16", default_value_t = Precision::Fp32)]
    pub precision: Precision,
}

impl DiagnosticInputs {
    /// Locks the result folder `--out` for this run, opens the cache and
    /// loads every model onto the device (at least one) for the diagnostic
    /// `command`.
    pub fn open(&self, command: &'static str) -> CliResult<DiagnosticRun> {
        let device = parse_device(&self.device).context("--device")?;
        let writer = OutputLock::acquire(&self.out)?;
        let cache = LatentCache::open(&self.cache)?;
        let mut models =
            load_models(&self.checkpoints, &cache, self.init_seed, device).map_err(failure)?;
        for model in &mut models {
            // Released models run their own predictor, in fp32.
            if let DiagnosticModel::Trained(m) = model {
                m.checkpoint.predictor.set_precision(self.precision);
            }
        }
        Ok(DiagnosticRun {
            command,
            precision: self.precision,
            _writer: writer,
            cache,
            models,
            device,
            bar: progress::bar(0, command),
        })
    }
}

/// A diagnostic's result with the models it measured.
pub type Measured<C, F> = DiagnosticResult<C, F, ModelInfo>;

/// A diagnostic under way: its cache and models, opened, and its progress bar.
pub struct DiagnosticRun {
    command: &'static str,
    precision: Precision,
    _writer: OutputLock,
    /// The evaluated cache.
    pub cache: LatentCache,
    /// The models measured.
    pub models: Vec<DiagnosticModel>,
    /// The device they run on (`--device`).
    pub device: tch::Device,
    bar: ProgressBar,
}

impl DiagnosticRun {
    /// The `(done, total)` callback that drives the progress bar.
    pub fn progress(&self) -> impl FnMut(usize, usize) + '_ {
        |done: usize, total: usize| {
            self.bar.set_length(total as u64);
            self.bar.set_position(done as u64);
        }
    }

    /// Ends the run with what it `measured`: clears the progress bar and
    /// `write`s the result folder into `dir` with its manifest; returns the
    /// result and how many files were written.
    pub fn finish<C: Serialize, F>(
        self,
        measured: Result<Measured<C, F>, DiagError>,
        dir: &Path,
        write: impl FnOnce(&Measured<C, F>, &serde_json::Value, &Path) -> std::io::Result<Vec<PathBuf>>,
    ) -> CliResult<(Measured<C, F>, usize)> {
        self.bar.finish_and_clear();
        let result = measured.map_err(failure)?;
        let mut manifest = diagnostic_manifest(
            self.command,
            &result.config,
            &self.cache,
            &result.models,
            result.seconds,
        )?;
        manifest["predictor_precision"] = self.precision.name().into();
        let written = write(&result, &manifest, dir)?;
        Ok((result, written.len()))
    }
}

/// Prints a diagnostic's last line: what it measured (`counted`, e.g. `12
/// windows x lookaheads`) in how many `seconds`, and the `files` it wrote to
/// `out`.
pub fn print_done(counted: &str, seconds: f64, files: usize, out: &Path) {
    println!(
        "{counted} in {seconds:.1} s; wrote {files} files to {}",
        out.display()
    );
}

/// A refused setting as the user gave it: the configuration key becomes the
/// diagnostic's flag (`lookaheads` is `--lookahead`, `min_displacement_mm`
/// is `--min-displacement`).
pub fn flagged(setting: InvalidSetting) -> UsageError {
    let key = match setting.setting {
        "lookaheads" => "lookahead",
        "horizons" => "horizon",
        "min_displacement_mm" => "min_displacement",
        key => key,
    };
    flag(InvalidSetting {
        setting: key,
        ..setting
    })
}

/// A diagnostic's failure as the user sees it: a refused setting names its
/// flag, and a probe that finds no moving object says which flag lowers the
/// bar.
fn failure(e: DiagError) -> Failure {
    match e {
        DiagError::Setting(setting) => flagged(setting).into(),
        e @ DiagError::NoMovingObject { .. } => {
            Failure::from(e).hint("lower --min-displacement to count smaller motions")
        }
        e => e.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_named_by_their_flags() {
        let refused = |key| flagged(InvalidSetting::new(key, "is wrong")).0;
        assert_eq!(refused("lookaheads"), "--lookahead is wrong");
        assert_eq!(refused("horizons"), "--horizon is wrong");
        assert_eq!(
            refused("min_displacement_mm"),
            "--min-displacement is wrong"
        );
        assert_eq!(refused("fixed_horizon"), "--fixed-horizon is wrong");
        let f = failure(DiagError::Setting(InvalidSetting::new("max_rows", "is 0")));
        assert_eq!(f.message(), "--max-rows is 0");
        let f = failure(DiagError::NoMovingObject {
            cache: PathBuf::from("c"),
            min_displacement_mm: 5.0,
        });
        assert!(f
            .message()
            .ends_with("; lower --min-displacement to count smaller motions"));
    }
}
