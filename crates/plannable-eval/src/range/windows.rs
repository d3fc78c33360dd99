//! Which starting points of an expert episode a range measurement uses
//! (PROTOCOL.md section 4).
//!
//! A window starts at control step `t = floor(f * n)` of an episode of `n`
//! blocks for each episode fraction `f` (0.15, 0.35, 0.50, 0.65, 0.85);
//! fractions that land on the same block give one window. A window needs the
//! 4-state history (`t >= history - 1`) and the expert's next `K` blocks with
//! the protocol's strict rule `t + K < n`. Under a K sweep the rule is
//! applied with the largest `K`, so every `K` sees the same windows (the
//! matched-window rule). Lookahead `L` uses the window only if the target
//! state `t + L` exists (`t + L <= n`): targets beyond the episode are
//! omitted, never clamped. With fixed windows, only windows valid for the
//! largest `L` are kept, so every `L` averages over the same windows.

/// The starting blocks `t` of an `n`-block episode's windows: one per
/// distinct `floor(f * n)`, kept if the history fits (`t + 1 >= history`)
/// and the longest rollout too (`t + max_horizon < n`), and, when
/// `fixed_for` is `Some(L_max)`, if the farthest target exists
/// (`t + L_max <= n`).
pub fn window_starts(
    n: usize,
    fractions: &[f64],
    history: usize,
    max_horizon: usize,
    fixed_for: Option<usize>,
) -> Vec<usize> {
    let mut starts: Vec<usize> = fractions
        .iter()
        .map(|f| (f * n as f64).floor() as usize)
        .filter(|&t| t + 1 >= history && t + max_horizon < n)
        .filter(|&t| fixed_for.is_none_or(|l| t + l <= n))
        .collect();
    starts.dedup();
    starts
}

/// Whether the target `lookahead` blocks after `t` exists in an `n`-block episode.
pub fn target_exists(t: usize, lookahead: usize, n: usize) -> bool {
    t + lookahead <= n
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_results::diagnostics::range::DEFAULT_FRACTIONS;

    #[test]
    fn windows_sit_at_the_fractions() {
        // n = 40: 0.15 -> 6, 0.35 -> 14, 0.5 -> 20, 0.65 -> 26, 0.85 -> 34.
        assert_eq!(
            window_starts(40, &DEFAULT_FRACTIONS, 4, 5, None),
            vec![6, 14, 20, 26, 34]
        );
    }

    #[test]
    fn history_and_rollout_must_fit() {
        // n = 20: 3, 7, 10, 13, 17. History of 4 needs t >= 3; K = 5 needs t + 5 < 20.
        assert_eq!(
            window_starts(20, &DEFAULT_FRACTIONS, 4, 5, None),
            vec![3, 7, 10, 13]
        );
        // Matched across K in {5, 10}: the K = 10 rule decides for both.
        assert_eq!(
            window_starts(20, &DEFAULT_FRACTIONS, 4, 10, None),
            vec![3, 7]
        );
        // Strict: t + K = n is not valid.
        assert!(!window_starts(20, &[0.75], 4, 5, None).contains(&15));
        assert!(window_starts(21, &[0.75], 4, 5, None).contains(&15));
    }

    #[test]
    fn fixed_windows_keep_only_those_reaching_the_farthest_target() {
        assert_eq!(
            window_starts(40, &DEFAULT_FRACTIONS, 4, 5, Some(20)),
            vec![6, 14, 20]
        );
    }

    #[test]
    fn short_episodes_give_one_window_per_block() {
        // n = 8: 1, 2, 4, 5, 6 -> history 2 keeps 1.., K = 1 needs t < 7.
        assert_eq!(
            window_starts(8, &DEFAULT_FRACTIONS, 2, 1, None),
            vec![1, 2, 4, 5, 6]
        );
        // n = 6: 0, 2, 3, 3, 5 -> duplicates collapse.
        assert_eq!(
            window_starts(6, &DEFAULT_FRACTIONS, 1, 0, None),
            vec![0, 2, 3, 5]
        );
    }

    #[test]
    fn targets_beyond_the_episode_are_omitted() {
        assert!(target_exists(10, 10, 20));
        assert!(!target_exists(11, 10, 20));
    }
}
