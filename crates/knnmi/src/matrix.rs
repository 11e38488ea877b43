//! A column-major table of f64 samples: rows are samples, columns are variables.

use crate::error::{KnnmiError, Result};

/// N samples of d variables, stored column by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    nrows: usize,
    columns: Vec<Vec<f64>>,
}

impl Matrix {
    /// Build from columns of equal length. At least one column and one row.
    pub fn from_columns(columns: Vec<Vec<f64>>) -> Result<Matrix> {
        if columns.is_empty() {
            return Err(KnnmiError::Empty("matrix (no columns)".into()));
        }
        let nrows = columns[0].len();
        if nrows == 0 {
            return Err(KnnmiError::Empty("matrix (no rows)".into()));
        }
        for (j, c) in columns.iter().enumerate() {
            if c.len() != nrows {
                return Err(KnnmiError::RowMismatch {
                    what: format!("column {j}"),
                    expected: nrows,
                    got: c.len(),
                });
            }
        }
        Ok(Matrix { nrows, columns })
    }

    /// A single-column matrix.
    pub fn from_column(column: Vec<f64>) -> Result<Matrix> {
        Matrix::from_columns(vec![column])
    }

    /// Build from row-major data of `nrows × ncols`.
    pub fn from_row_major(data: &[f64], nrows: usize, ncols: usize) -> Result<Matrix> {
        if data.len() != nrows * ncols {
            return Err(KnnmiError::InvalidArgument(format!(
                "row-major data has {} values, expected {nrows} × {ncols}",
                data.len()
            )));
        }
        let columns = (0..ncols)
            .map(|j| (0..nrows).map(|i| data[i * ncols + j]).collect())
            .collect();
        Matrix::from_columns(columns)
    }

    /// Number of samples.
    pub fn nrows(&self) -> usize {
        self.nrows
    }

    /// Number of variables.
    pub fn ncols(&self) -> usize {
        self.columns.len()
    }

    /// Column `j`.
    pub fn column(&self, j: usize) -> &[f64] {
        &self.columns[j]
    }

    /// All columns.
    pub fn columns(&self) -> &[Vec<f64>] {
        &self.columns
    }

    /// A new matrix of the given columns (in that order).
    pub fn select(&self, cols: &[usize]) -> Matrix {
        Matrix {
            nrows: self.nrows,
            columns: cols.iter().map(|&j| self.columns[j].clone()).collect(),
        }
    }

    /// A new matrix of the given rows (in that order) of every column.
    pub fn take_rows(&self, rows: &[usize]) -> Matrix {
        Matrix {
            nrows: rows.len(),
            columns: self
                .columns
                .iter()
                .map(|c| rows.iter().map(|&i| c[i]).collect())
                .collect(),
        }
    }

    /// Error naming the first NaN or infinite value, if any.
    pub fn check_finite(&self, what: &str) -> Result<()> {
        check_finite_columns(&self.columns, what)
    }
}

pub(crate) fn check_finite_columns(columns: &[Vec<f64>], what: &str) -> Result<()> {
    for (col, c) in columns.iter().enumerate() {
        if let Some(row) = c.iter().position(|v| !v.is_finite()) {
            return Err(KnnmiError::NonFinite {
                what: what.to_string(),
                row,
                col,
            });
        }
    }
    Ok(())
}

/// Standardise a column: subtract the mean, divide by the sample standard deviation
/// (ddof = 1). A constant column becomes all zeros.
pub fn standardize(column: &[f64]) -> Vec<f64> {
    let n = column.len();
    if n < 2 || is_constant(column) {
        return vec![0.0; n];
    }
    if let Some((mean, sd)) = mean_and_sd(column) {
        return column.iter().map(|v| (v - mean) / sd).collect();
    }
    // The squares overflowed (|values| around 1e154 and up) or underflowed (around
    // 1e-162 and below): standardise the column divided by its largest magnitude, which
    // is the same up to rounding.  Ordinary columns never get here, so their results stay
    // bit-identical.
    let scale = column.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let scaled: Vec<f64> = column.iter().map(|v| v / scale).collect();
    match mean_and_sd(&scaled) {
        Some((mean, sd)) => scaled.iter().map(|v| (v - mean) / sd).collect(),
        None => vec![0.0; n], // constant to within rounding even at unit scale
    }
}

/// Mean and sample standard deviation, or `None` where the variance is not a normal
/// positive float (zero, subnormal, overflowed).
fn mean_and_sd(column: &[f64]) -> Option<(f64, f64)> {
    let n = column.len();
    let mean = lane_sum(column, |v| v) / n as f64;
    let var = lane_sum(column, |v| (v - mean) * (v - mean)) / (n - 1) as f64;
    (var.is_finite() && var >= f64::MIN_POSITIVE).then(|| (mean, var.sqrt()))
}

/// Sum in eight interleaved partial sums, combined pairwise: one sequential chain of
/// additions is bound by the adder's latency; eight independent ones vectorise (and round
/// less).
fn lane_sum(values: &[f64], f: impl Fn(f64) -> f64) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = values.chunks_exact(8);
    for (l, &v) in chunks.remainder().iter().enumerate() {
        lanes[l] = f(v);
    }
    for c in chunks {
        for l in 0..8 {
            lanes[l] += f(c[l]);
        }
    }
    let quad: [f64; 4] = std::array::from_fn(|l| lanes[l] + lanes[l + 4]);
    (quad[0] + quad[2]) + (quad[1] + quad[3])
}

/// True when every value equals the first.
pub fn is_constant(column: &[f64]) -> bool {
    column.iter().all(|&v| v == column[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardize_gives_zero_mean_unit_sd_for_every_length() {
        // lengths around the eight partial sums' chunk size, and one long column
        for n in [2usize, 3, 7, 8, 9, 15, 16, 17, 1001] {
            let column: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 - 3.5).collect();
            let z = standardize(&column);
            let mean = z.iter().sum::<f64>() / n as f64;
            let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
            assert!(mean.abs() < 1e-12, "n={n} mean={mean}");
            assert!((var - 1.0).abs() < 1e-12, "n={n} var={var}");
        }
        assert_eq!(standardize(&[4.0; 5]), vec![0.0; 5]);
        assert_eq!(lane_sum(&[1.0, 2.0, 3.0], |v| v * v), 14.0);
    }

    #[test]
    fn standardize_does_not_depend_on_the_scale_even_at_the_float_limits() {
        let column: Vec<f64> = (0..50).map(|i| ((i * 37) % 23) as f64 - 11.0).collect();
        let unit = standardize(&column);
        for scale in [1e-300, 1e-200, 1e-170, 1e150, 1e154, 1e200, 1e300] {
            let z = standardize(&column.iter().map(|v| v * scale).collect::<Vec<_>>());
            for (a, b) in z.iter().zip(&unit) {
                assert!((a - b).abs() < 1e-12, "scale {scale}: {a} vs {b}");
            }
        }
        // a constant column stays all zeros at any scale
        assert_eq!(standardize(&[1e300, 1e300, 1e300]), vec![0.0; 3]);
    }
}
