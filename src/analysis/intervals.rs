//! Estimates with confidence intervals over independent replicates (seeds), for statistics
//! that must not depend on the σ grid or on how many seeds were run.
//!
//! Under common random numbers a seed's noise is the same at every σ, so the seeds, not the
//! (σ, seed) points, are the independent units: each seed has one critical σ (the first grid
//! σ at which it falls), known only to lie between two grid points. Everything here therefore
//! works per seed:
//! - [`fit_threshold_quantile`]: a logistic distribution of ln σ* (so P(fall | σ) is a
//!   logistic in ln σ), fitted by maximum likelihood to the interval-censored per-seed
//!   thresholds, with a profile-likelihood interval for any quantile (p = 0.5: the σ at which
//!   the fall probability crosses 50 %).
//! - [`median_interval`]: the sample median with the distribution-free order-statistic
//!   interval (exact coverage ≥ the level for any continuous distribution).
//! - [`crossing_bootstrap`]: where the mean over seeds of a per-seed curve first crosses a
//!   level (e.g. the expected proportion of time outside crossing 1 %), with a percentile
//!   bootstrap interval that resamples whole seeds.
//! - [`poisson_rate`]: a rate of rare events (first exits per second of exposure) with the
//!   exact (Garwood) interval, the basis for expressing a first exit as a function of
//!   seeds × duration.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// χ²₁ quantile at 0.95: the profile-likelihood drop of a 95 % interval is half of it.
const CHI2_1_95: f64 = 3.841_458_820_694_124;

/// A point estimate with its two-sided confidence interval. A side is `None` when the data
/// do not bound it (e.g. no seed fell above the grid's top).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Estimate {
    pub estimate: f64,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Nominal coverage of the interval (0.95).
    pub level: f64,
    /// How the interval was obtained.
    pub method: &'static str,
    /// Independent replicates (seeds) behind it.
    pub n: usize,
}

impl Estimate {
    /// Whether the interval contains `v` (an open side contains everything on that side).
    pub fn covers(&self, v: f64) -> bool {
        self.ci_low.is_none_or(|lo| lo <= v) && self.ci_high.is_none_or(|hi| v <= hi)
    }

    /// "est [lo, hi]" rounded to the interval (see [`quote`]).
    pub fn quote(&self) -> String {
        quote(self.estimate, self.ci_low, self.ci_high)
    }
}

/// Formats `est [lo, hi]` with no more digits than the interval supports: everything is
/// rounded at the decade of the smaller half-width's leading digit (one significant digit of
/// uncertainty). An open side prints as `?`.
pub fn quote(est: f64, lo: Option<f64>, hi: Option<f64>) -> String {
    let half = [lo.map(|l| est - l), hi.map(|h| h - est)]
        .into_iter()
        .flatten()
        .filter(|w| *w > 0.0 && w.is_finite())
        .fold(f64::INFINITY, f64::min);
    let scale = if half.is_finite() {
        half
    } else {
        est.abs() / 10.0
    };
    let exp = if scale > 0.0 {
        scale.log10().floor() as i32
    } else {
        0
    };
    let fmt = |v: f64| -> String {
        if exp < 0 && est.abs() >= 1e-3 && est.abs() < 1e5 {
            format!("{:.*}", (-exp) as usize, v)
        } else if exp >= 0 && est.abs() < 1e5 && est.abs() >= 1.0 {
            let unit = 10f64.powi(exp);
            format!("{:.0}", (v / unit).round() * unit)
        } else {
            // Scientific: keep the digits down to the uncertainty's decade.
            let lead = if est != 0.0 {
                est.abs().log10().floor() as i32
            } else {
                exp
            };
            format!("{:.*e}", (lead - exp).max(0) as usize, v)
        }
    };
    let side = |v: Option<f64>| v.map(fmt).unwrap_or_else(|| "?".into());
    format!("{} [{}, {}]", fmt(est), side(lo), side(hi))
}

/// Where one replicate's threshold lies: in (lo, hi], either side possibly infinite
/// (−∞: it already failed at the grid's first point; +∞: it never failed on the grid).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Censored {
    pub lo: f64,
    pub hi: f64,
}

