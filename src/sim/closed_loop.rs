//! The sampled closed loop and its timing:
//!
//! at t_k the controller commands u_k; the plant receives z_k = sat(u_k) + m_k, held for one
//! period; the fusimotor copy is w_k = sat(u_k) + f_k; the afferents sense
//! y_k = P C_sens [θ̈(t_k⁺); w_k] + s_k, the exafferent acceleration under z_k; the estimator
//! takes (sat(u_k), y_k) to x̂_{k+1}. Nonlinear plants are integrated with Dormand-Prince 5(4)
//! between samples; the linear option uses the exact ZOH map of the same A, B.

use crate::control::lqg::LqgDesign;
use crate::control::noise::NoiseModel;
use crate::error::{Result, SpindleError};
use crate::plants::Plant;
use crate::record::{Recorder, Sample};
use crate::sim::ode::{Dopri5, OdeStats};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Which equations of motion the plant follows in simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// The plant's own nonlinear EoM, integrated adaptively.
    Nonlinear,
    /// The linearisation (A, B) the controller was designed for, stepped exactly.
    Linear,
}

/// Settings of one closed-loop run.
#[derive(Clone, Debug)]
pub struct LoopSpec {
    /// Control period (s); must equal the design's.
    pub dt_s: f64,
    /// Discarded warm-up (s); nothing is recorded before it.
    pub warmup_s: f64,
    /// Recorded duration after the warm-up (s).
    pub duration_s: f64,
    /// |balance angle| beyond this is a fall and ends the run (rad).
    pub fall_threshold_rad: f64,
    pub model: PlantModel,
    /// Saturate commands at the plant's torque limits.
    pub saturate: bool,
    /// Dormand-Prince tolerances.
    pub rtol: f64,
    pub atol: f64,
}

/// How a run ended.
#[derive(Clone, Debug, Serialize)]
pub struct LoopOutcome {
    pub fell: bool,
    /// Time of the fall (s from the start, warm-up included).
    pub fall_time_s: Option<f64>,
    /// Control periods simulated.
    pub steps: usize,
    pub ode: OdeStats,
}

/// A controller closing the loop: it commands from its state and updates on (sat(u), y).
pub trait Controller {
    /// Command u_k before saturation (N m).
    fn command(&self) -> &[f64];
    /// Current state estimate x̂_k.
    fn estimate(&self) -> &[f64];
    /// Advances to k + 1 given the efference copy sat(u_k) and the afferent signal y_k.
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()>;
}

/// The paper's RNN in its discrete form: input weights L, recurrence A − LC with the
/// efference copy through B, output −K about the target c.
#[derive(Clone, Debug)]
pub struct RateController {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    l: DMatrix<f64>,
    k: DMatrix<f64>,
    target: DVector<f64>,
    x_hat: DVector<f64>,
    u: DVector<f64>,
}

impl RateController {
    /// Starts from the estimate `x_hat0`.
    pub fn new(design: &LqgDesign, target: &DVector<f64>, x_hat0: &DVector<f64>) -> Self {
        let mut rc = RateController {
            a: design.a_dt.clone(),
            b: design.b_dt.clone(),
            c: design.c.clone(),
            l: design.l.clone(),
            k: design.k.clone(),
            target: target.clone(),
            x_hat: x_hat0.clone(),
            u: DVector::zeros(design.k.nrows()),
        };
        rc.refresh_command();
        rc
    }

    fn refresh_command(&mut self) {
        self.u = -(&self.k * (&self.x_hat - &self.target));
    }
}

impl Controller for RateController {
    fn command(&self) -> &[f64] {
        self.u.as_slice()
    }
    fn estimate(&self) -> &[f64] {
        self.x_hat.as_slice()
    }
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()> {
        let u = DVector::from_column_slice(u_sat);
        let y = DVector::from_column_slice(y);
        let innovation = &y - &self.c * &self.x_hat;
        self.x_hat = &self.a * &self.x_hat + &self.b * u + &self.l * innovation;
        self.refresh_command();
        Ok(())
    }
}

/// Seeded draws of motor m, fusimotor f (correlated per component) and sensory s noise.
/// Spiking and rate controllers given the same seed see the same realisation.
#[derive(Clone, Debug)]
pub struct NoiseSource {
    rng: ChaCha8Rng,
    factor: [[f64; 2]; 2],
    sd_s: f64,
}

impl NoiseSource {
    pub fn new(noise: &NoiseModel, seed: u64) -> Self {
        NoiseSource {
            rng: ChaCha8Rng::seed_from_u64(seed),
            factor: noise.motor_fusimotor_factor(),
            sd_s: noise.var_s.sqrt(),
        }
    }

