//! The σ × seed sweep of a balance experiment (any plant) with the rate controller.

use super::mix_seed;
use super::runner::Failure;
use crate::analysis::stats;
use crate::config::ExperimentConfig;
use crate::control::lqg::{LqgDesign, LqgSpec};
use crate::error::{Result, SpindleError};
use crate::plants::linearise::{linearise, Linearisation};
use crate::plants::{AnyPlant, Plant};
use crate::record::TraceRecorder;
use crate::sim::closed_loop::{run_closed_loop, Controller, LoopSpec, NoiseSource, RateController};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Everything fixed across the sweep: plant, linearisation, sensing, target, loop settings.
pub struct Setup {
    pub plant: AnyPlant,
    pub lin: Linearisation,
    pub sensing: DMatrix<f64>,
    pub target: DVector<f64>,
    pub u_max: Vec<f64>,
    pub loop_spec: LoopSpec,
    /// Interval the plant's limit joint should stay in (CIP: the area of support; bicycle:
    /// the critical steering angle).
    pub limit_interval_rad: (f64, f64),
    pub limit_joint: usize,
}

impl Setup {
    /// Validates the experiment against its plant.
    pub fn new(cfg: &ExperimentConfig) -> Result<Self> {
        let plant = cfg.plant()?;
        let mut lin = linearise(&plant)?;
        let n = plant.dof();
        if let Some(mask) = &cfg.control.actuated {
            if mask.len() != plant.inputs() {
                return Err(SpindleError::invalid(
                    "control.actuated",
                    format!("{mask:?}"),
                    format!("needs {} entries, one per torque", plant.inputs()),
                ));
            }
            for (j, _) in mask.iter().enumerate().filter(|(_, on)| !**on) {
                lin.b.column_mut(j).fill(0.0);
                lin.b_lo.column_mut(j).fill(0.0);
            }
        }
        let sensing = match &cfg.control.sensing {
            None => DMatrix::identity(n, n),
            Some(rows) => {
                if rows.is_empty() || rows.iter().any(|r| r.len() != n) {
                    return Err(SpindleError::invalid(
                        "control.sensing",
                        format!("{rows:?}"),
                        format!("needs rows of {n} entries (one per joint)"),
                    ));
                }
                DMatrix::from_row_iterator(rows.len(), n, rows.iter().flatten().copied())
            }
        };
        crate::control::check_finite("control.sensing", &sensing)?;
        if cfg.control.target.len() != 2 * n {
            return Err(SpindleError::invalid(
                "control.target",
                format!("{:?}", cfg.control.target),
                format!("needs {} entries", 2 * n),
            ));
        }
        let u_max = cfg
            .control
            .u_max_nm
            .clone()
            .unwrap_or_else(|| plant.torque_scales_nm());
        let s = &cfg.sim;
        Ok(Setup {
            limit_interval_rad: plant.limit_interval_rad(),
            limit_joint: plant.limit_joint(),
            target: DVector::from_column_slice(&cfg.control.target),
            loop_spec: LoopSpec {
                dt_s: cfg.control.dt_s,
                warmup_s: s.warmup_s,
                duration_s: s.duration_s,
                fall_threshold_rad: s.fall_threshold_rad,
                model: s.model,
                saturate: s.saturate,
                rtol: s.rtol,
                atol: s.atol,
            },
            plant,
            lin,
            sensing,
            u_max,
        })
    }

    /// The LQG design at noise scale σ.
    pub fn design(&self, cfg: &ExperimentConfig, sigma: f64) -> Result<LqgDesign> {
        LqgDesign::new(
            &self.lin,
            &LqgSpec {
                dt_s: cfg.control.dt_s,
                x_max: cfg.control.x_max.clone(),
                u_max: self.u_max.clone(),
                sensing: self.sensing.clone(),
                sigma,
                shared_variance: cfg.control.shared_variance,
            },
        )
        .map_err(|e| {
            e.context(format!(
                "LQG design for plant {} at control.dt_s = {} s, sigma = {sigma:e}, control.x_max of length {}",
                self.plant.name(),
                cfg.control.dt_s,
                cfg.control.x_max.len()
            ))
        })
    }
}

