//! The one-dimensional pair I(X; Y), the estimate that dominates a selection (every
//! relevance, delay and redundancy value is one), computed in three cache-friendly sweeps:
//!
//! 1. k nearest neighbours in the plane: points cut into strips of consecutive x-rank,
//!    each strip kept in y-order. The queries of a strip run in that same y-order, so the
//!    query's place in its own strip is known and its place in the adjacent strips moves
//!    forward monotonically: no search, only short scans. For algorithm 1 and k ≤ 8 a
//!    fixed window around that place goes through a branch-free k-smallest network (four
//!    queries at a time in the own strip) before the exact scans beyond it. Each radius
//!    is written straight to the query's x-rank and y-rank.
//! 2. and 3. the marginal counts, each in the sorted order of its own axis: a boundary
//!    starts at the bucket of its value (a value → position index built by the bucket
//!    sort that sorted the axis) and is found by a short exact scan.
//!
//! The estimate only needs the sums of ψ over each axis' counts, so no per-point result
//! is ever gathered back to the original order. Every distance and comparison is the one
//! of the brute-force definition, so the result equals it (tests keep the O(N²)
//! reference).

use crate::algorithm::Algorithm;
use crate::digamma::DigammaTable;
use crate::parallel::map_range;
pub use crate::strips::Column;
use crate::strips::{psi_count_sum, psi_k_sum, strip_map, visit_strips, Best, StripPoint, Strips};

/// A point of the plane's strips: its coordinates and its ranks on both axes.
#[derive(Debug, Clone, Copy, Default)]
struct PairPoint {
    y: f64,
    x: f64,
    x_rank: u32,
    y_rank: u32,
}

impl StripPoint for PairPoint {
    #[inline]
    fn key(&self) -> f64 {
        self.y
    }
}

/// Scan `pts` upwards from `up` and downwards from `down - 1`, keeping the best `k`.
#[inline]
fn scan(pts: &[PairPoint], up: usize, down: usize, qx: f64, qy: f64, best: &mut Best) {
    let gap_x = |p: &PairPoint| (p.x - qx).abs();
    best.offer_while(pts[up..].iter(), |p| p.y - qy, gap_x);
    best.offer_while(pts[..down].iter().rev(), |p| qy - p.y, gap_x);
}

/// The k nearest neighbours of every point, as radii indexed by sorted position on each
/// axis: algorithm 1 puts the k-th neighbour distance on both axes, algorithm 2 the
/// largest x-distance among the k on the x axis and the largest y-distance on the y axis.
fn neighbour_radii(
    cx: &Column,
    cy: &Column,
    k: usize,
    algorithm: Algorithm,
) -> (Vec<f64>, Vec<f64>) {
    let n = cx.values.len();
    // ~sqrt(N(k+1)) points a strip: a query then scans a few points in two or three strips
    let size = (((n * (k + 1)) as f64).sqrt() as usize).clamp(8, n.max(8));
    let strips = Strips::build(&cx.axis, &cy.axis, size, |i, y_rank| PairPoint {
        y: cy.values[i],
        x: cx.values[i],
        x_rank: cx.axis.rank[i],
        y_rank: y_rank as u32,
    });
    let (ys, xs): (Vec<f64>, Vec<f64>) = strips.pts.iter().map(|p| (p.y, p.x)).unzip();
    let kth = |f: StripRadii| map_range(strips.count(), |s| f(&strips, &ys, &xs, s));
    let per_strip = match (algorithm, k) {
        (Algorithm::Ksg1, 1) => kth(strip_kth_distances::<1>),
        (Algorithm::Ksg1, 2) => kth(strip_kth_distances::<2>),
        (Algorithm::Ksg1, 3) => kth(strip_kth_distances::<3>),
        (Algorithm::Ksg1, 4) => kth(strip_kth_distances::<4>),
        (Algorithm::Ksg1, 5) => kth(strip_kth_distances::<5>),
        (Algorithm::Ksg1, 6) => kth(strip_kth_distances::<6>),
        (Algorithm::Ksg1, 7) => kth(strip_kth_distances::<7>),
        (Algorithm::Ksg1, 8) => kth(strip_kth_distances::<8>),
        _ => strip_map(&strips, |strips, s, p, lp, rp, best: &mut Best| {
            neighbours_listed(strips, s, p, lp, rp, k, algorithm, best)
        }),
    };
    let (mut by_x, mut by_y) = (vec![0.0; n], vec![0.0; n]);
    for (xr, yr, rx, ry) in per_strip.into_iter().flatten() {
        by_x[xr as usize] = rx;
        by_y[yr as usize] = ry;
    }
    (by_x, by_y)
}

