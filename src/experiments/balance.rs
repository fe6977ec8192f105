//! A balance experiment (Fig. 2 for the CIP, Fig. 4 for the bicycles) with the rate controller:
//! the sweep, its tables, traces and figures, written into one run folder that appears only
//! when complete.

use super::store::{fingerprint, PointStore, Shard};
use super::sweep::{run_sweep_stored, RunResult, Setup, SigmaRow, SweepOutput};
use crate::analysis::psd::welch;
use crate::config::ExperimentConfig;
use crate::error::{Result, SpindleError};
use crate::export::atomic::{ensure_dir, write_bytes};
use crate::export::manifest::{ArrayEntry, Manifest};
use crate::export::npy::write_npy;
use crate::export::pretty_json;
use crate::plants::Plant;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The headline numbers of a balance run.
#[derive(Clone, Debug, Serialize)]
pub struct BalanceReport {
    pub experiment: String,
    pub plant: String,
    /// Joint checked against its limits (CIP `theta`, bicycle `delta`).
    pub limit_joint: String,
    /// The limit joint's interval (CIP: critical interval; bicycle: ± critical steer angle).
    pub limit_interval_rad: (f64, f64),
    /// Smallest grid σ at which some seed left the limit interval (CIP: the CoG left the AoS).
    /// Depends on the seed count and the duration: see `first_exit` for the statistic.
    pub critical_sigma: Option<f64>,
    /// Mean RMSD about the run mean at the critical σ (deg).
    pub rmsd_deg_at_critical: Option<f64>,
    /// σ of the PSD and trace panels (the paper's "V").
    pub example_sigma: f64,
    pub rmsd_deg_at_example: f64,
    /// Frequency of the PSD maximum above 0.05 Hz at the example σ (Hz).
    pub psd_peak_hz: Option<f64>,
    /// Mean frequency of the PSD, ∫f P df / ∫P df, a standard posturography measure (Hz).
    pub psd_mean_frequency_hz: Option<f64>,
    /// Smallest grid σ at which a run fell (depends on the seed count: see
    /// `first_lost_sigma` and `first_fall_sigma_for_runs`).
    pub first_fall_sigma: Option<f64>,
    /// Statistics with intervals over seeds (module `fig_stats`), as top-level keys.
    #[serde(flatten)]
    pub statistics: super::fig_stats::Statistics,
    pub rows: Vec<SigmaRow>,
    pub wall_s: f64,
    pub started_utc: String,
    /// Points computed by this invocation (the others were resumed from `points/`).
    pub points_computed: usize,
    /// The spiking controller on the same noise (`[spiking]` in the config).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spiking: Option<super::spiking_half::SpikingHalf>,
    #[serde(skip)]
    pub psd: Option<crate::analysis::psd::Psd>,
    #[serde(skip)]
    pub example_trace: Vec<f64>,
}

/// Runs the experiment and, if `out` is given, writes the run folder there (resuming from
/// any points a previous, interrupted run of the same config left in `out/points`).
pub fn run(
    cfg: &ExperimentConfig,
    out: Option<&Path>,
    progress: &(dyn Fn() + Sync),
) -> Result<BalanceReport> {
    run_sharded(cfg, out, progress, Shard::ALL)?
        .ok_or_else(|| SpindleError::Usage("sweep incomplete".into()))
}

/// Runs the points of `shard` (saving them in `out/points`); when that completes the grid,
/// writes the run folder and returns the report, otherwise returns `None`.
pub fn run_sharded(
    cfg: &ExperimentConfig,
    out: Option<&Path>,
    progress: &(dyn Fn() + Sync),
    shard: Shard,
) -> Result<Option<BalanceReport>> {
    if shard != Shard::ALL && out.is_none() {
        return Err(SpindleError::Usage(
            "a shard needs an output folder for its points".into(),
        ));
    }
    let started = std::time::Instant::now();
    let started_utc = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    let setup = Setup::new(cfg)?;
    // A bad `[spiking]` network is reported before the rate sweep spends any time.
    super::spiking_half::spec_of(cfg)?;
    let sweep = run_sweep_stored(cfg, &setup, progress, out, shard)?;
    if !sweep.complete() {
        return Ok(None);
    }
    let mut report = report(cfg, &setup, &sweep)?;
    report.spiking = super::spiking_half::run(
        cfg,
        &setup,
        &sweep.runs,
        report.example_sigma,
        out,
        progress,
    )?;
    report.wall_s = started.elapsed().as_secs_f64();
    report.started_utc = started_utc;
    report.points_computed = sweep.computed;
    if let Some(dir) = out {
        write_run_folder(dir, cfg, &setup, &sweep, &report)?;
    }
    Ok(Some(report))
}

/// Joins the points of shard folders `dirs` into `out` and writes its run folder. Every point
/// of the grid must be present in one of them; nothing is recomputed.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<BalanceReport> {
    let first = dirs
        .first()
        .ok_or_else(|| SpindleError::Usage("merge needs at least one folder".into()))?;
    let cfg = PointStore::config(first)?;
    for d in &dirs[1..] {
        if fingerprint(&PointStore::config(d)?)? != fingerprint(&cfg)? {
            return Err(SpindleError::Usage(format!(
                "{} was made by a different experiment config than {}",
                d.display(),
                first.display()
            )));
        }
    }
    let store = PointStore::open(out, &cfg)?;
    for d in dirs {
        if d.as_path() != out {
            store.absorb(d)?;
        }
    }
    let report = run_sharded(&cfg, Some(out), &|| {}, Shard::NONE)?;
    report.ok_or_else(|| {
        SpindleError::Usage(format!(
            "merge: the folders do not hold every point of {}; run the missing shards first",
            cfg.name
        ))
    })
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
        .filter(|r| r.sigma_index == example_index && !r.fell)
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
    })
}

