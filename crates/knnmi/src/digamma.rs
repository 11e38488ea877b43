//! The digamma function at the integers, as KSG needs it.

use std::sync::{Arc, Mutex};

/// Euler–Mascheroni constant.
pub const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;

/// ψ(n) for integer n ≥ 1, accurate to ~1e-15 (asymptotic series above 10).
pub fn digamma_int(n: usize) -> f64 {
    assert!(n >= 1, "digamma_int needs n >= 1");
    if n <= 10 {
        let mut v = -EULER_GAMMA;
        for j in 1..n {
            v += 1.0 / j as f64;
        }
        return v;
    }
    let x = n as f64;
    let x2 = 1.0 / (x * x);
    // ψ(x) = ln x − 1/(2x) − 1/(12x²) + 1/(120x⁴) − 1/(252x⁶) + 1/(240x⁸) − …
    x.ln() - 0.5 / x - x2 * (1.0 / 12.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 252.0 - x2 / 240.0)))
}

/// A table of ψ(n) for n = 0 ..= max (entry 0 is NaN: ψ has a pole there).
#[derive(Debug, Clone)]
pub struct DigammaTable {
    values: Vec<f64>,
}

impl DigammaTable {
    /// ψ(1) … ψ(max), built by the recurrence ψ(n+1) = ψ(n) + 1/n, re-anchored on the
    /// asymptotic series every 1024 steps so rounding cannot drift.
    pub fn new(max: usize) -> DigammaTable {
        let mut values = Vec::with_capacity(max + 1);
        values.push(f64::NAN);
        let mut v = -EULER_GAMMA;
        for n in 1..=max {
            if n % 1024 == 0 {
                v = digamma_int(n);
            }
            values.push(v);
            v += 1.0 / n as f64;
        }
        DigammaTable { values }
    }

    /// A process-wide table covering ψ(1) … ψ(max) at least, built once and grown when a
    /// larger one is needed (every estimate needs one; building it is a division per
    /// sample). Entries do not depend on the table's size, so results are unchanged.
    pub fn shared(max: usize) -> Arc<DigammaTable> {
        static SHARED: Mutex<Option<Arc<DigammaTable>>> = Mutex::new(None);
        let mut cached = SHARED.lock().unwrap_or_else(|e| e.into_inner());
        match cached.as_ref() {
            Some(t) if t.values.len() > max => t.clone(),
            _ => {
                let t = Arc::new(DigammaTable::new(max));
                *cached = Some(t.clone());
                t
            }
        }
    }

    /// ψ(n).
    #[inline]
    pub fn get(&self, n: usize) -> f64 {
        self.values[n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert!((digamma_int(1) + EULER_GAMMA).abs() < 1e-15);
        assert!((digamma_int(2) - (1.0 - EULER_GAMMA)).abs() < 1e-15);
        let t = DigammaTable::new(5000);
        for n in [1usize, 2, 3, 11, 100, 1023, 1024, 1025, 4999] {
            assert!((t.get(n) - digamma_int(n)).abs() < 1e-12, "n = {n}");
        }
        // a shared table of any size holds the very same entries
        let (small, large) = (DigammaTable::shared(300), DigammaTable::shared(7000));
        assert!(small.values.len() > 300 && large.values.len() > 7000);
        for n in [1usize, 299, 1024, 4999] {
            assert_eq!(large.get(n).to_bits(), t.get(n).to_bits());
        }
        // ψ(100) from tables
        assert!((digamma_int(100) - 4.600_161_852_738_087).abs() < 1e-12);
    }
}