/// Per query: `(x-rank, y-rank, radius on x, radius on y)`.
type Radii = (u32, u32, f64, f64);

/// The radii of every query of one strip, from the strips and their y- and x-columns.
type StripRadii = fn(&Strips<PairPoint>, &[f64], &[f64], usize) -> Vec<Radii>;

/// The general search: the k best as a sorted candidate list (any k; extents for
/// algorithm 2).
#[allow(clippy::too_many_arguments)]
fn neighbours_listed(
    strips: &Strips<PairPoint>,
    s: usize,
    p: usize,
    lp: usize,
    rp: usize,
    k: usize,
    algorithm: Algorithm,
    scratch: &mut Best,
) -> Radii {
    let own = strips.strip(s);
    let (qx, qy) = (own[p].x, own[p].y);
    scratch.reset(k);
    let best = std::cell::RefCell::new(std::mem::take(scratch));
    // the query is own[p]: scan around it, itself excluded by position
    scan(own, p + 1, p, qx, qy, &mut best.borrow_mut());
    visit_strips(
        strips,
        s,
        (qx, qy),
        lp,
        rp,
        || best.borrow().worst(),
        |pts, at| scan(pts, at, at, qx, qy, &mut best.borrow_mut()),
    );
    *scratch = best.into_inner();
    let (rx, ry) = match algorithm {
        Algorithm::Ksg1 => (scratch.list[k - 1].d, scratch.list[k - 1].d),
        Algorithm::Ksg2 => scratch.extents(),
    };
    (own[p].x_rank, own[p].y_rank, rx, ry)
}

/// Points on each side of a query's y-position that every strip visit evaluates without
/// a branch; the scan goes on beyond them only while it can still improve.
const WINDOW: usize = 4;

/// The K smallest distances seen so far, ascending, updated by a branch-free insertion
/// network (a larger distance simply falls off the end).
#[inline(always)]
fn push_smallest<const K: usize>(m: &mut [f64; K], mut d: f64) {
    for slot in m.iter_mut() {
        let keep = if d < *slot { d } else { *slot };
        d = if d < *slot { *slot } else { d };
        *slot = keep;
    }
}

/// Every point of `pts[a..b]` into the network.
#[inline(always)]
fn push_range<const K: usize>(pts: &[PairPoint], qx: f64, qy: f64, m: &mut [f64; K]) {
    for p in pts {
        let dy = (p.y - qy).abs();
        let dx = (p.x - qx).abs();
        push_smallest(m, if dy > dx { dy } else { dx });
    }
}

/// Points above `pts[b..]` and below `pts[..a]` (y-sorted), while their y-distance
/// alone is below the current K-th distance.
#[inline(always)]
fn push_tails<const K: usize>(
    pts: &[PairPoint],
    a: usize,
    b: usize,
    qx: f64,
    qy: f64,
    m: &mut [f64; K],
) {
    for p in &pts[b..] {
        let dy = p.y - qy;
        if dy >= m[K - 1] {
            break;
        }
        let dx = (p.x - qx).abs();
        push_smallest(m, if dy > dx { dy } else { dx });
    }
    for p in pts[..a].iter().rev() {
        let dy = qy - p.y;
        if dy >= m[K - 1] {
            break;
        }
        let dx = (p.x - qx).abs();
        push_smallest(m, if dy > dx { dy } else { dx });
    }
}

/// Queries whose own-strip windows are evaluated together, one per SIMD lane.
const LANES: usize = 4;

/// The K smallest distances of `LANES` queries at once: `m[slot][lane]`, the same
/// branch-free network as [`push_smallest`], written lane-wise so that it vectorises.
#[inline(always)]
fn push_smallest_lanes<const K: usize>(m: &mut [[f64; LANES]; K], mut d: [f64; LANES]) {
    for slot in m.iter_mut() {
        for l in 0..LANES {
            let keep = if d[l] < slot[l] { d[l] } else { slot[l] };
            d[l] = if d[l] < slot[l] { slot[l] } else { d[l] };
            slot[l] = keep;
        }
    }
}

