//! Network-size scaling study: the spiking controller beside the rate reference on the same
//! noise, for recurrent sizes N on a log grid, several seeds per N, under each resolution rule
//! (‖Γ_i‖ fixed, or ∝ 1/N with pools grown in proportion).
//!
//! Per point it records what [`compare_point`] measures (RMS θ difference to the rate run,
//! x̂ error against the shadow estimator, spikes per neuron per second per layer, CV of the
//! recurrent ISIs, wall time) plus the run's peak heap growth ([`super::study`] explains the
//! meter), and fits log–log slopes with 95 % confidence intervals over N. Points are stored as
//! they finish in `<out>/points/`, so an interrupted study resumes.
//!
//! Config (`experiments/scaling_cip.toml`, `version = 1`, strict):
//!
//! ```toml
//! version = 1
//! study = "scaling"
//! name = "scaling_cip"
//! network = "../networks/default.toml"   # the base spec; each rule overrides its resolutions
//! sigma = 1e-2
//! seed = 1
//! neurons = [10, 100, 1000]
//! seeds = [4, 4, 2]          # per N (or one value for every N)
//! fit_ranges = [[10, 1000]]  # each [N_min, N_max] gets its own fits (default: all N)
//! [[rules]]
//! scaling = "inverse_n"      # or "fixed"
//! recurrent_resolution = 10.0
//! afferent_resolution = 7.5
//! motor_resolution = 5.0
//! pools_per_recurrent = 0.25 # pool units per sign per recurrent neuron; 0: the spec's sizes
//! [plant] / [control] / [sim]  # as in a comparison
//! [output]
//! raster = "window"          # or "all" or "none" (super::raster)
//! raster_window_s = 2.0
//! raster_rule = "inverse_n"  # the raster run: rule label (default: the first rule),
//! raster_neurons = 100       # N (nearest of the rule's grid; default: its median N),
//! raster_seed = 0            # seed index (default 0)
//! ```
//!
//! The raster (`spikes.npz`, `raster.json`) is of one (rule, N, seed) run, recorded by a point
//! of its own ([`super::raster`]), so the run's own wall time and heap are measured without
//! stored spikes. The default N is the median of the grid rather than the largest, which can
//! cost hours and fill the file.

use super::compare::{compare_point, ComparisonConfig};
use super::mix_seed;
use super::raster::{RasterChoice, RasterMode, RasterPlan, RasterRun, RecordedSpikes, WithSpikes};
use super::run_folder::Stage;
use super::runner::{Experiment, Failure, PointSpec};
use super::study::{
    load_study, parse_study, peak_heap_growth, resolved, run_study, study_experiment,
    study_identity, write_array, write_tally, Shared, Study, StudyPrep,
};
use super::sweep::Setup;
use crate::analysis::fit::{fit_loglog, LogLogFit};
use crate::analysis::stats;
use crate::config::{replay_of, ControlSection, Kind, PlantSection, Replay, SimSection};
use crate::error::{Result, SpindleError};
use crate::export::figures::{save, Figure, Legend, Panel, Series, Style};
use crate::network::spec::{NetworkSpec, Scaling};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The scaling config format this build reads.
pub const SCALING_VERSION: u32 = 1;

/// A scaling study config.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScalingConfig {
    pub version: u32,
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Base network spec (path relative to this file, or a shipped name).
    pub network: String,
    pub sigma: f64,
    /// Base seed: seed index j uses noise stream mix_seed(seed, 0, j) and decoder directions
    /// mix_seed(spec seed, 1, j), the same for every N and rule.
    pub seed: u64,
    /// Recurrent sizes.
    pub neurons: Vec<i64>,
    /// Seeds per N: one value for all, or one per entry of `neurons`.
    pub seeds: Vec<i64>,
    /// N ranges [min, max] of the log–log fits: every rule and quantity is fitted once per
    /// range (default: one range holding every N). Fits only; changing them reuses the points.
    #[serde(default = "all_n")]
    pub fit_ranges: Vec<[i64; 2]>,
    pub rules: Vec<RuleSection>,
    pub plant: PlantSection,
    pub control: ControlSection,
    pub sim: SimSection,
    #[serde(default)]
    pub output: StudyOutput,
    #[serde(skip)]
    pub base: Option<ComparisonConfig>,
}

fn all_n() -> Vec<[i64; 2]> {
    vec![[1, 1 << 28]]
}

/// One resolution rule.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleSection {
    pub scaling: Scaling,
    /// Label in tables, fits and figures (default: `fixed` or `inverse_n`); needed when two
    /// rules share a scaling.
    #[serde(default)]
    pub name: Option<String>,
    /// ‖Γ_i‖ (fixed) or ‖Γ_i‖·N (inverse_n), in units of the stationary spread of x̂.
    pub recurrent_resolution: f64,
    /// Afferent decoder (fixed) or decoder × units per sign (inverse_n).
    pub afferent_resolution: f64,
    pub motor_resolution: f64,
    /// Pool units per sign per recurrent neuron (at least 1); 0 keeps the spec's pool sizes.
    #[serde(default)]
    pub pools_per_recurrent: f64,
    /// Pool units per sign never exceed this (default: no cap). Beyond the cap the pools'
    /// decoders stop shrinking, so their coding error stops falling.
    #[serde(default)]
    pub pools_max_per_sign: Option<i64>,
    /// This rule runs only the N of the grid up to this (default: all); for a rule whose
    /// largest networks cost too much wall time.
    #[serde(default)]
    pub max_neurons: Option<i64>,
}

