//! Event-driven vs clocked agreement, the no-missed-crossing guarantee, the 1/N error
//! scaling of the benchmark and pinned cost snapshots.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spindle::network::bench::{run_scn_bench, standard_network, BenchSpec, Mode};
use spindle::network::clocked::ClockedSim;
use spindle::network::event::{CandidateSearch, EventOptions, EventSim, EventStats};
use spindle::network::latent::{LatentNetwork, Population};
use spindle::record::spikes::SpikeRecorder;

struct Run {
    spikes: SpikeRecorder,
}

const SAMPLE_S: f64 = 1e-3;

/// A random skew-symmetric matrix (entries of K − Kᵀ, K uniform in ±spread) minus damping·I.
fn damped_rotation(rng: &mut ChaCha8Rng, dim: usize, spread: f64, damping: f64) -> DMatrix<f64> {
    let k = DMatrix::from_fn(dim, dim, |_, _| rng.gen_range(-spread..spread));
    &k - k.transpose() - DMatrix::identity(dim, dim) * damping
}

/// The spikes of `net` from z0 under inputs held for 10 ms each, with the scan, then the tree.
fn scan_then_tree(
    net: &LatentNetwork,
    z0: &DVector<f64>,
    inputs: &[DVector<f64>],
) -> Vec<SpikeRecorder> {
    let mut runs = Vec::new();
    for search in [CandidateSearch::Scan, CandidateSearch::Tree] {
        let opts = EventOptions {
            search,
            ..EventOptions::default()
        };
        let mut sim = EventSim::new(net.clone(), z0.clone(), opts).unwrap();
        let mut rec = SpikeRecorder::new();
        for (k, b) in inputs.iter().enumerate() {
            sim.set_input(b.clone()).unwrap();
            sim.advance(0.01 * (k + 1) as f64, Some(&mut rec)).unwrap();
        }
        println!("{search:?}: {:?}", sim.stats());
        runs.push(rec);
    }
    runs
}

fn run_event(n: usize, seed: u64, t_s: f64, search: CandidateSearch) -> Run {
    let net = standard_network(n, seed).unwrap();
    let opts = EventOptions {
        search,
        ..EventOptions::default()
    };
    let mut sim = EventSim::new(net.network, net.z0, opts).unwrap();
    sim.set_input(net.b).unwrap();
    let mut rec = SpikeRecorder::new();
    for s in 1..=(t_s / SAMPLE_S).round() as usize {
        sim.advance(s as f64 * SAMPLE_S, Some(&mut rec)).unwrap();
    }
    Run { spikes: rec }
}

fn run_clocked(n: usize, seed: u64, t_s: f64, dt_s: f64) -> Run {
    let net = standard_network(n, seed).unwrap();
    let mut sim = ClockedSim::new(net.network, net.z0, dt_s).unwrap();
    sim.set_input(net.b).unwrap();
    let mut rec = SpikeRecorder::new();
    for s in 1..=(t_s / SAMPLE_S).round() as usize {
        sim.advance(s as f64 * SAMPLE_S, Some(&mut rec)).unwrap();
    }
    Run { spikes: rec }
}

/// ∫₀ᵀ ‖x̂_a − x̂_b‖ dt / T, with both readouts rebuilt from the spike trains on a 1 µs grid
/// (x̂ = Σ Γ_k e^{−λ_d (t − t_k)}). A spike moved by δ contributes ≈ ‖Γ‖δ/T, so this is
/// continuous in the spike times, unlike a comparison at sample points.
fn mean_readout_diff(net: &LatentNetwork, a: &SpikeRecorder, b: &SpikeRecorder, t_s: f64) -> f64 {
    let (k, ld) = (2, 10.0);
    let h = 1e-6;
    let steps = (t_s / h).round() as usize;
    let decay = (-ld * h).exp();
    let (mut ia, mut ib) = (0, 0);
    let (mut xa, mut xb) = ([0.0; 2], [0.0; 2]);
    let mut acc = 0.0;
    let add = |x: &mut [f64; 2], i: u32, t: f64, t_now: f64| {
        let w = (-ld * (t_now - t)).exp();
        for (r, xr) in x.iter_mut().enumerate() {
            *xr += net.jumps()[(k + r, i as usize)] * w;
        }
    };
    for s in 1..=steps {
        let t = s as f64 * h;
        for x in [&mut xa, &mut xb] {
            x[0] *= decay;
            x[1] *= decay;
        }
        while ia < a.times_s().len() && a.times_s()[ia] <= t {
            add(&mut xa, a.neurons()[ia], a.times_s()[ia], t);
            ia += 1;
        }
        while ib < b.times_s().len() && b.times_s()[ib] <= t {
            add(&mut xb, b.neurons()[ib], b.times_s()[ib], t);
            ib += 1;
        }
        acc += ((xa[0] - xb[0]).powi(2) + (xa[1] - xb[1]).powi(2)).sqrt() * h;
    }
    acc / t_s
}

