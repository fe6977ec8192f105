//! Network-size scaling: with ‖Γ_i‖ ∝ 1/N in every layer the spiking closed loop approaches
//! the rate reference on the same noise, and the RMS θ difference falls roughly as 1/N.

mod spiking_support;

use spindle::analysis::stats;
use spindle::network::compile::compile_controller;
use spindle::network::controller::{SpikingController, SpikingOptions};
use spindle::network::spec::{NetworkSpec, Scaling};
use spindle::record::TraceRecorder;
use spindle::sim::closed_loop::{run_closed_loop, NoiseSource, RateController};

/// Least-squares slope of log y against log x.
fn log_slope(x: &[f64], y: &[f64]) -> f64 {
    let lx: Vec<f64> = x.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
    let (mx, my) = (stats::mean(&lx), stats::mean(&ly));
    let num: f64 = lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum();
    let den: f64 = lx.iter().map(|a| (a - mx) * (a - mx)).sum();
    num / den
}

#[test]
fn theta_difference_falls_as_one_over_n() {
    // One realisation's slope scatters by ±0.15 (seeds 17–22: −1.12 … −1.66), and any change
    // to spike timing, even within the engine's tolerance, draws another realisation. So the
    // slope is that of the geometric mean over four seeds: −1.41 measured since the roots take
    // their own curvatures (−1.50 before, −1.35 before the afferent pools were scheduled in
    // closed form, same seeds).
    let sizes = [50usize, 100, 200, 400];
    let seeds = [17u64, 18, 19, 20];
    let mut log_mean = [0.0f64; 4];
    for &seed in &seeds {
        let (diffs, rates) = differences_over_sizes(&sizes, seed);
        eprintln!(
            "seed {seed}, N {sizes:?}: θ RMS difference {diffs:?} deg; recurrent Hz {rates:?}"
        );
        for (m, d) in log_mean.iter_mut().zip(&diffs) {
            *m += d.ln() / seeds.len() as f64;
        }
        // Constant rate per neuron (within a factor 2 over an 8× range of N).
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), r| (a.min(*r), b.max(*r)));
        assert!(hi < 2.0 * lo, "{rates:?}");
    }
    let mean: Vec<f64> = log_mean.iter().map(|l| l.exp()).collect();
    let ns: Vec<f64> = sizes.iter().map(|&n| n as f64).collect();
    let slope = log_slope(&ns, &mean);
    eprintln!("geometric mean {mean:?} deg, slope {slope:.2}");
    for w in mean.windows(2) {
        assert!(w[1] < w[0], "{mean:?}");
    }
    assert!((-1.7..=-0.7).contains(&slope), "slope {slope}");
}

/// RMS θ difference (deg) from the rate reference on the same noise, and the recurrent rate
/// (Hz), for each network size.
fn differences_over_sizes(sizes: &[usize], seed: u64) -> (Vec<f64>, Vec<f64>) {
    let c = spiking_support::cip(1e-2, 10.0);
    let x_bar = c.design.equilibrium(&c.target).unwrap();
    let mut rate = RateController::new(&c.design, &c.target, &x_bar);
    let mut rec_r = TraceRecorder::new(2, 1, 1);
    let mut noise = NoiseSource::new(&c.design.noise, seed);
    run_closed_loop(
        &c.setup.plant,
        &c.design,
        &c.setup.sensing,
        &mut rate,
        &mut noise,
        &c.setup.loop_spec,
        x_bar.as_slice(),
        &mut rec_r,
    )
    .unwrap();

    // ‖Γ_i‖ = 10/N (0.1 at N = 100), pools N/4 per sign with γ = 7.5/n (afferent) and 5/n
    // (motor), so every layer's error shrinks with N at a constant rate per neuron.
    let mut base = NetworkSpec::shipped("default").unwrap();
    base.scaling = Scaling::InverseN;
    base.recurrent.resolution = 10.0;
    base.afferent.resolution = 7.5;
    base.motor.resolution = 5.0;
    base.afferent.neurons_per_sign = 25;
    base.motor.neurons_per_sign = 25;
    let mut diffs = Vec::new();
    let mut rates = Vec::new();
    for &n in sizes {
        let spec = base.resized(n, n as f64 / 100.0);
        let net = compile_controller(&c.design, 0.01, &c.target, &spec).unwrap();
        let mut ctl = SpikingController::new(
            net,
            0.01,
            SpikingOptions {
                stats_from_s: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        let mut rec = TraceRecorder::new(2, 1, 1);
        let mut noise = NoiseSource::new(&c.design.noise, seed);
        let out = run_closed_loop(
            &c.setup.plant,
            &c.design,
            &c.setup.sensing,
            &mut ctl,
            &mut noise,
            &c.setup.loop_spec,
            x_bar.as_slice(),
            &mut rec,
        )
        .unwrap();
        assert!(!out.fell, "N = {n} fell");
        diffs.push(stats::rms_difference(&rec.balance_angle, &rec_r.balance_angle).to_degrees());
        rates.push(ctl.layer_stats()[1].rate_hz);
    }
    (diffs, rates)
}