fn logistic_cdf(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// Log-likelihood of interval-censored data (each cell with its count) under a logistic(μ, s)
/// distribution.
fn log_likelihood(data: &[(Censored, f64)], mu: f64, s: f64) -> f64 {
    data.iter()
        .map(|(c, count)| {
            let f = |x: f64| {
                if x == f64::NEG_INFINITY {
                    0.0
                } else if x == f64::INFINITY {
                    1.0
                } else {
                    logistic_cdf((x - mu) / s)
                }
            };
            // Upper tails by symmetry, so a mass far above the fit does not round to 0.
            let p = if c.lo.is_finite() && (c.lo - mu) > 0.0 {
                let g = |x: f64| {
                    if x.is_finite() {
                        logistic_cdf((mu - x) / s)
                    } else {
                        0.0
                    }
                };
                g(c.lo) - g(c.hi)
            } else {
                f(c.hi) - f(c.lo)
            };
            count * p.max(1e-300).ln()
        })
        .sum()
}

/// Maximum of a unimodal-ish function on [a, b]: a coarse scan, then golden section around
/// the best scan point. Returns (argmax, max).
fn maximise(f: impl Fn(f64) -> f64, a: f64, b: f64, scan: usize) -> (f64, f64) {
    let step = (b - a) / scan as f64;
    let (mut best, mut best_v) = (a, f(a));
    for i in 1..=scan {
        let x = a + step * i as f64;
        let v = f(x);
        if v > best_v {
            best = x;
            best_v = v;
        }
    }
    let (mut lo, mut hi) = ((best - step).max(a), (best + step).min(b));
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = hi - r * (hi - lo);
    let mut x2 = lo + r * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..40 {
        if f1 < f2 {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        } else {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        }
    }
    let (x, v) = if f1 > f2 { (x1, f1) } else { (x2, f2) };
    if v >= best_v {
        (x, v)
    } else {
        (best, best_v)
    }
}

/// Fit of a logistic threshold distribution: the p-quantile of the threshold (in the data's
/// units, e.g. ln σ), its profile-likelihood interval, and the fitted scale.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantileFit {
    pub quantile: f64,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Fitted logistic scale s (the fall probability goes from 27 % to 73 % over ±s).
    pub scale: f64,
    pub log_likelihood: f64,
}

/// Fits a logistic distribution to interval-censored thresholds and returns its p-quantile
/// q_p = μ + s ln(p/(1 − p)) with a 95 % profile-likelihood interval: the q whose profile
/// log-likelihood (maximised over s) lies within χ²₁(0.95)/2 of the maximum. `min_scale`
/// bounds s from below (when every threshold falls in one grid cell the data cannot tell s
/// from 0; a fraction of the grid step is the natural floor). `None` if no threshold is bounded
/// on both sides by the data (all never failed, or all failed at the first point).
pub fn fit_threshold_quantile(data: &[Censored], p: f64, min_scale: f64) -> Option<QuantileFit> {
    let finite: Vec<f64> = data
        .iter()
        .flat_map(|c| [c.lo, c.hi])
        .filter(|x| x.is_finite())
        .collect();
    let any_failed = data.iter().any(|c| c.hi.is_finite());
    let any_survived = data.iter().any(|c| c.lo.is_finite());
    let p_ok = 0.0 < p && p < 1.0;
    if finite.is_empty() || !any_failed || !any_survived || !p_ok {
        return None;
    }
    // Seeds censored to the same grid cell share one term (grids have few cells).
    let mut cells: Vec<(Censored, f64)> = Vec::new();
    for c in data {
        match cells.iter_mut().find(|(d, _)| d == c) {
            Some((_, k)) => *k += 1.0,
            None => cells.push((*c, 1.0)),
        }
    }
    let data = &cells[..];
    let xmin = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let xmax = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = (xmax - xmin).max(min_scale * 10.0);
    let logit_p = (p / (1.0 - p)).ln();
    let (eta_lo, eta_hi) = (min_scale.ln(), (10.0 * span).ln());
    // Profile over the scale at a fixed quantile q.
    let profile = |q: f64| -> (f64, f64) {
        let (eta, v) = maximise(
            |eta| {
                let s = eta.exp();
                log_likelihood(data, q - s * logit_p, s)
            },
            eta_lo,
            eta_hi,
            12,
        );
        (eta.exp(), v)
    };
    let (q_lo, q_hi) = (xmin - 2.0 * span, xmax + 2.0 * span);
    let (q_hat, l_max) = maximise(|q| profile(q).1, q_lo, q_hi, 48);
    let cut = l_max - CHI2_1_95 / 2.0;
    // Bisection for the profile crossing the cut between an inside and an outside point.
    let crossing = |inside: f64, limit: f64| -> Option<f64> {
        if profile(limit).1 > cut {
            return None;
        }
        let (mut a, mut b) = (inside, limit);
        for _ in 0..40 {
            let m = 0.5 * (a + b);
            if profile(m).1 > cut {
                a = m;
            } else {
                b = m;
            }
        }
        Some(0.5 * (a + b))
    };
    Some(QuantileFit {
        quantile: q_hat,
        ci_low: crossing(q_hat, q_lo),
        ci_high: crossing(q_hat, q_hi),
        scale: profile(q_hat).0,
        log_likelihood: l_max,
    })
}

