//! A balance experiment (Fig. 2 for the CIP, Fig. 4 for the bicycles) with the rate controller:
//! the sweep, its tables, traces and figures, written into one run folder that appears only
//! when complete. With a `[spiking]` half, one of its runs is also recorded spike by spike
//! into `spikes.npz` and `raster.json` ([`super::raster`]; the run is chosen by
//! [`super::spiking_half::raster_choice`]).

use super::raster::{RasterPlan, RecordedSpikes, WithSpikes};
use super::run_folder::Stage;
use super::runner::{self, Experiment, Failure, PointSpec, Progress, RunOptions, Shard};
use super::sweep::{noise_seed, run_point, RunResult, Setup, SigmaRow, SweepOutput};
use crate::analysis::psd::welch;
use crate::config::{ExperimentConfig, Kind};
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::network::spec::NetworkSpec;
use crate::plants::Plant;
use std::fmt::Write as _;
use std::path::Path;

pub use super::report::BalanceReport;

/// A σ sweep as a runner [`Experiment`]: the rate points (σ × seed), then the spiking
/// half's points; every point independent.
pub struct Sweep<'a> {
    cfg: &'a ExperimentConfig,
}

impl<'a> Sweep<'a> {
    pub fn new(cfg: &'a ExperimentConfig) -> Self {
        Sweep { cfg }
    }
}

/// What every point of a sweep shares.
pub struct SweepPrep {
    setup: Setup,
    sigmas: Vec<f64>,
    designs: Vec<LqgDesign>,
    /// (σ index, seed index) of each spiking point.
    spiking: Vec<(usize, usize)>,
    spec: Option<NetworkSpec>,
    /// The raster point (appended last): its plan and the spiking run it records.
    raster: Option<(RasterPlan, usize, usize)>,
    started: std::time::Instant,
    started_utc: String,
}

impl SweepPrep {
    fn rate_points(&self, cfg: &ExperimentConfig) -> usize {
        self.sigmas.len() * cfg.sweep.seeds as usize
    }
}

/// Estimated core-seconds of one rate point per simulated second, by plant (measured on
/// this engine: Fig. 2's 34 points of 65 s take ≈ 0.75 core-s; the bicycles' stiffer
/// six-state loop ≈ 15× that per simulated second).
fn rate_cost_per_sim_s(kind: &str) -> f64 {
    match kind {
        "cip" => 3.4e-4,
        _ => 5.0e-3,
    }
}

