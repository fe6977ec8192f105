//! Spiking vs rate controller on the same noise: for each (σ, N) the rate reference and the
//! compiled spike coding network close the loop around the same plant with the same
//! [`NoiseSource`] seed, and their traces are compared sample by sample.
//!
//! Estimation error reference: a rate controller is run *alongside* the spiking one, fed the
//! spiking run's own efference copy and afferent signal (sat(u_k), y_k). Its x̂ is what the
//! ideal estimator would hold on exactly those inputs, so x̂_spiking − x̂_shadow is the
//! network's coding error alone, free of the divergence of the two closed loops (which
//! `theta_rms_diff_deg` measures separately).
//!
//! The config file (`experiments/cip_spiking_vs_rate.toml`, `version = 1`, strict) holds the
//! plant, control and sim sections of a balance experiment plus:
//!
//! ```toml
//! network = "../networks/default.toml"  # relative to this file; or a shipped name
//! neurons = [50, 200, 1000]              # recurrent sizes (override the spec's N)
//! sigmas = [1e-3, 1e-2]
//! seed = 240300951
//! seeds = 2                              # noise seeds per (σ, N); default 1
//! [output]
//! raster = "window"                      # or "all" (warm-up end to the end) or "none"
//! raster_window_s = 2.0                  # spikes stored from the end of the warm-up
//! raster_sigma = 1e-2                    # which run's raster is written (nearest grid point)
//! raster_neurons = 200
//! no_figures = false
//! [silencing]                            # optional
//! at_s = 30.0
//! fraction = 0.5
//! [diagnostics]                          # optional test aid (super::diagnostics)
//! engine_runaway_at_s = 2.0
//! ```
//!
//! Points are (σ, N, seed index), σ major, seed minor; seed index r runs on the noise of
//! [`noise_seed`]`(seed, r)` for every σ, N and both controllers (common random numbers: σ
//! only scales it), so seed index 0 is the noise a balance sweep with the same seed uses.
//!
//! A spiking run whose simulation fails (engine runaway, integrator collapse) leaves its row
//! with the rate half's numbers, NaN spiking metrics, `failed = true` and the reason in
//! `failure`; the other points finish ([`super::runner`]).
//!
//! The raster (`spikes.npz`, `raster_*.npy`, `raster.json`, the raster figure) is of one run,
//! recorded by a point of its own ([`super::raster`]); default run: the largest σ ≤ 1e-2 and
//! the largest N. A `raster_window_s` of 0 writes no raster, as `raster = "none"` does.

use super::diagnostics::{Diagnostics, Injected};
use super::raster::{RasterMode, RasterPlan, RasterRun, RecordedSpikes, WithSpikes};
use super::run_folder::Stage;
use super::runner::{self, Experiment, Failure, PointSpec, RunOptions};
use super::sweep::noise_seed;
use super::sweep::Setup;
use crate::analysis::stats;
use crate::config::{
    files, json_of, replay_of, resolve_network, ConfigText, ControlSection, ExperimentConfig,
    Files, Kind, OutputSection, PlantSection, Replay, SimSection, SweepSection,
};
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::export::figures::{save, Figure, Legend, Panel, Series, Style};
use crate::export::npy::write_npy;
use crate::network::compile::{compile_controller, LAYER_NAMES};
use crate::network::controller::{
    EngineStats, LayerSpikeStats, Silencing, SpikingController, SpikingOptions,
};
use crate::network::spec::NetworkSpec;
use crate::plants::Plant;
use crate::record::spikes::SpikeRecorder;
use crate::record::TraceRecorder;
use crate::sim::closed_loop::{run_closed_loop, Controller, NoiseSource, RateController};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The comparison config format this build reads.
pub const COMPARISON_VERSION: u32 = 1;

/// The shipped comparison (embedded in the binary as the default).
pub fn default_comparison_text() -> &'static str {
    include_str!("../../experiments/cip_spiking_vs_rate.toml")
}

/// A comparison config file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComparisonConfig {
    pub version: u32,
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Network spec: a path relative to the config file, or a shipped name
    /// (`small`, `default`, `large`; also used when the config has no folder, e.g. embedded).
    pub network: String,
    /// Recurrent layer sizes to run; default: the spec's own.
    #[serde(default)]
    pub neurons: Option<Vec<i64>>,
    pub sigmas: Vec<f64>,
    /// Base seed; seed index r of every σ, N and both controllers uses the noise of
    /// `noise_seed(seed, r)` (common random numbers: σ only scales it).
    pub seed: u64,
    /// Noise seeds per (σ, N): seed indices 0..seeds (default 1: seed index 0 only).
    #[serde(default = "one_seed")]
    pub seeds: u32,
    pub plant: PlantSection,
    pub control: ControlSection,
    pub sim: SimSection,
    #[serde(default)]
    pub output: CompareOutput,
    #[serde(default)]
    pub silencing: Option<SilencingSection>,
    /// Test aid: spiking runs that fail on purpose ([`super::diagnostics`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<Diagnostics>,
    /// Resolved network spec (filled when the config is loaded).
    #[serde(skip)]
    pub network_spec: Option<NetworkSpec>,
    /// The texts of the files the config referenced, by reference (filled on load).
    #[serde(skip)]
    pub recorded_files: std::collections::BTreeMap<String, String>,
}

