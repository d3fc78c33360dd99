//! Targets of closed-loop planning (PROTOCOL.md section 5): the goal (the
//! final point of an expert rollout) or a subgoal (localise the current state
//! on the demonstration, advance `L` control steps, cap at the final point;
//! no distance threshold).

use serde::{Deserialize, Serialize};

/// Where the target comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum TargetSpec {
    /// The demonstration state `lookahead` control steps past the nearest one.
    Subgoal {
        /// Target lookahead `L` in control steps.
        lookahead: usize,
    },
    /// The final point of an expert rollout.
    Goal {
        /// Which reset's expert rollout.
        reset: GoalReset,
    },
}

/// Which expert rollout a goal comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum GoalReset {
    /// The same reset as the episode.
    #[default]
    Same,
    /// Another reset of the task: the next episode's seed.
    Other,
}

impl TargetSpec {
    /// A short name for tables, e.g. `subgoal L=5` or `goal (other reset)`.
    pub fn label(&self) -> String {
        match self {
            TargetSpec::Subgoal { lookahead } => format!("subgoal L={lookahead}"),
            TargetSpec::Goal {
                reset: GoalReset::Same,
            } => "goal".into(),
            TargetSpec::Goal {
                reset: GoalReset::Other,
            } => "goal (other reset)".into(),
        }
    }
}

/// Localisation: the index of the highest of `similarities` (the current
/// state's similarity to each demonstration point; the earliest wins ties).
pub fn most_similar(similarities: &[f64]) -> usize {
    assert!(
        !similarities.is_empty(),
        "a demonstration has at least its first point"
    );
    let mut best = 0;
    let mut best_sim = f64::NEG_INFINITY;
    for (i, &s) in similarities.iter().enumerate() {
        if s > best_sim {
            best = i;
            best_sim = s;
        }
    }
    best
}

/// The subgoal index: `lookahead` past `nearest`, capped at the final point.
pub fn subgoal_index(nearest: usize, lookahead: usize, demo_len: usize) -> usize {
    (nearest + lookahead).min(demo_len - 1)
}

/// Where a target lies on its demonstration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Located {
    /// The demonstration point the current state was localised at
    /// (subgoals; `None` for goals, which are not localised).
    pub nearest: Option<usize>,
    /// The targeted demonstration point.
    pub target: usize,
}

/// The target on `demo` for `spec` given the current state; goals always
/// pick the final point.
pub fn locate<S>(
    spec: &TargetSpec,
    demo: &[S],
    current: &S,
    similarity: impl Fn(&S, &S) -> f64,
) -> Located {
    let similarities: Vec<f64> = demo.iter().map(|d| similarity(current, d)).collect();
    locate_by_similarity(spec, &similarities)
}

/// [`locate`] from the current state's similarity to every demonstration
/// point, computed by the caller (e.g. on a device).
pub fn locate_by_similarity(spec: &TargetSpec, similarities: &[f64]) -> Located {
    match spec {
        TargetSpec::Subgoal { lookahead } => {
            let nearest = most_similar(similarities);
            Located {
                nearest: Some(nearest),
                target: subgoal_index(nearest, *lookahead, similarities.len()),
            }
        }
        TargetSpec::Goal { .. } => Located {
            nearest: None,
            target: similarities.len() - 1,
        },
    }
}

/// The Euclidean distance of two states.
pub fn euclidean(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Negative Euclidean distance: the similarity of two states for the
/// exact-dynamics planner.
pub fn neg_euclidean(a: &[f64], b: &[f64]) -> f64 {
    -a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim(a: &f64, b: &f64) -> f64 {
        -(a - b).abs()
    }

    #[test]
    fn subgoals_advance_from_the_nearest_point_and_cap_at_the_end() {
        let demo = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let spec = TargetSpec::Subgoal { lookahead: 2 };
        let at = |current: f64| locate(&spec, &demo, &current, sim);
        assert_eq!(
            at(1.2),
            Located {
                nearest: Some(1),
                target: 3
            }
        );
        assert_eq!(at(4.6).target, 5, "capped");
        assert_eq!(at(-9.0).target, 2, "no distance threshold");
        let goal = TargetSpec::Goal {
            reset: GoalReset::Same,
        };
        assert_eq!(
            locate(&goal, &demo, &0.0, sim),
            Located {
                nearest: None,
                target: 5
            }
        );
    }

    #[test]
    fn ties_pick_the_earliest_point() {
        let demo = [1.0, 0.0, 1.0];
        assert_eq!(most_similar(&demo.map(|d| sim(&1.0, &d))), 0);
    }

    #[test]
    fn precomputed_similarities_give_the_same_targets() {
        let demo = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        for spec in [
            TargetSpec::Subgoal { lookahead: 2 },
            TargetSpec::Goal {
                reset: GoalReset::Other,
            },
        ] {
            for current in [-9.0, 1.2, 4.6] {
                let sims: Vec<f64> = demo.iter().map(|d| sim(&current, d)).collect();
                assert_eq!(
                    locate_by_similarity(&spec, &sims),
                    locate(&spec, &demo, &current, sim)
                );
            }
        }
    }

    #[test]
    fn euclidean_similarity_orders_by_distance() {
        assert!(neg_euclidean(&[0.0, 0.0], &[3.0, 4.0]) == -5.0);
        assert!(neg_euclidean(&[0.0], &[1.0]) > neg_euclidean(&[0.0], &[2.0]));
    }
}
