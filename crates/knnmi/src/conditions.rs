//! The four decision conditions of HTS-SAC's feature selection (docs/design.md):
//! (a) relevance I(X_i; R), (b) change rate ΔI_j = I({X_r, X_j}; R) − I(X_r; R),
//! (c) time-delay MI D_i(d) = I(X_{i,t−d}; R_t) within episodes, (d) redundancy I(X_i; X_j).

use crate::algorithm::Algorithm;
use crate::error::{KnnmiError, Result};
use crate::ksg::MiOptions;
use crate::matrix::{check_finite_columns, is_constant, standardize, Matrix};
use crate::pair::mi_pair;
use crate::parallel;
use crate::strips::Column;
use crate::triple::mi_two_one;

/// Validated inputs of the conditions: X (N × d), R (N), options; `names` (d), where
/// known, name the channels in errors.
pub(crate) fn check_xr(
    x: &Matrix,
    r: &[f64],
    names: Option<&[String]>,
    opts: &MiOptions,
) -> Result<()> {
    if r.len() != x.nrows() {
        return Err(KnnmiError::RowMismatch {
            what: "r".into(),
            expected: x.nrows(),
            got: r.len(),
        });
    }
    opts.validate(x.nrows())?;
    x.check_finite("X")?;
    check_finite_columns(std::slice::from_ref(&r.to_vec()), "r")?;
    if opts.algorithm == Algorithm::Ksg2 && !is_constant(r) {
        // with r constant every condition is exactly 0, whatever the channels hold
        opts.check_ties(&[&prep(r, opts.normalize)], "r")?;
        check_channel_ties(x, names, opts)?;
    }
    Ok(())
}

/// [`MiOptions::check_ties`] on every channel of X alone, as the estimates see it
/// (standardised where asked): each condition estimates with one channel (or two) on a
/// side, so a tied channel biases its entries.
pub(crate) fn check_channel_ties(
    x: &Matrix,
    names: Option<&[String]>,
    opts: &MiOptions,
) -> Result<()> {
    if opts.algorithm != Algorithm::Ksg2 {
        return Ok(()); // no copies of the columns on the default path
    }
    for i in 0..x.ncols() {
        let what = match names {
            Some(n) => format!("channel {:?}", n[i]),
            None => format!("X column {i}"),
        };
        opts.check_ties(&[&prep(x.column(i), opts.normalize)], &what)?;
    }
    Ok(())
}

pub(crate) fn prep(col: &[f64], normalize: bool) -> Vec<f64> {
    if normalize {
        standardize(col)
    } else {
        col.to_vec()
    }
}

/// (a) I(X_i; R) for every column i of X.
pub fn relevance(x: &Matrix, r: &[f64], opts: &MiOptions) -> Result<Vec<f64>> {
    check_xr(x, r, None, opts)?;
    parallel::install(opts.threads, || Ok(relevance_unchecked(x, r, opts)))
}

pub(crate) fn relevance_unchecked(x: &Matrix, r: &[f64], opts: &MiOptions) -> Vec<f64> {
    let rc = Column::new(prep(r, opts.normalize));
    parallel::map_range(x.ncols(), |i| {
        let xc = Column::new(prep(x.column(i), opts.normalize));
        mi_pair(&xc, &rc, opts.k, opts.algorithm)
    })
}

/// Result of the change-rate condition.
#[derive(Debug, Clone, PartialEq)]
pub struct ChangeRate {
    /// Index of the reference channel.
    pub reference: usize,
    /// ΔI_j for every column j (0 at the reference).
    pub values: Vec<f64>,
}

/// (b) ΔI_j = I({X_r, X_j}; R) − I(X_r; R) for every j ≠ r. The reference r defaults to
/// the most relevant column; its own entry is 0.
pub fn change_rate(
    x: &Matrix,
    r: &[f64],
    reference: Option<usize>,
    opts: &MiOptions,
) -> Result<ChangeRate> {
    check_xr(x, r, None, opts)?;
    if let Some(c) = reference {
        if c >= x.ncols() {
            return Err(KnnmiError::InvalidArgument(format!(
                "reference column {c} out of range (X has {} columns)",
                x.ncols()
            )));
        }
    }
    parallel::install(opts.threads, || {
        let reference = match reference {
            Some(c) => c,
            None => argmax(&relevance_unchecked(x, r, opts)),
        };
        Ok(ChangeRate {
            reference,
            values: change_rate_unchecked(x, r, reference, opts),
        })
    })
}

pub(crate) fn change_rate_unchecked(
    x: &Matrix,
    r: &[f64],
    reference: usize,
    opts: &MiOptions,
) -> Vec<f64> {
    let rc = Column::new(prep(r, opts.normalize));
    let xr = Column::new(prep(x.column(reference), opts.normalize));
    let base = mi_pair(&xr, &rc, opts.k, opts.algorithm);
    parallel::map_range(x.ncols(), |j| {
        if j == reference {
            return 0.0;
        }
        let xj = Column::new(prep(x.column(j), opts.normalize));
        let joint = if xr.constant && xj.constant || rc.constant {
            0.0
        } else {
            mi_two_one(&xr, &xj, &rc, opts.k, opts.algorithm)
        };
        joint - base
    })
}

