//! Experiment and plant configuration files (TOML, `version = 1`), parsed strictly (unknown
//! keys are errors) and validated before anything runs.

pub mod files;

pub use files::{check_name, is_plain_file_name, ConfigText, Files, Kind, Replay};

use crate::error::{Result, SpindleError};
use crate::network::spec::NetworkSpec;
use crate::plants::cip::{Cip, CipParams};
use crate::plants::{bdp, sdp, AnyPlant};
use crate::sim::closed_loop::PlantModel;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The config format this build reads.
pub const CONFIG_VERSION: u32 = 1;

/// The shipped CIP parameter file, used when an experiment names no plant file.
pub const CIP_TOML: &str = include_str!("../../plants/cip.toml");
/// The shipped bicycle parameter files.
pub const WHIPPLE_TOML: &str = include_str!("../../plants/whipple_benchmark.toml");
pub const BDP_TOML: &str = include_str!("../../plants/bdp.toml");
pub const SDP_TOML: &str = include_str!("../../plants/sdp.toml");
/// The embedded default experiment of `spindle run`.
pub const DEFAULT_EXPERIMENT: &str =
    include_str!("../../experiments/cip_spiking_vs_rate_quick.toml");
/// Every shipped experiment: (file name, contents).
pub const SHIPPED_EXPERIMENTS: &[(&str, &str)] = &[
    (
        "fig2_cip.toml",
        include_str!("../../experiments/fig2_cip.toml"),
    ),
    (
        "fig2_cip_quick.toml",
        include_str!("../../experiments/fig2_cip_quick.toml"),
    ),
    (
        "cip_spiking_vs_rate.toml",
        include_str!("../../experiments/cip_spiking_vs_rate.toml"),
    ),
    ("cip_spiking_vs_rate_quick.toml", DEFAULT_EXPERIMENT),
    (
        "bdp_spiking_vs_rate.toml",
        include_str!("../../experiments/bdp_spiking_vs_rate.toml"),
    ),
    (
        "sdp_spiking_vs_rate.toml",
        include_str!("../../experiments/sdp_spiking_vs_rate.toml"),
    ),
    (
        "sdp_signal_vs_rate.toml",
        include_str!("../../experiments/sdp_signal_vs_rate.toml"),
    ),
    (
        "bdp_signal_vs_rate.toml",
        include_str!("../../experiments/bdp_signal_vs_rate.toml"),
    ),
    (
        "fig4_bdp.toml",
        include_str!("../../experiments/fig4_bdp.toml"),
    ),
    (
        "fig4_sdp.toml",
        include_str!("../../experiments/fig4_sdp.toml"),
    ),
    (
        "fig4_bdp_paper.toml",
        include_str!("../../experiments/fig4_bdp_paper.toml"),
    ),
    (
        "fig4_sdp_paper.toml",
        include_str!("../../experiments/fig4_sdp_paper.toml"),
    ),
    (
        "fig4_bdp_steer_unsaturated.toml",
        include_str!("../../experiments/fig4_bdp_steer_unsaturated.toml"),
    ),
    (
        "scaling_cip.toml",
        include_str!("../../experiments/scaling_cip.toml"),
    ),
    (
        "scaling_bdp.toml",
        include_str!("../../experiments/scaling_bdp.toml"),
    ),
    (
        "silencing_cip.toml",
        include_str!("../../experiments/silencing_cip.toml"),
    ),
];

/// A whole experiment file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    pub version: u32,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub plant: PlantSection,
    pub control: ControlSection,
    pub sim: SimSection,
    pub sweep: SweepSection,
    #[serde(default)]
    pub output: OutputSection,
    /// Optional: the spiking controller on the same noise as part of the rate sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spiking: Option<SpikingSection>,
    /// The texts of the files the config referenced, by reference (filled on load).
    #[serde(skip)]
    pub recorded_files: std::collections::BTreeMap<String, String>,
}

/// JSON of a serialisable config part (configs hold finite numbers only).
pub fn json_of<T: Serialize>(v: &T) -> Result<serde_json::Value> {
    serde_json::to_value(v)
        .map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))
}

/// The [`Replay`] of a typed config of `kind` with the files it read.
pub fn replay_of<T: Serialize>(
    kind: Kind,
    cfg: &T,
    files: &std::collections::BTreeMap<String, String>,
) -> Result<Replay> {
    Ok(Replay {
        kind: kind.name().to_string(),
        config: toml::to_string(cfg)
            .map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))?,
        files: files.clone(),
    })
}

