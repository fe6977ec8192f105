//! Network spec files (`networks/*.toml`, `version = 1`): the sizes, resolutions, rates and
//! simulation mode of a compiled spiking controller, parsed strictly (unknown keys are
//! errors) and validated into a [`NetworkSpec`] before anything is compiled.
//!
//! ```toml
//! version = 1
//! name = "default"
//! seed = 11                 # decoder directions of the recurrent layer
//! readout = "motor_pools"   # or "linear": u = −K(x̂ − c) read from the recurrent layer
//! scaling = "fixed"         # ‖Γ_i‖ = resolution in every layer, or "inverse_n":
//!                           # ‖Γ_i‖ = resolution / (layer size, per sign for pools)
//! afferent_code = "signal"  # or "innovation": afferents code y − C x̂ (see AfferentCode)
//! prediction = "continuous" # signal code only, or "sampled": C x̂ held per period (Prediction)
//! metric = "stationary"     # or "sensitivity": recurrent coordinates weighted by what the
//!                           # closed loop is sensitive to (see Metric)
//! efference = "sampled"     # or "motor_spikes": the efference copy read from the motor pools
//!
//! [simulation]
//! mode = "event"            # or "clocked" (then dt_s is required)
//! time_tol_s = 1e-12        # event mode: spikes located to this time
//! audit = false             # event mode: check every spike instant for a missed crossing
//!
//! [recurrent]
//! neurons = 200
//! resolution = 0.1          # ‖Γ_i‖ in units of the stationary spread of x̂ (with
//!                           # metric = "sensitivity": along the most sensitive direction)
//! resolution_cap = 0.1      # sensitivity metric only: the coarsest resolution allowed
//! afferent_axis_resolution = 1.0  # sensitivity metric only, optional: the afferent kick
//!                            # direction L̃ as one exact axis at this resolution
//! axis_neurons = 0          # optional, with an axis: neurons that code the axis alone (the
//!                           # others its complement), so afferent spikes move only them
//! lambda_per_s = 5.0        # readout decay λ
//! lambda_v_per_s = 1.0      # voltage leak λ_V of every layer (afferent and motor too): a pool
//!                           # under a sustained command under-delivers by a bias growing at
//!                           # λ_V times the error it hovers at (the BDP signal spec uses 0.02)
//! mu = 0.0                  # costs relative to the decoder: μ = mu·‖Γ_i‖², ν = nu·‖Γ_i‖²
//! nu = 0.02                 # νλ = 0.1‖Γ_i‖²: stops near-opposite neurons ping-ponging
//! refractory_s = 0.0
//!
//! [afferent]                # per sensory channel, per sign (agonist, antagonist)
//! neurons_per_sign = 50
//! resolution = 0.1          # units of the stationary spread of y (same `scaling` rule)
//! lambda_per_s = 500.0
//! refractory_s = 0.001
//! mu = 0.0                  # relative to γ², as in the recurrent layer
//! recruitment_spread = 0.5  # unit i fires at error resolution·(1 + spread·(i+1)/n)/2
//!
//! [motor]                   # per joint, per sign
//! neurons_per_sign = 50
//! resolution = 0.1          # units of the stationary spread of u
//! lambda_per_s = 200.0
//! refractory_s = 0.001
//! ```

