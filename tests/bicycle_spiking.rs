//! The spiking half of Fig. 4: the compiled network balances both bicycles on the rate runs'
//! noise, and its RMSD falls with σ like the rate controller's.

use spindle::config::ExperimentConfig;
use spindle::experiments::balance;

fn config(kind: &str) -> ExperimentConfig {
    config_with(kind, "bicycle", 4.0)
}

/// The short Fig. 4 config of `kind` with `network` for the spiking half and windows of
/// `duration_s` after 1 s.
fn config_with(kind: &str, network: &str, duration_s: f64) -> ExperimentConfig {
    let text = format!(
        r#"
version = 1
name = "spiking_{kind}_short"
[plant]
kind = "{kind}"
[control]
dt_s = 0.01
x_max = [0.3301, 0.7057, 0.7057, 0.5645, 1.2070, 1.2070]
target = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
shared_variance = 0.5
sensing = [[0.0, -1.0, 1.0]]
[sim]
model = "nonlinear"
saturate = true
warmup_s = 1.0
duration_s = {duration_s}
fall_threshold_rad = 0.5
[sweep]
sigma_min = 1e-9
sigma_max = 1e-7
per_decade = 1
seeds = 1
seed = 240300951
[output]
no_figures = true
[spiking]
network = "{network}"
sigma_stride = 2
"#
    );
    ExperimentConfig::parse(&text, "test").unwrap()
}

#[test]
fn spiking_rmsd_falls_with_sigma_on_both_bicycles_beside_the_rate_controller() {
    // The networks fig4_bdp.toml and fig4_sdp.toml run: the paper's sensory model.
    for (kind, network) in [
        ("bdp", "bicycle_signal_bdp_axis"),
        ("sdp", "bicycle_signal_axis"),
    ] {
        let report = balance::run(&config_with(kind, network, 8.0), None, &|| {}).unwrap();
        let sp = report.spiking.as_ref().expect("spiking half");
        let sig: Vec<f64> = sp.rows.iter().map(|r| r.sigma).collect();
        assert_eq!(
            sig.len(),
            2,
            "{kind}: stride 2 over 3 σ runs σ = 1e-9 and 1e-7"
        );
        assert!((sig[0] - 1e-9).abs() < 1e-18 && (sig[1] - 1e-7).abs() < 1e-16);
        for r in &sp.rows {
            assert_eq!(
                r.fell_fraction, 0.0,
                "{kind}: spiking fell at σ = {}",
                r.sigma
            );
        }
        let spk: Vec<f64> = sp.rows.iter().map(|r| r.rmsd_deg_mean).collect();
        let rate = |s: f64| {
            report
                .rows
                .iter()
                .find(|r| (r.sigma / s - 1.0).abs() < 1e-9)
                .unwrap()
                .rmsd_deg_mean
        };
        eprintln!(
            "{kind}: spiking RMSD {spk:?}, rate {:?}",
            [rate(1e-9), rate(1e-7)]
        );
        // A linear loop's RMSD scales with √σ: 100× σ gives 10× RMSD for the rate
        // controller; the spiking one must fall at least 3× as well.
        assert!(
            spk[1] > 3.0 * spk[0],
            "{kind}: spiking RMSD {spk:?} does not fall with σ"
        );
        assert!(rate(1e-7) > 3.0 * rate(1e-9));
        // Same noise, a network compiled from the same design: within a factor. One 8 s
        // window each, so the bound is wide: the BDP's spiking and rate trajectories part
        // within seconds, and 8 s windows scatter 0.6–1.9× (bdp_signal_vs_rate.toml).
        // Measured: BDP 1.26 and 1.29, SDP 1.00 and 0.99. The 1.25× checks over 40 s are in
        // tests/signal_code.rs. (With the innovation network `bicycle` and 4 s windows,
        // this seed's BDP ratio at 1e-7 went from 1.5 to 0.29 when the eighth engine round
        // moved its spikes within tolerance.)
        for (s, v) in sig.iter().zip(&spk) {
            let ratio = v / rate(*s);
            eprintln!("{kind} σ = {s}: spiking/rate RMSD {ratio:.2}");
            assert!(
                (0.4..8.0).contains(&ratio),
                "{kind}: spiking/rate RMSD at σ = {s}: {ratio}"
            );
        }
    }
}

