//! The steered double pendulum (SDP) bicycle of the paper's Methods, Eq. 12–14: a double
//! compound pendulum (rod 1: bicycle + rider's lower body; rod 2: upper body) on a massless
//! cart whose lateral acceleration α(δ) is set by the steering angle through the planar
//! kinematic bicycle model, plus a torsional spring–mass–damper for the steering assembly.
//!
//! Coordinates θ = [δ, θ1, θ2] (steer, lower-body lean, upper-body lean; leans absolute, from
//! the vertical), inputs z = [T_δ, T_θ]. Signs follow the benchmark bicycle (Meijaard et al.
//! 2007) so that the SDP and the BDP share them: lean positive to the right, steer positive to
//! the right, and steering to the right accelerates the base to the right, which rights a
//! bicycle leaning right (steering into the lean). With these coordinates
//!
//! ```text
//! I_s δ̈ + c_s δ̇ + k_s δ = T_δ                                                   (Eq. 14)
//! d3 θ̈1 + d4 cos(θ1−θ2) θ̈2 + d4 sin(θ1−θ2) θ̇2² + d1 cos θ1 α(δ) − f1 sin θ1
//!        + k_p (θ1−θ2) + c_p (θ̇1−θ̇2) = −T_θ                                   (Eq. 12, row 1)
//! d4 cos(θ1−θ2) θ̈1 + d5 θ̈2 − d4 sin(θ1−θ2) θ̇1² + d2 cos θ2 α(δ) − f2 sin θ2
//!        − k_p (θ1−θ2) − c_p (θ̇1−θ̇2) = +T_θ                                   (Eq. 12, row 2)
//! α(δ) = v² cos β(δ) tan δ / W,   β ≈ w_r δ / W  (or β = atan(w_r tan δ / W))   (Eq. 13 ff.)
//! ```
//!
//! Two deliberate departures from the equations as printed (each checked on a prototype and tested):
//! the (2,1) velocity term is −d4 sin(θ1−θ2) θ̇1 (the Lagrangian form; the print has +), and
//! the pelvic torque acts between the rods, [−T_θ, +T_θ] on (θ1, θ2) — the printed [0, T_θ]
//! is kept as [`PelvicTorque::PaperLiteral`].
//!
//! # How the SDP and the BDP linearisations differ
//!
//! Both have A = [[0, I], [−M⁻¹K, −M⁻¹C]] in the same coordinates. In the SDP the steering
//! row is a bare spring–mass–damper: δ̈ depends on δ, δ̇ and T_δ only, so the lean never acts
//! back on the handlebars, and steering reaches the leans only through the centrifugal
//! stiffness d_i v²/W (columns δ of K, rows θ1 and θ2) — including the upper body, which
//! feels the cart acceleration too. In the BDP ([`super::bdp`]) the Whipple part adds passive
//! steering torques from the lean (g K0 and v² K2 entries in the δ row: the front assembly's
//! static moment S_A and the trail), the gyroscopic and trail terms of v C1 (δ̇ in the roll
//! row, φ̇ in the steer row), and inertial coupling M_φδ between roll and steer; its
//! centrifugal term acts on the rear frame only (the upper body is attached by the double
//! pendulum, which carries no cart acceleration). `tests/bicycle_plants.rs` prints both A.
//!
//! With the shipped files (v = 5 m/s), the lower rows of A = [θ̈ as a function of
//! δ, θ1, θ2, δ̇, θ̇1, θ̇2] are
//!
//! ```text
//!        SDP                                          BDP
//! δ̈   [ −100    0      0     −400   0      0    ]   [ −206.2  −8.23  26.18  −520.0  297.6 −279.8 ]
//! θ̈1  [ −31.51  20.15 −7.537  0    −80.53  80.53]   [ −13.89  20.36 −8.354   14.37 −89.83  89.27 ]
//! θ̈2  [  16.16 −40.14  33.68  0     286.7 −286.7]   [  32.05 −40.64  35.56  −33.16  308.1 −306.8 ]
//! ```
//!
//! The lean rows agree closely (same rods, same pelvic spring and damper, centrifugal
//! stiffness of the same sign); the steering rows do not: in the BDP a roll to the right
//! (θ1 > 0) and a roll rate turn the handlebars (δ row, θ1 and θ̇1 columns), and the
//! inertial coupling M_φδ spreads every torque over all three joints (B has no zeros in its
//! lower block). Both are open-loop unstable by the same real pair (SDP +2.90 and +0.121 /s,
//! BDP +2.84 and +0.116 /s): the rider–bicycle falling over, and the upper body falling
//! over on its weak pelvic spring.
//!
//! Observability from the pelvic row [0 −1 1] C_comp is weak in the SDP's slow steering mode
//! (λ ≈ −0.25 /s, PBH margin 4e-8): f_i = d_i g, so gravity and the centrifugal load act on
//! the two rods in the same ratio, and a slowly changing δ tilts them almost rigidly; the
//! pelvic acceleration then scales with λ⁴. The mode is stable, so the pair stays
//! detectable; the BDP's margin is 1e-5.

