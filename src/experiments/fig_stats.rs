//! Grid- and seed-count-independent statistics of a balance sweep (Fig. 2 and Fig. 4), each
//! with a 95 % interval over seeds.
//!
//! The seeds are the independent units: under common random numbers (a seed's noise is the
//! same at every σ, σ only scales it) each seed j has
//! - a critical σ*_j, the first grid σ at which it falls, known to lie in (σ_{i−1}, σ_i];
//! - a largest controlled RMSD R_j, its RMSD at σ_{i−1}, the last grid σ before that fall;
//! - a curve of proportion of time outside, p_j(σ).
//!
//! From these:
//! - `first_lost_sigma`: the σ at which a run's fall probability crosses 50 % (median of σ*),
//!   from a logistic in ln σ fitted to the interval-censored σ*_j, profile-likelihood interval.
//!   `first_fall_sigma_for_runs` gives the σ of the first fall among n runs (median of the
//!   minimum of n thresholds: the quantile 1 − ½^{1/n}), which falls as n grows.
//! - `largest_controlled_rmsd_deg`: the median of R_j, distribution-free interval. It is biased
//!   low by at most one grid step of RMSD (≈ (10^{1/per_decade})^{1/2} for RMSD ∝ √σ).
//! - `outside_1pct_sigma`: where the mean over seeds of p_j(σ) first reaches 1 %, bootstrap
//!   over seeds.
//! - `first_exit`: the CoG's first exit from the area of support (bicycle: the steer's first
//!   pass beyond the critical angle) is a rare event whose first σ falls as seeds × duration
//!   grow. Per σ, first exits are counted against the recorded time at risk (until the exit,
//!   a fall or the end), giving an exit rate λ(σ) per second with its exact Poisson interval.
//!   Rice's formula for a Gaussian angle with RMSD² ∝ σ gives λ(σ) = exp(a − c/σ), fitted by
//!   Poisson likelihood to every σ up to where half the runs exit (zero counts included);
//!   the median first exit over an exposure of S seconds (n runs × duration) is at the σ where
//!   λ(σ) S = ln 2, reported for several n with a profile-likelihood interval.

use super::sweep::{RunResult, SweepOutput};
use crate::analysis::intervals::{
    crossing_bootstrap, fit_threshold_quantile, median_interval, poisson_rate, Censored, Estimate,
    RiceRate,
};
use crate::config::ExperimentConfig;
use serde::Serialize;

/// The statistics of one sweep (flattened into `report.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Statistics {
    /// σ at which a run of `sim.duration_s` falls with probability 50 % (logistic fit in ln σ
    /// to the per-seed first-fall σ; profile-likelihood interval). `null` if no seed fell
    /// or every seed fell at the grid's first σ.
    pub first_lost_sigma: Option<Estimate>,
    /// Logistic scale of the fall probability in ln σ (P goes from 27 % to 73 % over ±scale).
    pub fall_probability_scale_ln_sigma: Option<f64>,
    /// Median σ of the first fall among n runs, for several n.
    pub first_fall_sigma_for_runs: Vec<RunsEstimate>,
    /// Median over seeds of the RMSD (deg) at the last grid σ before the seed first falls.
    pub largest_controlled_rmsd_deg: Option<Estimate>,
    /// Seeds that never fell on the grid (their R_j counts as above every other).
    pub seeds_never_fell: usize,
    /// Seeds that fell at some σ but not at a larger one (non-monotone under common noise).
    pub non_monotone_seeds: usize,
    /// σ at which the expected proportion of time outside the limit interval (fallen time
    /// counted outside) first reaches 1 %.
    pub outside_1pct_sigma: Option<Estimate>,
    pub first_exit: FirstExit,
}

/// An estimate for n runs of the experiment's duration.
#[derive(Clone, Debug, Serialize)]
pub struct RunsEstimate {
    pub runs: usize,
    pub sigma: Estimate,
}

