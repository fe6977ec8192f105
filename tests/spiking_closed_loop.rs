//! The spiking controller in the CIP loop: silencing, event vs clocked, pinned counts.

mod spiking_support;

use spindle::analysis::stats;
use spindle::network::compile::compile_controller;
use spindle::network::controller::{Silencing, SpikingController, SpikingOptions};
use spindle::network::spec::{NetworkSpec, SimMode};
use spindle::record::TraceRecorder;
use spindle::sim::closed_loop::{run_closed_loop, LoopOutcome, NoiseSource};

fn run(
    c: &spiking_support::Cip,
    spec: &NetworkSpec,
    opts: SpikingOptions,
    seed: u64,
) -> (SpikingController, TraceRecorder, LoopOutcome) {
    let net = compile_controller(&c.design, 0.01, &c.target, spec).unwrap();
    let mut ctl = SpikingController::new(net, 0.01, opts).unwrap();
    let x_bar = c.design.equilibrium(&c.target).unwrap();
    let mut rec = TraceRecorder::new(2, 1, 1);
    let mut noise = NoiseSource::new(&c.design.noise, seed);
    let out = run_closed_loop(
        &c.setup.plant,
        &c.design,
        &c.setup.sensing,
        &mut ctl,
        &mut noise,
        &c.setup.loop_spec,
        x_bar.as_slice(),
        &mut rec,
    )
    .unwrap();
    (ctl, rec, out)
}

#[test]
fn silencing_half_the_recurrent_layer_mid_run_keeps_the_cip_upright() {
    let c = spiking_support::cip(1e-2, 20.0);
    let spec = NetworkSpec::shipped("default").unwrap();
    let (_, full, out_full) = run(&c, &spec, SpikingOptions::default(), 5);
    assert!(!out_full.fell);
    let silencing = Silencing {
        at_s: 11.0,
        fraction: 0.5,
        seed: 3,
    };
    let opts = SpikingOptions {
        stats_from_s: 11.0,
        raster_window_s: Some((11.0, 21.0)),
        silencing: Some(silencing),
    };
    let (ctl, half, out_half) = run(&c, &spec, opts, 5);
    assert!(!out_half.fell, "fell at {:?}", out_half.fall_time_s);
    // The silenced set is the seeded one, and none of it fires afterwards.
    let net = compile_controller(&c.design, 0.01, &c.target, &spec).unwrap();
    let mut probe = SpikingController::new(net, 0.01, SpikingOptions::default()).unwrap();
    let ids = probe.silence_recurrent(0.5, 3).unwrap();
    assert_eq!(ids.len(), 100);
    let raster = ctl.raster();
    assert!(raster.total() > 0);
    for (&n, &t) in raster.neurons().iter().zip(raster.times_s()) {
        assert!(t >= 11.0);
        assert!(
            ids.binary_search(&(n as usize)).is_err(),
            "silenced {n} fired at {t}"
        );
    }
    // Balance quality barely changes: the other half carries the code.
    let r_full = stats::rmsd_about_mean(&full.balance_angle);
    let r_half = stats::rmsd_about_mean(&half.balance_angle);
    assert!((r_half / r_full - 1.0).abs() < 0.15, "{r_full} vs {r_half}");
    let rec = &ctl.layer_stats()[1];
    assert!(rec.silent_fraction >= 0.5, "{rec:?}");
}

