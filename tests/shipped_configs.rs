//! Every shipped experiment parses, validates and runs in a shortened form, and the files on
//! disk are the ones embedded in the binary.

use spindle::config::{ExperimentConfig, Kind, SHIPPED_EXPERIMENTS};
use spindle::experiments::dispatch::{AnyConfig, Source};
use spindle::experiments::{balance, compare, scaling, silencing};
use std::path::Path;

#[test]
fn embedded_copies_match_the_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    on_disk.sort();
    let mut shipped: Vec<String> = SHIPPED_EXPERIMENTS
        .iter()
        .map(|(n, _)| n.to_string())
        .collect();
    shipped.sort();
    assert_eq!(
        on_disk, shipped,
        "experiments/ and SHIPPED_EXPERIMENTS disagree"
    );
    for (name, text) in SHIPPED_EXPERIMENTS {
        assert_eq!(
            std::fs::read_to_string(dir.join(name)).unwrap(),
            *text,
            "{name}"
        );
    }
}

#[test]
fn every_shipped_experiment_runs_shortened() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    for (name, _) in SHIPPED_EXPERIMENTS {
        let kind = AnyConfig::load(Source::Path(&dir.join(name)))
            .unwrap()
            .kind();
        match kind {
            Kind::Scaling => {
                run_scaling_shortened(&dir.join(name));
                continue;
            }
            Kind::Silencing => {
                run_silencing_shortened(&dir.join(name));
                continue;
            }
            Kind::Comparison => {
                run_comparison_shortened(&dir.join(name));
                continue;
            }
            Kind::Sweep => {}
        }
        let mut cfg = ExperimentConfig::load(&dir.join(name)).unwrap();
        cfg.sim.warmup_s = 1.0;
        cfg.sim.duration_s = 4.0;
        cfg.sweep.seeds = 1;
        cfg.sweep.per_decade = 1;
        // The bottom three decades of the config's own grid, where every plant balances.
        cfg.sweep.sigma_max = cfg.sweep.sigma_min * 1e3;
        cfg.output.no_figures = true;
        // The spiking half at the smallest σ only (it costs ~2 s per simulated second).
        if let Some(sp) = cfg.spiking.as_mut() {
            sp.seeds = 1;
            sp.sigma_max = Some(cfg.sweep.sigma_min);
            // Its raster point too, over a short window: it reruns a spiking run.
            cfg.output.raster_window_s = Some(0.1);
        }
        cfg.validate().unwrap();
        let report = balance::run(&cfg, None, &|| {}).unwrap();
        assert!(report.rows.len() >= 4, "{name}");
        if let Some(sp) = &report.spiking {
            assert_eq!(sp.rows.len(), 1, "{name}");
            assert_eq!(sp.rows[0].fell_fraction, 0.0, "{name}: spiking fell");
        }
        let first = report.rows.first().unwrap();
        let last = report.rows.last().unwrap();
        assert!(
            first.rmsd_deg_mean < last.rmsd_deg_mean,
            "{name}: RMSD does not grow with σ"
        );
    }
}

/// A comparison at its smallest σ and N, one seed, for a few seconds: both controllers
/// upright and close on the CIP; on the bicycles the rate reference upright and the spiking
/// run complete (its network is being redesigned, issue 13).
fn run_comparison_shortened(path: &Path) {
    let mut cfg = compare::load_comparison(path).unwrap();
    cfg.sigmas.truncate(1);
    cfg.neurons = Some(vec![50]);
    cfg.seeds = 1;
    cfg.sim.warmup_s = 1.0;
    cfg.sim.duration_s = 4.0;
    cfg.output.no_figures = true;
    if cfg.plant.kind != "cip" {
        cfg.sim.warmup_s = 0.5;
        cfg.sim.duration_s = 1.5;
    }
    let rows = compare::run_comparison(&cfg, None).unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert!(!r.fell_rate, "{}", path.display());
    if cfg.plant.kind != "cip" {
        // The rate half ran whatever the spiking half did (fell or failed).
        assert!(r.rmsd_deg_rate > 0.0, "{}", path.display());
        return;
    }
    assert!(!r.fell_spiking && !r.failure.failed, "{}", path.display());
    assert!(
        r.theta_rms_diff_deg < 0.2 * r.rmsd_deg_rate,
        "{}: {r:?}",
        path.display()
    );
}

/// A scaling study at two small N, one seed, a few seconds: the rate reference stays upright
/// and every point is there. (On the BDP the spiking controller may fall on this build.)
fn run_scaling_shortened(path: &Path) {
    let mut cfg = scaling::load_scaling(path).unwrap();
    cfg.neurons = vec![10, 20];
    cfg.seeds = vec![1];
    cfg.rules.truncate(1);
    cfg.sim.warmup_s = 0.5;
    cfg.sim.duration_s = 1.5;
    cfg.output.no_figures = true;
    cfg.validate().unwrap();
    let out = scaling::run_scaling(&cfg, None, &|_| {}).unwrap();
    assert_eq!(out.points.len(), 2, "{}", path.display());
    assert!(
        out.points.iter().all(|p| !p.fell_rate),
        "{}",
        path.display()
    );
    assert_eq!(out.rows.len(), 2);
}

/// A silencing study at N = 50, 0 and 50 %, a few seconds: the 0 % run is upright.
fn run_silencing_shortened(path: &Path) {
    let mut cfg = silencing::load_silencing(path).unwrap();
    cfg.neurons = 50;
    cfg.seeds = 1;
    cfg.fractions = vec![0.0, 0.5];
    cfg.sim.warmup_s = 0.5;
    cfg.sim.duration_s = 3.0;
    cfg.at_s = 1.5;
    cfg.output.no_figures = true;
    cfg.validate().unwrap();
    let out = silencing::run_silencing(&cfg, None, &|_| {}).unwrap();
    assert_eq!(out.rows.len(), 2);
    assert_eq!(out.rows[0].fell_fraction, 0.0, "{}", path.display());
    assert!(out.rows[0].survivor_rate_before_hz > 0.0);
}
