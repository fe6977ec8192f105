//! What the network-size scaling and the silencing studies share: how they are parsed and
//! checked ([`from_table`]), the comparison sections they reuse (built directly from their
//! typed sections), one `.npy` helper, and a per-thread heap meter for the memory of one run.
//! Their harness, storage and run folders are [`super::runner`] and [`super::run_folder`].
//!
//! **Memory of one run.** Runs execute in parallel, so the process peak RSS says nothing
//! about one of them. [`CountingAllocator`] (installed as the global allocator by the
//! `spindle` binary and by the tests that need it) keeps, per thread, the live heap bytes
//! that thread allocated minus those it freed, and their peak. [`peak_heap_growth`] resets
//! the peak to the current level, runs a closure and reports how far the peak rose above the
//! starting level: the heap the run needed at its high point (engine, compiled network,
//! recorders), counted exactly, independent of what other threads do. A run is confined to
//! its thread (nothing inside a point uses rayon), so nothing it allocates is counted
//! elsewhere. Without the allocator installed the meter reports `None`.

use super::compare::{CompareOutput, ComparisonConfig, COMPARISON_VERSION};
use super::run_folder::Stage;
use crate::config::{
    files, json_of, ConfigText, ControlSection, ExperimentConfig, Files, Kind, PlantSection,
    SimSection,
};
use crate::error::{Result, SpindleError};
use serde::de::DeserializeOwned;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// The sections every study config has, borrowed from its typed form.
pub struct Shared<'a> {
    pub version: u32,
    pub name: &'a str,
    pub description: &'a str,
    pub network: &'a str,
    pub sigma: f64,
    pub seed: u64,
    pub plant: &'a PlantSection,
    pub control: &'a ControlSection,
    pub sim: &'a SimSection,
}

/// A study config type: its kind, its format version, and its own checks.
pub trait Study: DeserializeOwned {
    const KIND: Kind;
    const VERSION: u32;
    fn shared(&self) -> Shared<'_>;
    /// Keeps the comparison that the shared sections resolve to, and the files read.
    fn set_base(&mut self, base: ComparisonConfig);
    /// Checks what serde cannot (the shared sections were checked by the comparison rules).
    fn validate(&self) -> Result<()>;
}

/// The typed study config of a parsed table (without `kind`), its references resolved
/// through `files`, validated.
pub fn from_table<C: Study>(table: toml::Table, origin: &str, files: &Files) -> Result<C> {
    let mut cfg: C = files::typed(table, origin)?;
    let s = cfg.shared();
    if s.version != C::VERSION {
        return Err(SpindleError::invalid(
            "version",
            s.version,
            format!("this build reads version {}", C::VERSION),
        ));
    }
    if !(s.sigma.is_finite() && s.sigma > 0.0) {
        return Err(SpindleError::invalid(
            "sigma",
            s.sigma,
            "must be finite and > 0",
        ));
    }
    let mut base = ComparisonConfig {
        version: COMPARISON_VERSION,
        name: s.name.to_string(),
        description: s.description.to_string(),
        network: s.network.to_string(),
        neurons: None,
        sigmas: vec![s.sigma],
        seed: s.seed,
        seeds: 1,
        plant: s.plant.clone(),
        control: s.control.clone(),
        sim: s.sim.clone(),
        output: CompareOutput::default(),
        silencing: None,
        diagnostics: None,
        network_spec: None,
        recorded_files: Default::default(),
    };
    base.resolve(files)?;
    cfg.set_base(base);
    cfg.validate()?;
    Ok(cfg)
}

/// Parses study TOML (`kind`, if present, must be the study's); references resolve against
/// `base_dir` (None: the shipped files only).
pub fn parse_study<C: Study>(text: &str, origin: &str, base_dir: Option<&Path>) -> Result<C> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| files::parse_error(origin, e))?;
    if let Some(k) = table.remove("kind") {
        if k.as_str() != Some(C::KIND.name()) {
            return Err(SpindleError::invalid(
                "kind",
                k,
                format!("expected \"{}\"", C::KIND.name()),
            ));
        }
    }
    from_table(table, origin, &Files::new(base_dir.map(Path::to_path_buf)))
}

/// Reads a study config file.
pub fn load_study<C: Study>(path: &Path) -> Result<C> {
    let text = ConfigText::read(path)?;
    let (kind, table) = text.table()?;
    if kind != C::KIND {
        return Err(SpindleError::invalid(
            "kind",
            kind.name(),
            format!("expected \"{}\"", C::KIND.name()),
        ));
    }
    from_table(table, &text.origin, &Files::new(text.base_dir.clone()))
}

/// The comparison a study config resolved to at parse time (`kind` names it in the error).
pub fn resolved<'a>(
    base: &'a Option<ComparisonConfig>,
    kind: &str,
) -> Result<&'a ComparisonConfig> {
    base.as_ref()
        .ok_or_else(|| SpindleError::Usage(format!("{kind} config was not resolved")))
}

