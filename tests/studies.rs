//! The scaling and silencing studies, shortened: real closed loops on the CIP with a tiny grid.

use spindle::analysis::fit::fit_loglog;
use spindle::config::SHIPPED_EXPERIMENTS;
use spindle::experiments::compare::compare_point;
use spindle::experiments::mix_seed;
use spindle::experiments::scaling::{fit_all, parse_scaling, run_scaling, ScalingPoint};
use spindle::experiments::silencing::{parse_silencing, silencing_point, SilencingConfig};
use spindle::experiments::study::CountingAllocator;
use spindle::experiments::sweep::Setup;
use spindle::network::controller::Silencing;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn shipped(name: &str) -> &'static str {
    SHIPPED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap()
}

#[test]
fn the_uncapped_rule_differs_from_the_capped_one_only_above_the_cap() {
    let cfg = parse_scaling(shipped("scaling_cip.toml"), "test", None).unwrap();
    let labels: Vec<&str> = cfg.rules.iter().map(|r| r.label()).collect();
    assert_eq!(labels, ["fixed", "inverse_n", "inverse_n_all"]);
    for (n, capped, all) in [(1000, 250, 250), (10000, 250, 2500)] {
        let a = cfg.spec_for(1, n, 0).unwrap();
        let b = cfg.spec_for(2, n, 0).unwrap();
        assert_eq!(a.afferent.neurons_per_sign, capped);
        assert_eq!(b.afferent.neurons_per_sign, all);
        assert_eq!(b.motor.neurons_per_sign, all);
        assert_eq!(a.recurrent_decoder_norm(), b.recurrent_decoder_norm());
    }
}

fn short_scaling() -> spindle::experiments::scaling::ScalingConfig {
    let mut cfg = parse_scaling(shipped("scaling_cip.toml"), "test", None).unwrap();
    cfg.neurons = vec![25, 100, 400];
    cfg.seeds = vec![1];
    cfg.rules.retain(|r| r.label() == "inverse_n");
    cfg.sim.warmup_s = 1.0;
    cfg.sim.duration_s = 4.0;
    cfg.validate().unwrap();
    cfg
}

