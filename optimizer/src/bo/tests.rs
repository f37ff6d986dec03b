//! The optimiser's tests: Branin's minimum under each policy, `ask` as a function of the
//! observations, hyperparameters inside their clamp, warm starts, the never-repeat and replicate
//! rules, the budget policy, refused settings and tells, and the context input.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_config::{Acquisition, InitialDesign, OutputWarping};

use super::repeat::{NOISY, SAME_POINT};
use super::{BoConfig, BoError, Optimizer};

fn branin(x: &[f64]) -> f64 {
    let (a, b, c) = (
        1.0,
        5.1 / (4.0 * std::f64::consts::PI.powi(2)),
        5.0 / std::f64::consts::PI,
    );
    let (r, s, t) = (6.0, 10.0, 1.0 / (8.0 * std::f64::consts::PI));
    a * (x[1] - b * x[0] * x[0] + c * x[0] - r).powi(2) + s * (1.0 - t) * x[0].cos() + s
}

#[test]
fn finds_branins_minimum() {
    for acquisition in [Acquisition::Ucb, Acquisition::LogEi, Acquisition::Budget] {
        let mut cfg = BoConfig::new(vec![[-5.0, 10.0], [0.0, 15.0]], 7);
        cfg.maximize = false;
        cfg.candidates = 500;
        cfg.acquisition = acquisition;
        cfg.budget = Some(30);
        let mut opt = Optimizer::new(cfg).unwrap();
        for _ in 0..30 {
            let s = opt.ask(None).unwrap();
            opt.tell(&s.x, None, branin(&s.x)).unwrap();
        }
        let (_, best) = opt.best().unwrap();
        // UCB keeps the threshold this test always had; the EI policies are held to more.
        let allowed = if acquisition == Acquisition::Ucb {
            0.5
        } else {
            0.1
        };
        assert!(
            best < 0.398 + allowed,
            "{acquisition:?}: best {best} after 30 evaluations (optimum 0.398)"
        );
    }
}

#[test]
fn ask_is_a_function_of_the_observations() {
    // 14 observations with a fresh fit every 3: the chain of warm starts is exercised, and
    // an optimiser told the same observations at once (no cached fits) asks the same.
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 3], 3);
    cfg.hp_period = 3;
    cfg.candidates = 300;
    cfg.output_warping = OutputWarping::YeoJohnson;
    let mut a = Optimizer::new(cfg.clone()).unwrap();
    let mut fresh_flags = Vec::new();
    for _ in 0..14 {
        let s = a.ask(None).unwrap();
        if let Some(m) = &s.model {
            fresh_flags.push(m.fresh);
        }
        let y = s.x.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>();
        a.tell(&s.x, None, y).unwrap();
    }
    assert!(fresh_flags.contains(&true) && fresh_flags.contains(&false));
    let mut b = Optimizer::new(cfg).unwrap();
    for (x, y) in a.x.iter().zip(&a.y) {
        b.tell(x, None, *y).unwrap();
    }
    assert_eq!(a.ask(None).unwrap(), b.ask(None).unwrap());
    assert_eq!(
        a.ask(None).unwrap(),
        a.ask(None).unwrap(),
        "asking twice asks the same"
    );
}

#[test]
fn no_hyperparameter_sticks_at_a_bound_on_the_standard_functions() {
    // Every fit of 30-evaluation runs on four functions of the suite (2, 4, 5 and 6
    // dimensions; smooth, heavy-tailed, multimodal): nothing at the final safety clamp, the
    // lengthscales strictly inside it, the search converged (a finite objective).
    for name in ["Branin", "Rosenbrock4", "Ackley5", "Hartmann6"] {
        let tf = crate::bench::SUITE.iter().find(|t| t.name == name).unwrap();
        let mut cfg = BoConfig::new(tf.bounds.to_vec(), 3);
        cfg.maximize = false;
        cfg.candidates = 300;
        cfg.budget = Some(30);
        let mut opt = Optimizer::new(cfg).unwrap();
        for _ in 0..30 {
            let s = opt.ask(None).unwrap();
            if let Some(m) = &s.model {
                assert_eq!(m.clamped, 0, "{name}: {m:?}");
                assert!(m.objective_per_obs.is_finite(), "{name}: {m:?}");
                for l in &m.lengthscales {
                    assert!((1.01e-3..0.99e3).contains(l), "{name}: {m:?}");
                }
                assert!(
                    m.noise_var > crate::gp::NOISE_FLOOR * 1.000_001,
                    "{name}: {m:?}"
                );
            }
            opt.tell(&s.x, None, (tf.f)(&s.x)).unwrap();
        }
    }
}

