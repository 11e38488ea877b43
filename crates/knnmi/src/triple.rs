//! I({A, B}; C) for three one-dimensional variables: the change-rate estimate of the
//! selection (the reference channel and one more channel against the reward). The strip
//! idea of the pair ([`crate::pair`]) lifted to three dimensions:
//!
//! 1. k nearest neighbours in (A, B, C): strips of consecutive A-rank, each in C-order.
//!    A query scans its own strip outwards in C while the C-distance alone can still beat
//!    its k-th best, then the neighbouring strips while their A-range can.
//! 2. the counts in the (A, B) plane: strips of consecutive A-rank, each in B-order. A
//!    strip wholly inside the query's A-range counts by two binary searches on B; a strip
//!    at its edge also checks A for the points of its B-range.
//! 3. the counts on C, along its sorted axis, as for a pair.
//!
//! Distances and comparisons are those of the brute-force definition, so the result
//! equals it (tests keep the O(N²) reference).

use std::cell::RefCell;

use crate::algorithm::Algorithm;
use crate::digamma::DigammaTable;
use crate::parallel::map_range;
use crate::search::partition_point_by;
use crate::strips::{
    psi_count_sum, psi_k_sum, strip_map, visit_strips, Best, Column, StripPoint, Strips,
};

/// A point of the (A, B, C) strips.
#[derive(Debug, Clone, Copy, Default)]
struct SpacePoint {
    c: f64,
    a: f64,
    b: f64,
    c_rank: u32,
    /// Position of the same point in the plane's strips.
    plane_slot: u32,
}

impl StripPoint for SpacePoint {
    #[inline]
    fn key(&self) -> f64 {
        self.c
    }
}

/// A point of the (A, B) plane's strips.
#[derive(Debug, Clone, Copy, Default)]
struct PlanePoint {
    b: f64,
    a: f64,
    index: u32,
}

impl StripPoint for PlanePoint {
    #[inline]
    fn key(&self) -> f64 {
        self.b
    }
}