/// Algorithm 1's k-th neighbour distance of every query of strip `s`, for a compile-time
/// k: `(x-rank, y-rank, ε, ε)` in the strip's y-order. Each query first takes the
/// `WINDOW` points on either side of it in its own strip through the branch-free network
/// (`LANES` queries at a time where the windows fit, from the strip's y- and x-columns
/// `ys`, `xs`), then the exact tails beyond, then the neighbouring strips while they can
/// still hold a closer point.
fn strip_kth_distances<const K: usize>(
    strips: &Strips<PairPoint>,
    ys: &[f64],
    xs: &[f64],
    s: usize,
) -> Vec<Radii> {
    let own = strips.strip(s);
    let (ys, xs) = (&ys[strips.offsets[s]..], &xs[strips.offsets[s]..]);
    let near = &strips.near[strips.offsets[s]..];
    let mut out = Vec::with_capacity(own.len());
    let finish = |p: usize, mut best: [f64; K], out: &mut Vec<Radii>| {
        let q = own[p];
        // the query's place in the neighbouring strips: every point before it there has
        // a smaller y-rank, so y ≤ qy, and every point from it on y ≥ qy
        let [lp, rp] = near[p].map(|at| at as usize);
        let (a, b) = (p.saturating_sub(WINDOW), (p + 1 + WINDOW).min(own.len()));
        push_tails(own, a, b, q.x, q.y, &mut best);
        let m = std::cell::Cell::new(best);
        visit_strips(
            strips,
            s,
            (q.x, q.y),
            lp,
            rp,
            || m.get()[K - 1],
            |pts, at| {
                let mut best = m.get();
                let (a, b) = (at.saturating_sub(WINDOW), (at + WINDOW).min(pts.len()));
                push_range(&pts[a..b], q.x, q.y, &mut best);
                push_tails(pts, a, b, q.x, q.y, &mut best);
                m.set(best);
            },
        );
        let eps = m.get()[K - 1];
        out.push((q.x_rank, q.y_rank, eps, eps));
    };
    let mut p = 0;
    while p < own.len() {
        if p >= WINDOW && p + LANES + WINDOW <= own.len() {
            let mut m = [[f64::INFINITY; LANES]; K];
            let qy: [f64; LANES] = std::array::from_fn(|l| ys[p + l]);
            let qx: [f64; LANES] = std::array::from_fn(|l| xs[p + l]);
            for j in 1..=WINDOW {
                // |y - qy| is y - qy above the query and qy - y below it, exactly
                let above: [f64; LANES] = std::array::from_fn(|l| {
                    let (dy, dx) = (ys[p + l + j] - qy[l], (xs[p + l + j] - qx[l]).abs());
                    if dy > dx {
                        dy
                    } else {
                        dx
                    }
                });
                push_smallest_lanes(&mut m, above);
                let below: [f64; LANES] = std::array::from_fn(|l| {
                    let (dy, dx) = (qy[l] - ys[p + l - j], (xs[p + l - j] - qx[l]).abs());
                    if dy > dx {
                        dy
                    } else {
                        dx
                    }
                });
                push_smallest_lanes(&mut m, below);
            }
            (0..LANES)
                .for_each(|l| finish(p + l, std::array::from_fn(|slot| m[slot][l]), &mut out));
            p += LANES;
        } else {
            let (q, mut best) = (own[p], [f64::INFINITY; K]);
            let (a, b) = (p.saturating_sub(WINDOW), (p + 1 + WINDOW).min(own.len()));
            push_range(&own[a..p], q.x, q.y, &mut best);
            push_range(&own[p + 1..b], q.x, q.y, &mut best);
            finish(p, best, &mut out);
            p += 1;
        }
    }
    out
}

