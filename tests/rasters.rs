//! Every kind with spiking runs beside the comparison (a sweep's spiking half, the scaling
//! and the silencing study) writes the raster of one run as `spikes.npz`: its counts per layer
//! are the run's own counts over the recorded period, `"all"` covers the end of the warm-up
//! to the end of the run, a window is the same run's first seconds, changing the raster
//! options recomputes the raster point alone, and shards merge to the same bytes.

use spindle::config::SHIPPED_EXPERIMENTS;
use spindle::experiments::dispatch::{merge, run_any, AnyConfig, Source};
use spindle::experiments::runner::{RunOptions, Shard};
use spindle::export::spikes::{read_spikes, SpikeFile};
use std::path::{Path, PathBuf};

mod same_data;
use same_data::same_data;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-rasters-{name}-{}", std::process::id()));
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

fn opts() -> RunOptions<'static> {
    RunOptions {
        threads: Some(2),
        ..Default::default()
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Reads the folder's raster and checks what holds for every one: the file's counts are the
/// run's own (`raster.json`'s `run_spikes_per_layer`, counted by the controller's statistics,
/// not from the stored spikes), and every spike lies in the recorded period.
fn raster_of(dir: &Path) -> (SpikeFile, serde_json::Value) {
    let s = read_spikes(&dir.join("spikes.npz")).unwrap();
    let meta = json(&dir.join("raster.json"));
    assert_eq!(meta["truncated"], false);
    let names = ["afferent", "recurrent", "motor"];
    let run: Vec<u64> = names
        .iter()
        .map(|n| meta["run_spikes_per_layer"][n].as_u64().unwrap())
        .collect();
    assert_eq!(s.counts_per_layer(), run, "{}", dir.display());
    assert!(run.iter().all(|&c| c > 0), "a silent layer: {run:?}");
    assert_eq!(s.layer_names, names);
    assert!(s.t_s.iter().all(|&t| t >= s.t_start_s && t <= s.t_stop_s));
    assert_eq!(meta["t_start_s"].as_f64(), Some(s.t_start_s));
    assert_eq!(meta["t_stop_s"].as_f64(), Some(s.t_stop_s));
    (s, meta)
}

/// Runs `text` (its raster `"all"`) whole and in two shards merged, then again with a
/// window of `window_s`, and checks the module's claims; `end_s` is the end of the run.
fn check_kind(name: &str, text: &str, warmup_s: f64, end_s: f64, window_s: f64) {
    let all = text.replace("[output]", "[output]\nraster = \"all\"");
    let cfg = config(&all);
    let whole = scratch(&format!("{name}-whole"));
    let done = run_any(&cfg, Some(&whole), &opts()).unwrap();
    assert!(done.complete);
    let (s, meta) = raster_of(&whole);
    assert_eq!(meta["mode"], "all");
    // "all": from the end of the warm-up to the end of the run (the runs stay upright).
    assert_eq!(meta["fell"], false);
    assert_eq!(s.t_start_s, warmup_s);
    assert!(
        (s.t_stop_s - end_s).abs() < 1e-9,
        "{} vs {end_s}",
        s.t_stop_s
    );

    // Shards, merged: the same bytes.
    let dirs: Vec<PathBuf> = (0..2).map(|i| scratch(&format!("{name}-s{i}"))).collect();
    for (i, d) in dirs.iter().enumerate() {
        let o = RunOptions {
            shard: Some(Shard { index: i, count: 2 }),
            ..opts()
        };
        run_any(&cfg, Some(d), &o).unwrap();
    }
    let merged = scratch(&format!("{name}-merged"));
    let m = merge(&dirs, &merged, &opts()).unwrap();
    assert!(m.complete && m.points_computed == 0);
    assert_eq!(
        std::fs::read(whole.join("spikes.npz")).unwrap(),
        std::fs::read(merged.join("spikes.npz")).unwrap(),
        "{name}: merged spikes.npz differs"
    );
    assert!(same_data(&whole, &merged) >= 3);

    // A window, in the same folder: only the raster point is recomputed, and its spikes are
    // the whole period's before the window's end.
    let windowed = all.replace(
        "raster = \"all\"",
        &format!("raster = \"window\"\nraster_window_s = {window_s}"),
    );
    let done = run_any(&config(&windowed), Some(&whole), &opts()).unwrap();
    assert_eq!(
        done.points_computed, 1,
        "{name}: more than the raster point rerun"
    );
    let (w, meta) = raster_of(&whole);
    assert_eq!(meta["mode"], "window");
    assert_eq!(w.t_start_s, warmup_s);
    assert!((w.t_stop_s - (warmup_s + window_s)).abs() < 1e-9);
    let before = |f: &SpikeFile| -> (Vec<f64>, Vec<u32>) {
        f.t_s
            .iter()
            .zip(&f.i)
            .filter(|(&t, _)| t < w.t_stop_s)
            .map(|(&t, &i)| (t, i))
            .unzip()
    };
    assert!(!w.t_s.is_empty() && w.t_s.len() < s.t_s.len());
    assert_eq!(
        before(&w),
        before(&s),
        "{name}: the window is not the run's start"
    );
    for d in dirs.iter().chain([&whole, &merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_sweeps_spiking_half_writes_its_raster() {
    let text = shipped("fig2_cip_quick.toml")
        .replace("duration_s = 30.0", "duration_s = 3.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace("seeds = 3", "seeds = 2")
        .replace(
            "psd_segment_s = 10.0",
            "psd_segment_s = 1.0\nno_figures = true\nraster_sigma = 1e-4\nraster_seed = 1",
        )
        + "[spiking]\nnetwork = \"small\"\nseeds = 2\nsigma_stride = 4\nsigma_max = 1e-3\n";
    check_kind("sweep", &text, 1.0, 4.0, 0.5);
    // The chosen run is the one asked for.
    let dir = scratch("sweep-choice");
    run_any(&config(&text), Some(&dir), &opts()).unwrap();
    let meta = json(&dir.join("raster.json"));
    assert_eq!(meta["run"]["seed_index"], 1);
    assert!((meta["run"]["sigma"].as_f64().unwrap() / 1e-4 - 1.0).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_scaling_study_writes_its_raster() {
    let mut lines: Vec<String> = shipped("scaling_cip.toml")
        .lines()
        .map(str::to_string)
        .collect();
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
    let text = lines.join("\n") + "\n[output]\nno_figures = true\nraster_rule = \"inverse_n\"\n";
    check_kind("scaling", &text, 0.5, 2.5, 0.5);
    // The run's own point counted the same spikes (a rerun of the same run).
    let dir = scratch("scaling-runs");
    let all = text.replace("[output]", "[output]\nraster = \"all\"");
    run_any(&config(&all), Some(&dir), &opts()).unwrap();
    let meta = json(&dir.join("raster.json"));
    assert_eq!(meta["run"]["rule"], "inverse_n");
    assert_eq!(meta["run"]["neurons"], 20, "the median N by default");
    let runs = json(&dir.join("runs.json"));
    let row = runs
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["scaling"] == "inverse_n" && r["neurons"] == 20)
        .unwrap();
    assert_eq!(row["spikes_total"], meta["spikes"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_silencing_study_writes_its_raster() {
    let text = shipped("silencing_cip.toml")
        .replace("neurons = 1000", "neurons = 40")
        .replace("seeds = 4", "seeds = 1")
        .replace(
            "fractions = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 1.0]",
            "fractions = [0.0, 0.5]",
        )
        .replace("at_s = 15.0", "at_s = 2.0")
        .replace("duration_s = 30.0", "duration_s = 3.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        + "\n[output]\nno_figures = true\n";
    check_kind("silencing", &text, 1.0, 4.0, 0.5);
    // With half the recurrent layer silenced at 2 s, those neurons fire no more after it.
    let dir = scratch("silencing-after");
    let all = text.replace("[output]", "[output]\nraster = \"all\"");
    run_any(&config(&all), Some(&dir), &opts()).unwrap();
    let (s, meta) = raster_of(&dir);
    assert_eq!(meta["run"]["fraction"], 0.5);
    let (t, i) = s.layer_spikes("recurrent").unwrap();
    let active = |from: f64, to: f64| {
        let mut ids: Vec<u32> = t
            .iter()
            .zip(&i)
            .filter(|(&t, _)| t >= from && t < to)
            .map(|(_, &i)| i)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    };
    assert!(
        active(2.0 + 1e-9, 4.0) <= 20,
        "more than the survivors fire"
    );
    assert!(active(1.0, 2.0) > 20, "{} active before", active(1.0, 2.0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_raster_options_are_named() {
    let sweep = shipped("fig2_cip_quick.toml");
    let cases = [
        (
            sweep.replace("[output]", "[output]\nraster = \"some\""),
            "output.raster",
        ),
        (
            sweep.replace("[output]", "[output]\nraster = \"all\""),
            "output.raster",
        ),
        (
            sweep.replace("[output]", "[output]\nraster_window_s = -1.0")
                + "[spiking]\nnetwork = \"small\"\n",
            "output.raster_window_s",
        ),
        (
            sweep.replace("[output]", "[output]\nraster_seed = 5")
                + "[spiking]\nnetwork = \"small\"\n",
            "output.raster_seed",
        ),
        (
            shipped("scaling_cip.toml").to_string() + "\n[output]\nraster_rule = \"nope\"\n",
            "output.raster_rule",
        ),
        (
            shipped("silencing_cip.toml").to_string() + "\n[output]\nraster_seed = 4\n",
            "output.raster_seed",
        ),
        (
            shipped("silencing_cip.toml").to_string() + "\n[output]\nraster = 3\n",
            "output.raster",
        ),
        (
            shipped("cip_spiking_vs_rate_quick.toml")
                .replace("[output]", "[output]\nraster = \"al\""),
            "output.raster",
        ),
    ];
    for (text, field) in cases {
        let e = AnyConfig::load(Source::Text {
            text: &text,
            origin: "test",
            base_dir: None,
        })
        .err()
        .unwrap_or_else(|| panic!("accepted a bad {field}"))
        .to_string();
        assert!(e.contains(field), "expected `{field}` in: {e}");
    }
}
