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

use crate::digamma::DigammaTable;
use crate::ksg::Algorithm;
use crate::matrix::is_constant;
use crate::parallel::map_range;
use crate::search::{
    from_sortable_bits, partition_point_by, partition_point_fast, sort_by_value, sortable_bits,
};

/// Buckets larger than this are sorted by radix instead of insertion.
const INSERTION_LIMIT: usize = 24;
/// Values a boundary search evaluates at once; the sorted values end with this many
/// `+inf`.
const PAD: usize = 8;

/// Values sorted (in `f64::total_cmp` order) with their original indices and ranks, and
/// an index from value to sorted position: N equal-width buckets over [min, max].
#[derive(Debug, Clone)]
pub struct SortedAxis {
    /// The sorted values, then `PAD` × `+inf`.
    pub(crate) values: Vec<f64>,
    pub(crate) order: Vec<u32>,
    pub(crate) rank: Vec<u32>,
    lo: f64,
    /// Buckets per unit of value; 0 when all values fall in one bucket.
    scale: f64,
    /// The last bucket, as a float.
    top: f64,
    /// `first[b]`: the first sorted position whose bucket is ≥ b (`first[nb] = N`).
    first: Vec<u32>,
}

impl SortedAxis {
    /// Sort `values` by a bucket sort (exact: the bucket of a value is a monotone function
    /// of it, and an insertion pass then orders each bucket by `total_cmp`), stable for
    /// equal values.
    pub fn new(values: &[f64]) -> SortedAxis {
        let n = values.len();
        let nb = n.max(1);
        let (lo, hi) = min_max(values);
        let span = hi - lo;
        let scale = if span > 0.0 && span.is_finite() && (nb as f64 / span).is_finite() {
            nb as f64 / span
        } else {
            0.0
        };
        let mut axis = SortedAxis {
            values: vec![f64::INFINITY; n + PAD],
            order: vec![0u32; n],
            rank: vec![0u32; n],
            lo: if n == 0 { 0.0 } else { lo },
            scale,
            top: (nb - 1) as f64,
            first: vec![0u32; nb + 1],
        };
        let buckets: Vec<u32> = values.iter().map(|&v| axis.bucket_of(v) as u32).collect();
        for &b in &buckets {
            axis.first[b as usize] += 1;
        }
        let mut largest = 0;
        let mut start = 0u32;
        for slot in axis.first.iter_mut() {
            let count = *slot;
            largest = largest.max(count);
            *slot = start;
            start += count;
        }
        // the buckets are filled with integer keys of the values' total order, so that
        // the insertion pass below compares integers
        let mut keys = vec![0u64; n];
        let mut cursor = axis.first[..nb].to_vec();
        for (i, (&v, &b)) in values.iter().zip(&buckets).enumerate() {
            let slot = &mut cursor[b as usize];
            keys[*slot as usize] = sortable_bits(v);
            axis.order[*slot as usize] = i as u32;
            *slot += 1;
        }
        if largest as usize > INSERTION_LIMIT {
            // clumped data: radix-sort the crowded buckets, the insertion pass does the rest
            for b in 0..nb {
                let (a, z) = (axis.first[b] as usize, axis.first[b + 1] as usize);
                if z - a > INSERTION_LIMIT {
                    let mut pairs: Vec<(f64, u32)> = (a..z)
                        .map(|p| (from_sortable_bits(keys[p]), axis.order[p]))
                        .collect();
                    sort_by_value(&mut pairs);
                    for (p, (v, i)) in (a..z).zip(pairs) {
                        keys[p] = sortable_bits(v);
                        axis.order[p] = i;
                    }
                }
            }
        }
        // buckets are in order, so no value ever moves past its bucket's start
        insertion_sort(&mut keys, &mut axis.order);
        for (slot, &key) in axis.values.iter_mut().zip(&keys) {
            *slot = from_sortable_bits(key);
        }
        for (pos, &i) in axis.order.iter().enumerate() {
            axis.rank[i as usize] = pos as u32;
        }
        axis
    }

    /// The bucket of a value: monotone non-decreasing in `v` (float subtraction and
    /// multiplication by a positive constant are monotone; the cast saturates).
    #[inline(always)]
    fn bucket_of(&self, v: f64) -> usize {
        // clamped in floating point, so that the cast needs no saturation (NaN: 0)
        ((v - self.lo) * self.scale).max(0.0).min(self.top) as u32 as usize
    }

