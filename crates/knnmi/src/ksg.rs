//! Kraskov–Stögbauer–Grassberger estimators of mutual information (algorithms 1 and 2)
//! and the Frenzel–Pompe conditional mutual information, in nats.
//!
//! Definitions (docs/design.md): max-norm in every space, self excluded.
//! * Algorithm 1: ε_i = distance to the k-th joint neighbour; n_x(i) counts j ≠ i with
//!   |x_j − x_i| < ε_i; I = ψ(k) + ψ(N) − ⟨ψ(n_x + 1) + ψ(n_y + 1)⟩.
//! * Algorithm 2: ε_x(i), ε_y(i) = largest marginal distances among the k joint
//!   neighbours; n_x(i) counts j ≠ i with |x_j − x_i| ≤ ε_x(i);
//!   I = ψ(k) − 1/k + ψ(N) − ⟨ψ(n_x) + ψ(n_y)⟩.
//!
//! Ties (discrete columns such as 0/1 foot contacts): the estimate is exact and
//! deterministic, no noise is added. Where a point's k-th joint neighbour is at distance
//! 0 (algorithm 1), the point uses the rule of Gao et al. (2017): k is replaced by the
//! number of points at distance 0 and the marginal counts include ties (≤ 0), so that
//! purely discrete data give the plug-in estimate instead of a divergent one.
//! Algorithm 2 has no such rule: a variable with more than N/1000 rows that each equal
//! more than k other rows is refused under it ([`MiOptions::check_ties`]).
//! A constant X or Y gives exactly 0.

use crate::digamma::DigammaTable;
use crate::error::{KnnmiError, Result};
use crate::matrix::{check_finite_columns, is_constant, standardize, Matrix};
use crate::pair::mi_pair;
use crate::parallel::{self, par_map_points};
use crate::search::{max_norm, KdTree, Marginal};
use crate::strips::Column;
use crate::triple::mi_two_one;

pub use crate::algorithm::Algorithm;

/// Options shared by every estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct MiOptions {
    /// Number of neighbours, ≥ 1 (default 3).
    pub k: usize,
    /// Estimator (default algorithm 1).
    pub algorithm: Algorithm,
    /// Standardise every column first (mean 0, sample std 1; default true).
    pub normalize: bool,
    /// Worker threads; `None` uses rayon's global pool (all cores).
    pub threads: Option<usize>,
}

impl Default for MiOptions {
    fn default() -> Self {
        MiOptions {
            k: 3,
            algorithm: Algorithm::Ksg1,
            normalize: true,
            threads: None,
        }
    }
}

impl MiOptions {
    pub(crate) fn validate(&self, n: usize) -> Result<()> {
        if self.k == 0 {
            return Err(KnnmiError::ZeroK);
        }
        if n <= self.k {
            return Err(KnnmiError::TooFewSamples { n, k: self.k });
        }
        if self.threads == Some(0) {
            return Err(KnnmiError::InvalidArgument(
                "threads must be at least 1".into(),
            ));
        }
        Ok(())
    }

    /// Refuse, under algorithm 2, a variable set (its columns, `what` naming it) in which
    /// more than N/1000 rows each equal more than k other rows. There the k joint
    /// neighbours of a point all share its value, its marginal radius is 0 and its count
    /// at that radius exceeds k, so the estimate is biased, even negative (a coin with
    /// itself gives −5.6 nats at N = 2000); algorithm 1 has Gao et al.'s rule for that
    /// case. A row with at most k copies is fine: at radius 0 it counts at most k others,
    /// as the estimator assumes, and duplicated rows so get MILCA's values (tests/milca.rs).
    /// The share lets through the few chance repeats of a large float32 sample, whose bias
    /// is at most of that order. A constant set is exempt: its MI is exactly 0.
    pub(crate) fn check_ties(&self, columns: &[&[f64]], what: &str) -> Result<()> {
        if self.algorithm != Algorithm::Ksg2 || columns.iter().all(|c| is_constant(c)) {
            return Ok(());
        }
        let n = columns.first().map_or(0, |c| c.len());
        let rows = rows_in_ties_over(columns, self.k + 1);
        if rows * 1000 > n {
            return Err(KnnmiError::TiedValues {
                what: what.into(),
                rows,
                n,
                k: self.k,
            });
        }
        Ok(())
    }

