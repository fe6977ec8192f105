//! The compound inverted pendulum (CIP) of standing balance, Eq. 2-3:
//! I θ̈ + c θ̇ − ½ m g l sin θ + k θ = z, with I = m l²/3.

use super::Plant;
use crate::error::{Result, SpindleError};
use nalgebra::{DMatrix, DVector};
use num_dual::DualNum;
use serde::{Deserialize, Serialize};

/// CIP parameters (Methods of the paper). Validate with [`CipParams::validate`] to get a [`Cip`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CipParams {
    /// Body length l (m).
    pub length_m: f64,
    /// Body mass m (kg).
    pub mass_kg: f64,
    /// Gravitational acceleration g (m/s²).
    pub gravity_mps2: f64,
    /// Ankle stiffness k_stiff (N m/rad).
    pub stiffness_nm_per_rad: f64,
    /// Ankle damping c_damp (N m s/rad).
    pub damping_nms_per_rad: f64,
    /// Plantarflexion maximum voluntary torque (N m): commands saturate at ± this.
    pub torque_limit_nm: f64,
    /// Body length over sole length (6.6 in the paper).
    pub body_to_sole_ratio: f64,
    /// Ankle position from the heel as a fraction of the sole length (0.25).
    pub ankle_from_heel_fraction: f64,
    /// Height of the CoG as a fraction of the body length (0.5).
    pub cog_height_fraction: f64,
    /// Margin at each sole edge where no reaction force can act, as a fraction of the sole
    /// length. The paper's text says 0.1 but its interval [−0.0758, 0.2293] follows from 0.
    #[serde(default)]
    pub edge_margin_fraction: f64,
}

impl CipParams {
    /// The paper's values (Methods).
    pub fn paper() -> Self {
        CipParams {
            length_m: 1.85,
            mass_kg: 85.0,
            gravity_mps2: 9.8066,
            stiffness_nm_per_rad: 493.4706,
            damping_nms_per_rad: 30.0,
            torque_limit_nm: 195.0,
            body_to_sole_ratio: 6.6,
            ankle_from_heel_fraction: 0.25,
            cog_height_fraction: 0.5,
            edge_margin_fraction: 0.0,
        }
    }

    /// Checks every field and returns the plant.
    pub fn validate(&self) -> Result<Cip> {
        let positive = [
            ("cip.length_m", self.length_m),
            ("cip.mass_kg", self.mass_kg),
            ("cip.gravity_mps2", self.gravity_mps2),
            ("cip.torque_limit_nm", self.torque_limit_nm),
            ("cip.body_to_sole_ratio", self.body_to_sole_ratio),
            ("cip.cog_height_fraction", self.cog_height_fraction),
        ];
        for (field, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpindleError::invalid(field, v, "must be finite and > 0"));
            }
        }
        let non_negative = [
            ("cip.stiffness_nm_per_rad", self.stiffness_nm_per_rad),
            ("cip.damping_nms_per_rad", self.damping_nms_per_rad),
            ("cip.edge_margin_fraction", self.edge_margin_fraction),
        ];
        for (field, v) in non_negative {
            if !v.is_finite() || v < 0.0 {
                return Err(SpindleError::invalid(field, v, "must be finite and >= 0"));
            }
        }
        let a = self.ankle_from_heel_fraction;
        if !a.is_finite() || a <= 0.0 || a >= 1.0 {
            return Err(SpindleError::invalid(
                "cip.ankle_from_heel_fraction",
                a,
                "must lie strictly between 0 and 1",
            ));
        }
        if self.edge_margin_fraction >= a.min(1.0 - a) {
            return Err(SpindleError::invalid(
                "cip.edge_margin_fraction",
                self.edge_margin_fraction,
                "leaves no area of support on one side of the ankle",
            ));
        }
        let cip = Cip { p: self.clone() };
        let (lo, hi) = cip.critical_interval_rad();
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(SpindleError::invalid(
                "cip.body_to_sole_ratio",
                self.body_to_sole_ratio,
                "sole longer than the CoG height: critical interval undefined",
            ));
        }
        Ok(cip)
    }
}

/// A validated CIP.
#[derive(Clone, Debug)]
pub struct Cip {
    p: CipParams,
}

