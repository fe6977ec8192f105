//! The event engine's exactness audit (`[simulation] audit = true`) on the shipped closed
//! loops: at every spike instant of a run, no neuron is past threshold unless a located
//! crossing or the end of its refractory period put it there. An engine whose bounds let a
//! crossing through fails here with the neuron and the time.

use spindle::network::spec::{NetworkSpec, SimMode};
use spindle::Problem;

fn audited(name: &str) -> NetworkSpec {
    let mut spec = NetworkSpec::shipped(name).unwrap();
    let SimMode::Event { time_tol_s, .. } = spec.mode else {
        panic!("{name} is not event-driven");
    };
    spec.mode = SimMode::Event {
        time_tol_s,
        audit: true,
    };
    spec
}

#[test]
fn the_shipped_bicycle_networks_pass_the_instant_audit_in_closed_loop() {
    for (plant, net, sigma) in [
        ("bdp", "bicycle", 1e-7),
        ("bdp", "bicycle_sparse", 1e-7),
        ("sdp", "bicycle", 1e-6),
    ] {
        let problem = Problem::new(plant)
            .unwrap()
            .sigma(sigma)
            .seed(1)
            .warmup_s(0.0)
            .duration_s(0.6)
            .store_spikes(false)
            .build()
            .unwrap();
        let run = problem.run_spiking(&audited(net));
        let run = run.unwrap_or_else(|e| panic!("{plant} {net}: {e}"));
        assert!(!run.outcome.fell, "{plant} {net}");
        let spikes: f64 = run
            .layers
            .iter()
            .map(|l| l.rate_hz * l.neurons as f64)
            .sum();
        assert!(spikes > 1e4, "{plant} {net}: {spikes} spikes/s");
    }
}

#[test]
fn the_default_cip_network_passes_the_instant_audit_in_closed_loop() {
    let problem = Problem::new("cip")
        .unwrap()
        .sigma(1e-2)
        .seed(1)
        .warmup_s(0.0)
        .duration_s(3.0)
        .store_spikes(false)
        .build()
        .unwrap();
    let run = problem.run_spiking(&audited("default")).unwrap();
    assert!(!run.outcome.fell);
}

#[test]
fn the_audit_is_an_event_mode_option_only() {
    let text = spindle::network::spec::SHIPPED_NETWORKS
        .iter()
        .find(|(name, _)| *name == "default")
        .unwrap()
        .1;
    let on = text.replace("mode = \"event\" ", "mode = \"event\"\naudit = true ");
    let spec = NetworkSpec::parse(&on, "audited").unwrap();
    assert!(matches!(spec.mode, SimMode::Event { audit: true, .. }));
    let clocked = text
        .replace(
            "mode = \"event\" ",
            "mode = \"clocked\"\ndt_s = 1e-4\naudit = true ",
        )
        .replace("time_tol_s =", "# time_tol_s =");
    let err = NetworkSpec::parse(&clocked, "clocked")
        .unwrap_err()
        .to_string();
    assert!(err.contains("simulation.audit"), "{err}");
}
