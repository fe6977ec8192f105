//! What the network-size scaling and the silencing studies share: how their configs are told
//! apart from sweeps and comparisons (a top-level `study = "scaling" | "silencing"`), how they
//! are parsed and checked ([`parse_study`]), the comparison sections they reuse, a cost-ordered
//! worker queue, a resumable point folder, the writing of their run folders, and a per-thread
//! heap meter for the memory of one run.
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

use super::balance::{finish_staging, staging_dir};
use super::compare::{parse_comparison, ComparisonConfig};
use super::sweep::Setup;
use crate::config::{ControlSection, ExperimentConfig, PlantSection, SimSection};
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::export::atomic::{ensure_dir, write_bytes};
use crate::export::manifest::{ArrayEntry, Manifest};
use crate::export::npy::write_npy;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// The value of a config's top-level `study` key, if it has one.
pub fn study_kind(text: &str) -> Option<String> {
    toml::from_str::<toml::Value>(text)
        .ok()?
        .get("study")?
        .as_str()
        .map(str::to_string)
}

/// A study config type: its `study` value, its format version, and its own checks.
pub trait Study: DeserializeOwned {
    const KIND: &'static str;
    const VERSION: u32;
    /// Keeps the comparison that the shared sections resolve to.
    fn set_base(&mut self, base: ComparisonConfig);
    /// Checks what serde cannot (the shared sections were checked by the comparison rules).
    fn validate(&self) -> Result<()>;
}

/// The keys every study config has. They are read a second time from the same text because
/// the config types are strict (`deny_unknown_fields`), which serde cannot `flatten` into.
#[derive(Deserialize)]
struct SharedSections {
    version: u32,
    study: String,
    name: String,
    network: String,
    sigma: f64,
    seed: u64,
    plant: PlantSection,
    control: ControlSection,
    sim: SimSection,
}

fn from_toml<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| SpindleError::ConfigParse {
        path: origin.to_string(),
        message: e.to_string(),
    })
}

/// Parses and validates a study config; paths resolve against `base_dir`.
pub fn parse_study<C: Study>(text: &str, origin: &str, base_dir: Option<&Path>) -> Result<C> {
    let mut cfg: C = from_toml(text, origin)?;
    let s: SharedSections = from_toml(text, origin)?;
    if s.version != C::VERSION {
        return Err(SpindleError::invalid(
            "version",
            s.version,
            format!("this build reads version {}", C::VERSION),
        ));
    }
    if s.study != C::KIND {
        return Err(SpindleError::invalid(
            "study",
            &s.study,
            format!("expected \"{}\"", C::KIND),
        ));
    }
    cfg.set_base(base_comparison(
        &s.name, &s.network, s.sigma, s.seed, &s.plant, &s.control, &s.sim, origin, base_dir,
    )?);
    cfg.validate()?;
    Ok(cfg)
}

/// Reads a study config file.
pub fn load_study<C: Study>(path: &Path) -> Result<C> {
    let text = std::fs::read_to_string(path).map_err(|e| SpindleError::io(path, e))?;
    parse_study(&text, &path.display().to_string(), Some(&config_dir(path)))
}

/// The comparison a study config resolved to at parse time (`kind` names it in the error).
pub fn resolved<'a>(
    base: &'a Option<ComparisonConfig>,
    kind: &str,
) -> Result<&'a ComparisonConfig> {
    base.as_ref()
        .ok_or_else(|| SpindleError::Usage(format!("{kind} config was not resolved")))
}

/// The balance-experiment view of a study's shared sections (plant file and network as
/// resolved at parse time; control and sim as they are now, so edits after parsing count).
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

/// The comparison sections of a study, as a one-σ comparison config with its network and
/// plant file resolved against `base_dir` (validated by the comparison's own rules).
#[allow(clippy::too_many_arguments)]
pub fn base_comparison(
    name: &str,
    network: &str,
    sigma: f64,
    seed: u64,
    plant: &PlantSection,
    control: &ControlSection,
    sim: &SimSection,
    origin: &str,
    base_dir: Option<&Path>,
) -> Result<ComparisonConfig> {
    #[derive(Serialize)]
    struct Base<'a> {
        version: u32,
        name: &'a str,
        network: &'a str,
        sigmas: [f64; 1],
        seed: u64,
        plant: &'a PlantSection,
        control: &'a ControlSection,
        sim: &'a SimSection,
    }
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(SpindleError::invalid(
            "sigma",
            sigma,
            "must be finite and > 0",
        ));
    }
    let text = toml::to_string(&Base {
        version: super::compare::COMPARISON_VERSION,
        name,
        network,
        sigmas: [sigma],
        seed,
        plant,
        control,
        sim,
    })
    .map_err(|e| SpindleError::Usage(format!("cannot serialise study config: {e}")))?;
    parse_comparison(&text, origin, base_dir)
}

