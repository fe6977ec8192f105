//! The comparison experiment: config parsing, output folder, same-noise behaviour.

use spindle::experiments::compare::{
    default_comparison_text, load_comparison, parse_comparison, run_comparison,
};
use std::path::Path;

#[test]
fn shipped_config_parses_from_file_and_embedded() {
    let from_file = load_comparison(Path::new("experiments/cip_spiking_vs_rate.toml")).unwrap();
    let embedded = parse_comparison(default_comparison_text(), "embedded", None).unwrap();
    assert_eq!(from_file.spec().unwrap(), embedded.spec().unwrap());
    assert_eq!(from_file.sigmas, embedded.sigmas);
    // The kind is the config's explicit `kind`, never guessed from its content.
    let err = parse_comparison(include_str!("../experiments/fig2_cip.toml"), "fig2", None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("kind"), "{err}");
}

#[test]
fn bad_comparison_configs_name_the_field() {
    let text = default_comparison_text();
    let cases = [
        (text.replace("version = 1", "version = 2"), "version"),
        (
            text.replace("seed = 240300951", "seed = 240300951\nbogus = 1"),
            "bogus",
        ),
        (
            text.replace("neurons = [50, 200, 1000]", "neurons = [50, -3]"),
            "neurons[1]",
        ),
        (text.replace("sigmas = [", "sigmas = [-1.0, "), "sigmas[0]"),
        (
            text.replace(
                "network = \"../networks/default.toml\"",
                "network = \"nonexistent\"",
            ),
            "network",
        ),
    ];
    for (t, field) in cases {
        let e = parse_comparison(&t, "test", None).unwrap_err().to_string();
        assert!(e.contains(field), "expected `{field}` in: {e}");
    }
}

#[test]
fn comparison_writes_its_folder_and_the_spiking_loop_tracks_the_rate_loop() {
    let text = default_comparison_text()
        .replace("neurons = [50, 200, 1000]", "neurons = [100]")
        .replace(
            "sigmas = [1e-3, 3.2e-3, 1e-2, 3.2e-2, 5.6e-2, 0.1, 0.18, 0.32, 0.56, 1.0, 1.8, 3.2, 5.6, 10.0]",
            "sigmas = [1e-2]",
        )
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace("duration_s = 60.0", "duration_s = 8.0")
        .replace("raster_window_s = 2.0", "raster_window_s = 0.5");
    let cfg = parse_comparison(&text, "test", None).unwrap();
    let dir = std::env::temp_dir().join(format!("spindle-compare-{}", std::process::id()));
    let out = run_comparison(&cfg, Some(&dir)).unwrap();
    assert_eq!(out.len(), 1);
    let r = &out[0];
    assert!(!r.fell_rate && !r.fell_spiking);
    // Same noise: the spiking θ trace stays close to the rate trace (RMSD ≈ 1°).
    assert!(r.theta_rms_diff_deg < 0.1 * r.rmsd_deg_rate, "{r:?}");
    assert!((r.rmsd_deg_spiking / r.rmsd_deg_rate - 1.0).abs() < 0.1);
    assert!(
        r.xhat_rms_error_normalised
            .iter()
            .all(|e| *e > 0.0 && *e < 0.2),
        "{r:?}"
    );
    for layer in ["afferent", "recurrent", "motor"] {
        assert!(r.rate_hz_per_layer[layer] > 0.0, "{layer} silent");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("comparison.json")).unwrap())
            .unwrap();
    for key in [
        "sigma",
        "neurons",
        "rmsd_deg_rate",
        "rmsd_deg_spiking",
        "theta_rms_diff_deg",
        "xhat_rms_error",
        "fell_rate",
        "fell_spiking",
        "rate_hz_per_layer",
        "cv_isi",
    ] {
        assert!(json[0].get(key).is_some(), "comparison.json lacks {key}");
    }
    let (shape, times) =
        spindle::export::npy::read_npy_f64(&dir.join("raster_times_s.npy")).unwrap();
    let (_, layers) = spindle::export::npy::read_npy_u8(&dir.join("raster_layers.npy")).unwrap();
    let (_, neurons) = spindle::export::npy::read_npy_u32(&dir.join("raster_neurons.npy")).unwrap();
    assert_eq!(shape[0] as usize, layers.len());
    assert_eq!(neurons.len(), layers.len());
    assert!(times.iter().all(|t| (1.0..1.5).contains(t)));
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("raster.json")).unwrap()).unwrap();
    assert_eq!(meta["layers"][1]["neurons"], 100);
    for (&n, &l) in neurons.iter().zip(&layers) {
        let lay = &meta["layers"][l as usize];
        let first = lay["first_neuron"].as_u64().unwrap() as u32;
        let size = lay["neurons"].as_u64().unwrap() as u32;
        assert!((first..first + size).contains(&n));
    }
    assert!(dir.join("raster.png").exists() && dir.join("raster.svg").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