/// What to write.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompareOutput {
    /// "window" (default), "all" or "none" ([`super::raster`]).
    #[serde(default)]
    pub raster: RasterMode,
    /// Length of the stored raster window after the warm-up (s).
    #[serde(default = "default_raster_window")]
    pub raster_window_s: f64,
    /// σ of the written raster (nearest grid point); default: the largest σ ≤ 1e-2.
    #[serde(default)]
    pub raster_sigma: Option<f64>,
    /// N of the written raster (nearest); default: the largest N.
    #[serde(default)]
    pub raster_neurons: Option<i64>,
    #[serde(default)]
    pub no_figures: bool,
}

fn default_raster_window() -> f64 {
    2.0
}

fn one_seed() -> u32 {
    1
}

/// Most seeds a comparison may ask for.
pub const MAX_SEEDS: u32 = 10_000;

impl Default for CompareOutput {
    fn default() -> Self {
        CompareOutput {
            raster: RasterMode::default(),
            raster_window_s: default_raster_window(),
            raster_sigma: None,
            raster_neurons: None,
            no_figures: false,
        }
    }
}

/// Silencing part of the recurrent layer during the run.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SilencingSection {
    /// Time from the start of the run (warm-up included), s.
    pub at_s: f64,
    pub fraction: f64,
    #[serde(default)]
    pub seed: u64,
}

/// Parses and validates comparison TOML (`kind`, if present, must be `comparison`);
/// references resolve against `base_dir` (None: the shipped files only).
pub fn parse_comparison(
    text: &str,
    origin: &str,
    base_dir: Option<&Path>,
) -> Result<ComparisonConfig> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| files::parse_error(origin, e))?;
    if let Some(k) = table.remove("kind") {
        if k.as_str() != Some("comparison") {
            return Err(SpindleError::invalid("kind", k, "expected \"comparison\""));
        }
    }
    ComparisonConfig::from_table(table, origin, &Files::new(base_dir.map(Path::to_path_buf)))
}

/// Reads a comparison config file.
pub fn load_comparison(path: &Path) -> Result<ComparisonConfig> {
    let text = ConfigText::read(path)?;
    let (kind, table) = text.table()?;
    if kind != Kind::Comparison {
        return Err(SpindleError::invalid(
            "kind",
            kind.name(),
            "expected \"comparison\"",
        ));
    }
    ComparisonConfig::from_table(table, &text.origin, &Files::new(text.base_dir.clone()))
}

impl ComparisonConfig {
    /// The typed config of a parsed table (without `kind`), references resolved through
    /// `files`, validated.
    pub fn from_table(table: toml::Table, origin: &str, files: &Files) -> Result<Self> {
        let mut cfg: ComparisonConfig = files::typed(table, origin)?;
        if cfg.version != COMPARISON_VERSION {
            return Err(SpindleError::invalid(
                "version",
                cfg.version,
                format!("this build reads version {COMPARISON_VERSION}"),
            ));
        }
        cfg.resolve(files)?;
        Ok(cfg)
    }

    /// Resolves the network and plant references through `files`, then validates.
    pub fn resolve(&mut self, files: &Files) -> Result<()> {
        self.network_spec = Some(resolve_network("network", &self.network, files)?);
        self.plant.resolve(files)?;
        self.recorded_files = files.recorded();
        self.validate()
    }

    /// What the points depend on: every section but the name, description and output,
    /// with the parsed plant parameters and network spec in place of their references.
    pub fn identity(&self) -> Result<serde_json::Value> {
        let mut c = self.clone();
        c.name.clear();
        c.description.clear();
        c.output = CompareOutput::default();
        c.network.clear();
        c.plant.file = None;
        let mut v = json_of(&c)?;
        v["plant"]["params"] = self.experiment_config().plant()?.params_json();
        v["network_spec"] = json_of(self.spec()?)?;
        Ok(v)
    }

    /// Checks ranges serde cannot.
    pub fn validate(&self) -> Result<()> {
        if self.sigmas.is_empty() {
            return Err(SpindleError::invalid("sigmas", "[]", "need at least one σ"));
        }
        for (i, s) in self.sigmas.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(SpindleError::invalid(
                    format!("sigmas[{i}]"),
                    s,
                    "must be finite and > 0",
                ));
            }
        }
        if let Some(ns) = &self.neurons {
            if ns.is_empty() {
                return Err(SpindleError::invalid(
                    "neurons",
                    "[]",
                    "need at least one N",
                ));
            }
            for (i, n) in ns.iter().enumerate() {
                if *n < 1 || *n > (1 << 28) {
                    return Err(SpindleError::invalid(
                        format!("neurons[{i}]"),
                        n,
                        "must be a whole number ≥ 1",
                    ));
                }
            }
        }
        if self.seeds == 0 || self.seeds > MAX_SEEDS {
            return Err(SpindleError::invalid(
                "seeds",
                self.seeds,
                format!("must be a whole number in 1..={MAX_SEEDS}"),
            ));
        }
        if let Some(d) = &self.diagnostics {
            d.validate("diagnostics")?;
        }
        let w = self.output.raster_window_s;
        if !(w.is_finite() && w >= 0.0) {
            return Err(SpindleError::invalid(
                "output.raster_window_s",
                w,
                "must be finite and ≥ 0",
            ));
        }
        if let Some(s) = &self.silencing {
            if !(0.0..=1.0).contains(&s.fraction) {
                return Err(SpindleError::invalid(
                    "silencing.fraction",
                    s.fraction,
                    "must lie in [0, 1]",
                ));
            }
            if !(s.at_s.is_finite() && s.at_s >= 0.0) {
                return Err(SpindleError::invalid(
                    "silencing.at_s",
                    s.at_s,
                    "must be finite and ≥ 0",
                ));
            }
        }
        // The balance-experiment checks of the shared sections.
        self.experiment_config().validate()
    }

    /// The equivalent balance experiment (for [`Setup`] and the LQG design).
    pub fn experiment_config(&self) -> ExperimentConfig {
        let lo = self.sigmas.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = self.sigmas.iter().cloned().fold(0.0, f64::max);
        ExperimentConfig {
            version: crate::config::CONFIG_VERSION,
            name: self.name.clone(),
            description: self.description.clone(),
            plant: self.plant.clone(),
            control: self.control.clone(),
            sim: self.sim.clone(),
            sweep: SweepSection {
                sigma_min: lo,
                sigma_max: hi.max(lo),
                per_decade: 1,
                seeds: 1,
                seed: self.seed,
            },
            output: OutputSection::default(),
            spiking: None,
            recorded_files: self.recorded_files.clone(),
        }
    }

    /// The network spec.
    pub fn spec(&self) -> Result<&NetworkSpec> {
        self.network_spec
            .as_ref()
            .ok_or_else(|| SpindleError::Usage("comparison config has no resolved network".into()))
    }

    /// Recurrent sizes to run.
    pub fn neuron_grid(&self) -> Result<Vec<usize>> {
        Ok(match &self.neurons {
            Some(ns) => ns.iter().map(|&n| n as usize).collect(),
            None => vec![self.spec()?.recurrent.neurons],
        })
    }
}

