//! Run folders: the one owner of what `--out DIR` means and the only code that writes there.
//!
//! Contract:
//! - A run folder holds `.spindle/experiment.json` (what made it: the experiment's kind, the
//!   hash of its fully resolved, result-relevant content, that content, and what is needed to
//!   rebuild the config for a merge), `.spindle/lock` (held while a run writes), `points/`
//!   (one file per finished point, each written atomically) and, once complete, the results
//!   with `manifest.json`, which is written last. A folder without `manifest.json` is
//!   incomplete; running the same experiment into it resumes.
//! - [`RunFolder::open`]: absent → created; a run folder of the same identity → resumed; a run
//!   folder of another identity → refused, naming the fields that differ; anything else that
//!   exists and is not empty → refused, untouched. With `force` a run folder of another
//!   identity is cleared of what spindle wrote there (the files its manifest lists,
//!   `points/`, `.spindle/`) and started afresh; files spindle did not write stay, and a
//!   folder that is not a run folder is refused even then.
//! - [`RunFolder::complete`] writes every result into `.spindle/staging/` first; only when all
//!   of them were written is the old manifest removed, the results moved in, and the new
//!   manifest written. A failure while writing leaves the folder's previous state (points
//!   kept, so a rerun resumes).
//! - Temporary files of a killed run (`.NAME.tmp-PID`) are removed on open: the lock
//!   guarantees that no other run writes here.

use crate::error::{Result, SpindleError};
use crate::export::atomic::{ensure_dir, write_bytes};
use crate::export::manifest::{ArrayEntry, Manifest};
use crate::export::npy::write_npy;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

/// Bumped whenever a point's stored form or meaning changes, so old points are not reused
/// (3: points record a simulation failure, comparison points a seed index).
pub const POINT_SCHEMA: u32 = 3;

const MARKER_DIR: &str = ".spindle";
const IDENTITY_FILE: &str = "experiment.json";
const LOCK_FILE: &str = "lock";
const STAGING_DIR: &str = "staging";
const POINTS_DIR: &str = "points";
const MANIFEST: &str = "manifest.json";
const POINT_EXT: &str = "cbor";

/// What an experiment's points depend on: its kind and its fully resolved content (parsed
/// values of every referenced plant and network file, never their paths).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Identity {
    pub kind: String,
    pub content: serde_json::Value,
}

impl Identity {
    pub fn new(kind: &str, content: serde_json::Value) -> Self {
        Identity {
            kind: kind.to_string(),
            content,
        }
    }

