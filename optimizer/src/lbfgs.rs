//! A general L-BFGS minimiser with a backtracking (Armijo) line search whose first step is
//! capped, and the dot product and ∞-norm it works with. The GP's hyperparameter fit is its
//! user; its settings are tuned for that objective (per-observation scale, log-parameters).

use std::collections::VecDeque;

/// L-BFGS settings: history length, relative cost tolerance, gradient tolerance (∞-norm of the
/// per-observation objective), largest step in log units, Armijo constant.
const MEMORY: usize = 7;
const FTOL: f64 = 1e-9;
const GTOL: f64 = 1e-5;
const MAX_STEP: f64 = 1.5;
const ARMIJO: f64 = 1e-4;

/// A function's value and gradient, None where it cannot be evaluated.
pub(crate) type ValueGrad<'a> = &'a dyn Fn(&[f64]) -> Option<(f64, Vec<f64>)>;

/// The curvature pairs of the last steps, oldest first: `(s, y, 1 / sᵀy)`.
type History = VecDeque<(Vec<f64>, Vec<f64>, f64)>;

/// A dot product with four independent accumulators (a sum in one register is one long chain
/// of dependent additions; four chains keep the FPU busy and let the compiler vectorise).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(u, v)| u * v)
        .sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// The largest absolute value (0 for none).
fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// L-BFGS with a backtracking (Armijo) line search whose first step is capped at
/// `MAX_STEP` in the ∞-norm. Stops on a small gradient, a relative decrease below
/// `FTOL`, a failed line search, or `max_iters`. Returns the best point and value.
pub(crate) fn minimize(f: ValueGrad<'_>, x0: Vec<f64>, max_iters: u32) -> Option<(Vec<f64>, f64)> {
    let (mut fx, mut g) = f(&x0)?;
    let mut x = x0;
    let mut hist: History = VecDeque::with_capacity(MEMORY);
    for _ in 0..max_iters {
        if inf_norm(&g) <= GTOL {
            break;
        }
        let (p, slope) = descent_direction(&mut hist, &g);
        let Some((xn, fnew, gnew)) = line_search(f, &x, &p, fx, slope) else {
            break;
        };
        remember(&mut hist, &xn, &x, &gnew, &g);
        let decrease = fx - fnew;
        x = xn;
        g = gnew;
        let prev = fx;
        fx = fnew;
        if decrease <= FTOL * prev.abs().max(fx.abs()).max(1.0) {
            break;
        }
    }
    Some((x, fx))
}

/// The inverse-Hessian estimate of the history times `g`, by the two-loop recursion.
fn two_loop(hist: &History, g: &[f64]) -> Vec<f64> {
    let mut q = g.to_vec();
    let mut alphas = Vec::with_capacity(hist.len());
    for (s, y, rho) in hist.iter().rev() {
        let a = rho * dot(s, &q);
        for (qv, yv) in q.iter_mut().zip(y) {
            *qv -= a * yv;
        }
        alphas.push(a);
    }
    let gamma = match hist.back() {
        Some((s, y, _)) => dot(s, y) / dot(y, y),
        None => 1.0 / inf_norm(g).max(1.0),
    };
    for v in &mut q {
        *v *= gamma;
    }
    for ((s, y, rho), a) in hist.iter().zip(alphas.iter().rev()) {
        let b = rho * dot(y, &q);
        for (qv, sv) in q.iter_mut().zip(s) {
            *qv += sv * (a - b);
        }
    }
    q
}

/// The step to search along from gradient `g` and the slope along it: the L-BFGS direction,
/// or (clearing the history) scaled steepest descent where that does not descend; capped at
/// `MAX_STEP` in the ∞-norm.
fn descent_direction(hist: &mut History, g: &[f64]) -> (Vec<f64>, f64) {
    let q = two_loop(hist, g);
    let mut p: Vec<f64> = q.iter().map(|v| -v).collect();
    let mut slope = dot(g, &p);
    if slope.is_nan() || slope >= 0.0 {
        hist.clear();
        let s = 1.0 / inf_norm(g).max(1.0);
        p = g.iter().map(|v| -v * s).collect();
        slope = dot(g, &p);
    }
    let norm = inf_norm(&p);
    if norm > MAX_STEP {
        let s = MAX_STEP / norm;
        for v in &mut p {
            *v *= s;
        }
        slope *= s;
    }
    (p, slope)
}

/// Backtracking from the full step `p` at `x` (value `fx`, slope `slope` along `p`), halving up
/// to 30 times: the first point, value and gradient with sufficient decrease, if any.
fn line_search(
    f: ValueGrad<'_>,
    x: &[f64],
    p: &[f64],
    fx: f64,
    slope: f64,
) -> Option<(Vec<f64>, f64, Vec<f64>)> {
    let mut t = 1.0;
    for _ in 0..30 {
        let xn: Vec<f64> = x.iter().zip(p).map(|(a, b)| a + t * b).collect();
        if let Some((fnew, gnew)) = f(&xn)
            && fnew <= fx + ARMIJO * t * slope
        {
            return Some((xn, fnew, gnew));
        }
        t *= 0.5;
    }
    None
}

/// Add the step from `x` (gradient `g`) to `xn` (gradient `gnew`) to the history when its
/// curvature is positive, dropping the oldest pair past `MEMORY`.
fn remember(hist: &mut History, xn: &[f64], x: &[f64], gnew: &[f64], g: &[f64]) {
    let s: Vec<f64> = xn.iter().zip(x).map(|(a, b)| a - b).collect();
    let yv: Vec<f64> = gnew.iter().zip(g).map(|(a, b)| a - b).collect();
    let sy = dot(&s, &yv);
    if sy > 1e-12 * dot(&yv, &yv).sqrt() * dot(&s, &s).sqrt() && sy > 0.0 {
        if hist.len() == MEMORY {
            hist.pop_front();
        }
        hist.push_back((s, yv, 1.0 / sy));
    }
}