#[test]
fn clocked_closed_loop_approaches_the_event_driven_one_as_its_step_shrinks() {
    // Short horizon from the operating point. Spike trains agree spike for spike, the clocked
    // ones late by up to a step per spike of a cascade, until a near-tie is decided the other
    // way; after that both are valid codes O(‖Γ‖) apart. So convergence means: the common
    // prefix grows as dt shrinks, and the readout difference over the horizon falls.
    let mut c = spiking_support::cip(1e-2, 0.3);
    c.setup.loop_spec.warmup_s = 0.0;
    let spec = NetworkSpec::shipped("default").unwrap();
    let window = SpikingOptions {
        raster_window_s: Some((0.0, 1.0)),
        ..Default::default()
    };
    let (ev_ctl, ev, _) = run(&c, &spec, window, 9);
    let theta_hat = |r: &TraceRecorder| r.estimate_column(0);
    let dts = [1e-3, 1e-4, 1e-5, 1e-6];
    let mut diffs = Vec::new();
    let mut prefixes = Vec::new();
    for dt in dts {
        let mut s = spec.clone();
        s.mode = SimMode::Clocked { dt_s: dt };
        let (cl_ctl, cl, out) = run(&c, &s, window, 9);
        assert!(!out.fell);
        diffs.push(stats::rms_difference(&theta_hat(&cl), &theta_hat(&ev)));
        prefixes.push(spiking_support::common_prefix(
            ev_ctl.raster(),
            cl_ctl.raster(),
            1e-4,
        ));
    }
    eprintln!(
        "clocked vs event, dt {dts:?}: θ̂ RMS difference {diffs:?} rad, common spike prefix \
         {prefixes:?} of {} spikes",
        ev_ctl.raster().total()
    );
    for w in prefixes[1..].windows(2) {
        assert!(w[1] > w[0], "{prefixes:?}");
    }
    assert!(prefixes[3] >= 100, "{prefixes:?}");
    assert!(diffs[3] < 0.1 * diffs[0], "{diffs:?}");
}

#[test]
fn spike_counts_of_a_fixed_seed_run_are_pinned() {
    let c = spiking_support::cip(1e-2, 2.0);
    let spec = NetworkSpec::shipped("small").unwrap();
    let (ctl, _, out) = run(&c, &spec, SpikingOptions::default(), 42);
    assert!(!out.fell);
    let counts = ctl.spike_counts();
    eprintln!("counts {counts:?}");
    // A change here is a change in cost or in the compiled network: check it is intended.
    assert_eq!(counts, [2390, 295, 1292]);
}

#[test]
fn a_bounded_raster_is_cut_at_an_instant_and_complete_before_it() {
    let c = spiking_support::cip(1e-2, 2.0);
    let spec = NetworkSpec::shipped("small").unwrap();
    let opts = SpikingOptions {
        stats_from_s: 0.0,
        raster_window_s: Some((0.0, f64::INFINITY)),
        silencing: None,
    };
    let (full, _, _) = run(&c, &spec, opts, 5);
    let all = full.raster();
    assert!(all.total() > 100 && full.raster_cut_s().is_none());
    // The same run bounded at 100 stored spikes: cut at the time of the 101st, with every
    // spike before it and none at it.
    let net = compile_controller(&c.design, 0.01, &c.target, &spec).unwrap();
    let mut ctl = SpikingController::new(net, 0.01, opts).unwrap();
    ctl.limit_raster(100);
    let x_bar = c.design.equilibrium(&c.target).unwrap();
    let mut noise = NoiseSource::new(&c.design.noise, 5);
    run_closed_loop(
        &c.setup.plant,
        &c.design,
        &c.setup.sensing,
        &mut ctl,
        &mut noise,
        &c.setup.loop_spec,
        x_bar.as_slice(),
        &mut TraceRecorder::new(2, 1, 1),
    )
    .unwrap();
    let cut = ctl.raster_cut_s().expect("not cut");
    assert_eq!(cut, all.times_s()[100]);
    let kept = all.times_s().iter().filter(|&&t| t < cut).count();
    let r = ctl.raster();
    assert_eq!(r.total() as usize, kept);
    assert_eq!(r.times_s(), &all.times_s()[..kept]);
    assert_eq!(r.neurons(), &all.neurons()[..kept]);
    // The statistics still count the whole run.
    assert_eq!(
        ctl.layer_stats().iter().map(|s| s.spikes).sum::<u64>(),
        all.total()
    );
}
