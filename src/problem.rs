//! One closed loop without a config file: a [`Problem`] starts from the shipped settings of a
//! plant (the CIP of Fig. 2, the BDP and SDP bicycles of Fig. 4), takes overrides, and
//! [`Problem::build`]s the plant and its LQG design into a [`ClosedLoop`], which runs the rate
//! reference or a compiled spiking network and returns traces and spikes.
//!
//! ```
//! use spindle::{NetworkSpec, Problem};
//!
//! let problem = Problem::cip()?.sigma(1e-2).warmup_s(1.0).duration_s(2.0).build()?;
//! let spiking = problem.run_spiking(&NetworkSpec::shipped("default")?)?;
//! let rate = problem.run_rate()?;
//! assert!(!spiking.outcome.fell && !rate.outcome.fell);
//! assert_eq!(spiking.traces.len(), 200); // 2 s at 10 ms
//! assert!(spiking.spikes.total() > 0);
//! // Same noise realisation, so the two controllers stay close.
//! assert!((spiking.rmsd_deg() - rate.rmsd_deg()).abs() < 0.2);
//! # Ok::<(), spindle::SpindleError>(())
//! ```
//!
//! Both runs start at the estimator's equilibrium and draw the same noise from the seed, as in
//! the shipped comparison (`spindle::experiments::compare`).

use crate::analysis::stats;
use crate::config::{ExperimentConfig, SHIPPED_EXPERIMENTS};
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::experiments::sweep::Setup;
use crate::export::spikes::{write_spikes, SpikeView};
use crate::network::compile::{compile_controller, CompiledController, LAYER_NAMES};
use crate::network::controller::{LayerSpikeStats, SpikingController, SpikingOptions};
use crate::network::spec::NetworkSpec;
use crate::plants::Plant;
use crate::record::spikes::SpikeRecorder;
use crate::record::TraceRecorder;
use crate::sim::closed_loop::{
    run_closed_loop, Controller, LoopOutcome, NoiseSource, PlantModel, RateController,
};
use std::path::Path;

/// A closed-loop problem under construction (module docs).
#[derive(Clone, Debug)]
pub struct Problem {
    cfg: ExperimentConfig,
    sigma: f64,
    seed: u64,
    store_spikes: bool,
}

/// Shipped experiment whose plant, control and sim sections a plant's problem starts from,
/// and its default σ (one at which both controllers balance).
fn shipped_base(plant: &str) -> Result<(&'static str, f64)> {
    match plant {
        "cip" => Ok(("fig2_cip_quick.toml", 1e-2)),
        "bdp" => Ok(("fig4_bdp.toml", 1e-7)),
        "sdp" => Ok(("fig4_sdp.toml", 1e-7)),
        other => Err(SpindleError::invalid(
            "plant",
            other,
            "known plants: cip, bdp, sdp",
        )),
    }
}

impl Problem {
    /// The shipped settings of `plant` (`cip`, `bdp` or `sdp`): its parameter file, LQG
    /// weights, sensing and simulation settings of Fig. 2 / Fig. 4.
    pub fn new(plant: &str) -> Result<Self> {
        let (file, sigma) = shipped_base(plant)?;
        let text = SHIPPED_EXPERIMENTS
            .iter()
            .find(|(name, _)| *name == file)
            .map(|(_, t)| *t)
            .unwrap_or_default();
        let mut cfg = ExperimentConfig::parse(text, file)?;
        // Shipped plant parameters, not a path relative to the experiments folder.
        cfg.plant.file = None;
        Ok(Problem::from_config(cfg).sigma(sigma))
    }

    /// The standing body (compound inverted pendulum), σ = 1e-2.
    pub fn cip() -> Result<Self> {
        Problem::new("cip")
    }

    /// The benchmark double-pendulum bicycle, σ = 1e-7.
    pub fn bdp() -> Result<Self> {
        Problem::new("bdp")
    }

    /// The steered double-pendulum bicycle, σ = 1e-7.
    pub fn sdp() -> Result<Self> {
        Problem::new("sdp")
    }

    /// Any balance experiment's plant, control and sim sections; σ is its smallest, the seed
    /// its base seed.
    pub fn from_config(cfg: ExperimentConfig) -> Self {
        Problem {
            sigma: cfg.sweep.sigma_min,
            seed: cfg.sweep.seed,
            store_spikes: true,
            cfg,
        }
    }

    /// Noise scale σ ((rad/s²)², the variance of the pure sensory noise).
    pub fn sigma(mut self, sigma: f64) -> Self {
        self.sigma = sigma;
        self
    }

    /// Seed of the noise realisation (shared by every controller run on this problem).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Discarded warm-up before recording (s).
    pub fn warmup_s(mut self, s: f64) -> Self {
        self.cfg.sim.warmup_s = s;
        self
    }

