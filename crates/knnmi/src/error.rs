//! The crate's one error type: every invalid input becomes a value, never a panic.

use std::fmt;

/// Everything that can go wrong in knnmi, each variant naming the problem.
#[derive(Debug, Clone, PartialEq)]
pub enum KnnmiError {
    /// A NaN or infinite value in an input.
    NonFinite {
        what: String,
        row: usize,
        col: usize,
    },
    /// Not enough samples for the requested number of neighbours.
    TooFewSamples { n: usize, k: usize },
    /// k must be at least 1.
    ZeroK,
    /// Two inputs that must have the same number of rows do not.
    RowMismatch {
        what: String,
        expected: usize,
        got: usize,
    },
    /// An input without rows or without columns.
    Empty(String),
    /// The maximal delay does not fit inside the longest episode.
    MaxDelayTooLong {
        max_delay: usize,
        longest_episode: usize,
    },
    /// A channel name that the data does not have.
    UnknownChannel(String),
    /// A threshold that is not a finite number (or out of its range).
    BadThreshold { name: String, value: f64 },
    /// Algorithm 2 on a variable with more than N/1000 rows that each equal more than k
    /// other rows: it has no tie rule, so its estimate there is biased (even negative).
    TiedValues {
        what: String,
        rows: usize,
        n: usize,
        k: usize,
    },
    /// Any other invalid argument.
    InvalidArgument(String),
    /// A file, format or parse problem.
    Input(String),
}

impl fmt::Display for KnnmiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KnnmiError::NonFinite { what, row, col } => {
                write!(f, "{what} has a non-finite value (NaN or inf) at row {row}, column {col}")
            }
            KnnmiError::TooFewSamples { n, k } => write!(
                f,
                "need more samples than neighbours: N = {n} but k = {k} (N must be > k)"
            ),
            KnnmiError::ZeroK => write!(f, "k must be at least 1"),
            KnnmiError::RowMismatch { what, expected, got } => {
                write!(f, "{what} has {got} rows, expected {expected}")
            }
            KnnmiError::Empty(what) => write!(f, "{what} is empty"),
            KnnmiError::MaxDelayTooLong { max_delay, longest_episode } => write!(
                f,
                "max_delay = {max_delay} is not shorter than the longest episode ({longest_episode} steps)"
            ),
            KnnmiError::UnknownChannel(name) => write!(f, "unknown channel name {name:?}"),
            KnnmiError::BadThreshold { name, value } => {
                write!(f, "threshold {name} = {value} is not valid")
            }
            KnnmiError::TiedValues { what, rows, n, k } => write!(
                f,
                "{what} has {rows} of its {n} rows each equal to more than k = {k} other rows: algorithm 2 has no rule for tied values and would return a biased (even negative) estimate; use algorithm 1, whose tie rule handles discrete data"
            ),
            KnnmiError::InvalidArgument(msg) => write!(f, "{msg}"),
            KnnmiError::Input(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for KnnmiError {}

/// Result with [`KnnmiError`].
pub type Result<T> = std::result::Result<T, KnnmiError>;