/// One closed-loop run, summarised.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    pub sigma_index: usize,
    pub seed_index: usize,
    pub sigma: f64,
    /// The run's noise seed (as a decimal string: TOML integers stop at 2⁶³).
    #[serde(with = "u64_text")]
    pub seed: u64,
    pub fell: bool,
    pub fall_time_s: Option<f64>,
    /// RMSD of the balance angle (CIP θ, bicycle combined-CoG lean) about its run mean (deg).
    pub rmsd_deg: f64,
    /// RMSD of the balance angle about the target (deg).
    pub rmsd_target_deg: f64,
    pub mean_angle_deg: f64,
    /// Fraction of the recorded period (`sim.duration_s` after the warm-up) the limit joint
    /// spent outside its interval; time after a fall counts as outside (the paper's
    /// "proportion of the time").
    pub proportion_outside: f64,
    /// The same over the samples before a fall only (NaN if none): not the paper's measure,
    /// kept to show what a fall hides.
    #[serde(default = "nan")]
    pub proportion_outside_prefall: f64,
    /// First time outside the limit interval (s from the start of recording).
    pub first_outside_s: Option<f64>,
    /// Largest |limit joint angle| (deg): CIP lean, bicycle steer.
    pub max_limit_joint_deg: f64,
    pub max_torque_nm: f64,
    pub saturated_fraction: f64,
    /// RMS of x̂ − x per state (rad, rad/s).
    pub estimation_error_rms: Vec<f64>,
    pub samples: usize,
    pub ode_steps: u64,
    /// The balance-angle trace (rad), one sample per control period after the warm-up.
    pub theta: Vec<f64>,
    /// Whether the simulation failed (then every metric is NaN and `theta` empty).
    #[serde(flatten)]
    pub failure: Failure,
}

impl RunResult {
    /// The run at (σ, seed) whose simulation failed: NaN metrics and the reason.
    pub fn failed(
        sigma_index: usize,
        seed_index: usize,
        sigma: f64,
        seed: u64,
        failure: Failure,
    ) -> Self {
        RunResult {
            sigma_index,
            seed_index,
            sigma,
            seed,
            fell: false,
            fall_time_s: None,
            rmsd_deg: f64::NAN,
            rmsd_target_deg: f64::NAN,
            mean_angle_deg: f64::NAN,
            proportion_outside: f64::NAN,
            proportion_outside_prefall: f64::NAN,
            first_outside_s: None,
            max_limit_joint_deg: f64::NAN,
            max_torque_nm: f64::NAN,
            saturated_fraction: f64::NAN,
            estimation_error_rms: Vec::new(),
            samples: 0,
            ode_steps: 0,
            theta: Vec::new(),
            failure,
        }
    }

    /// Neither fell nor failed: the runs the RMSD means are over.
    pub fn upright(&self) -> bool {
        !self.fell && !self.failure.failed
    }
}

/// Runs one (σ, seed) point with the rate controller.
pub fn run_point(
    cfg: &ExperimentConfig,
    setup: &Setup,
    design: &LqgDesign,
    sigma_index: usize,
    seed_index: usize,
    sigma: f64,
) -> Result<RunResult> {
    let x_bar = design.equilibrium(&setup.target)?;
    let controller = RateController::new(design, &setup.target, &x_bar);
    run_point_with(
        cfg,
        setup,
        design,
        sigma_index,
        seed_index,
        sigma,
        controller,
    )
}

/// The noise stream of seed index `seed_index`: it depends on (base seed, seed index) only,
/// never on σ or where σ sits in the grid. σ only scales the standard normals drawn from it
/// (common random numbers), so every σ of every grid sees the same realisations and a finer
/// or shifted grid refines a curve instead of redrawing it.
pub fn noise_seed(base: u64, seed_index: usize) -> u64 {
    mix_seed(base, 0, seed_index as u64)
}

/// Runs one (σ, seed) point with any controller: the noise depends on the seed index only,
/// so every controller and every σ at that seed index sees the same realisation.
pub fn run_point_with<C: Controller>(
    cfg: &ExperimentConfig,
    setup: &Setup,
    design: &LqgDesign,
    sigma_index: usize,
    seed_index: usize,
    sigma: f64,
    mut controller: C,
) -> Result<RunResult> {
    let seed = noise_seed(cfg.sweep.seed, seed_index);
    let x_bar = design.equilibrium(&setup.target)?;
    let mut noise = NoiseSource::new(&design.noise, seed);
    let n = setup.plant.dof();
    let mut rec = TraceRecorder::new(2 * n, setup.plant.inputs(), setup.sensing.nrows());
    let outcome = run_closed_loop(
        &setup.plant,
        design,
        &setup.sensing,
        &mut controller,
        &mut noise,
        &setup.loop_spec,
        x_bar.as_slice(),
        &mut rec,
    )?;
    Ok(summarise(
        setup,
        sigma_index,
        seed_index,
        sigma,
        seed,
        &outcome,
        rec,
    ))
}

