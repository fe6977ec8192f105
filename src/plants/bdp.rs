//! The benchmark double pendulum (BDP) bicycle of the paper's Methods: a linear 3-DoF model
//! M θ̈ + C θ̇ + K θ = H z in θ = [δ, θ1, θ2], built in three steps.
//!
//! 1. The Whipple benchmark equations (Meijaard et al. 2007) for a bicycle whose rear body is
//!    the rear frame with the rider's *lower* body rigidly attached and no upper body
//!    ([`super::whipple`], computed from the parameter table, not typed in), permuted from
//!    Meijaard's [φ, δ] to [δ, θ1] (θ1 = φ, no sign change: both use roll and steer positive
//!    to the right). MP entries: M_MP, v C1, g K0 + v² K2.
//! 2. The linearised double compound pendulum for the upper body on the rear frame:
//!    M gains DP(1,1) = m2 L1², DP(1,2) = DP(2,1) = m2 L1 l2, DP(2,2) = m2 l2² + I2; K gains
//!    DP(1,1) = −m2 L1 g and DP(2,2) = −m2 l2 g. The Methods print +m2 L1 g; in Meijaard's
//!    convention (z down, K0 roll entry m_T z_T = −m_T h_T < 0, gravity destabilising) the
//!    upper body's weight carried at the pelvis must enter with the same sign as K0's roll
//!    entry, so −m2 L1 g (Meijaard's sign convention; the open-loop test shows the gravitational instability).
//! 3. Steering and pelvic stiffness and damping, the same coefficients as the SDP
//!    ([`super::sdp::RiderParams::joints`]): k_s, c_s on δ; k_p, c_p on θ1 − θ2.
//!
//! The upper body carries no centrifugal (cart) term and no yaw inertia: as in the paper,
//! steering reaches it only through the rear frame. See [`super::sdp`] for how the BDP and
//! SDP linearisations compare.

use super::sdp::{
    add_bicycle_json, combined_cog_lean_rad, critical_steer_angle_rad, linear_json,
    JointCoefficients, RiderParams, SlipAngle,
};
use super::whipple::{rows, Whipple, WhippleParams};
use super::Plant;
use crate::error::{Result, SpindleError};
use nalgebra::{DMatrix, Matrix3};
use num_dual::DualNum;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Meijaard index of each paper coordinate among the first two: δ → 1, θ1 (= φ) → 0.
const FROM_MEIJAARD: [usize; 2] = [1, 0];

/// Largest relative mismatch allowed between the Whipple part and rod 1 of the rider
/// parameters: total mass (1 %) and CoG height against l1 = L1/2 (5 %). The paper chose the
/// BDP constants "as similar as possible to the SDP"; a larger gap is a parameter mistake.
const MASS_MATCH: f64 = 0.01;
const HEIGHT_MATCH: f64 = 0.05;

/// BDP parameters. Validate with [`BdpParams::validate`] to get a [`Bdp`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BdpParams {
    /// Forward speed v (m/s).
    pub speed_mps: f64,
    /// Tyre–road friction coefficient μ (for the critical steering angle).
    pub friction_coefficient: f64,
    /// w_r: rear contact point to the projection of the combined CoG on the line of support
    /// (m), for the critical steering angle.
    pub cog_from_rear_contact_m: f64,
    /// Slip-angle model of the critical steering angle.
    #[serde(default)]
    pub slip_angle: SlipAngle,
    /// Whipple table of the bicycle with the rider's lower body in the rear body.
    pub bicycle: WhippleParams,
    /// Upper body, pelvic pivot height L1 and the joints (shared with the SDP).
    pub rider: RiderParams,
}

/// The three matrices of M θ̈ + C θ̇ + K θ = H z at the configured speed.
#[derive(Clone, Debug, PartialEq)]
pub struct BdpMatrices {
    /// M (kg m²).
    pub m: Matrix3<f64>,
    /// C = v C1 (permuted) + damping (N m s/rad).
    pub c: Matrix3<f64>,
    /// K = g K0 + v² K2 (permuted) + DP gravity + stiffness (N m/rad).
    pub k: Matrix3<f64>,
}

