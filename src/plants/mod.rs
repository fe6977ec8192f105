//! Mechanical plants in the form of Eq. 8, M(θ) θ̈ + D(θ, θ̇) = H z, and their linearisation
//! at the upright fixed point (Eq. 9-10).
//!
//! A plant provides M(θ) and H as plain numbers and D(θ, θ̇) generically over a dual-number
//! scalar, so [`linearise::linearise`] gets the Jacobian of Eq. 10 exactly (no finite
//! differences).

pub mod bdp;
pub mod cip;
pub mod linearise;
pub mod sdp;
pub mod whipple;

use crate::error::{Result, SpindleError};
use nalgebra::{DMatrix, DVector};
use num_dual::DualNum;
use serde::de::DeserializeOwned;
use std::path::Path;

/// The only plant-file version this crate reads.
pub const PLANT_FILE_VERSION: u32 = 1;

/// Parses a plant parameter file — `version = 1` and one table named `table`, nothing else —
/// into `P` (whose own fields are checked strictly by serde); `origin` names it in errors.
pub fn parse_plant_file<P: DeserializeOwned>(text: &str, origin: &str, table: &str) -> Result<P> {
    let parse_error = |message: String| SpindleError::ConfigParse {
        path: origin.to_string(),
        message,
    };
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    if let Some(key) = doc.keys().find(|k| *k != "version" && *k != table) {
        return Err(parse_error(format!(
            "unknown field `{key}`, expected `version` and `{table}`"
        )));
    }
    let version = doc
        .get("version")
        .and_then(|v| v.as_integer())
        .ok_or_else(|| parse_error("missing field `version`".into()))?;
    if version != PLANT_FILE_VERSION as i64 {
        return Err(SpindleError::invalid(
            format!("{origin}: version"),
            version,
            format!("this build reads plant files of version {PLANT_FILE_VERSION}"),
        ));
    }
    let body = doc
        .remove(table)
        .ok_or_else(|| parse_error(format!("missing table `[{table}]`")))?;
    body.try_into()
        .map_err(|e: toml::de::Error| parse_error(e.to_string()))
}

/// Reads a text file, naming the path on failure.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| SpindleError::io(path, e))
}

/// A mechanical system M(θ) θ̈ + D(θ, θ̇) = H z with n joints and m actuated torques.
///
/// Angles are absolute and in radians; torques in N m. The state is x = [θ; θ̇].
pub trait Plant: Send + Sync {
    /// Short name used in configs and output (`cip`, `sdp`, `bdp`).
    fn name(&self) -> &'static str;
    /// Joint names, one per generalised coordinate, in state order.
    fn joint_names(&self) -> Vec<&'static str>;
    /// Names of the actuated torques, in input order.
    fn input_names(&self) -> Vec<&'static str>;
    /// Torque limit of each input (N m); commands are saturated at ± this value.
    fn torque_limits_nm(&self) -> Vec<f64>;
    /// Mass matrix M(θ) (n × n).
    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64>;
    /// Non-actuated forces D(θ, θ̇) (gravity, centrifugal, damping, stiffness), generic over
    /// the scalar so that dual numbers give exact derivatives.
    fn forces<T: DualNum<f64> + Copy>(&self, q: &[T], qd: &[T]) -> Vec<T>;
    /// Torque distribution H (n × m).
    fn input_matrix(&self) -> DMatrix<f64>;

    /// Torque scales for the max-metric weights (N m); the torque limits unless a limit is
    /// switched off (infinite), when the nominal limit still sets the cost.
    fn torque_scales_nm(&self) -> Vec<f64> {
        self.torque_limits_nm()
    }

    /// The joint whose excursion is checked against [`Plant::limit_interval_rad`] (the CIP's
    /// lean against its area of support, a bicycle's steer against its critical angle).
    fn limit_joint(&self) -> usize {
        0
    }

    /// The interval the limit joint should stay in (rad); leaving it is recorded, not a fall.
    fn limit_interval_rad(&self) -> (f64, f64) {
        (f64::NEG_INFINITY, f64::INFINITY)
    }

    /// The angle that balance is judged by (rad): the CIP's lean, a bicycle's combined-CoG
    /// lean. Falls, RMSD and time outside limits are computed from it.
    fn balance_angle(&self, q: &[f64]) -> f64 {
        q[0]
    }

