//! What one window's scores say (PROTOCOL.md section 4): the expert
//! percentile, the score dispersion and the expert-to-alternative contrast.

use plannable_results::diagnostics::range::WindowScores;

/// The expert percentile `q = 100 / M * #{i : J(a_i) < J(a_expert)}` over the
/// `M` alternatives' scores. Ties do not beat the expert; chance is 50; lower
/// is better.
pub fn expert_percentile(expert: f64, alternatives: &[f64]) -> f64 {
    assert!(!alternatives.is_empty(), "at least one alternative");
    let better = alternatives.iter().filter(|&&j| j < expert).count();
    100.0 * better as f64 / alternatives.len() as f64
}

/// Measures a window from the expert's and the alternatives' scores.
pub fn window_scores(expert: f64, alternatives: &[f64]) -> WindowScores {
    let all_mean = (expert + alternatives.iter().sum::<f64>()) / (alternatives.len() + 1) as f64;
    let min_score = alternatives.iter().copied().fold(expert, f64::min);
    let alternative_mean = alternatives.iter().sum::<f64>() / alternatives.len() as f64;
    WindowScores {
        percentile: expert_percentile(expert, alternatives),
        expert_score: expert,
        alternative_mean,
        min_score,
        dispersion: relative(all_mean - min_score, all_mean),
        contrast: relative(alternative_mean - expert, alternative_mean),
    }
}

/// `num / den`, 0 when the denominator is 0 (all scores 0: no spread).
fn relative(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        0.0
    } else {
        num / den
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_counts_strictly_better_alternatives() {
        // Hand-built: expert 0.5; alternatives 0.1, 0.5 (tie), 0.5 (tie), 0.9.
        assert_eq!(expert_percentile(0.5, &[0.1, 0.5, 0.5, 0.9]), 25.0);
        // All tied: the expert is not beaten.
        assert_eq!(expert_percentile(0.3, &[0.3; 10]), 0.0);
        assert_eq!(expert_percentile(1.0, &[0.0; 4]), 100.0);
        assert_eq!(expert_percentile(0.0, &[0.1, 0.2]), 0.0);
    }

    #[test]
    fn dispersion_and_contrast() {
        let s = window_scores(0.2, &[0.4, 0.6]);
        // mean of all = 0.4, min = 0.2 -> (0.4 - 0.2) / 0.4 = 0.5.
        assert!((s.dispersion - 0.5).abs() < 1e-12);
        // alternatives' mean 0.5 -> (0.5 - 0.2) / 0.5 = 0.6.
        assert!((s.contrast - 0.6).abs() < 1e-12);
        assert_eq!(s.percentile, 0.0);
        let flat = window_scores(0.0, &[0.0, 0.0]);
        assert_eq!((flat.dispersion, flat.contrast), (0.0, 0.0));
    }
}