/// One (σ, N, seed) comparison.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Comparison {
    pub sigma: f64,
    pub neurons: usize,
    /// The noise seed, and its index among the config's seeds.
    pub seed: u64,
    pub seed_index: usize,
    pub fell_rate: bool,
    pub fell_spiking: bool,
    pub fall_time_s_rate: Option<f64>,
    pub fall_time_s_spiking: Option<f64>,
    /// RMSD of θ about its run mean (deg).
    pub rmsd_deg_rate: f64,
    pub rmsd_deg_spiking: f64,
    /// RMS of θ_spiking − θ_rate over the samples both recorded (deg).
    pub theta_rms_diff_deg: f64,
    /// RMS of x̂_spiking − x̂_shadow per state (rad, rad/s), the shadow being the rate
    /// estimator run on the spiking run's own (sat(u), y) (module docs).
    pub xhat_rms_error: Vec<f64>,
    /// The same in units of the stationary sd of x̂ (the network's coordinates).
    pub xhat_rms_error_normalised: Vec<f64>,
    /// RMS of u_spiking − (−K(x̂_shadow − c)) (N m): estimation and motor coding error.
    pub torque_rms_error_nm: f64,
    /// RMS of sat(u) about its mean (N m).
    pub torque_rms_nm_rate: f64,
    pub torque_rms_nm_spiking: f64,
    pub torque_max_nm_rate: f64,
    pub torque_max_nm_spiking: f64,
    pub saturated_fraction_rate: f64,
    pub saturated_fraction_spiking: f64,
    /// Fraction of the recorded period outside the critical interval (fallen time counts as
    /// outside).
    pub proportion_outside_rate: f64,
    pub proportion_outside_spiking: f64,
    /// Spikes per neuron per second after the warm-up, by layer name.
    pub rate_hz_per_layer: BTreeMap<String, f64>,
    /// Fraction of neurons that never fired after the warm-up, by layer name.
    pub silent_fraction_per_layer: BTreeMap<String, f64>,
    pub neurons_per_layer: BTreeMap<String, usize>,
    pub spikes_per_layer: BTreeMap<String, u64>,
    /// Mean CV of the ISIs of the recurrent layer (neurons with ≥ 3 ISIs).
    pub cv_isi: f64,
    pub silenced: Option<Silencing>,
    /// Wall time of the spiking run, compilation included (s; parallel runs share cores).
    pub wall_s_spiking: f64,
    /// Wall time of the rate run (s).
    pub wall_s_rate: f64,
    /// What the engine did (None if the spiking run failed).
    pub engine: Option<EngineStats>,
    pub samples: usize,
    /// Whether the spiking (or the rate) simulation failed, and why.
    #[serde(flatten)]
    pub failure: Failure,
    #[serde(skip)]
    pub raster: Option<SpikeRecorder>,
    #[serde(skip)]
    pub layer_sizes: [usize; 3],
    /// The raster point's spikes, on the row of the run it records (for the writers).
    #[serde(skip)]
    pub spikes: Option<RecordedSpikes>,
}

/// A comparison as stored in the point folder: the row with its raster window.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StoredComparison {
    pub row: Comparison,
    pub raster: Option<SpikeRecorder>,
    pub layer_sizes: [usize; 3],
}

impl Comparison {
    /// The row of a point whose simulation failed: NaN metrics (the rate half's are filled
    /// in by the caller when that half ran) and the reason.
    pub fn failed(sigma: f64, neurons: usize, seed: u64, n_state: usize, failure: Failure) -> Self {
        let nan = f64::NAN;
        Comparison {
            sigma,
            neurons,
            seed,
            seed_index: 0,
            fell_rate: false,
            fell_spiking: false,
            fall_time_s_rate: None,
            fall_time_s_spiking: None,
            rmsd_deg_rate: nan,
            rmsd_deg_spiking: nan,
            theta_rms_diff_deg: nan,
            xhat_rms_error: vec![nan; n_state],
            xhat_rms_error_normalised: vec![nan; n_state],
            torque_rms_error_nm: nan,
            torque_rms_nm_rate: nan,
            torque_rms_nm_spiking: nan,
            torque_max_nm_rate: nan,
            torque_max_nm_spiking: nan,
            saturated_fraction_rate: nan,
            saturated_fraction_spiking: nan,
            proportion_outside_rate: nan,
            proportion_outside_spiking: nan,
            rate_hz_per_layer: BTreeMap::new(),
            silent_fraction_per_layer: BTreeMap::new(),
            neurons_per_layer: BTreeMap::new(),
            spikes_per_layer: BTreeMap::new(),
            cv_isi: nan,
            silenced: None,
            wall_s_spiking: nan,
            wall_s_rate: nan,
            engine: None,
            samples: 0,
            failure,
            raster: None,
            spikes: None,
            layer_sizes: [0; 3],
        }
    }
}

