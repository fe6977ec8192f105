//! Every experiment kind splits into shards that merge into the unsharded run, the plan that
//! `--shard` follows is deterministic and balanced, and a merge with a shard missing names the
//! missing points.

use spindle::config::SHIPPED_EXPERIMENTS;
use spindle::experiments::dispatch::{merge, plan, run_any, AnyConfig, Source};
use spindle::experiments::runner::{assign, PointSpec, RunOptions, Shard};
use std::path::PathBuf;

mod same_data;
use same_data::same_data;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-shards-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn shipped(file: &str) -> &'static str {
    SHIPPED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == file)
        .map(|(_, t)| *t)
        .unwrap()
}

fn config(text: &str) -> AnyConfig {
    AnyConfig::load(Source::Text {
        text,
        origin: "test",
        base_dir: None,
    })
    .unwrap()
}

fn shards_merge_to_the_whole(name: &str, text: &str) {
    let cfg = config(text);
    let opts = RunOptions {
        threads: Some(2),
        ..Default::default()
    };
    let whole = scratch(&format!("{name}-whole"));
    assert!(run_any(&cfg, Some(&whole), &opts).unwrap().complete);
    let dirs: Vec<PathBuf> = (0..3).map(|i| scratch(&format!("{name}-s{i}"))).collect();
    for (i, d) in dirs.iter().enumerate() {
        let o = RunOptions {
            shard: Some(Shard::parse(&format!("{i}/3")).unwrap()),
            ..opts
        };
        let done = run_any(&cfg, Some(d), &o).unwrap();
        assert!(
            !done.complete || done.points_total <= 1,
            "{name}: shard {i} holds every point"
        );
    }
    // One shard missing: the error names the missing points.
    let partial = scratch(&format!("{name}-partial"));
    let err = merge(&dirs[..2], &partial, &opts).unwrap_err().to_string();
    let keys = plan(&cfg, 3).unwrap();
    let missing: Vec<&str> = keys
        .points
        .iter()
        .filter(|p| p.shard == 2)
        .map(|p| p.key.as_str())
        .collect();
    assert!(!missing.is_empty());
    assert!(err.contains(missing[0]), "{name}: {err}");
    let merged = scratch(&format!("{name}-merged"));
    let done = merge(&dirs, &merged, &opts).unwrap();
    assert_eq!(done.points_computed, 0, "merge recomputes nothing");
    let n = same_data(&whole, &merged);
    assert!(n >= 3, "{name}: {n} files compared");
    for d in dirs.iter().chain([&whole, &merged, &partial]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_sweep_with_its_spiking_half_shards_and_merges() {
    let text = shipped("fig2_cip_quick.toml")
        .replace("duration_s = 30.0", "duration_s = 3.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace(
            "psd_segment_s = 10.0",
            "psd_segment_s = 1.0\nno_figures = true",
        )
        .to_string()
        + "[spiking]\nnetwork = \"small\"\nseeds = 1\nsigma_stride = 4\nsigma_max = 1e-3\n";
    shards_merge_to_the_whole("sweep", &text);
}

#[test]
fn a_comparison_shards_and_merges() {
    // Two seeds per (σ, N): the seed index is part of every point's key.
    let text = shipped("cip_spiking_vs_rate_quick.toml")
        .replace("neurons = [200, 1000]", "neurons = [50]\nseeds = 2")
        .replace("duration_s = 30.0", "duration_s = 3.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace(
            "raster_neurons = 200",
            "raster_neurons = 100\nno_figures = true",
        );
    shards_merge_to_the_whole("comparison", &text);
}

#[test]
fn a_scaling_study_shards_and_merges() {
    let text = shipped("scaling_cip.toml")
        .replace("duration_s = 30.0", "duration_s = 2.0")
        .replace("warmup_s = 5.0", "warmup_s = 0.5");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for l in lines.iter_mut() {
        if l.starts_with("neurons = ") {
            *l = "neurons = [10, 20, 40]".into();
        } else if l.starts_with("seeds = ") || l.starts_with("seeds   = ") {
            *l = "seeds = [1]".into();
        } else if l.starts_with("duration_s") {
            *l = "duration_s = 2.0".into();
        } else if l.starts_with("warmup_s") {
            *l = "warmup_s = 0.5".into();
        }
    }
    let text = lines.join("\n") + "\n[output]\nno_figures = true\n";
    shards_merge_to_the_whole("scaling", &text);
}

#[test]
fn a_silencing_study_shards_and_merges() {
    let text = shipped("silencing_cip.toml")
        .replace("neurons = 1000", "neurons = 40")
        .replace("seeds = 4", "seeds = 1")
        .replace(
            "fractions = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 1.0]",
            "fractions = [0.0, 0.5, 0.9]",
        )
        .replace("at_s = 15.0", "at_s = 2.0")
        .replace("duration_s = 30.0", "duration_s = 3.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0");
    let text = text + "\n[output]\nno_figures = true\n";
    shards_merge_to_the_whole("silencing", &text);
}

#[test]
fn the_plan_is_deterministic_and_balances_the_shipped_scaling_study() {
    let cfg = config(shipped("scaling_cip.toml"));
    let a = plan(&cfg, 4).unwrap();
    let b = plan(&cfg, 4).unwrap();
    let owners = |p: &spindle::experiments::runner::Plan| -> Vec<usize> {
        p.points.iter().map(|q| q.shard).collect()
    };
    assert_eq!(owners(&a), owners(&b));
    let max = a.shard_cost_s.iter().cloned().fold(0.0, f64::max);
    let min = a.shard_cost_s.iter().cloned().fold(f64::INFINITY, f64::min);
    let mean = a.total_cost_s / a.shards as f64;
    eprintln!("shard costs {:?} (mean {mean:.1} s)", a.shard_cost_s);
    assert!(
        max <= 1.1 * mean && min >= 0.9 * mean,
        "{:?}",
        a.shard_cost_s
    );
    // The assignment rule itself: the largest first, each to the least loaded shard.
    let pts: Vec<PointSpec> = [5.0, 4.0, 3.0, 3.0, 2.0, 1.0]
        .iter()
        .enumerate()
        .map(|(i, &c)| PointSpec {
            key: format!("p{i}"),
            cost_s: c,
        })
        .collect();
    assert_eq!(assign(&pts, 2), vec![0, 1, 1, 0, 1, 0]);
}
