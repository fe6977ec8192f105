//! The standard SCN tracking benchmark.
//!
//! A 2-D system dx/dt = A x + c(t), A = [[0, 1], [−1, −0.1]], c(t) = [2 sin 2πt, 3 cos πt],
//! x(0) = 0, tracked by N neurons with λ_d = 10/s, λ_V = 20/s, ‖Γ_i‖ = 3/N, decoder angles
//! uniform at random (seeded), μ = 1e-6·(10‖Γ_i‖)², ν = 1e-5·(10‖Γ_i‖)², one spike per instant.
//! c(t) is generated exactly by two harmonic oscillators inside the latent state, so b = 0 and
//! nothing is held piecewise constant. The score is
//! rel_rmse = sqrt(Σ‖x̂ − x‖² / Σ‖x‖²) over the 1 ms grid points t ≥ T/10, with x the exact
//! solution (matrix exponential of the 6-D system [x; oscillators]).
//!
//! The score depends on the duration, not only on N: the readout error re-enters through the
//! lightly damped mode of A (decay 0.05/s), so it builds up over ~20 s (measured at N = 100:
//! 0.017 for T = 2 s, 0.039 for T = 10 s). Compare runs of equal length.

use std::f64::consts::PI;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::clocked::ClockedSim;
use super::event::{CandidateSearch, EventOptions, EventSim};
use super::latent::{CompiledScn, Scn, ScnInput};
use crate::analysis::fit::fit_loglog;
use crate::error::{Result, SpindleError};
use crate::record::spikes::SpikeRecorder;

/// Readout sampling period of the benchmark, s.
pub const SAMPLE_DT_S: f64 = 1e-3;

/// Event-driven or clocked simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    Event,
    Clocked { dt_s: f64 },
}

/// One benchmark run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchSpec {
    pub neurons: usize,
    pub duration_s: f64,
    pub mode: Mode,
    pub seed: u64,
    /// Candidate search of the event mode (ignored when clocked).
    pub search: CandidateSearch,
    /// Spike-time tolerance of the event mode, s (ignored when clocked): the event engine's
    /// counterpart of a clocked peer's step, set per run like the peers' dt.
    pub time_tol_s: f64,
}

impl BenchSpec {
    pub fn new(neurons: usize, duration_s: f64, mode: Mode, seed: u64) -> Self {
        BenchSpec {
            neurons,
            duration_s,
            mode,
            seed,
            search: CandidateSearch::Tree,
            time_tol_s: EventOptions::default().time_tol_s,
        }
    }
}

/// The benchmark's result; one JSON line of it is what `spindle bench scn` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    pub neurons: usize,
    pub duration_s: f64,
    pub spikes: u64,
    pub rel_rmse: f64,
    /// Wall time of the simulation loop alone (including the 1 ms readout samples), s.
    pub wall_s: f64,
    /// VmHWM of the process, MB (0 where /proc is unavailable).
    pub peak_rss_mb: f64,
    pub mode: &'static str,
    pub dt_s: Option<f64>,
    /// The event mode's spike-time tolerance, s (`None` when clocked).
    pub time_tol_s: Option<f64>,
    pub seed: u64,
    /// Mean rate per neuron, Hz.
    pub rate_hz: f64,
    /// Distinct spike instants (event mode) or steps (clocked).
    pub events: u64,
    pub substeps: u64,
    pub voltage_evals: u64,
    pub root_iters: u64,
    /// Cone-tree nodes visited and window runs scanned (event mode with the tree search; 0
    /// otherwise).
    pub tree_nodes: u64,
    /// Root queries answered by a planar tree's window (event mode with the tree search).
    pub window_hits: u64,
    pub search: Option<CandidateSearch>,
}

/// The benchmark target system: A and the input generator (harmonics of c(t)).
pub fn target_system() -> (DMatrix<f64>, ScnInput) {
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -0.1]);
    // 3 cos πt = 3 sin(πt + π/2).
    let input = ScnInput::harmonics(2, &[(0, 2.0, 2.0 * PI, 0.0), (1, 3.0, PI, PI / 2.0)])
        .expect("constant benchmark input is valid");
    (a, input)
}

