//! Common random numbers: a run's noise depends on (seed, seed index) only and σ only scales
//! it, so the σ grid cannot change a run; and the proportion of time outside (fallen time
//! counted outside) is then monotone in σ.

use spindle::config::{ExperimentConfig, SpikingSection, SHIPPED_EXPERIMENTS};
use spindle::experiments::sweep::{noise_seed, run_sweep, RunResult, Setup, SweepOutput};
use spindle::experiments::{balance, compare, spiking_half};
use std::path::Path;

fn shipped(name: &str) -> ExperimentConfig {
    let text = SHIPPED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap();
    let mut cfg = ExperimentConfig::parse(text, name).unwrap();
    cfg.plant.file = None;
    cfg.output.no_figures = true;
    cfg
}

fn sweep(cfg: &ExperimentConfig) -> SweepOutput {
    let setup = Setup::new(cfg).unwrap();
    run_sweep(cfg, &setup, &|| {}).unwrap()
}

/// The runs of `a` and `b` at bit-identical σ, paired by seed index.
fn common<'a>(a: &'a SweepOutput, b: &'a SweepOutput) -> Vec<(&'a RunResult, &'a RunResult)> {
    a.runs
        .iter()
        .filter_map(|x| {
            b.runs
                .iter()
                .find(|y| y.sigma.to_bits() == x.sigma.to_bits() && y.seed_index == x.seed_index)
                .map(|y| (x, y))
        })
        .collect()
}

fn assert_identical(x: &RunResult, y: &RunResult) {
    let what = format!("sigma {} seed {}", x.sigma, x.seed_index);
    assert_eq!(x.seed, y.seed, "{what}");
    assert_eq!(x.fell, y.fell, "{what}");
    assert_eq!(x.fall_time_s, y.fall_time_s, "{what}");
    assert_eq!(x.first_outside_s, y.first_outside_s, "{what}");
    assert_eq!(x.rmsd_deg.to_bits(), y.rmsd_deg.to_bits(), "{what}");
    assert_eq!(
        x.proportion_outside.to_bits(),
        y.proportion_outside.to_bits(),
        "{what}"
    );
    assert_eq!(x.theta.len(), y.theta.len(), "{what}");
    assert!(
        x.theta
            .iter()
            .zip(&y.theta)
            .all(|(p, q)| p.to_bits() == q.to_bits()),
        "{what}: traces differ"
    );
}

#[test]
fn changing_sigma_min_or_per_decade_leaves_common_sigma_runs_bit_identical() {
    let mut base = shipped("fig2_cip_quick.toml");
    base.sim.warmup_s = 0.5;
    base.sim.duration_s = 3.0;
    base.sweep.seeds = 2;
    base.sweep.sigma_min = 1e-3;
    base.sweep.sigma_max = 1.0;
    base.sweep.per_decade = 2;
    // Shifted start (1e-4 · 10 and 1e-4 · 100 are 1e-3 and 1e-2 to the bit) and a finer grid
    // (10^(2/4) is 10^(1/2) to the bit): the σ of `base` reappear at other grid indices.
    let mut shifted = base.clone();
    shifted.sweep.sigma_min = 1e-4;
    shifted.sweep.per_decade = 1;
    let mut finer = base.clone();
    finer.sweep.per_decade = 4;
    let (a, b, c) = (sweep(&base), sweep(&shifted), sweep(&finer));
    let ab = common(&a, &b);
    let ac = common(&a, &c);
    // 1e-3, 1e-2, 1e-1, 1 in both; every σ of `base` in `finer`.
    assert_eq!(ab.len(), 4 * 2, "common σ of the shifted grid");
    assert_eq!(ac.len(), a.runs.len(), "common σ of the finer grid");
    assert!(ab.iter().any(|(x, y)| x.sigma_index != y.sigma_index));
    for (x, y) in ab.iter().chain(&ac) {
        assert_identical(x, y);
    }
    // The seed index, not σ, picks the stream; different seed indices differ.
    assert!(a
        .runs
        .iter()
        .all(|r| r.seed == noise_seed(base.sweep.seed, r.seed_index)));
    assert_ne!(a.runs[0].theta, a.runs[1].theta);
}

