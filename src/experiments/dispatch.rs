//! Any experiment config, from a file, text or the embedded default, to its run folder: the
//! library's entry points ([`run`], [`merge`], [`plan`]) over the typed configs of every kind,
//! each run by the one harness in [`super::runner`].

use super::run_folder::read_stamp;
use super::runner::{plan_of, run_with, Outcome, Plan, RunOptions, Shard};
use crate::config::{ConfigText, Files, Kind, Replay};
use crate::error::{Result, SpindleError};
use std::path::{Path, PathBuf};

/// Any experiment config, parsed once into its kind's typed sections.
pub enum AnyConfig {
    Sweep(crate::config::ExperimentConfig),
    Comparison(super::compare::ComparisonConfig),
    Scaling(super::scaling::ScalingConfig),
    Silencing(super::silencing::SilencingConfig),
}

/// Where a config comes from.
pub enum Source<'a> {
    /// A file (read once; its references resolve against its folder).
    Path(&'a Path),
    /// Text in memory (references resolve against `base_dir`; None: shipped files only).
    Text {
        text: &'a str,
        origin: &'a str,
        base_dir: Option<&'a Path>,
    },
    /// The embedded default experiment.
    Embedded,
}

impl AnyConfig {
    /// Reads and parses a config.
    pub fn load(source: Source<'_>) -> Result<Self> {
        let text = match source {
            Source::Path(p) => ConfigText::read(p)?,
            Source::Text {
                text,
                origin,
                base_dir,
            } => ConfigText {
                text: text.to_string(),
                origin: origin.to_string(),
                base_dir: base_dir.map(Path::to_path_buf),
            },
            Source::Embedded => {
                ConfigText::embedded(crate::config::DEFAULT_EXPERIMENT, "embedded default")
            }
        };
        let (kind, table) = text.table()?;
        Self::from_table(
            kind,
            table,
            &text.origin,
            &Files::new(text.base_dir.clone()),
        )
    }

    /// The typed config of a parsed table.
    pub fn from_table(kind: Kind, table: toml::Table, origin: &str, files: &Files) -> Result<Self> {
        Ok(match kind {
            Kind::Sweep => AnyConfig::Sweep(crate::config::ExperimentConfig::from_table(
                table, origin, files,
            )?),
            Kind::Comparison => AnyConfig::Comparison(
                super::compare::ComparisonConfig::from_table(table, origin, files)?,
            ),
            Kind::Scaling => AnyConfig::Scaling(super::study::from_table(table, origin, files)?),
            Kind::Silencing => {
                AnyConfig::Silencing(super::study::from_table(table, origin, files)?)
            }
        })
    }

    /// Rebuilds the config a run folder recorded.
    pub fn from_replay(replay: &Replay, origin: &str) -> Result<Self> {
        let kind = Kind::parse(&replay.kind)?;
        let table: toml::Table = toml::from_str(&replay.config)
            .map_err(|e| crate::config::files::parse_error(origin, e))?;
        Self::from_table(kind, table, origin, &Files::replay(replay.files.clone()))
    }

    pub fn kind(&self) -> Kind {
        match self {
            AnyConfig::Sweep(_) => Kind::Sweep,
            AnyConfig::Comparison(_) => Kind::Comparison,
            AnyConfig::Scaling(_) => Kind::Scaling,
            AnyConfig::Silencing(_) => Kind::Silencing,
        }
    }

    pub fn name(&self) -> &str {
        match self {
            AnyConfig::Sweep(c) => &c.name,
            AnyConfig::Comparison(c) => &c.name,
            AnyConfig::Scaling(c) => &c.name,
            AnyConfig::Silencing(c) => &c.name,
        }
    }

    pub fn description(&self) -> &str {
        match self {
            AnyConfig::Sweep(c) => &c.description,
            AnyConfig::Comparison(c) => &c.description,
            AnyConfig::Scaling(c) => &c.description,
            AnyConfig::Silencing(c) => &c.description,
        }
    }
}

/// A finished run of any kind.
#[derive(Debug)]
pub struct Finished {
    /// The run folder (when one was written).
    pub folder: Option<PathBuf>,
    /// The human-readable summary (the CLI prints it).
    pub summary_text: String,
    /// Whether every point is present (false: a shard, or an incomplete merge).
    pub complete: bool,
    pub missing: Vec<String>,
    /// Points present that failed in simulation (recorded as failed runs; the summary text
    /// ends with a warning naming them).
    pub failed: Vec<super::runner::FailedPoint>,
    pub points_total: usize,
    pub points_computed: usize,
}