use crate::error::{Result, SpindleError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Coarsest recurrent resolution under the sensitivity metric unless the spec says: the
/// default network's, which costs the CIP 1.4× in lean sd.
pub const DEFAULT_RESOLUTION_CAP: f64 = 0.1;

/// The spec format this build reads.
pub const NETWORK_SPEC_VERSION: u32 = 1;

/// The shipped specs: (name, contents).
pub const SHIPPED_NETWORKS: &[(&str, &str)] = &[
    ("small", include_str!("../../networks/small.toml")),
    ("default", include_str!("../../networks/default.toml")),
    ("large", include_str!("../../networks/large.toml")),
    ("bicycle", include_str!("../../networks/bicycle.toml")),
    (
        "bicycle_sparse",
        include_str!("../../networks/bicycle_sparse.toml"),
    ),
    (
        "bicycle_signal",
        include_str!("../../networks/bicycle_signal.toml"),
    ),
    (
        "bicycle_signal_axis",
        include_str!("../../networks/bicycle_signal_axis.toml"),
    ),
    (
        "bicycle_signal_bdp",
        include_str!("../../networks/bicycle_signal_bdp.toml"),
    ),
    (
        "bicycle_signal_bdp_axis",
        include_str!("../../networks/bicycle_signal_bdp_axis.toml"),
    ),
];

/// How decoder norms follow the layer size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scaling {
    /// ‖Γ_i‖ = resolution, whatever the size.
    Fixed,
    /// ‖Γ_i‖ = resolution / (neurons in the layer, or per sign for a pool): the error falls as
    /// 1/N at a constant rate per neuron.
    InverseN,
}

/// Where the torque command comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Readout {
    /// Decoded difference of the agonist and antagonist motor pools.
    MotorPools,
    /// −K(x̂ − c) computed from the recurrent readout directly (ablation: no motor layer).
    Linear,
}

/// What the spindle afferents code (a named option: the paper is silent on the network).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AfferentCode {
    /// The exafferent signal y about its operating point (the paper's sensory model: the
    /// fusimotor drive cancels the reafferent part only). The estimator forms y − C x̂ inside.
    #[default]
    Signal,
    /// The innovation e = y − C x̂: the fusimotor drive also cancels the internal sensory
    /// model's prediction C x̂ (sampled from the recurrent readout and held over the period).
    /// Needed when y is almost fully predictable: on the BDP sd(e)/sd(y) = 4e-4, so coding y
    /// would need afferents resolving it to 1e-4 of its spread.
    Innovation,
}

/// How the signal code's recurrent layer subtracts the prediction C x̂ (a named option; the
/// innovation code always samples it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// Inside the dynamics: x̂̇ = A_c x̂ + B_c u + L_c y with A_c = logm(A − LC)/dt. Exact at the
    /// samples, but between them x̂(t) swings toward the held y's equilibrium (mid-period 44×
    /// the rate controller's torque sd on the BDP, 0.8× on the SDP).
    #[default]
    Continuous,
    /// Sampled: x̂̇ = A_c x̂ + B_c u + L_c (y − C x̂_k) with A_c = logm(A_dt)/dt, C x̂_k read from
    /// the recurrent layer at the sample and held (an internal analog path; y still reaches
    /// the recurrent layer through afferent spikes only). Also exact at the samples, with a
    /// swing of 0.12× on the BDP.
    Sampled,
}

impl Prediction {
    fn is_continuous(&self) -> bool {
        *self == Prediction::Continuous
    }
}

/// The coordinates the recurrent layer codes (its decoders are random directions of equal
/// norm in them, so the coding error is isotropic there).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// ξ = S⁻¹(x̂ − x̄), S = diag(stationary sd of x̂): every state resolved to the same
    /// fraction of its own spread.
    #[default]
    Stationary,
    /// Weighted by the closed loop's sensitivity: a coding error ε of x̂ injected each period
    /// raises the LQR cost by εᵀMε (M from the closed loop's observability Gramian). Along
    /// M's eigendirection i (spread s_i) the resolution is ∝ (s_i/m_i)^{1/3}, the allocation
    /// that minimises the added cost for a given number of spikes (∝ Σ s_i/r_i); `resolution`
    /// is the finest, `resolution_cap` the coarsest. On the bicycles M is dominated by one
    /// direction, the sensed combination C x̂: an error there reads as a false innovation.
    Sensitivity,
}

/// Where the recurrent layer's efference copy of the command comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Efference {
    /// B̃·(sat(u_k) − ū), the command the plant received, held over the period (an analog
    /// path: it carries the saturation, which the motor spikes do not know).
    #[default]
    Sampled,
    /// B̃·s_u·(m̂⁺ − m̂⁻): the motor pools' own decoded spikes, continuously (all-spiking path;
    /// misses saturation and the within-period change of the pools' output).
    MotorSpikes,
}

