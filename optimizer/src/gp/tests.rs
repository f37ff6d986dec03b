//! The GP's tests: the inline exponential, interpolation, the likelihood's and the UCB's
//! gradients against finite differences, the inverse from the factor, recovery of known
//! hyperparameters, warm starts, and data that break naive GPs.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_config::Kernel;

use super::fit::standardise;
use super::kernel::{exp_neg, kernel_r2, scaled_r2};
use super::likelihood::Objective;
use super::linalg::lower_inverse;
use super::{FitOptions, Gp, GpError, Priors};

fn f(x: &[f64]) -> f64 {
    (3.0 * x[0]).sin() + x[1] * x[1]
}

fn grid(n: usize) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            out.push(vec![i as f64 / (n - 1) as f64, j as f64 / (n - 1) as f64]);
        }
    }
    out
}

fn fresh() -> FitOptions {
    FitOptions::fresh(2, 1)
}

#[test]
fn the_inline_exponential_is_the_exponential() {
    let mut worst = 0.0f64;
    for i in 0..=200_000 {
        let x = -707.9 * f64::from(i) / 200_000.0;
        let rel = (exp_neg(x) - x.exp()).abs() / x.exp();
        worst = worst.max(rel);
    }
    assert!(worst < 4e-16, "worst relative error {worst}");
    assert_eq!(exp_neg(0.0), 1.0);
    assert!(exp_neg(-800.0) < 1e-300 && exp_neg(-800.0) >= 0.0);
}

#[test]
fn interpolates_a_smooth_function() {
    let x = grid(5);
    let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
    for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
        let gp = Gp::fit(kind, &x, &y, &fresh()).unwrap();
        let (m, s) = gp.predict(&[0.3, 0.6]);
        assert!(
            (m - f(&[0.3, 0.6])).abs() < 0.05,
            "{kind:?}: {m} vs {}",
            f(&[0.3, 0.6])
        );
        assert!(s < 0.1, "{s}");
        let (m0, s0) = gp.predict(&x[7]);
        assert!((m0 - y[7]).abs() < 0.02 && s0 < 0.05);
        // The batch form agrees with the single one.
        let zs = vec![vec![0.3, 0.6], x[7].clone(), vec![0.95, 0.05]];
        for (z, (mb, sb)) in zs.iter().zip(gp.predict_many(&zs)) {
            let (m1, s1) = gp.predict(z);
            assert!((m1 - mb).abs() < 1e-9 && (s1 - sb).abs() < 1e-9);
        }
    }
}

#[test]
fn posterior_gradient_matches_finite_differences() {
    let x = grid(4);
    let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
    let ys = DVector::from_vec(y);
    for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
        let obj = Objective::new(kind, &x, &ys, Priors::for_dim(2));
        let p = vec![-1.0, -0.5, 0.3, -3.0];
        let (_, g) = obj.eval(&p).unwrap();
        for i in 0..p.len() {
            let mut a = p.clone();
            let mut b = p.clone();
            a[i] += 1e-6;
            b[i] -= 1e-6;
            let fd = (obj.eval(&a).unwrap().0 - obj.eval(&b).unwrap().0) / 2e-6;
            assert!(
                (fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()),
                "{kind:?} {i}: {fd} vs {}",
                g[i]
            );
        }
    }
}

#[test]
fn ucb_gradient_matches_finite_differences() {
    let x = grid(3);
    let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
    let gp = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(1, 3)).unwrap();
    let z = [0.37, 0.81];
    let (_, g) = gp.ucb_with_grad(&z, 2.0);
    for i in 0..2 {
        let mut a = z;
        let mut b = z;
        a[i] += 1e-6;
        b[i] -= 1e-6;
        let fd = (gp.ucb_with_grad(&a, 2.0).0 - gp.ucb_with_grad(&b, 2.0).0) / 2e-6;
        assert!(
            (fd - g[i]).abs() < 1e-4 * (1.0 + fd.abs()),
            "{i}: {fd} vs {}",
            g[i]
        );
    }
}

#[test]
fn the_inverse_from_the_factor_is_the_inverse() {
    let x = grid(4);
    let (_, _, ys) = standardise(&x.iter().map(|v| f(v)).collect::<Vec<_>>());
    let gp = Gp::with_log_params(
        Kernel::Matern52,
        &x,
        ys.as_slice(),
        vec![-1.0, -0.7, 0.0, -4.0],
    )
    .unwrap();
    let n = x.len();
    let l = gp.chol.l();
    let m = lower_inverse(l.as_slice(), n);
    let m = DMatrix::from_column_slice(n, n, &m);
    let eye = &l * &m;
    for i in 0..n {
        for j in 0..n {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!(
                (eye[(i, j)] - want).abs() < 1e-9,
                "({i},{j}) {}",
                eye[(i, j)]
            );
        }
    }
}

