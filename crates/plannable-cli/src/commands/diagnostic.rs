//! What the offline diagnostics (`range`, `identify`, `probe`) share on the
//! command line: the models, the cache, the result folder, the seed and the
//! device, loaded the same way; their lookahead lists; their progress bars.

use clap::Args;
use indicatif::ProgressBar;
use plannable_data::latents::LatentCache;
use plannable_eval::measured::{load_models, MeasuredModel};
use plannable_eval::range::parse_positive_list;
use plannable_model::parse_device;
use std::path::PathBuf;

use crate::exit::{CliResult, UsageError, WithContext};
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
}

impl DiagnosticInputs {
    /// Opens the cache and loads every model onto the device (at least one).
    pub fn load(&self) -> CliResult<(LatentCache, Vec<MeasuredModel>)> {
        let device = parse_device(&self.device).context("--device")?;
        let cache = LatentCache::open(&self.cache)?;
        let models = load_models(&self.checkpoints, &cache, self.init_seed, device)?;
        Ok((cache, models))
    }
}

/// Parses `--lookahead`, a list of positive integers.
pub fn lookaheads(text: &str) -> Result<Vec<usize>, UsageError> {
    parse_positive_list(text).map_err(|e| UsageError(format!("--lookahead: {e}")))
}

/// A progress bar named `what` and the `(done, total)` callback that drives it.
pub fn progress_bar(what: &str) -> (ProgressBar, impl FnMut(usize, usize)) {
    let bar = progress::bar(0, what);
    let driven = bar.clone();
    (bar, move |done: usize, total: usize| {
        driven.set_length(total as u64);
        driven.set_position(done as u64);
    })
}