#[test]
fn the_spiking_half_and_comparisons_use_the_same_streams() {
    // The spiking half at two σ of two grids: the same seed and the same trace at the common σ.
    let mut cfg = shipped("fig2_cip_quick.toml");
    cfg.sim.warmup_s = 0.2;
    cfg.sim.duration_s = 0.5;
    cfg.sweep.seeds = 1;
    cfg.sweep.sigma_min = 1e-3;
    cfg.sweep.sigma_max = 1e-2;
    cfg.sweep.per_decade = 1;
    cfg.spiking = Some(SpikingSection {
        network: "small".into(),
        neurons: Some(50),
        seeds: 1,
        sigma_stride: 1,
        sigma_max: None,
        diagnostics: None,
        spec: Some(spindle::network::spec::NetworkSpec::shipped("small").unwrap()),
    });
    let mut shifted = cfg.clone();
    shifted.sweep.sigma_min = 1e-4;
    let a = balance::run(&cfg, None, &|| {}).unwrap().spiking.unwrap();
    let b = balance::run(&shifted, None, &|| {})
        .unwrap()
        .spiking
        .unwrap();
    assert_eq!(spiking_half::points(&shifted).len(), 3);
    assert_eq!(a.runs.len(), 2);
    for x in &a.runs {
        let y = b
            .runs
            .iter()
            .find(|y| y.sigma.to_bits() == x.sigma.to_bits())
            .expect("common σ");
        assert_ne!(x.sigma_index, y.sigma_index);
        assert_identical(x, y);
    }
    // A comparison: every σ (and both controllers) on the stream of seed index 0.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/cip_spiking_vs_rate.toml");
    let mut cmp = compare::load_comparison(&path).unwrap();
    cmp.sigmas = vec![1e-3, 1e-2];
    cmp.neurons = Some(vec![50]);
    cmp.sim.warmup_s = 0.2;
    cmp.sim.duration_s = 0.5;
    cmp.output.no_figures = true;
    let rows = compare::run_comparison(&cmp, None).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r.seed == noise_seed(cmp.seed, 0)));
}

#[test]
fn proportion_outside_is_monotone_in_sigma_on_the_shipped_fig2_grid() {
    // The shipped grid and seeds, 10 s runs instead of 60 s (the grid is what matters).
    let mut cfg = shipped("fig2_cip.toml");
    cfg.sim.warmup_s = 1.0;
    cfg.sim.duration_s = 10.0;
    let report = balance::run(&cfg, None, &|| {}).unwrap();
    let rows = &report.rows;
    assert_eq!(rows.len(), cfg.sigma_grid().len());
    for w in rows.windows(2) {
        assert!(
            w[1].proportion_outside_mean >= w[0].proportion_outside_mean,
            "not monotone: {} at σ = {:.3e}, then {} at σ = {:.3e}",
            w[0].proportion_outside_mean,
            w[0].sigma,
            w[1].proportion_outside_mean,
            w[1].sigma
        );
    }
    assert_eq!(rows[0].proportion_outside_mean, 0.0);
    let top = rows.last().unwrap();
    assert_eq!(top.fell_fraction, 1.0);
    assert!(top.proportion_outside_mean > 0.9, "{top:?}");
    // Where every seed fell, no seed can be mostly inside.
    for r in rows.iter().filter(|r| r.fell_fraction == 1.0) {
        assert!(r.proportion_outside_mean > 0.5, "{r:?}");
    }
    // The fitted 50 % fall σ lies between the last σ where none fell and the first where all
    // fell, and its interval holds it.
    let st = &report.statistics;
    let lost = st
        .first_lost_sigma
        .as_ref()
        .expect("the top of the grid falls");
    let none_fell = rows
        .iter()
        .rev()
        .find(|r| r.fell_fraction == 0.0)
        .unwrap()
        .sigma;
    let all_fell = rows.iter().find(|r| r.fell_fraction == 1.0).unwrap().sigma;
    assert!(
        none_fell < lost.estimate && lost.estimate <= all_fell,
        "{lost:?}"
    );
    assert!(lost.covers(lost.estimate));
    let rmsd = st.largest_controlled_rmsd_deg.as_ref().unwrap();
    assert!(rmsd.estimate > 0.5 && rmsd.estimate < 10.0, "{rmsd:?}");
    // The first exit over more runs is at a smaller (or equal) σ.
    let exits: Vec<f64> = st
        .first_exit
        .sigma_for_runs
        .iter()
        .filter_map(|x| x.sigma.as_ref().map(|e| e.estimate))
        .collect();
    assert!(!exits.is_empty());
    assert!(exits.windows(2).all(|w| w[1] <= w[0]), "{exits:?}");
}
