//! Killing a run at random moments and rerunning it gives the same data as a run that was
//! never interrupted: for a sweep, a comparison and a study, through the release binary.
//! (Wall-clock fields are the only thing allowed to differ.)

use std::path::{Path, PathBuf};

mod same_data;
use same_data::same_data;
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_spindle");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-kill-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("experiments")).unwrap();
    d
}

fn run(cfg: &Path, out: &Path) {
    let o = Command::new(BIN)
        .args(["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Starts the run and kills it (SIGKILL) after `after`.
fn run_killed(cfg: &Path, out: &Path, after: Duration) {
    let mut child = Command::new(BIN)
        .args(["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    let _ = child.kill();
    let _ = child.wait();
}

fn kill_and_resume(name: &str, text: &str, kills_ms: &[u64]) {
    let d = scratch(name);
    let cfg = d.join("experiments").join(format!("{name}.toml"));
    std::fs::write(&cfg, text).unwrap();
    let whole = d.join("whole");
    run(&cfg, &whole);
    let resumed = d.join("resumed");
    for &ms in kills_ms {
        run_killed(&cfg, &resumed, Duration::from_millis(ms));
    }
    let stored = std::fs::read_dir(resumed.join("points")).map_or(0, |r| r.count());
    eprintln!("{name}: {stored} points stored before the final rerun");
    run(&cfg, &resumed);
    let n = same_data(&whole, &resumed);
    assert!(n >= 4, "only {n} files compared");
    let _ = std::fs::remove_dir_all(&d);
}

fn shipped(file: &str) -> String {
    std::fs::read_to_string(Path::new(ROOT).join("experiments").join(file)).unwrap()
}

#[test]
fn a_killed_sweep_resumes_to_the_same_data() {
    let text = shipped("fig2_cip_quick.toml")
        .replace("seeds = 3", "seeds = 4")
        .replace("per_decade = 2", "per_decade = 4")
        .replace("file = \"../plants/cip.toml\"", "")
        .replace(
            "psd_segment_s = 10.0",
            "psd_segment_s = 10.0\nno_figures = true",
        );
    kill_and_resume("sweep", &text, &[150, 400, 700]);
}

#[test]
fn a_killed_comparison_resumes_to_the_same_data() {
    let text = shipped("cip_spiking_vs_rate_quick.toml")
        .replace("neurons = [200, 1000]", "neurons = [50, 100]")
        .replace("sigmas = [1e-3, 1e-2]", "sigmas = [1e-3, 3e-3, 1e-2]")
        .replace("duration_s = 30.0", "duration_s = 6.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace(
            "network = \"../networks/default.toml\"",
            "network = \"default\"",
        )
        .replace("file = \"../plants/cip.toml\"", "")
        .replace(
            "raster_neurons = 200",
            "raster_neurons = 100\nno_figures = true",
        );
    kill_and_resume("comparison", &text, &[200, 500, 900]);
}

#[test]
fn a_killed_study_resumes_to_the_same_data() {
    let text = shipped("silencing_cip.toml")
        .replace("neurons = 1000", "neurons = 60")
        .replace("seeds = 4", "seeds = 2")
        .replace(
            "fractions = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 1.0]",
            "fractions = [0.0, 0.5, 0.9]",
        )
        .replace("at_s = 15.0", "at_s = 3.0")
        .replace("duration_s = 30.0", "duration_s = 4.0")
        .replace("warmup_s = 5.0", "warmup_s = 1.0")
        .replace(
            "network = \"../networks/default.toml\"",
            "network = \"default\"",
        )
        .replace("file = \"../plants/cip.toml\"", "");
    let text = if text.contains("[output]") {
        text.replace("[output]", "[output]\nno_figures = true")
    } else {
        text + "\n[output]\nno_figures = true\n"
    };
    kill_and_resume("study", &text, &[200, 600]);
}