use super::linearise::linearise;
use super::whipple::rows;
use super::Plant;
use crate::error::{Result, SpindleError};
use nalgebra::DMatrix;
use num_dual::DualNum;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the pelvic torque T_θ acts.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PelvicTorque {
    /// Between the rods (a joint torque): generalised forces [−T_θ, +T_θ] on (θ1, θ2).
    #[default]
    BetweenRods,
    /// The right-hand side [0, T_θ] as printed in Eq. 12: an external roll torque on the upper
    /// body with no reaction on the lower body.
    PaperLiteral,
}

/// How the slip angle β(δ) of the combined CoG enters α(δ) and the critical steering angle.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SlipAngle {
    /// β ≈ w_r δ / W, the approximation the paper's simulations use.
    #[default]
    Linear,
    /// β = atan(w_r tan δ / W), the planar kinematic model.
    Exact,
}

/// How "the elastic force was 10 percent of the average (over upper and lower body)
/// gravitational force" becomes a pelvic stiffness coefficient (N m/rad).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PelvicStiffnessRule {
    /// k_p = fraction · (f1 + f2)/2 with f1 = (m1 l1 + m2 L1) g and f2 = m2 l2 g of Eq. 13: the
    /// gravitational torque per radian of lean in the θ1 and θ2 equations. At equal small
    /// leans the elastic torque per radian is then `fraction` times the mean gravitational one.
    #[default]
    MeanEq13,
    /// k_p = fraction · (m1 g l1 + m2 g l2)/2: each body's own weight times its own CoG
    /// distance from its pivot (the lower body's share of f1 without the upper body's load).
    MeanOwnWeight,
}

/// The rider and the joints, shared by the SDP and the BDP (the paper adds the same stiffness
/// and damping to both). Rods are uniform: l_i = L_i/2, I_i = m_i L_i²/12 about the CoG.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RiderParams {
    /// m1: bicycle plus the rider's lower body (kg).
    pub lower_mass_kg: f64,
    /// L1: road to pelvic pivot (saddle height) (m).
    pub lower_length_m: f64,
    /// m2: the rider's upper body above the pelvic pivot (kg).
    pub upper_mass_kg: f64,
    /// L2: pelvic pivot to the top of the upper body (m).
    pub upper_length_m: f64,
    /// I_steer: inertia of the steering assembly (front wheel, fork, handlebars, arms) (kg m²).
    pub steer_inertia_kgm2: f64,
    /// τ: steering time constant (s); natural frequency 1/τ, so k_steer = I_steer/τ².
    pub steer_time_constant_s: f64,
    /// ζ of the steering and pelvic joints (20 in the paper); c = 2 ζ √(k I).
    pub damping_ratio: f64,
    /// Elastic pelvic torque as a fraction of the mean gravitational torque (0.1).
    pub pelvic_stiffness_fraction: f64,
    /// How that fraction is read, see [`PelvicStiffnessRule`].
    #[serde(default)]
    pub pelvic_stiffness_rule: PelvicStiffnessRule,
    /// Where T_θ acts, see [`PelvicTorque`].
    #[serde(default)]
    pub pelvic_torque: PelvicTorque,
    /// Steering torque limit (N m): commands saturate at ± this when `steer_saturation`.
    pub steer_torque_limit_nm: f64,
    /// Whether the steering torque saturates (the BDP result depends on it a lot).
    pub steer_saturation: bool,
}

