//! The σ noise model of the Methods (Eq. 11): one scale σ sets sensory, motor and fusimotor
//! noise so that motor noise and pure sensory noise contribute equally to y.
//!
//! var(s) = σ; var(m) such that B_lo var(m) B_loᵀ + C_comp B_dt var(m) B_dtᵀ C_compᵀ = σ (for
//! several sensory channels: the mean of the diagonal); var(f) = var(m); corr(m, f)² equals the
//! shared variance (0.5). Motor components are independent with equal variance.
//!
//! Kalman weights for the loop timing of `sim::closed_loop`, x_{k+1} = A_dt x + B_dt u + B_dt m and
//! y_k = C_comp x + B_lo (m − f) + s:
//!   Qn = B_dt Σm B_dtᵀ,  Rn = B_lo (Σm − Σmf − Σfm + Σf) B_loᵀ + Σs,  Nn = B_dt (Σm − Σmf) B_loᵀ.

use crate::error::{Result, SpindleError};
use nalgebra::DMatrix;
use serde::Serialize;

/// Covariances of the three noise sources and the Kalman weights built from them.
#[derive(Clone, Debug, Serialize)]
pub struct NoiseModel {
    /// Noise scale σ (variance of y's pure sensory noise, (rad/s²)²).
    pub sigma: f64,
    /// Variance of each motor-noise component (N² m²).
    pub var_m: f64,
    /// Variance of each fusimotor-noise component (N² m²).
    pub var_f: f64,
    /// Covariance of m and f per component (N² m²).
    pub cov_mf: f64,
    /// Variance of each sensory-noise channel.
    pub var_s: f64,
    /// Process-noise covariance of the discrete model.
    #[serde(serialize_with = "crate::control::ser_matrix")]
    pub qn: DMatrix<f64>,
    /// Measurement-noise covariance.
    #[serde(serialize_with = "crate::control::ser_matrix")]
    pub rn: DMatrix<f64>,
    /// Cross covariance E[(B_dt m)(B_lo(m − f) + s)ᵀ].
    #[serde(serialize_with = "crate::control::ser_matrix")]
    pub nn: DMatrix<f64>,
}

impl NoiseModel {
    /// Builds the model for scale `sigma` and `shared_variance` = corr(m, f)².
    pub fn new(
        sigma: f64,
        shared_variance: f64,
        b_dt: &DMatrix<f64>,
        b_lo: &DMatrix<f64>,
        c_comp: &DMatrix<f64>,
    ) -> Result<Self> {
        if !sigma.is_finite() || sigma <= 0.0 {
            return Err(SpindleError::invalid(
                "sigma",
                sigma,
                "must be finite and > 0",
            ));
        }
        if !(0.0..=1.0).contains(&shared_variance) {
            return Err(SpindleError::invalid(
                "shared_variance",
                shared_variance,
                "is corr(m, f)², must lie in [0, 1]",
            ));
        }
        let ny = c_comp.nrows();
        let m = b_dt.ncols();
        // Eq. 11 per unit motor variance.
        let per_unit =
            b_lo * b_lo.transpose() + c_comp * b_dt * b_dt.transpose() * c_comp.transpose();
        let per_unit_mean = per_unit.diagonal().mean();
        if per_unit_mean <= 0.0 || !per_unit_mean.is_finite() {
            return Err(SpindleError::invalid(
                "B_lo, C_comp B_dt",
                per_unit_mean,
                "motor noise does not reach the sensed signal (Eq. 11 is zero)",
            ));
        }
        let var_m = sigma / per_unit_mean;
        let var_f = var_m;
        let cov_mf = shared_variance.sqrt() * var_m;
        let eye_m = DMatrix::<f64>::identity(m, m);
        let sm = &eye_m * var_m;
        let smf = &eye_m * cov_mf;
        let sf = &eye_m * var_f;
        let ss = DMatrix::<f64>::identity(ny, ny) * sigma;
        let qn = b_dt * &sm * b_dt.transpose();
        let rn = b_lo * (&sm - &smf - smf.transpose() + &sf) * b_lo.transpose() + ss;
        let nn = b_dt * (&sm - &smf) * b_lo.transpose();
        Ok(NoiseModel {
            sigma,
            var_m,
            var_f,
            cov_mf,
            var_s: sigma,
            qn,
            rn,
            nn,
        })
    }

    /// Lower-triangular factor of the joint covariance of one motor component and its
    /// fusimotor partner, [[var_m, cov], [cov, var_f]], for drawing correlated pairs.
    pub fn motor_fusimotor_factor(&self) -> [[f64; 2]; 2] {
        let l11 = self.var_m.sqrt();
        let l21 = self.cov_mf / l11;
        let l22 = (self.var_f - l21 * l21).max(0.0).sqrt();
        [[l11, 0.0], [l21, l22]]
    }
}