/// The benchmark network with N neurons and seeded decoder angles.
pub fn standard_network(neurons: usize, seed: u64) -> Result<CompiledScn> {
    if neurons == 0 {
        return Err(SpindleError::invalid("neurons", 0, "must be ≥ 1"));
    }
    let g = 3.0 / neurons as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gamma = DMatrix::zeros(2, neurons);
    for i in 0..neurons {
        let th: f64 = rng.gen::<f64>() * 2.0 * PI;
        gamma[(0, i)] = g * th.cos();
        gamma[(1, i)] = g * th.sin();
    }
    let (a, input) = target_system();
    let s = 10.0 * g;
    Scn {
        gamma,
        a,
        lambda_d_per_s: 10.0,
        lambda_v_per_s: 20.0,
        mu: 1e-6 * s * s,
        nu: 1e-5 * s * s,
        refractory_s: 0.0,
    }
    .compile(&input)
}

/// Exact x(t_k) at t_k = k·dt, k = 1..=samples.
pub fn exact_target(samples: usize, dt_s: f64) -> Vec<[f64; 2]> {
    let (a, input) = target_system();
    let m = input.generator.nrows();
    let mut big = DMatrix::zeros(2 + m, 2 + m);
    big.view_mut((0, 0), (2, 2)).copy_from(&a);
    big.view_mut((0, 2), (2, m)).copy_from(&input.output);
    big.view_mut((2, 2), (m, m)).copy_from(&input.generator);
    let phi = (big * dt_s).exp();
    let mut y = DVector::zeros(2 + m);
    y.rows_mut(2, m).copy_from(&input.initial);
    (0..samples)
        .map(|_| {
            y = &phi * &y;
            [y[0], y[1]]
        })
        .collect()
}

/// rel_rmse of x̂ samples against exact ones, over samples whose time is ≥ `from_s`.
pub fn rel_rmse(xhat: &[[f64; 2]], x: &[[f64; 2]], dt_s: f64, from_s: f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (k, (e, t)) in xhat.iter().zip(x).enumerate() {
        if (k + 1) as f64 * dt_s >= from_s - 1e-12 {
            num += (e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2);
            den += t[0] * t[0] + t[1] * t[1];
        }
    }
    (num / den).sqrt()
}

/// Peak resident set size (VmHWM) of this process in MB, 0 if unknown.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(0.0)
}

/// Simulates `samples` readout periods, pushing the 2-D estimate (latent rows k, k+1) after
/// each; returns the wall time of the loop alone (s).
fn sample_readout(
    sim: &mut dyn super::Simulator,
    b: DVector<f64>,
    samples: usize,
    k: usize,
    rec: &mut SpikeRecorder,
    xhat: &mut Vec<[f64; 2]>,
) -> Result<f64> {
    sim.set_input(b)?;
    let start = Instant::now();
    for step in 1..=samples {
        sim.advance(step as f64 * SAMPLE_DT_S, Some(&mut *rec))?;
        let z = sim.z();
        xhat.push([z[k], z[k + 1]]);
    }
    Ok(start.elapsed().as_secs_f64())
}

/// Runs the benchmark: builds the network (not timed), simulates with readout samples every
/// 1 ms (timed), and scores against the exact solution.
/// Largest benchmark network (a recurrent layer of 10⁷ neurons needs ~1 GB).
pub const MAX_BENCH_NEURONS: usize = 10_000_000;
/// Longest benchmark run, s.
pub const MAX_BENCH_DURATION_S: f64 = 1e5;

fn check_neurons(n: usize) -> Result<()> {
    if n == 0 || n > MAX_BENCH_NEURONS {
        return Err(SpindleError::invalid(
            "neurons",
            n,
            format!("must lie in 1..={MAX_BENCH_NEURONS}"),
        ));
    }
    Ok(())
}