fn summarise(
    setup: &Setup,
    sigma_index: usize,
    seed_index: usize,
    sigma: f64,
    seed: u64,
    outcome: &crate::sim::closed_loop::LoopOutcome,
    rec: TraceRecorder,
) -> RunResult {
    let theta = rec.balance_angle.clone();
    let limit_trace = rec.state_column(setup.limit_joint);
    let (lo, hi) = setup.limit_interval_rad;
    let n_joints = setup.plant.dof();
    let target_angle = setup
        .plant
        .balance_angle(&setup.target.as_slice()[..n_joints]);
    let nan_if_empty = |v: f64| if theta.is_empty() { f64::NAN } else { v };
    let period = (setup.loop_spec.duration_s / setup.loop_spec.dt_s).round() as usize;
    let limits = setup.plant.torque_limits_nm();
    let max_torque_nm = (0..limits.len())
        .map(|j| stats::max_abs(&rec.command_column(j)))
        .fold(0.0, f64::max);
    let saturated = (0..limits.len())
        .map(|j| stats::fraction_at_limit(&rec.command_column(j), limits[j]))
        .fold(0.0, f64::max);
    let estimation_error_rms = (0..rec.state_dim)
        .map(|j| {
            nan_if_empty(stats::rms_difference(
                &rec.estimate_column(j),
                &rec.state_column(j),
            ))
        })
        .collect();
    RunResult {
        sigma_index,
        seed_index,
        sigma,
        seed,
        fell: outcome.fell,
        fall_time_s: outcome.fall_time_s,
        rmsd_deg: nan_if_empty(stats::rmsd_about_mean(&theta).to_degrees()),
        rmsd_target_deg: nan_if_empty(stats::rmsd_about(&theta, target_angle).to_degrees()),
        mean_angle_deg: nan_if_empty(stats::mean(&theta).to_degrees()),
        proportion_outside: stats::fraction_of_period_outside(&limit_trace, lo, hi, period),
        proportion_outside_prefall: nan_if_empty(stats::fraction_outside(&limit_trace, lo, hi)),
        first_outside_s: stats::first_outside(&limit_trace, lo, hi)
            .map(|i| i as f64 * setup.loop_spec.dt_s),
        // A run that fell during the warm-up recorded nothing: NaN, not a calm 0.
        max_limit_joint_deg: nan_if_empty(stats::max_abs(&limit_trace).to_degrees()),
        max_torque_nm: nan_if_empty(max_torque_nm),
        saturated_fraction: nan_if_empty(saturated),
        estimation_error_rms,
        samples: theta.len(),
        ode_steps: outcome.ode.accepted,
        theta,
        failure: Failure::default(),
    }
}

/// One row of the summary table: a σ with mean and spread over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SigmaRow {
    pub sigma: f64,
    pub runs: usize,
    /// Over runs that did not fall (NaN if all fell).
    pub rmsd_deg_mean: f64,
    pub rmsd_deg_sd: f64,
    pub rmsd_target_deg_mean: f64,
    pub rmsd_target_deg_sd: f64,
    /// Over all runs, of the whole recorded period (fallen time counts as outside).
    pub proportion_outside_mean: f64,
    pub proportion_outside_sd: f64,
    /// Mean over runs of the pre-fall proportion (a fallen run counts its recorded part only;
    /// not monotone in σ, not the paper's measure).
    pub proportion_outside_prefall_mean: f64,
    /// Fraction of seeds whose limit joint left its interval at least once after the warm-up
    /// (CIP: the CoG left the area of support; bicycle: the steer exceeded the critical angle).
    pub left_limit_fraction: f64,
    pub fell_fraction: f64,
    /// Fraction of seeds whose simulation failed (engine runaway, integrator collapse):
    /// like a fall they leave the means, but they are no fall.
    pub failed_fraction: f64,
    /// Largest |torque command| over all runs and inputs (N m).
    pub max_torque_nm: f64,
    /// Mean over runs of the largest |limit joint angle| (deg): for a bicycle, the maximum
    /// steering angle in the (one-minute) run.
    pub max_limit_joint_deg_mean: f64,
    pub saturated_fraction_mean: f64,
    pub estimation_error_theta_deg_mean: f64,
}

