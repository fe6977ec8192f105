//! Runs every program in `examples/` (the same source, compiled in as modules), so the
//! library face they show cannot rot; plus the standard spike file round trip.

#[path = "../examples/bdp.rs"]
mod bdp;
#[path = "../examples/cip.rs"]
mod cip;
#[path = "../examples/closed_loop.rs"]
mod closed_loop;
#[path = "../examples/sdp.rs"]
mod sdp;

use spindle::{read_spikes, NetworkSpec, Problem, LAYER_NAMES};

#[test]
fn closed_loop_example_runs() {
    closed_loop::main().unwrap();
}

#[test]
fn cip_example_runs() {
    cip::main().unwrap();
}

#[test]
fn bdp_example_runs() {
    bdp::main().unwrap();
}

#[test]
fn sdp_example_runs() {
    sdp::main().unwrap();
}

#[test]
fn spikes_npz_round_trip_matches_the_run() {
    let problem = Problem::cip()
        .unwrap()
        .sigma(1e-2)
        .warmup_s(0.5)
        .duration_s(2.0)
        .build()
        .unwrap();
    let run = problem
        .run_spiking(&NetworkSpec::shipped("small").unwrap())
        .unwrap();
    let dir = std::env::temp_dir().join(format!("spindle_spikes_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("spikes.npz");
    run.write_spikes(&path).unwrap();
    let file = read_spikes(&path).unwrap();
    assert_eq!(file.t_s, run.spikes.times_s());
    assert_eq!(file.i, run.spikes.neurons());
    assert_eq!(file.layer, run.spikes.populations());
    assert_eq!((file.t_start_s, file.t_stop_s), (0.5, 2.5));
    assert_eq!(file.layer_names, LAYER_NAMES);
    let sizes: Vec<u32> = run.layer_sizes.iter().map(|&s| s as u32).collect();
    assert_eq!(file.layer_sizes, sizes);
    assert_eq!(file.layer_offsets, [0, sizes[0], sizes[0] + sizes[1]]);
    // Every spike after the warm-up is in the file: the counts are the run's statistics.
    let stats: Vec<u64> = run.layers.iter().map(|l| l.spikes).collect();
    assert_eq!(file.counts_per_layer(), stats);
    let (t, i) = file.layer_spikes("recurrent").unwrap();
    assert_eq!(t.len() as u64, stats[1]);
    assert!(i.iter().all(|&i| i < sizes[1]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_problem_settings_are_named() {
    let err = Problem::cip().unwrap().sigma(-1.0).build().err().unwrap();
    assert!(err.to_string().contains("sigma"), "{err}");
    let err = Problem::new("unicycle").err().unwrap();
    assert!(err.to_string().contains("known plants"), "{err}");
    let err = Problem::cip().unwrap().dt_s(0.0).build().err().unwrap();
    assert!(err.to_string().contains("dt_s"), "{err}");
}