    /// Number of joints n.
    fn dof(&self) -> usize {
        self.joint_names().len()
    }

    /// Number of actuated torques m.
    fn inputs(&self) -> usize {
        self.input_names().len()
    }

    /// Joint accelerations θ̈ = M(θ)⁻¹ (H z − D(θ, θ̇)).
    fn accel(&self, q: &[f64], qd: &[f64], z: &[f64]) -> DVector<f64> {
        solve_accel(self, q, qd, z)
    }

    /// The state-space right-hand side ẋ = Φ(x, z) written into `dx`.
    fn rhs(&self, x: &[f64], z: &[f64], dx: &mut [f64]) {
        let n = x.len() / 2;
        let acc = self.accel(&x[..n], &x[n..], z);
        dx[..n].copy_from_slice(&x[n..]);
        dx[n..].copy_from_slice(acc.as_slice());
    }
}

/// [`Plant::accel`] from the plant's matrices: M(θ)⁻¹(H z − D) by Cholesky (LU if M is not
/// positive definite). A plant may compute the same numbers without the matrices.
pub fn solve_accel<P: Plant + ?Sized>(plant: &P, q: &[f64], qd: &[f64], z: &[f64]) -> DVector<f64> {
    let d = plant.forces(q, qd);
    let rhs = plant.input_matrix() * DVector::from_column_slice(z) - DVector::from_vec(d);
    let m = plant.mass_matrix(q);
    match m.clone().cholesky() {
        Some(ch) => ch.solve(&rhs),
        None => m
            .lu()
            .solve(&rhs)
            .expect("mass matrix is singular: validated plants keep it positive definite"),
    }
}

/// Any shipped plant, so experiments can choose one at run time (the trait's generic
/// `forces` keeps it from being a trait object).
#[derive(Clone, Debug)]
pub enum AnyPlant {
    Cip(cip::Cip),
    Bdp(Box<bdp::Bdp>),
    Sdp(Box<sdp::Sdp>),
}

impl AnyPlant {
    /// The validated parameter values, as JSON (what an experiment's identity holds instead
    /// of the parameter file's path).
    pub fn params_json(&self) -> serde_json::Value {
        let v = match self {
            AnyPlant::Cip(p) => serde_json::to_value(p.params()),
            AnyPlant::Bdp(p) => serde_json::to_value(p.params()),
            AnyPlant::Sdp(p) => serde_json::to_value(p.params()),
        };
        v.unwrap_or(serde_json::Value::Null)
    }
}

macro_rules! dispatch {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyPlant::Cip(plant) => {
                let $p: &cip::Cip = plant;
                $e
            }
            AnyPlant::Bdp(plant) => {
                let $p: &bdp::Bdp = plant;
                $e
            }
            AnyPlant::Sdp(plant) => {
                let $p: &sdp::Sdp = plant;
                $e
            }
        }
    };
}

impl Plant for AnyPlant {
    fn name(&self) -> &'static str {
        dispatch!(self, p => p.name())
    }
    fn joint_names(&self) -> Vec<&'static str> {
        dispatch!(self, p => p.joint_names())
    }
    fn input_names(&self) -> Vec<&'static str> {
        dispatch!(self, p => p.input_names())
    }
    fn torque_limits_nm(&self) -> Vec<f64> {
        dispatch!(self, p => p.torque_limits_nm())
    }
    fn torque_scales_nm(&self) -> Vec<f64> {
        dispatch!(self, p => Plant::torque_scales_nm(p))
    }
    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        dispatch!(self, p => p.mass_matrix(q))
    }
    fn forces<T: DualNum<f64> + Copy>(&self, q: &[T], qd: &[T]) -> Vec<T> {
        dispatch!(self, p => p.forces(q, qd))
    }
    fn input_matrix(&self) -> DMatrix<f64> {
        dispatch!(self, p => Plant::input_matrix(p))
    }
    fn limit_joint(&self) -> usize {
        dispatch!(self, p => p.limit_joint())
    }
    fn limit_interval_rad(&self) -> (f64, f64) {
        dispatch!(self, p => p.limit_interval_rad())
    }
    fn balance_angle(&self, q: &[f64]) -> f64 {
        dispatch!(self, p => p.balance_angle(q))
    }
    fn accel(&self, q: &[f64], qd: &[f64], z: &[f64]) -> DVector<f64> {
        dispatch!(self, p => p.accel(q, qd, z))
    }
}
