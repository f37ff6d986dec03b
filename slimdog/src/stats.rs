//! The statistics of `slimdog report`: medians, a bootstrap interval for a difference of
//! medians, the Mann-Whitney rank test, and the dominant period of a signal. Deterministic:
//! the bootstrap draws from a fixed-seed generator, so the same runs give the same report.

/// The median of the finite values of `v` (NaN when none).
pub fn median(v: &[f64]) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Smallest and largest finite value (infinities when none).
pub fn spread(v: &[f64]) -> (f64, f64) {
    v.iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
}

/// SplitMix64: a small, fixed-seed generator for the bootstrap.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Bootstrap resamples of [`median_difference`].
pub const BOOTSTRAP_RESAMPLES: usize = 4000;

/// The difference of medians `median(a) - median(b)` and its 95 % percentile-bootstrap
/// interval (each group resampled with replacement, [`BOOTSTRAP_RESAMPLES`] times, a fixed
/// seed). None when a group is empty.
pub fn median_difference(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64)> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let effect = median(a) - median(b);
    let mut rng = SplitMix(0x005e_ed0f_b007);
    let mut diffs = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    let mut ra = vec![0.0; a.len()];
    let mut rb = vec![0.0; b.len()];
    for _ in 0..BOOTSTRAP_RESAMPLES {
        for x in ra.iter_mut() {
            *x = a[rng.below(a.len())];
        }
        for x in rb.iter_mut() {
            *x = b[rng.below(b.len())];
        }
        diffs.push(median(&ra) - median(&rb));
    }
    diffs.sort_by(f64::total_cmp);
    let at = |q: f64| diffs[((q * (diffs.len() - 1) as f64).round() as usize).min(diffs.len() - 1)];
    Some((effect, at(0.025), at(0.975)))
}

/// The two-sided p-value of the Mann-Whitney U test of `a` against `b` (no difference in
/// location). Exact (the U distribution counted) without ties and up to 20 values a group;
/// otherwise the normal approximation with the tie correction and a continuity correction.
/// None when a group is empty.
pub fn mann_whitney_p(a: &[f64], b: &[f64]) -> Option<f64> {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 {
        return None;
    }
    // U of a: pairs (x in a, y in b) with x > y, ties counting a half.
    let mut u: f64 = 0.0;
    let mut ties = false;
    for x in a {
        for y in b {
            if x > y {
                u += 1.0;
            } else if x == y {
                u += 0.5;
                ties = true;
            }
        }
    }
    let mut all: Vec<f64> = a.iter().chain(b).copied().collect();
    all.sort_by(f64::total_cmp);
    ties |= all.windows(2).any(|w| w[0] == w[1]);
    let mean = (n1 * n2) as f64 / 2.0;
    if !ties && n1 <= 20 && n2 <= 20 {
        let counts = u_distribution(n1, n2);
        let total: f64 = counts.iter().sum();
        let u = u.round() as usize;
        let lower: f64 = counts[..=u].iter().sum::<f64>() / total;
        let upper: f64 = counts[u..].iter().sum::<f64>() / total;
        return Some((2.0 * lower.min(upper)).min(1.0));
    }
    let n = (n1 + n2) as f64;
    // Tie correction: sum over groups of equal values of t^3 - t.
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1] == all[i] {
            j += 1;
        }
        let t = (j - i + 1) as f64;
        tie_term += t * t * t - t;
        i = j + 1;
    }
    let var = (n1 * n2) as f64 / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)).max(1.0));
    if var <= 0.0 {
        return Some(1.0);
    }
    let z = ((u - mean).abs() - 0.5).max(0.0) / var.sqrt();
    Some((2.0 * (1.0 - normal_cdf(z))).min(1.0))
}

/// How many orderings of n1 + n2 distinct values give each U (0 ..= n1 n2).
fn u_distribution(n1: usize, n2: usize) -> Vec<f64> {
    // f[i][j][u]: orderings of i values of a and j of b with U = u; built up by the largest
    // value: if it is a's, it beats all j of b (u - j), else it adds nothing.
    let max = n1 * n2;
    let mut f = vec![vec![vec![0.0f64; max + 1]; n2 + 1]; n1 + 1];
    for fi in f.iter_mut() {
        fi[0][0] = 1.0;
    }
    for f0j in f[0].iter_mut() {
        f0j[0] = 1.0;
    }
    for i in 1..=n1 {
        for j in 1..=n2 {
            for u in 0..=i * j {
                let from_a = if u >= j { f[i - 1][j][u - j] } else { 0.0 };
                let from_b = f[i][j - 1][u];
                f[i][j][u] = from_a + from_b;
            }
        }
    }
    f[n1][n2].clone()
}