    /// SHA-256 of the kind, the point schema and the canonical JSON of the content (object
    /// keys are sorted by serde_json's map), as hex.
    pub fn hash(&self) -> String {
        let text = serde_json::json!({
            "kind": self.kind,
            "schema": POINT_SCHEMA,
            "content": self.content,
        })
        .to_string();
        Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// `.spindle/experiment.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Stamp {
    pub tool: String,
    pub schema: u32,
    pub hash: String,
    pub identity: Identity,
    /// The config as run (its kind's typed sections, TOML), with the texts of the files it
    /// referenced, so `merge` can rebuild it anywhere.
    pub config: crate::config::Replay,
}

/// Names up to `limit` fields where `a` and `b` differ, as `path: a ≠ b`.
pub fn differences(a: &serde_json::Value, b: &serde_json::Value, limit: usize) -> Vec<String> {
    fn walk(a: &serde_json::Value, b: &serde_json::Value, path: &str, out: &mut Vec<String>) {
        use serde_json::Value::{Array, Object};
        match (a, b) {
            (Object(x), Object(y)) => {
                let keys: BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    let null = serde_json::Value::Null;
                    walk(
                        x.get(k).unwrap_or(&null),
                        y.get(k).unwrap_or(&null),
                        &p,
                        out,
                    );
                }
            }
            (Array(x), Array(y)) if x.len() == y.len() => {
                for (i, (u, v)) in x.iter().zip(y).enumerate() {
                    walk(u, v, &format!("{path}[{i}]"), out);
                }
            }
            _ if a != b => out.push(format!(
                "{path}: {} here, {} in the folder",
                crate::error::clip(&b.to_string()),
                crate::error::clip(&a.to_string())
            )),
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(a, b, "", &mut out);
    let more = out.len().saturating_sub(limit);
    out.truncate(limit);
    if more > 0 {
        out.push(format!("… and {more} more"));
    }
    out
}

/// An open run folder, locked for this process until dropped.
pub struct RunFolder {
    dir: PathBuf,
    lock: fs::File,
    stamp: Stamp,
}

/// What `open` found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Opened {
    Created,
    Resumed,
    /// `--force` cleared a run folder of another experiment.
    Replaced,
}

impl RunFolder {
    /// Opens `dir` for the experiment `stamp` describes, by the rules in the module docs.
    pub fn open(dir: &Path, stamp: Stamp, force: bool) -> Result<(Self, Opened)> {
        let marker = dir.join(MARKER_DIR);
        let how = match fs::symlink_metadata(dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Opened::Created,
            Err(e) => return Err(SpindleError::io(dir, e)),
            Ok(m) if !m.is_dir() => {
                return Err(SpindleError::Usage(format!(
                    "--out {} exists and is not a folder; choose another --out",
                    dir.display()
                )))
            }
            Ok(_) if marker.join(IDENTITY_FILE).is_file() => {
                let theirs = read_stamp(dir)?;
                if theirs.hash == stamp.hash {
                    Opened::Resumed
                } else if force {
                    Opened::Replaced
                } else {
                    let diff = differences(&theirs.identity_json(), &stamp.identity_json(), 8);
                    return Err(SpindleError::Usage(format!(
                        "{} holds a run of a different experiment ({}); fields that differ:\n  {}\n\
                         choose another --out, or pass --force to replace what spindle wrote there",
                        dir.display(),
                        theirs.identity.kind,
                        diff.join("\n  ")
                    )));
                }
            }
            Ok(_) => {
                let mut entries = fs::read_dir(dir).map_err(|e| SpindleError::io(dir, e))?;
                if entries.next().is_some() {
                    return Err(SpindleError::Usage(format!(
                        "--out {} exists, is not empty and is not a spindle run folder; \
                         spindle leaves it untouched (choose another --out)",
                        dir.display()
                    )));
                }
                Opened::Created
            }
        };
        ensure_dir(&marker)?;
        let lock = lock(&marker.join(LOCK_FILE))?;
        if how == Opened::Replaced {
            clear_spindle_files(dir)?;
            ensure_dir(&marker)?;
        }
        remove_stale_temps(dir)?;
        let _ = fs::remove_dir_all(marker.join(STAGING_DIR));
        ensure_dir(&dir.join(POINTS_DIR))?;
        if how != Opened::Resumed {
            let text = crate::export::pretty_json(&stamp)?;
            write_bytes(&marker.join(IDENTITY_FILE), text.as_bytes())?;
        }
        Ok((
            RunFolder {
                dir: dir.to_path_buf(),
                lock,
                stamp,
            },
            how,
        ))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn stamp(&self) -> &Stamp {
        &self.stamp
    }

    /// The point store of this folder.
    pub fn points(&self) -> PointStore {
        PointStore {
            dir: self.dir.join(POINTS_DIR),
        }
    }

    /// Whether the folder holds a complete result.
    pub fn is_complete(&self) -> bool {
        self.dir.join(MANIFEST).is_file()
    }

    /// Writes the results through a staging folder (module docs) and the manifest last.
    pub fn complete(
        &self,
        mut manifest: Manifest,
        write: impl FnOnce(&mut Stage) -> Result<()>,
    ) -> Result<()> {
        let staging = self.dir.join(MARKER_DIR).join(STAGING_DIR);
        let _ = fs::remove_dir_all(&staging);
        ensure_dir(&staging)?;
        let mut stage = Stage {
            dir: staging.clone(),
            files: Vec::new(),
            arrays: Vec::new(),
        };
        if let Err(e) = write(&mut stage) {
            let _ = fs::remove_dir_all(&staging);
            return Err(e);
        }
        let manifest_path = self.dir.join(MANIFEST);
        if manifest_path.exists() {
            fs::remove_file(&manifest_path).map_err(|e| SpindleError::io(&manifest_path, e))?;
        }
        let names: Vec<String> = stage
            .files
            .iter()
            .cloned()
            .chain(stage.arrays.iter().map(|a| a.file.clone()))
            .collect();
        for name in &names {
            let target = self.dir.join(name);
            fs::rename(staging.join(name), &target).map_err(|e| SpindleError::io(&target, e))?;
        }
        let _ = fs::remove_dir_all(&staging);
        let mut files = stage.files;
        files.sort();
        files.push(MANIFEST.into());
        manifest.files = files;
        manifest.arrays = stage.arrays;
        manifest.spindle_files = vec![format!("{POINTS_DIR}/"), format!("{MARKER_DIR}/")];
        manifest.write(&manifest_path)
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        let _ = self.lock.unlock();
    }
}

impl Stamp {
    fn identity_json(&self) -> serde_json::Value {
        serde_json::json!({ "kind": self.identity.kind, "schema": self.schema, "content": self.identity.content })
    }
}

/// Reads the stamp of a run folder.
pub fn read_stamp(dir: &Path) -> Result<Stamp> {
    let path = dir.join(MARKER_DIR).join(IDENTITY_FILE);
    let text = fs::read_to_string(&path).map_err(|e| SpindleError::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        SpindleError::Usage(format!(
            "{} is not a spindle run stamp of this version ({e}); \
             the folder was made by another spindle version",
            path.display()
        ))
    })
}

fn lock(path: &Path) -> Result<fs::File> {
    let file = fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(|e| SpindleError::io(path, e))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(fs::TryLockError::WouldBlock) => Err(SpindleError::Usage(format!(
            "{} is in use by another spindle run; wait for it or choose another --out",
            path.parent()
                .and_then(Path::parent)
                .unwrap_or(path)
                .display()
        ))),
        Err(fs::TryLockError::Error(e)) => Err(SpindleError::io(path, e)),
    }
}

