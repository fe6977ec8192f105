//! The benchmark double-pendulum bicycle (Fig. 4): balanced from the pelvic spindle signal
//! alone, by the rate controller and by the bicycle spiking network (N = 200, innovation
//! afferents).
//! `cargo run --release --example bdp`
use spindle::Problem;

pub fn main() -> spindle::Result<()> {
    // The bicycle network costs about 3 s of CPU per simulated second: a short run.
    let problem = Problem::bdp()?
        .sigma(1e-8)
        .warmup_s(0.5)
        .duration_s(1.5)
        .build()?;
    let rate = problem.run_rate()?;
    let spiking = problem.run_spiking(&problem.default_network()?)?;
    let steer = spiking.traces.state_column(0); // delta (rad)
    let max_steer = steer.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    println!(
        "BDP, sigma 1e-8: lean RMSD rate {:.3} deg, spiking {:.3} deg (fell: {}); \
         max steer {:.2} deg; {} spikes",
        rate.rmsd_deg(),
        spiking.rmsd_deg(),
        spiking.outcome.fell,
        max_steer.to_degrees(),
        spiking.spikes.total()
    );
    Ok(())
}