/// The folder of a config file (`.` for a bare file name).
pub fn config_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// What a study's points run on: the closed-loop setup, the LQG design at the study's σ, and
/// the point folder when the run writes one; and when the run started.
pub struct StudyRun {
    started: std::time::Instant,
    started_utc: String,
    pub setup: Setup,
    pub design: LqgDesign,
    pub store: Option<PointFolder>,
}

impl StudyRun {
    /// `fingerprint` is asked for only when there is a folder to stamp.
    pub fn start(
        sigma: f64,
        out: Option<&Path>,
        experiment: impl FnOnce() -> Result<ExperimentConfig>,
        fingerprint: impl FnOnce() -> Result<String>,
    ) -> Result<Self> {
        let started = std::time::Instant::now();
        let started_utc =
            humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
        let exp = experiment()?;
        let setup = Setup::new(&exp)?;
        let design = setup.design(&exp, sigma)?;
        let store = match out {
            Some(dir) => Some(PointFolder::open(dir, &fingerprint()?)?),
            None => None,
        };
        Ok(StudyRun {
            started,
            started_utc,
            setup,
            design,
            store,
        })
    }

    /// The point stored under `key`, else `compute`'s, then stored; `true` when computed now.
    pub fn point<T, F>(&self, key: &str, compute: F) -> Result<(T, bool)>
    where
        T: Serialize + DeserializeOwned,
        F: FnOnce() -> Result<T>,
    {
        if let Some(p) = self
            .store
            .as_ref()
            .map(|s| s.load::<T>(key))
            .transpose()?
            .flatten()
        {
            return Ok((p, false));
        }
        let p = compute()?;
        if let Some(s) = &self.store {
            s.save(key, &p)?;
        }
        Ok((p, true))
    }

    /// Seconds since the start.
    pub fn wall_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// With `out`, writes the run folder's tables and figures (`write` gets the staging folder
    /// and the start time) via a staging folder, then moves them beside `points/`, the
    /// folder's stable part.
    pub fn write_results(
        &self,
        out: Option<&Path>,
        write: impl FnOnce(&Path, &str) -> Result<()>,
    ) -> Result<()> {
        let Some(dir) = out else { return Ok(()) };
        let result = dir.join("result");
        let tmp = staging_dir(&result)?;
        let r = write(&tmp, &self.started_utc);
        finish_staging(&tmp, &result, r)?;
        promote(&result, dir)
    }
}

/// Moves every file of `from` into `to` (replacing older copies) and removes `from`.
fn promote(from: &Path, to: &Path) -> Result<()> {
    let entries = std::fs::read_dir(from).map_err(|e| SpindleError::io(from, e))?;
    for entry in entries {
        let path = entry.map_err(|e| SpindleError::io(from, e))?.path();
        if let Some(name) = path.file_name() {
            let target = to.join(name);
            std::fs::rename(&path, &target).map_err(|e| SpindleError::io(&target, e))?;
        }
    }
    std::fs::remove_dir(from).map_err(|e| SpindleError::io(from, e))
}

/// Writes `v` as pretty JSON to `dir/file`.
pub fn write_json<T: Serialize>(dir: &Path, file: &str, v: &T) -> Result<()> {
    write_bytes(&dir.join(file), crate::export::pretty_json(v)?.as_bytes())
}

/// Writes `config.json` and returns the run's manifest, started at `started_utc`.
pub fn start_manifest<C: Serialize>(
    dir: &Path,
    cfg: &C,
    name: &str,
    seed: u64,
    started_utc: &str,
) -> Result<Manifest> {
    let config = serde_json::to_value(cfg).unwrap_or_default();
    let mut manifest = Manifest::start(name, seed, config.clone());
    manifest.started_utc = started_utc.to_string();
    write_json(dir, "config.json", &config)?;
    Ok(manifest)
}

