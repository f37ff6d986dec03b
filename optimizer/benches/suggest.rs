//! Time per suggestion (hyperparameter fit plus acquisition) with 10, 30, 60 and 100
//! observations in 5 dimensions, and in 6 with the support height as context.
//!
//! `cargo bench -p slimdog-optimizer --bench suggest`

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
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

fn objective(x: &[f64]) -> f64 {
    50.0 - 0.01 * (x[0] - 78.0).powi(2)
        - 10.0 * x[1..].iter().map(|v| (v - 0.2).powi(2)).sum::<f64>()
}

fn filled(n: usize, context: bool) -> Optimizer {
    let mut cfg = BoConfig::new(bounds(), 1);
    if context {
        cfg.context_bounds = Some([0.0, 0.63]);
    }
    let mut opt = Optimizer::new(cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..n {
        let x: Vec<f64> = bounds()
            .iter()
            .map(|[lo, hi]| rng.random_range(*lo..*hi))
            .collect();
        let c = context.then(|| rng.random_range(0.3..0.5));
        opt.tell(&x, c, objective(&x) + rng.random_range(-1.0..1.0))
            .unwrap();
    }
    opt
}

fn suggest(c: &mut Criterion) {
    let mut group = c.benchmark_group("suggestion");
    group.sample_size(10);
    for n in [10usize, 30, 60, 100] {
        let opt = filled(n, false);
        group.bench_with_input(BenchmarkId::new("5d", n), &n, |b, _| {
            b.iter(|| opt.ask(None).unwrap())
        });
        let opt = filled(n, true);
        group.bench_with_input(BenchmarkId::new("5d+context", n), &n, |b, _| {
            b.iter(|| opt.ask(Some(0.39)).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, suggest);
criterion_main!(benches);
