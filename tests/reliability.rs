//! A user's data is never lost, mixed or misreported: each test reproduces one way the run
//! folders of spindle 0.1 deleted, reused or stranded data, through the release binary as a
//! user would run it, and checks that it no longer happens.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_spindle");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spindle-rel-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn spindle(args: &[&str], cwd: &Path) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn ok(o: &Output) {
    assert!(o.status.success(), "failed: {}", stderr(o));
}

/// Fails with exit code 1 (an error, not an abort) and an error mentioning `what`.
fn refused(o: &Output, what: &str) {
    assert_eq!(o.status.code(), Some(1), "expected an error: {}", stderr(o));
    assert!(
        stderr(o).contains(what),
        "error should mention {what:?}: {}",
        stderr(o)
    );
}

/// A short CIP sweep (2 s runs, 3 decades, 2 seeds), `name`, with extra lines.
fn sweep(name: &str, extra: &str) -> String {
    format!(
        r#"version = 1
kind = "sweep"
name = "{name}"
[plant]
kind = "cip"
{extra}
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
sigma_min = 1e-3
sigma_max = 1.0
per_decade = 1
seeds = 2
seed = 5
[output]
psd_segment_s = 1.0
no_figures = true
"#
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap()
}

#[test]
fn an_existing_folder_that_is_not_a_run_is_left_untouched() {
    let d = scratch("foreign");
    let out = d.join("d");
    std::fs::create_dir_all(out.join("sub")).unwrap();
    std::fs::write(out.join("a"), "x").unwrap();
    // The embedded default (a comparison), as in the report; with --force too.
    for force in [false, true] {
        let mut args = vec!["run", "--out", "d"];
        if force {
            args.push("--force");
        }
        refused(&spindle(&args, &d), "not a spindle run folder");
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "x");
        assert!(out.join("sub").is_dir());
    }
    // An existing file as --out is refused before anything runs, and nothing is stranded.
    std::fs::write(d.join("f"), "y").unwrap();
    let t = std::time::Instant::now();
    refused(&spindle(&["run", "--out", "f"], &d), "not a folder");
    assert!(
        t.elapsed().as_secs_f64() < 5.0,
        "refused only after the run"
    );
    let hidden: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "stranded temporary folders: {hidden:?}");
    assert_eq!(std::fs::read_to_string(d.join("f")).unwrap(), "y");
}

#[test]
fn the_name_is_a_plain_file_name_never_a_path() {
    let d = scratch("names");
    std::fs::create_dir_all(d.join("out")).unwrap();
    std::fs::write(d.join("out/keep"), "k").unwrap();
    let victim = d.join("victim");
    std::fs::create_dir_all(&victim).unwrap();
    std::fs::write(victim.join("keep"), "k").unwrap();
    let abs = victim.display().to_string();
    for name in ["", abs.as_str(), "../../x", "..", "a/b", ".hidden"] {
        let cfg = write(&d, "c.toml", &sweep(&name.replace('\\', "\\\\"), ""));
        refused(&spindle(&["run", cfg.to_str().unwrap()], &d), "`name`");
    }
    assert_eq!(std::fs::read_to_string(d.join("out/keep")).unwrap(), "k");
    assert_eq!(std::fs::read_to_string(victim.join("keep")).unwrap(), "k");
    assert!(!d.parent().unwrap().join("x").exists());
}

