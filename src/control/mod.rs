//! Linear-quadratic-Gaussian synthesis: discretisation, Riccati equations, LQR, Kalman
//! predictor, the max-metric weights and the σ noise model of the paper's Methods.

pub mod discretise;
pub mod linalg;
pub mod lqg;
pub mod noise;
pub mod riccati;

use crate::error::{Result, SpindleError};
use nalgebra::DMatrix;
use serde::Serializer;

/// Errors with the matrix name if any entry is NaN or infinite.
pub fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SpindleError::NotFinite {
            name: name.to_string(),
        })
    }
}

/// A matrix as a list of rows, the layout numpy and python-control users read.
pub fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

/// serde adaptor: serialise a matrix as a list of rows.
pub fn ser_matrix<S: Serializer>(m: &DMatrix<f64>, s: S) -> std::result::Result<S::Ok, S::Error> {
    use serde::Serialize;
    rows(m).serialize(s)
}
