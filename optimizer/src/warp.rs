//! Output warping: the Yeo–Johnson power transform of the (standardised) observations, its λ
//! chosen by maximum likelihood under a normal model (golden-section search on [−2, 4]), so that
//! a few huge values (heavy tails, e.g. Rosenbrock's) no longer set the GP's scale. Monotone
//! increasing, so maxima stay maxima; the recommendation is always read off the raw values.

/// The Yeo–Johnson transform of `y` with parameter `lambda`.
pub fn yeo_johnson(y: f64, lambda: f64) -> f64 {
    if y >= 0.0 {
        if lambda.abs() < 1e-9 {
            y.ln_1p()
        } else {
            ((y + 1.0).powf(lambda) - 1.0) / lambda
        }
    } else if (lambda - 2.0).abs() < 1e-9 {
        -(-y).ln_1p()
    } else {
        -((1.0 - y).powf(2.0 - lambda) - 1.0) / (2.0 - lambda)
    }
}

/// The inverse of [`yeo_johnson`].
pub fn inverse_yeo_johnson(t: f64, lambda: f64) -> f64 {
    if t >= 0.0 {
        if lambda.abs() < 1e-9 {
            t.exp_m1()
        } else {
            (lambda * t + 1.0).max(0.0).powf(1.0 / lambda) - 1.0
        }
    } else if (lambda - 2.0).abs() < 1e-9 {
        -(-t).exp_m1()
    } else {
        1.0 - (1.0 - (2.0 - lambda) * t)
            .max(0.0)
            .powf(1.0 / (2.0 - lambda))
    }
}

/// The profile log-likelihood of λ for standardised `z`.
fn profile(z: &[f64], lambda: f64) -> f64 {
    let n = z.len() as f64;
    let t: Vec<f64> = z.iter().map(|v| yeo_johnson(*v, lambda)).collect();
    let mean = t.iter().sum::<f64>() / n;
    let var = t.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    if !(var > 0.0 && var.is_finite()) {
        return f64::NEG_INFINITY;
    }
    let jac: f64 = z.iter().map(|v| v.signum() * v.abs().ln_1p()).sum();
    -0.5 * n * var.ln() + (lambda - 1.0) * jac
}

/// Standardise `y`, pick λ, and return the warped values (not restandardised: the GP does that)
/// and λ. Fewer than three distinct values are returned standardised only (λ = 1 is the
/// identity).
pub fn warp(y: &[f64]) -> (Vec<f64>, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    if sd.is_nan() || sd <= 1e-12 * mean.abs().max(1.0) || y.len() < 3 {
        return (y.to_vec(), 1.0);
    }
    let z: Vec<f64> = y.iter().map(|v| (v - mean) / sd).collect();
    let (mut a, mut b) = (-2.0f64, 4.0f64);
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - ratio * (b - a);
    let mut d = a + ratio * (b - a);
    let (mut fc, mut fd) = (profile(&z, c), profile(&z, d));
    for _ in 0..40 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - ratio * (b - a);
            fc = profile(&z, c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + ratio * (b - a);
            fd = profile(&z, d);
        }
    }
    let lambda = 0.5 * (a + b);
    (z.iter().map(|v| yeo_johnson(*v, lambda)).collect(), lambda)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_transform_is_monotone_and_tames_a_heavy_tail() {
        for lambda in [-1.5, 0.0, 0.5, 1.0, 2.0, 3.5] {
            let mut prev = f64::NEG_INFINITY;
            for i in -50..=50 {
                let v = yeo_johnson(f64::from(i) * 0.3, lambda);
                assert!(v > prev, "λ {lambda} at {i}");
                prev = v;
            }
        }
        for lambda in [-1.5, 0.0, 0.5, 2.0, 3.5] {
            for v in [-3.0, -0.2, 0.0, 0.4, 2.5] {
                let back = inverse_yeo_johnson(yeo_johnson(v, lambda), lambda);
                assert!((back - v).abs() < 1e-9, "λ {lambda}: {v} -> {back}");
            }
        }
        assert!((yeo_johnson(0.7, 1.0) - 0.7).abs() < 1e-12);
        assert!((yeo_johnson(-0.7, 1.0) + 0.7).abs() < 1e-12);
        // A minimised heavy-tailed objective, seen as a maximisation: a long left tail.
        let y: Vec<f64> = (0..40).map(|i| -(f64::from(i) * 0.25).powi(4)).collect();
        let (w, lambda) = warp(&y);
        assert!(lambda > 1.0, "λ {lambda}");
        let skew = |v: &[f64]| {
            let n = v.len() as f64;
            let m = v.iter().sum::<f64>() / n;
            let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
            v.iter().map(|x| ((x - m) / s).powi(3)).sum::<f64>() / n
        };
        assert!(
            skew(&w).abs() < 0.5 * skew(&y).abs(),
            "{} vs {}",
            skew(&w),
            skew(&y)
        );
        // Order kept.
        for i in 1..y.len() {
            assert!(w[i] < w[i - 1]);
        }
    }
}
