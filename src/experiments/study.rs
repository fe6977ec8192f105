//! What the network-size scaling and the silencing studies share: how their configs are told
//! apart from sweeps and comparisons (a top-level `study = "scaling" | "silencing"`), the
//! comparison sections they reuse, a cost-ordered worker queue, a resumable point folder,
//! and a per-thread heap meter for the memory of one run.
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

use super::compare::{parse_comparison, ComparisonConfig};
use crate::config::{ControlSection, PlantSection, SimSection};
use crate::error::{Result, SpindleError};
use crate::export::atomic::{ensure_dir, write_bytes};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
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
