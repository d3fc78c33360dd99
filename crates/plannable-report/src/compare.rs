//! `plannable compare A B`: paired comparison of two conditions, episode by
//! episode (same task, same reset seed), with the statistics of PROTOCOL.md
//! section 8: gains and losses with the exact McNemar test, the per-task
//! table with a sign test over tasks, and the task-bootstrap interval of the
//! mean difference. A is the baseline, B the treatment: a gain is an episode
//! B solved and A did not.

use crate::table::{pct, Table};
use plannable_results::stats::{
    mcnemar_exact, sign_test, task_bootstrap, BootstrapInterval, McNemar, SignTest, TaskPairs,
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL,
};
use plannable_results::EpisodeRecord;
use serde::Serialize;
use std::collections::BTreeMap;

/// Why two results cannot be compared.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A file holds more than one condition.
    #[error("{file} holds {n} conditions; compare needs one condition per file (split it, or pass the files of one run)")]
    MixedConditions {
        /// Which input (`A` or `B`).
        file: String,
        /// How many conditions it holds.
        n: usize,
    },
    /// No (task, episode) is evaluated in both.
    #[error("A and B share no evaluated (task, episode) pairs; they must be runs of the same tasks and episode seeds")]
    NoPairs,
    /// A paired episode was reset with different seeds.
    #[error("{task} episode {episode} was reset with seed {a} in A and {b} in B; the runs are not paired")]
    SeedMismatch {
        /// The task.
        task: String,
        /// The episode.
        episode: u64,
        /// Seed in A.
        a: u64,
        /// Seed in B.
        b: u64,
    },
    /// A statistic could not be computed.
    #[error(transparent)]
    Stats(#[from] plannable_results::stats::StatsError),
}

impl plannable_core::Classify for CompareError {
    /// Files that are not paired runs are the user's to fix.
    fn is_input_error(&self) -> bool {
        true
    }
}

/// One task's paired outcomes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskComparison {
    /// The task.
    pub task: String,
    /// Paired episodes.
    pub pairs: usize,
    /// Success rate of A over the pairs.
    pub rate_a: f64,
    /// Success rate of B over the pairs.
    pub rate_b: f64,
    /// Episodes B solved and A did not.
    pub gains: u64,
    /// Episodes A solved and B did not.
    pub losses: u64,
}

/// The whole comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// A's condition hash.
    pub condition_a: String,
    /// B's condition hash.
    pub condition_b: String,
    /// Per task, in A's task order.
    pub tasks: Vec<TaskComparison>,
    /// The exact McNemar test over every pair.
    pub mcnemar: McNemar,
    /// The sign test over the per-task rate differences (B - A).
    pub sign_test: SignTest,
    /// The task bootstrap of the pooled success difference (B - A).
    pub bootstrap: BootstrapInterval,
    /// Episodes of A or B without a partner (or omitted in either).
    pub unpaired: usize,
}

fn single_condition(records: &[EpisodeRecord], file: &str) -> Result<String, CompareError> {
    let mut conds: Vec<&str> = records.iter().map(|r| r.condition.as_str()).collect();
    conds.sort_unstable();
    conds.dedup();
    match conds.as_slice() {
        [one] => Ok(one.to_string()),
        [] => Err(CompareError::NoPairs),
        many => Err(CompareError::MixedConditions {
            file: file.into(),
            n: many.len(),
        }),
    }
}

/// Pairs A (baseline) and B (treatment) by (task, episode) and computes the
/// statistics. Episodes omitted in either are left out of the pairs.
pub fn compare(a: &[EpisodeRecord], b: &[EpisodeRecord]) -> Result<Comparison, CompareError> {
    let condition_a = single_condition(a, "A")?;
    let condition_b = single_condition(b, "B")?;
    let b_by_key: BTreeMap<(String, u64), &EpisodeRecord> =
        b.iter().map(|r| (r.key(), r)).collect();
    let mut per_task: Vec<TaskPairs> = Vec::new();
    let mut paired = 0;
    for ra in a {
        let Some(rb) = b_by_key.get(&ra.key()) else {
            continue;
        };
        if ra.seed != rb.seed {
            return Err(CompareError::SeedMismatch {
                task: ra.task.clone(),
                episode: ra.episode,
                a: ra.seed,
                b: rb.seed,
            });
        }
        if ra.outcome.omitted.is_some() || rb.outcome.omitted.is_some() {
            continue;
        }
        paired += 1;
        let pair = (ra.outcome.success, rb.outcome.success);
        match per_task.iter_mut().find(|t| t.task == ra.task) {
            Some(t) => t.pairs.push(pair),
            None => per_task.push(TaskPairs {
                task: ra.task.clone(),
                pairs: vec![pair],
            }),
        }
    }
    if per_task.is_empty() {
        return Err(CompareError::NoPairs);
    }
    let all: Vec<(bool, bool)> = per_task
        .iter()
        .flat_map(|t| t.pairs.iter().copied())
        .collect();
    let tasks: Vec<TaskComparison> = per_task.iter().map(task_comparison).collect();
    let diffs: Vec<f64> = tasks.iter().map(|t| t.rate_b - t.rate_a).collect();
    Ok(Comparison {
        condition_a,
        condition_b,
        mcnemar: mcnemar_exact(&all)?,
        sign_test: sign_test(&diffs)?,
        bootstrap: task_bootstrap(&per_task, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL)?,
        tasks,
        unpaired: a.len() + b.len() - 2 * paired,
    })
}

