//! Exact neighbour search in the max-norm: a k-d tree for any dimension and sorted
//! arrays for one-dimensional marginals.
//!
//! Every distance and every range test is computed with the same float operations as
//! the brute-force reference (`|a - b|`, max over coordinates), and the pruning rules
//! rely only on the monotonicity of float subtraction, so results are exactly those of
//! the O(N²) search.

const LEAF_SIZE: usize = 12;
const NO_CHILD: u32 = u32::MAX;

/// Max-norm distance between two points of equal dimension.
#[inline]
pub fn max_norm(a: &[f64], b: &[f64]) -> f64 {
    let mut d = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        let v = (x - y).abs();
        if v > d {
            d = v;
        }
    }
    d
}

#[derive(Debug, Clone, Copy)]
struct Node {
    start: u32,
    end: u32,
    left: u32,
    right: u32,
}

/// A k-d tree over N points of dimension `dim` (row-major input).
#[derive(Debug, Clone)]
pub struct KdTree {
    dim: usize,
    /// Points in tree order, row-major.
    pts: Vec<f64>,
    /// Original index of each point in tree order.
    orig: Vec<u32>,
    nodes: Vec<Node>,
    /// Per node: lo[dim] then hi[dim].
    bounds: Vec<f64>,
}

impl KdTree {
    /// Build over `n = points.len() / dim` row-major points.
    pub fn new(points: &[f64], dim: usize) -> KdTree {
        assert!(dim >= 1 && points.len().is_multiple_of(dim));
        let n = points.len() / dim;
        let mut perm: Vec<u32> = (0..n as u32).collect();
        let mut tree = KdTree {
            dim,
            pts: Vec::new(),
            orig: Vec::new(),
            nodes: Vec::with_capacity(2 * n / LEAF_SIZE + 2),
            bounds: Vec::with_capacity((2 * n / LEAF_SIZE + 2) * 2 * dim),
        };
        if n > 0 {
            tree.build(points, &mut perm, 0, n);
        }
        let mut pts = Vec::with_capacity(points.len());
        for &p in &perm {
            let p = p as usize;
            pts.extend_from_slice(&points[p * dim..(p + 1) * dim]);
        }
        tree.pts = pts;
        tree.orig = perm;
        tree
    }