#[test]
fn inverse_n_error_falls_with_n_and_runs_reproduce_at_any_thread_count() {
    let cfg = short_scaling();
    let dir = std::env::temp_dir().join(format!("spindle-scaling-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let two = pool(2)
        .install(|| run_scaling(&cfg, Some(&dir), &|_| {}))
        .unwrap();
    let p = &two.points;
    assert_eq!(p.len(), 3);
    for q in p {
        assert!(!q.fell_spiking && !q.fell_rate, "{q:?}");
    }
    let diffs: Vec<f64> = p.iter().map(|q| q.theta_rms_diff_deg).collect();
    let errs: Vec<f64> = p.iter().map(|q| q.xhat_error_norm).collect();
    eprintln!("Δθ {diffs:?} deg, x̂ error {errs:?}");
    assert!(diffs.windows(2).all(|w| w[1] < w[0]), "{diffs:?}");
    assert!(errs.windows(2).all(|w| w[1] < w[0]), "{errs:?}");
    let fit = two
        .fits
        .iter()
        .find(|f| f.quantity == "xhat_error_norm" && f.range_index == 0)
        .unwrap();
    assert!(fit.slope.unwrap() < -0.6, "{fit:?}");
    // Constant rate per neuron under 1/N (within a factor 2 over 16× in N).
    let rates: Vec<f64> = p.iter().map(|q| q.rate_hz_recurrent).collect();
    let (lo, hi) = rates
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), r| (a.min(*r), b.max(*r)));
    assert!(lo > 0.0 && hi < 2.0 * lo, "{rates:?}");
    // The heap meter sees the larger network.
    assert!(p.iter().all(|q| q.heap_peak_mb > 0.0), "{p:?}");
    assert!(p[2].heap_peak_mb > p[0].heap_peak_mb, "{p:?}");

    // One thread, no store: the same numbers bit for bit (wall time and memory aside).
    let one = pool(1)
        .install(|| run_scaling(&cfg, None, &|_| {}))
        .unwrap();
    let key = |q: &ScalingPoint| {
        let mut q = q.clone();
        q.wall_per_sim_s = 0.0;
        q.wall_s_spiking = 0.0;
        q.wall_s_rate = 0.0;
        q.heap_peak_mb = 0.0;
        toml::to_string(&q).unwrap()
    };
    for (a, b) in one.points.iter().zip(&two.points) {
        assert_eq!(key(a), key(b));
    }

    // The folder, and a resumed run that computes nothing.
    for f in [
        "summary.csv",
        "summary.json",
        "fits.json",
        "runs.csv",
        "manifest.json",
        "theta_rms_diff_deg.npy",
        "scaling.png",
        "scaling.svg",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let again = run_scaling(&cfg, Some(&dir), &|_| {}).unwrap();
    assert_eq!(again.computed, 0);
    let stored: ScalingPoint = spindle::experiments::run_folder::PointStore::of(&dir)
        .load("r0_n02_s000")
        .unwrap()
        .unwrap();
    assert_eq!(
        toml::to_string(&stored).unwrap(),
        toml::to_string(&two.points[2]).unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fitted_slope_of_an_exact_power_law_is_its_exponent() {
    let cfg = short_scaling();
    let make = |n: usize, seed: usize| ScalingPoint {
        rule: 0,
        scaling: "inverse_n".into(),
        neurons: n,
        seed_index: seed,
        seed: "0".into(),
        afferent_per_sign: 1,
        motor_per_sign: 1,
        recurrent_decoder_norm: 1.0,
        fell_rate: false,
        fell_spiking: false,
        theta_rms_diff_deg: 0.3 * (n as f64).powf(-1.0),
        rmsd_deg_rate: 1.0,
        rmsd_deg_spiking: 1.0,
        xhat_error_norm: 2.0 * (n as f64).powf(-0.75),
        xhat_error_first: 1.0,
        torque_rms_error_nm: 1.0,
        rate_hz_afferent: 1.0,
        rate_hz_recurrent: 2.5,
        rate_hz_motor: 1.0,
        spikes_total: 1,
        cv_isi: 1.0,
        wall_per_sim_s: 1e-4 * (n as f64).powf(1.25),
        wall_s_spiking: 1.0,
        wall_s_rate: 1.0,
        heap_peak_mb: 0.01 * n as f64,
        failure: Default::default(),
    };
    let points: Vec<ScalingPoint> = [25usize, 100, 400]
        .iter()
        .flat_map(|&n| (0..2).map(move |s| make(n, s)))
        .collect();
    let fits = fit_all(&cfg, &points);
    let slope = |q: &str| {
        let f = fits
            .iter()
            .find(|f| f.quantity == q && f.range_index == 0)
            .unwrap();
        assert!(f.slope_ci95.unwrap() < 1e-9, "{f:?}");
        assert_eq!(f.points, 6);
        f.slope.unwrap()
    };
    assert!((slope("theta_rms_diff_deg") + 1.0).abs() < 1e-12);
    assert!((slope("xhat_error_norm") + 0.75).abs() < 1e-12);
    assert!(slope("rate_hz_recurrent").abs() < 1e-12);
    assert!((slope("wall_per_sim_s") - 1.25).abs() < 1e-12);
    assert!((slope("heap_peak_mb") - 1.0).abs() < 1e-12);
    // A fallen run's error is left out of the fit, its cost is not.
    let mut with_fall = points.clone();
    with_fall[0].fell_spiking = true;
    with_fall[0].theta_rms_diff_deg = 1e3;
    let fits = fit_all(&cfg, &with_fall);
    let f = |q: &str| {
        fits.iter()
            .find(|f| f.quantity == q && f.range_index == 0)
            .unwrap()
            .points
    };
    assert_eq!(f("theta_rms_diff_deg"), 5);
    assert_eq!(f("wall_per_sim_s"), 6);
    // And the direct fit agrees.
    let x = [25.0, 100.0, 400.0];
    let y: Vec<f64> = x.iter().map(|n: &f64| 0.3 / n).collect();
    assert!((fit_loglog(&x, &y).unwrap().slope + 1.0).abs() < 1e-12);
}

fn short_silencing() -> SilencingConfig {
    let mut cfg = parse_silencing(shipped("silencing_cip.toml"), "test", None).unwrap();
    cfg.neurons = 200;
    cfg.seeds = 1;
    cfg.fractions = vec![0.0, 0.5, 0.95];
    cfg.sim.warmup_s = 1.0;
    cfg.sim.duration_s = 6.0;
    cfg.at_s = 3.0;
    cfg.validate().unwrap();
    cfg
}

#[test]
fn silencing_matches_the_comparison_and_survivors_take_over() {
    let cfg = short_silencing();
    let exp = cfg.experiment().unwrap();
    let setup = Setup::new(&exp).unwrap();
    let design = setup.design(&exp, cfg.sigma).unwrap();
    let spec = cfg.spec_for(0).unwrap();
    let seed = mix_seed(cfg.seed, 0, 0);
    let (p0, _) = silencing_point(&cfg, &setup, &design, 0, 0).unwrap();
    let (p50, _) = silencing_point(&cfg, &setup, &design, 1, 0).unwrap();
    let (p95, _) = silencing_point(&cfg, &setup, &design, 2, 0).unwrap();

    // 0 %: exactly the un-silenced comparison on the same noise.
    let plain = compare_point(&setup, &design, &spec, cfg.sigma, seed, None, 0.0).unwrap();
    assert_eq!(p0.silenced_neurons, 0);
    assert_eq!(p0.rmsd_deg_spiking, plain.rmsd_deg_spiking);
    assert_eq!(p0.rmsd_deg_rate, plain.rmsd_deg_rate);
    assert_eq!(p0.fell_spiking, plain.fell_spiking);
    // 50 %: exactly the controller's own silencing option with the same subset seed.
    let own = compare_point(
        &setup,
        &design,
        &spec,
        cfg.sigma,
        seed,
        Some(Silencing {
            at_s: cfg.at_s,
            fraction: 0.5,
            seed: mix_seed(cfg.seed, 2, 0),
        }),
        0.0,
    )
    .unwrap();
    assert_eq!(p50.silenced_neurons, 100);
    assert_eq!(p50.rmsd_deg_spiking, own.rmsd_deg_spiking);
    assert_ne!(p50.rmsd_deg_spiking, p0.rmsd_deg_spiking);

    eprintln!("{p0:?}\n{p50:?}\n{p95:?}");
    assert_eq!(p95.silenced_neurons, 190);
    // The survivors carry the load: their rate rises severalfold once 95 % are silent,
    // while at 0 % the population's rate before and after stays within a factor 1.5.
    assert!(
        p95.survivor_rate_after_hz > 3.0 * p95.survivor_rate_before_hz,
        "{p95:?}"
    );
    let r0 = p0.survivor_rate_after_hz / p0.survivor_rate_before_hz;
    assert!((1.0 / 1.5..1.5).contains(&r0), "{p0:?}");
    // Silencing never touches the rate reference.
    assert_eq!(p95.rmsd_deg_rate, p0.rmsd_deg_rate);
}

#[test]
fn bad_study_configs_name_the_field() {
    let scaling = shipped("scaling_cip.toml");
    let silencing = shipped("silencing_cip.toml");
    let s_cases = [
        (scaling.replace("version = 1", "version = 2"), "version"),
        (
            scaling.replace("seed = 240300951", "seed = 1\nbogus = 2"),
            "bogus",
        ),
        (
            scaling.replace("neurons = [10,", "neurons = [0,"),
            "neurons[0]",
        ),
        (
            scaling.replace("seeds   = [4, 4, 4, 4, 4, 4, 4, 3, 2]", "seeds = [4, 4]"),
            "seeds",
        ),
        (
            scaling.replace("max_neurons = 100000", "max_neurons = 0"),
            "rules[2].max_neurons",
        ),
        (
            scaling.replace("name = \"inverse_n_all\"", "name = \"inverse_n\""),
            "rules[2].name",
        ),
        (
            scaling.replace("name = \"inverse_n_all\"", "name = \"all, pools\""),
            "rules[2].name",
        ),
        (
            scaling.replace("pools_per_recurrent = 0.25", "pools_per_recurrent = -1.0"),
            "rules[1].pools_per_recurrent",
        ),
        (scaling.replace("sigma = 1e-2", "sigma = -1.0"), "sigma"),
        (
            scaling.replace("[1000, 100000]]", "[1000, 100]]"),
            "fit_ranges[2]",
        ),
    ];
    for (text, field) in s_cases {
        let e = parse_scaling(&text, "test", None).unwrap_err().to_string();
        assert!(e.contains(field), "expected `{field}` in: {e}");
    }
    let q_cases = [
        (silencing.replace("at_s = 15.0", "at_s = 50.0"), "at_s"),
        (
            silencing.replace("fractions = [0.0,", "fractions = [-0.1,"),
            "fractions[0]",
        ),
        (silencing.replace("seeds = 4", "seeds = 0"), "seeds"),
        (
            silencing.replace("neurons = 1000", "neurons = -5"),
            "neurons",
        ),
        (
            silencing.replace("kind = \"silencing\"", "kind = \"scaling\""),
            "kind",
        ),
    ];
    for (text, field) in q_cases {
        let e = parse_silencing(&text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(field), "expected `{field}` in: {e}");
    }
}