/// I(X; Y) in nats of two prepared one-dimensional variables of equal length (N > k).
pub fn mi_pair(cx: &Column, cy: &Column, k: usize, algorithm: Algorithm) -> f64 {
    if cx.constant || cy.constant {
        return 0.0;
    }
    let n = cx.values.len();
    let (rx, ry) = neighbour_radii(cx, cy, k, algorithm);
    let psi = DigammaTable::shared(n + 1);
    let sum_x = psi_count_sum(&cx.axis, &rx, algorithm, &psi);
    let sum_y = psi_count_sum(&cy.axis, &ry, algorithm, &psi);
    let sum_k = psi_k_sum(k, algorithm, &rx, &cx.axis, &[&cx.values, &cy.values], &psi);
    psi.get(n) + (sum_k - sum_x - sum_y) / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::max_norm;
    use crate::strips::SortedAxis;
    use rand::{Rng, SeedableRng};

    #[test]
    fn neighbours_match_brute_force() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(5);
        for (n, k) in [
            (9usize, 1usize),
            (60, 3),
            (700, 5),
            (3000, 2),
            (500, 8),
            (400, 11),
        ] {
            let mut x: Vec<f64> = (0..n).map(|_| rng.gen::<f64>()).collect();
            let mut y: Vec<f64> = (0..n).map(|_| rng.gen::<f64>()).collect();
            // exact duplicates and ties in one coordinate
            x[1] = x[0];
            y[1] = y[0];
            x[3] = x[2];
            y[5] = y[4];
            let (cx, cy) = (Column::new(x.clone()), Column::new(y.clone()));
            let (e1, e1y) = neighbour_radii(&cx, &cy, k, Algorithm::Ksg1);
            let (ex2, ey2) = neighbour_radii(&cx, &cy, k, Algorithm::Ksg2);
            for i in 0..n {
                let (xr, yr) = (cx.axis.rank[i] as usize, cy.axis.rank[i] as usize);
                let (eps, ex, ey) = (e1[xr], ex2[xr], ey2[yr]);
                let mut d: Vec<(f64, usize)> = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| (max_norm(&[x[j], y[j]], &[x[i], y[i]]), j))
                    .collect();
                d.sort_by(|a, b| a.0.total_cmp(&b.0));
                assert_eq!(eps, d[k - 1].0, "n={n} k={k} i={i}");
                assert_eq!(e1y[yr], eps, "both axes carry the radius");
                // extents: the k-th distance bounds both, and equals one of them
                assert!(ex <= eps && ey <= eps && ex.max(ey) == eps);
            }
        }
    }

    /// Continuous, tied, clumped (one far outlier: one bucket holds nearly everything),
    /// signed zeros, and a span that overflows (every value in one bucket).
    fn awkward_columns(n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        (0..6)
            .map(|case| {
                (0..n)
                    .map(|i| match case {
                        0 => rng.gen::<f64>(),
                        1 if i % 5 == 0 => 0.5,
                        1 => rng.gen::<f64>(),
                        2 if i == 7 => 1e300,
                        2 => rng.gen::<f64>(),
                        3 => [0.0, -0.0, 1.0][i % 3],
                        4 => (rng.gen::<f64>() * 10.0).round() - 5.0,
                        _ if i % 2 == 0 => -1e308 * rng.gen::<f64>(),
                        _ => 1e308 * rng.gen::<f64>(),
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn bucket_sort_matches_stable_total_cmp() {
        for v in awkward_columns(3000, 8) {
            let axis = SortedAxis::new(&v);
            let mut want: Vec<(f64, u32)> =
                v.iter().enumerate().map(|(i, &x)| (x, i as u32)).collect();
            want.sort_by(|a, b| a.0.total_cmp(&b.0));
            assert_eq!(axis.order, want.iter().map(|p| p.1).collect::<Vec<_>>());
            assert!(axis
                .values
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.0.to_bits()));
            for (pos, &i) in axis.order.iter().enumerate() {
                assert_eq!(axis.rank[i as usize] as usize, pos);
            }
        }
    }

    #[test]
    fn counts_match_brute_force() {
        for v in awkward_columns(400, 6) {
            counts_match_on(&v);
        }
    }

    fn counts_match_on(v: &[f64]) {
        let axis = SortedAxis::new(v);
        for pos in 0..v.len() {
            let q = axis.values[pos];
            for r in [0.0, 1e-300, 0.01, 0.2, 2.0, 1e300] {
                for strict in [true, false] {
                    let brute = v
                        .iter()
                        .filter(|&&w| {
                            if strict {
                                (w - q).abs() < r
                            } else {
                                (w - q).abs() <= r
                            }
                        })
                        .count();
                    assert_eq!(axis.count_at(pos, r, strict), brute);
                }
            }
        }
    }
}