    /// Number of values.
    #[inline]
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// True when there is no value.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// First sorted position where the monotone predicate (true…true false…false) fails;
    /// `near` is a value close to that boundary and only picks where the search starts.
    ///
    /// The boundary usually lies within a few values of its bucket's first position, so
    /// the predicate is evaluated on a fixed run of `PAD` values there, branch-free (the
    /// `+inf` padding fails every predicate); a run that is all true, or a start already
    /// past the boundary, hands over to galloping.
    #[inline(always)]
    fn boundary(&self, near: f64, pred: impl Fn(f64) -> bool) -> usize {
        let v = &self.values;
        let n = self.len();
        let s = self.first[self.bucket_of(near)] as usize;
        if s == 0 || pred(v[s - 1]) {
            let run = v[s..s + PAD]
                .iter()
                .map(|&x| usize::from(pred(x)))
                .sum::<usize>();
            if run < PAD {
                return s + run;
            }
            gallop(&v[..n], s + PAD, pred)
        } else {
            gallop(&v[..n], s - 1, pred)
        }
    }

    /// The range `[lo, hi)` of sorted positions within `r` of position `pos`:
    /// `|v - q| < r` when `strict`, else `<= r`.
    #[inline(always)]
    pub fn bounds_at(&self, pos: usize, r: f64, strict: bool) -> (usize, usize) {
        let q = self.values[pos];
        // Monotone predicates (float subtraction is monotone in x). |x - q| is x - q above
        // q and q - x below it, exactly; and for r > 0 (strict) or r ≥ 0 (inclusive) a
        // value on the wrong side of q decides itself: q - x ≤ 0 (above q) never reaches
        // r, x - q < 0 (below q) always stays within it.
        debug_assert!(r >= 0.0);
        if !strict {
            (
                self.boundary(q - r, |x| q - x > r),
                self.boundary(q + r, |x| x - q <= r),
            )
        } else if r > 0.0 {
            (
                self.boundary(q - r, |x| q - x >= r),
                self.boundary(q + r, |x| x - q < r),
            )
        } else {
            // |x - q| < 0: the empty range at q
            let at = self.boundary(q, |x| x < q);
            (at, at)
        }
    }

    /// Number of values within `r` of the value at sorted position `pos` (itself included).
    #[inline]
    pub fn count_at(&self, pos: usize, r: f64, strict: bool) -> usize {
        let (lo, hi) = self.bounds_at(pos, r, strict);
        hi - lo
    }
}

/// Stable insertion sort of `keys`, carrying `order` along (the input is nearly sorted:
/// cost N plus the number of inversions).
fn insertion_sort(keys: &mut [u64], order: &mut [u32]) {
    for i in 1..keys.len() {
        if keys[i - 1] <= keys[i] {
            continue;
        }
        let (key, o) = (keys[i], order[i]);
        let mut j = i;
        while j > 0 && keys[j - 1] > key {
            keys[j] = keys[j - 1];
            order[j] = order[j - 1];
            j -= 1;
        }
        keys[j] = key;
        order[j] = o;
    }
}

/// Smallest and largest value (`(inf, -inf)` when empty), with four independent
/// accumulators so that the loop vectorises.
fn min_max(values: &[f64]) -> (f64, f64) {
    let mut lo = [f64::INFINITY; 4];
    let mut hi = [f64::NEG_INFINITY; 4];
    let chunks = values.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for t in 0..4 {
            lo[t] = if c[t] < lo[t] { c[t] } else { lo[t] };
            hi[t] = if c[t] > hi[t] { c[t] } else { hi[t] };
        }
    }
    for &v in rest {
        lo[0] = if v < lo[0] { v } else { lo[0] };
        hi[0] = if v > hi[0] { v } else { hi[0] };
    }
    let fold = |a: [f64; 4], pick: fn(f64, f64) -> f64| pick(pick(a[0], a[1]), pick(a[2], a[3]));
    (fold(lo, f64::min), fold(hi, f64::max))
}

