//! One shape for the diagnostics' curves (PROTOCOL.md section 4): at each
//! target lookahead, a point averaging the records at that lookahead within
//! each task, then over tasks with equal weight ([`task_weighted_mean`]);
//! the same points for every task on its own; and what a curve reads off its
//! points (the range's `P*`).

use std::collections::BTreeMap;

use serde::Serialize;

/// One measurement at one lookahead in one task (a window's scores, a
/// transition's errors): what curves average.
pub trait Record {
    /// The task it was measured in.
    fn task(&self) -> &str;
    /// The target lookahead `L`.
    fn lookahead(&self) -> usize;
}

/// One point of a curve: the averages of the records at one lookahead.
pub trait Point: Serialize {
    /// What a curve reads off its points besides them (the range's `P*` at
    /// each threshold); `()` for nothing.
    type Reading: Serialize + Clone + std::fmt::Debug + PartialEq;
    /// What a task's curve says about the task besides its name (the
    /// range's expert-episode length); `()` for nothing.
    type TaskFacts: Serialize + Clone + std::fmt::Debug + PartialEq;
    /// What [`Point::count`] counts, as tables name it: `windows`, `transitions`.
    const COUNTED: &'static str;

    /// The target lookahead `L`.
    fn lookahead(&self) -> usize;
    /// The long table's columns after `lookahead`.
    fn columns() -> &'static [&'static str];
    /// The cells of those columns, at the long table's precision.
    fn cells(&self) -> Vec<String>;
    /// The value the summary tables show (the percentile, the rate in
    /// percent, the error in mm); `None` without a record.
    fn shown(&self) -> Option<f64>;
    /// The records it averages.
    fn count(&self) -> usize;
}

/// Which curve of a result a curve is: its model (with its horizon or
/// protocol) or its estimate.
pub trait CurveKey {
    /// The long table's columns naming the curve.
    fn columns() -> &'static [&'static str];
    /// The cells of those columns.
    fn cells(&self) -> Vec<String>;
}

/// One curve: its key, its points over tasks with equal weight, what they
/// read, and the same per task. Serialised flat: the key's fields, `points`,
/// the reading's fields, `tasks`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve<K, P: Point> {
    /// Which curve.
    #[serde(flatten)]
    pub key: K,
    /// Over tasks with equal weight, by increasing lookahead.
    pub points: Vec<P>,
    /// What the points read.
    #[serde(flatten)]
    pub reading: P::Reading,
    /// Per task, in task order.
    pub tasks: Vec<TaskCurve<P>>,
}

/// One task's curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskCurve<P: Point> {
    /// The task.
    pub task: String,
    /// What the curve says about the task.
    #[serde(flatten)]
    pub facts: P::TaskFacts,
    /// By increasing lookahead.
    pub points: Vec<P>,
    /// What the points read.
    #[serde(flatten)]
    pub reading: P::Reading,
}

/// The curve `key` of `records`: at each of `lookaheads`, `point(L, at)` of
/// the records `at` that lookahead, over all tasks and for each of `tasks`
/// (with its facts) alone; `read` gives each list of points its reading.
pub fn curve_of<K, P: Point, R: Record>(
    key: K,
    lookaheads: &[usize],
    tasks: Vec<(String, P::TaskFacts)>,
    records: &[&R],
    point: impl Fn(usize, &[&R]) -> P,
    read: impl Fn(&[P]) -> P::Reading,
) -> Curve<K, P> {
    let points_for = |task: Option<&str>| -> Vec<P> {
        lookaheads
            .iter()
            .map(|&l| {
                let at: Vec<&R> = records
                    .iter()
                    .copied()
                    .filter(|r| r.lookahead() == l && task.is_none_or(|t| r.task() == t))
                    .collect();
                point(l, &at)
            })
            .collect()
    };
    let tasks = tasks
        .into_iter()
        .map(|(task, facts)| {
            let points = points_for(Some(&task));
            TaskCurve {
                reading: read(&points),
                task,
                facts,
                points,
            }
        })
        .collect();
    let points = points_for(None);
    Curve {
        key,
        reading: read(&points),
        points,
        tasks,
    }
}

/// The mean of `value` over `records` by task, then over tasks with equal
/// weight; and how many tasks the records cover.
pub fn mean_over_tasks<R: Record>(
    records: &[&R],
    value: impl Fn(&R) -> f64,
) -> (Option<f64>, usize) {
    let (_, counts, mean) = task_weighted_mean(records.iter().map(|r| (r.task(), value(r))));
    (mean, counts.len())
}

/// The tasks of `records`, sorted, each once.
pub fn tasks_of<R: Record>(records: &[&R]) -> Vec<String> {
    let mut tasks: Vec<String> = records.iter().map(|r| r.task().to_string()).collect();
    tasks.sort_unstable();
    tasks.dedup();
    tasks
}