/// Index of the largest value (the first one on ties).
pub(crate) fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Contiguous segments of equal episode id (a reappearing id starts a new segment).
pub(crate) fn segments(n: usize, episode: Option<&[i64]>) -> Vec<usize> {
    match episode {
        None => vec![0; n],
        Some(e) => {
            let mut seg = Vec::with_capacity(n);
            let mut s = 0;
            for t in 0..n {
                if t > 0 && e[t] != e[t - 1] {
                    s += 1;
                }
                seg.push(s);
            }
            seg
        }
    }
}

/// Rows t whose pair (t − d, t) lies inside one segment.
pub(crate) fn delayed_rows(seg: &[usize], d: usize) -> Vec<usize> {
    (d..seg.len()).filter(|&t| seg[t - d] == seg[t]).collect()
}

/// Check the delay set-up and return the segment id of every row.
pub(crate) fn check_delay(
    n: usize,
    max_delay: usize,
    episode: Option<&[i64]>,
    k: usize,
) -> Result<Vec<usize>> {
    if let Some(e) = episode {
        if e.len() != n {
            return Err(KnnmiError::RowMismatch {
                what: "episode".into(),
                expected: n,
                got: e.len(),
            });
        }
    }
    let seg = segments(n, episode);
    let mut longest = 0;
    let mut run = 0;
    for t in 0..n {
        run = if t > 0 && seg[t] == seg[t - 1] {
            run + 1
        } else {
            1
        };
        longest = longest.max(run);
    }
    if max_delay >= longest {
        return Err(KnnmiError::MaxDelayTooLong {
            max_delay,
            longest_episode: longest,
        });
    }
    let m = delayed_rows(&seg, max_delay).len();
    if m <= k {
        return Err(KnnmiError::InvalidArgument(format!(
            "only {m} delayed pairs at delay {max_delay} (need more than k = {k}); use a smaller max_delay or more data"
        )));
    }
    Ok(seg)
}

/// (c) D_i(d) = I(X_{i,t−d}; R_t) for d = 0 ..= max_delay, never pairing across episode
/// boundaries. Returns max_delay + 1 rows of d values.
pub fn delay_mi(
    x: &Matrix,
    r: &[f64],
    max_delay: usize,
    episode: Option<&[i64]>,
    opts: &MiOptions,
) -> Result<Vec<Vec<f64>>> {
    check_xr(x, r, None, opts)?;
    let seg = check_delay(x.nrows(), max_delay, episode, opts.k)?;
    parallel::install(opts.threads, || {
        Ok(delay_mi_unchecked(x, r, max_delay, &seg, opts))
    })
}

pub(crate) fn delay_mi_unchecked(
    x: &Matrix,
    r: &[f64],
    max_delay: usize,
    seg: &[usize],
    opts: &MiOptions,
) -> Vec<Vec<f64>> {
    let rows: Vec<Vec<usize>> = (0..=max_delay).map(|d| delayed_rows(seg, d)).collect();
    let targets: Vec<Vec<f64>> = rows
        .iter()
        .map(|rw| rw.iter().map(|&t| r[t]).collect())
        .collect();
    delay_mi_targets(x, &rows, &targets, opts)
}

/// D_i(d) for the delays d = 0 .. rows.len(): `rows[d]` are the rows t of delay d and
/// `targets[d][m]` the target paired with X at row `rows[d][m] - d`.
pub(crate) fn delay_mi_targets(
    x: &Matrix,
    rows: &[Vec<usize>],
    targets: &[Vec<f64>],
    opts: &MiOptions,
) -> Vec<Vec<f64>> {
    parallel::map_range(rows.len(), |d| {
        let rc = Column::new(prep(&targets[d], opts.normalize));
        parallel::map_range(x.ncols(), |i| {
            let col = x.column(i);
            let xs = prep(
                &rows[d].iter().map(|&t| col[t - d]).collect::<Vec<_>>(),
                opts.normalize,
            );
            mi_pair(&Column::new(xs), &rc, opts.k, opts.algorithm)
        })
    })
}

/// (d) I(X_i; X_j) for every pair: a symmetric d × d table whose diagonal is NaN (a
/// variable's MI with itself is not estimated).
pub fn redundancy(x: &Matrix, opts: &MiOptions) -> Result<Vec<Vec<f64>>> {
    opts.validate(x.nrows())?;
    x.check_finite("X")?;
    check_channel_ties(x, None, opts)?;
    parallel::install(opts.threads, || Ok(redundancy_unchecked(x, opts)))
}

pub(crate) fn redundancy_unchecked(x: &Matrix, opts: &MiOptions) -> Vec<Vec<f64>> {
    let d = x.ncols();
    let cols: Vec<Column> =
        parallel::map_range(d, |i| Column::new(prep(x.column(i), opts.normalize)));
    let pairs: Vec<(usize, usize)> = (0..d)
        .flat_map(|i| (i + 1..d).map(move |j| (i, j)))
        .collect();
    let vals: Vec<f64> = parallel::map_range(pairs.len(), |p| {
        let (i, j) = pairs[p];
        mi_pair(&cols[i], &cols[j], opts.k, opts.algorithm)
    });
    let mut out = vec![vec![f64::NAN; d]; d];
    for (&(i, j), v) in pairs.iter().zip(vals) {
        out[i][j] = v;
        out[j][i] = v;
    }
    out
}
