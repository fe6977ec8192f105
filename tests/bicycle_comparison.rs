//! The bicycle comparisons in the CIP comparison's form: `comparison.json` carries the CIP
//! comparison's keys, two seeds per σ on common random numbers, and the RMSD is that of the
//! plant's balance angle (the combined-CoG lean: the number a sweep's rate run gives).

use spindle::experiments::compare::{load_comparison, run_comparison};
use spindle::experiments::sweep::{noise_seed, run_point, Setup};
use std::path::Path;

#[test]
fn a_short_bdp_comparison_has_the_cip_keys_and_two_seeds_per_sigma() {
    let mut cfg = load_comparison(Path::new("experiments/bdp_spiking_vs_rate.toml")).unwrap();
    assert_eq!(cfg.seeds, 2, "the shipped config runs 2 seeds");
    cfg.sigmas = vec![1e-8, 1e-7];
    cfg.neurons = Some(vec![50]);
    cfg.sim.warmup_s = 0.5;
    cfg.sim.duration_s = 1.0;
    cfg.output.raster_window_s = 0.5;
    cfg.output.no_figures = true;
    cfg.validate().unwrap();
    let dir = std::env::temp_dir().join(format!("spindle-bdp-cmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rows = run_comparison(&cfg, Some(&dir)).unwrap();

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("comparison.json")).unwrap())
            .unwrap();
    let json = json.as_array().unwrap();
    assert_eq!(json.len(), 4, "2 σ × 2 seeds");
    for row in json {
        for key in [
            "sigma",
            "neurons",
            "seed_index",
            "rmsd_deg_rate",
            "rmsd_deg_spiking",
            "theta_rms_diff_deg",
            "fell_rate",
            "fell_spiking",
            "rate_hz_per_layer",
            "neurons_per_layer",
            "cv_isi",
            "wall_s_spiking",
            "wall_s_rate",
            "failed",
            "failure",
        ] {
            assert!(row.get(key).is_some(), "comparison.json lacks {key}: {row}");
        }
        for layer in ["afferent", "recurrent", "motor"] {
            assert!(row["neurons_per_layer"][layer].as_u64().unwrap() > 0);
        }
    }
    // Grid order σ major, seed minor; seed index r has the same noise at every σ.
    let order: Vec<(f64, usize)> = rows.iter().map(|r| (r.sigma, r.seed_index)).collect();
    assert_eq!(order, [(1e-8, 0), (1e-8, 1), (1e-7, 0), (1e-7, 1)]);
    for r in &rows {
        assert_eq!(r.seed, noise_seed(cfg.seed, r.seed_index));
    }
    assert_ne!(rows[0].seed, rows[1].seed);
    assert_ne!(rows[0].rmsd_deg_rate, rows[1].rmsd_deg_rate);
    let csv = std::fs::read_to_string(dir.join("comparison.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);

    // The rate half is the sweep's rate run on the same noise, bit for bit: the same balance
    // angle (combined-CoG lean), not a CIP state index.
    let exp = cfg.experiment_config();
    let setup = Setup::new(&exp).unwrap();
    for (i, r) in rows.iter().enumerate() {
        let design = setup.design(&exp, r.sigma).unwrap();
        let run = run_point(&exp, &setup, &design, i / 2, r.seed_index, r.sigma).unwrap();
        assert_eq!(run.seed, r.seed);
        assert!(!r.fell_rate && run.rmsd_deg > 0.0);
        assert_eq!(
            run.rmsd_deg.to_bits(),
            r.rmsd_deg_rate.to_bits(),
            "σ = {}, seed {}",
            r.sigma,
            r.seed_index
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The shipped comparison for `kind` at `sigmas` with `seeds` seeds, shortened, no raster or
/// figures; `network` replaces the config's shipped network.
fn shortened(
    kind: &str,
    network: Option<&str>,
    sigmas: &[f64],
    seeds: u32,
    warmup_s: f64,
    duration_s: f64,
) -> spindle::experiments::compare::ComparisonConfig {
    let path = format!("experiments/{kind}_spiking_vs_rate.toml");
    let mut cfg = load_comparison(Path::new(&path)).unwrap();
    if let Some(name) = network {
        cfg.network = name.into();
        cfg.network_spec = Some(spindle::network::spec::NetworkSpec::shipped(name).unwrap());
    }
    cfg.sigmas = sigmas.to_vec();
    cfg.seeds = seeds;
    cfg.sim.warmup_s = warmup_s;
    cfg.sim.duration_s = duration_s;
    cfg.output.raster = spindle::experiments::raster::RasterMode::None;
    cfg.output.no_figures = true;
    cfg.validate().unwrap();
    cfg
}

/// Both bicycles at two σ a decade apart, two seeds each, on the same noise: the spiking
/// controller (the shipped bicycle network, innovation-coding afferents) stays upright, and
/// the geometric mean of its RMSD over the rate controller's is close to 1.
///
/// One window's ratio is a poor statistic: spike trains of two exact runs (an engine change
/// within `time_tol_s`, or the same engine at another `time_tol_s`) part within ~50 ms, and
/// the bicycles' slow closed-loop modes turn that into window-to-window scatter. Over 20
/// points (8 s windows), three exact realisations gave ratio-of-ratios with a log-sd of
/// 0.42–0.49, and the time_tol_s = 0.5e-12 run sat 1.25x (1.01–1.55) above the 1e-12 one.
/// One seed at both σ is one noise pattern, so four points from two seeds: the shipped grid's
/// own points at these σ. Over the shipped 4 s grids the log-ratio has sd 0.40–0.46 and
/// geometric mean 1.24 (BDP) and 1.33 (SDP), so 2.9 is about 3.5 sd of a 4-point mean above
/// them; the old network (resolution 0.002) was 3–5x. Measured here: BDP 1.57, SDP 1.54.
/// Not the 1.25x target, which the README reports from the full grids.
#[test]
fn the_bicycle_network_balances_both_bicycles_close_to_the_rate_rmsd() {
    for (kind, sigmas) in [("bdp", [1e-8, 1e-7]), ("sdp", [1e-7, 1e-6])] {
        // The shipped grid's warm-up and window: these are four of its points.
        let cfg = shortened(kind, None, &sigmas, 2, 5.0, 4.0);
        let rows = run_comparison(&cfg, None).unwrap();
        assert_eq!(rows.len(), 4);
        let mut log_sum = 0.0;
        for r in &rows {
            assert!(!r.fell_rate && !r.fell_spiking, "{kind} σ = {}", r.sigma);
            let ratio = r.rmsd_deg_spiking / r.rmsd_deg_rate;
            eprintln!(
                "{kind} σ = {} seed {}: spiking/rate RMSD {ratio:.3}",
                r.sigma, r.seed_index
            );
            log_sum += ratio.ln();
        }
        let geo = (log_sum / rows.len() as f64).exp();
        eprintln!("{kind}: geometric mean {geo:.3}");
        assert!(geo <= 2.9, "{kind}: geometric-mean ratio {geo}");
    }
}

/// `bicycle_sparse` (500 neurons, sensitivity metric) keeps every layer's mean rate under
/// 100 Hz on both bicycles and stays close to the rate RMSD (the 200-neuron uniform network's
/// recurrent layer fires at ≈ 750 Hz). Measured here: BDP 1.34, SDP 1.37.
#[test]
fn the_sparse_bicycle_network_keeps_every_layer_under_100_hz() {
    for (kind, sigma) in [("bdp", 1e-8), ("sdp", 1e-7)] {
        let cfg = shortened(kind, Some("bicycle_sparse"), &[sigma], 1, 2.0, 8.0);
        let r = &run_comparison(&cfg, None).unwrap()[0];
        assert!(!r.fell_rate && !r.fell_spiking, "{kind}");
        assert_eq!(r.neurons_per_layer["recurrent"], 500);
        for (layer, hz) in &r.rate_hz_per_layer {
            assert!(*hz > 1.0 && *hz <= 100.0, "{kind} {layer}: {hz} Hz");
        }
        // One 8 s window: a sanity bound (log-ratio sd ≈ 0.3 between exact realisations).
        let ratio = r.rmsd_deg_spiking / r.rmsd_deg_rate;
        eprintln!("{kind}: spiking/rate RMSD {ratio:.3}");
        assert!(ratio <= 3.0, "{kind}: spiking/rate RMSD {ratio}");
    }
}