/// What to write.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyOutput {
    #[serde(default)]
    pub no_figures: bool,
    /// "window" (default), "all" or "none" ([`super::raster`]).
    #[serde(default)]
    pub raster: RasterMode,
    #[serde(default = "super::raster::default_window_s")]
    pub raster_window_s: f64,
    /// Label of the raster run's rule (default: the first rule).
    #[serde(default)]
    pub raster_rule: Option<String>,
    /// N of the raster run (nearest of the rule's grid; default: its median).
    #[serde(default)]
    pub raster_neurons: Option<i64>,
    /// Seed index of the raster run (default 0).
    #[serde(default)]
    pub raster_seed: Option<i64>,
}

impl Default for StudyOutput {
    fn default() -> Self {
        StudyOutput {
            no_figures: false,
            raster: RasterMode::default(),
            raster_window_s: super::raster::default_window_s(),
            raster_rule: None,
            raster_neurons: None,
            raster_seed: None,
        }
    }
}

impl RuleSection {
    /// Short label: the rule's `name`, else `fixed` or `inverse_n`.
    pub fn label(&self) -> &str {
        self.name.as_deref().unwrap_or(match self.scaling {
            Scaling::Fixed => "fixed",
            Scaling::InverseN => "inverse_n",
        })
    }
}

/// Parses and validates scaling TOML; paths resolve against `base_dir`.
pub fn parse_scaling(text: &str, origin: &str, base_dir: Option<&Path>) -> Result<ScalingConfig> {
    parse_study(text, origin, base_dir)
}

/// Reads a scaling config file.
pub fn load_scaling(path: &Path) -> Result<ScalingConfig> {
    load_study(path)
}

impl Study for ScalingConfig {
    const KIND: Kind = Kind::Scaling;
    const VERSION: u32 = SCALING_VERSION;
    fn shared(&self) -> Shared<'_> {
        Shared {
            version: self.version,
            name: &self.name,
            description: &self.description,
            network: &self.network,
            sigma: self.sigma,
            seed: self.seed,
            plant: &self.plant,
            control: &self.control,
            sim: &self.sim,
        }
    }
    fn set_base(&mut self, base: ComparisonConfig) {
        self.base = Some(base);
    }
    fn validate(&self) -> Result<()> {
        ScalingConfig::validate(self)
    }
}