#[test]
fn warm_starts_are_cheaper_than_fresh_fits() {
    let mut cfg = BoConfig::new(vec![[-5.0, 10.0], [0.0, 15.0]], 2);
    cfg.maximize = false;
    cfg.candidates = 300;
    let mut opt = Optimizer::new(cfg).unwrap();
    let (mut warm, mut fresh) = (Vec::new(), Vec::new());
    for _ in 0..30 {
        let s = opt.ask(None).unwrap();
        if let Some(m) = &s.model {
            if m.fresh { &mut fresh } else { &mut warm }.push(f64::from(m.evaluations));
        }
        opt.tell(&s.x, None, branin(&s.x)).unwrap();
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&warm) < 0.5 * mean(&fresh),
        "likelihood evaluations per fit: warm {} fresh {}",
        mean(&warm),
        mean(&fresh)
    );
}

#[test]
fn suggestions_stay_in_bounds_and_never_repeat() {
    let mut cfg = BoConfig::new(vec![[60.0, 120.0], [-1.0, 1.0]], 1);
    cfg.candidates = 200;
    let mut opt = Optimizer::new(cfg).unwrap();
    for _ in 0..20 {
        let s = opt.ask(None).unwrap();
        opt.check_x(&s.x).unwrap();
        assert!(!opt.x.iter().any(|x| x == &s.x), "{:?} repeated", s.x);
        // A flat objective makes the model want to revisit.
        opt.tell(&s.x, None, 1.0).unwrap();
    }
}

/// Three points of a 1-D line, 5 − 10 x, the best at the boundary x = 0; each told `reps`
/// times with noise of standard deviation `noise`.
fn line(noise: f64, reps: usize) -> Optimizer {
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]], 4);
    cfg.initial_points = 3;
    cfg.candidates = 100;
    cfg.budget = Some(3 * reps as u32 + 1);
    let mut opt = Optimizer::new(cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for _ in 0..reps {
        for x in [0.0, 0.5, 1.0] {
            let e: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
            opt.tell(&[x], None, 5.0 - 10.0 * x + noise * e).unwrap();
        }
    }
    opt
}

#[test]
fn repeats_only_when_the_model_says_the_noise_is_high() {
    // The last evaluation of the budget goes to the best posterior mean: x = 0, tried.
    let quiet = line(0.0, 1);
    let s = quiet.ask(None).unwrap();
    assert_eq!(s.policy, "mean");
    assert!(s.model_wanted_repeat && !s.repeat, "{s:?}");
    assert!(
        s.x[0] > SAME_POINT,
        "the tried point is not repeated: {s:?}"
    );
    let noisy = line(3.0, 8);
    let s = noisy.ask(None).unwrap();
    let m = s.model.as_ref().unwrap();
    assert!(m.noise_var >= NOISY * m.signal_var, "{m:?}");
    assert!(s.repeat && !s.model_wanted_repeat, "{s:?}");
    assert_eq!(s.x, vec![0.0]);
    // The noise-aware recommendation is a tried point with its observed value.
    let r = noisy.best_mean(noisy.len()).unwrap().unwrap();
    assert_eq!(r.x, vec![0.0]);
    assert_eq!(r.y, noisy.y[r.index]);
    // Its mean is near the average of the replicates there, not the inflated best draw.
    let at0: Vec<f64> = (0..noisy.len())
        .filter(|i| noisy.x[*i][0] == 0.0)
        .map(|i| noisy.y[i])
        .collect();
    let avg = at0.iter().sum::<f64>() / at0.len() as f64;
    let best = noisy.best().unwrap().1;
    assert!((r.mean - avg).abs() < 0.5, "{r:?}, average {avg}");
    assert!(r.mean < best - 2.0, "{r:?}, best draw {best}");
}