    /// Recorded duration after the warm-up (s).
    pub fn duration_s(mut self, s: f64) -> Self {
        self.cfg.sim.duration_s = s;
        self
    }

    /// Control period (s).
    pub fn dt_s(mut self, s: f64) -> Self {
        self.cfg.control.dt_s = s;
        self
    }

    /// Simulate the linearised plant instead of the nonlinear one.
    pub fn linear(mut self) -> Self {
        self.cfg.sim.model = PlantModel::Linear;
        self
    }

    /// Saturate torques at the plant's limits (the default) or not.
    pub fn saturate(mut self, on: bool) -> Self {
        self.cfg.sim.saturate = on;
        self
    }

    /// Keep every spike after the warm-up (the default; 13 bytes each) or only count them.
    pub fn store_spikes(mut self, on: bool) -> Self {
        self.store_spikes = on;
        self
    }

    /// The settings so far, for anything without a setter.
    pub fn config_mut(&mut self) -> &mut ExperimentConfig {
        &mut self.cfg
    }

    /// Validates, builds the plant and solves the LQG design.
    pub fn build(&self) -> Result<ClosedLoop> {
        let mut cfg = self.cfg.clone();
        // The sweep section only carries σ and the seed here; keep it consistent.
        cfg.sweep.sigma_min = self.sigma;
        cfg.sweep.sigma_max = self.sigma;
        cfg.sweep.seed = self.seed;
        cfg.validate()?;
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return Err(SpindleError::invalid(
                "sigma",
                self.sigma,
                "must be finite and > 0",
            ));
        }
        let setup = Setup::new(&cfg)?;
        let design = setup.design(&cfg, self.sigma)?;
        let x0 = design.equilibrium(&setup.target)?;
        Ok(ClosedLoop {
            default_network: cfg.spiking.as_ref().map(|s| s.network.clone()),
            setup,
            design,
            x0: x0.as_slice().to_vec(),
            seed: self.seed,
            sigma: self.sigma,
            store_spikes: self.store_spikes,
        })
    }
}

/// A plant with its LQG design, ready to close the loop with any controller.
pub struct ClosedLoop {
    setup: Setup,
    design: LqgDesign,
    x0: Vec<f64>,
    seed: u64,
    sigma: f64,
    store_spikes: bool,
    default_network: Option<String>,
}

/// What one closed-loop run left: its samples, how it ended, and (spiking) its spikes.
#[derive(Clone, Debug)]
pub struct LoopResult {
    /// One row per control sample after the warm-up.
    pub traces: TraceRecorder,
    pub outcome: LoopOutcome,
    /// Spikes after the warm-up (none stored after `store_spikes(false)`: the counts are in
    /// `layers`); empty for the rate controller.
    pub spikes: SpikeRecorder,
    /// Per-layer statistics after the warm-up (empty for the rate controller).
    pub layers: Vec<LayerSpikeStats>,
    /// Neurons per layer (afferent, recurrent, motor); zeros for the rate controller.
    pub layer_sizes: [usize; 3],
    /// The recorded period [start, stop) (s from the start of the run).
    pub t_start_s: f64,
    pub t_stop_s: f64,
}

impl LoopResult {
    /// RMSD of the balance angle about its mean (deg); NaN if nothing was recorded.
    pub fn rmsd_deg(&self) -> f64 {
        if self.traces.balance_angle.is_empty() {
            return f64::NAN;
        }
        stats::rmsd_about_mean(&self.traces.balance_angle).to_degrees()
    }

    /// The spikes as the standard spike file's arrays.
    pub fn spike_view(&self) -> SpikeView<'_> {
        SpikeView::of_recorder(
            &self.spikes,
            self.t_start_s,
            self.t_stop_s,
            &LAYER_NAMES,
            &self.layer_sizes,
        )
    }

    /// Writes the spikes to `path` as a standard `spikes.npz` ([`crate::export::spikes`]).
    pub fn write_spikes(&self, path: impl AsRef<Path>) -> Result<()> {
        write_spikes(path.as_ref(), &self.spike_view())
    }
}

impl ClosedLoop {
    /// The LQG design (A_dt, B_dt, K, L, noise model, …).
    pub fn design(&self) -> &LqgDesign {
        &self.design
    }

    /// Plant, linearisation, sensing, target and loop settings.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The shipped network spec suited to this plant (`bicycle` for the bicycles, as their
    /// Fig. 4 configs use; `default` otherwise).
    pub fn default_network(&self) -> Result<NetworkSpec> {
        NetworkSpec::shipped(self.default_network.as_deref().unwrap_or("default"))
    }

    /// Compiles `spec` into a spiking controller for this design.
    pub fn compile(&self, spec: &NetworkSpec) -> Result<CompiledController> {
        compile_controller(
            &self.design,
            self.setup.loop_spec.dt_s,
            &self.setup.target,
            spec,
        )
    }