/// The joint coefficients that follow from [`RiderParams`] and g.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointCoefficients {
    /// k_steer = I_steer/τ² (N m/rad).
    pub steer_stiffness_nm_per_rad: f64,
    /// c_steer = 2 ζ √(k_steer I_steer) (N m s/rad).
    pub steer_damping_nms_per_rad: f64,
    /// k_pelvis by the [`PelvicStiffnessRule`] (N m/rad).
    pub pelvic_stiffness_nm_per_rad: f64,
    /// c_pelvis = 2 ζ √(k_pelvis d5), d5 = m2 l2² + I2 the upper body's inertia about the
    /// pelvic pivot: the inertia that the pelvic spring swings when the lower body is held
    /// (N m s/rad).
    pub pelvic_damping_nms_per_rad: f64,
    /// Pelvic torque limit m2 g l2 (N m): holding the upper body horizontal (Roman chair).
    pub pelvic_torque_limit_nm: f64,
}

impl RiderParams {
    /// Checks every field; `prefix` names the table (`sdp.rider`, `bdp.rider`).
    pub fn check(&self, prefix: &str) -> Result<()> {
        for (name, v) in [
            ("lower_mass_kg", self.lower_mass_kg),
            ("lower_length_m", self.lower_length_m),
            ("upper_mass_kg", self.upper_mass_kg),
            ("upper_length_m", self.upper_length_m),
            ("steer_inertia_kgm2", self.steer_inertia_kgm2),
            ("steer_time_constant_s", self.steer_time_constant_s),
            ("steer_torque_limit_nm", self.steer_torque_limit_nm),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpindleError::invalid(
                    format!("{prefix}.{name}"),
                    v,
                    "must be finite and > 0",
                ));
            }
        }
        for (name, v) in [
            ("damping_ratio", self.damping_ratio),
            ("pelvic_stiffness_fraction", self.pelvic_stiffness_fraction),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(SpindleError::invalid(
                    format!("{prefix}.{name}"),
                    v,
                    "must be finite and >= 0",
                ));
            }
        }
        Ok(())
    }

    /// CoG distance of rod 1 from the road, l1 = L1/2 (m).
    pub fn lower_com_m(&self) -> f64 {
        0.5 * self.lower_length_m
    }

    /// CoG distance of rod 2 from the pelvic pivot, l2 = L2/2 (m).
    pub fn upper_com_m(&self) -> f64 {
        0.5 * self.upper_length_m
    }

    /// I1 = m1 L1²/12 about the CoG of rod 1 (kg m²).
    pub fn lower_inertia_kgm2(&self) -> f64 {
        self.lower_mass_kg * self.lower_length_m.powi(2) / 12.0
    }

    /// I2 = m2 L2²/12 about the CoG of rod 2 (kg m²).
    pub fn upper_inertia_kgm2(&self) -> f64 {
        self.upper_mass_kg * self.upper_length_m.powi(2) / 12.0
    }

    /// The constants d1 … d5, f1, f2 of Eq. 13.
    pub fn eq13(&self, gravity_mps2: f64) -> Eq13 {
        let (m1, big_l1, l1) = (self.lower_mass_kg, self.lower_length_m, self.lower_com_m());
        let (m2, l2) = (self.upper_mass_kg, self.upper_com_m());
        Eq13 {
            d1: m1 * l1 + m2 * big_l1,
            d2: m2 * l2,
            d3: m1 * l1 * l1 + m2 * big_l1 * big_l1 + self.lower_inertia_kgm2(),
            d4: m2 * big_l1 * l2,
            d5: m2 * l2 * l2 + self.upper_inertia_kgm2(),
            f1: (m1 * l1 + m2 * big_l1) * gravity_mps2,
            f2: m2 * l2 * gravity_mps2,
        }
    }

    /// Steering and pelvic stiffness, damping and the pelvic torque limit.
    pub fn joints(&self, gravity_mps2: f64) -> JointCoefficients {
        let e = self.eq13(gravity_mps2);
        let g = gravity_mps2;
        let k_s = self.steer_inertia_kgm2 / self.steer_time_constant_s.powi(2);
        let mean_gravity = match self.pelvic_stiffness_rule {
            PelvicStiffnessRule::MeanEq13 => 0.5 * (e.f1 + e.f2),
            PelvicStiffnessRule::MeanOwnWeight => {
                0.5 * (self.lower_mass_kg * g * self.lower_com_m() + e.f2)
            }
        };
        let k_p = self.pelvic_stiffness_fraction * mean_gravity;
        JointCoefficients {
            steer_stiffness_nm_per_rad: k_s,
            steer_damping_nms_per_rad: 2.0
                * self.damping_ratio
                * (k_s * self.steer_inertia_kgm2).sqrt(),
            pelvic_stiffness_nm_per_rad: k_p,
            pelvic_damping_nms_per_rad: 2.0 * self.damping_ratio * (k_p * e.d5).sqrt(),
            pelvic_torque_limit_nm: self.upper_mass_kg * g * self.upper_com_m(),
        }
    }

    /// H: [T_δ, T_θ] onto (δ, θ1, θ2).
    pub fn input_matrix(&self) -> DMatrix<f64> {
        let lower = match self.pelvic_torque {
            PelvicTorque::BetweenRods => -1.0,
            PelvicTorque::PaperLiteral => 0.0,
        };
        DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, lower, 0.0, 1.0])
    }

    /// Torque scales u_max = [steer limit, m2 g l2] (N m), whether or not the steering torque
    /// saturates: what the LQR max-metric weights need (R must not vanish when saturation is
    /// switched off).
    pub fn torque_scales_nm(&self, gravity_mps2: f64) -> Vec<f64> {
        vec![
            self.steer_torque_limit_nm,
            self.joints(gravity_mps2).pelvic_torque_limit_nm,
        ]
    }

    /// Torque limits [steer, pelvis] (N m); the steering limit is infinite without saturation.
    pub fn torque_limits_nm(&self, gravity_mps2: f64) -> Vec<f64> {
        let steer = if self.steer_saturation {
            self.steer_torque_limit_nm
        } else {
            f64::INFINITY
        };
        vec![steer, self.joints(gravity_mps2).pelvic_torque_limit_nm]
    }
}