impl ScalingConfig {
    /// Checks what serde cannot (the shared sections were checked by the comparison rules).
    pub fn validate(&self) -> Result<()> {
        if self.neurons.is_empty() {
            return Err(SpindleError::invalid(
                "neurons",
                "[]",
                "need at least one N",
            ));
        }
        for (i, n) in self.neurons.iter().enumerate() {
            if *n < 1 || *n > (1 << 28) {
                return Err(SpindleError::invalid(
                    format!("neurons[{i}]"),
                    n,
                    "must be a whole number ≥ 1",
                ));
            }
        }
        if self.seeds.len() != 1 && self.seeds.len() != self.neurons.len() {
            return Err(SpindleError::invalid(
                "seeds",
                format!("{} values", self.seeds.len()),
                format!(
                    "give one value for every N or one per N ({} values)",
                    self.neurons.len()
                ),
            ));
        }
        for (i, s) in self.seeds.iter().enumerate() {
            if *s < 1 || *s > 10_000 {
                return Err(SpindleError::invalid(
                    format!("seeds[{i}]"),
                    s,
                    "must be a whole number in [1, 10000]",
                ));
            }
        }
        if self.fit_ranges.is_empty() {
            return Err(SpindleError::invalid(
                "fit_ranges",
                "[]",
                "need at least one range",
            ));
        }
        for (i, [lo, hi]) in self.fit_ranges.iter().enumerate() {
            if *lo < 1 || hi < lo {
                return Err(SpindleError::invalid(
                    format!("fit_ranges[{i}]"),
                    format!("[{lo}, {hi}]"),
                    "needs 1 ≤ N_min ≤ N_max",
                ));
            }
        }
        if self.rules.is_empty() {
            return Err(SpindleError::invalid(
                "rules",
                "[]",
                "need at least one rule",
            ));
        }
        for (i, r) in self.rules.iter().enumerate() {
            let label = r.label();
            let plain = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
            if label.is_empty() || !label.chars().all(plain) {
                return Err(SpindleError::invalid(
                    format!("rules[{i}].name"),
                    label,
                    "must be non-empty letters, digits, '_' or '-'",
                ));
            }
            if self.rules[..i].iter().any(|o| o.label() == label) {
                return Err(SpindleError::invalid(
                    format!("rules[{i}].name"),
                    label,
                    "another rule has this label: give each rule its own name",
                ));
            }
            for (name, v) in [
                ("recurrent_resolution", r.recurrent_resolution),
                ("afferent_resolution", r.afferent_resolution),
                ("motor_resolution", r.motor_resolution),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(SpindleError::invalid(
                        format!("rules[{i}].{name}"),
                        v,
                        "must be finite and > 0",
                    ));
                }
            }
            for (name, v) in [
                ("pools_max_per_sign", r.pools_max_per_sign),
                ("max_neurons", r.max_neurons),
            ] {
                if let Some(v) = v {
                    if v < 1 {
                        return Err(SpindleError::invalid(
                            format!("rules[{i}].{name}"),
                            v,
                            "must be a whole number ≥ 1",
                        ));
                    }
                }
            }
            let p = r.pools_per_recurrent;
            if !(p.is_finite() && p >= 0.0) {
                return Err(SpindleError::invalid(
                    format!("rules[{i}].pools_per_recurrent"),
                    p,
                    "must be finite and ≥ 0",
                ));
            }
        }
        // Every spec of the grid must be valid before anything runs.
        for r in 0..self.rules.len() {
            for &n in &self.neurons {
                self.spec_for(r, n as usize, 0)?.validate()?;
            }
        }
        self.raster_choice().map(|_| ())
    }

    /// The raster's plan and (rule, N index, seed index), or None (module docs).
    pub fn raster_choice(&self) -> Result<RasterChoice<(usize, usize, usize)>> {
        let o = &self.output;
        super::raster::check_window("output.raster_window_s", o.raster_window_s)?;
        let r = match &o.raster_rule {
            None => 0,
            Some(label) => self
                .rules
                .iter()
                .position(|rule| rule.label() == label)
                .ok_or_else(|| {
                    SpindleError::invalid(
                        "output.raster_rule",
                        label,
                        format!(
                            "names no rule; the rules are {}",
                            self.rules
                                .iter()
                                .map(|r| r.label())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    )
                })?,
        };
        let max = self.rules[r].max_neurons.unwrap_or(i64::MAX);
        let mut run: Vec<usize> = (0..self.neurons.len())
            .filter(|&i| self.neurons[i] <= max)
            .collect();
        if run.is_empty() {
            return Err(SpindleError::invalid(
                "output.raster_rule",
                self.rules[r].label(),
                "this rule runs no N of the grid (max_neurons)",
            ));
        }
        run.sort_by_key(|&i| self.neurons[i]);
        let i = match o.raster_neurons {
            None => run[(run.len() - 1) / 2],
            Some(n) if n >= 1 => {
                let ns: Vec<f64> = run.iter().map(|&i| self.neurons[i] as f64).collect();
                run[super::raster::nearest_log(&ns, n as f64)]
            }
            Some(n) => {
                return Err(SpindleError::invalid(
                    "output.raster_neurons",
                    n,
                    "must be a whole number ≥ 1",
                ))
            }
        };
        let seeds = self.seeds_at(i);
        let j = o.raster_seed.unwrap_or(0);
        if j < 0 || j as usize >= seeds {
            return Err(SpindleError::invalid(
                "output.raster_seed",
                j,
                format!("N = {} runs seed indices 0..{seeds}", self.neurons[i]),
            ));
        }
        Ok(RasterPlan::new(
            o.raster,
            o.raster_window_s,
            self.sim.duration_s,
            self.control.dt_s,
        )
        .map(|plan| (plan, (r, i, j as usize))))
    }

    /// The balance-experiment view of the shared sections (plant file and network as
    /// resolved at parse time; control and sim as they are now, so edits after parsing count).
    pub fn experiment(&self) -> Result<crate::config::ExperimentConfig> {
        study_experiment(self.base()?, &self.control, &self.sim)
    }

    fn base(&self) -> Result<&ComparisonConfig> {
        resolved(&self.base, "scaling")
    }

    /// Seeds at N index `i`.
    pub fn seeds_at(&self, i: usize) -> usize {
        let s = if self.seeds.len() == 1 {
            self.seeds[0]
        } else {
            self.seeds[i]
        };
        s.max(1) as usize
    }

    /// The network of rule `r` at N recurrent neurons and seed index `j`.
    pub fn spec_for(&self, r: usize, n: usize, j: usize) -> Result<NetworkSpec> {
        let rule = &self.rules[r];
        let mut spec = self.base()?.spec()?.clone();
        spec.scaling = rule.scaling;
        spec.set_recurrent_neurons(n);
        spec.recurrent.resolution = rule.recurrent_resolution;
        spec.afferent.resolution = rule.afferent_resolution;
        spec.motor.resolution = rule.motor_resolution;
        if rule.pools_per_recurrent > 0.0 {
            let cap = rule.pools_max_per_sign.map_or(usize::MAX, |c| c as usize);
            let per_sign = ((n as f64 * rule.pools_per_recurrent).round() as usize).clamp(1, cap);
            spec.afferent.neurons_per_sign = per_sign;
            spec.motor.neurons_per_sign = per_sign;
        }
        spec.seed = mix_seed(spec.seed, 1, j as u64);
        Ok(spec)
    }

    /// The noise seed of seed index `j`.
    pub fn noise_seed(&self, j: usize) -> u64 {
        mix_seed(self.seed, 0, j as u64)
    }

    /// Every point (rule, N index, seed index), rule major.
    pub fn points(&self) -> Vec<(usize, usize, usize)> {
        let mut v = Vec::new();
        for (r, rule) in self.rules.iter().enumerate() {
            let max = rule.max_neurons.unwrap_or(i64::MAX);
            for i in (0..self.neurons.len()).filter(|&i| self.neurons[i] <= max) {
                for j in 0..self.seeds_at(i) {
                    v.push((r, i, j));
                }
            }
        }
        v
    }

    /// What the points depend on (see [`study_identity`]): the fits' ranges, the output
    /// options, the name and the description are left out.
    pub fn identity(&self) -> Result<serde_json::Value> {
        study_identity(self, self.base()?, |c| {
            c.output = StudyOutput::default();
            c.fit_ranges = all_n();
        })
    }
}

fn point_key((r, i, j): (usize, usize, usize)) -> String {
    format!("r{r}_n{i:02}_s{j:03}")
}