#[test]
fn clocked_converges_to_event_driven_as_dt_shrinks() {
    let (n, seed, t) = (20, 3, 0.5);
    let ev = run_event(n, seed, t, CandidateSearch::Tree);
    let net = standard_network(n, seed).unwrap().network;
    let mut errs = Vec::new();
    for dt in [1e-4, 1e-5, 1e-6, 1e-7] {
        let ck = run_clocked(n, seed, t, dt);
        let e = mean_readout_diff(&net, &ev.spikes, &ck.spikes, t);
        let same = ck.spikes.neurons() == ev.spikes.neurons();
        let lags = ck.spikes.times_s().iter().zip(ev.spikes.times_s());
        let lag = if same {
            lags.map(|(a, b)| a - b).fold(f64::NEG_INFINITY, f64::max)
        } else {
            f64::NAN
        };
        println!("dt = {dt:e}: mean |x̂_clocked − x̂_event| = {e:.3e}, max lag {lag:.3e}, same trains {same}, spikes {} vs {}", ck.spikes.total(), ev.spikes.total());
        errs.push((dt, e, same, lag));
    }
    // Measured (N = 20, seed 3, 0.5 s): 1.4e-2, 5.7e-4, 6.0e-5, 6.1e-6 for dt = 1e-4 … 1e-7;
    // at 1e-4 one near-tie resolves differently and the trains part. From 1e-5 on the trains
    // are identical and the error is first order: each 10× smaller step cuts it ≥ 5×.
    for w in errs[1..].windows(2) {
        assert!(
            w[1].1 < w[0].1 / 5.0,
            "dt {}: {} vs dt {}: {}",
            w[1].0,
            w[1].1,
            w[0].0,
            w[0].1
        );
    }
    for (dt, _, same, lag) in &errs[1..] {
        assert!(*same, "dt = {dt}: spike trains differ");
        // Clocked spikes are late; the lateness of one carries into the next, so the lag is
        // a small multiple of dt (measured ≤ 10 dt), never negative.
        assert!(*lag >= 0.0 && *lag < 20.0 * dt, "dt = {dt}: lag {lag}");
    }
}

