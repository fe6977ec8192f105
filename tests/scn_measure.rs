//! Measurements for the report, not checks: `cargo test --release --test scn_measure -- --ignored --nocapture`.
//! Sizes and durations come from SCN_MEASURE="N:T,N:T" (default 100:1).

use spindle::network::bench::{bench_json_line, standard_network, BenchSpec, Mode};
use spindle::network::event::{EventOptions, EventSim};

#[test]
#[ignore]
fn measure_benchmark() {
    let spec = std::env::var("SCN_MEASURE").unwrap_or_else(|_| "100:1".into());
    let clocked: Option<f64> = std::env::var("SCN_DT").ok().and_then(|v| v.parse().ok());
    for item in spec.split(',') {
        let mut it = item.split(':');
        let n: usize = it.next().unwrap().parse().unwrap();
        let t: f64 = it.next().unwrap().parse().unwrap();
        let mode = match clocked {
            Some(dt_s) => Mode::Clocked { dt_s },
            None => Mode::Event,
        };
        println!(
            "{}",
            bench_json_line(&BenchSpec::new(n, t, mode, 1)).unwrap()
        );
    }
}

#[test]
#[ignore]
fn measure_event_stats() {
    let n: usize = std::env::var("SCN_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1600);
    let net = standard_network(n, 1).unwrap();
    let list: usize = std::env::var("SCN_LIST")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    let opts = EventOptions {
        max_list_candidates: list,
        ..EventOptions::default()
    };
    let mut sim = EventSim::new(net.network, net.z0, opts).unwrap();
    sim.set_input(net.b).unwrap();
    let t0 = std::time::Instant::now();
    sim.advance(1.0, None).unwrap();
    println!("wall {:.3}", t0.elapsed().as_secs_f64());
    println!("{:?}", sim.stats());
}