/// RMS about the mean, maximum |·| and fraction at the limit of the commands of one run
/// (over all inputs for the last two; NaN if nothing was recorded).
fn torque_stats(rec: &TraceRecorder, limits: &[f64]) -> (f64, f64, f64) {
    let c = rec.command_column(0);
    if c.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let sat = (0..limits.len())
        .map(|j| stats::fraction_at_limit(&rec.command_column(j), limits[j]))
        .fold(0.0, f64::max);
    let max = (0..limits.len())
        .map(|j| stats::max_abs(&rec.command_column(j)))
        .fold(0.0, f64::max);
    (stats::rmsd_about_mean(&c), max, sat)
}

/// A spiking controller with the rate estimator run alongside on the same inputs.
struct Shadowed {
    spiking: SpikingController,
    shadow: RateController,
    shadow_x: Vec<f64>,
    shadow_u: Vec<f64>,
}

impl Controller for Shadowed {
    fn command(&self) -> &[f64] {
        self.spiking.command()
    }
    fn estimate(&self) -> &[f64] {
        self.spiking.estimate()
    }
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()> {
        self.shadow_x.extend_from_slice(self.shadow.estimate());
        self.shadow_u.extend_from_slice(self.shadow.command());
        self.shadow.update(u_sat, y)?;
        self.spiking.update(u_sat, y)
    }
}

fn layer_map<T: Copy>(
    stats: &[LayerSpikeStats],
    f: impl Fn(&LayerSpikeStats) -> T,
) -> BTreeMap<String, T> {
    stats.iter().map(|s| (s.layer.clone(), f(s))).collect()
}

/// Runs the rate reference and the spiking controller at one (σ, N) on the same noise.
#[allow(clippy::too_many_arguments)]
pub fn compare_point(
    setup: &Setup,
    design: &LqgDesign,
    spec: &NetworkSpec,
    sigma: f64,
    seed: u64,
    silencing: Option<Silencing>,
    raster_window_s: f64,
) -> Result<Comparison> {
    compare_point_with(
        setup,
        design,
        spec,
        sigma,
        seed,
        silencing,
        raster_window_s,
        None,
    )
}