/// The spiking half of a balance sweep: at every `sigma_stride`-th σ of the grid (up to
/// `sigma_max`), the first `seeds` seeds are rerun with the compiled spiking controller on
/// exactly the rate runs' noise.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpikingSection {
    /// Network spec: a shipped name (`bicycle`, `default`, …) or a `.toml` path relative to
    /// the experiment file.
    pub network: String,
    /// Override of the spec's recurrent size.
    #[serde(default)]
    pub neurons: Option<usize>,
    #[serde(default = "one")]
    pub seeds: u32,
    #[serde(default = "one")]
    pub sigma_stride: u32,
    #[serde(default)]
    pub sigma_max: Option<f64>,
    /// Test aid: spiking runs that fail on purpose ([`crate::experiments::diagnostics`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<crate::experiments::diagnostics::Diagnostics>,
    /// The spec the `network` reference resolved to when the config was loaded (`neurons`
    /// not yet applied: [`SpikingSection::network_spec`] does that).
    #[serde(skip)]
    pub spec: Option<NetworkSpec>,
}

impl SpikingSection {
    /// The network the spiking half runs: the resolved spec with `neurons` applied.
    pub fn network_spec(&self) -> Result<NetworkSpec> {
        let mut spec = self.spec.clone().ok_or_else(|| {
            SpindleError::invalid(
                "spiking.network",
                &self.network,
                "was not resolved when the config was loaded",
            )
        })?;
        if let Some(n) = self.neurons {
            spec.set_recurrent_neurons(n);
            spec.validate()?;
        }
        Ok(spec)
    }
}

fn one() -> u32 {
    1
}

/// Which plant, and where its parameters are.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// `cip`, `bdp` or `sdp`.
    pub kind: String,
    /// Parameter file, relative to the experiment file; default: the shipped one.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Bicycles: override the parameter file's `steer_saturation` (the BDP result depends on
    /// it a lot, so both are reported).
    #[serde(default)]
    pub steer_saturation: Option<bool>,
    /// The parameter file's text and a name for errors, read once when the config is
    /// loaded (None: read `file` when needed, or use the shipped file).
    #[serde(skip)]
    pub resolved: Option<(String, String)>,
    /// Bicycles: override the parameter file's `pelvic_torque` (`paper_literal` is Eq. 12 as
    /// printed, [0; T_θ]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pelvic_torque: Option<sdp::PelvicTorque>,
}

impl PlantSection {
    /// Reads the referenced parameter file once through `files`.
    pub fn resolve(&mut self, files: &Files) -> Result<()> {
        if let Some(f) = &self.file {
            self.resolved = Some(files.read("plant.file", &f.display().to_string())?);
        }
        Ok(())
    }
}

/// Resolves a `network` reference: a `.toml` path (or any path with a `/`) is a file read
/// through `files`; anything else names a shipped spec.
pub fn resolve_network(field: &str, reference: &str, files: &Files) -> Result<NetworkSpec> {
    if reference.ends_with(".toml") || reference.contains('/') {
        let (text, origin) = files.read(field, reference)?;
        NetworkSpec::parse(&text, &origin)
    } else {
        NetworkSpec::shipped(reference)
    }
}

/// Most (σ, seed) points one sweep may hold.
pub const MAX_POINTS: u64 = 1_000_000;
/// Most samples of balance-angle trace a sweep may keep in memory (2 GiB of f64).
pub const MAX_TRACE_VALUES: u64 = 1 << 28;
/// Most spikes one raster run stores (13 bytes each in memory and in `spikes.npz`, about
/// 220 MB); a run that fires more has its recorded period cut at the first spike beyond.
pub const MAX_RASTER_SPIKES: u64 = 1 << 24;
/// Most seeds per σ.
pub const MAX_SEEDS: u32 = 10_000;
/// Most σ values per decade.
pub const MAX_PER_DECADE: u32 = 1_000;

/// LQG settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    /// Control period (s).
    pub dt_s: f64,
    /// Max-metric state maxima (rad, rad/s).
    pub x_max: Vec<f64>,
    /// Max-metric torque maxima (N m); default: the plant's torque limits.
    #[serde(default)]
    pub u_max_nm: Option<Vec<f64>>,
    /// Target state c (rad, rad/s).
    pub target: Vec<f64>,
    /// corr(m, f)², the "shared variance" of motor and fusimotor noise.
    pub shared_variance: f64,
    /// Rows P of the sensed acceleration, y = P C_sens [θ̈; w] + s; default: identity.
    #[serde(default)]
    pub sensing: Option<Vec<Vec<f64>>>,
    /// Which torques the controller may use (ablations such as a locked steer); default all.
    /// A torque it may not use gets a zero column in B for the design, so its gain is zero.
    #[serde(default)]
    pub actuated: Option<Vec<bool>>,
}