    /// Closes the loop with any controller on this problem's noise, from the estimator's
    /// equilibrium.
    pub fn run_with<C: Controller>(
        &self,
        controller: &mut C,
    ) -> Result<(LoopOutcome, TraceRecorder)> {
        let n = self.setup.lin.a.nrows();
        let mut rec = TraceRecorder::new(n, self.setup.plant.inputs(), self.setup.sensing.nrows());
        let mut noise = NoiseSource::new(&self.design.noise, self.seed);
        let outcome = run_closed_loop(
            &self.setup.plant,
            &self.design,
            &self.setup.sensing,
            controller,
            &mut noise,
            &self.setup.loop_spec,
            &self.x0,
            &mut rec,
        )?;
        Ok((outcome, rec))
    }

    fn period(&self, outcome: &LoopOutcome) -> (f64, f64) {
        let ls = &self.setup.loop_spec;
        let end = outcome.fall_time_s.unwrap_or(ls.warmup_s + ls.duration_s);
        (ls.warmup_s, end.max(ls.warmup_s))
    }

    /// The paper's rate network (the discrete LQG).
    pub fn run_rate(&self) -> Result<LoopResult> {
        let x0 = nalgebra::DVector::from_column_slice(&self.x0);
        let mut ctl = RateController::new(&self.design, &self.setup.target, &x0);
        let (outcome, traces) = self.run_with(&mut ctl)?;
        let (t_start_s, t_stop_s) = self.period(&outcome);
        Ok(LoopResult {
            traces,
            outcome,
            spikes: SpikeRecorder::new(),
            layers: Vec::new(),
            layer_sizes: [0; 3],
            t_start_s,
            t_stop_s,
        })
    }

    /// Compiles `spec` and runs it (event-driven, exact spike times unless the spec is clocked).
    pub fn run_spiking(&self, spec: &NetworkSpec) -> Result<LoopResult> {
        self.run_network(self.compile(spec)?)
    }

    /// Runs an already compiled network.
    pub fn run_network(&self, net: CompiledController) -> Result<LoopResult> {
        let ls = &self.setup.loop_spec;
        let layer_sizes = net.layout.layer_sizes();
        let end = ls.warmup_s + ls.duration_s;
        let opts = SpikingOptions {
            stats_from_s: ls.warmup_s,
            // Past the end, so that nothing recorded is cut off.
            raster_window_s: self.store_spikes.then_some((ls.warmup_s, end + ls.dt_s)),
            silencing: None,
        };
        let mut ctl = SpikingController::new(net, ls.dt_s, opts)?;
        let (outcome, traces) = self.run_with(&mut ctl)?;
        let (t_start_s, t_stop_s) = self.period(&outcome);
        // Without stored spikes the counts are still in `layers`.
        let spikes = ctl.raster().clone();
        Ok(LoopResult {
            traces,
            outcome,
            spikes,
            layers: ctl.layer_stats(),
            layer_sizes,
            t_start_s,
            t_stop_s,
        })
    }
}

/// The JSON object of `spindle synth PLANT --json`: for `cip`, `bdp` and `sdp` the LQG design
/// at control period `dt_s` and noise scale σ (with the plant's own description under `plant`
/// for the bicycles); for `whipple` the benchmark matrices at `speed_mps`.
///
/// `params` names a plant parameter file. Unlike `spindle synth bdp --params FILE`, which
/// prints the plant alone, the design is then solved for that plant too.
pub fn synth_json(
    plant: &str,
    dt_s: f64,
    sigma: f64,
    speed_mps: f64,
    params: Option<&Path>,
) -> Result<serde_json::Value> {
    use crate::plants::{whipple, AnyPlant};
    if plant == "whipple" {
        let w = match params {
            Some(p) => whipple::load_whipple(p)?,
            None => whipple::parse_whipple(
                crate::config::WHIPPLE_TOML,
                "plants/whipple_benchmark.toml (shipped)",
            )?,
        };
        return whipple::synth_json(w.params(), speed_mps);
    }
    let Some(file) = params else {
        return crate::experiments::synth_plant(plant, dt_s, sigma);
    };
    let mut problem = Problem::new(plant).map_err(|_| {
        SpindleError::invalid("plant", plant, "known plants: cip, bdp, sdp, whipple")
    })?;
    problem.config_mut().plant.file = Some(file.to_path_buf());
    let built = problem.dt_s(dt_s).sigma(sigma).build()?;
    let mut value = built.design.to_json();
    let extra = match &built.setup.plant {
        AnyPlant::Cip(_) => None,
        AnyPlant::Bdp(p) => Some(crate::plants::bdp::synth_json(p)?),
        AnyPlant::Sdp(p) => Some(crate::plants::sdp::synth_json(p)?),
    };
    if let (Some(obj), Some(extra)) = (value.as_object_mut(), extra) {
        obj.insert("plant".into(), extra);
    }
    Ok(value)
}