/// The constants of Eq. 13 (kg m, kg m², N m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Eq13 {
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub d4: f64,
    pub d5: f64,
    pub f1: f64,
    pub f2: f64,
}

/// Angle from the vertical of the combined centre of mass of two rods (rad):
/// atan2(m1 l1 sin θ1 + m2 (L1 sin θ1 + l2 sin θ2), m1 l1 cos θ1 + m2 (L1 cos θ1 + l2 cos θ2)),
/// with `lower_moment_kgm` = m1 l1.
pub fn combined_cog_lean_rad(
    lower_moment_kgm: f64,
    lower_length_m: f64,
    upper_mass_kg: f64,
    upper_com_m: f64,
    theta1_rad: f64,
    theta2_rad: f64,
) -> f64 {
    let (s1, c1) = theta1_rad.sin_cos();
    let (s2, c2) = theta2_rad.sin_cos();
    let m2 = upper_mass_kg;
    (lower_moment_kgm * s1 + m2 * (lower_length_m * s1 + upper_com_m * s2))
        .atan2(lower_moment_kgm * c1 + m2 * (lower_length_m * c1 + upper_com_m * c2))
}

/// The steering angle (rad) at which the friction-limited turn is reached: the turn radius of
/// the combined CoG may not fall below R = v²/(μ g) (lateral acceleration μ g), and under the
/// planar kinematic model the CoG's turn radius is W / (cos β(δ) tan δ) (so that
/// α(δ) = v²/R). Solves tan δ cos β(δ) = W/R for δ ∈ (0, π/2): in closed form
/// atan(W / √(R² − w_r²)) for [`SlipAngle::Exact`], by bisection to 1e-15 rad for
/// [`SlipAngle::Linear`]. Returns π/2 when no steering angle reaches the limit (v = 0, or
/// R ≤ w_r in the exact model).
pub fn critical_steer_angle_rad(
    speed_mps: f64,
    friction_coefficient: f64,
    gravity_mps2: f64,
    wheelbase_m: f64,
    cog_from_rear_contact_m: f64,
    slip: SlipAngle,
) -> f64 {
    let radius = speed_mps * speed_mps / (friction_coefficient * gravity_mps2);
    let (w, wr) = (wheelbase_m, cog_from_rear_contact_m);
    let half_pi = std::f64::consts::FRAC_PI_2;
    match slip {
        SlipAngle::Exact => {
            if radius <= wr {
                half_pi
            } else {
                (w / (radius * radius - wr * wr).sqrt()).atan()
            }
        }
        SlipAngle::Linear => {
            if radius <= 0.0 {
                return half_pi;
            }
            let target = w / radius;
            let f = |d: f64| d.tan() * (wr * d / w).cos() - target;
            let (mut a, mut b) = (0.0, half_pi);
            while b - a > 1e-15 {
                let mid = 0.5 * (a + b);
                if f(mid) < 0.0 {
                    a = mid;
                } else {
                    b = mid;
                }
            }
            0.5 * (a + b)
        }
    }
}

