//! Shared setup of the spiking tests: the paper's CIP design at a given σ, and an open-loop
//! drive of a compiled controller's engine.
#![allow(dead_code)]

use nalgebra::DVector;
use spindle::config::ExperimentConfig;
use spindle::control::lqg::LqgDesign;
use spindle::experiments::sweep::Setup;

pub const CIP: &str = r#"
version = 1
name = "spiking-test"
[plant]
kind = "cip"
[control]
dt_s = 0.01
x_max = [0.2137, 0.3655]
target = [0.0156, 0.0]
shared_variance = 0.5
[sim]
model = "nonlinear"
saturate = true
warmup_s = 1.0
duration_s = 10.0
fall_threshold_rad = 0.5
[sweep]
sigma_min = 1e-3
sigma_max = 1e-3
per_decade = 1
seeds = 1
seed = 7
"#;

pub struct Cip {
    pub cfg: ExperimentConfig,
    pub setup: Setup,
    pub design: LqgDesign,
    pub target: DVector<f64>,
}

pub fn cip(sigma: f64, duration_s: f64) -> Cip {
    let mut cfg = ExperimentConfig::parse(CIP, "test").unwrap();
    cfg.sim.duration_s = duration_s;
    let setup = Setup::new(&cfg).unwrap();
    let design = setup.design(&cfg, sigma).unwrap();
    let target = setup.target.clone();
    Cip {
        cfg,
        setup,
        design,
        target,
    }
}

/// The LQG design of a shipped experiment (its plant as embedded) at σ.
pub fn shipped_design(file: &str, sigma: f64) -> LqgDesign {
    let text = spindle::config::SHIPPED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == file)
        .unwrap_or_else(|| panic!("no shipped experiment {file}"))
        .1;
    let mut cfg = ExperimentConfig::parse(text, file).unwrap();
    cfg.plant.file = None;
    Setup::new(&cfg).unwrap().design(&cfg, sigma).unwrap()
}

/// Spikes and cost of `net`'s event engine over `periods` control periods of 10 ms, the sensed
/// signal swinging ±1.5 of its spread at 2 Hz (both afferent signs fire), the efference at ū.
/// Also returns how many neurons the engine put in blind trees.
pub fn drive(
    net: &spindle::network::compile::CompiledController,
    periods: usize,
    opts: spindle::network::event::EventOptions,
) -> (
    spindle::record::spikes::SpikeRecorder,
    spindle::network::event::EventStats,
    usize,
) {
    use spindle::network::event::EventSim;
    let mut sim = EventSim::new(net.network.clone(), net.z0.clone(), opts).unwrap();
    let mut rec = spindle::record::spikes::SpikeRecorder::new();
    let (y0, sy) = (net.norm.y0[0], net.norm.y_scale[0]);
    for k in 0..periods {
        let t = k as f64 * 0.01;
        let y = [y0 + 1.5 * sy * (2.0 * std::f64::consts::PI * 2.0 * t).sin()];
        let b: DVector<f64> = net.input(&net.norm.u_bar, &y, sim.z()).unwrap();
        sim.set_input(b).unwrap();
        sim.advance((k + 1) as f64 * 0.01, Some(&mut rec)).unwrap();
    }
    (rec, sim.stats(), sim.blind_neurons())
}

/// Length of the common prefix of two spike sequences: same neuron, times within `tol_s`.
pub fn common_prefix(
    a: &spindle::record::spikes::SpikeRecorder,
    b: &spindle::record::spikes::SpikeRecorder,
    tol_s: f64,
) -> usize {
    a.times_s()
        .iter()
        .zip(a.neurons())
        .zip(b.times_s().iter().zip(b.neurons()))
        .take_while(|((ta, na), (tb, nb))| na == nb && (*ta - *tb).abs() <= tol_s)
        .count()
}
