//! What several commands share on the command line: the CEM search flags,
//! the task list and the value parsers of counts. Each default is the
//! library's, read from its `Default` impl or constant, never written here.

use crate::exit::{flag, UsageError};
use clap::Args;
use plannable_plan::CemConfig;
use plannable_sim::{parse_task_list, SimError, Task};

/// The CEM search of PROTOCOL.md section 5 (`plan`, `bench plan`, `bench
/// control-step`); the defaults are [`CemConfig::default`], the protocol's
/// 100x5x3 with 10 elites.
#[derive(Args)]
pub struct CemArgs {
    /// CEM candidates: action sequences sampled per iteration.
    #[arg(long, value_name = "N", default_value_t = CemConfig::default().candidates)]
    candidates: usize,
    /// CEM elites: the lowest-scoring candidates, whose mean and std are the
    /// next iteration's Gaussian (at most --candidates).
    #[arg(long, value_name = "N", default_value_t = CemConfig::default().elites)]
    elites: usize,
    /// CEM iterations per decision.
    #[arg(long, value_name = "N", default_value_t = CemConfig::default().iterations)]
    iterations: usize,
    /// Rollout horizon K: control steps (blocks of two env actions) per candidate.
    #[arg(long, value_name = "K", default_value_t = CemConfig::default().horizon)]
    horizon: usize,
    /// Start every decision from zero instead of the warm start (the previous
    /// solution shifted one block).
    #[arg(long)]
    no_warm_start: bool,
}

impl CemArgs {
    /// The search asked for, checked; a bad setting is named by its flag.
    pub fn config(&self) -> Result<CemConfig, UsageError> {
        let cem = CemConfig {
            candidates: self.candidates,
            elites: self.elites,
            iterations: self.iterations,
            horizon: self.horizon,
            warm_start: !self.no_warm_start,
            ..CemConfig::default()
        };
        cem.validate().map_err(flag)?;
        Ok(cem)
    }
}

/// The tasks of a `--tasks` value, in order and each once: task names (the
/// `-v3` suffix optional) and named sets such as `main16`, comma-separated.
#[derive(Clone, Debug)]
pub struct Tasks(pub Vec<Task>);

/// Parses a `--tasks` value with the simulator's task-list parser (an unknown
/// name is refused with the closest task and set names).
pub fn tasks(list: &str) -> Result<Tasks, SimError> {
    parse_task_list(list).map(Tasks)
}

/// Parses a count that must be at least 1 (episodes, steps, threads...).
pub fn at_least_one<T>(text: &str) -> Result<T, UsageError>
where
    T: std::str::FromStr + PartialOrd + From<u8>,
{
    text.trim()
        .parse::<T>()
        .ok()
        .filter(|n| *n >= T::from(1))
        .ok_or_else(|| UsageError("expected a whole number of at least 1".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        cem: CemArgs,
    }

    #[test]
    fn the_search_flags_default_to_the_protocol_search() {
        let cli = Cli::try_parse_from(["cli"]).unwrap();
        assert_eq!(cli.cem.config().unwrap(), CemConfig::default());
        let cli = Cli::try_parse_from(["cli", "--candidates", "8", "--no-warm-start"]).unwrap();
        let e = cli.cem.config().unwrap_err().0;
        assert_eq!(e, "--elites 10 must be between 1 and the candidates (8)");
    }

    #[test]
    fn counts_are_whole_numbers_of_at_least_one() {
        assert_eq!(at_least_one::<usize>("3").unwrap(), 3);
        assert_eq!(at_least_one::<u64>(" 1 ").unwrap(), 1);
        for bad in ["0", "-1", "two", ""] {
            assert!(at_least_one::<usize>(bad).is_err(), "{bad}");
        }
    }
}
