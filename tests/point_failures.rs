//! A point whose simulation fails is that point's recorded result: the other points finish,
//! the run completes (exit 0) with a warning naming it, its rows say why, and a resume does
//! not recompute it. Any other error in a point still stops the run.

use serde::Serialize;
use spindle::config::{replay_of, ExperimentConfig, Kind, Replay};
use spindle::error::{Result, SpindleError};
use spindle::experiments::dispatch::{run_any, AnyConfig, Source};
use spindle::experiments::run_folder::Stage;
use spindle::experiments::runner::{run_experiment, Experiment, Failure, PointSpec, RunOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-fail-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A short CIP comparison at two σ whose spiking run at σ = 1e-2 fails at t = 1.2 s.
const COMPARISON: &str = r#"
version = 1
kind = "comparison"
name = "failing_point"
network = "small"
neurons = [50]
sigmas = [1e-3, 1e-2]
seed = 7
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
duration_s = 1.5
fall_threshold_rad = 0.5
[output]
raster = "none"       # grid points only, so the shards' shares are known
[diagnostics]
engine_runaway_at_s = 1.2
engine_runaway_sigmas = [1e-2]
"#;

const FAILED_KEY: &str = "cmp_s001_n000_r000";
const REASON: &str = "engine runaway at t = 1.2 s: injected by diagnostics";

fn spindle_run(cfg: &Path, out: &Path, extra: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_spindle"))
        .arg("run")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(["--threads", "2"])
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "exit {:?}\nstdout {stdout}\nstderr {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

fn points_computed(dir: &Path) -> u64 {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    m["points_computed"].as_u64().unwrap()
}

#[test]
fn a_failed_comparison_point_is_recorded_and_the_run_completes() {
    let root = scratch("comparison");
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("failing.toml");
    std::fs::write(&cfg, COMPARISON).unwrap();
    let out = root.join("run");

    // Shard 1/2 owns the failing point (equal costs: point k goes to shard k).
    let shard = spindle_run(&cfg, &out, &["--shard", "1/2"]);
    assert!(shard.contains("1 missing"), "{shard}");
    assert!(
        shard.contains(FAILED_KEY) && shard.contains(REASON),
        "{shard}"
    );
    let stored = out.join(format!("points/{FAILED_KEY}.cbor"));
    let stamp = std::fs::metadata(&stored).unwrap().modified().unwrap();

    // The whole run computes only the other point and completes, with a warning.
    let whole = spindle_run(&cfg, &out, &[]);
    assert_eq!(points_computed(&out), 1, "the failed point was recomputed");
    assert_eq!(
        std::fs::metadata(&stored).unwrap().modified().unwrap(),
        stamp
    );
    let warning = whole
        .lines()
        .position(|l| l.starts_with("warning: 1 of 2 points failed in simulation"))
        .unwrap_or_else(|| panic!("no warning line in:\n{whole}"));
    let named = whole.lines().nth(warning + 1).unwrap();
    assert!(
        named.contains(FAILED_KEY) && named.contains(REASON),
        "{named}"
    );

    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let (ok, bad) = (&rows[0], &rows[1]);
    assert_eq!(ok["failed"], false);
    assert!(ok["failure"].is_null());
    assert!(ok["rmsd_deg_spiking"].as_f64().unwrap() > 0.0);
    assert_eq!(bad["failed"], true);
    assert!(
        bad["failure"].as_str().unwrap().starts_with(REASON),
        "{bad}"
    );
    // The rate half of the failed point ran; its spiking metrics are NaN (null in JSON).
    assert!(bad["rmsd_deg_rate"].as_f64().unwrap() > 0.0);
    assert!(bad["rmsd_deg_spiking"].is_null() && bad["cv_isi"].is_null());
    assert_eq!(bad["sigma"], 1e-2);
    let csv = std::fs::read_to_string(out.join("comparison.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(
        lines[0].ends_with(",seed_index,failed,failure"),
        "{}",
        lines[0]
    );
    assert!(lines[1].ends_with(",0,false,"), "{}", lines[1]);
    assert!(
        lines[2].contains(&format!(",0,true,\"{REASON}")),
        "{}",
        lines[2]
    );
    assert!(
        !out.join("raster.png").exists(),
        "a failed run has no raster figure"
    );

    // Everything stored: nothing is recomputed, and the warning is still there.
    let again = spindle_run(&cfg, &out, &[]);
    assert_eq!(points_computed(&out), 0);
    assert!(again.contains(FAILED_KEY), "{again}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// A short CIP sweep whose spiking half fails at the second σ.
const SWEEP: &str = r#"
version = 1
kind = "sweep"
name = "failing_spiking_half"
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
duration_s = 1.5
fall_threshold_rad = 0.5
[sweep]
sigma_min = 1e-3
sigma_max = 1e-2
per_decade = 1
seeds = 2
seed = 5
[output]
psd_segment_s = 0.5
no_figures = true
raster = "none"
[spiking]
network = "small"
neurons = 50
seeds = 1
[spiking.diagnostics]
engine_runaway_at_s = 0.8
engine_runaway_sigmas = [1e-2]
"#;

#[test]
fn a_failed_spiking_run_of_a_sweep_is_its_rows_failure() {
    let cfg = AnyConfig::load(Source::Text {
        text: SWEEP,
        origin: "test",
        base_dir: None,
    })
    .unwrap();
    let out = scratch("sweep");
    let opts = RunOptions {
        threads: Some(2),
        ..Default::default()
    };
    let done = run_any(&cfg, Some(&out), &opts).unwrap();
    assert!(done.complete);
    let keys: Vec<&str> = done.failed.iter().map(|f| f.key.as_str()).collect();
    assert_eq!(keys, ["spiking_s001_r000"]);
    assert!(done.summary_text.contains("warning: 1 of 6 points failed"));
    let runs = std::fs::read_to_string(out.join("runs_spiking.csv")).unwrap();
    let lines: Vec<&str> = runs.lines().collect();
    assert!(lines[0].ends_with(",failed,failure"), "{}", lines[0]);
    assert!(lines[1].ends_with(",false,"), "{}", lines[1]);
    assert!(
        lines[2].contains(",true,\"engine runaway at t = 0.8 s"),
        "{}",
        lines[2]
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary_spiking.json")).unwrap())
            .unwrap();
    assert_eq!(rows[0]["failed_fraction"], 0.0);
    assert_eq!(rows[1]["failed_fraction"], 1.0);
    assert_eq!(rows[1]["fell_fraction"], 0.0, "a failure is no fall");
    assert!(rows[1]["rmsd_deg_mean"].is_null());
    // The rate half is untouched.
    let rate: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for row in rate.as_array().unwrap() {
        assert_eq!(row["failed_fraction"], 0.0);
        assert!(row["rmsd_deg_mean"].as_f64().unwrap() > 0.0);
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// Three points: the second fails in simulation; the third, if `bad_input`, with an error
/// of its input.
#[derive(Serialize)]
struct Toy {
    bad_input: bool,
}

#[derive(Serialize, serde::Deserialize)]
struct ToyPoint {
    value: f64,
    #[serde(flatten)]
    failure: Failure,
}

impl Experiment for Toy {
    type Point = ToyPoint;
    type Prepared = ();
    type Output = Vec<f64>;
    fn kind(&self) -> Kind {
        Kind::Comparison
    }
    fn name(&self) -> &str {
        "toy"
    }
    fn seed(&self) -> u64 {
        0
    }
    fn identity(&self) -> Result<serde_json::Value> {
        Ok(serde_json::json!({ "bad_input": self.bad_input }))
    }
    fn replay(&self) -> Result<Replay> {
        replay_of(Kind::Comparison, self, &Default::default())
    }
    fn config_json(&self) -> serde_json::Value {
        serde_json::json!({})
    }
    fn prepare(&self) -> Result<()> {
        Ok(())
    }
    fn points(&self, _: &()) -> Vec<PointSpec> {
        (0..3)
            .map(|k| PointSpec {
                key: format!("p{k}"),
                cost_s: 1.0,
            })
            .collect()
    }
    fn compute(&self, _: &(), k: usize) -> Result<ToyPoint> {
        match k {
            1 => Err(SpindleError::StepSizeTooSmall {
                time: 2.5,
                h_min: 1e-12,
            }
            .context("closed loop at sigma = 1e-2")),
            2 if self.bad_input => Err(SpindleError::invalid("x", 1, "bad")),
            _ => Ok(ToyPoint {
                value: k as f64,
                failure: Failure::default(),
            }),
        }
    }
    fn failed(&self, _: &(), _: usize, failure: Failure) -> ToyPoint {
        ToyPoint {
            value: f64::NAN,
            failure,
        }
    }
    fn failure_of<'p>(&self, p: &'p ToyPoint) -> &'p Failure {
        &p.failure
    }
    fn summarise(&self, _: &(), points: Vec<ToyPoint>, _: usize) -> Result<Vec<f64>> {
        Ok(points.iter().map(|p| p.value).collect())
    }
    fn write(&self, _: &(), _: &Vec<f64>, _: &mut Stage) -> Result<()> {
        Ok(())
    }
}

#[test]
fn only_simulation_failures_become_failed_points() {
    let opts = RunOptions {
        threads: Some(2),
        ..Default::default()
    };
    let done = run_experiment(&Toy { bad_input: false }, None, &opts).unwrap();
    let values = done.output.unwrap();
    assert_eq!(values[0], 0.0);
    assert!(values[1].is_nan());
    assert_eq!(values[2], 2.0);
    assert_eq!(done.failed.len(), 1);
    assert_eq!(done.failed[0].key, "p1");
    assert_eq!(
        done.failed[0].reason,
        "closed loop at sigma = 1e-2: ODE integrator step size fell below 1e-12 s at t = 2.5 s"
    );
    // An error of the input stops the run, naming its point and field.
    let err = match run_experiment(&Toy { bad_input: true }, None, &opts) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("an input error did not stop the run"),
    };
    assert!(err.contains("point p2") && err.contains("`x`"), "{err}");
    // What is and is not a simulation failure.
    let runaway = SpindleError::EngineRunaway {
        time_s: 4.3100000000000005,
        detail: "d".into(),
    };
    assert_eq!(
        runaway.simulation_failure().as_deref(),
        Some("engine runaway at t = 4.31 s: d")
    );
    assert!(SpindleError::invalid("network", 1, "x")
        .simulation_failure()
        .is_none());
    assert!(SpindleError::NotFinite { name: "A".into() }
        .context("LQG design")
        .simulation_failure()
        .is_none());
}

#[test]
fn a_failure_round_trips_through_cbor_json_and_csv() {
    let f = Failure::of("engine runaway at t = 1 s: 3 spikes, \"quoted\"\nsecond line");
    assert_eq!(
        f.csv(),
        "true,\"engine runaway at t = 1 s: 3 spikes, \"\"quoted\"\" second line\""
    );
    assert_eq!(Failure::default().csv(), "false,");
    let p = ToyPoint {
        value: f64::NAN,
        failure: f.clone(),
    };
    let json = serde_json::to_value(&p).unwrap();
    assert_eq!(json["failed"], true);
    let mut bytes = Vec::new();
    ciborium::into_writer(&p, &mut bytes).unwrap();
    let back: ToyPoint = ciborium::from_reader(bytes.as_slice()).unwrap();
    assert_eq!(back.failure, f);
    assert!(back.value.is_nan());
}

#[test]
fn a_sweep_config_with_diagnostics_names_its_bad_field() {
    let text = SWEEP.replace("engine_runaway_at_s = 0.8", "engine_runaway_at_s = nan");
    let err = ExperimentConfig::parse(&text, "test")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("spiking.diagnostics.engine_runaway_at_s"),
        "{err}"
    );
}

#[test]
fn a_raster_of_the_failed_run_does_not_stop_the_comparison() {
    let root = scratch("comparison-raster");
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("failing.toml");
    let text = COMPARISON.replace(
        "raster = \"none\"       # grid points only, so the shards' shares are known",
        "raster_window_s = 0.5\nraster_sigma = 1e-2",
    );
    std::fs::write(&cfg, text).unwrap();
    let out = root.join("run");
    let stdout = spindle_run(&cfg, &out, &[]);
    assert!(
        stdout.contains(FAILED_KEY) && stdout.contains(REASON),
        "{stdout}"
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 2);
    assert_eq!(rows[1]["failed"], true);
    assert!(out.join("manifest.json").exists());
    std::fs::remove_dir_all(&root).ok();
}