/// Whether `name` is a temporary name of [`crate::export::atomic`].
fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

fn remove_stale_temps(dir: &Path) -> Result<()> {
    for folder in [
        dir.to_path_buf(),
        dir.join(POINTS_DIR),
        dir.join(MARKER_DIR),
    ] {
        let Ok(entries) = fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if is_temp_name(&name) && entry.path().is_file() {
                let _ = fs::remove_file(entry.path());
            }
        }
    }
    Ok(())
}

/// Removes what spindle wrote in `dir`: the files its manifest lists, point files, the marker.
fn clear_spindle_files(dir: &Path) -> Result<()> {
    let manifest = dir.join(MANIFEST);
    if let Ok(text) = fs::read_to_string(&manifest) {
        if let Ok(m) = serde_json::from_str::<serde_json::Value>(&text) {
            let listed = ["files", "arrays"]
                .iter()
                .filter_map(|k| m.get(*k)?.as_array().cloned())
                .flatten()
                .filter_map(|v| {
                    v.as_str()
                        .map(str::to_string)
                        .or_else(|| v.get("file")?.as_str().map(str::to_string))
                });
            for name in listed {
                // Only plain names inside the folder: a manifest is data, not an instruction.
                if crate::config::is_plain_file_name(&name) {
                    let _ = fs::remove_file(dir.join(&name));
                }
            }
        }
    }
    let points = dir.join(POINTS_DIR);
    if let Ok(entries) = fs::read_dir(&points) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.ends_with(&format!(".{POINT_EXT}")) || is_temp_name(&name) {
                let _ = fs::remove_file(entry.path());
            }
        }
        let _ = fs::remove_dir(&points);
    }
    let marker = dir.join(MARKER_DIR);
    let _ = fs::remove_file(marker.join(IDENTITY_FILE));
    let _ = fs::remove_dir_all(marker.join(STAGING_DIR));
    Ok(())
}

/// Results being written: every file goes through here so the manifest lists exactly them.
pub struct Stage {
    dir: PathBuf,
    files: Vec<String>,
    arrays: Vec<ArrayEntry>,
}

impl Stage {
    /// Where figure writers put their files (then [`Stage::record`] them).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Notes a file written into [`Stage::dir`] by other code.
    pub fn record(&mut self, name: impl Into<String>) {
        let name = name.into();
        if !self.files.contains(&name) {
            self.files.push(name);
        }
    }

    /// Writes `text` as `name`.
    pub fn text(&mut self, name: &str, text: &str) -> Result<()> {
        write_bytes(&self.dir.join(name), text.as_bytes())?;
        self.record(name);
        Ok(())
    }

    /// Writes `v` as pretty JSON to `name`.
    pub fn json<T: Serialize + ?Sized>(&mut self, name: &str, v: &T) -> Result<()> {
        self.text(name, &crate::export::pretty_json(v)?)
    }

