//! `plannable range`: the plannable range of one or more checkpoints on the
//! expert episodes of a latent cache.

use clap::Args;
use plannable_eval::range::run_range;
use plannable_model::Distance;
use plannable_report::range::{range_table, write_range_report};
use plannable_results::diagnostics::range::{Alternatives, Horizons, RangeConfig, Sweeps};

use super::diagnostic::{flagged, print_done, DiagnosticInputs};
use crate::exit::CliResult;

/// Arguments of `plannable range`.
#[derive(Args)]
pub struct RangeArgs {
    #[command(flatten)]
    inputs: DiagnosticInputs,
    /// Target lookaheads L (control steps).
    #[arg(long, value_delimiter = ',', default_values_t = RangeConfig::default().lookaheads)]
    lookahead: Vec<usize>,
    /// Rollout horizons K: one (5), a sweep on matched windows (5,10,20,30),
    /// or `matched` for K = L.
    #[arg(long, value_parser = horizons, default_value_t = RangeConfig::default().horizons)]
    horizon: Horizons,
    /// Alternatives to the expert: `random` (standard Gaussian, clipped),
    /// `perturbed:SIGMA` (the expert's blocks plus noise) or
    /// `gaussian-matched` (per-dimension mean and std of the training
    /// split's recorded actions, for real-robot data).
    #[arg(
        long,
        value_parser = alternatives,
        default_value_t = RangeConfig::default().alternatives
    )]
    alternatives: Alternatives,
    /// How many alternatives M per window.
    #[arg(long, default_value_t = RangeConfig::default().candidates)]
    candidates: usize,
    /// The distance inside J.
    #[arg(
        long,
        value_enum,
        alias = "score",
        default_value_t = RangeConfig::default().distance
    )]
    distance: Distance,
    /// Use the same windows at every lookahead (those reaching the farthest target).
    #[arg(long)]
    fixed_windows: bool,
    /// Percentile thresholds P* is read at, each in (0, 100].
    #[arg(long, value_delimiter = ',', default_values_t = RangeConfig::default().thresholds)]
    thresholds: Vec<f64>,
    /// Measure sweeps of this many demonstrations (drawn per seed) instead
    /// of every one; needs --seeds.
    #[arg(long, requires = "seeds")]
    episodes: Option<usize>,
    /// One sweep per seed (its episodes and alternatives); the curves are
    /// the mean of the sweeps'. Needs --episodes.
    #[arg(long, value_delimiter = ',', requires = "episodes")]
    seeds: Vec<u64>,
}

/// `matched`, or a comma-separated list of rollout horizons.
fn horizons(text: &str) -> Result<Horizons, String> {
    if text == "matched" {
        return Ok(Horizons::Matched);
    }
    text.split(',')
        .map(|k| k.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map(Horizons::List)
        .map_err(|_| "expected `matched` or a list like 5,10,20".into())
}

/// `random`, `perturbed:SIGMA` or `gaussian-matched`.
fn alternatives(text: &str) -> Result<Alternatives, String> {
    match text {
        "random" => return Ok(Alternatives::Random),
        "gaussian-matched" => return Ok(Alternatives::GaussianMatched),
        _ => {}
    }
    text.strip_prefix("perturbed:")
        .and_then(|s| s.parse::<f64>().ok())
        .map(|sigma| Alternatives::Perturbed { sigma })
        .ok_or_else(|| {
            "expected `random`, `perturbed:SIGMA` (e.g. perturbed:0.25) or `gaussian-matched`"
                .into()
        })
}

impl RangeArgs {
    fn config(&self) -> RangeConfig {
        RangeConfig {
            lookaheads: self.lookahead.clone(),
            horizons: self.horizon.clone(),
            alternatives: self.alternatives,
            candidates: self.candidates,
            distance: self.distance,
            fixed_windows: self.fixed_windows,
            thresholds: self.thresholds.clone(),
            seed: self.inputs.seed,
            sweeps: self.episodes.map(|episodes| Sweeps {
                episodes,
                seeds: self.seeds.clone(),
            }),
            ..RangeConfig::default()
        }
    }
}

/// Measures, prints the range table and writes the result folder.
pub fn run(args: RangeArgs) -> CliResult {
    let cfg = args.config();
    cfg.validate().map_err(flagged)?;
    let run = args.inputs.open("range")?;
    let measured = run_range(&run.cache, &run.models, &cfg, run.progress());
    let (result, files) = run.finish(measured, &args.inputs.out, write_range_report)?;
    print!("{}", range_table(&result).to_markdown());
    let counted = format!("{} windows x lookaheads", result.findings.windows.len());
    print_done(&counted, result.seconds, files, &args.inputs.out);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizons_and_alternatives_read_what_they_print() {
        for h in [Horizons::List(vec![5, 10, 20]), Horizons::Matched] {
            assert_eq!(horizons(&h.to_string()), Ok(h));
        }
        assert_eq!(horizons("5, 10"), Ok(Horizons::List(vec![5, 10])));
        for bad in ["", "5,x", "match"] {
            assert!(horizons(bad).is_err(), "{bad}");
        }
        for a in [
            Alternatives::Random,
            Alternatives::Perturbed { sigma: 0.25 },
            Alternatives::GaussianMatched,
        ] {
            assert_eq!(alternatives(&a.to_string()), Ok(a));
        }
        for bad in ["perturbed", "perturbed:x", "gauss"] {
            assert!(alternatives(bad).is_err(), "{bad}");
        }
    }
}
