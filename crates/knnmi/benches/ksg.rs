//! Criterion benchmarks of the KSG estimators and the whole selection.

// the allocator the `knnmi` binary and the Python extension ship with
#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use knnmi::{mutual_info, select, Matrix, MiOptions, SelectOptions};
use rand::{Rng, SeedableRng};

fn gaussian_pair(n: usize, rho: f64, seed: u64) -> (Matrix, Matrix) {
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    let mut normal = || {
        let (u, v): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let x: Vec<f64> = (0..n).map(|_| normal()).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|&a| rho * a + (1.0 - rho * rho).sqrt() * normal())
        .collect();
    (
        Matrix::from_column(x).unwrap(),
        Matrix::from_column(y).unwrap(),
    )
}

fn bench_pair(c: &mut Criterion) {
    let mut g = c.benchmark_group("mi_1d_pair_one_thread");
    for n in [1_000usize, 10_000, 100_000] {
        let (x, y) = gaussian_pair(n, 0.6, 1);
        let opts = MiOptions {
            threads: Some(1),
            ..MiOptions::default()
        };
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| mutual_info(&x, &y, &opts).unwrap())
        });
    }
    g.finish();
}

fn bench_two_and_one(c: &mut Criterion) {
    // the change-rate estimate: I({X_r, X_j}; R)
    let (x, y) = gaussian_pair(10_000, 0.6, 2);
    let (w, _) = gaussian_pair(10_000, 0.0, 3);
    let xw = Matrix::from_columns(vec![x.column(0).to_vec(), w.column(0).to_vec()]).unwrap();
    let opts = MiOptions {
        threads: Some(1),
        ..MiOptions::default()
    };
    c.bench_function("mi_2d_1d_one_thread/10000", |b| {
        b.iter(|| mutual_info(&xw, &y, &opts).unwrap())
    });
}

fn bench_select(c: &mut Criterion) {
    let n = 10_000;
    let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
    let cols: Vec<Vec<f64>> = (0..37)
        .map(|_| (0..n).map(|_| rng.gen::<f64>()).collect())
        .collect();
    let r: Vec<f64> = (0..n)
        .map(|i| cols[0][i] + 0.5 * cols[1][i] + 0.1 * rng.gen::<f64>())
        .collect();
    let x = Matrix::from_columns(cols).unwrap();
    let ep: Vec<i64> = (0..n as i64).map(|i| i / 1000).collect();
    let mut g = c.benchmark_group("select_37ch_n10000");
    g.sample_size(10);
    g.bench_function("all_threads", |b| {
        b.iter(|| select(&x, &r, None, Some(&ep), &SelectOptions::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench_pair, bench_two_and_one, bench_select);
criterion_main!(benches);