/// 60 neurons read a 100 Hz oscillator, V_i = r_i sin(ωt + φ_i) + βq, with thresholds a
/// fraction ε_i ∈ [1e-4, 1e-3] below their peaks: each excursion above threshold lasts only
/// 45–140 µs, so any stepper that checks voltages at the ends of ~1 ms steps misses them. A
/// fifth of the neurons sit just above their peaks and must never fire. Spikes reset through
/// a fast trace and push a slow shared state q (coupling). The event-driven run must give the
/// same spike train as a clocked run at dt = 1e-7 s, each clocked spike late by < dt.
#[test]
fn no_crossing_is_missed_against_a_fine_clock() {
    let n = 60;
    let w = 2.0 * std::f64::consts::PI * 100.0;
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut f = DMatrix::zeros(3, 3);
    f[(0, 1)] = w;
    f[(1, 0)] = -w;
    f[(2, 2)] = -50.0;
    let mut readout = DMatrix::zeros(3, n);
    let mut jumps = DMatrix::zeros(3, n);
    let mut thr = Vec::new();
    let mut never = Vec::new();
    for i in 0..n {
        let r = rng.gen_range(0.5..2.0);
        // Evenly spaced phases with jitter keep crossings of different neurons ≫ dt apart.
        let phi = 2.0 * std::f64::consts::PI * (i as f64 + 0.3 * rng.gen::<f64>()) / n as f64;
        let eps = 10f64.powf(rng.gen_range(-4.0..-3.0));
        readout[(0, i)] = r * phi.cos();
        readout[(1, i)] = r * phi.sin();
        readout[(2, i)] = 1e-6 * r;
        jumps[(2, i)] = -1.0;
        let above = i % 5 == 0;
        never.push(above);
        thr.push(r * if above { 1.0 + eps } else { 1.0 - eps });
    }
    // κ = 3e-3 exceeds every excursion (≤ 2e-3); λ_ρ = 3000/s forgets it within a period.
    let pop = Population::new("probe", 3000.0, 3e-3);
    let net = LatentNetwork::new(f, readout, jumps, thr, vec![0; n], vec![pop]).unwrap();
    let z0 = DVector::from_vec(vec![0.0, 1.0, 0.0]);
    let t_end = 0.03;

    let fine_dt = 1e-7;
    let mut fine = SpikeRecorder::new();
    let mut clk = ClockedSim::new(net.clone(), z0.clone(), fine_dt).unwrap();
    clk.advance(t_end, Some(&mut fine)).unwrap();

    // Both searches, and the bisection path (no list) as well as second-order advancement.
    for (search, list) in [
        (CandidateSearch::Scan, 24),
        (CandidateSearch::Tree, 24),
        (CandidateSearch::Tree, 0),
    ] {
        // A coarse maximum step, so that only the bound stands between us and a miss.
        let opts = EventOptions {
            search,
            max_step_s: 1e-3,
            max_list_candidates: list,
            ..EventOptions::default()
        };
        let mut sim = EventSim::new(net.clone(), z0.clone(), opts).unwrap();
        let mut ev = SpikeRecorder::new();
        sim.advance(t_end, Some(&mut ev)).unwrap();
        // Compare up to 0.2 ms before the end, where a crossing could fall between the two.
        let keep = |r: &SpikeRecorder| {
            r.times_s()
                .iter()
                .take_while(|&&t| t < t_end - 2e-4)
                .count()
        };
        let m = keep(&ev);
        assert!(m > 100, "{m} spikes");
        assert_eq!(keep(&fine), m, "{search:?}: spike counts differ");
        assert_eq!(&ev.neurons()[..m], &fine.neurons()[..m], "{search:?}");
        for k in 0..m {
            let (te, tc) = (ev.times_s()[k], fine.times_s()[k]);
            assert!(
                tc >= te - 1e-12 && tc <= te + fine_dt + 1e-12,
                "spike {k}: {te} vs {tc}"
            );
        }
        // The premise: crossings of different neurons are far apart on the fine clock.
        let gap = ev.times_s()[..m]
            .windows(2)
            .map(|p| p[1] - p[0])
            .fold(f64::INFINITY, f64::min);
        assert!(gap > 100.0 * fine_dt, "{gap}");
        // Every neuron below its peak fires in each of the 3 periods; the others never.
        for (i, &nv) in never.iter().enumerate() {
            let c = ev.count_of(i as u32);
            if nv {
                assert_eq!(c, 0, "neuron {i}");
            } else {
                assert!((2..=4).contains(&c), "neuron {i}: {c} spikes");
            }
        }
        println!("{search:?}/{list}: {m} spikes, {:?}", sim.stats());
        if list == 0 {
            assert!(sim.stats().bisected_substeps > 0 && sim.stats().refined_substeps == 0);
        }
    }
}