/// SDP parameters. Validate with [`SdpParams::validate`] to get an [`Sdp`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SdpParams {
    /// Forward speed v (m/s).
    pub speed_mps: f64,
    /// g (m/s²).
    pub gravity_mps2: f64,
    /// Tyre–road friction coefficient μ (for the critical steering angle).
    pub friction_coefficient: f64,
    /// Wheel base W (m).
    pub wheelbase_m: f64,
    /// w_r: distance from the rear contact point to the projection of the combined CoG on the
    /// line of support (m).
    pub cog_from_rear_contact_m: f64,
    /// β(δ) in α(δ): the paper's linear approximation or the exact atan form.
    #[serde(default)]
    pub slip_angle: SlipAngle,
    /// Rods and joints.
    pub rider: RiderParams,
}

impl SdpParams {
    /// Checks every field and returns the plant.
    pub fn validate(&self) -> Result<Sdp> {
        if !self.speed_mps.is_finite() || self.speed_mps < 0.0 {
            return Err(SpindleError::invalid(
                "sdp.speed_mps",
                self.speed_mps,
                "must be finite and >= 0",
            ));
        }
        for (name, v) in [
            ("sdp.gravity_mps2", self.gravity_mps2),
            ("sdp.friction_coefficient", self.friction_coefficient),
            ("sdp.wheelbase_m", self.wheelbase_m),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpindleError::invalid(name, v, "must be finite and > 0"));
            }
        }
        let wr = self.cog_from_rear_contact_m;
        if !wr.is_finite() || wr < 0.0 || wr >= self.wheelbase_m {
            return Err(SpindleError::invalid(
                "sdp.cog_from_rear_contact_m",
                wr,
                "must lie in [0, wheelbase_m)",
            ));
        }
        self.rider.check("sdp.rider")?;
        let g = self.gravity_mps2;
        Ok(Sdp {
            e: self.rider.eq13(g),
            j: self.rider.joints(g),
            p: self.clone(),
        })
    }
}

/// A validated SDP.
#[derive(Clone, Debug)]
pub struct Sdp {
    p: SdpParams,
    e: Eq13,
    j: JointCoefficients,
}

impl Sdp {
    /// The parameters it was built from.
    pub fn params(&self) -> &SdpParams {
        &self.p
    }

    /// d1 … d5, f1, f2 (Eq. 13).
    pub fn eq13(&self) -> &Eq13 {
        &self.e
    }

    /// Steering and pelvic stiffness and damping.
    pub fn joints(&self) -> &JointCoefficients {
        &self.j
    }