/// Box–Muller normal draws.
fn normals(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random();
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        })
        .collect()
}

#[test]
fn fitted_hyperparameters_recover_those_of_the_gp_that_drew_the_data() {
    // 150 points in 2-D drawn from a Matérn 5/2 GP with lengthscales 0.15 and 0.6, signal
    // variance 1 and noise variance 0.01 (noise std 0.1).
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 150;
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| vec![rng.random::<f64>(), rng.random::<f64>()])
        .collect();
    let truth = [0.15f64, 0.6];
    let inv_l2: Vec<f64> = truth.iter().map(|l| 1.0 / (l * l)).collect();
    let mut k = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            k[(i, j)] = kernel_r2(Kernel::Matern52, scaled_r2(&x[i], &x[j], &inv_l2), 1.0).0;
        }
        k[(i, i)] += 1e-9;
    }
    let l = nalgebra::Cholesky::new(k).unwrap().l();
    let f = &l * DVector::from_vec(normals(&mut rng, n));
    let eps = normals(&mut rng, n);
    let y: Vec<f64> = (0..n).map(|i| f[i] + 0.1 * eps[i]).collect();
    let gp = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(3, 5)).unwrap();
    let h = gp.hyper();
    let s2 = gp.y_std() * gp.y_std();
    for (got, want) in h.lengthscales.iter().zip(truth) {
        assert!(
            (got / want - 1.0).abs() < 0.35,
            "lengthscale {got} for {want}: {h:?}"
        );
    }
    let signal = h.signal_var * s2;
    assert!(
        (0.4..2.5).contains(&signal),
        "signal variance {signal} for 1: {h:?}"
    );
    let noise = h.noise_var * s2;
    assert!(
        (0.004..0.025).contains(&noise),
        "noise variance {noise} for 0.01: {h:?}"
    );
    assert_eq!(gp.report().clamped, 0);
    assert!(gp.report().evaluations > 0);
}

#[test]
fn a_warm_start_from_the_optimum_stays_there_in_few_evaluations() {
    let x = grid(5);
    let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
    let cold = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(2, 1)).unwrap();
    let warm = Gp::fit(
        Kernel::Matern52,
        &x,
        &y,
        &FitOptions {
            fresh: false,
            restarts: 0,
            seed: 1,
            warm_start: Some(cold.log_params().to_vec()),
        },
    )
    .unwrap();
    assert!(warm.report().evaluations < cold.report().evaluations / 2);
    assert!(warm.report().objective_per_obs <= cold.report().objective_per_obs + 1e-9);
    assert_eq!(warm.report().starts, 1);
}

#[test]
fn robust_where_naive_gps_break() {
    // One point.
    let gp = Gp::fit(Kernel::Matern52, &[vec![0.5, 0.5]], &[3.0], &fresh()).unwrap();
    let (m, s) = gp.predict(&[0.5, 0.5]);
    assert!((m - 3.0).abs() < 1e-6 && s.is_finite());
    // Duplicate points with different values (noise).
    let x = vec![
        vec![0.2, 0.2],
        vec![0.2, 0.2],
        vec![0.8, 0.1],
        vec![0.8, 0.1],
    ];
    let gp = Gp::fit(Kernel::Matern52, &x, &[1.0, 1.2, -1.0, -0.8], &fresh()).unwrap();
    let (m, _) = gp.predict(&[0.2, 0.2]);
    assert!((m - 1.1).abs() < 0.15, "{m}");
    assert!(
        gp.hyper().noise_var > 1e-4,
        "noise learned: {:?}",
        gp.hyper()
    );
    // A constant objective.
    let x = grid(3);
    let gp = Gp::fit(Kernel::Matern52, &x, &[7.0; 9], &fresh()).unwrap();
    let (m, s) = gp.predict(&[0.1, 0.9]);
    assert!((m - 7.0).abs() < 1e-6 && s.is_finite());
    // A wide output range.
    let y: Vec<f64> = x.iter().map(|v| 1e9 * f(v)).collect();
    let gp = Gp::fit(Kernel::Matern52, &x, &y, &fresh()).unwrap();
    assert!(gp.predict(&[0.3, 0.3]).0.is_finite());
    // Bad input.
    assert_eq!(
        Gp::fit(Kernel::Matern52, &[], &[], &fresh()).unwrap_err(),
        GpError::Empty
    );
    assert_eq!(
        Gp::fit(Kernel::Matern52, &[vec![0.1]], &[f64::NAN], &fresh()).unwrap_err(),
        GpError::NotFinite
    );
}