/// The benchmark network of `n` neurons run to `t` with the scan and with the tree: their
/// spikes, final states and substeps must agree, and most of the tree's root queries must
/// be answered by the plane's window (so the spikes check the window as much as the tree).
/// Returns both runs' counters.
fn scan_and_tree_agree(n: usize, seed: u64, t: f64) -> (EventStats, EventStats) {
    let net = standard_network(n, seed).unwrap();
    let mut runs = Vec::new();
    for search in [CandidateSearch::Scan, CandidateSearch::Tree] {
        let opts = EventOptions {
            search,
            ..EventOptions::default()
        };
        let mut sim = EventSim::new(net.network.clone(), net.z0.clone(), opts).unwrap();
        sim.set_input(net.b.clone()).unwrap();
        let mut rec = SpikeRecorder::new();
        sim.advance(t, Some(&mut rec)).unwrap();
        println!("{search:?}: {:?}", sim.stats());
        runs.push((rec, sim.z().clone(), sim.stats()));
    }
    let (a, b) = (&runs[0], &runs[1]);
    assert!(a.0.total() > 500, "{} spikes", a.0.total());
    assert_eq!(a.0.neurons(), b.0.neurons());
    assert_eq!(a.0.times_s(), b.0.times_s());
    assert_eq!(a.1, b.1);
    assert_eq!(a.2.substeps, b.2.substeps);
    assert!(
        b.2.window_hits > b.2.substeps / 2,
        "{} window hits",
        b.2.window_hits
    );
    (a.2, b.2)
}

#[test]
fn scan_and_tree_search_give_identical_spikes() {
    // N = 2000 in 2-D: dense caps of readout directions, which each substep's list of the
    // neurons with the earliest own crossing bounds resolves (the tree must find the same).
    // Its windows are narrow enough to be scanned lane by lane.
    let (scan, tree) = scan_and_tree_agree(2000, 5, 0.2);
    assert!(scan.refined_substeps > scan.substeps / 2);
    // The tree does a small fraction of the scan's voltage evaluations.
    assert!(tree.voltage_evals * 10 < scan.voltage_evals);
}

#[test]
fn wide_windows_seed_the_tree_and_keep_the_scans_spikes() {
    // N = 10 000 in 2-D: the window holds several hundred positions, so it seeds the tree's
    // search with the nodes that make up its ranges (past its lane cap of 256).
    scan_and_tree_agree(10_000, 2, 0.06);
}

#[test]
fn benchmark_error_falls_as_one_over_n() {
    let sizes = [100usize, 400, 1600];
    let errs: Vec<f64> = sizes
        .iter()
        .map(|&n| {
            let r = run_scn_bench(&BenchSpec::new(n, 2.0, Mode::Event, 1)).unwrap();
            println!(
                "N = {n}: rel_rmse {:.4e}, spikes {}, rate {:.2} Hz",
                r.rel_rmse, r.spikes, r.rate_hz
            );
            r.rel_rmse
        })
        .collect();
    // 1/N is a factor 4 per step; accept 3–6 per step and a log-log slope in [−1.2, −0.8].
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!((3.0..6.0).contains(&ratio), "ratio {ratio}");
    }
    let slope = (errs[2] / errs[0]).ln() / (16f64).ln();
    assert!((-1.2..-0.8).contains(&slope), "slope {slope}");
}

#[test]
fn pinned_spike_counts_for_a_fixed_seed() {
    let ev = run_scn_bench(&BenchSpec::new(100, 2.0, Mode::Event, 7)).unwrap();
    let ck = run_scn_bench(&BenchSpec::new(100, 2.0, Mode::Clocked { dt_s: 1e-4 }, 7)).unwrap();
    println!(
        "event: {} spikes, {} substeps, {} root iterations; clocked: {} spikes",
        ev.spikes, ev.substeps, ev.root_iters, ck.spikes
    );
    // A change in spikes or in cost shows up here. Re-pinned when each substep's length and
    // list came from the neurons' own crossing bounds (same spikes; 3751 → 3371 substeps,
    // 3202 → 3828 root iterations: shorter lists, more Newton steps within them). Again when
    // the curvature bound took UᵀFw exactly (same 829 spikes; 3371 → 3351 substeps, 3828 →
    // 3807 root iterations), and when the refinement gave each candidate its own part of it
    // (same spikes; 3807 → 2727 root iterations: the leaky voltages decelerate, so their
    // bounds are tighter). Again when every neuron's root took its own curvature, not the
    // group's (same 829 spikes; 3351 → 2844 substeps, 2727 → 2485 root iterations).
    assert_eq!((ev.spikes, ev.substeps, ev.root_iters), (829, 2844, 2485));
    assert_eq!(ck.spikes, 799);
}