#[test]
fn the_budget_policy_ends_on_the_posterior_mean() {
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 5);
    cfg.candidates = 200;
    cfg.budget = Some(40);
    let mut opt = Optimizer::new(cfg).unwrap();
    let mut policies = Vec::new();
    for _ in 0..40 {
        let s = opt.ask(None).unwrap();
        policies.push(s.policy);
        let y = -(s.x[0] - 0.4).powi(2) - (s.x[1] - 0.7).powi(2);
        opt.tell(&s.x, None, y).unwrap();
    }
    assert_eq!(&policies[..5], &["initial"; 5]);
    assert!(
        policies[5..38].iter().all(|p| *p == "log-ei"),
        "{policies:?}"
    );
    assert_eq!(&policies[38..], &["mean"; 2]);
}

#[test]
fn settings_that_cannot_work_are_refused_and_a_latin_hypercube_never_repeats() {
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
    cfg.initial_points = 0;
    assert!(matches!(Optimizer::new(cfg), Err(BoError::Config(_))));
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
    cfg.hp_period = 0;
    assert!(matches!(Optimizer::new(cfg), Err(BoError::Config(_))));
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
    cfg.initial_design = InitialDesign::LatinHypercube;
    cfg.initial_points = 4;
    let opt = Optimizer::new(cfg).unwrap();
    let points: Vec<Vec<f64>> = (0..12).map(|i| opt.design_point(i)).collect();
    for i in 0..points.len() {
        for j in 0..i {
            assert_ne!(points[i], points[j], "design points {i} and {j}");
        }
    }
    // The first four are one per stratum in each dimension.
    for k in 0..2 {
        let mut strata: Vec<usize> = points[..4].iter().map(|p| (p[k] * 4.0) as usize).collect();
        strata.sort_unstable();
        assert_eq!(strata, vec![0, 1, 2, 3]);
    }
}

#[test]
fn bad_tells_change_nothing() {
    let mut opt = Optimizer::new(BoConfig::new(vec![[0.0, 1.0]; 2], 1)).unwrap();
    assert!(matches!(
        opt.tell(&[0.5], None, 1.0),
        Err(BoError::Dimension { .. })
    ));
    assert!(matches!(
        opt.tell(&[0.5, 2.0], None, 1.0),
        Err(BoError::OutOfBounds { index: 1, .. })
    ));
    assert!(matches!(
        opt.tell(&[0.5, 0.5], None, f64::NAN),
        Err(BoError::BadY(_))
    ));
    assert!(opt.is_empty());
}

#[test]
fn the_context_is_an_input_held_at_its_value() {
    let mut cfg = BoConfig::new(vec![[0.0, 1.0]], 2);
    cfg.context_bounds = Some([0.3, 0.5]);
    cfg.candidates = 200;
    let mut opt = Optimizer::new(cfg).unwrap();
    assert!(opt.ask(None).is_err(), "a context model needs the context");
    for i in 0..12 {
        let c = if i % 2 == 0 { 0.3 } else { 0.5 };
        let s = opt.ask(Some(c)).unwrap();
        // The best x moves with the context.
        let y = -(s.x[0] - (c - 0.3) * 4.0).powi(2);
        opt.tell(&s.x, Some(c), y).unwrap();
    }
    let s = opt.ask(Some(0.5)).unwrap();
    assert!(
        s.x[0] > 0.5,
        "at context 0.5 the optimum is near 0.8: {:?}",
        s.x
    );
}
