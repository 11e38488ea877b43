//! The choice of KSG estimator, below every module that estimates.

use crate::error::{KnnmiError, Result};

/// Which KSG estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Algorithm {
    /// KSG algorithm 1 (strict counts within the joint k-th neighbour distance).
    Ksg1,
    /// KSG algorithm 2 (marginal extents of the k joint neighbours).
    Ksg2,
}

impl Algorithm {
    /// From the number 1 or 2.
    pub fn from_number(n: u32) -> Result<Algorithm> {
        match n {
            1 => Ok(Algorithm::Ksg1),
            2 => Ok(Algorithm::Ksg2),
            _ => Err(KnnmiError::InvalidArgument(format!(
                "algorithm must be 1 or 2, got {n}"
            ))),
        }
    }

    /// 1 or 2.
    pub fn number(self) -> u32 {
        match self {
            Algorithm::Ksg1 => 1,
            Algorithm::Ksg2 => 2,
        }
    }
}