    fn build(&mut self, points: &[f64], perm: &mut [u32], start: usize, end: usize) -> u32 {
        let dim = self.dim;
        let id = self.nodes.len() as u32;
        let mut lo = vec![f64::INFINITY; dim];
        let mut hi = vec![f64::NEG_INFINITY; dim];
        for &p in &perm[start..end] {
            let p = p as usize;
            for d in 0..dim {
                let v = points[p * dim + d];
                if v < lo[d] {
                    lo[d] = v;
                }
                if v > hi[d] {
                    hi[d] = v;
                }
            }
        }
        self.bounds.extend_from_slice(&lo);
        self.bounds.extend_from_slice(&hi);
        self.nodes.push(Node {
            start: start as u32,
            end: end as u32,
            left: NO_CHILD,
            right: NO_CHILD,
        });
        let (split, extent) = (0..dim)
            .map(|d| (d, hi[d] - lo[d]))
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        if end - start <= LEAF_SIZE || extent <= 0.0 {
            return id;
        }
        let mid = (start + end) / 2;
        perm[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            points[a as usize * dim + split].total_cmp(&points[b as usize * dim + split])
        });
        let left = self.build(points, perm, start, mid);
        let right = self.build(points, perm, mid, end);
        let node = &mut self.nodes[id as usize];
        node.left = left;
        node.right = right;
        id
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.orig.len()
    }

    /// True when the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.orig.is_empty()
    }

    #[inline]
    fn lo(&self, node: u32) -> &[f64] {
        let o = node as usize * 2 * self.dim;
        &self.bounds[o..o + self.dim]
    }

    #[inline]
    fn hi(&self, node: u32) -> &[f64] {
        let o = node as usize * 2 * self.dim + self.dim;
        &self.bounds[o..o + self.dim]
    }

    /// Smallest max-norm distance from `q` to the node's bounding box.
    #[inline]
    fn min_dist(&self, node: u32, q: &[f64]) -> f64 {
        let (lo, hi) = (self.lo(node), self.hi(node));
        let mut d = 0.0f64;
        for i in 0..self.dim {
            let v = if q[i] < lo[i] {
                lo[i] - q[i]
            } else if q[i] > hi[i] {
                q[i] - hi[i]
            } else {
                0.0
            };
            if v > d {
                d = v;
            }
        }
        d
    }

    /// Largest max-norm distance from `q` to any corner of the node's bounding box.
    #[inline]
    fn max_dist(&self, node: u32, q: &[f64]) -> f64 {
        let (lo, hi) = (self.lo(node), self.hi(node));
        let mut d = 0.0f64;
        for i in 0..self.dim {
            let v = (lo[i] - q[i]).abs().max((hi[i] - q[i]).abs());
            if v > d {
                d = v;
            }
        }
        d
    }

    /// The `k` nearest neighbours of `q`, excluding the point whose original index is
    /// `exclude`, as `(distance, original index)` sorted by distance, into `out`.
    pub fn knn(&self, q: &[f64], k: usize, exclude: usize, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 || self.is_empty() {
            return;
        }
        self.knn_node(0, q, k, exclude as u32, out);
    }

    fn knn_node(&self, node: u32, q: &[f64], k: usize, exclude: u32, best: &mut Vec<(f64, u32)>) {
        let n = self.nodes[node as usize];
        if n.left == NO_CHILD {
            let dim = self.dim;
            for t in n.start as usize..n.end as usize {
                let idx = self.orig[t];
                if idx == exclude {
                    continue;
                }
                let d = max_norm(&self.pts[t * dim..(t + 1) * dim], q);
                insert_best(best, k, d, idx);
            }
            return;
        }
        let (dl, dr) = (self.min_dist(n.left, q), self.min_dist(n.right, q));
        let (first, df, second, ds) = if dl <= dr {
            (n.left, dl, n.right, dr)
        } else {
            (n.right, dr, n.left, dl)
        };
        if best.len() < k || df < best[k - 1].0 {
            self.knn_node(first, q, k, exclude, best);
        }
        if best.len() < k || ds < best[k - 1].0 {
            self.knn_node(second, q, k, exclude, best);
        }
    }

    /// Number of points `p` (self included) with `max_norm(p, q) < r` (`strict`) or `<= r`.
    pub fn count(&self, q: &[f64], r: f64, strict: bool) -> usize {
        if self.is_empty() {
            return 0;
        }
        self.count_node(0, q, r, strict)
    }

    fn count_node(&self, node: u32, q: &[f64], r: f64, strict: bool) -> usize {
        let inside = |d: f64| if strict { d < r } else { d <= r };
        if !inside(self.min_dist(node, q)) {
            return 0;
        }
        let n = self.nodes[node as usize];
        if inside(self.max_dist(node, q)) {
            return (n.end - n.start) as usize;
        }
        if n.left == NO_CHILD {
            let dim = self.dim;
            return (n.start as usize..n.end as usize)
                .filter(|&t| inside(max_norm(&self.pts[t * dim..(t + 1) * dim], q)))
                .count();
        }
        self.count_node(n.left, q, r, strict) + self.count_node(n.right, q, r, strict)
    }
}

/// First index where the monotone predicate (true…true false…false) is false, by a
/// branch-free halving search (the compiler turns the step into a conditional move).
#[inline]
pub fn partition_point_by<T: Copy>(v: &[T], pred: impl Fn(T) -> bool) -> usize {
    let mut size = v.len();
    if size == 0 {
        return 0;
    }
    let mut base = 0usize;
    while size > 1 {
        let half = size / 2;
        let mid = base + half;
        // a conditional move, not a branch: the outcome is a coin flip
        base = std::hint::select_unpredictable(pred(v[mid]), mid, base);
        size -= half;
    }
    base + usize::from(pred(v[base]))
}

/// [`partition_point_by`] over values.
#[inline]
pub fn partition_point_fast(v: &[f64], pred: impl Fn(f64) -> bool) -> usize {
    partition_point_by(v, pred)
}

/// The order of `f64::total_cmp` as unsigned integers (flip the sign bit of positive
/// numbers, every bit of negative ones).
#[inline]
pub(crate) fn sortable_bits(v: f64) -> u64 {
    // negative values: every bit flipped; the others: the sign bit set (branch-free)
    let b = v.to_bits();
    b ^ ((((b as i64) >> 63) as u64) | (1 << 63))
}

/// The value whose [`sortable_bits`] are `key`.
#[inline]
pub(crate) fn from_sortable_bits(key: u64) -> f64 {
    f64::from_bits(key ^ ((((!key as i64) >> 63) as u64) | (1 << 63)))
}