    /// [`check_ties`](Self::check_ties) on both sides of I(X; Y), unless one side is
    /// constant: then the estimate is exactly 0 whatever the other holds.
    pub(crate) fn check_ties_xy(&self, xs: &[Vec<f64>], ys: &[Vec<f64>]) -> Result<()> {
        if all_constant(xs) || all_constant(ys) {
            return Ok(());
        }
        self.check_ties(&slices(xs), "x")?;
        self.check_ties(&slices(ys), "y")
    }
}

/// The number of rows of `columns` in groups of more than `size` rows equal in every
/// column (−0 equals 0, as it does in a distance; callers have refused NaN).
fn rows_in_ties_over(columns: &[&[f64]], size: usize) -> usize {
    use std::cmp::Ordering;
    let n = columns.first().map_or(0, |c| c.len());
    let unsigned_zero = |v: f64| if v == 0.0 { 0.0 } else { v };
    let compare = |&a: &usize, &b: &usize| {
        columns
            .iter()
            .map(|c| unsigned_zero(c[a]).total_cmp(&unsigned_zero(c[b])))
            .find(|o| o.is_ne())
            .unwrap_or(Ordering::Equal)
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_unstable_by(compare);
    let (mut rows, mut start) = (0, 0);
    for p in 1..=n {
        if p == n || compare(&order[p - 1], &order[p]).is_ne() {
            if p - start > size {
                rows += p - start;
            }
            start = p;
        }
    }
    rows
}

/// Column slices of a variable set, for [`MiOptions::check_ties`].
pub(crate) fn slices(columns: &[Vec<f64>]) -> Vec<&[f64]> {
    columns.iter().map(Vec::as_slice).collect()
}

/// Prepared columns of one variable set: validated, standardised when asked.
pub(crate) fn prepare(m: &Matrix, what: &str, normalize: bool) -> Result<Vec<Vec<f64>>> {
    m.check_finite(what)?;
    Ok(m.columns()
        .iter()
        .map(|c| if normalize { standardize(c) } else { c.clone() })
        .collect())
}

/// Row-major interleaving of column groups.
pub(crate) fn interleave(groups: &[&[Vec<f64>]]) -> (Vec<f64>, usize) {
    let cols: Vec<&Vec<f64>> = groups.iter().flat_map(|g| g.iter()).collect();
    let dim = cols.len();
    let n = cols.first().map_or(0, |c| c.len());
    let mut out = Vec::with_capacity(n * dim);
    for i in 0..n {
        for c in &cols {
            out.push(c[i]);
        }
    }
    (out, dim)
}

fn all_constant(cols: &[Vec<f64>]) -> bool {
    cols.iter().all(|c| is_constant(c))
}

/// I(X; Y) in nats. X and Y: N × dx and N × dy with equal N.
pub fn mutual_info(x: &Matrix, y: &Matrix, opts: &MiOptions) -> Result<f64> {
    if x.nrows() != y.nrows() {
        return Err(KnnmiError::RowMismatch {
            what: "y".into(),
            expected: x.nrows(),
            got: y.nrows(),
        });
    }
    opts.validate(x.nrows())?;
    let xs = prepare(x, "x", opts.normalize)?;
    let ys = prepare(y, "y", opts.normalize)?;
    opts.check_ties_xy(&xs, &ys)?;
    parallel::install(opts.threads, || {
        Ok(mi_owned(xs, ys, opts.k, opts.algorithm))
    })
}

/// [`mi_prepared`] that hands its columns to the one-dimensional paths instead of copying
/// them.
fn mi_owned(mut xs: Vec<Vec<f64>>, mut ys: Vec<Vec<f64>>, k: usize, algorithm: Algorithm) -> f64 {
    if all_constant(&xs) || all_constant(&ys) {
        return 0.0;
    }
    if ys.len() == 2 && xs.len() == 1 {
        // the estimator is symmetric in X and Y
        std::mem::swap(&mut xs, &mut ys);
    }
    match (xs.len(), ys.len()) {
        (1, 1) => mi_pair(
            &Column::new(xs.remove(0)),
            &Column::new(ys.remove(0)),
            k,
            algorithm,
        ),
        (2, 1) => {
            let (b, a) = (Column::new(xs.remove(1)), Column::new(xs.remove(0)));
            mi_two_one(&a, &b, &Column::new(ys.remove(0)), k, algorithm)
        }
        _ => mi_prepared(&xs, &ys, k, algorithm),
    }
}

/// I(X; Y) on prepared (validated, standardised) columns. Callers guarantee N > k ≥ 1.
pub(crate) fn mi_prepared(xs: &[Vec<f64>], ys: &[Vec<f64>], k: usize, algorithm: Algorithm) -> f64 {
    if all_constant(xs) || all_constant(ys) {
        return 0.0;
    }
    let column = |c: &Vec<f64>| Column::new(c.clone());
    match (xs.len(), ys.len()) {
        (1, 1) => return mi_pair(&column(&xs[0]), &column(&ys[0]), k, algorithm),
        // the estimator is symmetric in X and Y
        (2, 1) | (1, 2) => {
            let (two, one) = if xs.len() == 2 { (xs, ys) } else { (ys, xs) };
            return mi_two_one(
                &column(&two[0]),
                &column(&two[1]),
                &column(&one[0]),
                k,
                algorithm,
            );
        }
        _ => {}
    }
    let n = xs[0].len();
    let (dx, dy) = (xs.len(), ys.len());
    let (joint, dim) = interleave(&[xs, ys]);
    let (xp, _) = interleave(&[xs]);
    let (yp, _) = interleave(&[ys]);
    let tree = KdTree::new(&joint, dim);
    let mx = Marginal::new(&xp, dx);
    let my = Marginal::new(&yp, dy);
    let psi = DigammaTable::shared(n + 1);
    let terms = par_map_points(n, |i, scratch| {
        let p = &joint[i * dim..(i + 1) * dim];
        let (qx, qy) = (&p[..dx], &p[dx..]);
        tree.knn(p, k, i, scratch);
        match algorithm {
            Algorithm::Ksg1 => {
                let eps = scratch[k - 1].0;
                if eps > 0.0 {
                    let nx = mx.count(i, qx, eps, true) - 1;
                    let ny = my.count(i, qy, eps, true) - 1;
                    psi.get(k) - psi.get(nx + 1) - psi.get(ny + 1)
                } else {
                    let kt = tree.count(p, 0.0, false) - 1;
                    let nx = mx.count(i, qx, 0.0, false) - 1;
                    let ny = my.count(i, qy, 0.0, false) - 1;
                    psi.get(kt) - psi.get(nx + 1) - psi.get(ny + 1)
                }
            }
            Algorithm::Ksg2 => {
                let (ex, ey) = marginal_extents(&joint, dim, dx, p, scratch);
                let nx = mx.count(i, qx, ex, false) - 1;
                let ny = my.count(i, qy, ey, false) - 1;
                psi.get(k) - 1.0 / k as f64 - psi.get(nx) - psi.get(ny)
            }
        }
    });
    psi.get(n) + mean(&terms)
}

/// Largest x- and y-distances from `p` among the neighbours in `nbrs`.
fn marginal_extents(
    joint: &[f64],
    dim: usize,
    dx: usize,
    p: &[f64],
    nbrs: &[(f64, u32)],
) -> (f64, f64) {
    let (mut ex, mut ey) = (0.0f64, 0.0f64);
    for &(_, j) in nbrs {
        let q = &joint[j as usize * dim..(j as usize + 1) * dim];
        ex = ex.max(max_norm(&p[..dx], &q[..dx]));
        ey = ey.max(max_norm(&p[dx..], &q[dx..]));
    }
    (ex, ey)
}

/// Sequential sum in index order: the same result for any thread count.
pub(crate) fn mean(terms: &[f64]) -> f64 {
    terms.iter().sum::<f64>() / terms.len() as f64
}

/// I(X; Y | Z) in nats, the KSG form of Frenzel and Pompe (2007):
/// I = ψ(k) − ⟨ψ(n_xz + 1) + ψ(n_yz + 1) − ψ(n_z + 1)⟩ with strict counts within the
/// k-th neighbour distance of the joint (x, y, z) space. Algorithm 1 only.
pub fn conditional_mutual_info(
    x: &Matrix,
    y: &Matrix,
    z: &Matrix,
    opts: &MiOptions,
) -> Result<f64> {
    for (what, m) in [("y", y), ("z", z)] {
        if m.nrows() != x.nrows() {
            return Err(KnnmiError::RowMismatch {
                what: what.into(),
                expected: x.nrows(),
                got: m.nrows(),
            });
        }
    }
    opts.validate(x.nrows())?;
    let xs = prepare(x, "x", opts.normalize)?;
    let ys = prepare(y, "y", opts.normalize)?;
    let zs = prepare(z, "z", opts.normalize)?;
    parallel::install(opts.threads, || Ok(cmi_prepared(&xs, &ys, &zs, opts.k)))
}

pub(crate) fn cmi_prepared(xs: &[Vec<f64>], ys: &[Vec<f64>], zs: &[Vec<f64>], k: usize) -> f64 {
    if all_constant(xs) || all_constant(ys) {
        return 0.0;
    }
    if all_constant(zs) {
        return mi_prepared(xs, ys, k, Algorithm::Ksg1);
    }
    let n = xs[0].len();
    let (joint, dim) = interleave(&[xs, ys, zs]);
    let (xz, dxz) = interleave(&[xs, zs]);
    let (yz, dyz) = interleave(&[ys, zs]);
    let (zp, dz) = interleave(&[zs]);
    let tree = KdTree::new(&joint, dim);
    let (mxz, myz, mz) = (
        Marginal::new(&xz, dxz),
        Marginal::new(&yz, dyz),
        Marginal::new(&zp, dz),
    );
    let psi = DigammaTable::shared(n + 1);
    let terms = par_map_points(n, |i, scratch| {
        let p = &joint[i * dim..(i + 1) * dim];
        tree.knn(p, k, i, scratch);
        let eps = scratch[k - 1].0;
        let (strict, r, kk) = if eps > 0.0 {
            (true, eps, k)
        } else {
            (false, 0.0, tree.count(p, 0.0, false) - 1)
        };
        // self is always inside: r > 0 with strict counts, or r = 0 with ties counted
        let nxz = mxz.count(i, &xz[i * dxz..(i + 1) * dxz], r, strict) - 1;
        let nyz = myz.count(i, &yz[i * dyz..(i + 1) * dyz], r, strict) - 1;
        let nz = mz.count(i, &zp[i * dz..(i + 1) * dz], r, strict) - 1;
        psi.get(kk) - psi.get(nxz + 1) - psi.get(nyz + 1) + psi.get(nz + 1)
    });
    mean(&terms)
}

/// The O(N²) reference implementation, kept for tests: the same definitions computed by
/// exhaustive search. Works on already prepared columns.
pub mod reference {
    use super::*;

    /// Brute-force I(X; Y) with the same conventions as [`mutual_info`] (no standardisation
    /// is done here: pass prepared columns).
    pub fn mutual_info_brute(
        xs: &[Vec<f64>],
        ys: &[Vec<f64>],
        k: usize,
        algorithm: Algorithm,
    ) -> f64 {
        if all_constant(xs) || all_constant(ys) {
            return 0.0;
        }
        let n = xs[0].len();
        let dx = xs.len();
        let (joint, dim) = interleave(&[xs, ys]);
        let psi = DigammaTable::shared(n + 1);
        let pt = |i: usize| &joint[i * dim..(i + 1) * dim];
        let mut total = 0.0;
        for i in 0..n {
            let p = pt(i);
            let mut d: Vec<(f64, usize)> = (0..n)
                .filter(|&j| j != i)
                .map(|j| (max_norm(pt(j), p), j))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            let count = |sub: std::ops::Range<usize>, r: f64, strict: bool| {
                (0..n)
                    .filter(|&j| j != i)
                    .filter(|&j| {
                        let v = max_norm(&pt(j)[sub.clone()], &p[sub.clone()]);
                        if strict {
                            v < r
                        } else {
                            v <= r
                        }
                    })
                    .count()
            };
            total += match algorithm {
                Algorithm::Ksg1 => {
                    let eps = d[k - 1].0;
                    if eps > 0.0 {
                        psi.get(k)
                            - psi.get(count(0..dx, eps, true) + 1)
                            - psi.get(count(dx..dim, eps, true) + 1)
                    } else {
                        let kt = d.iter().filter(|e| e.0 == 0.0).count();
                        psi.get(kt)
                            - psi.get(count(0..dx, 0.0, false) + 1)
                            - psi.get(count(dx..dim, 0.0, false) + 1)
                    }
                }
                Algorithm::Ksg2 => {
                    let (mut ex, mut ey) = (0.0f64, 0.0f64);
                    for &(_, j) in &d[..k] {
                        ex = ex.max(max_norm(&pt(j)[..dx], &p[..dx]));
                        ey = ey.max(max_norm(&pt(j)[dx..], &p[dx..]));
                    }
                    psi.get(k)
                        - 1.0 / k as f64
                        - psi.get(count(0..dx, ex, false))
                        - psi.get(count(dx..dim, ey, false))
                }
            };
        }
        psi.get(n) + total / n as f64
    }
}

/// Validate columns given as slices, e.g. from the bindings, naming the input.
pub fn check_columns(columns: &[Vec<f64>], what: &str) -> Result<()> {
    check_finite_columns(columns, what)
}
