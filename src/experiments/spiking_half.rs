//! The spiking half of a balance sweep (`[spiking]` in the experiment config): selected
//! (σ, seed) points of the rate sweep rerun with the compiled spike coding network on the
//! same noise (the noise stream depends on the seed index only, σ scales it), summarised per
//! σ in the same rows as the rate runs.

use super::diagnostics::{Diagnostics, Injected};
use super::raster::{RasterPlan, RasterRun, RecordedSpikes};
use super::sweep::{aggregate, run_point_with, RunResult, Setup, SigmaRow};
use crate::config::ExperimentConfig;
use crate::control::lqg::LqgDesign;
use crate::error::Result;
use crate::network::compile::compile_controller;
use crate::network::controller::{SpikingController, SpikingOptions};
use crate::network::spec::NetworkSpec;

pub use super::report::SpikingHalf;

/// The network a `[spiking]` section runs (resolved when the config was loaded).
pub fn spec_of(cfg: &ExperimentConfig) -> Result<Option<NetworkSpec>> {
    cfg.spiking
        .as_ref()
        .map(crate::config::SpikingSection::network_spec)
        .transpose()
}

/// Estimated core-seconds of one spiking closed loop per simulated second on `plant`.
///
/// Cost model, calibrated on this engine (2026-12-18) by the CIP scaling study (σ = 1e-2,
/// default network, all 27 (rule, N) rows from N = 10 to 100 000, pools of 2 to 25 000 per
/// sign) and by 3 s runs of the seven shipped bicycle networks:
/// - spikes per second per layer ≈ k / (its decoder norm): k = 21 recurrent, 231 afferent,
///   86 motor (normalised coordinates make k independent of σ and N; the bicycles' layers
///   measured k = 5–70, 190–255 and 200–7 000);
/// - a pool spike (afferent or motor, scheduled in closed form) costs ≈ 2 µs; a recurrent
///   spike 2 µs on the CIP and 10 µs on the bicycles (their 6-D search), times
///   (1 + N/25 000) for the tree's size (caches); plus 0.1 µs per recurrent neuron and 1 ms
///   per simulated second (control periods, plant, rate loop).
///
/// Within a factor ≈ 2 of the CIP rows and ≈ 3.5 of the bicycle runs (0.2–3.6 s per
/// simulated second), which is what a shard plan needs.
pub fn cost_per_sim_s(spec: &NetworkSpec, plant: &str) -> f64 {
    let per_recurrent_spike_s = if plant == "cip" { 2e-6 } else { 10e-6 };
    let norm = |v: f64| v.max(1e-12);
    let n = spec.recurrent.neurons as f64;
    let recurrent = 21.0 / norm(spec.recurrent_decoder_norm());
    let pools = 231.0 / norm(spec.afferent_decoder()) + 86.0 / norm(spec.motor_decoder());
    let per_s =
        1e-3 + 1e-7 * n + recurrent * per_recurrent_spike_s * (1.0 + n / 25_000.0) + pools * 2e-6;
    per_s.min(1e9)
}

/// The (σ index, seed index) points of the spiking half, grid order.
pub fn points(cfg: &ExperimentConfig) -> Vec<(usize, usize)> {
    let Some(sp) = &cfg.spiking else {
        return Vec::new();
    };
    let max = sp.sigma_max.unwrap_or(f64::INFINITY) * (1.0 + 1e-9);
    cfg.sigma_grid()
        .iter()
        .enumerate()
        .filter(|(i, s)| i % sp.sigma_stride as usize == 0 && **s <= max)
        .flat_map(|(i, _)| (0..sp.seeds as usize).map(move |k| (i, k)))
        .collect()
}

