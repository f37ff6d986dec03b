//! Kernel values: the Matérn 5/2 and squared-exponential kernels on scaled squared distances,
//! with the factor of their derivatives, and the inline exponential that lets kernel loops
//! vectorise.

use slimdog_config::Kernel;

pub(super) const SQRT5: f64 = 2.236_067_977_499_79;

/// `exp(x)` for `x ≤ 0` (the kernels' arguments), inline so that kernel loops vectorise:
/// `x = k ln 2 + r` with `|r| ≤ ln 2 / 2` (ln 2 split in two parts for an exact product), a
/// degree-13 Taylor polynomial of `e^r` (truncation below 3e-17 relative), and `2^k` put in the
/// exponent bits. Relative error within a few ulp; below −708 it returns 0 (the kernel values are
/// then far below any jitter).
#[inline]
pub(super) fn exp_neg(x: f64) -> f64 {
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52: adding it rounds to an integer
    // Branch-free (so loops over many values vectorise): below −708 the result is e^−708.
    let x = x.max(-708.0);
    let t = x * std::f64::consts::LOG2_E + ROUND;
    let k = t - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // t's low mantissa bits hold k (two's complement): 2^k from integer adds and a shift.
    let ki = t.to_bits().wrapping_sub(ROUND.to_bits());
    let bits = ki.wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}

/// Kernel value and the common factor of its derivatives, from the scaled squared distance
/// `r2 = Σ (Δ_k / ℓ_k)²`: `∂k/∂ln ℓ_k = c Δ_k² / ℓ_k²` and `∂k/∂a_k = −c Δ_k / ℓ_k²`.
#[inline]
pub(super) fn kernel_r2(kind: Kernel, r2: f64, sf2: f64) -> (f64, f64) {
    match kind {
        Kernel::Matern52 => {
            let r = r2.sqrt();
            let e = exp_neg(-SQRT5 * r);
            let k = sf2 * (1.0 + SQRT5 * r + 5.0 / 3.0 * r2) * e;
            (k, sf2 * 5.0 / 3.0 * (1.0 + SQRT5 * r) * e)
        }
        Kernel::SquaredExponential => {
            let k = sf2 * exp_neg(-0.5 * r2);
            (k, k)
        }
    }
}

/// The squared distance of `a` and `b` scaled by the inverse squared lengthscales `inv_l2`:
/// `Σ (a_k − b_k)² / ℓ_k²`.
#[inline]
pub(super) fn scaled_r2(a: &[f64], b: &[f64], inv_l2: &[f64]) -> f64 {
    let mut r2 = 0.0;
    for k in 0..a.len() {
        let d = a[k] - b[k];
        r2 += d * d * inv_l2[k];
    }
    r2
}

/// One row of a block of cross-kernel values: the kernel between `xi` and each of `row.len()`
/// points whose coordinates `coords` holds by dimension (`coords[k * m + c]` is coordinate k of
/// point c, `m = row.len()`), so that each step runs over contiguous values (and vectorises):
/// the scaled squared distances, then the kernel.
#[inline]
pub(super) fn cross_row(
    kind: Kernel,
    sf2: f64,
    xi: &[f64],
    inv_l2: &[f64],
    coords: &[f64],
    row: &mut [f64],
) {
    let m = row.len();
    row.fill(0.0);
    for k in 0..inv_l2.len() {
        let (xk, w) = (xi[k], inv_l2[k]);
        for (r, zc) in row.iter_mut().zip(&coords[k * m..(k + 1) * m]) {
            let diff = zc - xk;
            *r += diff * diff * w;
        }
    }
    match kind {
        Kernel::Matern52 => {
            for r in row.iter_mut() {
                let r2 = *r;
                let rr = r2.sqrt();
                *r = sf2 * (1.0 + SQRT5 * rr + 5.0 / 3.0 * r2) * exp_neg(-SQRT5 * rr);
            }
        }
        Kernel::SquaredExponential => {
            for r in row.iter_mut() {
                *r = sf2 * exp_neg(-0.5 * *r);
            }
        }
    }
}