/// One finished (rule, N, seed) point.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScalingPoint {
    pub rule: usize,
    pub scaling: String,
    pub neurons: usize,
    pub seed_index: usize,
    /// The noise seed (decimal text: TOML integers stop at 2⁶³).
    pub seed: String,
    pub afferent_per_sign: usize,
    pub motor_per_sign: usize,
    pub recurrent_decoder_norm: f64,
    pub fell_rate: bool,
    pub fell_spiking: bool,
    /// RMS of θ_spiking − θ_rate over the common samples (deg).
    pub theta_rms_diff_deg: f64,
    pub rmsd_deg_rate: f64,
    pub rmsd_deg_spiking: f64,
    /// RMS over states of the normalised x̂ error (units of the stationary sd of x̂).
    pub xhat_error_norm: f64,
    /// x̂ error of the first state (rad).
    pub xhat_error_first: f64,
    pub torque_rms_error_nm: f64,
    pub rate_hz_afferent: f64,
    pub rate_hz_recurrent: f64,
    pub rate_hz_motor: f64,
    pub spikes_total: u64,
    pub cv_isi: f64,
    /// Wall time of the spiking run (compilation included) per simulated second (s/s).
    pub wall_per_sim_s: f64,
    pub wall_s_spiking: f64,
    pub wall_s_rate: f64,
    /// Peak heap growth of the point (MB = 1e6 bytes; NaN if the meter is not installed).
    pub heap_peak_mb: f64,
    /// Whether a simulation failed (then the run counts in no mean and no fit).
    #[serde(flatten)]
    pub failure: Failure,
}

impl ScalingPoint {
    /// The point (rule, N, seed) whose simulation failed: NaN metrics and the reason.
    fn failed(cfg: &ScalingConfig, (r, i, j): (usize, usize, usize), failure: Failure) -> Self {
        let n = cfg.neurons[i] as usize;
        let spec = cfg.spec_for(r, n, j).ok();
        let nan = f64::NAN;
        ScalingPoint {
            rule: r,
            scaling: cfg.rules[r].label().to_string(),
            neurons: n,
            seed_index: j,
            seed: cfg.noise_seed(j).to_string(),
            afferent_per_sign: spec.as_ref().map_or(0, |s| s.afferent.neurons_per_sign),
            motor_per_sign: spec.as_ref().map_or(0, |s| s.motor.neurons_per_sign),
            recurrent_decoder_norm: spec.as_ref().map_or(nan, |s| s.recurrent_decoder_norm()),
            fell_rate: false,
            fell_spiking: false,
            theta_rms_diff_deg: nan,
            rmsd_deg_rate: nan,
            rmsd_deg_spiking: nan,
            xhat_error_norm: nan,
            xhat_error_first: nan,
            torque_rms_error_nm: nan,
            rate_hz_afferent: nan,
            rate_hz_recurrent: nan,
            rate_hz_motor: nan,
            spikes_total: 0,
            cv_isi: nan,
            wall_per_sim_s: nan,
            wall_s_spiking: nan,
            wall_s_rate: nan,
            heap_peak_mb: nan,
            failure,
        }
    }
}

fn run_point(
    cfg: &ScalingConfig,
    setup: &Setup,
    design: &crate::control::lqg::LqgDesign,
    (r, i, j): (usize, usize, usize),
) -> Result<ScalingPoint> {
    let n = cfg.neurons[i] as usize;
    let spec = cfg.spec_for(r, n, j)?;
    let seed = cfg.noise_seed(j);
    let (c, heap) =
        peak_heap_growth(|| compare_point(setup, design, &spec, cfg.sigma, seed, None, 0.0));
    let c = c?;
    let sim_s = cfg.sim.warmup_s + cfg.sim.duration_s;
    let hz = |k: &str| c.rate_hz_per_layer.get(k).copied().unwrap_or(f64::NAN);
    let e = &c.xhat_rms_error_normalised;
    let xhat_error_norm = (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt();
    Ok(ScalingPoint {
        rule: r,
        scaling: cfg.rules[r].label().to_string(),
        neurons: n,
        seed_index: j,
        seed: seed.to_string(),
        afferent_per_sign: spec.afferent.neurons_per_sign,
        motor_per_sign: spec.motor.neurons_per_sign,
        recurrent_decoder_norm: spec.recurrent_decoder_norm(),
        fell_rate: c.fell_rate,
        fell_spiking: c.fell_spiking,
        theta_rms_diff_deg: c.theta_rms_diff_deg,
        rmsd_deg_rate: c.rmsd_deg_rate,
        rmsd_deg_spiking: c.rmsd_deg_spiking,
        xhat_error_norm,
        xhat_error_first: c.xhat_rms_error.first().copied().unwrap_or(f64::NAN),
        torque_rms_error_nm: c.torque_rms_error_nm,
        rate_hz_afferent: hz("afferent"),
        rate_hz_recurrent: hz("recurrent"),
        rate_hz_motor: hz("motor"),
        spikes_total: c.spikes_per_layer.values().sum(),
        cv_isi: c.cv_isi,
        wall_per_sim_s: c.wall_s_spiking / sim_s,
        wall_s_spiking: c.wall_s_spiking,
        wall_s_rate: c.wall_s_rate,
        heap_peak_mb: heap.map(|b| b as f64 / 1e6).unwrap_or(f64::NAN),
        failure: c.failure,
    })
}

/// The quantities summarised and fitted: (key, axis label, value of a point).
type Quantity = (&'static str, &'static str, fn(&ScalingPoint) -> f64);

/// Every summarised quantity.
pub const QUANTITIES: &[Quantity] = &[
    (
        "theta_rms_diff_deg",
        "RMS θ difference to rate run (deg)",
        |p| p.theta_rms_diff_deg,
    ),
    ("xhat_error_norm", "x̂ error (stationary sd units)", |p| {
        p.xhat_error_norm
    }),
    ("rate_hz_recurrent", "recurrent spikes / neuron / s", |p| {
        p.rate_hz_recurrent
    }),
    ("rate_hz_afferent", "afferent spikes / neuron / s", |p| {
        p.rate_hz_afferent
    }),
    ("rate_hz_motor", "motor spikes / neuron / s", |p| {
        p.rate_hz_motor
    }),
    ("cv_isi", "CV of recurrent ISIs", |p| p.cv_isi),
    ("wall_per_sim_s", "wall s per simulated s", |p| {
        p.wall_per_sim_s
    }),
    ("heap_peak_mb", "peak heap of one run (MB)", |p| {
        p.heap_peak_mb
    }),
];

/// Quantities fitted against N.
pub const FITTED: &[&str] = &[
    "theta_rms_diff_deg",
    "xhat_error_norm",
    "rate_hz_recurrent",
    "wall_per_sim_s",
    "heap_peak_mb",
];

/// One (rule, N) row: mean and sd over the seeds whose two controllers stayed upright
/// (the wall time and memory are over all seeds).
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    pub rule: usize,
    pub scaling: String,
    pub neurons: usize,
    pub afferent_per_sign: usize,
    pub motor_per_sign: usize,
    pub recurrent_decoder_norm: f64,
    pub runs: usize,
    pub fell_spiking_fraction: f64,
    pub fell_rate_fraction: f64,
    /// Fraction of the runs whose simulation failed (in no mean).
    pub failed_fraction: f64,
    /// Quantity key → (mean, sd).
    pub mean: std::collections::BTreeMap<String, f64>,
    pub sd: std::collections::BTreeMap<String, f64>,
}