/// [`compare_point`], the spiking run failing on purpose at `runaway_at_s` if given
/// ([`super::diagnostics`]). A simulation failure of the spiking run is returned as a row
/// with the rate half's numbers and the reason; one of the rate run is an error (the
/// runner records it as the point's failure).
#[allow(clippy::too_many_arguments)]
pub fn compare_point_with(
    setup: &Setup,
    design: &LqgDesign,
    spec: &NetworkSpec,
    sigma: f64,
    seed: u64,
    silencing: Option<Silencing>,
    raster_window_s: f64,
    runaway_at_s: Option<f64>,
) -> Result<Comparison> {
    let ls = &setup.loop_spec;
    let x_bar = design.equilibrium(&setup.target)?;
    let n_state = setup.lin.a.nrows();
    let inputs = setup.plant.inputs();
    let p = setup.sensing.nrows();

    let t0 = std::time::Instant::now();
    let mut rate = RateController::new(design, &setup.target, &x_bar);
    let mut rec_r = TraceRecorder::new(n_state, inputs, p);
    let mut noise = NoiseSource::new(&design.noise, seed);
    let out_r = run_closed_loop(
        &setup.plant,
        design,
        &setup.sensing,
        &mut rate,
        &mut noise,
        ls,
        x_bar.as_slice(),
        &mut rec_r,
    )?;
    let wall_s_rate = t0.elapsed().as_secs_f64();
    let limits = setup.plant.torque_limits_nm();
    let (lo, hi) = setup.limit_interval_rad;
    let period = (ls.duration_s / ls.dt_s).round() as usize;
    let limit_r = rec_r.state_column(setup.limit_joint);
    let rmsd_deg = |rec: &TraceRecorder| {
        // The plant's balance angle (CIP θ, bicycle combined-CoG lean), as in a sweep.
        if rec.is_empty() {
            f64::NAN
        } else {
            stats::rmsd_about_mean(&rec.balance_angle).to_degrees()
        }
    };
    let (tr_r, tm_r, sf_r) = torque_stats(&rec_r, &limits);

    let t0 = std::time::Instant::now();
    let net = compile_controller(design, ls.dt_s, &setup.target, spec)?;
    let x_scale = net.norm.x_scale.clone();
    let layer_sizes = net.layout.layer_sizes();
    let opts = SpikingOptions {
        stats_from_s: ls.warmup_s,
        raster_window_s: (raster_window_s > 0.0)
            .then_some((ls.warmup_s, ls.warmup_s + raster_window_s)),
        silencing,
    };
    let shadowed = Shadowed {
        spiking: SpikingController::new(net, ls.dt_s, opts)?,
        shadow: RateController::new(design, &setup.target, &x_bar),
        shadow_x: Vec::new(),
        shadow_u: Vec::new(),
    };
    let mut ctl = Injected::new(shadowed, runaway_at_s, ls.dt_s);
    let mut rec_s = TraceRecorder::new(n_state, inputs, p);
    let mut noise = NoiseSource::new(&design.noise, seed);
    let run_s = run_closed_loop(
        &setup.plant,
        design,
        &setup.sensing,
        &mut ctl,
        &mut noise,
        ls,
        x_bar.as_slice(),
        &mut rec_s,
    );
    let wall_s_spiking = t0.elapsed().as_secs_f64();
    let out_s = match run_s {
        Ok(o) => o,
        Err(e) => {
            let Some(reason) = e.simulation_failure() else {
                return Err(e);
            };
            // The rate half ran: its numbers stay beside the spiking half's failure.
            let mut row = Comparison::failed(
                sigma,
                spec.recurrent.neurons,
                seed,
                n_state,
                Failure::of(reason),
            );
            row.fell_rate = out_r.fell;
            row.fall_time_s_rate = out_r.fall_time_s;
            row.rmsd_deg_rate = rmsd_deg(&rec_r);
            row.torque_rms_nm_rate = tr_r;
            row.torque_max_nm_rate = tm_r;
            row.saturated_fraction_rate = sf_r;
            row.proportion_outside_rate =
                stats::fraction_of_period_outside(&limit_r, lo, hi, period);
            row.neurons_per_layer = LAYER_NAMES
                .iter()
                .zip(layer_sizes)
                .map(|(name, n)| (name.to_string(), n))
                .collect();
            row.silenced = silencing;
            row.wall_s_rate = wall_s_rate;
            row.wall_s_spiking = wall_s_spiking;
            row.layer_sizes = layer_sizes;
            return Ok(row);
        }
    };
    let ctl = ctl.inner;

    // Shadow values at the recorded samples: sample k (k ≥ warm-up) is taken before update k.
    let warm = (ls.warmup_s / ls.dt_s).round() as usize;
    let samples = rec_s.len();
    let mut err_sq = vec![0.0; n_state];
    let mut u_err_sq = 0.0;
    for k in 0..samples {
        let step = warm + k;
        if (step + 1) * n_state > ctl.shadow_x.len() {
            break;
        }
        for (i, e) in err_sq.iter_mut().enumerate() {
            let d = rec_s.x_hat[k * n_state + i] - ctl.shadow_x[step * n_state + i];
            *e += d * d;
        }
        for j in 0..inputs {
            let d = rec_s.u[k * inputs + j] - ctl.shadow_u[step * inputs + j];
            u_err_sq += d * d;
        }
    }
    let denom = samples.max(1) as f64;
    // A run that fell during the warm-up recorded nothing: NaN, not a perfect 0.
    let empty = samples == 0;
    let xhat_rms_error: Vec<f64> = err_sq
        .iter()
        .map(|e| if empty { f64::NAN } else { (e / denom).sqrt() })
        .collect();
    let xhat_rms_error_normalised = xhat_rms_error
        .iter()
        .zip(&x_scale)
        .map(|(e, s)| e / s)
        .collect();

    let common = rec_s.len().min(rec_r.len());
    let nan_if = |empty: bool, v: f64| if empty { f64::NAN } else { v };
    let (tr_s, tm_s, sf_s) = torque_stats(&rec_s, &limits);
    let limit_s = rec_s.state_column(setup.limit_joint);
    let layers = ctl.spiking.layer_stats();
    let recurrent_cv = layers[1].cv_isi;
    Ok(Comparison {
        sigma,
        neurons: spec.recurrent.neurons,
        seed,
        seed_index: 0,
        fell_rate: out_r.fell,
        fell_spiking: out_s.fell,
        fall_time_s_rate: out_r.fall_time_s,
        fall_time_s_spiking: out_s.fall_time_s,
        rmsd_deg_rate: rmsd_deg(&rec_r),
        rmsd_deg_spiking: rmsd_deg(&rec_s),
        theta_rms_diff_deg: nan_if(
            common == 0,
            stats::rms_difference(
                &rec_s.balance_angle[..common],
                &rec_r.balance_angle[..common],
            )
            .to_degrees(),
        ),
        xhat_rms_error,
        xhat_rms_error_normalised,
        torque_rms_error_nm: nan_if(empty, (u_err_sq / (denom * inputs as f64)).sqrt()),
        torque_rms_nm_rate: tr_r,
        torque_rms_nm_spiking: tr_s,
        torque_max_nm_rate: tm_r,
        torque_max_nm_spiking: tm_s,
        saturated_fraction_rate: sf_r,
        saturated_fraction_spiking: sf_s,
        proportion_outside_rate: stats::fraction_of_period_outside(&limit_r, lo, hi, period),
        proportion_outside_spiking: stats::fraction_of_period_outside(&limit_s, lo, hi, period),
        rate_hz_per_layer: layer_map(&layers, |s| s.rate_hz),
        silent_fraction_per_layer: layer_map(&layers, |s| s.silent_fraction),
        neurons_per_layer: layer_map(&layers, |s| s.neurons),
        spikes_per_layer: layer_map(&layers, |s| s.spikes),
        cv_isi: recurrent_cv,
        silenced: silencing,
        wall_s_spiking,
        wall_s_rate,
        engine: Some(ctl.spiking.engine_stats()),
        samples,
        failure: Failure::default(),
        raster: Some(ctl.spiking.raster().clone()),
        layer_sizes,
        spikes: None,
    })
}