/// P(Binomial(n, ½) ≤ k).
fn binomial_half_cdf(n: usize, k: usize) -> f64 {
    let mut term = 0.5f64.powi(n as i32);
    let mut sum = 0.0;
    for i in 0..=k.min(n) {
        sum += term;
        term *= (n - i) as f64 / (i + 1) as f64;
    }
    sum
}

/// The sample median with the distribution-free interval [x₍ₗ₎, x₍ₙ₊₁₋ₗ₎] (order statistics,
/// 1-based), l the largest with coverage 1 − 2 P(B ≤ l − 1) ≥ 95 %, B ~ Binomial(n, ½).
/// Values of `+∞` stand for right-censored replicates (known only to exceed every finite
/// value); an infinite bound or median is reported as open. `None` for no values; with fewer
/// than 6 values no interval reaches 95 % and both sides are open.
pub fn median_interval(values: &[f64]) -> Option<Estimate> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    let mut l = 0;
    while l < n / 2 && 1.0 - 2.0 * binomial_half_cdf(n, l) >= 0.95 {
        l += 1;
    }
    let finite = |x: f64| if x.is_finite() { Some(x) } else { None };
    let (lo, hi) = if l == 0 {
        (None, None)
    } else {
        (finite(v[l - 1]), finite(v[n - l]))
    };
    Some(Estimate {
        estimate: median,
        ci_low: lo,
        ci_high: hi,
        level: 0.95,
        method: "median over seeds; distribution-free order-statistic interval",
        n,
    })
}

/// First upward crossing of `level` by the piecewise-linear curve (x[i], y[i]), x increasing;
/// `None` if the curve starts above or never reaches the level.
pub fn first_crossing(x: &[f64], y: &[f64], level: f64) -> Option<f64> {
    let first = y.iter().position(|v| v.is_finite())?;
    if y[first] >= level {
        return None;
    }
    let mut prev = first;
    for i in first + 1..x.len().min(y.len()) {
        if !y[i].is_finite() {
            continue;
        }
        if y[i] >= level {
            let t = (level - y[prev]) / (y[i] - y[prev]);
            return Some(x[prev] + t * (x[i] - x[prev]));
        }
        prev = i;
    }
    None
}