/// First index where the monotone predicate (true…true false…false) fails, searched
/// outwards from `hint` by doubling steps, then halving.
#[inline]
fn gallop(v: &[f64], hint: usize, pred: impl Fn(f64) -> bool) -> usize {
    let n = v.len();
    if hint < n && pred(v[hint]) {
        let mut lo = hint; // pred(v[lo]) holds
        let mut step = 1;
        while lo + step < n && pred(v[lo + step]) {
            lo += step;
            step *= 2;
        }
        let hi = (lo + step).min(n);
        lo + 1 + partition_point_fast(&v[lo + 1..hi], &pred)
    } else {
        let mut hi = hint.min(n); // pred fails at hi (or hi == n)
        let mut step = 1;
        while hi >= step && !pred(v[hi - step]) {
            hi -= step;
            step *= 2;
        }
        let lo = hi.saturating_sub(step);
        lo + partition_point_fast(&v[lo..hi], &pred)
    }
}

/// A prepared one-dimensional variable: values and their sorted axis, built once and
/// reused by every estimate that involves it (a channel meets all others in the
/// redundancy table; each delay pairs all channels with one reward series).
#[derive(Debug, Clone)]
pub struct Column {
    pub(crate) values: Vec<f64>,
    pub(crate) axis: SortedAxis,
    pub(crate) constant: bool,
}

impl Column {
    /// Prepare `values` (already standardised if wanted).
    pub fn new(values: Vec<f64>) -> Column {
        Column {
            axis: SortedAxis::new(&values),
            constant: is_constant(&values),
            values,
        }
    }
}

/// A point that lives in a strip: `key` orders the points within their strip.
pub(crate) trait StripPoint: Copy + Default + Send + Sync {
    /// The within-strip sort key.
    fn key(&self) -> f64;
}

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

/// Strips of consecutive rank along one axis, each in the order of another:
/// `pts[offsets[s]..offsets[s + 1]]`, with the strip's smallest and largest value on the
/// strip axis.
pub(crate) struct Strips<P> {
    pub(crate) pts: Vec<P>,
    /// For each point of `pts`, where it falls in the key order of the strip to its left
    /// and of the one to its right: the number of their points that come before it in
    /// the key axis' sorted order (0 where there is no such strip).
    pub(crate) near: Vec<[u32; 2]>,
    pub(crate) offsets: Vec<usize>,
    pub(crate) xlo: Vec<f64>,
    pub(crate) xhi: Vec<f64>,
}

impl<P: StripPoint> Strips<P> {
    /// Strips of `size` consecutive ranks of `strip_axis`, filled by walking `key_axis`'
    /// sorted order (so every strip comes out sorted by key): `make(i, key_rank)` builds
    /// the point of original index `i`.
    pub(crate) fn build(
        strip_axis: &SortedAxis,
        key_axis: &SortedAxis,
        size: usize,
        make: impl Fn(usize, usize) -> P,
    ) -> Strips<P> {
        let n = strip_axis.len();
        let nstrips = n.div_ceil(size);
        let offsets: Vec<usize> = (0..=nstrips).map(|s| (s * size).min(n)).collect();
        let mut pts = vec![P::default(); n];
        let mut near = vec![[0u32; 2]; n];
        // sentinels: a strip −1 and a strip `nstrips`, forever empty
        let mut filled = vec![0u32; nstrips + 2];
        for (key_rank, &i) in key_axis.order.iter().enumerate() {
            let s = strip_axis.rank[i as usize] as usize / size;
            let slot = offsets[s] + filled[s + 1] as usize;
            pts[slot] = make(i as usize, key_rank);
            near[slot] = [filled[s], filled[s + 2]];
            filled[s + 1] += 1;
        }
        let xs = &strip_axis.values;
        Strips {
            pts,
            near,
            xlo: (0..nstrips).map(|s| xs[offsets[s]]).collect(),
            xhi: (0..nstrips).map(|s| xs[offsets[s + 1] - 1]).collect(),
            offsets,
        }
    }

    /// Number of strips.
    #[inline]
    pub(crate) fn count(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The points of strip `s`.
    #[inline]
    pub(crate) fn strip(&self, s: usize) -> &[P] {
        &self.pts[self.offsets[s]..self.offsets[s + 1]]
    }
}

/// A candidate neighbour: max-norm distance and its x- and y-distances.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    pub(crate) d: f64,
    pub(crate) dx: f64,
    pub(crate) dy: f64,
}

/// The best `k` candidates so far, sorted by distance.
#[derive(Default)]
pub(crate) struct Best {
    pub(crate) k: usize,
    pub(crate) list: Vec<Candidate>,
}

