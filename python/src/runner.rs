//! TEMPORARY SHIM — replace with `spindle::experiments::runner::run` once it lands on main.
//!
//! It dispatches a config the way `spindle run` does (study, comparison or balance sweep)
//! through the library functions that exist today. Its limits, which the real runner lifts:
//! the cancel flag is only checked before the run starts (a Ctrl-C waits for the current
//! experiment to finish), and the summary text is a short line rather than the CLI's table.

use spindle::config::{ExperimentConfig, DEFAULT_EXPERIMENT};
use spindle::experiments::{balance, compare, scaling, silencing, study};
use spindle::{Result, SpindleError};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Where the config comes from (the runner's shape).
pub enum Source<'a> {
    Path(&'a Path),
    Text {
        text: &'a str,
        origin: &'a str,
        base_dir: Option<&'a Path>,
    },
    Embedded,
}

/// A finished run (the runner's shape).
pub struct Finished {
    pub folder: PathBuf,
    pub summary_text: String,
    pub complete: bool,
}

fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        if n == 0 {
            return Err(SpindleError::invalid("threads", 0, "must be >= 1"));
        }
        b = b.num_threads(n);
    }
    b.build()
        .map_err(|e| SpindleError::Usage(format!("cannot start thread pool: {e}")))
}

pub fn run(
    source: Source<'_>,
    out: Option<&Path>,
    threads: Option<usize>,
    cancel: Arc<AtomicBool>,
) -> Result<Finished> {
    let (text, origin, base): (String, String, Option<PathBuf>) = match source {
        Source::Path(p) => (
            std::fs::read_to_string(p).map_err(|e| SpindleError::io(p, e))?,
            p.display().to_string(),
            Some(
                p.parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .unwrap_or(Path::new("."))
                    .to_path_buf(),
            ),
        ),
        Source::Text {
            text,
            origin,
            base_dir,
        } => (
            text.to_string(),
            origin.to_string(),
            base_dir.map(Path::to_path_buf),
        ),
        Source::Embedded => (DEFAULT_EXPERIMENT.into(), "embedded default".into(), None),
    };
    let base = base.as_deref();
    let pool = pool(threads)?;
    let folder = |name: &str| {
        out.map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("out").join(name))
    };
    if cancel.load(Ordering::SeqCst) {
        return Err(SpindleError::Usage("run cancelled".into()));
    }
    let quiet = |_: &str| {};
    if let Some(kind) = study::study_kind(&text) {
        return match kind.as_str() {
            "scaling" => {
                let cfg = scaling::parse_scaling(&text, &origin, base)?;
                let dir = folder(&cfg.name);
                let r = pool.install(|| scaling::run_scaling(&cfg, Some(&dir), &quiet))?;
                Ok(Finished {
                    summary_text: scaling::summary_text(&cfg, &r),
                    folder: dir,
                    complete: true,
                })
            }
            "silencing" => {
                let cfg = silencing::parse_silencing(&text, &origin, base)?;
                let dir = folder(&cfg.name);
                let r = pool.install(|| silencing::run_silencing(&cfg, Some(&dir), &quiet))?;
                Ok(Finished {
                    summary_text: silencing::summary_text(&cfg, &r),
                    folder: dir,
                    complete: true,
                })
            }
            other => Err(SpindleError::invalid(
                "study",
                other,
                "known studies: scaling, silencing",
            )),
        };
    }
    if compare::is_comparison_text(&text) {
        let cfg = compare::parse_comparison(&text, &origin, base)?;
        let dir = folder(&cfg.name);
        let rows = pool.install(|| compare::run_comparison(&cfg, Some(&dir)))?;
        return Ok(Finished {
            summary_text: format!("{}: {} spiking-vs-rate runs\n", cfg.name, rows.len()),
            folder: dir,
            complete: true,
        });
    }
    let mut cfg = ExperimentConfig::parse(&text, &origin)?;
    match (base, &cfg.plant.file) {
        (Some(b), Some(f)) if f.is_relative() => cfg.plant.file = Some(b.join(f)),
        (None, Some(_)) => cfg.plant.file = None,
        _ => {}
    }
    let dir = folder(&cfg.name);
    let report = pool.install(|| balance::run(&cfg, Some(&dir), &|| {}))?;
    Ok(Finished {
        summary_text: format!(
            "{}: {} sigmas, first fall at {:?}\n",
            report.experiment,
            report.rows.len(),
            report.first_fall_sigma
        ),
        folder: dir,
        complete: true,
    })
}