/// A fit of one quantity against N under one rule.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingFit {
    /// Which of the config's `fit_ranges`, and the range itself.
    pub range_index: usize,
    pub range: [i64; 2],
    pub rule: usize,
    pub scaling: String,
    pub quantity: String,
    pub slope: Option<f64>,
    pub slope_ci95: Option<f64>,
    pub slope_stderr: Option<f64>,
    pub intercept_log10: Option<f64>,
    /// Points (runs) fitted and the N range.
    pub points: usize,
    pub neurons_min: usize,
    pub neurons_max: usize,
    /// Why there is no fit, if there is none.
    pub note: Option<String>,
}

/// The study's results.
pub struct ScalingOutput {
    pub points: Vec<ScalingPoint>,
    pub rows: Vec<ScalingRow>,
    pub fits: Vec<ScalingFit>,
    pub computed: usize,
    pub wall_s: f64,
    /// The raster point's spikes (None: no raster).
    pub spikes: Option<RecordedSpikes>,
}

fn usable(p: &ScalingPoint, key: &str) -> bool {
    // Error measures only mean something while both loops stand; costs count for every run
    // that ran to its end (a failed one stopped early, so its cost says nothing).
    !p.failure.failed
        && (matches!(key, "wall_per_sim_s" | "heap_peak_mb") || !(p.fell_rate || p.fell_spiking))
}

fn summarise(cfg: &ScalingConfig, points: &[ScalingPoint]) -> Vec<ScalingRow> {
    let mut rows = Vec::new();
    for (r, rule) in cfg.rules.iter().enumerate() {
        for &n in &cfg.neurons {
            let n = n as usize;
            let here: Vec<&ScalingPoint> = points
                .iter()
                .filter(|p| p.rule == r && p.neurons == n)
                .collect();
            let Some(first) = here.first() else { continue };
            let k = here.len() as f64;
            let mut mean = std::collections::BTreeMap::new();
            let mut sd = std::collections::BTreeMap::new();
            for (key, _, f) in QUANTITIES {
                let v: Vec<f64> = here
                    .iter()
                    .filter(|p| usable(p, key))
                    .map(|p| f(p))
                    .filter(|v| v.is_finite())
                    .collect();
                let m = if v.is_empty() {
                    f64::NAN
                } else {
                    stats::mean(&v)
                };
                mean.insert(key.to_string(), m);
                sd.insert(key.to_string(), stats::sample_sd(&v));
            }
            rows.push(ScalingRow {
                rule: r,
                scaling: rule.label().to_string(),
                neurons: n,
                afferent_per_sign: first.afferent_per_sign,
                motor_per_sign: first.motor_per_sign,
                recurrent_decoder_norm: first.recurrent_decoder_norm,
                runs: here.len(),
                fell_spiking_fraction: here.iter().filter(|p| p.fell_spiking).count() as f64 / k,
                fell_rate_fraction: here.iter().filter(|p| p.fell_rate).count() as f64 / k,
                failed_fraction: here.iter().filter(|p| p.failure.failed).count() as f64 / k,
                mean,
                sd,
            });
        }
    }
    rows
}

/// Fits every [`FITTED`] quantity against N per rule and fit range, on the individual runs
/// with N in the range (finite, positive values; error measures of upright runs only).
pub fn fit_all(cfg: &ScalingConfig, points: &[ScalingPoint]) -> Vec<ScalingFit> {
    let mut fits = Vec::new();
    for (g, &[lo, hi]) in cfg.fit_ranges.iter().enumerate() {
        for (r, rule) in cfg.rules.iter().enumerate() {
            for key in FITTED {
                let f = QUANTITIES
                    .iter()
                    .find(|(k, _, _)| k == key)
                    .map(|(_, _, f)| *f)
                    .unwrap_or(|_| f64::NAN);
                let (x, y): (Vec<f64>, Vec<f64>) = points
                    .iter()
                    .filter(|p| p.rule == r && (lo..=hi).contains(&(p.neurons as i64)))
                    .filter(|p| usable(p, key))
                    .map(|p| (p.neurons as f64, f(p)))
                    .filter(|(_, v)| v.is_finite() && *v > 0.0)
                    .unzip();
                let nmin = x.iter().cloned().fold(f64::INFINITY, f64::min);
                let nmax = x.iter().cloned().fold(0.0, f64::max);
                let fit: Result<LogLogFit> = fit_loglog(&x, &y);
                let (fit, note) = match fit {
                    Ok(f) => (Some(f), None),
                    Err(e) => (None, Some(e.to_string())),
                };
                fits.push(ScalingFit {
                    range_index: g,
                    range: [lo, hi],
                    rule: r,
                    scaling: rule.label().to_string(),
                    quantity: key.to_string(),
                    slope: fit.map(|f| f.slope),
                    slope_ci95: fit.map(|f| f.slope_ci95),
                    slope_stderr: fit.map(|f| f.slope_stderr),
                    intercept_log10: fit.map(|f| f.intercept),
                    points: x.len(),
                    neurons_min: if x.is_empty() { 0 } else { nmin as usize },
                    neurons_max: nmax as usize,
                    note,
                });
            }
        }
    }
    fits
}