/// Two populations with their own trace rate, κ and refractory period: the tree keeps one
/// cone tree per population (with its own trace clock); both searches must agree, and no
/// neuron of the refractory population may fire twice within its period.
#[test]
fn populations_with_own_parameters_agree_between_searches() {
    let n = 400;
    let base = standard_network(n, 9).unwrap();
    let net0 = &base.network;
    let pops = vec![
        // λ_ρ·t passes 200 at t = 0.5 s, so the tree rebases its trace clock mid-run.
        Population::new("fast", 400.0, net0.populations()[0].kappa),
        Population {
            refractory_s: 2e-3,
            ..Population::new("slow", 5.0, 4.0 * net0.populations()[0].kappa)
        },
    ];
    let pop_of: Vec<u8> = (0..n).map(|i| (i % 2) as u8).collect();
    let net = LatentNetwork::new(
        net0.f().clone(),
        net0.readout().clone(),
        net0.jumps().clone(),
        net0.thresholds().to_vec(),
        pop_of,
        pops,
    )
    .unwrap();
    let mut recs = Vec::new();
    for search in [CandidateSearch::Scan, CandidateSearch::Tree] {
        let opts = EventOptions {
            search,
            ..EventOptions::default()
        };
        let mut sim = EventSim::new(net.clone(), base.z0.clone(), opts).unwrap();
        let mut rec = SpikeRecorder::new();
        sim.advance(1.0, Some(&mut rec)).unwrap();
        println!("{search:?}: {:?}", sim.stats());
        recs.push(rec);
    }
    let (a, b) = (&recs[0], &recs[1]);
    // Measured: 1051 and 94 spikes (the slow population's stronger, slower reset holds it back).
    assert!(a.counts().len() == 2 && a.counts()[0] > 500 && a.counts()[1] > 50);
    assert_eq!(a.neurons(), b.neurons());
    assert_eq!(a.times_s(), b.times_s());
    let mut last = vec![f64::NEG_INFINITY; n];
    for (&t, &i) in a.times_s().iter().zip(a.neurons()) {
        if i % 2 == 1 {
            assert!(t - last[i as usize] >= 2e-3 - 1e-15, "neuron {i} at {t}");
        }
        last[i as usize] = t;
    }
}

