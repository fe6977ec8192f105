//! The standing body (compound inverted pendulum, Fig. 2): rate and spiking controllers at
//! the paper's realistic noise scales, and how much of the area of support the sway uses.
//! `cargo run --release --example cip`
use spindle::{NetworkSpec, Problem};

pub fn main() -> spindle::Result<()> {
    let spec = NetworkSpec::shipped("default")?;
    for sigma in [1e-3, 1e-2] {
        let problem = Problem::cip()?.sigma(sigma).duration_s(10.0).build()?;
        let (lo, hi) = problem.setup().limit_interval_rad;
        let rate = problem.run_rate()?;
        let spiking = problem.run_spiking(&spec)?;
        let theta = spiking.traces.state_column(0);
        let max = theta.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        println!(
            "sigma {sigma:.0e}: RMSD rate {:.3} deg, spiking {:.3} deg; max |theta| {:.2} deg \
             in [{:.2}, {:.2}] deg; recurrent {:.2} Hz/neuron",
            rate.rmsd_deg(),
            spiking.rmsd_deg(),
            max.to_degrees(),
            lo.to_degrees(),
            hi.to_degrees(),
            spiking.layers[1].rate_hz
        );
    }
    Ok(())
}