/// Event-driven or clocked simulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum SimMode {
    /// Exact between events, spikes located to `time_tol_s`; `audit` checks every spike
    /// instant for a missed crossing ([`crate::network::event::EventOptions::audit_instants`]).
    Event { time_tol_s: f64, audit: bool },
    /// Fixed step, at most one spike per step.
    Clocked { dt_s: f64 },
}

/// The recurrent (estimator) layer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecurrentSpec {
    pub neurons: usize,
    pub resolution: f64,
    /// Coarsest resolution under [`Metric::Sensitivity`] (unused otherwise).
    pub resolution_cap: f64,
    /// Under [`Metric::Sensitivity`]: the direction an afferent spike moves the estimate,
    /// L̃ = T⁻¹L_c, becomes one exact axis of the metric at this resolution, instead of
    /// lying near (not on) the least sensitive eigendirection. None: no such axis (and not
    /// serialised, so run folders of specs without it keep their identity).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub afferent_axis_resolution: Option<f64>,
    /// With an afferent axis: this many of the neurons code the axis alone (decoders ±Γ
    /// along it, thresholds staggered as a pool's and at least 1.5 afferent kicks apart
    /// after a spike), the others its complement alone, so an afferent spike moves only the
    /// axis neurons' voltages (compile module docs). 0: every decoder is a random direction
    /// of the whole space (not serialised then).
    #[serde(skip_serializing_if = "is_zero")]
    pub axis_neurons: usize,
    pub lambda_per_s: f64,
    /// The voltage leak λ_V of every layer (module docs).
    pub lambda_v_per_s: f64,
    pub mu: f64,
    pub nu: f64,
    pub refractory_s: f64,
}

/// An agonist/antagonist pool layer (afferent or motor).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoolSpec {
    pub neurons_per_sign: usize,
    pub resolution: f64,
    pub lambda_per_s: f64,
    pub refractory_s: f64,
    pub mu: f64,
    /// Orderly recruitment: unit i of a pool of n reaches threshold when the pool's error is
    /// γ(1 + spread·(i+1)/n)/2 instead of γ/2, so low-threshold units are recruited first and
    /// others join while those are refractory.
    pub recruitment_spread: f64,
}

/// A validated network spec. Only [`NetworkSpec::parse`] / [`NetworkSpec::validate`] vouch
/// for it; the compiler validates again, so hand-edited copies are safe too.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NetworkSpec {
    pub name: String,
    pub seed: u64,
    pub readout: Readout,
    pub scaling: Scaling,
    pub afferent_code: AfferentCode,
    /// Left out of the serialised spec when continuous, so run-folder identities made before
    /// the option existed still match.
    #[serde(skip_serializing_if = "Prediction::is_continuous")]
    pub prediction: Prediction,
    pub metric: Metric,
    pub efference: Efference,
    pub mode: SimMode,
    pub recurrent: RecurrentSpec,
    pub afferent: PoolSpec,
    pub motor: PoolSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    version: u32,
    name: String,
    #[serde(default)]
    #[allow(dead_code)]
    description: String,
    seed: u64,
    readout: Readout,
    scaling: Scaling,
    #[serde(default)]
    afferent_code: AfferentCode,
    #[serde(default)]
    prediction: Prediction,
    #[serde(default)]
    metric: Metric,
    #[serde(default)]
    efference: Efference,
    simulation: SimulationSection,
    recurrent: RecurrentSection,
    afferent: PoolSection,
    motor: PoolSection,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum ModeName {
    Event,
    Clocked,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulationSection {
    mode: ModeName,
    #[serde(default)]
    dt_s: Option<f64>,
    #[serde(default)]
    time_tol_s: Option<f64>,
    #[serde(default)]
    audit: Option<bool>,
}

// Sizes are read as signed integers so that a negative size is reported against its field
// rather than as a bare type error.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RecurrentSection {
    neurons: i64,
    resolution: f64,
    #[serde(default)]
    resolution_cap: Option<f64>,
    #[serde(default)]
    afferent_axis_resolution: Option<f64>,
    #[serde(default)]
    axis_neurons: i64,
    lambda_per_s: f64,
    lambda_v_per_s: f64,
    #[serde(default)]
    mu: f64,
    #[serde(default)]
    nu: f64,
    #[serde(default)]
    refractory_s: f64,
    /// Voltage noise σ_V (1/√s); only 0 is supported.
    #[serde(default)]
    voltage_noise: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoolSection {
    neurons_per_sign: i64,
    resolution: f64,
    lambda_per_s: f64,
    #[serde(default)]
    refractory_s: f64,
    #[serde(default)]
    mu: f64,
    #[serde(default = "default_spread")]
    recruitment_spread: f64,
}

fn default_spread() -> f64 {
    1.0
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and ≥ 0"))
    }
}