/// What every point of a comparison shares.
pub struct ComparisonPrep {
    setup: Setup,
    designs: Vec<LqgDesign>,
    neurons: Vec<usize>,
    spec: NetworkSpec,
    /// The raster point (appended last): its plan and the (σ index, N index) it records.
    raster: Option<(RasterPlan, usize, usize)>,
}

impl ComparisonConfig {
    /// The raster's plan and run (σ index, N index), or None (module docs).
    pub fn raster_choice(&self) -> Result<Option<(RasterPlan, usize, usize)>> {
        let o = &self.output;
        let Some(plan) = RasterPlan::new(
            o.raster,
            o.raster_window_s,
            self.sim.duration_s,
            self.control.dt_s,
        ) else {
            return Ok(None);
        };
        let want_sigma = o.raster_sigma.unwrap_or_else(|| {
            self.sigmas
                .iter()
                .cloned()
                .filter(|s| *s <= 1e-2 * (1.0 + 1e-9))
                .fold(self.sigmas[0], f64::max)
        });
        let i_sigma = stats::nearest_by(&self.sigmas, |s| s.ln(), want_sigma.ln());
        let ns = self.neuron_grid()?;
        let want_n = o
            .raster_neurons
            .map(|n| n as f64)
            .unwrap_or_else(|| ns.iter().copied().max().unwrap_or(1) as f64);
        let i_n = stats::nearest_by(&ns, |n| *n as f64, want_n);
        Ok(Some((plan, i_sigma, i_n)))
    }
}

fn point_key(i: usize, j: usize, r: usize) -> String {
    format!("cmp_s{i:03}_n{j:03}_r{r:03}")
}

impl ComparisonPrep {
    /// Points of the (σ, N, seed) grid; the raster point, if any, is the next index.
    fn grid(&self, cfg: &ComparisonConfig) -> usize {
        cfg.sigmas.len() * self.neurons.len() * cfg.seeds as usize
    }

    /// (σ index, N index, seed index) of point `k` (σ major, seed minor).
    fn at(&self, cfg: &ComparisonConfig, k: usize) -> (usize, usize, usize) {
        let seeds = cfg.seeds as usize;
        let per_sigma = self.neurons.len() * seeds;
        (k / per_sigma, (k % per_sigma) / seeds, k % seeds)
    }
}

impl Experiment for ComparisonConfig {
    type Point = WithSpikes<StoredComparison>;
    type Prepared = ComparisonPrep;
    type Output = Vec<Comparison>;

    fn kind(&self) -> Kind {
        Kind::Comparison
    }
    fn name(&self) -> &str {
        &self.name
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn identity(&self) -> Result<serde_json::Value> {
        ComparisonConfig::identity(self)
    }
    fn replay(&self) -> Result<Replay> {
        replay_of(Kind::Comparison, self, &self.recorded_files)
    }
    fn config_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }

    fn prepare(&self) -> Result<ComparisonPrep> {
        let exp = self.experiment_config();
        let setup = Setup::new(&exp)?;
        let designs = self
            .sigmas
            .iter()
            .map(|&s| setup.design(&exp, s))
            .collect::<Result<_>>()?;
        Ok(ComparisonPrep {
            setup,
            designs,
            neurons: self.neuron_grid()?,
            spec: self.spec()?.clone(),
            raster: self.raster_choice()?,
        })
    }

    fn points(&self, prep: &ComparisonPrep) -> Vec<PointSpec> {
        let sim_s = self.sim.warmup_s + self.sim.duration_s;
        let mut v = Vec::new();
        for i in 0..self.sigmas.len() {
            for (j, &n) in prep.neurons.iter().enumerate() {
                let mut spec = prep.spec.clone();
                spec.set_recurrent_neurons(n);
                let cost_s = sim_s * super::spiking_half::cost_per_sim_s(&spec, &self.plant.kind);
                for r in 0..self.seeds {
                    v.push(PointSpec {
                        key: point_key(i, j, r as usize),
                        cost_s,
                    });
                }
            }
        }
        if let Some((plan, i, j)) = prep.raster {
            let mut spec = prep.spec.clone();
            spec.set_recurrent_neurons(prep.neurons[j]);
            v.push(PointSpec {
                key: plan.key(&point_key(i, j, 0)),
                cost_s: plan.sim_s(self.sim.warmup_s, self.control.dt_s)
                    * super::spiking_half::cost_per_sim_s(&spec, &self.plant.kind),
            });
        }
        v
    }

    fn compute(&self, prep: &ComparisonPrep, k: usize) -> Result<WithSpikes<StoredComparison>> {
        let raster = prep.raster.filter(|_| k == prep.grid(self));
        let (i, j, r) = match raster {
            Some((_, i, j)) => (i, j, 0),
            None => prep.at(self, k),
        };
        let mut spec = prep.spec.clone();
        spec.set_recurrent_neurons(prep.neurons[j]);
        let silencing = self.silencing.as_ref().map(|s| Silencing {
            at_s: s.at_s,
            fraction: s.fraction,
            seed: s.seed,
        });
        if let Some((plan, i, j)) = raster {
            let run = RasterRun {
                setup: &prep.setup,
                design: &prep.designs[i],
                spec: &spec,
                noise_seed: noise_seed(self.seed, 0),
                silencing,
                of: &point_key(i, j, 0),
            };
            return Ok(WithSpikes::Spikes(Box::new(super::raster::record(
                &run, plan,
            )?)));
        }
        // The raster is the raster point's; the runs themselves store none.
        let sigma = self.sigmas[i];
        let mut row = compare_point_with(
            &prep.setup,
            &prep.designs[i],
            &spec,
            sigma,
            noise_seed(self.seed, r),
            silencing,
            0.0,
            Diagnostics::runaway_at_s(self.diagnostics.as_ref(), sigma),
        )?;
        row.seed_index = r;
        Ok(WithSpikes::Point(StoredComparison {
            raster: row.raster.take().filter(|r| r.total() > 0),
            layer_sizes: row.layer_sizes,
            row,
        }))
    }