impl Experiment for ScalingConfig {
    type Point = WithSpikes<ScalingPoint>;
    type Prepared = StudyPrep;
    type Output = ScalingOutput;

    fn kind(&self) -> Kind {
        Kind::Scaling
    }
    fn name(&self) -> &str {
        &self.name
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn identity(&self) -> Result<serde_json::Value> {
        ScalingConfig::identity(self)
    }
    fn replay(&self) -> Result<Replay> {
        replay_of(Kind::Scaling, self, &self.base()?.recorded_files)
    }
    fn config_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }
    fn prepare(&self) -> Result<StudyPrep> {
        StudyPrep::new(&self.experiment()?, self.sigma)
    }
    fn points(&self, _: &StudyPrep) -> Vec<PointSpec> {
        let sim_s = self.sim.warmup_s + self.sim.duration_s;
        let cost = |(r, i, _): (usize, usize, usize), sim_s: f64| {
            self.spec_for(r, self.neurons[i] as usize, 0)
                .map_or(1.0, |s| {
                    sim_s * super::spiking_half::cost_per_sim_s(&s, &self.plant.kind)
                })
        };
        let raster = self
            .raster_choice()
            .ok()
            .flatten()
            .map(|(plan, at)| PointSpec {
                key: plan.key(&point_key(at)),
                cost_s: cost(at, plan.sim_s(self.sim.warmup_s, self.control.dt_s)),
            });
        self.points()
            .into_iter()
            .map(|at| PointSpec {
                key: point_key(at),
                cost_s: cost(at, sim_s),
            })
            .chain(raster)
            .collect()
    }
    fn compute(&self, prep: &StudyPrep, k: usize) -> Result<WithSpikes<ScalingPoint>> {
        let points = self.points();
        if let Some(&at) = points.get(k) {
            return run_point(self, &prep.setup, &prep.design, at).map(WithSpikes::Point);
        }
        let (plan, (r, i, j)) = self
            .raster_choice()?
            .ok_or_else(|| SpindleError::Usage(format!("no point {k} in this study")))?;
        let spec = self.spec_for(r, self.neurons[i] as usize, j)?;
        let run = RasterRun {
            setup: &prep.setup,
            design: &prep.design,
            spec: &spec,
            noise_seed: self.noise_seed(j),
            silencing: None,
            of: &point_key((r, i, j)),
        };
        super::raster::record(&run, plan).map(|s| WithSpikes::Spikes(Box::new(s)))
    }
    fn failed(&self, _: &StudyPrep, k: usize, failure: Failure) -> WithSpikes<ScalingPoint> {
        let points = self.points();
        if let Some(&at) = points.get(k) {
            return WithSpikes::Point(ScalingPoint::failed(self, at, failure));
        }
        // Only the raster point follows the grid, and its choice was valid when it ran.
        let (plan, at) = self
            .raster_choice()
            .ok()
            .flatten()
            .expect("a failed point past the grid is the raster point");
        WithSpikes::Spikes(Box::new(RecordedSpikes::failed(
            plan,
            &point_key(at),
            failure,
        )))
    }
    fn failure_of<'p>(&self, p: &'p WithSpikes<ScalingPoint>) -> &'p Failure {
        p.failure(|p| &p.failure)
    }
    fn describe(&self, p: &WithSpikes<ScalingPoint>) -> Option<String> {
        let p = match p {
            WithSpikes::Point(p) => p,
            WithSpikes::Spikes(s) => return Some(raster_line(s)),
        };
        Some(format!(
            "  {} N = {}, seed {}: Δθ {:.3e}°, {:.2} Hz/neuron, {:.3} wall s/sim s, {:.1} MB{}",
            p.scaling,
            p.neurons,
            p.seed_index,
            p.theta_rms_diff_deg,
            p.rate_hz_recurrent,
            p.wall_per_sim_s,
            p.heap_peak_mb,
            match p.failure.reason() {
                Some(why) => format!(", FAILED: {why}"),
                None if p.fell_spiking => ", FELL".to_string(),
                None => String::new(),
            }
        ))
    }
    fn summarise(
        &self,
        prep: &StudyPrep,
        points: Vec<WithSpikes<ScalingPoint>>,
        computed: usize,
    ) -> Result<ScalingOutput> {
        let with_raster = self.raster_choice()?.is_some();
        let (points, spikes) = super::raster::split(points, with_raster)?;
        Ok(ScalingOutput {
            spikes,
            rows: summarise(self, &points),
            fits: fit_all(self, &points),
            points,
            computed,
            wall_s: prep.started.elapsed().as_secs_f64(),
        })
    }
    fn write(&self, _: &StudyPrep, out: &ScalingOutput, stage: &mut Stage) -> Result<()> {
        write_folder(stage, self, out)
    }
}