pub fn run_scn_bench(spec: &BenchSpec) -> Result<BenchResult> {
    check_neurons(spec.neurons)?;
    if !(spec.duration_s.is_finite()
        && (SAMPLE_DT_S..=MAX_BENCH_DURATION_S).contains(&spec.duration_s))
    {
        return Err(SpindleError::invalid(
            "duration_s",
            spec.duration_s,
            format!("must lie in [{SAMPLE_DT_S}, {MAX_BENCH_DURATION_S}] s"),
        ));
    }
    let net = standard_network(spec.neurons, spec.seed)?;
    let samples = (spec.duration_s / SAMPLE_DT_S + 1e-9).floor() as usize;
    let layout = net.layout;
    let mut xhat = Vec::with_capacity(samples);
    let mut rec = SpikeRecorder::counts_only();

    // (wall, counts, mode, dt, search); counts as in [`BenchResult`].
    let (wall_s, c, mode, dt_s, search) = match spec.mode {
        Mode::Event => {
            let opts = EventOptions {
                search: spec.search,
                time_tol_s: spec.time_tol_s,
                ..EventOptions::default()
            };
            let mut sim = EventSim::new(net.network, net.z0, opts)?;
            let wall = sample_readout(&mut sim, net.b, samples, layout.k, &mut rec, &mut xhat)?;
            let st = sim.stats();
            let c = [
                st.spikes,
                st.instants,
                st.substeps,
                st.voltage_evals,
                st.root_iters,
                st.tree_nodes,
                st.window_hits,
            ];
            (wall, c, "event", None, Some(spec.search))
        }
        Mode::Clocked { dt_s } => {
            let ratio = SAMPLE_DT_S / dt_s;
            if !(dt_s.is_finite() && dt_s > 0.0)
                || (ratio - ratio.round()).abs() > 1e-6
                || ratio.round() < 1.0
            {
                return Err(SpindleError::invalid(
                    "dt_s",
                    dt_s,
                    format!("must divide the {SAMPLE_DT_S} s readout sample period"),
                ));
            }
            let mut sim = ClockedSim::new(net.network, net.z0, dt_s)?;
            let wall = sample_readout(&mut sim, net.b, samples, layout.k, &mut rec, &mut xhat)?;
            let st = sim.stats();
            let c = [st.spikes, st.steps, st.steps, st.voltage_evals, 0, 0, 0];
            (wall, c, "clocked", Some(dt_s), None)
        }
    };
    let [spikes, events, substeps, voltage_evals, root_iters, tree_nodes, window_hits] = c;

    let x = exact_target(samples, SAMPLE_DT_S);
    let rel = rel_rmse(&xhat, &x, SAMPLE_DT_S, spec.duration_s / 10.0);
    Ok(BenchResult {
        neurons: spec.neurons,
        duration_s: spec.duration_s,
        spikes,
        rel_rmse: rel,
        wall_s,
        peak_rss_mb: peak_rss_mb(),
        mode,
        dt_s,
        time_tol_s: dt_s.is_none().then_some(spec.time_tol_s),
        seed: spec.seed,
        rate_hz: spikes as f64 / (spec.neurons as f64 * spec.duration_s),
        events,
        substeps,
        voltage_evals,
        root_iters,
        tree_nodes,
        window_hits,
        search,
    })
}

/// `spindle bench scn`: one JSON line.
pub fn bench_json_line(spec: &BenchSpec) -> Result<String> {
    let r = run_scn_bench(spec)?;
    serde_json::to_string(&r).map_err(|e| SpindleError::Usage(format!("cannot serialise: {e}")))
}

/// `spindle bench sweep`: the benchmark over several N, each N run `reps` times in the event
/// mode and, up to `clocked_max` neurons, as many times clocked (forward Euler, one spike per
/// step, at `dt_s`), the two alternating so that a drifting machine moves both alike.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    pub neurons: Vec<usize>,
    pub duration_s: f64,
    pub reps: usize,
    pub seed: u64,
    /// Step of the clocked runs; `None`: event mode only.
    pub dt_s: Option<f64>,
    /// Largest N run clocked (its cost grows as N per step).
    pub clocked_max: usize,
}