/// The first exit from the limit interval as a function of exposure.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FirstExit {
    /// Recorded duration of one run (s).
    pub duration_s: f64,
    /// Per σ: first exits, time at risk, and the exit rate.
    pub rates: Vec<ExitRate>,
    /// λ(σ) = exp(a − c/σ) fitted to the rare-exit part of `rates` (Rice's formula with
    /// RMSD² ∝ σ); `null` if no run exited.
    pub rate_fit: Option<RateFit>,
    /// The median σ of the first exit over n runs (exposure n × duration), for several n.
    pub sigma_for_runs: Vec<ExitAtExposure>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RateFit {
    /// a: ln of the rate's large-σ limit (per second).
    pub ln_rate_limit_per_s: f64,
    /// c (units of σ).
    pub c_sigma: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct ExitRate {
    pub sigma: f64,
    pub exits: usize,
    pub runs: usize,
    pub exposure_s: f64,
    /// First exits per second of time at risk, exact Poisson interval.
    pub rate_per_s: Estimate,
}

#[derive(Clone, Debug, Serialize)]
pub struct ExitAtExposure {
    pub runs: usize,
    pub exposure_s: f64,
    /// σ where the fitted λ(σ) × exposure = ln 2; profile-likelihood interval.
    pub sigma: Option<Estimate>,
    /// Mean RMSD (deg) of the upright runs, interpolated at that σ (log–log).
    pub rmsd_deg: Option<f64>,
}

/// Bootstrap resamples of the proportion-outside crossing.
const RESAMPLES: usize = 2000;

/// The run counts for which n-run statistics are quoted: one run (the paper's single run per
/// σ), 8, this sweep's seeds and 64.
fn run_counts(seeds: usize) -> Vec<usize> {
    let mut n = vec![1, 8, seeds, 64];
    n.sort_unstable();
    n.dedup();
    n
}

/// Computes the statistics of a complete sweep.
pub fn compute(cfg: &ExperimentConfig, sweep: &SweepOutput) -> Statistics {
    let sigmas = &sweep.sigmas;
    let seeds = cfg.sweep.seeds as usize;
    let dt_s = cfg.control.dt_s;
    let ln_sigma: Vec<f64> = sigmas.iter().map(|s| s.ln()).collect();
    let step_ln = 10f64.ln() / cfg.sweep.per_decade as f64;
    // runs[j][i]: seed j at σ index i.
    let mut by_seed: Vec<Vec<Option<&RunResult>>> = vec![vec![None; sigmas.len()]; seeds];
    for r in &sweep.runs {
        if r.seed_index < seeds && r.sigma_index < sigmas.len() {
            by_seed[r.seed_index][r.sigma_index] = Some(r);
        }
    }
    let mut stats = Statistics::default();
    let mut thresholds = Vec::new();
    let mut largest = Vec::new();
    for runs in &by_seed {
        // A failed simulation did not keep the body up either: it counts as lost here (its
        // own fraction is in the rows).
        let fell: Vec<bool> = runs
            .iter()
            .map(|r| r.is_some_and(|r| !r.upright()))
            .collect();
        let first = fell.iter().position(|f| *f);
        if let Some(i) = first {
            if fell[i..].iter().any(|f| !*f) {
                stats.non_monotone_seeds += 1;
            }
        }
        let cell = match first {
            Some(0) => Censored {
                lo: f64::NEG_INFINITY,
                hi: ln_sigma[0],
            },
            Some(i) => Censored {
                lo: ln_sigma[i - 1],
                hi: ln_sigma[i],
            },
            None => Censored {
                lo: *ln_sigma.last().unwrap_or(&0.0),
                hi: f64::INFINITY,
            },
        };
        thresholds.push(cell);
        largest.push(match first {
            Some(0) => f64::NEG_INFINITY,
            Some(i) => runs[i - 1].map_or(f64::NAN, |r| r.rmsd_deg),
            None => {
                stats.seeds_never_fell += 1;
                f64::INFINITY
            }
        });
    }
    let to_sigma = |e: Estimate| Estimate {
        estimate: e.estimate.exp(),
        ci_low: e.ci_low.map(f64::exp),
        ci_high: e.ci_high.map(f64::exp),
        ..e
    };
    let quantile = |p: f64| {
        fit_threshold_quantile(&thresholds, p, 0.05 * step_ln).map(|f| {
            (
                Estimate {
                    estimate: f.quantile.exp(),
                    ci_low: f.ci_low.map(f64::exp),
                    ci_high: f.ci_high.map(f64::exp),
                    level: 0.95,
                    method: "logistic fit in ln sigma to interval-censored per-seed first-fall \
                             sigma; profile-likelihood interval",
                    n: thresholds.len(),
                },
                f.scale,
            )
        })
    };
    if let Some((e, scale)) = quantile(0.5) {
        stats.first_lost_sigma = Some(e);
        stats.fall_probability_scale_ln_sigma = Some(scale);
    }
    stats.first_fall_sigma_for_runs = run_counts(seeds)
        .into_iter()
        .filter_map(|n| {
            let p = 1.0 - 0.5f64.powf(1.0 / n as f64);
            quantile(p).map(|(sigma, _)| RunsEstimate { runs: n, sigma })
        })
        .collect();
    stats.largest_controlled_rmsd_deg =
        median_interval(&largest).filter(|e| e.estimate.is_finite());
    let curves: Vec<Vec<f64>> = by_seed
        .iter()
        .map(|runs| {
            runs.iter()
                .map(|r| r.map_or(f64::NAN, |r| r.proportion_outside))
                .collect()
        })
        .collect();
    stats.outside_1pct_sigma =
        crossing_bootstrap(&ln_sigma, &curves, 0.01, RESAMPLES, cfg.sweep.seed).map(to_sigma);
    stats.first_exit = first_exit(cfg, sweep, dt_s);
    stats
}

fn first_exit(cfg: &ExperimentConfig, sweep: &SweepOutput, dt_s: f64) -> FirstExit {
    let duration_s = cfg.sim.duration_s;
    let rates: Vec<ExitRate> = sweep
        .sigmas
        .iter()
        .enumerate()
        .filter_map(|(i, &sigma)| {
            let here: Vec<&RunResult> = sweep.runs.iter().filter(|r| r.sigma_index == i).collect();
            let exits = here.iter().filter(|r| r.first_outside_s.is_some()).count();
            // Time at risk: until the exit (its sample included), a fall, or the end.
            let exposure_s: f64 = here
                .iter()
                .map(|r| match r.first_outside_s {
                    Some(t) => t + dt_s,
                    None => r.samples as f64 * dt_s,
                })
                .sum();
            poisson_rate(exits as u64, exposure_s).map(|rate_per_s| ExitRate {
                sigma,
                exits,
                runs: here.len(),
                exposure_s,
                rate_per_s,
            })
        })
        .collect();
    // Rice's form holds while exits are rare: fit up to the first σ where half the runs exit.
    let rare = rates
        .iter()
        .position(|r| 2 * r.exits >= r.runs)
        .map_or(rates.len(), |i| i + 1);
    let fit = RiceRate::fit(
        &rates[..rare].iter().map(|r| r.sigma).collect::<Vec<_>>(),
        &rates[..rare]
            .iter()
            .map(|r| r.exits as u64)
            .collect::<Vec<_>>(),
        &rates[..rare]
            .iter()
            .map(|r| r.exposure_s)
            .collect::<Vec<_>>(),
    );
    let rmsd: Vec<(f64, f64)> = sweep
        .rows
        .iter()
        .filter(|r| r.rmsd_deg_mean.is_finite() && r.rmsd_deg_mean > 0.0)
        .map(|r| (r.sigma.ln(), r.rmsd_deg_mean.ln()))
        .collect();
    let sigma_for_runs = run_counts(cfg.sweep.seeds as usize)
        .into_iter()
        .map(|runs| {
            let exposure_s = runs as f64 * duration_s;
            let sigma = fit
                .as_ref()
                .and_then(|f| f.sigma_for_exposure(exposure_s, cfg.sweep.seeds as usize));
            let rmsd_deg = sigma
                .as_ref()
                .and_then(|e| interpolate(&rmsd, e.estimate.ln()).map(f64::exp));
            ExitAtExposure {
                runs,
                exposure_s,
                sigma,
                rmsd_deg,
            }
        })
        .collect();
    FirstExit {
        duration_s,
        rate_fit: fit.map(|f| RateFit {
            ln_rate_limit_per_s: f.a,
            c_sigma: f.c,
        }),
        rates,
        sigma_for_runs,
    }
}

/// Linear interpolation in sorted (x, y) pairs; `None` outside their range.
fn interpolate(xy: &[(f64, f64)], x: f64) -> Option<f64> {
    let k = xy.iter().position(|p| p.0 >= x)?;
    if k == 0 {
        return (xy[0].0 == x).then_some(xy[0].1);
    }
    let (a, b) = (xy[k - 1], xy[k]);
    Some(a.1 + (x - a.0) / (b.0 - a.0) * (b.1 - a.1))
}