impl BdpParams {
    /// Checks every field, and that the Whipple part matches rod 1 (mass within 1 %, CoG
    /// height within 5 % of L1/2), and returns the plant.
    pub fn validate(&self) -> Result<Bdp> {
        if !self.speed_mps.is_finite() || self.speed_mps < 0.0 {
            return Err(SpindleError::invalid(
                "bdp.speed_mps",
                self.speed_mps,
                "must be finite and >= 0",
            ));
        }
        let mu = self.friction_coefficient;
        if !mu.is_finite() || mu <= 0.0 {
            return Err(SpindleError::invalid(
                "bdp.friction_coefficient",
                mu,
                "must be finite and > 0",
            ));
        }
        let whipple = self.bicycle.validate_in("bdp.bicycle")?;
        let wr = self.cog_from_rear_contact_m;
        if !wr.is_finite() || wr < 0.0 || wr >= self.bicycle.wheelbase_m {
            return Err(SpindleError::invalid(
                "bdp.cog_from_rear_contact_m",
                wr,
                "must lie in [0, bicycle.wheelbase_m)",
            ));
        }
        self.rider.check("bdp.rider")?;
        let m_t = self.bicycle.total_mass_kg();
        let m1 = self.rider.lower_mass_kg;
        if ((m_t - m1) / m1).abs() > MASS_MATCH {
            return Err(SpindleError::invalid(
                "bdp.rider.lower_mass_kg",
                m1,
                format!("differs from the bicycle's total mass {m_t} kg by more than 1 %"),
            ));
        }
        let h_t = self.bicycle.com_height_m();
        let l1 = self.rider.lower_com_m();
        if ((h_t - l1) / l1).abs() > HEIGHT_MATCH {
            return Err(SpindleError::invalid(
                "bdp.bicycle.rear_body.z_m",
                self.bicycle.rear_body.z_m,
                format!("puts the bicycle's CoG at {h_t} m, more than 5 % from l1 = L1/2 = {l1} m"),
            ));
        }
        let g = self.bicycle.gravity_mps2;
        let joints = self.rider.joints(g);
        let mats = assemble(&whipple, &self.rider, &joints, self.speed_mps, g);
        for (name, m) in [("M", &mats.m), ("C", &mats.c), ("K", &mats.k)] {
            if m.iter().any(|v| !v.is_finite()) {
                return Err(SpindleError::NotFinite {
                    name: format!("bdp: {name}"),
                });
            }
        }
        if mats.m.cholesky().is_none() {
            return Err(SpindleError::invalid(
                "bdp.rider.upper_mass_kg",
                self.rider.upper_mass_kg,
                "gives a mass matrix that is not positive definite",
            ));
        }
        Ok(Bdp {
            p: self.clone(),
            whipple,
            joints,
            h: self.rider.input_matrix(),
            mats,
        })
    }
}

fn assemble(
    whipple: &Whipple,
    rider: &RiderParams,
    j: &JointCoefficients,
    v: f64,
    g: f64,
) -> BdpMatrices {
    let mp_m = whipple.matrices().m;
    let mp_c = whipple.damping(v);
    let mp_k = whipple.stiffness(v);
    let mut m = Matrix3::zeros();
    let mut c = Matrix3::zeros();
    let mut k = Matrix3::zeros();
    for a in 0..2 {
        for b in 0..2 {
            let (ia, ib) = (FROM_MEIJAARD[a], FROM_MEIJAARD[b]);
            m[(a, b)] = mp_m[(ia, ib)];
            c[(a, b)] = mp_c[(ia, ib)];
            k[(a, b)] = mp_k[(ia, ib)];
        }
    }
    // Double-pendulum entries (rows/columns θ1, θ2).
    let (m2, big_l1, l2) = (
        rider.upper_mass_kg,
        rider.lower_length_m,
        rider.upper_com_m(),
    );
    m[(1, 1)] += m2 * big_l1 * big_l1;
    m[(1, 2)] += m2 * big_l1 * l2;
    m[(2, 1)] += m2 * big_l1 * l2;
    m[(2, 2)] += m2 * l2 * l2 + rider.upper_inertia_kgm2();
    k[(1, 1)] -= m2 * big_l1 * g;
    k[(2, 2)] -= m2 * l2 * g;
    // Joint stiffness and damping.
    k[(0, 0)] += j.steer_stiffness_nm_per_rad;
    c[(0, 0)] += j.steer_damping_nms_per_rad;
    for (a, b, s) in [(1, 1, 1.0), (1, 2, -1.0), (2, 1, -1.0), (2, 2, 1.0)] {
        k[(a, b)] += s * j.pelvic_stiffness_nm_per_rad;
        c[(a, b)] += s * j.pelvic_damping_nms_per_rad;
    }
    BdpMatrices { m, c, k }
}

/// A validated BDP.
#[derive(Clone, Debug)]
pub struct Bdp {
    p: BdpParams,
    whipple: Whipple,
    joints: JointCoefficients,
    h: DMatrix<f64>,
    mats: BdpMatrices,
}

impl Bdp {
    /// The parameters it was built from.
    pub fn params(&self) -> &BdpParams {
        &self.p
    }

    /// The Whipple part (bicycle + lower body), in Meijaard's coordinates.
    pub fn whipple(&self) -> &Whipple {
        &self.whipple
    }

    /// M, C, K at the configured speed.
    pub fn matrices(&self) -> &BdpMatrices {
        &self.mats
    }

    /// Steering and pelvic stiffness and damping (identical to the SDP's for the same rider).
    pub fn joints(&self) -> &JointCoefficients {
        &self.joints
    }