/// Where the mean over replicates of per-replicate curves `curves[r][i]` (at abscissae `x[i]`)
/// first crosses `level`, with a 95 % percentile-bootstrap interval over replicates
/// (`resamples` draws, seeded). A resample that never crosses counts as above every crossing,
/// one that starts above as below; a side beyond the grid is open.
pub fn crossing_bootstrap(
    x: &[f64],
    curves: &[Vec<f64>],
    level: f64,
    resamples: usize,
    seed: u64,
) -> Option<Estimate> {
    let n = curves.len();
    if n == 0 {
        return None;
    }
    let mean_of = |pick: &[usize]| -> Vec<f64> {
        (0..x.len())
            .map(|i| pick.iter().map(|&r| curves[r][i]).sum::<f64>() / pick.len() as f64)
            .collect()
    };
    let all: Vec<usize> = (0..n).collect();
    let estimate = first_crossing(x, &mean_of(&all), level)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<f64> = (0..resamples)
        .map(|_| {
            let pick: Vec<usize> = (0..n).map(|_| rng.gen_range(0..n)).collect();
            let m = mean_of(&pick);
            match first_crossing(x, &m, level) {
                Some(c) => c,
                None if m
                    .iter()
                    .find(|v| v.is_finite())
                    .is_some_and(|v| *v >= level) =>
                {
                    f64::NEG_INFINITY
                }
                None => f64::INFINITY,
            }
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let k = ((q * resamples as f64).floor() as usize).min(resamples.saturating_sub(1));
        draws.get(k).copied().filter(|v| v.is_finite())
    };
    Some(Estimate {
        estimate,
        ci_low: at(0.025),
        ci_high: at(0.975),
        level: 0.95,
        method: "crossing of the mean over seeds; percentile bootstrap over seeds",
        n,
    })
}

/// P(Poisson(m) ≤ k) by direct summation (k is small here).
fn poisson_cdf(m: f64, k: u64) -> f64 {
    let mut term = (-m).exp();
    let mut sum = 0.0;
    for i in 0..=k {
        sum += term;
        term *= m / (i + 1) as f64;
    }
    sum.min(1.0)
}

/// A rate of events: `events` in `exposure` (e.g. first exits per second of recorded time),
/// with the exact two-sided 95 % (Garwood) interval: the rates whose Poisson mean puts 2.5 %
/// in each tail. Coverage is at least nominal. `None` for no exposure.
pub fn poisson_rate(events: u64, exposure: f64) -> Option<Estimate> {
    if !(exposure > 0.0 && exposure.is_finite()) {
        return None;
    }
    // Solve for the Poisson mean by bisection on a monotone tail probability.
    let solve = |tail: &dyn Fn(f64) -> f64, target: f64| -> f64 {
        let (mut a, mut b) = (0.0, 10.0 + 10.0 * events as f64);
        for _ in 0..200 {
            let m = 0.5 * (a + b);
            // `tail` decreases in the mean: above the target, the mean is too small.
            if tail(m) > target {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    };
    let lower = if events == 0 {
        0.0
    } else {
        // P(X ≥ k | m) = 2.5 %, i.e. P(X ≤ k − 1 | m) = 97.5 %.
        solve(&|m| poisson_cdf(m, events - 1), 0.975)
    };
    let upper = solve(&|m| poisson_cdf(m, events), 0.025);
    Some(Estimate {
        estimate: events as f64 / exposure,
        ci_low: Some(lower / exposure),
        ci_high: Some(upper / exposure),
        level: 0.95,
        method: "events / exposure; exact Poisson (Garwood) interval",
        n: events as usize,
    })
}

/// First exits of a stationary Gaussian balance angle with spread s from a boundary b come
/// at Rice's rate ν₀ exp(−b²/2s²); with s² ∝ σ (RMSD ∝ √σ) that is λ(σ) = exp(a − c/σ).
/// Fitted by Poisson maximum likelihood to exits counted against time at risk at every σ
/// (zero counts included, so the fit reaches below the first σ with an exit).
#[derive(Clone, Debug, PartialEq)]
pub struct RiceRate {
    /// ln of the rate's σ → ∞ limit (per second).
    pub a: f64,
    /// Decay constant (units of σ).
    pub c: f64,
    sigma: Vec<f64>,
    events: Vec<f64>,
    exposure: Vec<f64>,
}

impl RiceRate {
    /// Fits to (σ_i, events_i, exposure_i); `None` without an event or without a σ free of
    /// events (then the data cannot place the rise).
    pub fn fit(sigma: &[f64], events: &[u64], exposure: &[f64]) -> Option<RiceRate> {
        let total: u64 = events.iter().sum();
        if total == 0 || sigma.is_empty() {
            return None;
        }
        let mut r = RiceRate {
            a: 0.0,
            c: 0.0,
            sigma: sigma.to_vec(),
            events: events.iter().map(|k| *k as f64).collect(),
            exposure: exposure.to_vec(),
        };
        let (g_lo, g_hi) = r.c_range();
        let (g, _) = maximise(|g| r.profile_a(g.exp()).1, g_lo, g_hi, 80);
        r.c = g.exp();
        r.a = r.profile_a(r.c).0;
        Some(r)
    }

    fn c_range(&self) -> (f64, f64) {
        let lo = self.sigma.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.sigma.iter().copied().fold(0.0, f64::max);
        ((lo * 1e-3).ln(), (hi * 1e3).ln())
    }

    fn log_likelihood(&self, a: f64, c: f64) -> f64 {
        (0..self.sigma.len())
            .map(|i| {
                let ln_rate = a - c / self.sigma[i];
                self.events[i] * ln_rate - self.exposure[i] * ln_rate.exp()
            })
            .sum()
    }

    /// The best a for a given c (closed form) and the log-likelihood there.
    fn profile_a(&self, c: f64) -> (f64, f64) {
        let k: f64 = self.events.iter().sum();
        let w: f64 = (0..self.sigma.len())
            .map(|i| self.exposure[i] * (-c / self.sigma[i]).exp())
            .sum();
        let a = if w > 0.0 { (k / w).ln() } else { f64::INFINITY };
        let a = a.min(700.0);
        (a, self.log_likelihood(a, c))
    }

    /// The fitted rate at σ (per second).
    pub fn rate(&self, sigma: f64) -> f64 {
        (self.a - self.c / sigma).exp()
    }

    /// The σ at which the expected number of first exits over `exposure` is ln 2 (the median
    /// first exit), with its 95 % profile-likelihood interval. `None` if the fitted rate never
    /// gets that high.
    pub fn sigma_for_exposure(&self, exposure: f64, n: usize) -> Option<Estimate> {
        let target = (2f64.ln() / exposure).ln();
        if self.a <= target {
            return None;
        }
        let est = self.c / (self.a - target);
        let (g_lo, g_hi) = self.c_range();
        // Profile over c with a tied to the σ under test: a = target + c/σ.
        let profile = |ln_sigma: f64| -> f64 {
            let sig = ln_sigma.exp();
            maximise(
                |g| {
                    let c = g.exp();
                    self.log_likelihood(target + c / sig, c)
                },
                g_lo,
                g_hi,
                80,
            )
            .1
        };
        let l_max = self.log_likelihood(self.a, self.c);
        let cut = l_max - CHI2_1_95 / 2.0;
        let x_hat = est.ln();
        let crossing = |limit: f64| -> Option<f64> {
            if profile(limit) > cut {
                return None;
            }
            let (mut a, mut b) = (x_hat, limit);
            for _ in 0..40 {
                let m = 0.5 * (a + b);
                if profile(m) > cut {
                    a = m;
                } else {
                    b = m;
                }
            }
            Some((0.5 * (a + b)).exp())
        };
        let span = 1e3f64.ln();
        Some(Estimate {
            estimate: est,
            ci_low: crossing(x_hat - span),
            ci_high: crossing(x_hat + span),
            level: 0.95,
            method: "Rice-form exit rate exp(a - c/sigma) fitted by Poisson likelihood to first \
                     exits per time at risk; sigma where rate x exposure = ln 2; profile-likelihood \
                     interval",
            n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Exp};

    /// Draws a logistic variate by inversion.
    fn logistic(rng: &mut ChaCha8Rng, mu: f64, s: f64) -> f64 {
        let u: f64 = rng.gen_range(1e-12..1.0 - 1e-12);
        mu + s * (u / (1.0 - u)).ln()
    }

    /// Censors a threshold to the grid cell (g[i-1], g[i]] that holds it.
    fn censor(grid: &[f64], x: f64) -> Censored {
        match grid.iter().position(|g| x <= *g) {
            Some(0) => Censored {
                lo: f64::NEG_INFINITY,
                hi: grid[0],
            },
            Some(i) => Censored {
                lo: grid[i - 1],
                hi: grid[i],
            },
            None => Censored {
                lo: *grid.last().unwrap(),
                hi: f64::INFINITY,
            },
        }
    }

    #[test]
    fn logistic_threshold_interval_covers_at_its_nominal_rate() {
        // 32 seeds, thresholds logistic in ln σ about ln 1e-2 with s = 0.4, on an 8-per-decade
        // grid: the profile interval for the median (and for the 10 % quantile) must cover
        // the true value in 95 % of replicates, within sampling error of 400 replicates
        // (sd 1.1 %).
        let grid: Vec<f64> = (0..=32)
            .map(|i| (1e-4f64).ln() + i as f64 * 10f64.ln() / 8.0)
            .collect();
        let (mu, s) = (1e-2f64.ln(), 0.4);
        let step = 10f64.ln() / 8.0;
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let reps = 400;
        let (mut cover50, mut cover10) = (0, 0);
        let q10 = mu + s * (0.1f64 / 0.9).ln();
        for _ in 0..reps {
            let data: Vec<Censored> = (0..32)
                .map(|_| censor(&grid, logistic(&mut rng, mu, s)))
                .collect();
            let f = fit_threshold_quantile(&data, 0.5, 0.05 * step).unwrap();
            let inside = |f: &QuantileFit, v: f64| {
                f.ci_low.is_some_and(|l| l <= v) && f.ci_high.is_some_and(|h| v <= h)
            };
            cover50 += inside(&f, mu) as usize;
            let f10 = fit_threshold_quantile(&data, 0.1, 0.05 * step).unwrap();
            cover10 += inside(&f10, q10) as usize;
        }
        let (c50, c10) = (cover50 as f64 / reps as f64, cover10 as f64 / reps as f64);
        eprintln!("coverage: median {c50}, 10 % quantile {c10}");
        assert!((0.92..=0.98).contains(&c50), "median coverage {c50}");
        assert!((0.91..=0.98).contains(&c10), "10 % quantile coverage {c10}");
    }

    #[test]
    fn threshold_fit_recovers_known_parameters() {
        // 4000 seeds: the fit must land within a few standard errors of μ and s.
        let grid: Vec<f64> = (0..=40).map(|i| -4.0 + 0.2 * i as f64).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data: Vec<Censored> = (0..4000)
            .map(|_| censor(&grid, logistic(&mut rng, 0.3, 0.5)))
            .collect();
        let f = fit_threshold_quantile(&data, 0.5, 0.01).unwrap();
        assert!((f.quantile - 0.3).abs() < 0.05, "{f:?}");
        assert!((f.scale - 0.5).abs() < 0.05, "{f:?}");
        let (lo, hi) = (f.ci_low.unwrap(), f.ci_high.unwrap());
        // Standard error of a logistic median ≈ s √3 / √n = 0.0137 → half-width ≈ 0.027.
        assert!((0.015..0.045).contains(&(0.5 * (hi - lo))), "{f:?}");
    }

    #[test]
    fn threshold_fit_needs_both_outcomes() {
        let never = vec![
            Censored {
                lo: 1.0,
                hi: f64::INFINITY
            };
            5
        ];
        assert!(fit_threshold_quantile(&never, 0.5, 0.01).is_none());
        // Every seed in one cell: the interval is that cell, give or take the scale floor.
        let one_cell = vec![Censored { lo: 1.0, hi: 1.5 }; 10];
        let f = fit_threshold_quantile(&one_cell, 0.5, 0.01).unwrap();
        assert!(f.quantile > 0.95 && f.quantile < 1.55, "{f:?}");
        assert!(f.ci_low.unwrap() > 0.9 && f.ci_high.unwrap() < 1.6, "{f:?}");
    }

    #[test]
    fn median_interval_covers_at_least_nominally() {
        // n = 24: the order-statistic interval [x(7), x(18)] has exact coverage 97.7 %.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let exp = Exp::new(1.0).unwrap();
        let true_median = 2f64.ln();
        let reps = 2000;
        let covered = (0..reps)
            .filter(|_| {
                let v: Vec<f64> = (0..24).map(|_| exp.sample(&mut rng)).collect();
                median_interval(&v).unwrap().covers(true_median)
            })
            .count() as f64
            / reps as f64;
        assert!((0.965..=0.988).contains(&covered), "coverage {covered}");
        assert!((1.0 - 2.0 * binomial_half_cdf(24, 6) - 0.9773).abs() < 1e-3);
        let e = median_interval(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((e.estimate, e.ci_low, e.ci_high), (2.0, None, None));
        let censored =
            median_interval(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, f64::INFINITY]);
        let c = censored.unwrap();
        assert_eq!(c.ci_low, Some(2.0));
        assert_eq!(c.ci_high, Some(9.0));
    }

    #[test]
    fn bootstrap_crossing_covers_a_known_crossing() {
        // Per-seed curves p_r(x) = clamp(a_r (x − 1)), a_r uniform on [0.5, 1.5]: the mean
        // curve is (x − 1) below the clamp, so it crosses 0.2 at x = 1.2 exactly.
        let x: Vec<f64> = (0..=20).map(|i| i as f64 * 0.1).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let reps = 300;
        let mut covered = 0;
        for k in 0..reps {
            let curves: Vec<Vec<f64>> = (0..40)
                .map(|_| {
                    let a: f64 = rng.gen_range(0.5..1.5);
                    x.iter().map(|v| (a * (v - 1.0)).clamp(0.0, 1.0)).collect()
                })
                .collect();
            let e = crossing_bootstrap(&x, &curves, 0.2, 400, k).unwrap();
            covered += e.covers(1.2) as usize;
        }
        let c = covered as f64 / reps as f64;
        // Percentile bootstrap at n = 40: close to nominal, a little under is usual.
        assert!((0.90..=0.99).contains(&c), "coverage {c}");
    }

    #[test]
    fn first_crossing_interpolates() {
        let x = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(first_crossing(&x, &[0.0, 0.0, 0.5, 1.0], 0.25), Some(1.5));
        assert_eq!(first_crossing(&x, &[0.0, 0.1, 0.1, 0.1], 0.25), None);
        assert_eq!(first_crossing(&x, &[0.5, 0.1, 0.1, 0.9], 0.25), None);
    }

    #[test]
    fn poisson_interval_matches_known_values_and_covers() {
        // Garwood bounds for k = 0: [0, 3.689]; k = 5: [1.6235, 11.6683] (standard tables).
        let e = poisson_rate(0, 1.0).unwrap();
        assert!((e.ci_high.unwrap() - 3.6889).abs() < 1e-3, "{e:?}");
        assert_eq!(e.ci_low, Some(0.0));
        let e = poisson_rate(5, 2.0).unwrap();
        assert!((e.ci_low.unwrap() - 1.6235 / 2.0).abs() < 1e-3, "{e:?}");
        assert!((e.ci_high.unwrap() - 11.6683 / 2.0).abs() < 1e-3, "{e:?}");
        assert!(poisson_rate(3, 0.0).is_none());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let rate = 2.5;
        let reps = 2000;
        let covered = (0..reps)
            .filter(|_| {
                let k = rand_distr::Poisson::new(rate * 3.0)
                    .unwrap()
                    .sample(&mut rng) as u64;
                poisson_rate(k, 3.0).unwrap().covers(rate)
            })
            .count() as f64
            / reps as f64;
        assert!(covered >= 0.94, "coverage {covered}");
    }

    #[test]
    fn rice_rate_interval_covers_the_known_first_exit_sigma() {
        // λ(σ) = exp(a − c/σ) with a = ln 0.5 /s, c = 0.3; 8 runs × 60 s at each of 17 σ on a
        // 4-per-decade grid; the median first exit over 64 × 60 s is at c/(a − ln(ln 2/S)).
        let (a, c) = (0.5f64.ln(), 0.3);
        let sigma: Vec<f64> = (0..17).map(|i| 1e-2 * 10f64.powf(i as f64 / 4.0)).collect();
        let exposure_s = 64.0 * 60.0;
        let truth = c / (a - (2f64.ln() / exposure_s).ln());
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let reps = 300;
        let mut covered = 0;
        for _ in 0..reps {
            let exposure: Vec<f64> = vec![480.0; sigma.len()];
            let events: Vec<u64> = sigma
                .iter()
                .map(|s| {
                    let m = 480.0 * (a - c / s).exp();
                    rand_distr::Poisson::new(m.max(1e-12))
                        .unwrap()
                        .sample(&mut rng) as u64
                })
                .collect();
            let fit = RiceRate::fit(&sigma, &events, &exposure).unwrap();
            let e = fit.sigma_for_exposure(exposure_s, 8).unwrap();
            covered += (e.ci_low.is_some_and(|l| l <= truth)
                && e.ci_high.is_some_and(|h| truth <= h)) as usize;
        }
        let cov = covered as f64 / reps as f64;
        eprintln!("Rice first-exit coverage {cov}");
        assert!((0.92..=0.98).contains(&cov), "coverage {cov}");
        assert!(RiceRate::fit(&sigma, &[0; 17], &[480.0; 17]).is_none());
    }

    #[test]
    fn quotes_only_supported_digits() {
        assert_eq!(quote(2.5312, Some(2.31), Some(2.79)), "2.5 [2.3, 2.8]");
        assert_eq!(
            quote(2.5312, Some(2.52), Some(2.54)),
            "2.531 [2.520, 2.540]"
        );
        assert_eq!(
            quote(0.0123, Some(0.0101), Some(0.0150)),
            "0.012 [0.010, 0.015]"
        );
        assert_eq!(
            quote(3.2e-5, Some(2.4e-5), Some(4.1e-5)),
            "3.2e-5 [2.4e-5, 4.1e-5]"
        );
        assert_eq!(quote(1234.0, Some(1100.0), None), "1200 [1100, ?]");
    }
}