/// Closed-loop simulation settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    pub model: PlantModel,
    pub saturate: bool,
    pub warmup_s: f64,
    pub duration_s: f64,
    pub fall_threshold_rad: f64,
    #[serde(default = "default_rtol")]
    pub rtol: f64,
    #[serde(default = "default_atol")]
    pub atol: f64,
}

fn default_rtol() -> f64 {
    1e-8
}
fn default_atol() -> f64 {
    1e-10
}

/// The σ grid and seeds.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    pub sigma_min: f64,
    pub sigma_max: f64,
    pub per_decade: u32,
    /// Repetitions per σ, each with its own noise stream.
    pub seeds: u32,
    /// Base seed; every run's stream is derived from it and the run's seed index (not σ).
    pub seed: u64,
}

/// What to write besides the summary.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// σ of the PSD and example-trace panels; default: the largest σ below the first at which
    /// a run leaves the limit interval or falls (the paper's "V").
    #[serde(default)]
    pub example_sigma: Option<f64>,
    /// Welch segment length for the PSD (s); default 10.
    #[serde(default)]
    pub psd_segment_s: Option<f64>,
    /// Skip the figures (tests).
    #[serde(default)]
    pub no_figures: bool,
    /// The spiking half's raster (`crate::experiments::raster`): "window" (default),
    /// "all" or "none". Needs a `[spiking]` section.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raster: Option<crate::experiments::raster::RasterMode>,
    /// Length of the recorded window after the warm-up (s; default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raster_window_s: Option<f64>,
    /// σ of the raster run (nearest σ of the spiking half); default: the spiking half's
    /// median σ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raster_sigma: Option<f64>,
    /// Seed index of the raster run (below `spiking.seeds`); default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raster_seed: Option<u32>,
}