/// Mean of `values` by key, then the equal-weight mean over keys: returns
/// `(per key mean, count per key, mean over keys)`.
pub fn task_weighted_mean<'a>(
    values: impl IntoIterator<Item = (&'a str, f64)>,
) -> (BTreeMap<String, f64>, BTreeMap<String, usize>, Option<f64>) {
    let mut sums: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for (task, v) in values {
        let e = sums.entry(task.to_string()).or_default();
        e.0 += v;
        e.1 += 1;
    }
    let means: BTreeMap<String, f64> = sums
        .iter()
        .map(|(t, (s, n))| (t.clone(), s / *n as f64))
        .collect();
    let counts = sums.iter().map(|(t, (_, n))| (t.clone(), *n)).collect();
    let overall = (!means.is_empty()).then(|| means.values().sum::<f64>() / means.len() as f64);
    (means, counts, overall)
}

/// A value with `digits` decimals, or `-` where there is none.
pub fn cell(value: Option<f64>, digits: usize) -> String {
    value.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Hit {
        task: &'static str,
        lookahead: usize,
        value: f64,
    }

    impl Record for Hit {
        fn task(&self) -> &str {
            self.task
        }
        fn lookahead(&self) -> usize {
            self.lookahead
        }
    }

    fn hit(task: &'static str, lookahead: usize, value: f64) -> Hit {
        Hit {
            task,
            lookahead,
            value,
        }
    }

    #[derive(Debug, PartialEq, Serialize)]
    struct Mean {
        lookahead: usize,
        mean: Option<f64>,
        records: usize,
    }

    impl Point for Mean {
        type Reading = ();
        type TaskFacts = ();
        const COUNTED: &'static str = "records";
        fn lookahead(&self) -> usize {
            self.lookahead
        }
        fn columns() -> &'static [&'static str] {
            &["mean", "records"]
        }
        fn cells(&self) -> Vec<String> {
            vec![cell(self.mean, 2), self.records.to_string()]
        }
        fn shown(&self) -> Option<f64> {
            self.mean
        }
        fn count(&self) -> usize {
            self.records
        }
    }

    fn mean(lookahead: usize, at: &[&Hit]) -> Mean {
        Mean {
            lookahead,
            mean: mean_over_tasks(at, |h| h.value).0,
            records: at.len(),
        }
    }

    #[test]
    fn points_weight_tasks_equally_and_tasks_keep_their_own() {
        let hits = [
            hit("b", 1, 90.0),
            hit("a", 1, 0.0),
            hit("a", 1, 0.0),
            hit("a", 1, 0.0),
            hit("a", 5, 3.0),
        ];
        let records: Vec<&Hit> = hits.iter().collect();
        let tasks = tasks_of(&records).into_iter().map(|t| (t, ())).collect();
        let curve = curve_of("m", &[1, 5, 10], tasks, &records, mean, |_| ());
        let means: Vec<Option<f64>> = curve.points.iter().map(|p| p.mean).collect();
        assert_eq!(means, vec![Some(45.0), Some(3.0), None]);
        assert_eq!(curve.points[0].records, 4);
        assert_eq!(curve.tasks.len(), 2);
        assert_eq!(
            (
                curve.tasks[0].task.as_str(),
                curve.tasks[0].points[0].records
            ),
            ("a", 3)
        );
        assert_eq!(curve.tasks[1].points[1].mean, None);
    }

    #[test]
    fn nothing_to_read_adds_no_field() {
        #[derive(Serialize)]
        struct Key {
            model: &'static str,
        }
        let curve: Curve<Key, Mean> = curve_of(
            Key { model: "m" },
            &[1],
            vec![("a".to_string(), ())],
            &[&hit("a", 1, 2.0)],
            mean,
            |_| (),
        );
        assert_eq!(
            serde_json::to_string(&curve).unwrap(),
            r#"{"model":"m","points":[{"lookahead":1,"mean":2.0,"records":1}],"tasks":[{"task":"a","points":[{"lookahead":1,"mean":2.0,"records":1}]}]}"#
        );
    }

    #[test]
    fn tasks_get_equal_weight() {
        let values = [("a", 0.0), ("a", 0.0), ("a", 0.0), ("b", 90.0)];
        let (means, counts, overall) = task_weighted_mean(values.iter().map(|(t, v)| (*t, *v)));
        assert_eq!(means["a"], 0.0);
        assert_eq!(counts["a"], 3);
        assert_eq!(overall, Some(45.0));
    }

    #[test]
    fn cells_have_their_digits_or_a_dash() {
        assert_eq!(cell(Some(1.234_56), 2), "1.23");
        assert_eq!(cell(None, 2), "-");
    }
}