impl Experiment for Sweep<'_> {
    type Point = WithSpikes<RunResult>;
    type Prepared = SweepPrep;
    type Output = BalanceReport;

    fn kind(&self) -> Kind {
        Kind::Sweep
    }
    fn name(&self) -> &str {
        &self.cfg.name
    }
    fn seed(&self) -> u64 {
        self.cfg.sweep.seed
    }
    fn identity(&self) -> Result<serde_json::Value> {
        self.cfg.identity()
    }
    fn replay(&self) -> Result<crate::config::Replay> {
        self.cfg.replay()
    }
    fn config_json(&self) -> serde_json::Value {
        serde_json::to_value(self.cfg).unwrap_or_default()
    }

    fn prepare(&self) -> Result<SweepPrep> {
        let cfg = self.cfg;
        let setup = Setup::new(cfg)?;
        let sigmas = cfg.sigma_grid();
        let designs = sigmas
            .iter()
            .map(|&s| setup.design(cfg, s))
            .collect::<Result<_>>()?;
        let spec = super::spiking_half::spec_of(cfg)?;
        Ok(SweepPrep {
            raster: spec
                .as_ref()
                .and_then(|_| super::spiking_half::raster_choice(cfg)),
            spiking: super::spiking_half::points(cfg),
            setup,
            sigmas,
            designs,
            spec,
            started: std::time::Instant::now(),
            started_utc: crate::export::manifest::utc_now(),
        })
    }

    fn points(&self, prep: &SweepPrep) -> Vec<PointSpec> {
        let seeds = self.cfg.sweep.seeds as usize;
        let sim_s = self.cfg.sim.warmup_s + self.cfg.sim.duration_s;
        let rate = rate_cost_per_sim_s(&self.cfg.plant.kind) * sim_s;
        let spiking = prep.spec.as_ref().map_or(0.0, |s| {
            super::spiking_half::cost_per_sim_s(s, &self.cfg.plant.kind) * sim_s
        });
        let rate_points = (0..prep.sigmas.len()).flat_map(move |i| {
            (0..seeds).map(move |j| PointSpec {
                key: format!("rate_s{i:03}_r{j:03}"),
                cost_s: rate,
            })
        });
        let spiking_points = prep.spiking.iter().map(|&(i, j)| PointSpec {
            key: super::spiking_half::point_key(i, j),
            cost_s: spiking + rate,
        });
        let per_sim_s = spiking / sim_s.max(f64::MIN_POSITIVE);
        let raster = prep.raster.map(|(plan, i, j)| PointSpec {
            key: plan.key(&super::spiking_half::point_key(i, j)),
            cost_s: per_sim_s * plan.sim_s(self.cfg.sim.warmup_s, self.cfg.control.dt_s),
        });
        rate_points.chain(spiking_points).chain(raster).collect()
    }

    fn compute(&self, prep: &SweepPrep, k: usize) -> Result<WithSpikes<RunResult>> {
        let seeds = self.cfg.sweep.seeds as usize;
        let n_rate = prep.rate_points(self.cfg);
        if k < n_rate {
            let (i, j) = (k / seeds, k % seeds);
            return run_point(
                self.cfg,
                &prep.setup,
                &prep.designs[i],
                i,
                j,
                prep.sigmas[i],
            )
            .map(WithSpikes::Point);
        }
        let spec = prep
            .spec
            .as_ref()
            .ok_or_else(|| SpindleError::Usage("spiking point without a network".into()))?;
        let Some(&(i, j)) = prep.spiking.get(k - n_rate) else {
            let (plan, i, j) = prep
                .raster
                .ok_or_else(|| SpindleError::Usage(format!("no point {k} in this sweep")))?;
            return super::spiking_half::record_raster(
                self.cfg,
                &prep.setup,
                &prep.designs[i],
                spec,
                (i, j),
                plan,
            )
            .map(|s| WithSpikes::Spikes(Box::new(s)));
        };
        super::spiking_half::run_point(
            self.cfg,
            &prep.setup,
            &prep.designs[i],
            spec,
            i,
            j,
            prep.sigmas[i],
        )
        .map(WithSpikes::Point)
    }

    fn failed(&self, prep: &SweepPrep, k: usize, failure: Failure) -> WithSpikes<RunResult> {
        let seeds = self.cfg.sweep.seeds as usize;
        let n_rate = prep.rate_points(self.cfg);
        let (i, j) = if k < n_rate {
            (k / seeds, k % seeds)
        } else if let Some(&at) = prep.spiking.get(k - n_rate) {
            at
        } else {
            // Past the spiking points: the raster point, which exists when it ran.
            let (plan, i, j) = prep
                .raster
                .expect("a failed point past the grid is the raster");
            let of = super::spiking_half::point_key(i, j);
            return WithSpikes::Spikes(Box::new(RecordedSpikes::failed(plan, &of, failure)));
        };
        let seed = noise_seed(self.cfg.sweep.seed, j);
        WithSpikes::Point(RunResult::failed(i, j, prep.sigmas[i], seed, failure))
    }

    fn failure_of<'p>(&self, point: &'p WithSpikes<RunResult>) -> &'p Failure {
        point.failure(|p| &p.failure)
    }

    fn summarise(
        &self,
        prep: &SweepPrep,
        points: Vec<WithSpikes<RunResult>>,
        computed: usize,
    ) -> Result<BalanceReport> {
        let cfg = self.cfg;
        let (mut points, spikes) = super::raster::split(points, prep.raster.is_some())?;
        let spiking_runs = points.split_off(prep.rate_points(cfg));
        let sweep = SweepOutput::new(prep.sigmas.clone(), points);
        let mut report = report(cfg, &prep.setup, &sweep)?;
        report.spiking = prep.spec.as_ref().map(|spec| {
            super::spiking_half::summarise(
                spec,
                &prep.sigmas,
                spiking_runs,
                &sweep.runs,
                report.example_sigma,
            )
        });
        report.spikes = spikes;
        report.points_computed = computed;
        report.wall_s = prep.started.elapsed().as_secs_f64();
        report.started_utc.clone_from(&prep.started_utc);
        report.sweep = Some(sweep);
        Ok(report)
    }

    fn write(&self, prep: &SweepPrep, report: &BalanceReport, stage: &mut Stage) -> Result<()> {
        let sweep = report
            .sweep
            .as_ref()
            .ok_or_else(|| SpindleError::Usage("report without its sweep".into()))?;
        write_tables(stage, sweep, report)?;
        write_traces(stage, self.cfg, sweep)?;
        if let Some(rec) = &report.spikes {
            let (i, j) = prep.raster.map_or((0, 0), |(_, i, j)| (i, j));
            let run = sweep_run_meta(self.cfg, prep, i, j);
            let window = self.cfg.output.raster_window_s;
            super::raster::write(
                stage,
                rec,
                window.unwrap_or_else(super::raster::default_window_s),
                run,
            )?;
        }
        if !self.cfg.output.no_figures {
            super::figures::balance(stage, &prep.setup, report)?;
        }
        Ok(())
    }
}

