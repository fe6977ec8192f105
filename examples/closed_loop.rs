//! A closed loop in ten lines: the CIP, its LQG design, the compiled spiking network, a run
//! beside the rate reference on the same noise, traces and spikes.
//! `cargo run --release --example closed_loop`
use spindle::{NetworkSpec, Problem};

pub fn main() -> spindle::Result<()> {
    let problem = Problem::cip()?.sigma(1e-2).duration_s(10.0).build()?; // plant + LQG
    println!("K = {:?}", problem.design().k.as_slice());
    let network = problem.compile(&NetworkSpec::shipped("default")?)?;
    let spiking = problem.run_network(network)?; // event-driven, exact spike times
    let rate = problem.run_rate()?; // the paper's rate network, same noise
    let (a, b) = (spiking.rmsd_deg(), rate.rmsd_deg());
    println!("theta RMSD: spiking {a:.3} deg, rate {b:.3} deg");
    println!("spikes per layer: {:?}", spiking.spikes.counts());
    spiking.write_spikes(std::env::temp_dir().join("closed_loop_spikes.npz"))
}
