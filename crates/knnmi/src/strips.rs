//! What the one-dimensional pair (`pair`) and the 2-D × 1-D estimate (`triple`) share:
//! prepared columns with their bucket-sorted axes, points kept in strips of consecutive
//! rank, the running k-best list of a neighbour search, and the ψ sums of the KSG
//! estimators over the counts. Below both estimators, so neither imports the other.

use crate::algorithm::Algorithm;
use crate::digamma::DigammaTable;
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

/// Position of the first point with key ≥ qy in a key-sorted strip.
#[inline]
pub(crate) fn partition_point_key<P: StripPoint>(pts: &[P], qy: f64) -> usize {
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
