//! The verdicts: a comparison of two schedules judged by the rank test and the bootstrap
//! interval ([`crate::stats`]), alone or Holm-adjusted in a family of comparisons.

use crate::stats;

/// A difference between schedules is "shown" when the rank test's two-sided p-value is below
/// this and the bootstrap interval of the difference of medians excludes zero on the claimed
/// side.
pub(super) const ALPHA: f64 = 0.05;

/// The outcome of a comparison.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Verdict {
    pub(super) effect: f64,
    pub(super) low: f64,
    pub(super) high: f64,
    pub(super) p: f64,
    pub(super) text: String,
}

/// The comparison of `a` and `b` with its raw p-value; `p_adjusted` decides the verdict
/// (the Holm-adjusted p among the claims tested together, or the raw p on its own).
pub(super) fn judge_at(
    a: &[f64],
    b: &[f64],
    direction: f64,
    p_adjusted: Option<f64>,
) -> Option<Verdict> {
    let a: Vec<f64> = a.iter().copied().filter(|v| v.is_finite()).collect();
    let b: Vec<f64> = b.iter().copied().filter(|v| v.is_finite()).collect();
    let (effect, low, high) = stats::median_difference(&a, &b)?;
    let p = stats::mann_whitney_p(&a, &b)?;
    let decide = p_adjusted.unwrap_or(p);
    let (lo_dir, hi_dir) = if direction > 0.0 {
        (low, high)
    } else {
        (-high, -low)
    };
    let text = if decide < ALPHA && lo_dir > 0.0 {
        "shown".to_string()
    } else if decide < ALPHA && hi_dir < 0.0 {
        "contradicted (the opposite is shown)".to_string()
    } else {
        format!("not shown at n = {}, {}", a.len(), b.len())
    };
    Some(Verdict {
        effect,
        low,
        high,
        p,
        text,
    })
}

/// The comparison of `a` and `b` judged on its raw p-value alone.
pub(super) fn judge(a: &[f64], b: &[f64], direction: f64) -> Option<Verdict> {
    judge_at(a, b, direction, None)
}

/// The comparisons `(a, b, direction)` of a family judged together: the verdict of each on its
/// Holm-adjusted p (a p-value of each test at 5 % would give a false "shown" too often), with
/// that adjusted p. None: not tested (a side has no finite value).
pub(super) fn judge_family<'a>(
    tests: impl Iterator<Item = (&'a [f64], &'a [f64], f64)> + Clone,
) -> Vec<Option<(Verdict, f64)>> {
    let raw: Vec<Option<f64>> = tests
        .clone()
        .map(|(a, b, direction)| judge(a, b, direction).map(|v| v.p))
        .collect();
    let adjusted = stats::holm(&raw);
    tests
        .zip(&adjusted)
        .map(
            |((a, b, direction), adj)| match (judge_at(a, b, direction, *adj), adj) {
                (Some(v), Some(adj)) => Some((v, *adj)),
                _ => None,
            },
        )
        .collect()
}