#[test]
fn force_replaces_only_what_spindle_wrote() {
    let d = scratch("force");
    let a = write(&d, "a.toml", &sweep("a", ""));
    let b = write(
        &d,
        "b.toml",
        &sweep("b", "").replace("seed = 5", "seed = 6"),
    );
    ok(&spindle(&["run", "a.toml", "--out", "o"], &d));
    std::fs::write(d.join("o/my_notes.txt"), "mine").unwrap();
    // Another experiment: refused, naming the field that differs.
    let o = spindle(&["run", b.to_str().unwrap(), "--out", "o"], &d);
    refused(&o, "sweep.seed");
    assert!(d.join("o/my_notes.txt").exists() && d.join("o/manifest.json").exists());
    ok(&spindle(&["run", "b.toml", "--out", "o", "--force"], &d));
    assert_eq!(
        std::fs::read_to_string(d.join("o/my_notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(manifest(&d.join("o"))["experiment"], "b");
    // No temporary folders beside or inside it.
    for dir in [d.clone(), d.join("o")] {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            assert!(!n.contains(".tmp-"), "left {n} in {}", dir.display());
        }
    }
    let _ = a;
}

#[test]
fn resume_refuses_points_after_the_plant_file_changed() {
    let d = scratch("plantedit");
    let plant = std::fs::read_to_string(Path::new(ROOT).join("plants/cip.toml")).unwrap();
    write(&d, "cip.toml", &plant);
    write(&d, "c.toml", &sweep("edit", "file = \"cip.toml\""));
    ok(&spindle(&["run", "c.toml", "--out", "o"], &d));
    let edited = plant
        .lines()
        .map(|l| {
            if l.starts_with("mass_kg") {
                "mass_kg = 90.0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(edited, plant, "the plant file has a mass_kg line");
    write(&d, "cip.toml", &edited);
    refused(&spindle(&["run", "c.toml", "--out", "o"], &d), "mass_kg");
}

#[test]
fn a_network_file_is_the_file_named_and_shipped_names_are_listed() {
    let d = scratch("netfile");
    std::fs::create_dir_all(d.join("other")).unwrap();
    let spec = std::fs::read_to_string(Path::new(ROOT).join("networks/default.toml")).unwrap();
    let edited = spec.replacen("neurons = ", "neurons = 37 #", 1);
    write(&d.join("other"), "default.toml", &edited);
    std::fs::create_dir_all(d.join("exp")).unwrap();
    let extra = "[spiking]\nnetwork = \"../other/default.toml\"\nseeds = 1\nsigma_max = 1e-3";
    let text = sweep("net", "").replace("[output]", &format!("{extra}\n[output]"));
    write(&d.join("exp"), "c.toml", &text);
    ok(&spindle(&["run", "exp/c.toml", "--out", "o"], &d));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("o/report.json")).unwrap()).unwrap();
    assert_eq!(
        report["spiking"]["recurrent_neurons"], 37,
        "ran the shipped default instead"
    );
    write(
        &d.join("exp"),
        "bad.toml",
        &text.replace("../other/default.toml", "nosuch"),
    );
    refused(
        &spindle(&["run", "exp/bad.toml", "--out", "p"], &d),
        "bicycle",
    );
}

#[test]
fn the_same_experiment_from_any_path_resumes_and_shards_merge() {
    let d = scratch("paths");
    std::fs::create_dir_all(d.join("cfg")).unwrap();
    std::fs::create_dir_all(d.join("elsewhere")).unwrap();
    let cfg = write(
        &d.join("cfg"),
        "c.toml",
        &sweep("paths", "file = \"../../../plants/cip.toml\"").replace(
            "../../../plants/cip.toml",
            &Path::new(ROOT)
                .join("plants/cip.toml")
                .display()
                .to_string(),
        ),
    );
    let abs = cfg.display().to_string();
    let out = d.join("o").display().to_string();
    ok(&spindle(&["run", "cfg/c.toml", "--out", &out], &d));
    // By absolute path, from another working directory: nothing to compute.
    ok(&spindle(
        &["run", &abs, "--out", &out],
        &d.join("elsewhere"),
    ));
    assert_eq!(manifest(Path::new(&out))["points_computed"], 0);
    // Shards made from different directories merge.
    let s0 = d.join("s0").display().to_string();
    let s1 = d.join("s1").display().to_string();
    ok(&spindle(
        &["run", "c.toml", "--shard", "0/2", "--out", &s0],
        &d.join("cfg"),
    ));
    ok(&spindle(
        &["run", &abs, "--shard", "1/2", "--out", &s1],
        &d.join("elsewhere"),
    ));
    let m = d.join("m").display().to_string();
    ok(&spindle(&["merge", &s0, &s1, "--out", &m], &d));
    for f in ["summary.json", "runs.csv", "balance_angle_rad.npy"] {
        assert_eq!(
            std::fs::read(Path::new(&out).join(f)).unwrap(),
            std::fs::read(Path::new(&m).join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn a_sweep_that_always_falls_still_completes_its_folder() {
    let d = scratch("allfall");
    let text = sweep("falls", "")
        .replace("sigma_min = 1e-3", "sigma_min = 1e3")
        .replace("sigma_max = 1.0", "sigma_max = 1e4")
        .replace("no_figures = true", "no_figures = false");
    write(&d, "c.toml", &text);
    ok(&spindle(&["run", "c.toml", "--out", "o"], &d));
    let m = manifest(&d.join("o"));
    let files: Vec<&str> = m["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for f in ["fig2a.png", "summary.json", "config.json", "manifest.json"] {
        assert!(files.contains(&f), "{f} missing from {files:?}");
    }
    assert_eq!(files.iter().filter(|f| **f == "manifest.json").count(), 1);
    // Falls during the warm-up report no torque rather than a calm zero.
    let runs = std::fs::read_to_string(d.join("o/runs.csv")).unwrap();
    let warmup_falls: Vec<&str> = runs
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(13) == Some("0"))
        .collect();
    assert!(!warmup_falls.is_empty(), "{runs}");
    assert!(
        warmup_falls
            .iter()
            .all(|l| l.split(',').nth(11) == Some("NaN")),
        "{runs}"
    );
    // A rerun into the complete folder lists manifest.json once.
    ok(&spindle(&["run", "c.toml", "--out", "o"], &d));
    let m = manifest(&d.join("o"));
    let n = m["files"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| *v == "manifest.json")
        .count();
    assert_eq!(n, 1);
}

#[test]
fn sizes_are_bounded_by_named_errors_not_aborts() {
    let d = scratch("bounds");
    for (from, to, field) in [
        ("seeds = 2", "seeds = 4294967295", "sweep.seeds"),
        (
            "per_decade = 1",
            "per_decade = 4294967295",
            "sweep.per_decade",
        ),
        ("duration_s = 2.0", "duration_s = 1e12", "sim.duration_s"),
    ] {
        write(&d, "c.toml", &sweep("big", "").replace(from, to));
        refused(&spindle(&["run", "c.toml"], &d), field);
    }
    refused(
        &spindle(&["bench", "scn", "--neurons", "1000000000"], &d),
        "--neurons",
    );
    refused(&spindle(&["run", "--threads", "1000000"], &d), "--threads");
}

#[test]
fn a_config_is_read_once_so_pipes_work() {
    let d = scratch("stdin");
    let text = sweep("piped", "");
    let mut child = Command::new(BIN)
        .args(["run", "/dev/stdin", "--out", "o"])
        .current_dir(&d)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    ok(&o);
    assert!(d.join("o/manifest.json").exists());
}

#[test]
fn a_second_run_into_the_same_folder_is_refused_while_the_first_holds_it() {
    let d = scratch("lock");
    let text = sweep("lock", "")
        .replace("duration_s = 2.0", "duration_s = 30.0")
        .replace("seeds = 2", "seeds = 4");
    write(&d, "c.toml", &text);
    let mut first = Command::new(BIN)
        .args(["run", "c.toml", "--out", "o", "--threads", "1"])
        .current_dir(&d)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the first run has locked the folder.
    let marker = d.join("o/.spindle/experiment.json");
    let t = std::time::Instant::now();
    while !marker.exists() && t.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let second = spindle(&["run", "c.toml", "--out", "o"], &d);
    let still_running = first.try_wait().unwrap().is_none();
    first.kill().ok();
    first.wait().ok();
    if still_running {
        refused(&second, "in use by another spindle run");
    }
}

#[test]
fn small_defects() {
    let d = scratch("small");
    // A comparison folder has a manifest listing its arrays.
    let cmp =
        std::fs::read_to_string(Path::new(ROOT).join("experiments/cip_spiking_vs_rate_quick.toml"))
            .unwrap()
            .replace("neurons = [200, 1000]", "neurons = [50]")
            .replace("sigmas = [1e-3, 1e-2]", "sigmas = [1e-2]")
            .replace("duration_s = 30.0", "duration_s = 2.0")
            .replace("warmup_s = 5.0", "warmup_s = 1.0")
            .replace("\"../networks/default.toml\"", "\"default\"")
            .replace("file = \"../plants/cip.toml\"", "");
    std::fs::create_dir_all(d.join("experiments")).unwrap();
    write(&d.join("experiments"), "cmp.toml", &cmp);
    ok(&spindle(&["run", "experiments/cmp.toml", "--out", "c"], &d));
    let m = manifest(&d.join("c"));
    assert_eq!(m["kind"], "comparison");
    assert!(m["arrays"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a["file"] == "raster_times_s.npy"));
    // An orphan temporary file of a killed write is cleaned on the next run.
    let orphan = d.join("c/.raster_times_s.npy.tmp-999999");
    std::fs::write(&orphan, "half").unwrap();
    std::fs::write(
        d.join("c/points/.cmp_s000_n000_r000.cbor.tmp-999999"),
        "half",
    )
    .unwrap();
    ok(&spindle(&["run", "experiments/cmp.toml", "--out", "c"], &d));
    assert!(
        !orphan.exists()
            && !d
                .join("c/points/.cmp_s000_n000_r000.cbor.tmp-999999")
                .exists()
    );
    // A point changed by hand is an error naming it, not silently used.
    let point = d.join("c/points/cmp_s000_n000_r000.cbor");
    let mut bytes = std::fs::read(&point).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&point, bytes).unwrap();
    std::fs::remove_file(d.join("c/manifest.json")).unwrap();
    refused(
        &spindle(&["run", "experiments/cmp.toml", "--out", "c"], &d),
        "cmp_s000_n000_r000",
    );
    // A 10 MB value is not echoed back whole.
    let huge = sweep("huge", "").replace(
        "[control]",
        &format!("[control]\nx{} = 1", "k".repeat(10_000_000)),
    );
    write(&d, "huge.toml", &huge);
    let o = spindle(&["run", "huge.toml"], &d);
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stderr.len() < 10_000, "{} bytes of error", o.stderr.len());
    // Design failures name the inputs.
    write(
        &d,
        "dt.toml",
        &sweep("dt", "").replace("dt_s = 0.01", "dt_s = 1.5"),
    );
    let o = spindle(&["run", "dt.toml"], &d);
    if !o.status.success() {
        refused(&o, "control.dt_s");
    }
    // An overflowed Riccati solve (NaN residual) is an error, not a design.
    assert!(!spindle(&["synth", "cip", "--sigma", "1e300"], &d)
        .status
        .success());
    // Flags a synthesis does not use are refused, not ignored.
    refused(
        &spindle(&["synth", "cip", "--params", "x.toml"], &d),
        "--params",
    );
    refused(
        &spindle(&["synth", "bdp", "--speed-mps", "3"], &d),
        "--speed-mps",
    );
    // A shard's header counts its own points.
    write(&d, "s.toml", &sweep("shard", ""));
    let o = spindle(&["run", "s.toml", "--shard", "0/3", "--out", "s"], &d);
    ok(&o);
    assert!(
        stderr(&o).contains("shard 0/3: 3 of 8 points"),
        "{}",
        stderr(&o)
    );
}