impl Best {
    /// Empty, for the `k` best.
    #[inline]
    pub(crate) fn reset(&mut self, k: usize) {
        self.k = k;
        self.list.clear();
    }

    #[inline]
    pub(crate) fn worst(&self) -> f64 {
        if self.list.len() == self.k {
            self.list[self.k - 1].d
        } else {
            f64::INFINITY
        }
    }

    /// The largest x- and y-distances among the candidates (algorithm 2's radii).
    pub(crate) fn extents(&self) -> (f64, f64) {
        self.list
            .iter()
            .fold((0.0f64, 0.0f64), |(ex, ey), c| (ex.max(c.dx), ey.max(c.dy)))
    }

    /// Offer the points of one side of a key-sorted run, nearest key first, while their key
    /// distance `key_gap(p)` alone can still beat the worst; `rest(p)` is the distance in
    /// the other coordinates (the max-norm takes the larger of the two).
    #[inline(always)]
    pub(crate) fn offer_while<'a, P: 'a>(
        &mut self,
        side: impl Iterator<Item = &'a P>,
        key_gap: impl Fn(&P) -> f64,
        rest: impl Fn(&P) -> f64,
    ) {
        let mut worst = self.worst();
        for p in side {
            let dy = key_gap(p);
            if dy >= worst {
                break;
            }
            let dx = rest(p);
            let d = if dy > dx { dy } else { dx };
            if d < worst {
                self.insert(Candidate { d, dx, dy });
                worst = self.worst();
            }
        }
    }