/// The standard normal distribution function (Abramowitz-Stegun 7.1.26 for erf, |error| below
/// 1.5e-7).
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// The period of the strongest oscillation of `y` sampled every `dt_s`, s: the peak of the
/// periodogram of the signal less its mean and linear trend, on a fine grid of frequencies between
/// 2 / (the signal's length) and `max_hz`. None for a signal too short or without variation.
pub fn dominant_period_s(y: &[f64], dt_s: f64, max_hz: f64) -> Option<f64> {
    let n = y.len();
    if n < 8 || dt_s.is_nan() || dt_s <= 0.0 {
        return None;
    }
    // Remove the mean and a linear trend (a slow sag over the trot would otherwise put the
    // peak at the lowest frequency).
    let nf = n as f64;
    let t_mean = (nf - 1.0) / 2.0;
    let mean = y.iter().sum::<f64>() / nf;
    let (mut sty, mut stt) = (0.0, 0.0);
    for (i, v) in y.iter().enumerate() {
        let t = i as f64 - t_mean;
        sty += t * (v - mean);
        stt += t * t;
    }
    let slope = if stt > 0.0 { sty / stt } else { 0.0 };
    let centred: Vec<f64> = y
        .iter()
        .enumerate()
        .map(|(i, v)| v - mean - slope * (i as f64 - t_mean))
        .collect();
    if centred.iter().all(|v| v.abs() < 1e-12) {
        return None;
    }
    let length_s = n as f64 * dt_s;
    let f_min = 2.0 / length_s;
    let f_max = max_hz.min(0.5 / dt_s);
    if f_max <= f_min {
        return None;
    }
    let power = |f: f64| -> f64 {
        let w = std::f64::consts::TAU * f * dt_s;
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in centred.iter().enumerate() {
            let phase = w * i as f64;
            re += v * phase.cos();
            im -= v * phase.sin();
        }
        re * re + im * im
    };
    // A coarse grid, then a fine one around its peak.
    let steps = 1000usize;
    let step = (f_max - f_min) / steps as f64;
    let mut best = (0.0, f64::NEG_INFINITY);
    for k in 0..=steps {
        let f = f_min + step * k as f64;
        let p = power(f);
        if p > best.1 {
            best = (f, p);
        }
    }
    let centre = best.0;
    for k in 0..=200usize {
        let f = centre - step + 2.0 * step * k as f64 / 200.0;
        if f >= f_min && f <= f_max {
            let p = power(f);
            if p > best.1 {
                best = (f, p);
            }
        }
    }
    (best.0 > 0.0).then(|| 1.0 / best.0)
}