/// Which spiking run the raster records, for `raster.json`.
fn sweep_run_meta(
    cfg: &ExperimentConfig,
    prep: &SweepPrep,
    i: usize,
    j: usize,
) -> serde_json::Value {
    serde_json::json!({
        "point": super::spiking_half::point_key(i, j),
        "sigma_index": i,
        "sigma": prep.sigmas.get(i),
        "seed_index": j,
        "seed": super::sweep::noise_seed(cfg.sweep.seed, j).to_string(),
        "network": prep.spec.as_ref().map(|s| s.name.clone()),
        "recurrent_neurons": prep.spec.as_ref().map(|s| s.recurrent.neurons),
    })
}

/// Runs the whole sweep and, if `out` is given, writes its run folder there (resuming from
/// the points a previous, interrupted run of the same experiment left).
pub fn run(
    cfg: &ExperimentConfig,
    out: Option<&Path>,
    progress: &(dyn Fn() + Sync),
) -> Result<BalanceReport> {
    run_sharded(cfg, out, progress, Shard::ALL)?
        .ok_or_else(|| SpindleError::Usage("sweep incomplete".into()))
}

/// Runs the points of `shard`; when that completes the grid, writes the run folder and
/// returns the report, otherwise returns `None`.
pub fn run_sharded(
    cfg: &ExperimentConfig,
    out: Option<&Path>,
    progress: &(dyn Fn() + Sync),
    shard: Shard,
) -> Result<Option<BalanceReport>> {
    let tick = |_: &Progress| progress();
    let opts = RunOptions {
        threads: Some(rayon::current_num_threads()),
        shard: Some(shard),
        progress: Some(&tick),
        ..Default::default()
    };
    Ok(runner::run_experiment(&Sweep::new(cfg), out, &opts)?.output)
}

