//! Finished sweep points on disk, so an interrupted sweep resumes and shards can be merged.
//!
//! `<run folder>/points/` holds `experiment.toml` (the config that made them) and, per point,
//! `s<σ index>_r<seed index>.toml` (its summary) beside `.npy` (its balance-angle trace). Each
//! file is written atomically, the trace before the summary, so a summary's presence means the
//! point is complete. TOML, unlike JSON, keeps NaN (a fallen run's RMSD).

use super::sweep::RunResult;
use crate::config::ExperimentConfig;
use crate::error::{Result, SpindleError};
use crate::export::atomic::{ensure_dir, write_bytes};
use crate::export::npy::{read_npy_f64, write_npy};
use std::path::{Path, PathBuf};

/// A slice of the sweep: points whose flat index k satisfies k % count == index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };
    /// No point at all: only stored points are used (merging).
    pub const NONE: Shard = Shard { index: 1, count: 1 };

    /// Parses `i/n` (0 ≤ i < n).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || SpindleError::invalid("--shard", text, "expected i/n with 0 <= i < n");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Whether flat point `k` belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// The point folder of one run folder.
pub struct PointStore {
    dir: PathBuf,
}

/// What must agree for stored points to be reused: everything but the name, the description
/// and the output options.
pub fn fingerprint(cfg: &ExperimentConfig) -> Result<String> {
    let mut c = cfg.clone();
    c.name = String::new();
    c.description = String::new();
    c.output = Default::default();
    // The rate points do not depend on the spiking half.
    c.spiking = None;
    toml::to_string(&c).map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))
}

/// The same for the spiking half's points, which also depend on its network (not on which
/// points the section selects, so widening the selection reuses the points already run).
pub fn spiking_fingerprint(cfg: &ExperimentConfig) -> Result<String> {
    let mut c = cfg.clone();
    c.name = String::new();
    c.description = String::new();
    c.output = Default::default();
    if let Some(sp) = c.spiking.as_mut() {
        sp.seeds = 1;
        sp.sigma_stride = 1;
        sp.sigma_max = None;
    }
    toml::to_string(&c).map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))
}

type Fingerprint = fn(&ExperimentConfig) -> Result<String>;

impl PointStore {
    /// Opens (creating) `<run>/points`, refusing points made by a different config.
    pub fn open(run_dir: &Path, cfg: &ExperimentConfig) -> Result<Self> {
        Self::open_in(run_dir, "points", cfg, fingerprint)
    }

    /// Opens (creating) `<run>/points_spiking`, for the spiking half of a sweep.
    pub fn open_spiking(run_dir: &Path, cfg: &ExperimentConfig) -> Result<Self> {
        Self::open_in(run_dir, "points_spiking", cfg, spiking_fingerprint)
    }

    fn open_in(
        run_dir: &Path,
        folder: &str,
        cfg: &ExperimentConfig,
        fingerprint: Fingerprint,
    ) -> Result<Self> {
        let dir = run_dir.join(folder);
        let stamp = dir.join("experiment.toml");
        let mine = fingerprint(cfg)?;
        if stamp.exists() {
            let theirs =
                std::fs::read_to_string(&stamp).map_err(|e| SpindleError::io(&stamp, e))?;
            let theirs_cfg: ExperimentConfig =
                toml::from_str(&theirs).map_err(|e| SpindleError::ConfigParse {
                    path: stamp.display().to_string(),
                    message: e.to_string(),
                })?;
            if fingerprint(&theirs_cfg)? != mine {
                return Err(SpindleError::Usage(format!(
                    "{} holds points of a different experiment config; choose another --out or remove it",
                    dir.display()
                )));
            }
        } else {
            ensure_dir(&dir)?;
            let text = toml::to_string(cfg)
                .map_err(|e| SpindleError::Usage(format!("cannot serialise config: {e}")))?;
            write_bytes(&stamp, text.as_bytes())?;
        }
        Ok(PointStore { dir })
    }

    /// The config the points were made with.
    pub fn config(run_dir: &Path) -> Result<ExperimentConfig> {
        let stamp = run_dir.join("points").join("experiment.toml");
        let text = std::fs::read_to_string(&stamp).map_err(|e| SpindleError::io(&stamp, e))?;
        toml::from_str(&text).map_err(|e| SpindleError::ConfigParse {
            path: stamp.display().to_string(),
            message: e.to_string(),
        })
    }

    fn stem(&self, sigma_index: usize, seed_index: usize) -> PathBuf {
        self.dir.join(format!("s{sigma_index:03}_r{seed_index:03}"))
    }

    /// A stored point, if complete.
    pub fn load(&self, sigma_index: usize, seed_index: usize) -> Result<Option<RunResult>> {
        let stem = self.stem(sigma_index, seed_index);
        let summary = stem.with_extension("toml");
        if !summary.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&summary).map_err(|e| SpindleError::io(&summary, e))?;
        let mut r: RunResult = toml::from_str(&text).map_err(|e| SpindleError::ConfigParse {
            path: summary.display().to_string(),
            message: e.to_string(),
        })?;
        r.theta = read_npy_f64(&stem.with_extension("npy"))?.1;
        Ok(Some(r))
    }

    /// Stores a finished point: trace first, then the summary that marks it complete.
    pub fn save(&self, r: &RunResult) -> Result<()> {
        let stem = self.stem(r.sigma_index, r.seed_index);
        write_npy(
            &stem.with_extension("npy"),
            &[r.theta.len() as u64],
            &r.theta,
        )?;
        let text = toml::to_string(r)
            .map_err(|e| SpindleError::Usage(format!("cannot serialise point: {e}")))?;
        write_bytes(&stem.with_extension("toml"), text.as_bytes())
    }

    /// Copies every complete point of `other` that this store lacks.
    pub fn absorb(&self, other_run_dir: &Path) -> Result<usize> {
        let src = other_run_dir.join("points");
        let mut copied = 0;
        let entries = std::fs::read_dir(&src).map_err(|e| SpindleError::io(&src, e))?;
        for entry in entries {
            let path = entry.map_err(|e| SpindleError::io(&src, e))?.path();
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !(name.starts_with('s') && name.ends_with(".toml")) {
                continue;
            }
            let target = self.dir.join(&name);
            if target.exists() {
                continue;
            }
            let npy = path.with_extension("npy");
            let bytes = std::fs::read(&npy).map_err(|e| SpindleError::io(&npy, e))?;
            write_bytes(&target.with_extension("npy"), &bytes)?;
            let bytes = std::fs::read(&path).map_err(|e| SpindleError::io(&path, e))?;
            write_bytes(&target, &bytes)?;
            copied += 1;
        }
        Ok(copied)
    }
}
