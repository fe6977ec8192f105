//! Experiment and plant configuration files (TOML, `version = 1`), parsed strictly (unknown
//! keys are errors) and validated before anything runs.

use crate::error::{Result, SpindleError};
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
    /// Bicycles: override the parameter file's `pelvic_torque` (`paper_literal` is Eq. 12 as
    /// printed, [0; T_θ]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pelvic_torque: Option<sdp::PelvicTorque>,
}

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
}

impl ExperimentConfig {
    /// Parses TOML text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let cfg: ExperimentConfig =
            toml::from_str(text).map_err(|e| SpindleError::ConfigParse {
                path: origin.to_string(),
                message: e.to_string(),
            })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SpindleError::io(path, e))?;
        let mut cfg = Self::parse(&text, &path.display().to_string())?;
        if let Some(file) = &cfg.plant.file {
            if file.is_relative() {
                let base = path.parent().unwrap_or(Path::new("."));
                cfg.plant.file = Some(base.join(file));
            }
        }
        if let Some(sp) = cfg.spiking.as_mut() {
            if sp.network.ends_with(".toml") && Path::new(&sp.network).is_relative() {
                let base = path.parent().unwrap_or(Path::new("."));
                sp.network = base.join(&sp.network).display().to_string();
            }
        }
        Ok(cfg)
    }

    /// Checks ranges that serde cannot.
    pub fn validate(&self) -> Result<()> {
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
        if w.seeds == 0 {
            return Err(SpindleError::invalid("sweep.seeds", 0, "must be >= 1"));
        }
        if let Some(v) = self.output.psd_segment_s {
            finite_positive("output.psd_segment_s", v)?;
        }
        if let Some(v) = self.output.example_sigma {
            finite_positive("output.example_sigma", v)?;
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
        let (text, origin) = match &self.plant.file {
            Some(p) => (
                std::fs::read_to_string(p).map_err(|e| SpindleError::io(p, e))?,
                p.display().to_string(),
            ),
            None => (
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