fn report(cfg: &ExperimentConfig, setup: &Setup, sweep: &SweepOutput) -> Result<BalanceReport> {
    let rows = &sweep.rows;
    let critical = rows.iter().position(|r| r.left_limit_fraction > 0.0);
    let example_sigma = match cfg.output.example_sigma {
        Some(s) => s,
        // The paper's "V": the largest σ below the first that leaves the limit or falls.
        None => {
            let first_bad = rows
                .iter()
                .position(|r| r.left_limit_fraction > 0.0 || r.fell_fraction > 0.0)
                .unwrap_or(rows.len());
            rows[first_bad.saturating_sub(1)].sigma
        }
    };
    let example_index =
        crate::analysis::stats::nearest_by(&sweep.sigmas, |s| s.ln(), example_sigma.ln());
    let example_runs: Vec<&RunResult> = sweep
        .runs
        .iter()
        .filter(|r| r.sigma_index == example_index && r.upright())
        .collect();
    let segment_s = cfg.output.psd_segment_s.unwrap_or(10.0);
    let fs = 1.0 / cfg.control.dt_s;
    let mut psd: Option<crate::analysis::psd::Psd> = None;
    for r in &example_runs {
        let seg = ((segment_s * fs).round() as usize).min(r.theta.len());
        if seg < 16 {
            continue;
        }
        let p = welch(&r.theta, fs, seg)?;
        psd = Some(match psd {
            None => p,
            Some(mut acc) => {
                for (a, b) in acc.density.iter_mut().zip(&p.density) {
                    *a += b;
                }
                acc
            }
        });
    }
    if let Some(p) = psd.as_mut() {
        let k = example_runs.len().max(1) as f64;
        p.density.iter_mut().for_each(|d| *d /= k);
    }
    let psd_peak_hz = psd.as_ref().and_then(|p| p.peak(0.05)).map(|(f, _)| f);
    let psd_mean_frequency_hz = psd.as_ref().map(|p| {
        let total: f64 = p.density.iter().sum();
        p.freq_hz
            .iter()
            .zip(&p.density)
            .map(|(f, d)| f * d)
            .sum::<f64>()
            / total
    });
    Ok(BalanceReport {
        experiment: cfg.name.clone(),
        plant: setup.plant.name().to_string(),
        limit_joint: setup.plant.joint_names()[setup.limit_joint].to_string(),
        limit_interval_rad: setup.limit_interval_rad,
        critical_sigma: critical.map(|i| rows[i].sigma),
        rmsd_deg_at_critical: critical.map(|i| rows[i].rmsd_deg_mean),
        example_sigma: sweep.sigmas[example_index],
        rmsd_deg_at_example: rows[example_index].rmsd_deg_mean,
        psd_peak_hz,
        psd_mean_frequency_hz,
        first_fall_sigma: rows.iter().find(|r| r.fell_fraction > 0.0).map(|r| r.sigma),
        statistics: super::fig_stats::compute(cfg, sweep),
        rows: rows.clone(),
        wall_s: 0.0,
        started_utc: String::new(),
        points_computed: 0,
        spiking: None,
        psd,
        example_trace: example_runs
            .first()
            .map(|r| r.theta.clone())
            .unwrap_or_default(),
        sweep: None,
        spikes: None,
    })
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

fn write_tables(stage: &mut Stage, sweep: &SweepOutput, report: &BalanceReport) -> Result<()> {
    stage.json("summary.json", &sweep.rows)?;
    stage.text("summary.csv", &rows_csv(&sweep.rows))?;
    stage.text("runs.csv", &runs_csv(&sweep.runs))?;
    if let Some(sp) = &report.spiking {
        stage.json("summary_spiking.json", &sp.rows)?;
        stage.text("summary_spiking.csv", &rows_csv(&sp.rows))?;
        stage.text("runs_spiking.csv", &runs_csv(&sp.runs))?;
    }
    stage.json("report.json", report)
}

fn rows_csv(rows: &[SigmaRow]) -> String {
    let mut csv = String::from(
        "sigma,runs,rmsd_deg_mean,rmsd_deg_sd,rmsd_target_deg_mean,rmsd_target_deg_sd,\
         proportion_outside_mean,proportion_outside_sd,left_limit_fraction,fell_fraction,\
         max_torque_nm,max_limit_joint_deg_mean,saturated_fraction_mean,\
         estimation_error_theta_deg_mean,proportion_outside_prefall_mean,failed_fraction\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.sigma,
            r.runs,
            r.rmsd_deg_mean,
            r.rmsd_deg_sd,
            r.rmsd_target_deg_mean,
            r.rmsd_target_deg_sd,
            r.proportion_outside_mean,
            r.proportion_outside_sd,
            r.left_limit_fraction,
            r.fell_fraction,
            r.max_torque_nm,
            r.max_limit_joint_deg_mean,
            r.saturated_fraction_mean,
            r.estimation_error_theta_deg_mean,
            r.proportion_outside_prefall_mean,
            r.failed_fraction
        );
    }
    csv
}

fn runs_csv(runs: &[RunResult]) -> String {
    let mut csv = String::from(
        "sigma,seed_index,seed,fell,fall_time_s,rmsd_deg,rmsd_target_deg,mean_angle_deg,\
         proportion_outside,first_outside_s,max_limit_joint_deg,max_torque_nm,saturated_fraction,\
         samples,ode_steps,proportion_outside_prefall,failed,failure\n",
    );
    for r in runs {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.sigma,
            r.seed_index,
            r.seed,
            r.fell,
            fmt_opt(r.fall_time_s),
            r.rmsd_deg,
            r.rmsd_target_deg,
            r.mean_angle_deg,
            r.proportion_outside,
            fmt_opt(r.first_outside_s),
            r.max_limit_joint_deg,
            r.max_torque_nm,
            r.saturated_fraction,
            r.samples,
            r.ode_steps,
            r.proportion_outside_prefall,
            r.failure.csv()
        );
    }
    csv
}