    /// α(δ) = v² cos β(δ) tan δ / W (m/s²), generic so the linearisation is exact.
    pub fn cart_acceleration<T: DualNum<f64> + Copy>(&self, delta: T) -> T {
        let p = &self.p;
        let ratio = p.cog_from_rear_contact_m / p.wheelbase_m;
        let beta = match p.slip_angle {
            SlipAngle::Linear => delta * ratio,
            SlipAngle::Exact => (delta.tan() * ratio).atan(),
        };
        beta.cos() * delta.tan() * (p.speed_mps * p.speed_mps / p.wheelbase_m)
    }

    /// The critical steering angle for this speed, friction and geometry (rad), with the same
    /// slip-angle model as α(δ).
    pub fn critical_steer_angle_rad(&self) -> f64 {
        let p = &self.p;
        critical_steer_angle_rad(
            p.speed_mps,
            p.friction_coefficient,
            p.gravity_mps2,
            p.wheelbase_m,
            p.cog_from_rear_contact_m,
            p.slip_angle,
        )
    }

    /// u_max for the LQR weights, see [`RiderParams::torque_scales_nm`].
    pub fn torque_scales_nm(&self) -> Vec<f64> {
        self.p.rider.torque_scales_nm(self.p.gravity_mps2)
    }

    /// Combined CoG lean angle of the two rods (rad).
    pub fn combined_cog_lean_rad(&self, theta1_rad: f64, theta2_rad: f64) -> f64 {
        let r = &self.p.rider;
        combined_cog_lean_rad(
            r.lower_mass_kg * r.lower_com_m(),
            r.lower_length_m,
            r.upper_mass_kg,
            r.upper_com_m(),
            theta1_rad,
            theta2_rad,
        )
    }

    /// Mechanical energy (J): ½ θ̇ᵀ M(θ) θ̇ + f1 cos θ1 + f2 cos θ2 + ½ k_s δ² + ½ k_p (θ1−θ2)².
    /// Conserved when damping and inputs are zero and v = 0 (with v > 0 the cart does work).
    pub fn mechanical_energy_j(&self, q: &[f64], qd: &[f64]) -> f64 {
        let m = self.mass_matrix(q);
        let v = nalgebra::DVector::from_column_slice(qd);
        let kinetic = 0.5 * (v.transpose() * m * &v)[(0, 0)];
        let e = &self.e;
        let potential = e.f1 * q[1].cos()
            + e.f2 * q[2].cos()
            + 0.5 * self.j.steer_stiffness_nm_per_rad * q[0] * q[0]
            + 0.5 * self.j.pelvic_stiffness_nm_per_rad * (q[1] - q[2]).powi(2);
        kinetic + potential
    }
}

impl Plant for Sdp {
    fn name(&self) -> &'static str {
        "sdp"
    }
    fn joint_names(&self) -> Vec<&'static str> {
        vec!["steer", "lower_body", "upper_body"]
    }
    fn input_names(&self) -> Vec<&'static str> {
        vec!["steer_torque", "pelvic_torque"]
    }
    fn torque_limits_nm(&self) -> Vec<f64> {
        self.p.rider.torque_limits_nm(self.p.gravity_mps2)
    }
    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let c = self.e.d4 * (q[1] - q[2]).cos();
        DMatrix::from_row_slice(
            3,
            3,
            &[
                self.p.rider.steer_inertia_kgm2,
                0.0,
                0.0,
                0.0,
                self.e.d3,
                c,
                0.0,
                c,
                self.e.d5,
            ],
        )
    }
    fn forces<T: DualNum<f64> + Copy>(&self, q: &[T], qd: &[T]) -> Vec<T> {
        let e = &self.e;
        let j = &self.j;
        let (delta, t1, t2) = (q[0], q[1], q[2]);
        let (dd, w1, w2) = (qd[0], qd[1], qd[2]);
        let alpha = self.cart_acceleration(delta);
        let s12 = (t1 - t2).sin();
        let pelvic =
            (t1 - t2) * j.pelvic_stiffness_nm_per_rad + (w1 - w2) * j.pelvic_damping_nms_per_rad;
        vec![
            dd * j.steer_damping_nms_per_rad + delta * j.steer_stiffness_nm_per_rad,
            t1.cos() * alpha * e.d1 + s12 * w2 * w2 * e.d4 - t1.sin() * e.f1 + pelvic,
            t2.cos() * alpha * e.d2 - s12 * w1 * w1 * e.d4 - t2.sin() * e.f2 - pelvic,
        ]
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
        self.p.rider.input_matrix()
    }
}