    fn failed(
        &self,
        prep: &ComparisonPrep,
        k: usize,
        failure: Failure,
    ) -> WithSpikes<StoredComparison> {
        if let Some((plan, i, j)) = prep.raster.filter(|_| k == prep.grid(self)) {
            let of = point_key(i, j, 0);
            return WithSpikes::Spikes(Box::new(RecordedSpikes::failed(plan, &of, failure)));
        }
        let (i, j, r) = prep.at(self, k);
        let n_state = prep.setup.lin.a.nrows();
        let mut row = Comparison::failed(
            self.sigmas[i],
            prep.neurons[j],
            noise_seed(self.seed, r),
            n_state,
            failure,
        );
        row.seed_index = r;
        WithSpikes::Point(StoredComparison {
            row,
            raster: None,
            layer_sizes: [0; 3],
        })
    }

    fn failure_of<'p>(&self, point: &'p WithSpikes<StoredComparison>) -> &'p Failure {
        point.failure(|p| &p.row.failure)
    }

    fn summarise(
        &self,
        prep: &ComparisonPrep,
        points: Vec<WithSpikes<StoredComparison>>,
        _: usize,
    ) -> Result<Vec<Comparison>> {
        let (points, spikes) = super::raster::split(points, prep.raster.is_some())?;
        let mut rows: Vec<Comparison> = points
            .into_iter()
            .map(|p| {
                let mut row = p.row;
                // Points stored before the raster point existed kept a window each.
                row.raster = None;
                row.layer_sizes = p.layer_sizes;
                row
            })
            .collect();
        if let (Some((_, i, j)), Some(s)) = (prep.raster, spikes) {
            // The raster reruns seed index 0 of its (σ, N).
            let row = &mut rows[(i * prep.neurons.len() + j) * self.seeds as usize];
            row.raster = Some(s.spikes.clone());
            row.spikes = Some(s);
        }
        Ok(rows)
    }

    fn write(&self, _: &ComparisonPrep, rows: &Vec<Comparison>, stage: &mut Stage) -> Result<()> {
        write_folder(stage, self, rows)
    }
}

/// Runs every (σ, N, seed) of the config (in parallel on the current rayon pool, results in
/// grid order: σ major, seed minor) and, if `out` is given, writes the run folder there
/// (`comparison.json`, `comparison.csv`, the raster `.npy` files and `raster.json`, figures).
pub fn run_comparison(cfg: &ComparisonConfig, out: Option<&Path>) -> Result<Vec<Comparison>> {
    let opts = RunOptions {
        threads: Some(rayon::current_num_threads()),
        ..Default::default()
    };
    runner::run_experiment(cfg, out, &opts)?
        .output
        .ok_or_else(|| SpindleError::Usage("comparison incomplete".into()))
}

fn write_folder(stage: &mut Stage, cfg: &ComparisonConfig, results: &[Comparison]) -> Result<()> {
    stage.json("comparison.json", results)?;
    let mut csv = String::from(
        "sigma,neurons,fell_rate,fell_spiking,rmsd_deg_rate,rmsd_deg_spiking,theta_rms_diff_deg,\
         xhat_rms_error_theta,xhat_rms_error_omega,torque_rms_error_nm,torque_max_nm_rate,\
         torque_max_nm_spiking,rate_hz_afferent,rate_hz_recurrent,rate_hz_motor,cv_isi,wall_s_spiking,\
         seed_index,failed,failure\n",
    );
    for r in results {
        let lr = |k: &str| r.rate_hz_per_layer.get(k).copied().unwrap_or(f64::NAN);
        // New columns go last, so the earlier ones keep their places.
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.sigma,
            r.neurons,
            r.fell_rate,
            r.fell_spiking,
            r.rmsd_deg_rate,
            r.rmsd_deg_spiking,
            r.theta_rms_diff_deg,
            r.xhat_rms_error.first().copied().unwrap_or(f64::NAN),
            r.xhat_rms_error.get(1).copied().unwrap_or(f64::NAN),
            r.torque_rms_error_nm,
            r.torque_max_nm_rate,
            r.torque_max_nm_spiking,
            lr("afferent"),
            lr("recurrent"),
            lr("motor"),
            r.cv_isi,
            r.wall_s_spiking,
            r.seed_index,
            r.failure.csv()
        ));
    }
    stage.text("comparison.csv", &csv)?;
    stage.json("network.json", cfg.spec()?)?;

    // The raster of one run: the raster point's spikes, on that run's row.
    let Some((run, rec)) = results
        .iter()
        .find_map(|r| r.spikes.as_ref().map(|s| (r, s)))
    else {
        return Ok(());
    };
    let raster = &rec.spikes;
    let count = raster.times_s().len() as u64;
    let dir = stage.dir().to_path_buf();
    write_npy(&dir.join("raster_times_s.npy"), &[count], raster.times_s())?;
    stage.push_array(
        "raster_times_s.npy",
        "<f8",
        &[count],
        "spike times of the raster run (s from the start of the run)",
    );
    write_npy(&dir.join("raster_neurons.npy"), &[count], raster.neurons())?;
    stage.push_array(
        "raster_neurons.npy",
        "<u4",
        &[count],
        "global neuron index of each spike (raster.json gives each layer's first index)",
    );
    write_npy(
        &dir.join("raster_layers.npy"),
        &[count],
        raster.populations(),
    )?;
    stage.push_array(
        "raster_layers.npy",
        "|u1",
        &[count],
        "layer of each spike: 0 afferent, 1 recurrent, 2 motor",
    );
    // The same spikes in the standard spike file (crate::export::spikes).
    super::raster::write_spike_file(stage, rec)?;
    let run_meta = serde_json::json!({
        "sigma": run.sigma,
        "recurrent_neurons": run.neurons,
        "seed": run.seed,
    });
    let mut meta = super::raster::meta(rec, cfg.output.raster_window_s, run_meta);
    let extra = serde_json::json!({
        "sigma": run.sigma,
        "recurrent_neurons": run.neurons,
        "seed": run.seed,
        "window_s": [rec.t_start_s, rec.t_stop_s],
        "files": {
            "times": "raster_times_s.npy (f64, s from the start of the run)",
            "neurons": "raster_neurons.npy (u32, global index; layer l holds [first_neuron, first_neuron + neurons))",
            "layers": "raster_layers.npy (u8, 0 afferent, 1 recurrent, 2 motor)",
            "spike_file": crate::export::spikes::SPIKES_FILE,
        },
    });
    if let (Some(m), serde_json::Value::Object(e)) = (meta.as_object_mut(), extra) {
        m.extend(e);
    }
    stage.json("raster.json", &meta)?;
    // A failed run has no raster to draw (its tables say why).
    if !cfg.output.no_figures && !run.failure.failed {
        raster_figure(&dir, run, raster)?;
        stage.record_figure("raster");
    }
    Ok(())
}