/// Balance-angle traces as one array [σ, seed, sample] (rad), NaN after a fall; plus the grid
/// and the sample times.
fn write_traces(stage: &mut Stage, cfg: &ExperimentConfig, sweep: &SweepOutput) -> Result<()> {
    let samples = (cfg.sim.duration_s / cfg.control.dt_s).round() as usize;
    let seeds = cfg.sweep.seeds as usize;
    let mut data = vec![f64::NAN; sweep.sigmas.len() * seeds * samples];
    for r in &sweep.runs {
        let start = (r.sigma_index * seeds + r.seed_index) * samples;
        let n = r.theta.len().min(samples);
        data[start..start + n].copy_from_slice(&r.theta[..n]);
    }
    let n_sigma = sweep.sigmas.len() as u64;
    stage.array(
        "balance_angle_rad.npy",
        &[n_sigma, seeds as u64, samples as u64],
        &data,
        "balance angle (CIP lean, bicycle combined-CoG lean) in rad, [sigma, seed, sample]; NaN after a fall",
    )?;
    stage.array(
        "sigma.npy",
        &[n_sigma],
        &sweep.sigmas,
        "noise scale of each sigma index",
    )?;
    let t: Vec<f64> = (0..samples)
        .map(|k| cfg.sim.warmup_s + k as f64 * cfg.control.dt_s)
        .collect();
    stage.array(
        "time_s.npy",
        &[samples as u64],
        &t,
        "sample times in s (after the warm-up)",
    )
}