/// A count that may be 0 (an option left off).
fn count(field: &str, v: i64) -> Result<usize> {
    if v == 0 {
        Ok(0)
    } else {
        size(field, v)
    }
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

fn size(field: &str, v: i64) -> Result<usize> {
    if v >= 1 && v <= u32::MAX as i64 / 4 {
        Ok(v as usize)
    } else {
        Err(SpindleError::invalid(
            field,
            v,
            "must be a whole number ≥ 1 (and < 2^30)",
        ))
    }
}

fn pool(p: &PoolSection) -> PoolSpec {
    PoolSpec {
        neurons_per_sign: p.neurons_per_sign.max(0) as usize,
        resolution: p.resolution,
        lambda_per_s: p.lambda_per_s,
        refractory_s: p.refractory_s,
        mu: p.mu,
        recruitment_spread: p.recruitment_spread,
    }
}

impl PoolSpec {
    fn validate(&self, prefix: &str) -> Result<()> {
        if self.neurons_per_sign == 0 {
            return Err(SpindleError::invalid(
                format!("{prefix}.neurons_per_sign"),
                0,
                "must be a whole number ≥ 1",
            ));
        }
        positive(&format!("{prefix}.resolution"), self.resolution)?;
        positive(&format!("{prefix}.lambda_per_s"), self.lambda_per_s)?;
        non_negative(&format!("{prefix}.refractory_s"), self.refractory_s)?;
        non_negative(&format!("{prefix}.mu"), self.mu)?;
        non_negative(
            &format!("{prefix}.recruitment_spread"),
            self.recruitment_spread,
        )
    }

    /// Threshold factor of unit `i`: its threshold is γ²/2 times this (plus the cost term).
    /// Even the first unit sits above 1, so that after an agonist spike at threshold the
    /// shared error is strictly inside the antagonists' thresholds (at exactly 1 the two
    /// would tie, and rounding would decide whether they ping-pong).
    pub fn recruitment_factor(&self, i: usize) -> f64 {
        1.0 + self.recruitment_spread * (i + 1) as f64 / self.neurons_per_sign as f64
    }
}

impl NetworkSpec {
    /// Parses and validates spec text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let f: SpecFile = toml::from_str(text).map_err(|e| SpindleError::ConfigParse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        if f.version != NETWORK_SPEC_VERSION {
            return Err(SpindleError::invalid(
                "version",
                f.version,
                format!("this build reads version {NETWORK_SPEC_VERSION}"),
            ));
        }
        let r = &f.recurrent;
        let neurons = size("recurrent.neurons", r.neurons)?;
        size("afferent.neurons_per_sign", f.afferent.neurons_per_sign)?;
        size("motor.neurons_per_sign", f.motor.neurons_per_sign)?;
        if r.voltage_noise != 0.0 {
            return Err(SpindleError::invalid(
                "recurrent.voltage_noise",
                r.voltage_noise,
                "voltage noise is not supported by this build (the event-driven engine \
                 integrates deterministic subthreshold dynamics exactly); use 0",
            ));
        }
        let mode = match f.simulation.mode {
            ModeName::Event => {
                if let Some(dt) = f.simulation.dt_s {
                    return Err(SpindleError::invalid(
                        "simulation.dt_s",
                        dt,
                        "only the clocked mode has a step",
                    ));
                }
                SimMode::Event {
                    time_tol_s: f.simulation.time_tol_s.unwrap_or(1e-12),
                    audit: f.simulation.audit.unwrap_or(false),
                }
            }
            ModeName::Clocked => {
                if f.simulation.audit.is_some() {
                    return Err(SpindleError::invalid(
                        "simulation.audit",
                        "set",
                        "only the event mode has an exactness audit",
                    ));
                }
                if let Some(t) = f.simulation.time_tol_s {
                    return Err(SpindleError::invalid(
                        "simulation.time_tol_s",
                        t,
                        "only the event mode has a spike-time tolerance",
                    ));
                }
                SimMode::Clocked {
                    dt_s: f.simulation.dt_s.ok_or_else(|| {
                        SpindleError::invalid(
                            "simulation.dt_s",
                            "missing",
                            "the clocked mode needs its step dt_s",
                        )
                    })?,
                }
            }
        };
        if let (Some(cap), Metric::Stationary) = (r.resolution_cap, f.metric) {
            return Err(SpindleError::invalid(
                "recurrent.resolution_cap",
                cap,
                "only metric = \"sensitivity\" has a coarsest resolution",
            ));
        }
        let spec = NetworkSpec {
            name: f.name,
            seed: f.seed,
            readout: f.readout,
            scaling: f.scaling,
            afferent_code: f.afferent_code,
            prediction: f.prediction,
            metric: f.metric,
            efference: f.efference,
            mode,
            recurrent: RecurrentSpec {
                neurons,
                resolution: r.resolution,
                resolution_cap: r.resolution_cap.unwrap_or(DEFAULT_RESOLUTION_CAP),
                afferent_axis_resolution: r.afferent_axis_resolution,
                axis_neurons: count("recurrent.axis_neurons", r.axis_neurons)?,
                lambda_per_s: r.lambda_per_s,
                lambda_v_per_s: r.lambda_v_per_s,
                mu: r.mu,
                nu: r.nu,
                refractory_s: r.refractory_s,
            },
            afferent: pool(&f.afferent),
            motor: pool(&f.motor),
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Reads and parses a spec file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SpindleError::io(path, e))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// One of the shipped specs by name (`small`, `default`, `large`).
    pub fn shipped(name: &str) -> Result<Self> {
        let (_, text) = SHIPPED_NETWORKS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| {
                let names: Vec<&str> = SHIPPED_NETWORKS.iter().map(|(n, _)| *n).collect();
                SpindleError::invalid(
                    "network",
                    name,
                    format!(
                        "shipped networks: {}; a file is named by its path ending in .toml",
                        names.join(", ")
                    ),
                )
            })?;
        Self::parse(text, &format!("networks/{name}.toml (shipped)"))
    }

    /// Checks every range (also after a spec was edited in code).
    pub fn validate(&self) -> Result<()> {
        let r = &self.recurrent;
        if r.neurons == 0 {
            return Err(SpindleError::invalid(
                "recurrent.neurons",
                0,
                "must be a whole number ≥ 1",
            ));
        }
        positive("recurrent.resolution", r.resolution)?;
        positive("recurrent.resolution_cap", r.resolution_cap)?;
        if self.metric == Metric::Sensitivity && r.resolution_cap < r.resolution {
            return Err(SpindleError::invalid(
                "recurrent.resolution_cap",
                r.resolution_cap,
                format!(
                    "the coarsest resolution must be ≥ recurrent.resolution ({})",
                    r.resolution
                ),
            ));
        }
        if r.axis_neurons > 0 {
            if r.afferent_axis_resolution.is_none() {
                return Err(SpindleError::invalid(
                    "recurrent.axis_neurons",
                    r.axis_neurons,
                    "needs recurrent.afferent_axis_resolution (the axis they code)",
                ));
            }
            if r.axis_neurons >= r.neurons || !r.axis_neurons.is_multiple_of(2) {
                return Err(SpindleError::invalid(
                    "recurrent.axis_neurons",
                    r.axis_neurons,
                    format!(
                        "must be even (one half per sign) and below recurrent.neurons ({})",
                        r.neurons
                    ),
                ));
            }
        }
        if let Some(axis) = r.afferent_axis_resolution {
            positive("recurrent.afferent_axis_resolution", axis)?;
            if self.metric != Metric::Sensitivity {
                return Err(SpindleError::invalid(
                    "recurrent.afferent_axis_resolution",
                    axis,
                    "only metric = \"sensitivity\" has axes to place it on",
                ));
            }
        }
        if self.prediction == Prediction::Sampled && self.afferent_code == AfferentCode::Innovation
        {
            return Err(SpindleError::invalid(
                "prediction",
                "sampled",
                "is the signal code's option: the innovation code always samples C x̂",
            ));
        }
        if self.efference == Efference::MotorSpikes && self.readout == Readout::Linear {
            return Err(SpindleError::invalid(
                "efference",
                "motor_spikes",
                "needs readout = \"motor_pools\" (the linear readout has no motor spikes)",
            ));
        }
        positive("recurrent.lambda_per_s", r.lambda_per_s)?;
        positive("recurrent.lambda_v_per_s", r.lambda_v_per_s)?;
        non_negative("recurrent.mu", r.mu)?;
        non_negative("recurrent.nu", r.nu)?;
        non_negative("recurrent.refractory_s", r.refractory_s)?;
        self.afferent.validate("afferent")?;
        self.motor.validate("motor")?;
        match self.mode {
            SimMode::Event { time_tol_s, .. } => positive("simulation.time_tol_s", time_tol_s),
            SimMode::Clocked { dt_s } => positive("simulation.dt_s", dt_s),
        }
    }

    /// ‖Γ_i‖ of the recurrent layer.
    pub fn recurrent_decoder_norm(&self) -> f64 {
        scaled(
            self.scaling,
            self.recurrent.resolution,
            self.recurrent.neurons,
        )
    }

    /// Decoder magnitude of an afferent unit.
    pub fn afferent_decoder(&self) -> f64 {
        scaled(
            self.scaling,
            self.afferent.resolution,
            self.afferent.neurons_per_sign,
        )
    }

    /// Decoder magnitude of a motor unit.
    pub fn motor_decoder(&self) -> f64 {
        scaled(
            self.scaling,
            self.motor.resolution,
            self.motor.neurons_per_sign,
        )
    }

    /// Sets the recurrent layer's size; axis neurons keep their share of it (even, and at
    /// least one per sign while the layer has room for a complement).
    pub fn set_recurrent_neurons(&mut self, n: usize) {
        let r = &mut self.recurrent;
        if r.axis_neurons > 0 {
            let share = r.axis_neurons as f64 / r.neurons as f64;
            let pairs = ((share * n as f64 / 2.0).round() as usize).max(1);
            r.axis_neurons = (2 * pairs).min(n.saturating_sub(1) & !1);
        }
        r.neurons = n;
    }

    /// A copy with every layer resized by `factor` (pools at least 1 per sign), the others
    /// unchanged: for network-size scaling studies under [`Scaling::InverseN`].
    pub fn resized(&self, recurrent: usize, pools_factor: f64) -> Self {
        let mut s = self.clone();
        s.set_recurrent_neurons(recurrent);
        let f = |n: usize| ((n as f64 * pools_factor).round() as usize).max(1);
        s.afferent.neurons_per_sign = f(s.afferent.neurons_per_sign);
        s.motor.neurons_per_sign = f(s.motor.neurons_per_sign);
        s
    }
}

fn scaled(scaling: Scaling, resolution: f64, n: usize) -> f64 {
    match scaling {
        Scaling::Fixed => resolution,
        Scaling::InverseN => resolution / n as f64,
    }
}