/// A closed-loop-like network: 12 latent states (6 read out), three populations with their
/// own traces and refractoriness, and a constant input b that changes every 10 ms (as a
/// zero-order-held control input would). The tree must agree with the scan exactly, and
/// with a clocked run at dt = 1e-6 s in rates and in the spikes before the first cascade.
#[test]
fn high_dimensional_multi_population_network_with_held_inputs() {
    let (dim, d, n) = (12, 6, 300);
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let f = damped_rotation(&mut rng, dim, 3.0, 5.0);
    let g = 0.05;
    let mut readout = DMatrix::zeros(dim, n);
    for i in 0..n {
        let v: Vec<f64> = (0..d).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for k in 0..d {
            readout[(k, i)] = g * v[k] / norm;
        }
    }
    let jumps = -&readout;
    let thr = vec![0.5 * g * g; n];
    let pops = vec![
        Population::new("a", 10.0, 0.0),
        Population::new("b", 50.0, 0.01 * g * g),
        Population {
            refractory_s: 1e-3,
            ..Population::new("c", 200.0, 0.05 * g * g)
        },
    ];
    let pop_of: Vec<u8> = (0..n).map(|i| (i % 3) as u8).collect();
    let net = LatentNetwork::new(f, readout, jumps, thr, pop_of, pops).unwrap();
    assert_eq!(net.readout_rank(), d);
    let inputs: Vec<DVector<f64>> = (0..10)
        .map(|_| {
            DVector::from_fn(dim, |k, _| {
                if k < d {
                    rng.gen_range(-100.0..100.0)
                } else {
                    0.0
                }
            })
        })
        .collect();
    let z0 = DVector::zeros(dim);

    let runs = scan_then_tree(&net, &z0, &inputs);
    let dt = 1e-6;
    let mut clk = ClockedSim::new(net.clone(), z0, dt).unwrap();
    let mut fine = SpikeRecorder::new();
    for (k, b) in inputs.iter().enumerate() {
        clk.set_input(b.clone()).unwrap();
        clk.advance(0.01 * (k + 1) as f64, Some(&mut fine)).unwrap();
    }
    let (a, b) = (&runs[0], &runs[1]);
    println!("counts {:?}, clocked {}", a.counts(), fine.total());
    assert!(a.counts().iter().all(|&c| c > 20), "{:?}", a.counts());
    assert_eq!(a.neurons(), b.neurons());
    assert_eq!(a.times_s(), b.times_s());
    // Here a third of the spikes share their instant with another (the jumps −a_i push
    // anti-aligned neurons over): the clocked run spreads such cascades over successive steps
    // and near-ties resolve differently, so the trains part after a few spikes. The rates
    // must still agree (measured: 1065 vs 970 spikes).
    for p in 0..3 {
        let (e, c) = (a.counts()[p] as f64, fine.counts()[p] as f64);
        assert!((e - c).abs() < 0.2 * e, "population {p}: {e} vs {c}");
    }
    // The first instant (a cascade) holds the same neurons as the clocked run's first
    // spikes, which come one per step right after it.
    let t0 = a.times_s()[0];
    let m = a.times_s().iter().take_while(|&&t| t == t0).count();
    let mut ev: Vec<u32> = a.neurons()[..m].to_vec();
    let mut ck: Vec<u32> = fine.neurons()[..m].to_vec();
    ev.sort_unstable();
    ck.sort_unstable();
    assert_eq!(ev, ck);
    for k in 0..m {
        let lag = fine.times_s()[k] - t0;
        assert!(
            lag >= 0.0 && lag < (k as f64 + 2.0) * dt,
            "spike {k}: lag {lag}"
        );
    }
}

/// Fine pools (many neurons on one readout direction, equal thresholds) beside two coarser
/// spread populations, driven by strong held inputs: a coarse spike pushes a pool's
/// neurons over threshold by the dozen, so instants fire long cascades where the
/// tree must pick the largest voltage excess (not the largest scaled margin) across norms,
/// ties to the lowest index, and pools list many candidates at once (their own, larger
/// candidate limit). Tree and scan must give the same spikes (measured: 469/76/26 spikes,
/// cascades of up to 80 at one instant).
#[test]
fn pools_and_unequal_norms_in_cascades_tree_equals_scan() {
    // Decoder norms above 1, so that bounds on scaled margins would not bound excesses.
    let (dim, per_pool, scale) = (4, 40, 100.0);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let f = damped_rotation(&mut rng, dim, 2.0, 2.0);
    let mut cols: Vec<(u8, f64, Vec<f64>)> = Vec::new();
    for axis in 0..2 {
        for sign in [1.0, -1.0] {
            for _ in 0..per_pool {
                let mut v = vec![0.0; dim];
                v[axis] = sign;
                cols.push((0, 0.03 * scale, v));
            }
        }
    }
    for (pop, norm, count) in [(1u8, 0.08 * scale, 150), (2u8, 0.15 * scale, 50)] {
        for _ in 0..count {
            // The fine population leaves the last axis to the coarse one.
            let span = if pop == 1 { dim - 1 } else { dim };
            let v: Vec<f64> = (0..dim)
                .map(|k| {
                    if k < span {
                        rng.gen_range(-1.0..1.0)
                    } else {
                        0.0
                    }
                })
                .collect();
            let len = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            cols.push((pop, norm, v.iter().map(|x| x / len).collect()));
        }
    }
    let n = cols.len();
    let readout = DMatrix::from_fn(dim, n, |k, i| cols[i].1 * cols[i].2[k]);
    let thr: Vec<f64> = cols.iter().map(|c| 0.5 * c.1 * c.1).collect();
    let pop_of: Vec<u8> = cols.iter().map(|c| c.0).collect();
    let pops = vec![
        Population::new("pools", 20.0, 0.01 * 0.0009 * scale * scale),
        Population::new("fine", 20.0, 0.01 * 0.0064 * scale * scale),
        Population {
            refractory_s: 1e-3,
            ..Population::new("coarse", 20.0, 0.01 * 0.0225 * scale * scale)
        },
    ];
    let net = LatentNetwork::new(f, readout.clone(), -readout, thr, pop_of, pops).unwrap();
    let inputs: Vec<DVector<f64>> = (0..20)
        .map(|_| DVector::from_fn(dim, |_, _| scale * rng.gen_range(-40.0..40.0)))
        .collect();
    let runs = scan_then_tree(&net, &DVector::zeros(dim), &inputs);
    let (a, b) = (&runs[0], &runs[1]);
    assert!(
        a.counts().len() == 3 && a.counts().iter().all(|&c| c > 20),
        "{:?}",
        a.counts()
    );
    assert_eq!(a.neurons(), b.neurons());
    assert_eq!(a.times_s(), b.times_s());
    let longest = a
        .times_s()
        .chunk_by(|x, y| x == y)
        .map(|run| run.len())
        .max()
        .unwrap();
    println!("counts {:?}, longest cascade {longest}", a.counts());
    assert!(longest >= 10, "longest cascade {longest}");
}

