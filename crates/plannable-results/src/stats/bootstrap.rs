//! The task bootstrap of a paired success-rate difference.
//!
//! Whole tasks are resampled with replacement, each keeping all of its
//! `(baseline, treatment)` episode pairs, and the statistic of each resample is
//! the **pooled** difference in success rate over the resampled episodes:
//!
//! ```text
//! (treatment successes - baseline successes) / episode pairs
//! ```
//!
//! summed over the resampled tasks (a task drawn twice counts twice). Pooled,
//! rather than the mean of per-task differences, because
//!
//! - its value on the original sample is the headline number: the difference
//!   of the overall success rates that the success-rate table reports (those
//!   are pooled over episodes too, with their Wilson intervals), so the
//!   interval is around the number the reader sees;
//! - it weights every episode equally, as the McNemar test on the same pairs
//!   does;
//! - under the protocol's design (the same number of episodes per task) the
//!   two statistics are identical, so the choice only matters for unbalanced
//!   data, where per-task means would let a task with two episodes weigh as
//!   much as one with fifty.
//!
//! The interval is the percentile interval: the `(1 - level) / 2` and
//! `(1 + level) / 2` quantiles of the resampled statistics, with numpy's
//! default quantile definition ([`quantile_linear`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::StatsError;

/// The protocol's number of bootstrap resamples.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The protocol's bootstrap seed.
pub const BOOTSTRAP_SEED: u64 = 0;

/// The protocol's confidence level for intervals.
pub const LEVEL: f64 = 0.95;

/// One task's paired episodes: `(baseline, treatment)` outcomes, `true`
/// meaning the episode succeeded, one pair per episode seed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskPairs {
    /// The task's name (for example a Meta-World task such as `reach-v3`).
    pub task: String,
    /// `(baseline, treatment)` outcomes of the task's paired episodes.
    pub pairs: Vec<(bool, bool)>,
}

/// A task-bootstrap percentile interval of the treatment-minus-baseline
/// difference in success rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BootstrapInterval {
    /// The statistic on the original sample: treatment success rate minus
    /// baseline success rate, pooled over all episode pairs of all tasks.
    pub mean_difference: f64,
    /// Lower end of the percentile interval.
    pub lower: f64,
    /// Upper end of the percentile interval.
    pub upper: f64,
    /// The confidence level of the interval (for example 0.95).
    pub level: f64,
    /// How many bootstrap resamples were drawn.
    pub resamples: usize,
    /// The seed of the resampling generator.
    pub seed: u64,
}

/// The task bootstrap of the treatment-minus-baseline success-rate
/// difference (see the [module documentation](self) for the statistic).
///
/// Resampling is deterministic given `seed`: the generator is
/// `ChaCha8Rng::seed_from_u64(seed)` and, for each resample in turn, it draws
/// the resampled tasks' indices one after another with
/// `rng.random_range(0..number_of_tasks as u64)`. The protocol's setting is
/// `task_bootstrap(tasks, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL)`.
///
/// Errors if there are no tasks, a task has no pairs, `resamples` is 0, or
/// `level` is not strictly between 0 and 1.
pub fn task_bootstrap(
    tasks: &[TaskPairs],
    resamples: usize,
    seed: u64,
    level: f64,
) -> Result<BootstrapInterval, StatsError> {
    if tasks.is_empty() {
        return Err(StatsError::NoTasks);
    }
    if let Some(t) = tasks.iter().find(|t| t.pairs.is_empty()) {
        return Err(StatsError::EmptyTask {
            task: t.task.clone(),
        });
    }
    if resamples == 0 {
        return Err(StatsError::NoResamples);
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::LevelOutOfRange(level));
    }
    let summaries: Vec<TaskSummary> = tasks.iter().map(TaskSummary::of).collect();
    let mean_difference = TaskSummary::pooled(summaries.iter());

    let mut statistics = Vec::with_capacity(resamples);
    for_each_resample(summaries.len(), resamples, seed, |indices| {
        statistics.push(TaskSummary::pooled(indices.iter().map(|&i| &summaries[i])));
    });
    statistics.sort_by(f64::total_cmp);
    let lower = quantile_sorted(&statistics, (1.0 - level) / 2.0);
    let upper = quantile_sorted(&statistics, (1.0 + level) / 2.0);
    Ok(BootstrapInterval {
        mean_difference,
        lower,
        upper,
        level,
        resamples,
        seed,
    })
}