#[test]
fn a_spiking_section_with_more_seeds_than_the_sweep_is_an_error_naming_the_field() {
    let mut cfg = config("bdp");
    cfg.spiking.as_mut().unwrap().seeds = 2;
    let err = cfg.validate().unwrap_err().to_string();
    assert!(err.contains("spiking.seeds"), "{err}");
}

#[test]
fn the_bicycle_pelvic_signal_is_almost_fully_predictable_unlike_the_cip_ankle_signal() {
    // Why the bicycle network codes the innovation: the compiler's afferent scale is sd(y)
    // for the signal code and sd(y − C x̂) for the innovation code.
    use spindle::experiments::sweep::Setup;
    use spindle::network::compile::compile_controller;
    use spindle::network::spec::{AfferentCode, NetworkSpec};
    let ratio = |cfg: &ExperimentConfig, sigma: f64| {
        let setup = Setup::new(cfg).unwrap();
        let design = setup.design(cfg, sigma).unwrap();
        let mut spec = NetworkSpec::shipped("bicycle").unwrap();
        let mut scale = |code| {
            spec.afferent_code = code;
            compile_controller(&design, 0.01, &setup.target, &spec)
                .unwrap()
                .norm
                .y_scale[0]
        };
        scale(AfferentCode::Innovation) / scale(AfferentCode::Signal)
    };
    let bdp = ratio(&config("bdp"), 1e-7);
    assert!((1e-4..1e-3).contains(&bdp), "BDP sd(e)/sd(y) = {bdp:e}");
    let mut cip = config("bdp");
    cip.plant.kind = "cip".into();
    cip.control.x_max = vec![0.2137, 0.3655];
    cip.control.target = vec![0.0156, 0.0];
    cip.control.sensing = None;
    let c = ratio(&cip, 1e-2);
    assert!(c > 0.5, "CIP sd(e)/sd(y) = {c}");
}

#[test]
fn the_spiking_half_resumes_from_its_stored_points_with_an_identical_table() {
    let mut cfg = config("bdp");
    cfg.sim.duration_s = 1.5;
    cfg.sim.warmup_s = 0.5;
    cfg.sweep.sigma_max = 1e-8;
    let dir = std::env::temp_dir().join(format!("spindle_spiking_resume_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    balance::run(&cfg, Some(&dir), &|| {}).unwrap();
    let first = std::fs::read(dir.join("summary_spiking.csv")).unwrap();
    let stored: Vec<_> = std::fs::read_dir(dir.join("points"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("spiking_")
        })
        .collect();
    assert_eq!(stored.len(), 1, "one spiking point (σ = 1e-9, seed 0)");
    // A rerun with the point present reads it; with it gone recomputes it: same bytes.
    balance::run(&cfg, Some(&dir), &|| {}).unwrap();
    assert_eq!(
        std::fs::read(dir.join("summary_spiking.csv")).unwrap(),
        first
    );
    std::fs::remove_file(&stored[0]).unwrap();
    balance::run(&cfg, Some(&dir), &|| {}).unwrap();
    assert_eq!(
        std::fs::read(dir.join("summary_spiking.csv")).unwrap(),
        first
    );
    // Selecting more points reuses the stored one; a different network refuses them.
    cfg.spiking.as_mut().unwrap().sigma_max = Some(1e-9);
    balance::run(&cfg, Some(&dir), &|| {}).unwrap();
    assert_eq!(
        std::fs::read(dir.join("summary_spiking.csv")).unwrap(),
        first
    );
    cfg.spiking.as_mut().unwrap().neurons = Some(100);
    let err = balance::run(&cfg, Some(&dir), &|| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("different experiment") && err.contains("neurons"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_spiking_network_is_an_error_before_any_run() {
    // Networks are resolved when the config is read: a bad name never reaches a run.
    let text = toml::to_string(&config("bdp"))
        .unwrap()
        .replace("network = \"bicycle\"", "network = \"no_such_net\"");
    let err = ExperimentConfig::parse(&text, "test")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no_such_net") && err.contains("bicycle"),
        "{err}"
    );
}