/// The raster of the spiking half (module [`super::raster`]): its plan and the (σ index,
/// seed index) of the run it records, or None (no `[spiking]`, or `raster = "none"`).
///
/// Default run: the spiking half's median σ (the lower of the two middle ones), seed 0; a
/// representative operating point, neither the quietest nor the noisiest run.
/// `[output] raster_sigma` picks the nearest σ of the spiking half, `raster_seed` the seed.
pub fn raster_choice(cfg: &ExperimentConfig) -> Option<(RasterPlan, usize, usize)> {
    let o = &cfg.output;
    let plan = RasterPlan::new(
        o.raster.unwrap_or_default(),
        o.raster_window_s
            .unwrap_or_else(super::raster::default_window_s),
        cfg.sim.duration_s,
        cfg.control.dt_s,
    )?;
    let grid = cfg.sigma_grid();
    let mut indices: Vec<usize> = points(cfg).into_iter().map(|(i, _)| i).collect();
    indices.dedup();
    let sigmas: Vec<f64> = indices.iter().map(|&i| grid[i]).collect();
    let at = match o.raster_sigma {
        Some(want) => super::raster::nearest_log(&sigmas, want),
        None => sigmas.len().saturating_sub(1) / 2,
    };
    Some((plan, *indices.get(at)?, o.raster_seed.unwrap_or(0) as usize))
}

/// The key of spiking point (σ index `i`, seed index `j`).
pub fn point_key(i: usize, j: usize) -> String {
    format!("spiking_s{i:03}_r{j:03}")
}

/// Reruns spiking point (`i`, `j`) storing its spikes for `plan`.
pub fn record_raster(
    cfg: &ExperimentConfig,
    setup: &Setup,
    design: &LqgDesign,
    spec: &NetworkSpec,
    (i, j): (usize, usize),
    plan: RasterPlan,
) -> Result<RecordedSpikes> {
    let key = point_key(i, j);
    super::raster::record(
        &RasterRun {
            setup,
            design,
            spec,
            noise_seed: super::sweep::noise_seed(cfg.sweep.seed, j),
            silencing: None,
            of: &key,
        },
        plan,
    )
}

/// Runs one spiking point on exactly the rate point's noise.
pub fn run_point(
    cfg: &ExperimentConfig,
    setup: &Setup,
    design: &LqgDesign,
    spec: &NetworkSpec,
    i: usize,
    k: usize,
    sigma: f64,
) -> Result<RunResult> {
    let dt = setup.loop_spec.dt_s;
    let net = compile_controller(design, dt, &setup.target, spec)?;
    let opts = SpikingOptions {
        stats_from_s: setup.loop_spec.warmup_s,
        raster_window_s: None,
        silencing: None,
    };
    let ctl = SpikingController::new(net, dt, opts)?;
    let diagnostics = cfg.spiking.as_ref().and_then(|s| s.diagnostics.as_ref());
    let at_s = Diagnostics::runaway_at_s(diagnostics, sigma);
    run_point_with(
        cfg,
        setup,
        design,
        i,
        k,
        sigma,
        Injected::new(ctl, at_s, dt),
    )
}

/// Summarises the spiking runs (grid order) beside the rate runs.
pub fn summarise(
    spec: &NetworkSpec,
    sigmas: &[f64],
    runs: Vec<RunResult>,
    rate_runs: &[RunResult],
    example_sigma: f64,
) -> SpikingHalf {
    let rows: Vec<SigmaRow> = aggregate(sigmas, &runs)
        .into_iter()
        .filter(|r| r.runs > 0)
        .collect();
    let first_fall_sigma = rows.iter().find(|r| r.fell_fraction > 0.0).map(|r| r.sigma);
    let largest_controlled_rmsd_deg = rows
        .iter()
        .filter(|r| r.fell_fraction == 0.0 && r.failed_fraction == 0.0)
        .filter(|r| r.rmsd_deg_mean.is_finite())
        .map(|r| r.rmsd_deg_mean)
        .reduce(f64::max);
    let example = runs
        .iter()
        .filter(|r| r.seed_index == 0 && r.upright() && !r.theta.is_empty())
        .min_by(|a, b| {
            let d = |r: &RunResult| (r.sigma.ln() - example_sigma.ln()).abs();
            d(a).total_cmp(&d(b))
        })
        .and_then(|s| {
            rate_runs
                .iter()
                .find(|r| r.sigma_index == s.sigma_index && r.seed_index == 0)
                .map(|r| (s.sigma, (r.theta.clone(), s.theta.clone())))
        });
    SpikingHalf {
        network: spec.name.clone(),
        recurrent_neurons: spec.recurrent.neurons,
        rows,
        first_fall_sigma,
        largest_controlled_rmsd_deg,
        example_sigma: example.as_ref().map(|e| e.0),
        example_traces: example.map(|e| e.1),
        runs,
    }
}
