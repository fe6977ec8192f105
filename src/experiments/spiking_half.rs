//! The spiking half of a balance sweep (`[spiking]` in the experiment config): selected
//! (σ, seed) points of the rate sweep rerun with the compiled spike coding network on the
//! same noise (the noise stream depends on the seed index only, σ scales it), summarised per
//! σ in the same rows as the rate runs.

use super::compare::resolve_network;
use super::store::PointStore;
use super::sweep::{aggregate, noise_seed, run_point_with, RunResult, Setup, SigmaRow};
use crate::config::ExperimentConfig;
use crate::error::Result;
use crate::network::compile::compile_controller;
use crate::network::controller::{SpikingController, SpikingOptions};
use crate::network::spec::NetworkSpec;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// The spiking runs of a sweep, summarised like the rate runs.
#[derive(Clone, Debug, Serialize)]
pub struct SpikingHalf {
    pub network: String,
    pub recurrent_neurons: usize,
    /// Rows for the σ that were run (grid order).
    pub rows: Vec<SigmaRow>,
    /// Smallest σ at which a spiking run fell.
    pub first_fall_sigma: Option<f64>,
    /// Largest mean RMSD (deg) at a σ where no spiking run fell.
    pub largest_controlled_rmsd_deg: Option<f64>,
    /// Same-noise example: σ, and the balance-angle traces (rad) of the rate and the spiking
    /// run at that σ with seed 0 (the upright spiking run nearest the rate example σ).
    pub example_sigma: Option<f64>,
    #[serde(skip)]
    pub example_traces: Option<(Vec<f64>, Vec<f64>)>,
    #[serde(skip)]
    pub runs: Vec<RunResult>,
}

/// The network spec a `[spiking]` section names (paths were resolved by the loader).
pub fn spec_of(cfg: &ExperimentConfig) -> Result<Option<NetworkSpec>> {
    let Some(sp) = &cfg.spiking else {
        return Ok(None);
    };
    let mut spec = resolve_network(&sp.network, None)?;
    if let Some(n) = sp.neurons {
        spec.recurrent.neurons = n;
        spec.validate()?;
    }
    Ok(Some(spec))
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

/// Runs the spiking half (None without a `[spiking]` section), in parallel, results in grid
/// order whatever the thread count.
pub fn run(
    cfg: &ExperimentConfig,
    setup: &Setup,
    rate_runs: &[RunResult],
    example_sigma: f64,
    out: Option<&Path>,
    progress: &(dyn Fn() + Sync),
) -> Result<Option<SpikingHalf>> {
    let Some(spec) = spec_of(cfg)? else {
        return Ok(None);
    };
    // Finished points are kept in `<out>/points_spiking`, so a rerun resumes.
    let store = out.map(|o| PointStore::open_spiking(o, cfg)).transpose()?;
    let sigmas = cfg.sigma_grid();
    let pts = points(cfg);
    let dt = setup.loop_spec.dt_s;
    let runs: Vec<RunResult> = pts
        .par_iter()
        .map(|&(i, k)| {
            let stored = store.as_ref().map(|s| s.load(i, k)).transpose()?.flatten();
            if let Some(done) = stored.filter(|r| r.seed == noise_seed(cfg.sweep.seed, k)) {
                progress();
                return Ok(done);
            }
            let design = setup.design(cfg, sigmas[i])?;
            let net = compile_controller(&design, dt, &setup.target, &spec)?;
            let opts = SpikingOptions {
                stats_from_s: setup.loop_spec.warmup_s,
                raster_window_s: None,
                silencing: None,
            };
            let ctl = SpikingController::new(net, dt, opts)?;
            let r = run_point_with(cfg, setup, &design, i, k, sigmas[i], ctl)?;
            if let Some(s) = &store {
                s.save(&r)?;
            }
            progress();
            Ok(r)
        })
        .collect::<Result<_>>()?;
    let rows: Vec<SigmaRow> = aggregate(&sigmas, &runs)
        .into_iter()
        .filter(|r| r.runs > 0)
        .collect();
    let first_fall_sigma = rows.iter().find(|r| r.fell_fraction > 0.0).map(|r| r.sigma);
    let largest_controlled_rmsd_deg = rows
        .iter()
        .filter(|r| r.fell_fraction == 0.0 && r.rmsd_deg_mean.is_finite())
        .map(|r| r.rmsd_deg_mean)
        .reduce(f64::max);
    let example = runs
        .iter()
        .filter(|r| r.seed_index == 0 && !r.fell && !r.theta.is_empty())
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
    Ok(Some(SpikingHalf {
        network: spec.name.clone(),
        recurrent_neurons: spec.recurrent.neurons,
        rows,
        first_fall_sigma,
        largest_controlled_rmsd_deg,
        example_sigma: example.as_ref().map(|e| e.0),
        example_traces: example.map(|e| e.1),
        runs,
    }))
}
