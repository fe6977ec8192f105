//! # spindle
//!
//! An optimal (LQG) balance controller driven only by muscle-spindle feedback (Maris, *An
//! internal sensory model allows for balance control based on non-actionable proprioceptive
//! feedback*, arXiv 2403.00951), run as the paper's rate network and compiled in closed form
//! into a spiking network.
//!
//! A closed loop — plant, LQG design, compiled network, run, traces and spikes:
//!
//! ```
//! use spindle::{NetworkSpec, Problem};
//!
//! let problem = Problem::cip()?.sigma(1e-2).warmup_s(1.0).duration_s(3.0).build()?;
//! println!("K = {}", problem.design().k);
//! let network = problem.compile(&NetworkSpec::shipped("default")?)?;
//! println!("{:?} neurons per layer", network.layout.layer_sizes());
//! let spiking = problem.run_network(network)?;
//! let rate = problem.run_rate()?; // same noise realisation
//! println!("theta RMSD {:.3} deg (rate {:.3} deg)", spiking.rmsd_deg(), rate.rmsd_deg());
//! println!("{} spikes, per layer {:?}", spiking.spikes.total(), spiking.spikes.counts());
//! let theta = spiking.traces.state_column(0); // rad, one sample per 10 ms
//! assert_eq!(theta.len(), 300);
//! spiking.write_spikes(std::env::temp_dir().join("spindle_doc_spikes.npz"))?;
//! # Ok::<(), spindle::SpindleError>(())
//! ```
//!
//! The same in other shapes: `examples/` (one program per plant), the `spindle` command line
//! (config files, run folders), and the Python package in `python/`.
//!
//! Layout: [`plants`] → [`control`] (ZOH, Riccati, LQR, Kalman, noise) → [`sim`] (closed
//! loop) and [`network`] (compiler, event-driven engine) → [`experiments`]; [`problem`] is the
//! short way through them, [`export`] writes `.npy`, `.npz`, `spikes.npz` and figures.

pub mod analysis;
pub mod config;
pub mod control;
pub mod error;
pub mod experiments;
pub mod export;
pub mod network;
pub mod plants;
pub mod problem;
pub mod record;
pub mod sim;

pub use config::ExperimentConfig;
pub use control::lqg::{LqgDesign, LqgSpec};
pub use error::{Result, SpindleError};
pub use export::spikes::{read_spikes, write_spikes, SpikeFile, SpikeView};
pub use network::compile::{compile_controller, CompiledController, LAYER_NAMES};
pub use network::controller::{SpikingController, SpikingOptions};
pub use network::spec::NetworkSpec;
pub use plants::cip::Cip;
pub use plants::{AnyPlant, Plant};
pub use problem::{ClosedLoop, LoopResult, Problem};
pub use record::spikes::SpikeRecorder;
pub use record::TraceRecorder;
pub use sim::closed_loop::{
    run_closed_loop, Controller, LoopOutcome, LoopSpec, NoiseSource, PlantModel, RateController,
};