/// Ranks of `v` from 1, ties given their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let mean_rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = mean_rank;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of the pairs (x, y) whose values are both finite: the Pearson
/// correlation of their ranks (ties at their mean rank). None with fewer than 3 pairs or when
/// either side is constant.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let (x, y): (Vec<f64>, Vec<f64>) = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .unzip();
    if x.len() < 3 {
        return None;
    }
    let (rx, ry) = (ranks(&x), ranks(&y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let cov: f64 = rx.iter().zip(&ry).map(|(a, b)| (a - mx) * (b - my)).sum();
    let vx: f64 = rx.iter().map(|a| (a - mx).powi(2)).sum();
    let vy: f64 = ry.iter().map(|b| (b - my).powi(2)).sum();
    if vx <= 0.0 || vy <= 0.0 {
        return None;
    }
    Some(cov / (vx * vy).sqrt())
}

/// Holm's step-down adjustment of `p` (None: not tested, left out of the family).
pub fn holm(p: &[Option<f64>]) -> Vec<Option<f64>> {
    let mut order: Vec<(usize, f64)> = p
        .iter()
        .enumerate()
        .filter_map(|(i, v)| v.map(|v| (i, v)))
        .collect();
    order.sort_by(|x, y| x.1.total_cmp(&y.1));
    let m = order.len();
    let mut out = vec![None; p.len()];
    let mut running: f64 = 0.0;
    for (rank, (i, v)) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * v).min(1.0));
        out[*i] = Some(running);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_mann_whitney_matches_the_tables() {
        // Complete separation, 5 against 5: p = 2 / C(10, 5) = 2 / 252.
        let a = [10.0, 11.0, 12.0, 13.0, 14.0];
        let b = [1.0, 2.0, 3.0, 4.0, 5.0];
        let p = mann_whitney_p(&a, &b).unwrap();
        assert!((p - 2.0 / 252.0).abs() < 1e-12, "{p}");
        // 3 against 3, separated: 2 / 20 = 0.1 — never "shown" at 5 %.
        let p = mann_whitney_p(&[4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((p - 0.1).abs() < 1e-12, "{p}");
        // Interleaved: U = 12.5 of 25 cannot happen without ties; 1,3,5,7,9 vs 2,4,6,8,10:
        // U = 10, P(U <= 10) = 0.3452 (tables), two-sided 0.6905.
        let p = mann_whitney_p(&[1.0, 3.0, 5.0, 7.0, 9.0], &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        assert!((p - 0.690_476).abs() < 1e-5, "{p}");
        assert_eq!(mann_whitney_p(&[], &[1.0]), None);
    }

    #[test]
    fn the_normal_approximation_takes_ties() {
        let a = [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0];
        let p_same = mann_whitney_p(&a, &a).unwrap();
        // Equal groups: p = 1, to the erf approximation's accuracy (1.5e-7).
        assert!((p_same - 1.0).abs() < 1.5e-7, "{p_same}");
        let b: Vec<f64> = a.iter().map(|v| v + 10.0).collect();
        let p = mann_whitney_p(&b, &a).unwrap();
        // z = (64 - 32 - 0.5) / sqrt(8 * 8 / 12 * (17 - 48 / 240)) = 3.33: p = 0.0009.
        assert!(p < 0.001 && p > 0.0005, "{p}");
    }

    #[test]
    fn the_bootstrap_interval_holds_the_effect_and_is_repeatable() {
        let a = [10.0, 12.0, 11.0, 13.0, 9.0, 12.5];
        let b = [1.0, 2.0, 3.0, 2.5, 1.5, 2.0];
        let (e, lo, hi) = median_difference(&a, &b).unwrap();
        assert!((e - (median(&a) - median(&b))).abs() < 1e-12);
        assert!(lo <= e && e <= hi && lo > 0.0, "{lo} {e} {hi}");
        assert_eq!(median_difference(&a, &b), Some((e, lo, hi)));
        // One value a group: the interval is the point.
        assert_eq!(median_difference(&[3.0], &[1.0]), Some((2.0, 2.0, 2.0)));
    }

    #[test]
    fn the_dominant_period_of_a_sine_is_its_period() {
        let dt = 0.005;
        let y: Vec<f64> = (0..3000)
            .map(|i| {
                let t = i as f64 * dt;
                (std::f64::consts::TAU * t / 3.0).sin()
                    + 0.3 * (std::f64::consts::TAU * t * 4.0).sin()
            })
            .collect();
        let p = dominant_period_s(&y, dt, 10.0).unwrap();
        assert!((p - 3.0).abs() < 0.05, "{p}");
        assert_eq!(dominant_period_s(&[1.0; 100], dt, 10.0), None);
        // A sag (a linear drift of 6 over the signal, six times the swing) does not hide it.
        let sagging: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(i, v)| v - 0.002 * i as f64)
            .collect();
        let p = dominant_period_s(&sagging, dt, 10.0).unwrap();
        assert!((p - 3.0).abs() < 0.05, "{p}");
        // No frequency to look at: None.
        assert_eq!(dominant_period_s(&y, dt, 0.1), None);
    }

    #[test]
    fn median_and_spread_skip_what_is_not_finite() {
        assert_eq!(median(&[3.0, f64::NAN, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0]), 2.5);
        assert!(median(&[]).is_nan());
        assert_eq!(spread(&[2.0, f64::NAN, -1.0]), (-1.0, 2.0));
    }

    #[test]
    fn spearman_of_monotone_reversed_tied_and_constant_pairs() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&x, &[2.0, 4.0, 8.0, 16.0, 32.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        // Ties at their mean rank: y ranks 1.5, 1.5, 3, 4, 5.
        let r = spearman(&x, &[1.0, 1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((r - 0.9746794344808963).abs() < 1e-12, "{r}");
        assert_eq!(spearman(&x, &[1.0; 5]), None);
        assert_eq!(spearman(&[1.0, f64::NAN, 2.0], &[1.0, 2.0, 3.0]), None);
    }
}
