//! Linear algebra on the kernel matrix: the Cholesky factor with jitter when needed, the inverse
//! of the lower-triangular factor, and forward substitution with a block of right-hand sides.

use nalgebra::DMatrix;

use super::GpError;

/// Cholesky of `k` with jitter added until it succeeds.
pub(super) fn cholesky(
    k: &DMatrix<f64>,
) -> Result<nalgebra::Cholesky<f64, nalgebra::Dyn>, GpError> {
    if let Some(c) = nalgebra::Cholesky::new(k.clone()) {
        return Ok(c);
    }
    let scale = (0..k.nrows())
        .map(|i| k[(i, i)])
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let mut jitter = 0.0;
    for step in 0..9 {
        jitter = scale * 1e-10 * 10f64.powi(step);
        let mut m = k.clone();
        for i in 0..m.nrows() {
            m[(i, i)] += jitter;
        }
        if let Some(c) = nalgebra::Cholesky::new(m) {
            return Ok(c);
        }
    }
    Err(GpError::NotPositiveDefinite { jitter })
}

/// `L⁻¹` of a lower-triangular `l` (n × n, column-major, upper part ignored), column-major,
/// by forward substitution on each unit vector, skipping the known zeros (n³/6 multiply-adds).
pub(super) fn lower_inverse(l: &[f64], n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for j in 0..n {
        let col = &mut m[j * n..(j + 1) * n];
        col[j] = 1.0;
        for k in j..n {
            let xk = col[k] / l[k * n + k];
            col[k] = xk;
            if xk != 0.0 {
                let lk = &l[k * n + k + 1..(k + 1) * n];
                for (c, lv) in col[k + 1..].iter_mut().zip(lk) {
                    *c -= lv * xk;
                }
            }
        }
    }
    m
}

/// Forward substitution with a block of `m` right-hand sides at once: `v` holds them by row (row
/// i, `v[i * m..(i + 1) * m]`, is entry i of each), `l` is the lower-triangular factor (n × n,
/// column-major). Each row becomes that of `L⁻¹ v`, one axpy over the block per known nonzero,
/// and `ss[c]` gathers the sum of squares of column c.
pub(super) fn forward_substitute_rows(
    l: &[f64],
    n: usize,
    v: &mut [f64],
    m: usize,
    ss: &mut [f64],
) {
    for i in 0..n {
        let (done, rest) = v.split_at_mut(i * m);
        let row = &mut rest[..m];
        for j in 0..i {
            let lij = l[j * n + i];
            if lij != 0.0 {
                for (r, q) in row.iter_mut().zip(&done[j * m..(j + 1) * m]) {
                    *r -= lij * q;
                }
            }
        }
        let inv = 1.0 / l[i * n + i];
        for (r, sv) in row.iter_mut().zip(ss.iter_mut()) {
            *r *= inv;
            *sv += *r * *r;
        }
    }
}
