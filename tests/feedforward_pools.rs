//! The afferent pools scheduled in closed form (`network::event`, "Feedforward pools") give
//! the spikes the search gives, for less work.

mod spiking_support;

use spiking_support::{common_prefix, drive};
use spindle::network::compile::CompiledController;
use spindle::network::event::{EventOptions, EventSim};
use spindle::network::spec::NetworkSpec;
use spindle::Problem;

fn compiled(plant: &str, network: &str) -> CompiledController {
    let problem = Problem::new(plant).unwrap().sigma(1e-7).build().unwrap();
    problem
        .compile(&NetworkSpec::shipped(network).unwrap())
        .unwrap()
}

#[test]
fn scheduled_pools_fire_the_searched_spikes() {
    // The SDP under the signal code: 7 500 afferents, whose spikes are most of the network's.
    let net = compiled("sdp", "bicycle_signal");
    let audit = EventOptions {
        audit_instants: true,
        ..EventOptions::default()
    };
    // The audit (a scan of every neuron at every instant) checks the schedule's run only.
    let (on, on_stats, _) = drive(&net, 12, audit);
    let searched = EventOptions {
        schedule_pools: false,
        ..EventOptions::default()
    };
    let (off, off_stats, _) = drive(&net, 12, searched);
    let same = common_prefix(&on, &off, 1e-11);
    eprintln!(
        "scheduled {} spikes, {} substeps; searched {} spikes, {} substeps; {same} the same",
        on.total(),
        on_stats.substeps,
        off.total(),
        off_stats.substeps
    );
    assert!(
        on.total() > 2_000,
        "the afferents must fire: {}",
        on.total()
    );
    // Spike for spike, within the engines' tolerances, until a near-tie goes the other way.
    assert!(
        same as f64 >= 0.99 * off.total() as f64,
        "{same} of {}",
        off.total()
    );
    assert!((on.total() as f64 / off.total() as f64 - 1.0).abs() < 0.01);
    // The pools' spikes and refractory ends no longer cost a search each.
    assert!(
        (on_stats.substeps as f64) < 0.8 * off_stats.substeps as f64,
        "{} vs {}",
        on_stats.substeps,
        off_stats.substeps
    );
}

#[test]
fn only_the_afferent_pools_are_scheduled() {
    // The motor pools read the recurrent layer's target: they stay in the search, so turning
    // the schedule off changes nothing about them but the afferents' cost.
    let net = compiled("sdp", "bicycle_signal");
    let on = EventSim::new(net.network.clone(), net.z0.clone(), EventOptions::default()).unwrap();
    let [aff, rec, mot] = net.layout.layer_sizes();
    assert_eq!(on.scheduled_neurons(), aff);
    assert!(rec > 0 && mot > 0);
    let off = EventOptions {
        schedule_pools: false,
        ..EventOptions::default()
    };
    let off = EventSim::new(net.network.clone(), net.z0.clone(), off).unwrap();
    assert_eq!(off.scheduled_neurons(), 0);
}
