//! `manifest.json`: what a run folder holds and how it was made — the resolved config, seed,
//! the experiment's identity hash, crate version, the git commit the binary was built from
//! (recorded at build time, when the build had git), start and end time, wall seconds, every
//! array with its dtype and shape, and every other file spindle wrote, so a reader never has
//! to guess and `--force` knows what it may remove.

use crate::error::{Result, SpindleError};
use crate::export::atomic::write_bytes;
use serde::Serialize;
use std::path::Path;
use std::time::SystemTime;

/// One `.npy` array in a run folder.
#[derive(Clone, Debug, Serialize)]
pub struct ArrayEntry {
    pub file: String,
    /// numpy dtype string (`<f8`, `<u4`, `|u1`).
    pub dtype: &'static str,
    pub shape: Vec<u64>,
    /// What the axes and values are, with units.
    pub description: String,
}

/// The manifest of one run folder.
#[derive(Clone, Debug, Serialize)]
pub struct Manifest {
    pub tool: &'static str,
    pub version: &'static str,
    pub git_commit: Option<&'static str>,
    pub experiment: String,
    /// `sweep`, `comparison`, `scaling` or `silencing`.
    pub kind: String,
    /// SHA-256 of the experiment's resolved content: equal hashes, interchangeable points.
    pub identity_hash: String,
    pub seed: u64,
    pub started_utc: String,
    pub finished_utc: String,
    pub wall_s: f64,
    pub threads: usize,
    /// Points computed by the invocation that completed the folder (the rest were resumed).
    pub points_computed: usize,
    pub points_total: usize,
    pub config: serde_json::Value,
    pub arrays: Vec<ArrayEntry>,
    /// Every other file (tables, figures), by name; `manifest.json` last.
    pub files: Vec<String>,
    /// Folders spindle owns in the run folder (point store, marker).
    pub spindle_files: Vec<String>,
}

/// The commit the binary was built from, when the build could ask git (`build.rs`).
pub const GIT_COMMIT: Option<&str> = option_env!("SPINDLE_GIT_COMMIT");

impl Manifest {
    /// A manifest whose file lists the run folder fills when it completes.
    pub fn new(experiment: &str, kind: &str, seed: u64, config: serde_json::Value) -> Self {
        Manifest {
            tool: "spindle",
            version: env!("CARGO_PKG_VERSION"),
            git_commit: GIT_COMMIT.filter(|c| c.len() == 40),
            experiment: experiment.to_string(),
            kind: kind.to_string(),
            identity_hash: String::new(),
            seed,
            started_utc: utc_now(),
            finished_utc: String::new(),
            wall_s: 0.0,
            threads: rayon::current_num_threads(),
            points_computed: 0,
            points_total: 0,
            config,
            arrays: Vec::new(),
            files: Vec::new(),
            spindle_files: Vec::new(),
        }
    }

    /// Stamps the end time and writes the manifest to `path`.
    pub fn write(mut self, path: &Path) -> Result<()> {
        self.finished_utc = utc_now();
        let text = serde_json::to_string_pretty(&self)
            .map_err(|e| SpindleError::Usage(format!("cannot serialise manifest: {e}")))?;
        write_bytes(path, text.as_bytes())
    }
}

/// Now, as RFC 3339 UTC seconds.
pub fn utc_now() -> String {
    humantime::format_rfc3339_seconds(SystemTime::now()).to_string()
}