/// One N of a [`SweepSpec`]: medians over the repetitions.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub neurons: usize,
    pub spikes: u64,
    pub event_wall_s: f64,
    pub us_per_spike: f64,
    pub event_rel_rmse: f64,
    pub clocked_wall_s: Option<f64>,
    pub clocked_rel_rmse: Option<f64>,
    /// Median over the repetitions of clocked wall / event wall, each pair run back to back.
    pub clocked_over_event: Option<f64>,
}

/// The event mode's wall-time slope in N: the log–log fit of the rows' median walls.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SweepSlope {
    pub wall_slope: f64,
    /// Half-width of its 95 % interval.
    pub wall_slope_ci95: f64,
    pub points: usize,
}

/// A sweep's rows and, with three N or more, its slope (`spindle bench sweep --json` prints
/// the rows and then the slope, one JSON line each).
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub rows: Vec<SweepRow>,
    pub slope: Option<SweepSlope>,
}

fn median(v: &[f64]) -> f64 {
    crate::analysis::intervals::median_interval(v).map_or(f64::NAN, |e| e.estimate)
}

pub fn run_sweep(spec: &SweepSpec) -> Result<Sweep> {
    if spec.neurons.is_empty() {
        return Err(SpindleError::invalid(
            "neurons",
            "[]",
            "name at least one N",
        ));
    }
    if spec.reps == 0 {
        return Err(SpindleError::invalid("reps", 0, "must be ≥ 1"));
    }
    // Every N before any run, so a bad one does not wait behind the good ones.
    for &n in &spec.neurons {
        check_neurons(n)?;
    }
    let mut rows = Vec::with_capacity(spec.neurons.len());
    for &n in &spec.neurons {
        let event = BenchSpec::new(n, spec.duration_s, Mode::Event, spec.seed);
        let clocked = spec
            .dt_s
            .filter(|_| n <= spec.clocked_max)
            .map(|dt_s| BenchSpec::new(n, spec.duration_s, Mode::Clocked { dt_s }, spec.seed));
        let (mut ev, mut ck) = (Vec::new(), Vec::new());
        for rep in 0..spec.reps {
            // The event run first in even repetitions, second in odd ones.
            for turn in [rep % 2, 1 - rep % 2] {
                match (turn, &clocked) {
                    (0, _) => ev.push(run_scn_bench(&event)?),
                    (_, Some(c)) => ck.push(run_scn_bench(c)?),
                    (_, None) => {}
                }
            }
        }
        let walls = |rs: &[BenchResult]| rs.iter().map(|r| r.wall_s).collect::<Vec<_>>();
        let event_wall_s = median(&walls(&ev));
        let spikes = ev[0].spikes;
        let ratios: Vec<f64> = ck
            .iter()
            .zip(&ev)
            .map(|(c, e)| c.wall_s / e.wall_s)
            .collect();
        rows.push(SweepRow {
            neurons: n,
            spikes,
            event_wall_s,
            us_per_spike: event_wall_s / spikes.max(1) as f64 * 1e6,
            event_rel_rmse: ev[0].rel_rmse,
            clocked_wall_s: (!ck.is_empty()).then(|| median(&walls(&ck))),
            clocked_rel_rmse: ck.first().map(|r| r.rel_rmse),
            clocked_over_event: (!ratios.is_empty()).then(|| median(&ratios)),
        });
    }
    let xs: Vec<f64> = rows.iter().map(|r| r.neurons as f64).collect();
    let ys: Vec<f64> = rows.iter().map(|r| r.event_wall_s).collect();
    let slope = if rows.len() >= 3 {
        let f = fit_loglog(&xs, &ys)?;
        Some(SweepSlope {
            wall_slope: f.slope,
            wall_slope_ci95: f.slope_ci95,
            points: f.n,
        })
    } else {
        None
    };
    Ok(Sweep { rows, slope })
}
