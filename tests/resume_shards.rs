//! Sweeps resume after an interruption and shards merge into the unsharded result.

use spindle::config::ExperimentConfig;
use spindle::experiments::balance::{run, run_sharded};
use spindle::experiments::dispatch::merge;
use spindle::experiments::runner::{RunOptions, Shard};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

const CONFIG: &str = r#"
version = 1
name = "resume"
[plant]
kind = "cip"
[control]
dt_s = 0.01
x_max = [0.2137, 0.3655]
target = [0.0156, 0.0]
shared_variance = 0.5
[sim]
model = "nonlinear"
saturate = true
warmup_s = 0.5
duration_s = 2.0
fall_threshold_rad = 0.5
[sweep]
sigma_min = 1e-4
sigma_max = 10.0
per_decade = 1
seeds = 3
seed = 5
[output]
psd_segment_s = 1.0
no_figures = true
"#;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read(dir: &Path, file: &str) -> Vec<u8> {
    std::fs::read(dir.join(file)).unwrap()
}

#[test]
fn interrupted_sweep_resumes_to_the_same_table() {
    let cfg = ExperimentConfig::parse(CONFIG, "test").unwrap();
    let whole = scratch("whole");
    run(&cfg, Some(&whole), &|| {}).unwrap();

    // "Kill" a run after some points: shard 0/3 leaves two thirds undone, exactly what an
    // interruption leaves (finished points on disk, no tables).
    let resumed = scratch("resumed");
    assert!(
        run_sharded(&cfg, Some(&resumed), &|| {}, Shard::parse("0/3").unwrap())
            .unwrap()
            .is_none()
    );
    assert!(!resumed.join("summary.json").exists());
    let stored = std::fs::read_dir(resumed.join("points")).unwrap().count();
    assert!(stored > 2);
    // A half-written point (a killed write's temporary file) must not count as done.
    std::fs::write(
        resumed.join("points/.rate_s000_r001.cbor.tmp-1"),
        b"garbage",
    )
    .unwrap();
    std::fs::remove_file(resumed.join("points/rate_s000_r001.cbor")).ok();

    let computed = AtomicUsize::new(0);
    let report = run(&cfg, Some(&resumed), &|| {
        computed.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    let total = cfg.sigma_grid().len() * 3;
    assert_eq!(
        computed.load(Ordering::Relaxed),
        total,
        "progress counts every point"
    );
    assert_eq!(report.points_computed, total - total.div_ceil(3));
    for file in [
        "summary.json",
        "summary.csv",
        "runs.csv",
        "balance_angle_rad.npy",
    ] {
        assert_eq!(
            read(&whole, file),
            read(&resumed, file),
            "{file} differs after resuming"
        );
    }
    // A different config refuses to reuse these points.
    let mut other = cfg.clone();
    other.sweep.seed = 6;
    let err = run(&other, Some(&resumed), &|| {}).unwrap_err();
    assert!(
        err.to_string().contains("different experiment") && err.to_string().contains("sweep.seed"),
        "{err}"
    );
    for d in [whole, resumed] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn merged_shards_equal_the_unsharded_run() {
    let cfg = ExperimentConfig::parse(CONFIG, "test").unwrap();
    let whole = scratch("unsharded");
    run(&cfg, Some(&whole), &|| {}).unwrap();
    let shards: Vec<PathBuf> = (0..3).map(|i| scratch(&format!("shard{i}"))).collect();
    for (i, d) in shards.iter().enumerate() {
        let shard = Shard::parse(&format!("{i}/3")).unwrap();
        assert!(run_sharded(&cfg, Some(d), &|| {}, shard).unwrap().is_none());
    }
    // Two of three shards are not enough.
    let partial = scratch("partial");
    let err = merge(&shards[..2], &partial, &RunOptions::default()).unwrap_err();
    assert!(
        err.to_string().contains("rate_s"),
        "names the missing points: {err}"
    );
    let merged = scratch("merged");
    let report = merge(&shards, &merged, &RunOptions::default()).unwrap();
    assert_eq!(report.points_computed, 0, "merge recomputes nothing");
    for file in [
        "summary.json",
        "summary.csv",
        "runs.csv",
        "balance_angle_rad.npy",
    ] {
        assert_eq!(
            read(&whole, file),
            read(&merged, file),
            "{file} differs after merging"
        );
    }
    assert!(Shard::parse("3/3").is_err() && Shard::parse("1").is_err());
    for d in shards.iter().chain([&whole, &merged, &partial]) {
        let _ = std::fs::remove_dir_all(d);
    }
}