#[inline]
fn larger(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// Scan `pts` (C-sorted) upwards from `up` and downwards from `down - 1`, keeping the best
/// `k`; a candidate's `dx` is its distance in the (A, B) plane and `dy` its C-distance.
#[inline]
fn scan(pts: &[SpacePoint], up: usize, down: usize, q: &SpacePoint, best: &mut Best) {
    let gap_ab = |p: &SpacePoint| larger((p.a - q.a).abs(), (p.b - q.b).abs());
    best.offer_while(pts[up..].iter(), |p| p.c - q.c, gap_ab);
    best.offer_while(pts[..down].iter().rev(), |p| q.c - p.c, gap_ab);
}

/// The k nearest neighbours of query `p` of strip `s`: `(plane slot, C-rank, plane
/// radius, C radius)` (algorithm 1: the k-th distance twice; algorithm 2: the largest
/// plane and C distances among the k).
#[allow(clippy::too_many_arguments)]
fn neighbours(
    strips: &Strips<SpacePoint>,
    s: usize,
    p: usize,
    lp: usize,
    rp: usize,
    k: usize,
    algorithm: Algorithm,
    scratch: &mut Best,
) -> (u32, u32, f64, f64) {
    let q = strips.strip(s)[p];
    scratch.reset(k);
    let best = RefCell::new(std::mem::take(scratch));
    // the query is own[p]: scan around it, itself excluded by position
    scan(strips.strip(s), p + 1, p, &q, &mut best.borrow_mut());
    visit_strips(
        strips,
        s,
        (q.a, q.c),
        lp,
        rp,
        || best.borrow().worst(),
        |pts, at| scan(pts, at, at, &q, &mut best.borrow_mut()),
    );
    *scratch = best.into_inner();
    let (rx, rc) = match algorithm {
        Algorithm::Ksg1 => (scratch.list[k - 1].d, scratch.list[k - 1].d),
        Algorithm::Ksg2 => scratch.extents(),
    };
    (q.plane_slot, q.c_rank, rx, rc)
}

/// First position of a B-sorted run where the monotone predicate on B fails.
#[inline]
fn partition(pts: &[PlanePoint], pred: impl Fn(f64) -> bool) -> usize {
    partition_point_by(pts, |p| pred(p.b))
}

/// Number of points (itself included) of the plane within `r` of `q` (in strip `s`) in
/// the max-norm: `< r` when `strict`, else `<= r`.
fn plane_count(
    plane: &Strips<PlanePoint>,
    s: usize,
    q: &PlanePoint,
    r: f64,
    strict: bool,
) -> usize {
    let inside = |v: f64, c: f64| {
        let d = (v - c).abs();
        if strict {
            d < r
        } else {
            d <= r
        }
    };
    let in_strip = |t: usize| {
        let pts = plane.strip(t);
        let (qb, qa) = (q.b, q.a);
        // the B-range: the exact monotone predicates of the sorted axis
        let (lo, hi) = if strict {
            (
                partition(pts, |b| b < qb && qb - b >= r),
                partition(pts, |b| b < qb || b - qb < r),
            )
        } else {
            (
                partition(pts, |b| b < qb && qb - b > r),
                partition(pts, |b| b < qb || b - qb <= r),
            )
        };
        if inside(plane.xlo[t], qa) && inside(plane.xhi[t], qa) {
            hi - lo
        } else {
            pts[lo..hi].iter().filter(|p| inside(p.a, qa)).count()
        }
    };
    // strips beyond the first one whose nearest A-value is outside are outside too
    let mut total = in_strip(s);
    for t in s + 1..plane.count() {
        if !inside(plane.xlo[t], q.a) {
            break;
        }
        total += in_strip(t);
    }
    for t in (0..s).rev() {
        if !inside(plane.xhi[t], q.a) {
            break;
        }
        total += in_strip(t);
    }
    total
}

/// Σ ψ over the plane counts of every point, with radii by plane slot: ψ(n_x + 1) for
/// algorithm 1 (strict when positive), ψ(n_x) for algorithm 2. Summed in fixed strips,
/// so any thread count gives the same result.
fn plane_psi_sum(
    plane: &Strips<PlanePoint>,
    radius: &[f64],
    algorithm: Algorithm,
    psi: &DigammaTable,
) -> f64 {
    let partial = map_range(plane.count(), |s| {
        let start = plane.offsets[s];
        plane
            .strip(s)
            .iter()
            .enumerate()
            .map(|(p, q)| {
                let r = radius[start + p];
                match algorithm {
                    Algorithm::Ksg1 => psi.get(plane_count(plane, s, q, r, r > 0.0)),
                    Algorithm::Ksg2 => psi.get(plane_count(plane, s, q, r, false) - 1),
                }
            })
            .sum::<f64>()
    });
    partial.iter().sum()
}

/// I({A, B}; C) in nats of three prepared one-dimensional variables of equal length
/// (N > k; the caller has handled constant sets).
pub fn mi_two_one(ca: &Column, cb: &Column, cc: &Column, k: usize, algorithm: Algorithm) -> f64 {
    let n = ca.values.len();
    // strip sizes tuned at N = 10,000 (Gaussian data, k = 3): plane strips about as wide
    // as a count's square, space strips a little wider than a query's neighbourhood
    let plane_size = ((4.0 * (n as f64).sqrt()) as usize).clamp(8, n.max(8));
    let space_size = ((n as f64).powf(2.0 / 3.0) * (k as f64).cbrt() * 0.5) as usize;
    let space_size = space_size.clamp(8, n.max(8));
    let plane = Strips::build(&ca.axis, &cb.axis, plane_size, |i, _| PlanePoint {
        b: cb.values[i],
        a: ca.values[i],
        index: i as u32,
    });
    let mut slot = vec![0u32; n];
    for (pos, p) in plane.pts.iter().enumerate() {
        slot[p.index as usize] = pos as u32;
    }
    let space = Strips::build(&ca.axis, &cc.axis, space_size, |i, c_rank| SpacePoint {
        c: cc.values[i],
        a: ca.values[i],
        b: cb.values[i],
        c_rank: c_rank as u32,
        plane_slot: slot[i],
    });
    let per_strip = strip_map(&space, |st, s, p, lp, rp, best: &mut Best| {
        neighbours(st, s, p, lp, rp, k, algorithm, best)
    });
    let (mut by_slot, mut by_c) = (vec![0.0; n], vec![0.0; n]);
    for (ps, cr, rx, rc) in per_strip.into_iter().flatten() {
        by_slot[ps as usize] = rx;
        by_c[cr as usize] = rc;
    }
    let psi = DigammaTable::shared(n + 1);
    let sum_x = plane_psi_sum(&plane, &by_slot, algorithm, &psi);
    let sum_c = psi_count_sum(&cc.axis, &by_c, algorithm, &psi);
    let cols = [&ca.values[..], &cb.values[..], &cc.values[..]];
    let sum_k = psi_k_sum(k, algorithm, &by_c, &cc.axis, &cols, &psi);
    psi.get(n) + (sum_k - sum_x - sum_c) / n as f64
}