/// Writes `data` of `shape` to `dir/file` as `<f8` and returns its manifest entry.
pub fn write_array(
    dir: &Path,
    file: String,
    shape: Vec<u64>,
    data: &[f64],
    description: String,
) -> Result<ArrayEntry> {
    write_npy(&dir.join(&file), &shape, data)?;
    Ok(ArrayEntry {
        file,
        dtype: "<f8",
        shape,
        description,
    })
}

/// The last line of a study's summary.
pub fn write_tally(s: &mut String, computed: usize, points: usize, wall_s: f64) {
    let _ = writeln!(
        s,
        "points computed now: {computed} of {points}; wall {wall_s:.1} s"
    );
}

/// Runs `f` on every item on the current rayon pool, items taken in the order of `order`
/// (e.g. the most expensive first, so the longest runs do not start last), results returned
/// in item order. Each item's result must depend on the item only, so the output is the
/// same at any thread count.
pub fn run_queue<T, R, F>(items: &[T], order: &[usize], f: F) -> Result<Vec<R>>
where
    T: Sync,
    R: Send,
    F: Fn(&T) -> Result<R> + Sync,
{
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<R>>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let failed = AtomicBool::new(false);
    let workers = rayon::current_num_threads().max(1).min(items.len().max(1));
    rayon::scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| loop {
                if failed.load(Ordering::Relaxed) {
                    break;
                }
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&i) = order.get(k) else { break };
                let r = f(&items[i]);
                if r.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                if let Ok(mut slots) = slots.lock() {
                    slots[i] = Some(r);
                }
            });
        }
    });
    let slots = slots
        .into_inner()
        .map_err(|_| SpindleError::Usage("a worker panicked".into()))?;
    // The first error in item order, so a failure reads the same at any thread count.
    let mut out = Vec::with_capacity(items.len());
    for (i, slot) in slots.into_iter().enumerate() {
        match slot {
            Some(r) => out.push(r?),
            None => {
                return Err(SpindleError::Usage(format!(
                    "point {i} was not run (an earlier point failed)"
                )))
            }
        }
    }
    Ok(out)
}

/// `<run folder>/points/`: one TOML file per finished point (TOML keeps NaN), written
/// atomically, beside `study.toml`, the fingerprint of the config that made them. A point
/// present on disk is not recomputed; a folder made by a different config is refused.
pub struct PointFolder {
    dir: PathBuf,
}

impl PointFolder {
    /// Opens (creating) `run_dir/points` for a config whose result-relevant content is
    /// `fingerprint`.
    pub fn open(run_dir: &Path, fingerprint: &str) -> Result<Self> {
        let dir = run_dir.join("points");
        let stamp = dir.join("study.toml");
        if stamp.exists() {
            let theirs =
                std::fs::read_to_string(&stamp).map_err(|e| SpindleError::io(&stamp, e))?;
            if theirs != fingerprint {
                return Err(SpindleError::Usage(format!(
                    "{} holds points of a different study config; choose another --out or remove it",
                    dir.display()
                )));
            }
        } else {
            ensure_dir(&dir)?;
            write_bytes(&stamp, fingerprint.as_bytes())?;
        }
        Ok(PointFolder { dir })
    }

    /// A stored point, if present.
    pub fn load<T: DeserializeOwned>(&self, key: &str) -> Result<Option<T>> {
        let path = self.dir.join(format!("{key}.toml"));
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| SpindleError::io(&path, e))?;
        toml::from_str(&text)
            .map(Some)
            .map_err(|e| SpindleError::ConfigParse {
                path: path.display().to_string(),
                message: e.to_string(),
            })
    }

    /// Stores a finished point.
    pub fn save<T: Serialize>(&self, key: &str, point: &T) -> Result<()> {
        let text = toml::to_string(point)
            .map_err(|e| SpindleError::Usage(format!("cannot serialise point: {e}")))?;
        write_bytes(&self.dir.join(format!("{key}.toml")), text.as_bytes())
    }
}

/// Serialises the result-relevant part of a study config for [`PointFolder::open`].
pub fn fingerprint<T: Serialize>(cfg: &T) -> Result<String> {
    toml::to_string(cfg).map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))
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