    /// Fills m, f and s for one sample.
    pub fn draw(&mut self, m: &mut [f64], f: &mut [f64], s: &mut [f64]) {
        let l = self.factor;
        for (mi, fi) in m.iter_mut().zip(f.iter_mut()) {
            let e1: f64 = self.rng.sample(StandardNormal);
            let e2: f64 = self.rng.sample(StandardNormal);
            *mi = l[0][0] * e1;
            *fi = l[1][0] * e1 + l[1][1] * e2;
        }
        for si in s.iter_mut() {
            let e: f64 = self.rng.sample(StandardNormal);
            *si = self.sd_s * e;
        }
    }
}

/// Runs one closed loop from the plant state `x0`, handing every post-warm-up sample to
/// `recorder`. A fall ends the run early and is reported in the outcome, not as an error.
#[allow(clippy::too_many_arguments)]
pub fn run_closed_loop<P: Plant, C: Controller, R: Recorder>(
    plant: &P,
    design: &LqgDesign,
    sensing: &DMatrix<f64>,
    controller: &mut C,
    noise: &mut NoiseSource,
    spec: &LoopSpec,
    x0: &[f64],
    recorder: &mut R,
) -> Result<LoopOutcome> {
    validate_spec(spec)?;
    let n = plant.dof();
    let m = plant.inputs();
    let p = sensing.nrows();
    if x0.len() != 2 * n {
        return Err(SpindleError::invalid(
            "x0",
            format!("{x0:?}"),
            format!("needs {} entries", 2 * n),
        ));
    }
    let limits = plant.torque_limits_nm();
    let b_lo = &design.lin.b_lo;
    let sensing_b_lo = sensing * b_lo;
    let mut ode = Dopri5::new(2 * n, spec.rtol, spec.atol)?;
    ode.h_max = spec.dt_s;

    let warmup_steps = (spec.warmup_s / spec.dt_s).round() as usize;
    let total_steps = warmup_steps + (spec.duration_s / spec.dt_s).round() as usize;
    let mut x = x0.to_vec();
    let (mut mn, mut fnz, mut sn) = (vec![0.0; m], vec![0.0; m], vec![0.0; p]);
    let mut u_sat = vec![0.0; m];
    let mut z = vec![0.0; m];
    let mut w = vec![0.0; m];
    let mut y = vec![0.0; p];

    for k in 0..total_steps {
        let t = k as f64 * spec.dt_s;
        let u = controller.command().to_vec();
        for j in 0..m {
            u_sat[j] = if spec.saturate {
                u[j].clamp(-limits[j], limits[j])
            } else {
                u[j]
            };
        }
        noise.draw(&mut mn, &mut fnz, &mut sn);
        for j in 0..m {
            z[j] = u_sat[j] + mn[j];
            w[j] = u_sat[j] + fnz[j];
        }
        // Exafferent acceleration under z_k at t_k⁺.
        let acc: DVector<f64> = match spec.model {
            PlantModel::Nonlinear => plant.accel(&x[..n], &x[n..], &z),
            PlantModel::Linear => {
                &design.lin.c_comp * DVector::from_column_slice(&x)
                    + b_lo * DVector::from_column_slice(&z)
            }
        };
        let sensed = sensing * acc - &sensing_b_lo * DVector::from_column_slice(&w);
        for i in 0..p {
            y[i] = sensed[i] + sn[i];
        }
        if k >= warmup_steps {
            recorder.record(&Sample {
                t_s: t,
                x: &x,
                x_hat: controller.estimate(),
                u_sat: &u_sat,
                u: &u,
                z: &z,
                y: &y,
                balance_angle: plant.balance_angle(&x[..n]),
            });
        }
        controller.update(&u_sat, &y)?;
        match spec.model {
            PlantModel::Nonlinear => {
                ode.integrate(|s, ds| plant.rhs(s, &z, ds), &mut x, t, t + spec.dt_s)?;
            }
            PlantModel::Linear => {
                let next = &design.a_dt * DVector::from_column_slice(&x)
                    + &design.b_dt * DVector::from_column_slice(&z);
                x.copy_from_slice(next.as_slice());
            }
        }
        let angle = plant.balance_angle(&x[..n]);
        if !angle.is_finite() || angle.abs() > spec.fall_threshold_rad {
            return Ok(LoopOutcome {
                fell: true,
                fall_time_s: Some(t + spec.dt_s),
                steps: k + 1,
                ode: ode.stats,
            });
        }
    }
    Ok(LoopOutcome {
        fell: false,
        fall_time_s: None,
        steps: total_steps,
        ode: ode.stats,
    })
}

fn validate_spec(spec: &LoopSpec) -> Result<()> {
    let checks = [
        ("dt_s", spec.dt_s, spec.dt_s > 0.0),
        ("warmup_s", spec.warmup_s, spec.warmup_s >= 0.0),
        ("duration_s", spec.duration_s, spec.duration_s > 0.0),
        (
            "fall_threshold_rad",
            spec.fall_threshold_rad,
            spec.fall_threshold_rad > 0.0,
        ),
    ];
    for (field, v, ok) in checks {
        if !v.is_finite() || !ok {
            return Err(SpindleError::invalid(field, v, "out of range"));
        }
    }
    Ok(())
}