/// The linearisation (Eq. 9-10) of a bicycle plant and its open-loop eigenvalues as JSON:
/// `M0`, `A`, `B`, `C_sens`, `C_comp`, `B_lo` (lists of rows), `eigenvalues` ([re, im],
/// sorted by real part), and the joint and input names and torque limits (an unsaturated
/// limit is written as null).
pub(crate) fn linear_json<P: Plant>(plant: &P) -> Result<serde_json::Value> {
    let lin = linearise(plant)?;
    let mut eig: Vec<[f64; 2]> = lin
        .a
        .complex_eigenvalues()
        .iter()
        .map(|e| [e.re, e.im])
        .collect();
    eig.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let limits: Vec<Option<f64>> = plant
        .torque_limits_nm()
        .iter()
        .map(|&v| v.is_finite().then_some(v))
        .collect();
    Ok(serde_json::json!({
        "plant": plant.name(),
        "coordinates": plant.joint_names(),
        "inputs": plant.input_names(),
        "torque_limits_nm": limits,
        "M0": rows(&plant.mass_matrix(&vec![0.0; plant.dof()])),
        "A": rows(&lin.a),
        "B": rows(&lin.b),
        "C_sens": rows(&lin.c_sens),
        "C_comp": rows(&lin.c_comp),
        "B_lo": rows(&lin.b_lo),
        "eigenvalues": eig,
    }))
}

/// Adds the joint coefficients and the critical steering angle to a JSON object.
pub(crate) fn add_bicycle_json(
    v: &mut serde_json::Value,
    speed_mps: f64,
    j: &JointCoefficients,
    critical_rad: f64,
) {
    v["speed_mps"] = speed_mps.into();
    v["steer_stiffness_nm_per_rad"] = j.steer_stiffness_nm_per_rad.into();
    v["steer_damping_nms_per_rad"] = j.steer_damping_nms_per_rad.into();
    v["pelvic_stiffness_nm_per_rad"] = j.pelvic_stiffness_nm_per_rad.into();
    v["pelvic_damping_nms_per_rad"] = j.pelvic_damping_nms_per_rad.into();
    v["critical_steer_angle_rad"] = critical_rad.into();
    v["critical_steer_angle_deg"] = critical_rad.to_degrees().into();
}

/// The numbers `spindle synth sdp` prints: the linearisation at the upright state (JSON
/// keys `M0`, `A`, `B`, `C_sens`, `C_comp`, `B_lo`, `eigenvalues`), the
/// constants of Eq. 13, the joint coefficients and the critical steering angle.
pub fn synth_json(p: &Sdp) -> Result<serde_json::Value> {
    let mut v = linear_json(p)?;
    add_bicycle_json(&mut v, p.p.speed_mps, &p.j, p.critical_steer_angle_rad());
    let e = &p.e;
    v["eq13"] = serde_json::json!({
        "d1": e.d1, "d2": e.d2, "d3": e.d3, "d4": e.d4, "d5": e.d5, "f1": e.f1, "f2": e.f2,
    });
    Ok(v)
}

/// Loads and validates an SDP parameter file (`plants/sdp.toml`): `version = 1`, a `[sdp]`
/// table and its `[sdp.rider]` table, no unknown keys.
pub fn load_sdp(path: impl AsRef<Path>) -> Result<Sdp> {
    parse_sdp(
        &super::read_text(path.as_ref())?,
        &path.as_ref().display().to_string(),
    )
}

/// Parses and validates Sdp parameter text; `origin` names it in errors.
pub fn parse_sdp(text: &str, origin: &str) -> Result<Sdp> {
    super::parse_plant_file::<SdpParams>(text, origin, "sdp")?.validate()
}