fn task_comparison(t: &TaskPairs) -> TaskComparison {
    let n = t.pairs.len();
    let rate =
        |f: fn(&(bool, bool)) -> bool| t.pairs.iter().filter(|p| f(p)).count() as f64 / n as f64;
    TaskComparison {
        task: t.task.clone(),
        pairs: n,
        rate_a: rate(|p| p.0),
        rate_b: rate(|p| p.1),
        gains: t.pairs.iter().filter(|p| !p.0 && p.1).count() as u64,
        losses: t.pairs.iter().filter(|p| p.0 && !p.1).count() as u64,
    }
}

impl Comparison {
    /// The per-task table.
    pub fn table(&self) -> Table {
        let mut t = Table::new(&[
            "task",
            "pairs",
            "A success %",
            "B success %",
            "gains",
            "losses",
        ]);
        for c in &self.tasks {
            t.push(vec![
                c.task.clone(),
                c.pairs.to_string(),
                pct(c.rate_a),
                pct(c.rate_b),
                c.gains.to_string(),
                c.losses.to_string(),
            ]);
        }
        t
    }

    /// The headline in a few lines of Markdown.
    pub fn headline(&self) -> String {
        let m = &self.mcnemar;
        let s = &self.sign_test;
        let b = &self.bootstrap;
        format!(
            "A = {} (baseline), B = {} (treatment), {} paired episodes on {} tasks\n\
             - gains (B solved, A not): {}, losses: {}, exact McNemar p = {:.4}\n\
             - sign test over tasks: {} better, {} worse, {} tied, p = {:.4}\n\
             - success difference B - A: {:+.1} points, task-bootstrap {:.0}% interval [{:+.1}, {:+.1}] ({} resamples, seed {})\n",
            self.condition_a,
            self.condition_b,
            m.pairs(),
            self.tasks.len(),
            m.gains,
            m.losses,
            m.p_value,
            s.positive,
            s.negative,
            s.ties,
            s.p_value,
            100.0 * b.mean_difference,
            100.0 * b.level,
            100.0 * b.lower,
            100.0 * b.upper,
            b.resamples,
            b.seed,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::tests::record;

    #[test]
    fn pairs_by_task_and_episode_and_counts_gains_for_b() {
        let a = vec![
            record("a", "reach", 0, false, false),
            record("a", "reach", 1, true, false),
            record("a", "push", 0, false, false),
            record("a", "push", 1, true, true),
            record("a", "push", 2, true, false),
        ];
        let b = vec![
            record("b", "reach", 0, true, false),
            record("b", "reach", 1, true, false),
            record("b", "push", 0, true, false),
            record("b", "push", 1, true, false),
        ];
        let c = compare(&a, &b).unwrap();
        assert_eq!((c.mcnemar.gains, c.mcnemar.losses), (2, 0));
        assert_eq!(
            c.mcnemar.pairs(),
            3,
            "the omitted and the unmatched episode are not pairs"
        );
        assert_eq!(c.unpaired, 3);
        assert_eq!(c.tasks[0].task, "reach");
        assert_eq!((c.tasks[0].rate_a, c.tasks[0].rate_b), (0.5, 1.0));
        assert!(c.bootstrap.mean_difference > 0.0);
        assert!(c
            .headline()
            .contains("gains (B solved, A not): 2, losses: 0"));
        let reversed = compare(&b, &a).unwrap();
        assert_eq!((reversed.mcnemar.gains, reversed.mcnemar.losses), (0, 2));
    }

    #[test]
    fn disjoint_runs_and_mixed_files_are_refused() {
        let a = vec![record("a", "reach", 0, true, false)];
        let b = vec![record("b", "push", 0, true, false)];
        assert!(matches!(compare(&a, &b), Err(CompareError::NoPairs)));
        let mixed = vec![
            record("a", "reach", 0, true, false),
            record("c", "reach", 1, true, false),
        ];
        assert!(matches!(
            compare(&mixed, &a),
            Err(CompareError::MixedConditions { .. })
        ));
    }
}