/// Sort `(value, index)` pairs by value in `total_cmp` order: an LSD radix sort on the
/// value's bits (six 11-bit digits; digits equal for every key are skipped) for large
/// inputs, a comparison sort for small ones. Stable, so equal values keep index order.
pub fn sort_by_value(pairs: &mut [(f64, u32)]) {
    const BITS: u32 = 11;
    const BUCKETS: usize = 1 << BITS;
    if pairs.len() < 512 {
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        return;
    }
    let mut keyed: Vec<(u64, f64, u32)> = pairs
        .iter()
        .map(|&(v, i)| (sortable_bits(v), v, i))
        .collect();
    let mut other = keyed.clone();
    let (mut and_all, mut or_all) = (u64::MAX, 0u64);
    for e in &keyed {
        and_all &= e.0;
        or_all |= e.0;
    }
    let varying = and_all ^ or_all;
    let mut shift = 0;
    while shift < 64 {
        if (varying >> shift) & (BUCKETS as u64 - 1) != 0 {
            let mut counts = vec![0usize; BUCKETS + 1];
            for e in &keyed {
                counts[((e.0 >> shift) as usize & (BUCKETS - 1)) + 1] += 1;
            }
            for b in 1..=BUCKETS {
                counts[b] += counts[b - 1];
            }
            for e in &keyed {
                let b = (e.0 >> shift) as usize & (BUCKETS - 1);
                other[counts[b]] = *e;
                counts[b] += 1;
            }
            std::mem::swap(&mut keyed, &mut other);
        }
        shift += BITS;
    }
    for (dst, e) in pairs.iter_mut().zip(&keyed) {
        *dst = (e.1, e.2);
    }
}

/// Sorted values of a one-dimensional marginal, for exact range counts.
///
/// Besides the sorted values it keeps a bucket index (the position of the first value in
/// each of ~N equal-width value buckets), so that a boundary search starts from a range
/// of a few values instead of the whole array: O(1) expected per count for continuous
/// data. The index only narrows the search: the range is verified with the exact
/// predicate and widened to the whole array when rounding or clumped data defeat it.
#[derive(Debug, Clone)]
pub struct Sorted1D {
    values: Vec<f64>,
    rank: Vec<u32>,
    lo: f64,
    inv_width: f64,
    buckets: Vec<u32>,
}

impl Sorted1D {
    /// Sort a copy of `values`, remembering where each original point went.
    pub fn new(values: &[f64]) -> Sorted1D {
        let mut pairs: Vec<(f64, u32)> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| (v, i as u32))
            .collect();
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut rank = vec![0u32; values.len()];
        for (pos, &(_, i)) in pairs.iter().enumerate() {
            rank[i as usize] = pos as u32;
        }
        let values: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let n = values.len();
        let (lo, hi) = (
            values.first().copied().unwrap_or(0.0),
            values.last().copied().unwrap_or(0.0),
        );
        let nb = n.max(1);
        let span = hi - lo;
        let inv_width = if span > 0.0 && span.is_finite() {
            nb as f64 / span
        } else {
            0.0
        };
        // buckets[b] = first position whose value falls in a bucket ≥ b
        let mut buckets = vec![0u32; nb + 2];
        let mut pos = 0usize;
        for (b, slot) in buckets.iter_mut().enumerate() {
            while pos < n && Self::bucket_of(values[pos], lo, inv_width, nb) < b {
                pos += 1;
            }
            *slot = pos as u32;
        }
        Sorted1D {
            values,
            rank,
            lo,
            inv_width,
            buckets,
        }
    }

    #[inline]
    fn bucket_of(v: f64, lo: f64, inv_width: f64, nb: usize) -> usize {
        let b = (v - lo) * inv_width;
        if b.is_nan() || b <= 0.0 {
            0
        } else {
            (b as usize).min(nb)
        }
    }

    /// Original indices in sorted order.
    pub fn order(&self) -> Vec<u32> {
        let mut order = vec![0u32; self.rank.len()];
        for (i, &pos) in self.rank.iter().enumerate() {
            order[pos as usize] = i as u32;
        }
        order
    }

    /// First position where the monotone `pred` fails; `near` is a value close to that
    /// boundary, used only to pick the starting range.
    #[inline]
    fn boundary(&self, near: f64, pred: impl Fn(f64) -> bool) -> usize {
        let v = &self.values;
        let n = v.len();
        let nb = self.buckets.len() - 2;
        let b = Self::bucket_of(near, self.lo, self.inv_width, nb);
        let a = self.buckets[b.saturating_sub(1)] as usize;
        let z = self.buckets[(b + 2).min(nb + 1)] as usize;
        // the boundary lies in [a, z] when pred holds just before a and fails at z
        if (a == 0 || pred(v[a - 1])) && (z == n || !pred(v[z])) {
            a + partition_point_fast(&v[a..z], &pred)
        } else {
            partition_point_fast(v, &pred)
        }
    }

    /// Number of values `v` (self included) with `|v - q| < r` (`strict`) or `<= r`.
    #[inline]
    pub fn count(&self, q: f64, r: f64, strict: bool) -> usize {
        // Both predicates are monotone along the sorted array (float subtraction is
        // monotone), and |v - q| equals v - q above q and q - v below it exactly.
        if strict {
            self.boundary(q + r, |x| x < q || x - q < r)
                - self.boundary(q - r, |x| x < q && q - x >= r)
        } else {
            self.boundary(q + r, |x| x < q || x - q <= r)
                - self.boundary(q - r, |x| x < q && q - x > r)
        }
    }

    /// The same count around original point `i` (whose value is `q`).
    #[inline]
    pub fn count_point(&self, _i: usize, q: f64, r: f64, strict: bool) -> usize {
        self.count(q, r, strict)
    }
}