fn raster_figure(dir: &Path, run: &Comparison, raster: &SpikeRecorder) -> Result<()> {
    let mut panels = Vec::new();
    let mut offset = 0usize;
    for (l, (&size, name)) in run.layer_sizes.iter().zip(LAYER_NAMES).enumerate() {
        let (x, y): (Vec<f64>, Vec<f64>) = raster
            .times_s()
            .iter()
            .zip(raster.neurons())
            .zip(raster.populations())
            .filter(|(_, &p)| p as usize == l)
            .map(|((&t, &i), _)| (t, (i as usize - offset) as f64))
            .unzip();
        offset += size;
        let mut panel = Panel::new(
            format!(
                "{} layer ({} neurons, {:.1} Hz/neuron)",
                name,
                size,
                run.rate_hz_per_layer.get(name).copied().unwrap_or(f64::NAN)
            ),
            "time (s)",
            "neuron",
        );
        panel.legend = Legend::Hidden;
        panel.y_range = Some((-0.5, size as f64 - 0.5));
        if x.is_empty() {
            // An empty layer still gets its axes: one invisible point would be misleading.
            panel.x_range = Some((0.0, 1.0));
        } else {
            panel
                .series
                .push(Series::new("", x, y).style(Style::Raster).color(l));
        }
        panels.push(panel);
    }
    let fig = Figure {
        panels,
        columns: 1,
        width_px: 1000,
        height_px: 900,
    };
    save(&fig, &dir.join("raster"))?;
    Ok(())
}

/// Convenience for tests and the CLI: a design and setup for one σ of a comparison config.
pub fn setup_for(cfg: &ComparisonConfig, sigma: f64) -> Result<(Setup, LqgDesign, DVector<f64>)> {
    let exp = cfg.experiment_config();
    let setup = Setup::new(&exp)?;
    let design = setup.design(&exp, sigma)?;
    let target = setup.target.clone();
    Ok((setup, design, target))
}

/// The human-readable summary the CLI prints.
pub fn summary_text(cfg: &ComparisonConfig, rows: &[Comparison], out: &str) -> String {
    let (name, plant) = (&cfg.name, &cfg.plant.kind);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{name} — spiking (SCN) vs rate (LQG) controller, {}, same noise",
        plant.to_uppercase()
    );
    s.push('\n');
    let _ = writeln!(
        s,
        "{:>9}  {:>6}  {:>4}  {:>10}  {:>10}  {:>10}  {:>12}  {:>9}  {:>25}  {:>5}",
        "sigma",
        "N",
        "seed",
        "RMSD rate",
        "RMSD spike",
        "dtheta rms",
        "xhat err (θ)",
        "fell r/s",
        "rate Hz aff/rec/mot",
        "CV"
    );
    for r in rows {
        let hz = |layer: &str| r.rate_hz_per_layer.get(layer).copied().unwrap_or(f64::NAN);
        let _ = writeln!(s,
            "{:>9.2e}  {:>6}  {:>4}  {:>8.4}°  {:>8.4}°  {:>8.4}°  {:>9.2e} rad  {:>4}/{:<4}  {:>7.1}/{:>7.1}/{:>7.1}  {:>5.2}",
            r.sigma,
            r.neurons,
            r.seed_index,
            r.rmsd_deg_rate,
            r.rmsd_deg_spiking,
            r.theta_rms_diff_deg,
            r.xhat_rms_error.first().copied().unwrap_or(f64::NAN),
            if r.fell_rate { "yes" } else { "no" },
            match (r.failure.failed, r.fell_spiking) {
                (true, _) => "FAIL",
                (false, true) => "yes",
                (false, false) => "no",
            },
            hz("afferent"),
            hz("recurrent"),
            hz("motor"),
            r.cv_isi
        );
    }
    s.push('\n');
    let _ = writeln!(
        s,
        "outputs: {} (comparison.json, raster .npy, figures)",
        out
    );
    s
}
