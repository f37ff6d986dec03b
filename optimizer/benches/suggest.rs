//! Time per suggestion (hyperparameter fit plus acquisition) on real BO trajectories: the
//! observations a 5-D run of the default optimiser actually produces on a noisy gait-like
//! objective (and a 6-D one with the support height as context), replayed up to n, with the
//! fits a running optimiser would have cached (the fit at n − 1). At n = 60 and n = 100 the fit
//! is a fresh multi-start (every `hp_period` = 5 fits from the 5th observation); at n + 1 it is a
//! warm start. `run/60` is a whole 60-trial run (criterion reports the run; per suggestion is
//! the run / 60). Before the benchmarks, the likelihood evaluations of each fit are printed.
//!
//! `cargo bench -p slimdog-optimizer --bench suggest`

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_optimizer::bo::{BoConfig, Optimizer};

fn bounds() -> Vec<[f64; 2]> {
    vec![
        [60.0, 120.0],
        [-1.0, 1.0],
        [-1.0, 1.0],
        [-1.0, 1.0],
        [-1.0, 1.0],
    ]
}

/// A gait-like fitness: a smooth peak with a ridge, plus noise of 1 % (std).
fn objective(x: &[f64], rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    let noise = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
    60.0 - 0.01 * (x[0] - 78.0).powi(2)
        - 10.0 * x[1..].iter().map(|v| (v - 0.2).powi(2)).sum::<f64>()
        - 5.0 * (x[1] * x[2] - 0.1).powi(2)
        + noise
}

fn config(context: bool) -> BoConfig {
    let mut cfg = BoConfig::new(bounds(), 1);
    cfg.budget = Some(101);
    if context {
        cfg.context_bounds = Some([0.0, 0.63]);
    }
    cfg
}

fn context_of(i: usize) -> f64 {
    0.45 - 0.06 * (i as f64 / 100.0)
}

/// The run's observations, up to `n`.
fn trajectory(n: usize, context: bool) -> Vec<(Vec<f64>, Option<f64>, f64)> {
    let mut opt = Optimizer::new(config(context)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut out = Vec::new();
    for i in 0..n {
        let c = context.then(|| context_of(i));
        let s = opt.ask(c).unwrap();
        let y = objective(&s.x, &mut rng);
        opt.tell(&s.x, c, y).unwrap();
        out.push((s.x, c, y));
    }
    out
}

/// An optimiser told the first `n` observations, with the fit at n − 1 cached (as in a run).
fn at(traj: &[(Vec<f64>, Option<f64>, f64)], n: usize, context: bool) -> Optimizer {
    let mut opt = Optimizer::new(config(context)).unwrap();
    for (x, c, y) in &traj[..n - 1] {
        opt.tell(x, *c, *y).unwrap();
    }
    let c = context.then(|| context_of(n - 1));
    opt.ask(c).unwrap();
    let (x, c, y) = &traj[n - 1];
    opt.tell(x, *c, *y).unwrap();
    opt
}

/// CPU time this thread has run, s (Linux; NaN elsewhere).
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(f64::NAN, |ns| ns as f64 * 1e-9)
}

fn suggest(c: &mut Criterion) {
    let traj = trajectory(101, false);
    let traj_ctx = trajectory(101, true);
    // The machine may be shared: the CPU time of the asking thread, beside criterion's wall
    // time, is what the suggestion itself costs.
    for n in [10usize, 30, 60, 61, 100, 101] {
        let opt = at(&traj, n, false);
        let s = opt.clone().ask(None).unwrap();
        let m = s.model.unwrap();
        let reps = 20;
        let mut cpu = 0.0;
        for _ in 0..reps {
            let o = opt.clone();
            let c0 = thread_cpu_seconds();
            let _ = o.ask(None).unwrap();
            cpu += thread_cpu_seconds() - c0;
        }
        eprintln!(
            "n = {n}: {} fit, {} starts, {} likelihood evaluations, {:.2} ms CPU per suggestion (mean of {reps})",
            if m.fresh { "fresh" } else { "warm" },
            m.starts,
            m.evaluations,
            1e3 * cpu / f64::from(reps)
        );
    }
    let c0 = thread_cpu_seconds();
    let mut opt = Optimizer::new(config(false)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..60 {
        let s = opt.ask(None).unwrap();
        let y = objective(&s.x, &mut rng);
        opt.tell(&s.x, None, y).unwrap();
    }
    eprintln!(
        "a 60-trial run: {:.2} ms CPU per suggestion",
        1e3 * (thread_cpu_seconds() - c0) / 60.0
    );
    let mut group = c.benchmark_group("suggestion");
    group.sample_size(20);
    for n in [10usize, 30, 60, 61, 100, 101] {
        let opt = at(&traj, n, false);
        group.bench_with_input(BenchmarkId::new("5d", n), &n, |b, _| {
            b.iter_batched(
                || opt.clone(),
                |o| o.ask(None).unwrap(),
                BatchSize::SmallInput,
            )
        });
        let opt = at(&traj_ctx, n, true);
        let ctx = context_of(n);
        group.bench_with_input(BenchmarkId::new("5d+context", n), &n, |b, _| {
            b.iter_batched(
                || opt.clone(),
                |o| o.ask(Some(ctx)).unwrap(),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
    let mut group = c.benchmark_group("run");
    group.sample_size(10);
    group.bench_function("5d/60-trials", |b| {
        b.iter(|| {
            let mut opt = Optimizer::new(config(false)).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            for _ in 0..60 {
                let s = opt.ask(None).unwrap();
                let y = objective(&s.x, &mut rng);
                opt.tell(&s.x, None, y).unwrap();
            }
            opt.len()
        })
    });
    group.finish();
}

criterion_group!(benches, suggest);
criterion_main!(benches);
