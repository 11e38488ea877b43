//! # knnmi
//!
//! Exact, fast Kraskov–Stögbauer–Grassberger (KSG) k-nearest-neighbour mutual
//! information in pure Rust, and the four decision conditions of HTS-SAC's feature
//! selection (relevance, change rate, time-delay MI, redundancy).
//!
//! ```
//! use knnmi::{mutual_info, Matrix, MiOptions};
//! let x: Vec<f64> = (0..500).map(|i| (i as f64 * 0.37).sin()).collect();
//! let y: Vec<f64> = x.iter().enumerate().map(|(i, v)| v + 0.1 * (i as f64 * 1.7).cos()).collect();
//! let mi = mutual_info(&Matrix::from_column(x).unwrap(), &Matrix::from_column(y).unwrap(),
//!                      &MiOptions::default()).unwrap();
//! assert!(mi > 0.5);
//! ```

pub mod algorithm;
pub mod cli;
pub mod conditions;
pub mod digamma;
pub mod error;
pub mod io;
pub mod ksg;
pub mod matrix;
pub mod pair;
pub mod parallel;
pub mod permutation;
pub mod render;
pub mod search;
pub mod select;
pub mod strips;
pub mod triple;

pub use conditions::{change_rate, delay_mi, redundancy, relevance, ChangeRate};
pub use error::{KnnmiError, Result};
pub use ksg::{conditional_mutual_info, mutual_info, Algorithm, MiOptions};
pub use matrix::Matrix;
pub use select::{
    decide, select, Decisions, SelectOptions, Selection, Tables, ThresholdMode, Thresholds,
};