/// The folder a run writes to: `out`, or `out/<name>` in the working directory.
pub fn default_out(cfg: &AnyConfig, out: Option<&Path>) -> PathBuf {
    out.map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("out").join(cfg.name()))
}

fn finished<O>(o: Outcome<O>, text: impl FnOnce(&O) -> String) -> Finished {
    // The warning closes the summary, where a reader of the printed output looks last.
    let warning = super::runner::failure_warning(&o.failed, o.points_total);
    Finished {
        summary_text: o.output.as_ref().map(text).unwrap_or_default() + &warning,
        complete: o.output.is_some(),
        folder: o.folder,
        missing: o.missing,
        failed: o.failed,
        points_total: o.points_total,
        points_computed: o.points_computed,
    }
}

/// Runs any config into `out` (module docs).
pub fn run_any(cfg: &AnyConfig, out: Option<&Path>, opts: &RunOptions<'_>) -> Result<Finished> {
    run_any_with(cfg, out, opts, None)
}

fn run_any_with(
    cfg: &AnyConfig,
    out: Option<&Path>,
    opts: &RunOptions<'_>,
    merge: Option<&[PathBuf]>,
) -> Result<Finished> {
    let dir = out.map(|o| o.display().to_string()).unwrap_or_default();
    Ok(match cfg {
        AnyConfig::Sweep(c) => {
            let e = super::balance::Sweep::new(c);
            finished(run_with(&e, out, opts, merge)?, |r| {
                super::balance::summary_text(r, &dir)
            })
        }
        AnyConfig::Comparison(c) => finished(run_with(c, out, opts, merge)?, |r| {
            super::compare::summary_text(c, r, &dir)
        }),
        AnyConfig::Scaling(c) => finished(run_with(c, out, opts, merge)?, |r| {
            super::scaling::summary_text(c, r) + &format!("outputs: {dir}\n")
        }),
        AnyConfig::Silencing(c) => finished(run_with(c, out, opts, merge)?, |r| {
            super::silencing::summary_text(c, r) + &format!("outputs: {dir}\n")
        }),
    })
}

/// Runs a config from `source` into `out` (default `out/<name>`): the library's one entry
/// point, used by the CLI and the Python package.
pub fn run(source: Source<'_>, out: Option<&Path>, opts: &RunOptions<'_>) -> Result<Finished> {
    let cfg = AnyConfig::load(source)?;
    let dir = default_out(&cfg, out);
    run_any(&cfg, Some(&dir), opts)
}

/// Joins the points of shard folders `dirs` into `out` and writes its results; nothing is
/// recomputed. Missing points are an error naming them.
pub fn merge(dirs: &[PathBuf], out: &Path, opts: &RunOptions<'_>) -> Result<Finished> {
    let first = dirs
        .first()
        .ok_or_else(|| SpindleError::Usage("merge needs at least one folder".into()))?;
    let stamp = read_stamp(first)?;
    let cfg = AnyConfig::from_replay(&stamp.config, &first.display().to_string())?;
    let mut o = *opts;
    o.shard = Some(Shard::NONE);
    let done = run_any_with(&cfg, Some(out), &o, Some(dirs))?;
    if !done.complete {
        let shown: Vec<&str> = done.missing.iter().take(20).map(String::as_str).collect();
        return Err(SpindleError::Usage(format!(
            "merge: {} of {} points of {} are in none of the folders (run their shards first): {}{}",
            done.missing.len(),
            done.points_total,
            cfg.name(),
            shown.join(", "),
            if done.missing.len() > shown.len() { ", …" } else { "" }
        )));
    }
    Ok(done)
}

/// The plan `--shard i/shards` follows.
pub fn plan(cfg: &AnyConfig, shards: usize) -> Result<Plan> {
    if shards == 0 || shards > 100_000 {
        return Err(SpindleError::invalid(
            "--shards",
            shards,
            "must lie in 1..=100000",
        ));
    }
    match cfg {
        AnyConfig::Sweep(c) => plan_of(&super::balance::Sweep::new(c), shards),
        AnyConfig::Comparison(c) => plan_of(c, shards),
        AnyConfig::Scaling(c) => plan_of(c, shards),
        AnyConfig::Silencing(c) => plan_of(c, shards),
    }
}