impl ExperimentConfig {
    /// Parses TOML text (`kind`, if present, must be `sweep`); references resolve to the
    /// shipped files only. `origin` names the text in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| files::parse_error(origin, e))?;
        if let Some(k) = table.remove("kind") {
            if k.as_str() != Some("sweep") {
                return Err(SpindleError::invalid("kind", k, "expected \"sweep\""));
            }
        }
        Self::from_table(table, origin, &Files::new(None))
    }

    /// Reads and parses a sweep config file (its references resolve against its folder).
    pub fn load(path: &Path) -> Result<Self> {
        let text = ConfigText::read(path)?;
        let (kind, table) = text.table()?;
        if kind != Kind::Sweep {
            return Err(SpindleError::invalid(
                "kind",
                kind.name(),
                "expected \"sweep\"",
            ));
        }
        Self::from_table(table, &text.origin, &Files::new(text.base_dir.clone()))
    }

    /// The typed config of a parsed table (without `kind`), references resolved through
    /// `files`, validated.
    pub fn from_table(table: toml::Table, origin: &str, files: &Files) -> Result<Self> {
        let mut cfg: ExperimentConfig = files::typed(table, origin)?;
        cfg.validate()?;
        cfg.plant.resolve(files)?;
        if let Some(sp) = cfg.spiking.as_mut() {
            sp.spec = Some(resolve_network("spiking.network", &sp.network, files)?);
        }
        cfg.recorded_files = files.recorded();
        Ok(cfg)
    }

    /// What the points depend on: every section but the name, description and output
    /// options, with the plant's parsed parameters and the spiking network's parsed spec in
    /// place of their file references. The spiking half's selection (seeds, stride, σ limit)
    /// is left out, so widening it reuses the points already run.
    pub fn identity(&self) -> Result<serde_json::Value> {
        let mut c = self.clone();
        c.name.clear();
        c.description.clear();
        c.output = OutputSection::default();
        c.plant.file = None;
        let spec = self
            .spiking
            .as_ref()
            .map(SpikingSection::network_spec)
            .transpose()?;
        if let Some(sp) = c.spiking.as_mut() {
            sp.seeds = 1;
            sp.sigma_stride = 1;
            sp.sigma_max = None;
            sp.network.clear();
            sp.neurons = None;
        }
        let mut v = json_of(&c)?;
        v["plant"]["params"] = self.plant()?.params_json();
        if let Some(spec) = spec {
            v["spiking"]["network_spec"] = json_of(&spec)?;
        }
        Ok(v)
    }

    /// What rebuilds this config in a merge.
    pub fn replay(&self) -> Result<Replay> {
        replay_of(Kind::Sweep, self, &self.recorded_files)
    }

    /// Checks ranges that serde cannot.
    pub fn validate(&self) -> Result<()> {
        check_name(&self.name)?;
        if self.version != CONFIG_VERSION {
            return Err(SpindleError::invalid(
                "version",
                self.version,
                format!("this build reads version {CONFIG_VERSION}"),
            ));
        }
        let c = &self.control;
        finite_positive("control.dt_s", c.dt_s)?;
        if !(0.0..=1.0).contains(&c.shared_variance) {
            return Err(SpindleError::invalid(
                "control.shared_variance",
                c.shared_variance,
                "is corr(m, f)², must lie in [0, 1]",
            ));
        }
        for (i, v) in c.target.iter().enumerate() {
            if !v.is_finite() {
                return Err(SpindleError::invalid(
                    format!("control.target[{i}]"),
                    v,
                    "not finite",
                ));
            }
        }
        let s = &self.sim;
        finite_positive("sim.duration_s", s.duration_s)?;
        finite_positive("sim.fall_threshold_rad", s.fall_threshold_rad)?;
        finite_positive("sim.rtol", s.rtol)?;
        finite_positive("sim.atol", s.atol)?;
        if !s.warmup_s.is_finite() || s.warmup_s < 0.0 {
            return Err(SpindleError::invalid(
                "sim.warmup_s",
                s.warmup_s,
                "must be >= 0",
            ));
        }
        if s.duration_s < c.dt_s {
            return Err(SpindleError::invalid(
                "sim.duration_s",
                s.duration_s,
                "shorter than one control period",
            ));
        }
        if let Some(sp) = &self.spiking {
            if sp.seeds == 0 || sp.seeds > self.sweep.seeds {
                return Err(SpindleError::invalid(
                    "spiking.seeds",
                    sp.seeds,
                    format!("must lie in 1..={} (sweep.seeds)", self.sweep.seeds),
                ));
            }
            if sp.sigma_stride == 0 {
                return Err(SpindleError::invalid(
                    "spiking.sigma_stride",
                    0,
                    "must be >= 1",
                ));
            }
            if sp.neurons == Some(0) {
                return Err(SpindleError::invalid("spiking.neurons", 0, "must be >= 1"));
            }
            if let Some(m) = sp.sigma_max {
                finite_positive("spiking.sigma_max", m)?;
            }
            if let Some(d) = &sp.diagnostics {
                d.validate("spiking.diagnostics")?;
            }
        }
        let w = &self.sweep;
        finite_positive("sweep.sigma_min", w.sigma_min)?;
        finite_positive("sweep.sigma_max", w.sigma_max)?;
        if w.sigma_max < w.sigma_min {
            return Err(SpindleError::invalid(
                "sweep.sigma_max",
                w.sigma_max,
                "must be >= sweep.sigma_min",
            ));
        }
        if w.per_decade == 0 {
            return Err(SpindleError::invalid("sweep.per_decade", 0, "must be >= 1"));
        }
        if w.seeds == 0 || w.seeds > MAX_SEEDS {
            return Err(SpindleError::invalid(
                "sweep.seeds",
                w.seeds,
                format!("must lie in 1..={MAX_SEEDS}"),
            ));
        }
        if w.per_decade > MAX_PER_DECADE {
            return Err(SpindleError::invalid(
                "sweep.per_decade",
                w.per_decade,
                format!("must lie in 1..={MAX_PER_DECADE}"),
            ));
        }
        let decades = (w.sigma_max / w.sigma_min).log10();
        let sigmas = (decades * w.per_decade as f64 + 1.0).floor();
        let points = sigmas * w.seeds as f64;
        if points > MAX_POINTS as f64 {
            return Err(SpindleError::invalid(
                "sweep",
                format!("{sigmas} sigmas x {} seeds", w.seeds),
                format!("{points:.0} points; at most {MAX_POINTS}"),
            ));
        }
        let samples = (s.duration_s / c.dt_s).round();
        if samples * points > MAX_TRACE_VALUES as f64 {
            return Err(SpindleError::invalid(
                "sim.duration_s",
                s.duration_s,
                format!(
                    "{samples:.3e} samples per run x {points:.0} runs exceeds {MAX_TRACE_VALUES} trace values (2 GiB); shorten the runs or the grid"
                ),
            ));
        }
        if let Some(v) = self.output.psd_segment_s {
            finite_positive("output.psd_segment_s", v)?;
        }
        if let Some(v) = self.output.example_sigma {
            finite_positive("output.example_sigma", v)?;
        }
        self.validate_raster()
    }

    /// Checks the raster options of `[output]` against the spiking half.
    fn validate_raster(&self) -> Result<()> {
        let o = &self.output;
        let Some(sp) = &self.spiking else {
            let given = [
                ("output.raster", o.raster.is_some()),
                ("output.raster_window_s", o.raster_window_s.is_some()),
                ("output.raster_sigma", o.raster_sigma.is_some()),
                ("output.raster_seed", o.raster_seed.is_some()),
            ];
            if let Some((field, _)) = given.iter().find(|(_, set)| *set) {
                return Err(SpindleError::invalid(
                    *field,
                    "set",
                    "a raster records a spiking run: add a [spiking] section",
                ));
            }
            return Ok(());
        };
        if let Some(w) = o.raster_window_s {
            crate::experiments::raster::check_window("output.raster_window_s", w)?;
        }
        if let Some(v) = o.raster_sigma {
            finite_positive("output.raster_sigma", v)?;
        }
        if let Some(j) = o.raster_seed {
            if j >= sp.seeds {
                return Err(SpindleError::invalid(
                    "output.raster_seed",
                    j,
                    format!(
                        "the spiking half runs seed indices 0..{} (spiking.seeds)",
                        sp.seeds
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The σ grid: log-spaced from sigma_min with `per_decade` points a decade, up to
    /// sigma_max inclusive.
    pub fn sigma_grid(&self) -> Vec<f64> {
        let w = &self.sweep;
        let decades = (w.sigma_max / w.sigma_min).log10();
        let steps = (decades * w.per_decade as f64 + 1e-9).floor() as i64;
        (0..=steps)
            .map(|i| w.sigma_min * 10f64.powf(i as f64 / w.per_decade as f64))
            .collect()
    }

    /// Loads and validates the plant this experiment names (its file, or the shipped one).
    pub fn plant(&self) -> Result<AnyPlant> {
        let shipped = match self.plant.kind.as_str() {
            "cip" => CIP_TOML,
            "bdp" => BDP_TOML,
            "sdp" => SDP_TOML,
            other => {
                return Err(SpindleError::invalid(
                    "plant.kind",
                    other,
                    "known plants: cip, bdp, sdp",
                ))
            }
        };
        let (text, origin) = match (&self.plant.resolved, &self.plant.file) {
            (Some((text, origin)), _) => (text.clone(), origin.clone()),
            (None, Some(p)) => (
                std::fs::read_to_string(p).map_err(|e| SpindleError::io(p, e))?,
                p.display().to_string(),
            ),
            (None, None) => (
                shipped.to_string(),
                format!("plants/{}.toml (shipped)", self.plant.kind),
            ),
        };
        let saturation = self.plant.steer_saturation;
        Ok(match self.plant.kind.as_str() {
            "cip" => {
                if saturation.is_some() {
                    return Err(SpindleError::invalid(
                        "plant.steer_saturation",
                        "set",
                        "only bicycles have a steering torque",
                    ));
                }
                if self.plant.pelvic_torque.is_some() {
                    return Err(SpindleError::invalid(
                        "plant.pelvic_torque",
                        "set",
                        "only bicycles have a pelvic joint",
                    ));
                }
                AnyPlant::Cip(load_cip_text(&text, &origin)?)
            }
            "bdp" => {
                let mut p = bdp::parse_bdp(&text, &origin)?.params().clone();
                if let Some(on) = saturation {
                    p.rider.steer_saturation = on;
                }
                if let Some(t) = self.plant.pelvic_torque {
                    p.rider.pelvic_torque = t;
                }
                AnyPlant::Bdp(Box::new(p.validate()?))
            }
            _ => {
                let mut p = sdp::parse_sdp(&text, &origin)?.params().clone();
                if let Some(on) = saturation {
                    p.rider.steer_saturation = on;
                }
                if let Some(t) = self.plant.pelvic_torque {
                    p.rider.pelvic_torque = t;
                }
                AnyPlant::Sdp(Box::new(p.validate()?))
            }
        })
    }
}

/// Parses and validates a CIP parameter file.
pub fn load_cip_text(text: &str, origin: &str) -> Result<Cip> {
    crate::plants::parse_plant_file::<CipParams>(text, origin, "cip")?.validate()
}

fn finite_positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and > 0"))
    }
}