/// The `q`-quantile of `values` with numpy's default definition
/// (`numpy.quantile(values, q)`, method `'linear'`, type 7 of Hyndman and
/// Fan 1996).
///
/// With the values sorted ascending into `s` (length `n`), the virtual index is
/// `h = (n - 1) · q`, `i = floor(h)`, `g = h - i`, and the quantile is `s[n - 1]`
/// if `h >= n - 1`, otherwise the interpolation of `a = s[i]` and `b = s[i + 1]`
/// computed exactly as numpy does: `a + (b - a) · g` when `g < 0.5` and
/// `b - (b - a) · (1 - g)` when `g >= 0.5`.
///
/// Errors if `values` is empty or contains a NaN, or if `q` is not in `[0, 1]`.
pub fn quantile_linear(values: &[f64], q: f64) -> Result<f64, StatsError> {
    if values.is_empty() {
        return Err(StatsError::EmptySample);
    }
    if !(0.0..=1.0).contains(&q) {
        return Err(StatsError::QuantileOutOfRange(q));
    }
    if let Some(index) = values.iter().position(|v| v.is_nan()) {
        return Err(StatsError::NanInSample { index });
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Ok(quantile_sorted(&sorted, q))
}

/// [`quantile_linear`] of an ascending, NaN-free, non-empty slice.
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    debug_assert!(!sorted.is_empty() && (0.0..=1.0).contains(&q));
    let n = sorted.len();
    let last = (n - 1) as f64;
    let h = last * q;
    if h >= last {
        return sorted[n - 1];
    }
    let i = h.floor();
    let g = h - i;
    let i = i as usize;
    let (a, b) = (sorted[i], sorted[i + 1]);
    let diff = b - a;
    if g >= 0.5 {
        b - diff * (1.0 - g)
    } else {
        a + diff * g
    }
}

/// Draws `resamples` resamples of `n_tasks` task indices with replacement and
/// hands each to `f`, in order. This is the only place the bootstrap draws
/// random numbers.
fn for_each_resample(n_tasks: usize, resamples: usize, seed: u64, mut f: impl FnMut(&[usize])) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut indices = vec![0usize; n_tasks];
    for _ in 0..resamples {
        for slot in indices.iter_mut() {
            *slot = rng.random_range(0..n_tasks as u64) as usize;
        }
        f(&indices);
    }
}

/// A task's pairs reduced to what the statistic needs.
#[derive(Debug, Clone, Copy)]
struct TaskSummary {
    /// Treatment successes minus baseline successes.
    difference: i64,
    /// Episode pairs.
    pairs: u64,
}

impl TaskSummary {
    fn of(task: &TaskPairs) -> TaskSummary {
        let difference = task
            .pairs
            .iter()
            .map(|&(baseline, treatment)| i64::from(treatment) - i64::from(baseline))
            .sum();
        TaskSummary {
            difference,
            pairs: task.pairs.len() as u64,
        }
    }