impl Cip {
    /// The parameters it was built from.
    pub fn params(&self) -> &CipParams {
        &self.p
    }

    /// Rotational inertia about the ankle, I = m l²/3 (kg m²).
    pub fn inertia_kgm2(&self) -> f64 {
        self.p.mass_kg * self.p.length_m * self.p.length_m / 3.0
    }

    /// Lean angles (rad) at which the CoG is above the heel and toe ends of the area of
    /// support: [−asin(b/h), asin(f/h)] with b, f the usable sole length behind and in front
    /// of the ankle and h the CoG height. Positive θ leans forward.
    pub fn critical_interval_rad(&self) -> (f64, f64) {
        let sole = self.p.length_m / self.p.body_to_sole_ratio;
        let h = self.p.cog_height_fraction * self.p.length_m;
        let back = (self.p.ankle_from_heel_fraction - self.p.edge_margin_fraction) * sole;
        let front = (1.0 - self.p.ankle_from_heel_fraction - self.p.edge_margin_fraction) * sole;
        (-(back / h).asin(), (front / h).asin())
    }
}

impl Cip {
    /// D(θ, θ̇) of the one joint (see [`Plant::forces`]).
    fn force<T: DualNum<f64> + Copy>(&self, q: T, qd: T) -> T {
        let p = &self.p;
        let half_mgl = 0.5 * p.mass_kg * p.gravity_mps2 * p.length_m;
        qd * p.damping_nms_per_rad - q.sin() * half_mgl + q * p.stiffness_nm_per_rad
    }
}

impl Plant for Cip {
    fn name(&self) -> &'static str {
        "cip"
    }
    fn joint_names(&self) -> Vec<&'static str> {
        vec!["theta"]
    }
    fn input_names(&self) -> Vec<&'static str> {
        vec!["ankle"]
    }
    fn torque_limits_nm(&self) -> Vec<f64> {
        vec![self.p.torque_limit_nm]
    }
    fn mass_matrix(&self, _q: &[f64]) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, self.inertia_kgm2())
    }
    fn forces<T: DualNum<f64> + Copy>(&self, q: &[T], qd: &[T]) -> Vec<T> {
        vec![self.force(q[0], qd[0])]
    }
    /// The default's arithmetic (H z − D, then the Cholesky solve of the 1 × 1 mass
    /// matrix: two divisions by √I) without its nine small allocations, which were 6 % of a
    /// CIP closed loop.
    fn accel(&self, q: &[f64], qd: &[f64], z: &[f64]) -> DVector<f64> {
        let l = self.inertia_kgm2().sqrt();
        let rhs = 1.0 * z[0] - self.force(q[0], qd[0]);
        DVector::from_element(1, rhs / l / l)
    }
    fn input_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, 1.0)
    }
    fn limit_interval_rad(&self) -> (f64, f64) {
        self.critical_interval_rad()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn critical_interval_matches_paper() {
        let (lo, hi) = CipParams::paper()
            .validate()
            .unwrap()
            .critical_interval_rad();
        assert!((lo + 0.0758).abs() < 5e-5, "{lo}");
        assert!((hi - 0.2293).abs() < 5e-5, "{hi}");
    }

    /// The allocation-free accel is the matrices' solve, bit for bit, over the range of
    /// states and torques a closed loop visits.
    #[test]
    fn accel_is_the_matrix_solve_to_the_bit() {
        let cip = CipParams::paper().validate().unwrap();
        for k in 0..2000 {
            let x = k as f64 / 2000.0;
            let (q, qd) = (0.6 * (x - 0.5), 3.0 * (0.37 - x) * x);
            let z = 400.0 * ((7.0 * x).sin() - 0.2);
            let fast = cip.accel(&[q], &[qd], &[z]);
            let solved = super::super::solve_accel(&cip, &[q], &[qd], &[z]);
            assert_eq!(
                fast[0].to_bits(),
                solved[0].to_bits(),
                "q {q}, qd {qd}, z {z}"
            );
        }
    }

    #[test]
    fn stiffness_is_64_percent_of_critical() {
        let p = CipParams::paper();
        let ratio = p.stiffness_nm_per_rad / (0.5 * p.mass_kg * p.gravity_mps2 * p.length_m);
        assert!((ratio - 0.64).abs() < 1e-3, "{ratio}");
    }
}