/// Writes the tables, traces, figures and manifest into `dir`, each file atomically.
fn write_run_folder(
    dir: &Path,
    cfg: &ExperimentConfig,
    setup: &Setup,
    sweep: &SweepOutput,
    report: &BalanceReport,
) -> Result<()> {
    ensure_dir(dir)?;
    let config = serde_json::to_value(cfg).unwrap_or_default();
    let mut manifest = Manifest::start(&cfg.name, cfg.sweep.seed, config.clone());
    manifest.started_utc.clone_from(&report.started_utc);
    write_tables(dir, sweep, report)?;
    manifest.arrays = write_traces(dir, cfg, sweep)?;
    if !cfg.output.no_figures {
        super::figures::balance(dir, setup, report)?;
    }
    let text = pretty_json(&config)?;
    write_bytes(&dir.join("config.json"), text.as_bytes())?;
    manifest.finish(dir, report.wall_s)
}

/// A fresh staging folder beside `dir`.
pub fn staging_dir(dir: &Path) -> Result<PathBuf> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            SpindleError::Usage(format!("output path {} has no folder name", dir.display()))
        })?;
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    ensure_dir(parent)?;
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| SpindleError::io(&tmp, e))?;
    }
    ensure_dir(&tmp)?;
    Ok(tmp)
}

/// Moves a complete staging folder to `dir` (replacing an older run), or removes it on error.
pub fn finish_staging(tmp: &Path, dir: &Path, result: Result<()>) -> Result<()> {
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(tmp);
        return Err(e);
    }
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| SpindleError::io(dir, e))?;
    }
    std::fs::rename(tmp, dir).map_err(|e| SpindleError::io(dir, e))
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

fn write_tables(dir: &Path, sweep: &SweepOutput, report: &BalanceReport) -> Result<()> {
    write_bytes(
        &dir.join("summary.json"),
        pretty_json(&sweep.rows)?.as_bytes(),
    )?;
    write_bytes(&dir.join("summary.csv"), rows_csv(&sweep.rows).as_bytes())?;
    write_bytes(&dir.join("runs.csv"), runs_csv(&sweep.runs).as_bytes())?;
    if let Some(sp) = &report.spiking {
        write_bytes(
            &dir.join("summary_spiking.json"),
            pretty_json(&sp.rows)?.as_bytes(),
        )?;
        write_bytes(
            &dir.join("summary_spiking.csv"),
            rows_csv(&sp.rows).as_bytes(),
        )?;
        write_bytes(&dir.join("runs_spiking.csv"), runs_csv(&sp.runs).as_bytes())?;
    }
    write_bytes(&dir.join("report.json"), pretty_json(report)?.as_bytes())
}

fn rows_csv(rows: &[SigmaRow]) -> String {
    let mut csv = String::from(
        "sigma,runs,rmsd_deg_mean,rmsd_deg_sd,rmsd_target_deg_mean,rmsd_target_deg_sd,\
         proportion_outside_mean,proportion_outside_sd,left_limit_fraction,fell_fraction,\
         max_torque_nm,max_limit_joint_deg_mean,saturated_fraction_mean,\
         estimation_error_theta_deg_mean,proportion_outside_prefall_mean\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            r.proportion_outside_prefall_mean
        );
    }
    csv
}

fn runs_csv(runs: &[RunResult]) -> String {
    let mut csv = String::from(
        "sigma,seed_index,seed,fell,fall_time_s,rmsd_deg,rmsd_target_deg,mean_angle_deg,\
         proportion_outside,first_outside_s,max_limit_joint_deg,max_torque_nm,saturated_fraction,\
         samples,ode_steps,proportion_outside_prefall\n",
    );
    for r in runs {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            r.proportion_outside_prefall
        );
    }
    csv
}

/// Balance-angle traces as one array [σ, seed, sample] (rad), NaN after a fall; plus the grid
/// and the sample times.
fn write_traces(
    dir: &Path,
    cfg: &ExperimentConfig,
    sweep: &SweepOutput,
) -> Result<Vec<ArrayEntry>> {
    let samples = (cfg.sim.duration_s / cfg.control.dt_s).round() as usize;
    let seeds = cfg.sweep.seeds as usize;
    let mut data = vec![f64::NAN; sweep.sigmas.len() * seeds * samples];
    for r in &sweep.runs {
        let start = (r.sigma_index * seeds + r.seed_index) * samples;
        let n = r.theta.len().min(samples);
        data[start..start + n].copy_from_slice(&r.theta[..n]);
    }
    let shape = vec![sweep.sigmas.len() as u64, seeds as u64, samples as u64];
    write_npy(&dir.join("balance_angle_rad.npy"), &shape, &data)?;
    write_npy(
        &dir.join("sigma.npy"),
        &[sweep.sigmas.len() as u64],
        &sweep.sigmas,
    )?;
    let t: Vec<f64> = (0..samples)
        .map(|k| cfg.sim.warmup_s + k as f64 * cfg.control.dt_s)
        .collect();
    write_npy(&dir.join("time_s.npy"), &[samples as u64], &t)?;
    let entry = |file: &str, shape: Vec<u64>, description: &str| ArrayEntry {
        file: file.into(),
        dtype: "<f8",
        shape,
        description: description.into(),
    };
    Ok(vec![
        entry(
            "balance_angle_rad.npy",
            shape,
            "balance angle (CIP lean, bicycle combined-CoG lean) in rad, [sigma, seed, sample]; NaN after a fall",
        ),
        entry("sigma.npy", vec![sweep.sigmas.len() as u64], "noise scale of each sigma index"),
        entry("time_s.npy", vec![samples as u64], "sample times in s (after the warm-up)"),
    ])
}
