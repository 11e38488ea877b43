//! Thread control: a cached rayon pool per requested thread count, and the per-point map
//! that every estimator uses.

use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{KnnmiError, Result};

fn pools() -> &'static Mutex<HashMap<usize, Arc<rayon::ThreadPool>>> {
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    POOLS.get_or_init(|| Mutex::new(HashMap::new()))
}

thread_local! {
    /// Set while a `threads = 1` computation runs on the calling thread.
    static SEQUENTIAL: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn sequential() -> bool {
    SEQUENTIAL.with(|s| s.get())
}

/// The most workers a pool gets: four per CPU the process may use.
fn max_threads() -> usize {
    4 * std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Run `f` on a pool of `threads` workers (`None`: the global pool). One thread runs on
/// the calling thread itself, with every parallel loop inside it sequential: no hand-off
/// to a worker, which matters on a busy machine.
pub fn install<T: Send>(threads: Option<usize>, f: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    match threads {
        None => f(),
        Some(1) => {
            let before = SEQUENTIAL.with(|s| s.replace(true));
            let out = f();
            SEQUENTIAL.with(|s| s.set(before));
            out
        }
        Some(0) => Err(KnnmiError::InvalidArgument(
            "threads must be at least 1".into(),
        )),
        Some(t) => {
            // results do not depend on the thread count, so a count beyond any use
            // (each worker costs a stack and a start) is capped instead of honoured
            let t = t.min(max_threads());
            if t == 1 {
                return install(Some(1), f);
            }
            let pool = {
                let mut map = pools().lock().unwrap_or_else(|e| e.into_inner());
                match map.get(&t) {
                    Some(p) => p.clone(),
                    None => {
                        let p = rayon::ThreadPoolBuilder::new()
                            .num_threads(t)
                            .build()
                            .map_err(|e| {
                                KnnmiError::InvalidArgument(format!(
                                    "cannot start {t} threads: {e}"
                                ))
                            })?;
                        let p = Arc::new(p);
                        map.insert(t, p.clone());
                        p
                    }
                }
            };
            pool.install(f)
        }
    }
}

/// `f(i, scratch)` for every point i in 0..n, in parallel chunks; results in index order.
pub(crate) fn par_map_points<T, F>(n: usize, f: F) -> Vec<T>
where
    T: Send + Copy + Default,
    F: Fn(usize, &mut Vec<(f64, u32)>) -> T + Sync,
{
    let mut out = vec![T::default(); n];
    let run = |(c, chunk): (usize, &mut [T])| {
        let mut scratch = Vec::with_capacity(16);
        for (o, v) in chunk.iter_mut().enumerate() {
            *v = f(c * 1024 + o, &mut scratch);
        }
    };
    if sequential() {
        out.chunks_mut(1024).enumerate().for_each(run);
    } else {
        out.par_chunks_mut(1024).enumerate().for_each(run);
    }
    out
}

/// `f(i)` for i in 0..n, in parallel unless running sequentially; results in order.
pub(crate) fn map_range<T: Send, F: Fn(usize) -> T + Sync + Send>(n: usize, f: F) -> Vec<T> {
    if sequential() {
        (0..n).map(f).collect()
    } else {
        (0..n).into_par_iter().map(f).collect()
    }
}