    /// Insert a candidate (the caller checked that it beats the worst).
    #[inline]
    pub(crate) fn insert(&mut self, c: Candidate) {
        let mut pos = if self.list.len() == self.k {
            self.k - 1
        } else {
            self.list.push(c);
            self.list.len() - 1
        };
        while pos > 0 && self.list[pos - 1].d > c.d {
            self.list[pos] = self.list[pos - 1];
            pos -= 1;
        }
        self.list[pos] = c;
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

/// Runs `query(strips, s, p, lp, rp, scratch)` for every query `p` of every strip `s` (in the
/// strip's y-order), where `lp` and `rp` are the query's positions in y-order in the
/// left and right strips, and `scratch` is reused by the queries of a strip; results by
/// strip, in the strips' order.
pub(crate) fn strip_map<P, S, T, F>(strips: &Strips<P>, query: F) -> Vec<Vec<T>>
where
    P: StripPoint,
    S: Default,
    T: Send,
    F: Fn(&Strips<P>, usize, usize, usize, usize, &mut S) -> T + Sync,
{
    let nstrips = strips.count();
    map_range(nstrips, |s| {
        let own = strips.strip(s);
        let left = if s > 0 { strips.strip(s - 1) } else { &[] };
        let right = if s + 1 < nstrips {
            strips.strip(s + 1)
        } else {
            &[]
        };
        // not `strips.near`: that places a query after the equal keys of earlier y-rank,
        // and with ties at the k-th distance the set of k found (algorithm 2's extents)
        // depends on where a scan starts, so this path keeps its first-equal-key places
        let (mut lp, mut rp) = (0usize, 0usize);
        let mut scratch = S::default();
        own.iter()
            .enumerate()
            .map(|(p, q)| {
                while lp < left.len() && left[lp].key() < q.key() {
                    lp += 1;
                }
                while rp < right.len() && right[rp].key() < q.key() {
                    rp += 1;
                }
                query(strips, s, p, lp, rp, &mut scratch)
            })
            .collect()
    })
}

/// Visits the strips around query `p` of strip `s`, nearest first, while the current
/// worst distance `worst()` reaches into them: `visit(strip, y-position of the query in
/// it)` for the left (`lp`) and right (`rp`) neighbours and any strips beyond.
#[inline(always)]
pub(crate) fn visit_strips<P: StripPoint>(
    strips: &Strips<P>,
    s: usize,
    (qx, qy): (f64, f64),
    lp: usize,
    rp: usize,
    worst: impl Fn() -> f64,
    mut visit: impl FnMut(&[P], usize),
) {
    let nstrips = strips.count();
    let (mut t_left, mut t_right) = (s, s + 1);
    let (mut go_left, mut go_right) = (true, true);
    while go_left || go_right {
        if go_left {
            if t_left == 0 || worst() <= qx - strips.xhi[t_left - 1] {
                go_left = false;
            } else {
                t_left -= 1;
                let pts = strips.strip(t_left);
                let at = if t_left + 1 == s {
                    lp
                } else {
                    partition_point_key(pts, qy)
                };
                visit(pts, at);
            }
        }
        if go_right {
            if t_right >= nstrips || worst() <= strips.xlo[t_right] - qx {
                go_right = false;
            } else {
                let pts = strips.strip(t_right);
                let at = if t_right == s + 1 {
                    rp
                } else {
                    partition_point_key(pts, qy)
                };
                visit(pts, at);
                t_right += 1;
            }
        }
    }
}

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

/// Position of the first point with key ≥ qy in a key-sorted strip.
#[inline]
fn partition_point_key<P: StripPoint>(pts: &[P], qy: f64) -> usize {
    partition_point_by(pts, |p| p.key() < qy)
}

/// Σ ψ(count + shift) over every point of an axis, where count is the number of values
/// within the point's radius (itself included; `radius[pos]` by sorted position) and the
/// count is strict for positive radii under algorithm 1, inclusive otherwise. Summed in
/// fixed chunks, so any thread count gives the same result.
pub(crate) fn psi_count_sum(
    axis: &SortedAxis,
    radius: &[f64],
    algorithm: Algorithm,
    psi: &DigammaTable,
) -> f64 {
    const CHUNK: usize = 2048;
    let n = axis.len();
    let partial = map_range(n.div_ceil(CHUNK), |ch| {
        let range = ch * CHUNK..((ch + 1) * CHUNK).min(n);
        let mut sum = 0.0;
        match algorithm {
            // n_x + 1 where n_x excludes the point itself: the count with it included
            Algorithm::Ksg1 => {
                for pos in range {
                    let r = radius[pos];
                    let (lo, hi) = axis.bounds_at(pos, r, r > 0.0);
                    sum += psi.get(hi - lo);
                }
            }
            // n_x itself (self excluded)
            Algorithm::Ksg2 => {
                for pos in range {
                    let (lo, hi) = axis.bounds_at(pos, radius[pos], false);
                    sum += psi.get(hi - lo - 1);
                }
            }
        }
        sum
    });
    partial.iter().sum()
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

/// Σ over the points of the estimator's k-term: ψ(k) (algorithm 1), ψ(k) − 1/k
/// (algorithm 2). Under algorithm 1 a point whose k-th distance is 0 (ties; `radius` by
/// sorted position on `axis`) uses ψ of its number of exact duplicates in `cols` instead.
pub(crate) fn psi_k_sum(
    k: usize,
    algorithm: Algorithm,
    radius: &[f64],
    axis: &SortedAxis,
    cols: &[&[f64]],
    psi: &DigammaTable,
) -> f64 {
    let n = axis.len();
    match algorithm {
        Algorithm::Ksg1 if radius.contains(&0.0) => {
            let dup = duplicate_counts(cols);
            (0..n)
                .map(|i| {
                    if radius[axis.rank[i] as usize] > 0.0 {
                        psi.get(k)
                    } else {
                        psi.get(dup[i])
                    }
                })
                .sum::<f64>()
        }
        Algorithm::Ksg1 => n as f64 * psi.get(k),
        Algorithm::Ksg2 => n as f64 * (psi.get(k) - 1.0 / k as f64),
    }
}

/// For every point, how many other points coincide with it exactly in every column.
pub(crate) fn duplicate_counts(cols: &[&[f64]]) -> Vec<usize> {
    let n = cols.first().map_or(0, |c| c.len());
    let mut order: Vec<usize> = (0..n).collect();
    // `+ 0.0` maps −0.0 to +0.0 so that equal values sort together
    order.sort_unstable_by(|&a, &b| {
        cols.iter()
            .map(|c| (c[a] + 0.0).total_cmp(&(c[b] + 0.0)))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let same = |a: usize, b: usize| cols.iter().all(|c| c[a] == c[b]);
    let mut out = vec![0; n];
    let mut start = 0;
    for t in 1..=n {
        if t == n || !same(order[t], order[start]) {
            for &i in &order[start..t] {
                out[i] = t - start - 1;
            }
            start = t;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::max_norm;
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
