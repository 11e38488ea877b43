//! Permutation (surrogate) significance of MI estimates.
//!
//! The target series is shuffled in blocks of consecutive samples that never straddle an
//! episode boundary: the order inside a block is kept, so the target's own short-range
//! autocorrelation survives while its alignment with X is broken. Block length 1 is an
//! ordinary permutation. Seeded: the same seed gives the same null distribution.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::error::{KnnmiError, Result};
use crate::ksg::{mi_prepared, prepare, MiOptions};
use crate::matrix::Matrix;
use crate::parallel;

/// Settings of a permutation test.
#[derive(Debug, Clone, PartialEq)]
pub struct PermutationOptions {
    /// Number of surrogates (default 100).
    pub permutations: usize,
    /// Seed of the shuffles (default 0).
    pub seed: u64,
    /// Samples per shuffled block (default 1: plain permutation).
    pub block_length: usize,
}

impl Default for PermutationOptions {
    fn default() -> Self {
        PermutationOptions {
            permutations: 100,
            seed: 0,
            block_length: 1,
        }
    }
}

/// The outcome of a permutation test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PermutationResult {
    /// The estimate on the data as given.
    pub estimate: f64,
    /// (1 + #{null ≥ estimate}) / (1 + permutations).
    pub p_value: f64,
    /// Quantiles 0.5, 0.9, 0.95 and 0.99 of the null distribution.
    pub null_quantiles: Vec<(f64, f64)>,
    /// Every surrogate estimate, in permutation order.
    pub null: Vec<f64>,
}

/// A block permutation of `0..n`: blocks of `block` consecutive indices inside one
/// segment, shuffled as units.
pub fn block_permutation(
    seg: &[usize],
    block: usize,
    rng: &mut rand::rngs::SmallRng,
) -> Vec<usize> {
    let n = seg.len();
    let block = block.max(1);
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for t in 1..=n {
        if t == n || seg[t] != seg[t - 1] || t - start == block {
            blocks.push((start, t));
            start = t;
        }
    }
    blocks.shuffle(rng);
    blocks.into_iter().flat_map(|(a, b)| a..b).collect()
}

/// The seeded generator of surrogate `p`.
pub(crate) fn rng_for(seed: u64, p: usize) -> rand::rngs::SmallRng {
    rand::rngs::SmallRng::seed_from_u64(seed ^ (p as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Quantile (linear interpolation) of unsorted values.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// Add-one p-value of `estimate` against `null`.
pub fn p_value(estimate: f64, null: &[f64]) -> f64 {
    (1 + null.iter().filter(|&&v| v >= estimate).count()) as f64 / (1 + null.len()) as f64
}

pub(crate) fn summarize(estimate: f64, null: Vec<f64>) -> PermutationResult {
    PermutationResult {
        estimate,
        p_value: p_value(estimate, &null),
        null_quantiles: [0.5, 0.9, 0.95, 0.99]
            .iter()
            .map(|&q| (q, quantile(&null, q)))
            .collect(),
        null,
    }
}

/// The most permutations one test or selection accepts: 10⁷ already resolve p-values of
/// 1e-7 and take hours; far larger counts only overflow the null's allocation.
pub const MAX_PERMUTATIONS: usize = 10_000_000;

/// The permutation count and block length of a test on the segments `seg` (one id per
/// row, as [`crate::conditions`] builds them): a count in `1..=MAX_PERMUTATIONS`, and
/// blocks shorter than the longest episode, since longer ones are never moved and the
/// null would equal the estimate.
pub(crate) fn check_permutations(seg: &[usize], permutations: usize, block: usize) -> Result<()> {
    if permutations == 0 || permutations > MAX_PERMUTATIONS {
        return Err(KnnmiError::InvalidArgument(format!(
            "permutations must be in 1..={MAX_PERMUTATIONS}, got {permutations}"
        )));
    }
    if block == 0 {
        return Err(KnnmiError::InvalidArgument(
            "block_length must be at least 1".into(),
        ));
    }
    let longest = seg
        .chunk_by(|a, b| a == b)
        .map(<[usize]>::len)
        .max()
        .unwrap_or(0);
    if block >= longest {
        return Err(KnnmiError::InvalidArgument(format!(
            "block_length ({block}) must be shorter than the longest episode ({longest} rows): \
             blocks that long are never shuffled"
        )));
    }
    Ok(())
}

/// Significance of I(X; Y) by shuffling Y in blocks (within episodes when given).
pub fn permutation_test(
    x: &Matrix,
    y: &Matrix,
    episode: Option<&[i64]>,
    opts: &MiOptions,
    perm: &PermutationOptions,
) -> Result<PermutationResult> {
    if x.nrows() != y.nrows() {
        return Err(KnnmiError::RowMismatch {
            what: "y".into(),
            expected: x.nrows(),
            got: y.nrows(),
        });
    }
    opts.validate(x.nrows())?;
    if let Some(e) = episode {
        if e.len() != x.nrows() {
            return Err(KnnmiError::RowMismatch {
                what: "episode".into(),
                expected: x.nrows(),
                got: e.len(),
            });
        }
    }
    let xs = prepare(x, "x", opts.normalize)?;
    let ys = prepare(y, "y", opts.normalize)?;
    opts.check_ties_xy(&xs, &ys)?;
    let seg = crate::conditions::segments(x.nrows(), episode);
    check_permutations(&seg, perm.permutations, perm.block_length)?;
    parallel::install(opts.threads, || {
        let estimate = mi_prepared(&xs, &ys, opts.k, opts.algorithm);
        let null: Vec<f64> = parallel::map_range(perm.permutations, |p| {
            let order = block_permutation(&seg, perm.block_length, &mut rng_for(perm.seed, p));
            let yp: Vec<Vec<f64>> = ys
                .iter()
                .map(|c| order.iter().map(|&t| c[t]).collect())
                .collect();
            mi_prepared(&xs, &yp, opts.k, opts.algorithm)
        });
        Ok(summarize(estimate, null))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutation_counts_and_blocks_that_cannot_work_are_refused() {
        let two_episodes = [0, 0, 0, 0, 1, 1, 1];
        assert!(check_permutations(&two_episodes, 99, 3).is_ok());
        for (perms, block) in [(0, 2), (MAX_PERMUTATIONS + 1, 2), (99, 0), (99, 4), (99, 9)] {
            let err = check_permutations(&two_episodes, perms, block).unwrap_err();
            let text = err.to_string();
            assert!(
                text.contains("permutations") || text.contains("block_length"),
                "{text}"
            );
        }
    }
}