    /// Combined CoG lean angle (rad), with rod 1's moment m1 l1 taken from the Whipple part
    /// (total mass times CoG height).
    pub fn combined_cog_lean_rad(&self, theta1_rad: f64, theta2_rad: f64) -> f64 {
        let b = &self.p.bicycle;
        let r = &self.p.rider;
        combined_cog_lean_rad(
            b.total_mass_kg() * b.com_height_m(),
            r.lower_length_m,
            r.upper_mass_kg,
            r.upper_com_m(),
            theta1_rad,
            theta2_rad,
        )
    }

    /// u_max for the LQR weights, see [`RiderParams::torque_scales_nm`].
    pub fn torque_scales_nm(&self) -> Vec<f64> {
        self.p.rider.torque_scales_nm(self.p.bicycle.gravity_mps2)
    }

    /// The critical steering angle (rad) for this speed and friction, with the bicycle's wheel
    /// base and the configured w_r and slip-angle model.
    pub fn critical_steer_angle_rad(&self) -> f64 {
        critical_steer_angle_rad(
            self.p.speed_mps,
            self.p.friction_coefficient,
            self.p.bicycle.gravity_mps2,
            self.p.bicycle.wheelbase_m,
            self.p.cog_from_rear_contact_m,
            self.p.slip_angle,
        )
    }
}

impl Plant for Bdp {
    fn name(&self) -> &'static str {
        "bdp"
    }
    fn joint_names(&self) -> Vec<&'static str> {
        vec!["steer", "lower_body", "upper_body"]
    }
    fn input_names(&self) -> Vec<&'static str> {
        vec!["steer_torque", "pelvic_torque"]
    }
    fn torque_limits_nm(&self) -> Vec<f64> {
        self.p.rider.torque_limits_nm(self.p.bicycle.gravity_mps2)
    }
    fn mass_matrix(&self, _q: &[f64]) -> DMatrix<f64> {
        DMatrix::from_fn(3, 3, |i, j| self.mats.m[(i, j)])
    }
    fn forces<T: DualNum<f64> + Copy>(&self, q: &[T], qd: &[T]) -> Vec<T> {
        let (c, k) = (&self.mats.c, &self.mats.k);
        (0..3)
            .map(|i| (0..3).map(|j| qd[j] * c[(i, j)] + q[j] * k[(i, j)]).sum())
            .collect()
    }
    fn balance_angle(&self, q: &[f64]) -> f64 {
        self.combined_cog_lean_rad(q[1], q[2])
    }
    fn torque_scales_nm(&self) -> Vec<f64> {
        Self::torque_scales_nm(self)
    }
    fn limit_interval_rad(&self) -> (f64, f64) {
        let c = self.critical_steer_angle_rad();
        (-c, c)
    }
    fn input_matrix(&self) -> DMatrix<f64> {
        self.h.clone()
    }
}

/// The numbers `spindle synth bdp` prints: the linearisation (keys `M0`, `A`, `B`, `C_sens`,
/// `C_comp`, `B_lo`, `eigenvalues`), the BDP's `M`, `C`, `K`, the Whipple part's `M`, `C1`,
/// `K0`, `K2` in Meijaard's [φ, δ] under `whipple` with its weave and capsize speeds, the
/// joint coefficients and the critical steering angle.
pub fn synth_json(p: &Bdp) -> Result<serde_json::Value> {
    let mut v = linear_json(p)?;
    add_bicycle_json(
        &mut v,
        p.p.speed_mps,
        &p.joints,
        p.critical_steer_angle_rad(),
    );
    v["M"] = rows(&p.mats.m).into();
    v["C"] = rows(&p.mats.c).into();
    v["K"] = rows(&p.mats.k).into();
    let w = p.whipple.matrices();
    v["whipple"] = serde_json::json!({
        "coordinates": ["roll_rad", "steer_rad"],
        "M": rows(&w.m),
        "C1": rows(&w.c1),
        "K0": rows(&w.k0),
        "K2": rows(&w.k2),
        "eigenvalues": p.whipple.eigenvalues(p.p.speed_mps).iter().map(|e| [e.re, e.im]).collect::<Vec<_>>(),
        "weave_speed_mps": p.whipple.weave_speed_mps(0.0, 10.0).ok(),
        "capsize_speed_mps": p.whipple.capsize_speed_mps(0.0, 10.0).ok(),
    });
    Ok(v)
}

/// Loads and validates a BDP parameter file (`plants/bdp.toml`): `version = 1`, a `[bdp]`
/// table with `[bdp.bicycle.*]` (Whipple table) and `[bdp.rider]`, no unknown keys.
pub fn load_bdp(path: impl AsRef<Path>) -> Result<Bdp> {
    parse_bdp(
        &super::read_text(path.as_ref())?,
        &path.as_ref().display().to_string(),
    )
}

/// Parses and validates Bdp parameter text; `origin` names it in errors.
pub fn parse_bdp(text: &str, origin: &str) -> Result<Bdp> {
    super::parse_plant_file::<BdpParams>(text, origin, "bdp")?.validate()
}