/// Runs (or resumes) the study and, if `out` is given, writes its run folder there.
/// `progress` receives a line per freshly computed point.
pub fn run_scaling(
    cfg: &ScalingConfig,
    out: Option<&Path>,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<ScalingOutput> {
    run_study(cfg, out, progress)
}

fn write_folder(stage: &mut Stage, cfg: &ScalingConfig, out: &ScalingOutput) -> Result<()> {
    let dir_buf = stage.dir().to_path_buf();
    let dir = dir_buf.as_path();
    stage.json("summary.json", &out.rows)?;
    stage.json("fits.json", &out.fits)?;
    stage.json("runs.json", &out.points)?;
    // summary.csv: one row per (rule, N), mean and sd of every quantity.
    let mut csv = String::from(
        "scaling,neurons,afferent_per_sign,motor_per_sign,recurrent_decoder_norm,runs,fell_spiking_fraction,fell_rate_fraction",
    );
    for (k, _, _) in QUANTITIES {
        let _ = write!(csv, ",{k}_mean,{k}_sd");
    }
    csv.push_str(",failed_fraction\n");
    for row in &out.rows {
        let _ = write!(
            csv,
            "{},{},{},{},{},{},{},{}",
            row.scaling,
            row.neurons,
            row.afferent_per_sign,
            row.motor_per_sign,
            row.recurrent_decoder_norm,
            row.runs,
            row.fell_spiking_fraction,
            row.fell_rate_fraction
        );
        for (k, _, _) in QUANTITIES {
            let _ = write!(csv, ",{},{}", row.mean[*k], row.sd[*k]);
        }
        let _ = writeln!(csv, ",{}", row.failed_fraction);
    }
    stage.text("summary.csv", &csv)?;
    let mut runs = String::from(
        "scaling,neurons,seed_index,seed,fell_rate,fell_spiking,theta_rms_diff_deg,rmsd_deg_rate,\
         rmsd_deg_spiking,xhat_error_norm,xhat_error_first,torque_rms_error_nm,rate_hz_afferent,\
         rate_hz_recurrent,rate_hz_motor,spikes_total,cv_isi,wall_per_sim_s,wall_s_spiking,heap_peak_mb,\
         failed,failure\n",
    );
    for p in &out.points {
        let _ = writeln!(
            runs,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.scaling,
            p.neurons,
            p.seed_index,
            p.seed,
            p.fell_rate,
            p.fell_spiking,
            p.theta_rms_diff_deg,
            p.rmsd_deg_rate,
            p.rmsd_deg_spiking,
            p.xhat_error_norm,
            p.xhat_error_first,
            p.torque_rms_error_nm,
            p.rate_hz_afferent,
            p.rate_hz_recurrent,
            p.rate_hz_motor,
            p.spikes_total,
            p.cv_isi,
            p.wall_per_sim_s,
            p.wall_s_spiking,
            p.heap_peak_mb,
            p.failure.csv()
        );
    }
    stage.text("runs.csv", &runs)?;
    if let (Some(rec), Some((_, (r, i, j)))) = (&out.spikes, cfg.raster_choice()?) {
        let run = serde_json::json!({
            "point": point_key((r, i, j)),
            "rule": cfg.rules[r].label(),
            "neurons": cfg.neurons[i],
            "seed_index": j,
            "seed": cfg.noise_seed(j).to_string(),
            "sigma": cfg.sigma,
        });
        super::raster::write(stage, rec, cfg.output.raster_window_s, run)?;
    }
    // Arrays [rule, N] of the means, plus the grid.
    let (nr, nn) = (cfg.rules.len(), cfg.neurons.len());
    let neurons: Vec<f64> = cfg.neurons.iter().map(|&n| n as f64).collect();
    write_array(
        stage,
        "neurons.npy".into(),
        vec![nn as u64],
        &neurons,
        "recurrent sizes N of the grid".into(),
    )?;
    for (key, label, _) in QUANTITIES {
        let mut data = vec![f64::NAN; nr * nn];
        for row in &out.rows {
            if let Some(i) = cfg.neurons.iter().position(|&n| n as usize == row.neurons) {
                data[row.rule * nn + i] = row.mean[*key];
            }
        }
        write_array(
            stage,
            format!("{key}.npy"),
            vec![nr as u64, nn as u64],
            &data,
            format!(
                "{label}: mean over seeds, [rule, N] (rules in config order: {}); NaN where no run counts",
                cfg.rules.iter().map(|r| r.label()).collect::<Vec<_>>().join(", ")
            ),
        )?;
    }
    if !cfg.output.no_figures {
        figure(dir, cfg, out)?;
        stage.record_figure("scaling");
    }
    Ok(())
}

fn figure(dir: &Path, cfg: &ScalingConfig, out: &ScalingOutput) -> Result<()> {
    let panels_of: &[(&str, &[&str])] = &[
        ("theta_rms_diff_deg", &["theta_rms_diff_deg"]),
        ("xhat_error_norm", &["xhat_error_norm"]),
        (
            "rates",
            &["rate_hz_recurrent", "rate_hz_afferent", "rate_hz_motor"],
        ),
        ("cv_isi", &["cv_isi"]),
        ("wall_per_sim_s", &["wall_per_sim_s"]),
        ("heap_peak_mb", &["heap_peak_mb"]),
    ];
    let mut panels = Vec::new();
    for (title_key, keys) in panels_of {
        let label = |k: &str| {
            QUANTITIES
                .iter()
                .find(|(q, _, _)| *q == k)
                .map(|(_, l, _)| *l)
                .unwrap_or("")
        };
        let title = if *title_key == "rates" {
            "spikes per neuron per second".to_string()
        } else {
            label(title_key).to_string()
        };
        let mut panel = Panel::new(
            title,
            "recurrent neurons N",
            if *title_key == "rates" { "Hz" } else { "" },
        );
        panel.x_log = true;
        panel.y_log = true;
        panel.legend = if *title_key == "rates" {
            Legend::LowerLeft
        } else {
            Legend::UpperLeft
        };
        for (r, rule) in cfg.rules.iter().enumerate() {
            for (layer, key) in keys.iter().enumerate() {
                let mut x = Vec::new();
                let mut y = Vec::new();
                let mut e = Vec::new();
                for row in out.rows.iter().filter(|row| row.rule == r) {
                    let (m, s) = (row.mean[*key], row.sd[*key]);
                    if m.is_finite() && m > 0.0 {
                        x.push(row.neurons as f64);
                        y.push(m);
                        // Error bars stay on the positive axis.
                        e.push(if s.is_finite() { s.min(0.9 * m) } else { 0.0 });
                    }
                }
                if x.is_empty() {
                    continue;
                }
                let colour = r * keys.len() + layer;
                let fit = out.fits.iter().find(|f| {
                    f.range_index == 0 && f.rule == r && f.quantity == *key && f.slope.is_some()
                });
                let name = if keys.len() > 1 {
                    format!("{} {}", rule.label(), key.trim_start_matches("rate_hz_"))
                } else {
                    rule.label().to_string()
                };
                let name = match fit {
                    Some(f) => format!(
                        "{name}: slope {:.2} ± {:.2}",
                        f.slope.unwrap_or(f64::NAN),
                        f.slope_ci95.unwrap_or(f64::NAN)
                    ),
                    None => name,
                };
                panel.series.push(
                    Series::new(name, x, y)
                        .style(Style::LinePoints)
                        .color(colour)
                        .y_err(e),
                );
                if let Some(f) = fit {
                    let (a, b) = (f.neurons_min as f64, f.neurons_max as f64);
                    let line = |n: f64| {
                        10f64.powf(f.intercept_log10.unwrap_or(0.0))
                            * n.powf(f.slope.unwrap_or(0.0))
                    };
                    panel.series.push(
                        Series::new("", vec![a, b], vec![line(a), line(b)])
                            .style(Style::Line)
                            .color(colour),
                    );
                }
            }
        }
        if panel.series.is_empty() {
            panel.x_range = Some((1.0, 10.0));
            panel.y_range = Some((1.0, 10.0));
        }
        panels.push(panel);
    }
    let fig = Figure {
        panels,
        columns: 3,
        width_px: 1500,
        height_px: 950,
    };
    save(&fig, &dir.join("scaling"))?;
    Ok(())
}

/// The progress line of a raster point.
pub fn raster_line(s: &RecordedSpikes) -> String {
    format!(
        "  raster of {}: {} spikes in [{}, {}] s{}",
        s.raster_of,
        s.spikes.total(),
        s.t_start_s,
        s.t_stop_s,
        if s.truncated { ", truncated" } else { "" }
    )
}

/// The human-readable summary (also what the CLI prints).
pub fn summary_text(cfg: &ScalingConfig, out: &ScalingOutput) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} — spiking vs rate controller against network size, σ = {:e}",
        cfg.name, cfg.sigma
    );
    let _ = writeln!(
        s,
        "{:>10} {:>7} {:>5} {:>6} {:>11} {:>11} {:>9} {:>9} {:>9} {:>6} {:>11} {:>9}",
        "rule",
        "N",
        "runs",
        "fell",
        "Δθ (deg)",
        "x̂ err",
        "rec Hz",
        "aff Hz",
        "mot Hz",
        "CV",
        "wall/sim s",
        "heap MB"
    );
    for row in &out.rows {
        let m = |k: &str| row.mean[k];
        let _ = writeln!(
            s,
            "{:>10} {:>7} {:>5} {:>5.0}% {:>11.3e} {:>11.3e} {:>9.3} {:>9.3} {:>9.3} {:>6.2} {:>11.4} {:>9.2}",
            row.scaling,
            row.neurons,
            row.runs,
            100.0 * row.fell_spiking_fraction,
            m("theta_rms_diff_deg"),
            m("xhat_error_norm"),
            m("rate_hz_recurrent"),
            m("rate_hz_afferent"),
            m("rate_hz_motor"),
            m("cv_isi"),
            m("wall_per_sim_s"),
            m("heap_peak_mb")
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "log-log slopes against N (95 % CI over the individual runs):"
    );
    for f in &out.fits {
        if f.rule == 0 && f.quantity == FITTED[0] {
            let _ = writeln!(s, "  fit range N {}..{}:", f.range[0], f.range[1]);
        }
        match (f.slope, f.slope_ci95) {
            (Some(b), Some(ci)) => {
                let _ = writeln!(
                    s,
                    "  {:>10} {:<20} {:>7.3} ± {:.3}  ({} runs, N {}..{})",
                    f.scaling, f.quantity, b, ci, f.points, f.neurons_min, f.neurons_max
                );
            }
            _ => {
                let _ = writeln!(
                    s,
                    "  {:>10} {:<20} no fit: {}",
                    f.scaling,
                    f.quantity,
                    f.note.clone().unwrap_or_default()
                );
            }
        }
    }
    // The raster point is a point too.
    let total = out.points.len() + usize::from(out.spikes.is_some());
    write_tally(&mut s, out.computed, total, out.wall_s);
    s
}