    /// Writes an `<f8` array and lists it in the manifest with its description.
    pub fn array(&mut self, name: &str, shape: &[u64], data: &[f64], what: &str) -> Result<()> {
        write_npy(&self.dir.join(name), shape, data)?;
        self.push_array(name, "<f8", shape, what);
        Ok(())
    }

    /// Writes the standard spike file (`spikes.npz`, [`crate::export::spikes`]).
    pub fn spikes(&mut self, view: &crate::export::spikes::SpikeView) -> Result<()> {
        let name = crate::export::spikes::SPIKES_FILE;
        crate::export::spikes::write_spikes(&self.dir.join(name), view)?;
        self.record(name);
        Ok(())
    }

    /// Lists an array written into [`Stage::dir`] by other code.
    pub fn push_array(&mut self, name: &str, dtype: &'static str, shape: &[u64], what: &str) {
        self.arrays.push(ArrayEntry {
            file: name.into(),
            dtype,
            shape: shape.to_vec(),
            description: what.into(),
        });
    }

    /// Records every file a figure writer produced under `stem` (PNG and SVG).
    pub fn record_figure(&mut self, stem: &str) {
        for ext in ["png", "svg"] {
            let name = format!("{stem}.{ext}");
            if self.dir.join(&name).is_file() {
                self.record(name);
            }
        }
    }
}

/// `points/`: one CBOR file per finished point, named by its key. CBOR keeps every f64 bit
/// (NaN included) and u64 seeds, which TOML and JSON cannot both do.
pub struct PointStore {
    dir: PathBuf,
}

#[derive(Serialize, Deserialize)]
struct PointFile<T> {
    schema: u32,
    key: String,
    point: T,
}

impl PointStore {
    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.{POINT_EXT}"))
    }

    /// The stored point `key`, if present. A file that does not decode, or was stored under
    /// another key, is an error naming it (files are written atomically, so this means it was
    /// changed by hand).
    pub fn load<T: DeserializeOwned>(&self, key: &str) -> Result<Option<T>> {
        let path = self.path(key);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(SpindleError::io(&path, e)),
        };
        let file: PointFile<T> = ciborium::from_reader(bytes.as_slice()).map_err(|e| {
            SpindleError::Usage(format!(
                "stored point {} cannot be read ({e}); remove it to recompute the point",
                path.display()
            ))
        })?;
        if file.schema != POINT_SCHEMA || file.key != key {
            return Err(SpindleError::Usage(format!(
                "stored point {} is not point {key} of schema {POINT_SCHEMA}; remove it to recompute",
                path.display()
            )));
        }
        Ok(Some(file.point))
    }

    /// Stores a finished point atomically.
    pub fn save<T: Serialize>(&self, key: &str, point: &T) -> Result<()> {
        let mut bytes = Vec::new();
        ciborium::into_writer(
            &PointFile {
                schema: POINT_SCHEMA,
                key: key.to_string(),
                point,
            },
            &mut bytes,
        )
        .map_err(|e| SpindleError::Usage(format!("cannot encode point {key}: {e}")))?;
        write_bytes(&self.path(key), &bytes)
    }

    /// Whether point `key` is stored.
    pub fn has(&self, key: &str) -> bool {
        self.path(key).is_file()
    }

    /// Copies point `key` from another folder's store; false if that store lacks it.
    pub fn copy_from(&self, other: &PointStore, key: &str) -> Result<bool> {
        let src = other.path(key);
        match fs::read(&src) {
            Ok(bytes) => {
                write_bytes(&self.path(key), &bytes)?;
                Ok(true)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(SpindleError::io(&src, e)),
        }
    }

    /// The store of an existing run folder, for reading (merging).
    pub fn of(run_dir: &Path) -> PointStore {
        PointStore {
            dir: run_dir.join(POINTS_DIR),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_the_paths() {
        let a = serde_json::json!({"sweep": {"seeds": 4, "seed": 1}, "plant": {"mass_kg": 85.0}});
        let b = serde_json::json!({"sweep": {"seeds": 4, "seed": 2}, "plant": {"mass_kg": 90.0}});
        let d = differences(&a, &b, 8);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(d[0].starts_with("plant.mass_kg: 90.0 here, 85.0 in the folder"));
        assert!(d[1].starts_with("sweep.seed"));
    }
}