/// `spindle bench sweep`'s rows are the single runs' numbers: spikes and errors as
/// `run_scn_bench` gives them for each N and mode, N above `clocked_max` without a clocked
/// column, µs per spike from the median wall, and the slope the log–log fit of those walls.
#[test]
fn the_sweep_reports_each_runs_numbers_and_their_fit() {
    use spindle::analysis::fit::fit_loglog;
    use spindle::network::bench::{run_sweep, SweepSpec};
    let spec = SweepSpec {
        neurons: vec![40, 80, 160],
        duration_s: 0.3,
        reps: 2,
        seed: 3,
        dt_s: Some(1e-4),
        clocked_max: 80,
    };
    let sweep = run_sweep(&spec).unwrap();
    assert_eq!(sweep.rows.len(), 3);
    for row in &sweep.rows {
        let n = row.neurons;
        let ev = run_scn_bench(&BenchSpec::new(n, 0.3, Mode::Event, 3)).unwrap();
        assert_eq!((row.spikes, row.event_rel_rmse), (ev.spikes, ev.rel_rmse));
        let us = row.event_wall_s / row.spikes as f64 * 1e6;
        assert!((row.us_per_spike - us).abs() <= 1e-12 * us);
        if n <= 80 {
            let ck =
                run_scn_bench(&BenchSpec::new(n, 0.3, Mode::Clocked { dt_s: 1e-4 }, 3)).unwrap();
            assert_eq!(row.clocked_rel_rmse, Some(ck.rel_rmse));
            assert!(row.clocked_over_event.unwrap() > 0.0);
        } else {
            assert_eq!((row.clocked_wall_s, row.clocked_over_event), (None, None));
        }
    }
    let xs: Vec<f64> = sweep.rows.iter().map(|r| r.neurons as f64).collect();
    let ys: Vec<f64> = sweep.rows.iter().map(|r| r.event_wall_s).collect();
    assert_eq!(
        sweep.slope.unwrap().wall_slope,
        fit_loglog(&xs, &ys).unwrap().slope
    );

    let none = SweepSpec {
        neurons: vec![],
        ..spec.clone()
    };
    assert!(run_sweep(&none)
        .unwrap_err()
        .to_string()
        .contains("neurons"));
    let zero = SweepSpec { reps: 0, ..spec };
    assert!(run_sweep(&zero).unwrap_err().to_string().contains("reps"));
}