/// Aggregates runs (grid order) into per-σ rows.
pub fn aggregate(sigmas: &[f64], runs: &[RunResult]) -> Vec<SigmaRow> {
    sigmas
        .iter()
        .enumerate()
        .map(|(i, &sigma)| {
            let here: Vec<&RunResult> = runs.iter().filter(|r| r.sigma_index == i).collect();
            let upright: Vec<&RunResult> = here.iter().copied().filter(|r| r.upright()).collect();
            let pick = |rs: &[&RunResult], f: fn(&RunResult) -> f64| -> Vec<f64> {
                rs.iter().map(|r| f(r)).filter(|v| v.is_finite()).collect()
            };
            let mean_or_nan = |v: &[f64]| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    stats::mean(v)
                }
            };
            let rmsd = pick(&upright, |r| r.rmsd_deg);
            let rmsd_t = pick(&upright, |r| r.rmsd_target_deg);
            let outside = pick(&here, |r| r.proportion_outside);
            let est = pick(&upright, |r| {
                r.estimation_error_rms
                    .first()
                    .map_or(f64::NAN, |e| e.to_degrees())
            });
            let n = here.len().max(1) as f64;
            SigmaRow {
                sigma,
                runs: here.len(),
                rmsd_deg_mean: mean_or_nan(&rmsd),
                rmsd_deg_sd: stats::sample_sd(&rmsd),
                rmsd_target_deg_mean: mean_or_nan(&rmsd_t),
                rmsd_target_deg_sd: stats::sample_sd(&rmsd_t),
                proportion_outside_mean: mean_or_nan(&outside),
                proportion_outside_sd: stats::sample_sd(&outside),
                proportion_outside_prefall_mean: mean_or_nan(&pick(&here, |r| {
                    r.proportion_outside_prefall
                })),
                left_limit_fraction: here.iter().filter(|r| r.first_outside_s.is_some()).count()
                    as f64
                    / n,
                fell_fraction: here.iter().filter(|r| r.fell).count() as f64 / n,
                failed_fraction: here.iter().filter(|r| r.failure.failed).count() as f64 / n,
                max_torque_nm: here.iter().map(|r| r.max_torque_nm).fold(0.0, f64::max),
                max_limit_joint_deg_mean: mean_or_nan(&pick(&upright, |r| r.max_limit_joint_deg)),
                saturated_fraction_mean: mean_or_nan(&pick(&here, |r| r.saturated_fraction)),
                estimation_error_theta_deg_mean: mean_or_nan(&est),
            }
        })
        .collect()
}

/// The whole sweep, in grid order (σ major, seed minor).
#[derive(Clone, Debug)]
pub struct SweepOutput {
    pub sigmas: Vec<f64>,
    /// Every point available (all of them unless a shard left some to others).
    pub runs: Vec<RunResult>,
    /// Per-σ rows; empty unless the sweep is complete.
    pub rows: Vec<SigmaRow>,
    /// Points in the full grid.
    pub total_points: usize,
    /// Points computed now (the rest came from the store).
    pub computed: usize,
}

impl SweepOutput {
    /// Whether every grid point is present.
    pub fn complete(&self) -> bool {
        self.runs.len() == self.total_points
    }
}

impl SweepOutput {
    /// The output of a complete grid of runs (grid order).
    pub fn new(sigmas: Vec<f64>, runs: Vec<RunResult>) -> Self {
        let total_points = runs.len();
        SweepOutput {
            rows: aggregate(&sigmas, &runs),
            sigmas,
            runs,
            total_points,
            computed: total_points,
        }
    }
}

/// Runs every (σ, seed) point in parallel on the current rayon pool, in memory (the run
/// folder harness is [`super::runner`]). `progress` is called once per finished point.
pub fn run_sweep(
    cfg: &ExperimentConfig,
    setup: &Setup,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepOutput> {
    let sigmas = cfg.sigma_grid();
    let designs: Vec<LqgDesign> = sigmas
        .iter()
        .map(|&s| setup.design(cfg, s))
        .collect::<Result<_>>()?;
    let seeds = cfg.sweep.seeds as usize;
    let points: Vec<(usize, usize)> = (0..sigmas.len())
        .flat_map(|i| (0..seeds).map(move |j| (i, j)))
        .collect();
    let runs: Vec<RunResult> = points
        .par_iter()
        .map(|&(i, j)| {
            let r = run_point(cfg, setup, &designs[i], i, j, sigmas[i]);
            progress();
            r
        })
        .collect::<Result<_>>()?;
    Ok(SweepOutput::new(sigmas, runs))
}

fn nan() -> f64 {
    f64::NAN
}

/// serde adaptor: a u64 as a decimal string.
mod u64_text {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&v.to_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}