    /// The pooled difference in success rate over some tasks (one division of
    /// exact integer sums, so it is reproducible bit for bit).
    fn pooled<'a>(tasks: impl Iterator<Item = &'a TaskSummary>) -> f64 {
        let (difference, pairs) =
            tasks.fold((0i64, 0u64), |(d, n), t| (d + t.difference, n + t.pairs));
        difference as f64 / pairs as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str, pairs: &[(bool, bool)]) -> TaskPairs {
        TaskPairs {
            task: name.to_string(),
            pairs: pairs.to_vec(),
        }
    }

    /// Five tasks of four pairs each, with different gains and losses.
    fn five_tasks() -> Vec<TaskPairs> {
        let (f, t) = (false, true);
        vec![
            task("a", &[(f, t), (f, t), (t, t), (f, f)]),
            task("b", &[(t, f), (f, f), (t, t), (f, t)]),
            task("c", &[(f, t), (f, t), (f, t), (t, t)]),
            task("d", &[(t, f), (t, f), (f, f), (f, f)]),
            task("e", &[(f, f), (t, t), (f, t), (t, t)]),
        ]
    }

    fn collect_indices(n_tasks: usize, resamples: usize, seed: u64) -> Vec<Vec<usize>> {
        let mut all = Vec::new();
        for_each_resample(n_tasks, resamples, seed, |i| all.push(i.to_vec()));
        all
    }

    #[test]
    fn deterministic_given_the_seed() {
        let tasks = five_tasks();
        let a = task_bootstrap(&tasks, 2000, 0, LEVEL).unwrap();
        let b = task_bootstrap(&tasks, 2000, 0, LEVEL).unwrap();
        assert_eq!(a, b);
        let c = task_bootstrap(&tasks, 2000, 1, LEVEL).unwrap();
        assert_eq!(c.mean_difference, a.mean_difference);
        assert!((c.lower, c.upper) != (a.lower, a.upper));
        assert_ne!(collect_indices(5, 3, 0), collect_indices(5, 3, 1));
    }

    #[test]
    fn interval_contains_the_point_estimate() {
        let r = task_bootstrap(&five_tasks(), BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL).unwrap();
        // 7 gains and 3 losses over 20 pairs.
        assert_eq!(r.mean_difference, 0.2);
        assert!(r.lower < r.mean_difference && r.mean_difference < r.upper);
        assert_eq!((r.resamples, r.seed, r.level), (10_000, 0, 0.95));
    }

    #[test]
    fn identical_tasks_collapse_the_interval() {
        let (f, t) = (false, true);
        let tasks: Vec<_> = (0..6)
            .map(|i| task(&format!("t{i}"), &[(f, t), (t, t), (f, f)]))
            .collect();
        let r = task_bootstrap(&tasks, 500, 3, LEVEL).unwrap();
        assert_eq!(r.lower, r.mean_difference);
        assert_eq!(r.upper, r.mean_difference);
        assert_eq!(r.mean_difference, 1.0 / 3.0);
    }

    #[test]
    fn direction_is_treatment_minus_baseline() {
        let (f, t) = (false, true);
        let better = vec![task("a", &[(f, t), (f, t)]), task("b", &[(f, t), (t, t)])];
        let r = task_bootstrap(&better, 100, 0, LEVEL).unwrap();
        assert_eq!(r.mean_difference, 0.75);
        assert!(r.lower > 0.0);
        let worse: Vec<_> = better
            .iter()
            .map(|x| TaskPairs {
                task: x.task.clone(),
                pairs: x.pairs.iter().map(|&(a, b)| (b, a)).collect(),
            })
            .collect();
        let s = task_bootstrap(&worse, 100, 0, LEVEL).unwrap();
        assert_eq!(s.mean_difference, -0.75);
        assert_eq!((s.lower, s.upper), (-r.upper, -r.lower));
    }

    #[test]
    fn pooled_not_per_task_mean() {
        // One task of 1 pair (+1) and one of 3 pairs (0): pooled 1/4, per-task mean 1/2.
        let (f, t) = (false, true);
        let tasks = vec![task("a", &[(f, t)]), task("b", &[(t, t), (f, f), (t, t)])];
        let r = task_bootstrap(&tasks, 10, 0, LEVEL).unwrap();
        assert_eq!(r.mean_difference, 0.25);
    }

    #[test]
    fn bad_input() {
        assert_eq!(task_bootstrap(&[], 10, 0, LEVEL), Err(StatsError::NoTasks));
        assert_eq!(
            task_bootstrap(&[task("reach-v3", &[])], 10, 0, LEVEL),
            Err(StatsError::EmptyTask {
                task: "reach-v3".into()
            })
        );
        let tasks = five_tasks();
        assert_eq!(
            task_bootstrap(&tasks, 0, 0, LEVEL),
            Err(StatsError::NoResamples)
        );
        for level in [0.0, 1.0, -0.5, 95.0] {
            assert_eq!(
                task_bootstrap(&tasks, 10, 0, level),
                Err(StatsError::LevelOutOfRange(level))
            );
        }
        assert!(matches!(
            task_bootstrap(&tasks, 10, 0, f64::NAN),
            Err(StatsError::LevelOutOfRange(_))
        ));
        assert_eq!(quantile_linear(&[], 0.5), Err(StatsError::EmptySample));
        assert_eq!(
            quantile_linear(&[1.0], 1.5),
            Err(StatsError::QuantileOutOfRange(1.5))
        );
        assert_eq!(
            quantile_linear(&[1.0, f64::NAN], 0.5),
            Err(StatsError::NanInSample { index: 1 })
        );
    }

    #[test]
    fn quantile_edges() {
        assert_eq!(quantile_linear(&[3.0], 0.0), Ok(3.0));
        assert_eq!(quantile_linear(&[3.0], 1.0), Ok(3.0));
        assert_eq!(quantile_linear(&[2.0, 1.0], 0.0), Ok(1.0));
        assert_eq!(quantile_linear(&[2.0, 1.0], 1.0), Ok(2.0));
        assert_eq!(quantile_linear(&[2.0, 1.0], 0.5), Ok(1.5));
    }

    /// The first resamples of `task_bootstrap(.., 20, 0, ..)` over five tasks.
    /// `tests/stats_reference.rs` feeds the same indices to numpy, so a
    /// change of the random stream must fail here first.
    const INDICES_5_TASKS_SEED_0: [[usize; 5]; 20] = [
        [3, 2, 3, 0, 4],
        [2, 4, 4, 4, 0],
        [4, 3, 2, 1, 3],
        [3, 0, 2, 3, 4],
        [4, 3, 2, 3, 4],
        [4, 4, 2, 3, 3],
        [1, 1, 2, 0, 4],
        [0, 2, 2, 0, 2],
        [2, 1, 2, 1, 4],
        [4, 1, 3, 1, 0],
        [2, 0, 1, 3, 2],
        [1, 3, 0, 4, 4],
        [2, 2, 3, 1, 1],
        [0, 3, 1, 4, 2],
        [4, 0, 3, 1, 3],
        [3, 2, 1, 1, 0],
        [0, 2, 2, 1, 4],
        [4, 2, 3, 2, 4],
        [1, 4, 0, 4, 1],
        [3, 2, 2, 0, 2],
    ];

    #[test]
    fn resampling_stream_is_stable() {
        let got = collect_indices(5, 20, 0);
        let want: Vec<Vec<usize>> = INDICES_5_TASKS_SEED_0.iter().map(|r| r.to_vec()).collect();
        assert_eq!(got, want);
    }
}