/// Insert `(d, id)` into the sorted list of the best `k` when it beats the worst.
#[inline]
fn insert_best(best: &mut Vec<(f64, u32)>, k: usize, d: f64, id: u32) {
    let full = best.len() == k;
    if full && d >= best[k - 1].0 {
        return;
    }
    let mut pos = if full { k - 1 } else { best.len() };
    if !full {
        best.push((d, id));
    }
    while pos > 0 && best[pos - 1].0 > d {
        best[pos] = best[pos - 1];
        pos -= 1;
    }
    best[pos] = (d, id);
}

/// Range counting in a marginal space of any dimension.
#[derive(Debug, Clone)]
pub enum Marginal {
    /// One-dimensional marginal.
    Sorted(Sorted1D),
    /// Multi-dimensional marginal.
    Tree(KdTree),
}

impl Marginal {
    /// Build over row-major points of dimension `dim`.
    pub fn new(points: &[f64], dim: usize) -> Marginal {
        if dim == 1 {
            Marginal::Sorted(Sorted1D::new(points))
        } else {
            Marginal::Tree(KdTree::new(points, dim))
        }
    }

    /// Number of points (self included) within `r` of original point `i` at `q`.
    #[inline]
    pub fn count(&self, i: usize, q: &[f64], r: f64, strict: bool) -> usize {
        match self {
            Marginal::Sorted(s) => s.count_point(i, q[0], r, strict),
            Marginal::Tree(t) => t.count(q, r, strict),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_points(n: usize, dim: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        (0..n * dim).map(|_| rng.gen::<f64>()).collect()
    }

    #[test]
    fn radix_sort_matches_total_cmp() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        for n in [0usize, 10, 600, 5000] {
            let mut v: Vec<(f64, u32)> = (0..n)
                .map(|i| {
                    let x = match i % 7 {
                        0 => 0.0,
                        1 => -0.0,
                        2 => (i % 3) as f64,
                        3 => -1e300,
                        _ => rng.gen::<f64>() * 2.0 - 1.0,
                    };
                    (x, i as u32)
                })
                .collect();
            let mut want = v.clone();
            want.sort_by(|a, b| a.0.total_cmp(&b.0));
            sort_by_value(&mut v);
            assert_eq!(
                v.iter().map(|e| (e.0.to_bits(), e.1)).collect::<Vec<_>>(),
                want.iter()
                    .map(|e| (e.0.to_bits(), e.1))
                    .collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn knn_matches_brute_force() {
        for dim in 1..=4 {
            let n = 300;
            let pts = random_points(n, dim, dim as u64);
            let tree = KdTree::new(&pts, dim);
            let mut out = Vec::new();
            for i in 0..n {
                let q = &pts[i * dim..(i + 1) * dim];
                tree.knn(q, 5, i, &mut out);
                let mut brute: Vec<(f64, u32)> = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| (max_norm(&pts[j * dim..(j + 1) * dim], q), j as u32))
                    .collect();
                brute.sort_by(|a, b| a.0.total_cmp(&b.0));
                assert_eq!(out.len(), 5);
                for t in 0..5 {
                    assert_eq!(out[t].0, brute[t].0);
                }
                for r in [0.0, 0.05, out[4].0] {
                    for strict in [true, false] {
                        let b = (0..n)
                            .filter(|&j| {
                                let d = max_norm(&pts[j * dim..(j + 1) * dim], q);
                                if strict {
                                    d < r
                                } else {
                                    d <= r
                                }
                            })
                            .count();
                        assert_eq!(tree.count(q, r, strict), b);
                        if dim == 1 {
                            let s = Sorted1D::new(&pts);
                            assert_eq!(s.count(q[0], r, strict), b);
                            assert_eq!(s.count_point(i, q[0], r, strict), b);
                        }
                    }
                }
            }
        }
    }
}