/// The balance-experiment view of a study's shared sections (plant and network as resolved
/// at parse time; control and sim as they are now, so edits after parsing count).
pub fn study_experiment(
    base: &ComparisonConfig,
    control: &ControlSection,
    sim: &SimSection,
) -> Result<ExperimentConfig> {
    let mut exp = base.experiment_config();
    exp.control = control.clone();
    exp.sim = sim.clone();
    exp.validate()?;
    Ok(exp)
}

/// A study's identity: its typed config without the non-result fields (`clear` removes
/// them), the references replaced by the parsed plant parameters and network spec.
pub fn study_identity<C: Study + Clone + serde::Serialize>(
    cfg: &C,
    base: &ComparisonConfig,
    clear: impl FnOnce(&mut C),
) -> Result<serde_json::Value> {
    let mut c = cfg.clone();
    clear(&mut c);
    let mut v = json_of(&c)?;
    for key in ["name", "description", "output", "network"] {
        if let Some(o) = v.as_object_mut() {
            o.remove(key);
        }
    }
    v["plant"]["file"] = serde_json::Value::Null;
    v["plant"]["params"] = base.experiment_config().plant()?.params_json();
    v["network_spec"] = json_of(base.spec()?)?;
    Ok(v)
}

/// What every point of a study shares: the closed-loop setup, the LQG design at the study's
/// σ, and when the run started.
pub struct StudyPrep {
    pub setup: super::sweep::Setup,
    pub design: crate::control::lqg::LqgDesign,
    pub started: std::time::Instant,
}

impl StudyPrep {
    /// The setup and design of a study's shared sections.
    pub fn new(exp: &crate::config::ExperimentConfig, sigma: f64) -> Result<Self> {
        let setup = super::sweep::Setup::new(exp)?;
        let design = setup.design(exp, sigma)?;
        Ok(StudyPrep {
            setup,
            design,
            started: std::time::Instant::now(),
        })
    }
}

/// Writes `data` of `shape` as `<f8` and lists it in the manifest.
pub fn write_array(
    stage: &mut Stage,
    file: String,
    shape: Vec<u64>,
    data: &[f64],
    description: String,
) -> Result<()> {
    stage.array(&file, &shape, data, &description)
}

/// Runs a study through the runner with a line of progress per computed point (the
/// in-memory and test entry point; the CLI uses [`super::runner::run_any`]).
pub fn run_study<E: super::runner::Experiment>(
    exp: &E,
    out: Option<&Path>,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<E::Output> {
    let tick = |p: &super::runner::Progress| {
        if let Some(line) = &p.line {
            progress(&format!("  [{}/{}] {}", p.done, p.total, line.trim_start()));
        }
    };
    let opts = super::runner::RunOptions {
        threads: Some(rayon::current_num_threads()),
        progress: Some(&tick),
        ..Default::default()
    };
    super::runner::run_experiment(exp, out, &opts)?
        .output
        .ok_or_else(|| SpindleError::Usage(format!("{} incomplete", exp.name())))
}

/// The last line of a study's summary.
pub fn write_tally(s: &mut String, computed: usize, points: usize, wall_s: f64) {
    let _ = writeln!(
        s,
        "points computed now: {computed} of {points}; wall {wall_s:.1} s"
    );
}

/// The system allocator with per-thread live and peak byte counts (module docs).
pub struct CountingAllocator;

thread_local! {
    static LIVE: Cell<i64> = const { Cell::new(0) };
    static PEAK: Cell<i64> = const { Cell::new(0) };
}
static INSTALLED: AtomicBool = AtomicBool::new(false);

fn note(delta: i64) {
    let _ = LIVE.try_with(|live| {
        let v = live.get() + delta;
        live.set(v);
        let _ = PEAK.try_with(|peak| {
            if v > peak.get() {
                peak.set(v);
            }
        });
    });
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to `System`; the bookkeeping touches only
// const-initialised thread-locals (no allocation) and one atomic flag.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if !p.is_null() {
            note(layout.size() as i64);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        if !p.is_null() {
            note(layout.size() as i64);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout);
        note(-(layout.size() as i64));
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = System.realloc(ptr, layout, new_size);
        if !p.is_null() {
            note(new_size as i64 - layout.size() as i64);
        }
        p
    }
}

/// Runs `f` and returns its result with the rise of this thread's peak live heap above its
/// level at the start (bytes; `None` unless [`CountingAllocator`] is the global allocator).
pub fn peak_heap_growth<R>(f: impl FnOnce() -> R) -> (R, Option<u64>) {
    let start = LIVE.with(Cell::get);
    let outer_peak = PEAK.with(Cell::get);
    PEAK.with(|p| p.set(start));
    let out = f();
    let peak = PEAK.with(Cell::get);
    PEAK.with(|p| p.set(outer_peak.max(peak)));
    let installed = INSTALLED.load(Ordering::Relaxed);
    (out, installed.then(|| (peak - start).max(0) as u64))
}
