//! Times a 1-D pair estimate (best of 20):
//! `cargo run --release --example time_pair [N] [ksg1|ksg2] [gauss]`
//! (default: both algorithms, one thread and all threads, x uniform and y = x + noise;
//! `gauss`: x standard normal, y = 0.6 x + 0.8 noise).
#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use knnmi::{mutual_info, Algorithm, Matrix, MiOptions};
use rand::{Rng, SeedableRng};
use std::time::{Duration, Instant};

fn best<T>(mut f: impl FnMut() -> T) -> Duration {
    (0..20)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed()
        })
        .min()
        .unwrap()
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let args: Vec<String> = std::env::args().collect();
    let only = |a: Algorithm| match args.get(2).map(String::as_str) {
        Some("ksg1") => a == Algorithm::Ksg1,
        Some("ksg2") => a == Algorithm::Ksg2,
        _ => true,
    };
    let gauss = args.get(3).is_some_and(|a| a == "gauss");
    let mut rng = rand::rngs::SmallRng::seed_from_u64(1);
    let mut normal = move || {
        // Box–Muller
        let (u, v): (f64, f64) = (rng.gen(), rng.gen());
        (
            (-2.0 * u.max(1e-300).ln()).sqrt() * (std::f64::consts::TAU * v).cos(),
            u,
            v,
        )
    };
    let (x, y): (Vec<f64>, Vec<f64>) = (0..n)
        .map(|_| {
            let (g, u, _) = normal();
            let (h, v, _) = normal();
            if gauss {
                (g, 0.6 * g + 0.8 * h)
            } else {
                (u, u + v)
            }
        })
        .unzip();
    let (mx, my) = (
        Matrix::from_column(x).unwrap(),
        Matrix::from_column(y).unwrap(),
    );
    for threads in [Some(1), None] {
        for algorithm in [Algorithm::Ksg1, Algorithm::Ksg2]
            .into_iter()
            .filter(|&a| only(a))
        {
            let opts = MiOptions {
                threads,
                algorithm,
                ..Default::default()
            };
            let t = best(|| mutual_info(&mx, &my, &opts).unwrap());
            println!("n={n} threads={threads:?} {algorithm:?}: {t:?}");
        }
    }
}
