//! Acquisition arithmetic: the normal distribution's tail functions to full double precision,
//! and log expected improvement that stays finite and smooth far below the incumbent (Ament et
//! al., "Unexpected improvements to expected improvement", 2023), with its gradient.

use std::f64::consts::{PI, SQRT_2};

const FRAC_1_SQRT_PI: f64 = 0.564_189_583_547_756_3;
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// `erfc(x)` for `x ≥ 2` scaled by `exp(x²)` (the scaled complementary error function), by the
/// continued fraction `1 / (x + (1/2) / (x + 1 / (x + (3/2) / (x + ...))))`, evaluated from a
/// fixed depth upwards.
fn erfcx_cf(x: f64) -> f64 {
    let mut tail = x;
    for k in (1..=60).rev() {
        tail = x + (f64::from(k) * 0.5) / tail;
    }
    FRAC_1_SQRT_PI / tail
}

/// `erf(x)` for `|x| < 2` by its Maclaurin series.
fn erf_series(x: f64) -> f64 {
    let x2 = x * x;
    let mut term = x;
    let mut sum = x;
    for n in 1..80 {
        term *= -x2 / f64::from(n);
        let add = term / f64::from(2 * n + 1);
        sum += add;
        if add.abs() < 1e-17 * sum.abs() {
            break;
        }
    }
    2.0 * FRAC_1_SQRT_PI * sum
}

/// The complementary error function.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.0 {
        1.0 - erf_series(x)
    } else if x > 27.0 {
        0.0
    } else {
        (-x * x).exp() * erfcx_cf(x)
    }
}

/// `exp(x²) erfc(x)` for `x ≥ 0`.
fn erfcx(x: f64) -> f64 {
    if x < 2.0 {
        (x * x).exp() * (1.0 - erf_series(x))
    } else {
        erfcx_cf(x)
    }
}

/// The standard normal CDF.
pub fn norm_cdf(u: f64) -> f64 {
    0.5 * erfc(-u / SQRT_2)
}

/// The standard normal density.
pub fn norm_pdf(u: f64) -> f64 {
    (-0.5 * u * u - LN_SQRT_2PI).exp()
}

/// `ln h(u)` with `h(u) = φ(u) + u Φ(u)` (expected improvement of a unit normal over `−u`), and
/// its derivative `Φ(u) / h(u)`. Below −1 it uses `h(u) = φ(u) (1 − t √(π/2) erfcx(t/√2))`,
/// `t = −u`, and for very negative `u` the asymptotic series of the bracket.
pub fn log_h(u: f64) -> (f64, f64) {
    if u > -1.0 {
        let cdf = norm_cdf(u);
        let h = norm_pdf(u) + u * cdf;
        return (h.ln(), cdf / h);
    }
    let t = -u;
    let ln_pdf = -0.5 * u * u - LN_SQRT_2PI;
    // Mills ratio Φ(u)/φ(u).
    let mills = (PI / 2.0).sqrt() * erfcx(t / SQRT_2);
    let bracket = if t > 40.0 {
        let i2 = 1.0 / (t * t);
        i2 * (1.0 - 3.0 * i2 + 15.0 * i2 * i2 - 105.0 * i2 * i2 * i2)
    } else {
        1.0 - t * mills
    };
    (ln_pdf + bracket.ln(), mills / bracket)
}

/// Log expected improvement over `best` (maximising) at a point with posterior mean `mu` and
/// standard deviation `sigma`, and its gradient from the gradients of `mu` and `sigma`.
pub fn log_ei(mu: f64, sigma: f64, best: f64, dmu: &[f64], dsigma: &[f64]) -> (f64, Vec<f64>) {
    let sigma = sigma.max(1e-12);
    let u = (mu - best) / sigma;
    let (lh, dlh) = log_h(u);
    let g = dmu
        .iter()
        .zip(dsigma)
        .map(|(dm, ds)| ds / sigma + dlh * (dm - u * ds) / sigma)
        .collect();
    (sigma.ln() + lh, g)
}

/// Log expected improvement without the gradient.
pub fn log_ei_value(mu: f64, sigma: f64, best: f64) -> f64 {
    let sigma = sigma.max(1e-12);
    sigma.ln() + log_h((mu - best) / sigma).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_matches_known_values() {
        // Reference values of erfc to 15 digits.
        for (x, want) in [
            (0.0, 1.0),
            (0.5, 0.479_500_122_186_953_5),
            (1.0, 0.157_299_207_050_285_1),
            (1.999, 0.004_698_443_348_629_488),
            (2.0, 0.004_677_734_981_047_266),
            (3.0, 2.209_049_699_858_544e-5),
            (5.0, 1.537_459_794_428_035e-12),
            (-1.0, 1.842_700_792_949_715),
        ] {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "erfc({x}) = {got}, want {want}"
            );
        }
    }

    #[test]
    fn log_h_is_continuous_accurate_and_its_derivative_right() {
        // Direct where it is accurate.
        for u in [-0.9, 0.0, 0.7, 3.0] {
            let h = norm_pdf(u) + u * norm_cdf(u);
            assert!((log_h(u).0 - h.ln()).abs() < 1e-12);
        }
        // Across the switch points and deep in the tail, against finite differences.
        for u in [-1.0 - 1e-9, -1.0 + 1e-9, -5.0, -20.0, -39.9, -40.1, -300.0] {
            let (v, dv) = log_h(u);
            assert!(v.is_finite() && dv.is_finite(), "{u}: {v} {dv}");
            let e = 1e-6 * u.abs().max(1.0);
            let fd = (log_h(u + e).0 - log_h(u - e).0) / (2.0 * e);
            assert!(
                (fd - dv).abs() < 1e-5 * dv.abs().max(1.0),
                "{u}: {fd} vs {dv}"
            );
        }
        assert!((log_h(-1.0 - 1e-12).0 - log_h(-1.0 + 1e-12).0).abs() < 1e-9);
        // Across the switch to the asymptotic series the step is the slope's (≈ 40 × 2e-9).
        let (a, b) = (log_h(-40.0 - 1e-9), log_h(-40.0 + 1e-9));
        // (The continued fraction's last digits make the bracket's relative error ~1e-10 there.)
        assert!((b.0 - a.0 - 2e-9 * a.1).abs() < 1e-9, "{a:?} {b:?}");
        // Asymptotically ln h(u) ≈ ln φ(u) − 2 ln |u|.
        let u = -1000.0f64;
        assert!((log_h(u).0 - (-0.5 * u * u - LN_SQRT_2PI - 2.0 * u.abs().ln())).abs() < 1e-5);
    }
}
