//! Neurons no pool spike can reach keep their root query across pool spikes
//! (`network::event`, "Blind trees"), and the axis neurons of the recurrent layer
//! (`recurrent.axis_neurons`) are what makes the recurrent layer such neurons.

mod spiking_support;

use spiking_support::{common_prefix, drive};
use spindle::network::compile::{CompiledController, LAYER_MOTOR, LAYER_RECURRENT};
use spindle::network::event::{EventOptions, EventSim, EventStats};
use spindle::network::spec::NetworkSpec;
use spindle::Problem;

fn bdp_signal() -> CompiledController {
    let problem = Problem::new("bdp").unwrap().sigma(1e-8).build().unwrap();
    problem
        .compile(&NetworkSpec::shipped("bicycle_signal_bdp_axis").unwrap())
        .unwrap()
}

#[test]
fn an_afferent_spike_moves_only_the_axis_neurons() {
    let net = bdp_signal();
    let spec = &net.spec.recurrent;
    assert!(spec.axis_neurons > 0 && spec.axis_neurons < spec.neurons);
    let (readout, jumps) = (net.network.readout(), net.network.jumps());
    let layer = net.network.population_of();
    let [aff, _, _] = net.layout.layer_sizes();
    let (mut axis, mut off_axis) = (0, 0);
    for a in [0, aff - 1] {
        let kick = jumps.column(a);
        for (i, &l) in layer.iter().enumerate().skip(aff) {
            let moved = readout.column(i).dot(&kick);
            if l == LAYER_RECURRENT && i - aff < spec.axis_neurons {
                assert!(moved != 0.0, "axis neuron {}", i - aff);
                axis += 1;
            } else {
                assert!(l == LAYER_RECURRENT || l == LAYER_MOTOR);
                assert_eq!(moved, 0.0, "neuron {i} (layer {l}) moved");
                off_axis += 1;
            }
        }
    }
    assert_eq!(axis, 2 * spec.axis_neurons);
    // The engine finds the same split: everyone but the afferents and the axis neurons.
    let sim = EventSim::new(net.network.clone(), net.z0.clone(), EventOptions::default()).unwrap();
    assert_eq!(2 * sim.blind_neurons(), off_axis);
}

#[test]
fn kept_proofs_fire_the_spikes_of_a_full_search() {
    let net = bdp_signal();
    // The audit (a scan of every neuron at every instant) checks the kept proofs' run.
    let kept = EventOptions {
        audit_instants: true,
        ..EventOptions::default()
    };
    let (on, on_stats, blind) = drive(&net, 6, kept);
    let full = EventOptions {
        keep_blind_proofs: false,
        ..EventOptions::default()
    };
    let (off, off_stats, none) = drive(&net, 6, full);
    assert!(blind > 0 && none == 0);
    let same = common_prefix(&on, &off, 1e-11);
    let per_spike = |s: &EventStats| s.tree_nodes as f64 / s.spikes as f64;
    eprintln!(
        "kept: {} spikes, {:.1} tree nodes per spike; full: {} spikes, {:.1}; {same} the same",
        on.total(),
        per_spike(&on_stats),
        off.total(),
        per_spike(&off_stats)
    );
    assert!(on.total() > 10_000, "the network must fire: {}", on.total());
    // Spike for spike, within the engine's tolerance, until a near-tie goes the other way.
    assert!(
        same as f64 >= 0.99 * off.total() as f64,
        "{same} of {}",
        off.total()
    );
    assert!(per_spike(&on_stats) < 0.6 * per_spike(&off_stats));
}

#[test]
fn axis_neurons_need_an_axis_and_both_signs() {
    let shipped = include_str!("../networks/bicycle_signal_bdp_axis.toml");
    for (from, to, field) in [
        (
            "afferent_axis_resolution = 0.38",
            "",
            "recurrent.afferent_axis_resolution",
        ),
        ("axis_neurons = 600", "axis_neurons = 601", "must be even"),
        (
            "axis_neurons = 600",
            "axis_neurons = 1200",
            "below recurrent.neurons",
        ),
    ] {
        assert!(shipped.contains(from), "{from}");
        let err = NetworkSpec::parse(&shipped.replace(from, to), "test")
            .unwrap_err()
            .to_string();
        assert!(err.contains("recurrent.axis_neurons"), "{err}");
        assert!(err.contains(field), "{err}");
    }
}