/// The human-readable summary the CLI prints.
pub fn summary_text(r: &BalanceReport, out: &str) -> String {
    let mut out_s = String::new();
    let (lo, hi) = r.limit_interval_rad;
    let bicycle = r.plant != "cip";
    let _ = writeln!(
        out_s,
        "{} — rate (LQG) controller, {}",
        r.experiment,
        r.plant.to_uppercase()
    );
    let _ = writeln!(
        out_s,
        "limit interval of {}: [{lo:.4}, {hi:.4}] rad  ([{:.2}, {:.2}] deg)",
        r.limit_joint,
        lo.to_degrees(),
        hi.to_degrees()
    );
    out_s.push('\n');
    let angle = if bicycle { "CoG lean" } else { "theta" };
    let _ = writeln!(
        out_s,
        "{:>10}  {:>16}  {:>11}  {:>9}  {:>6}  {:>11}  {:>10}  {:>7}",
        "sigma",
        format!("RMSD {angle} (deg)"),
        "RMSD-c (deg)",
        "outside",
        "fell",
        format!("max |{}|", r.limit_joint),
        "max |u|",
        "sat"
    );
    for row in &r.rows {
        let _ =
            writeln!(out_s,
            "{:>10.3e}  {:>16.4}  {:>11.4}  {:>8.2}%  {:>5.0}%  {:>7.2} deg  {:>7.1} Nm  {:>6.2}%",
            row.sigma,
            row.rmsd_deg_mean,
            row.rmsd_target_deg_mean,
            100.0 * row.proportion_outside_mean,
            100.0 * row.fell_fraction,
            row.max_limit_joint_deg_mean,
            row.max_torque_nm,
            100.0 * row.saturated_fraction_mean
        );
    }
    out_s.push('\n');
    let event = if bicycle {
        "steering first exceeds the critical angle"
    } else {
        "CoG first leaves the area of support"
    };
    match (r.critical_sigma, r.rmsd_deg_at_critical) {
        (Some(s), Some(d)) if bicycle => {
            let _ = writeln!(out_s, "{event} at sigma = {s:.3e} (RMSD {d:.3} deg)");
        }
        (Some(s), Some(d)) => {
            let _ = writeln!(
                out_s,
                "{event} at sigma = {s:.3e} (RMSD {d:.3} deg; tolerance line 1.5 deg)"
            );
        }
        _ => {
            let _ = writeln!(out_s, "never outside the limit interval on this grid");
        }
    }
    if let Some(s) = r.first_fall_sigma {
        let _ = writeln!(out_s, "first fall at sigma = {s:.3e}");
    }
    let largest = r
        .rows
        .iter()
        .filter(|row| row.fell_fraction == 0.0 && row.rmsd_deg_mean.is_finite())
        .map(|row| row.rmsd_deg_mean)
        .fold(f64::NAN, f64::max);
    let _ = writeln!(out_s, "largest RMSD with no fall: {largest:.3} deg");
    statistics_text(&mut out_s, &r.statistics, event);
    let _ = writeln!(
        out_s,
        "example sigma (PSD, trace): {:.3e}, RMSD {:.3} deg, PSD peak {}, mean frequency {}",
        r.example_sigma,
        r.rmsd_deg_at_example,
        hz(r.psd_peak_hz),
        hz(r.psd_mean_frequency_hz)
    );
    if let Some(sp) = &r.spiking {
        out_s.push('\n');
        let _ = writeln!(
            out_s,
            "spiking controller ({}, N = {}) on the same noise:",
            sp.network, sp.recurrent_neurons
        );
        let _ = writeln!(
            out_s,
            "{:>10}  {:>5}  {:>16}  {:>16}  {:>6}  {:>11}",
            "sigma",
            "runs",
            format!("RMSD {angle} (deg)"),
            "rate, same σ",
            "fell",
            format!("max |{}|", r.limit_joint)
        );
        for row in &sp.rows {
            let rate = r
                .rows
                .iter()
                .find(|q| q.sigma == row.sigma)
                .map_or(f64::NAN, |q| q.rmsd_deg_mean);
            let _ = writeln!(
                out_s,
                "{:>10.3e}  {:>5}  {:>16.4}  {:>16.4}  {:>5.0}%  {:>7.2} deg",
                row.sigma,
                row.runs,
                row.rmsd_deg_mean,
                rate,
                100.0 * row.fell_fraction,
                row.max_limit_joint_deg_mean
            );
        }
        match sp.first_fall_sigma {
            Some(s) => {
                let _ = writeln!(out_s, "spiking: first fall at sigma = {s:.3e}");
            }
            None => {
                let _ = writeln!(out_s, "spiking: no fall on its grid");
            }
        }
        if let Some(d) = sp.largest_controlled_rmsd_deg {
            let _ = writeln!(out_s, "spiking: largest RMSD with no fall: {d:.3} deg");
        }
    }
    let _ = writeln!(out_s, "outputs: {}  (wall {:.1} s)", out, r.wall_s);
    out_s
}

fn hz(f: Option<f64>) -> String {
    f.map(|f| format!("{f:.3} Hz"))
        .unwrap_or_else(|| "n/a".into())
}

/// The interval statistics, each rounded to the digits its interval supports.
fn statistics_text(s: &mut String, st: &super::fig_stats::Statistics, event: &str) {
    let q = |e: &Option<crate::analysis::intervals::Estimate>| {
        e.as_ref()
            .map(|e| e.quote())
            .unwrap_or_else(|| "not reached on this grid".into())
    };
    let _ = writeln!(s, "statistics over seeds (estimate [95 % interval]):");
    let _ = writeln!(
        s,
        "  fall probability of one run crosses 50 % at sigma = {}",
        q(&st.first_lost_sigma)
    );
    for f in &st.first_fall_sigma_for_runs {
        let _ = writeln!(
            s,
            "  first fall among {:>2} runs (median) at sigma = {}",
            f.runs,
            f.sigma.quote()
        );
    }
    let _ = writeln!(
        s,
        "  largest controlled RMSD (median over seeds) = {} deg",
        q(&st.largest_controlled_rmsd_deg)
    );
    let _ = writeln!(
        s,
        "  expected proportion of time outside reaches 1 % at sigma = {}",
        q(&st.outside_1pct_sigma)
    );
    for x in &st.first_exit.sigma_for_runs {
        let _ = writeln!(
            s,
            "  {event} (median over {:>2} runs x {} s) at sigma = {}{}",
            x.runs,
            st.first_exit.duration_s,
            q(&x.sigma),
            x.rmsd_deg
                .map(|d| format!(", RMSD {d:.2} deg"))
                .unwrap_or_default()
        );
    }
}
