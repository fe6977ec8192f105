//! Reading a config and the files it references, once each.
//!
//! A config file is read into memory exactly once ([`ConfigText::read`], so `/dev/stdin` and
//! process substitution work) and its top-level `kind` names the experiment type; nothing is
//! guessed from the content. References to plant and network files are resolved by a
//! [`Files`]: relative to the config's folder on disk; for the embedded default, only the
//! repository paths of the shipped files (`../plants/cip.toml`, `../networks/default.toml`);
//! and for a merge, from the texts recorded in the run folder ([`Replay`]). Every text read is
//! kept, so a run folder records exactly what its results were made from.

use crate::error::{Result, SpindleError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Largest config or referenced file read (bytes): far above any real one, far below memory.
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// The experiment types, named by a config's top-level `kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// σ sweep of a balance experiment (Fig. 2, Fig. 4), optionally with a spiking half.
    Sweep,
    /// Spiking vs rate controller on the same noise.
    Comparison,
    /// Network-size scaling study.
    Scaling,
    /// Silencing study.
    Silencing,
}

impl Kind {
    pub const ALL: [Kind; 4] = [
        Kind::Sweep,
        Kind::Comparison,
        Kind::Scaling,
        Kind::Silencing,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Sweep => "sweep",
            Kind::Comparison => "comparison",
            Kind::Scaling => "scaling",
            Kind::Silencing => "silencing",
        }
    }

    pub fn parse(text: &str) -> Result<Self> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == text)
            .ok_or_else(|| {
                SpindleError::invalid(
                    "kind",
                    text,
                    "known kinds: sweep, comparison, scaling, silencing",
                )
            })
    }
}

/// A config's text, read once, and where it came from.
#[derive(Clone, Debug)]
pub struct ConfigText {
    pub text: String,
    /// Names the config in errors.
    pub origin: String,
    /// Folder its relative references resolve against (None: embedded, shipped files only).
    pub base_dir: Option<PathBuf>,
}

impl ConfigText {
    /// Reads `path` once (a pipe or `/dev/stdin` included), refusing files over
    /// [`MAX_FILE_BYTES`].
    pub fn read(path: &Path) -> Result<Self> {
        Ok(ConfigText {
            text: read_bounded(path)?,
            origin: path.display().to_string(),
            base_dir: Some(folder_of(path)),
        })
    }

    /// The embedded default experiment.
    pub fn embedded(text: &str, origin: &str) -> Self {
        ConfigText {
            text: text.to_string(),
            origin: origin.to_string(),
            base_dir: None,
        }
    }

    /// Parses the TOML once and splits off `kind`.
    pub fn table(&self) -> Result<(Kind, toml::Table)> {
        let mut table: toml::Table =
            toml::from_str(&self.text).map_err(|e| parse_error(&self.origin, e))?;
        let kind = match table.remove("kind") {
            Some(toml::Value::String(k)) => Kind::parse(&k)?,
            Some(other) => {
                return Err(SpindleError::invalid(
                    "kind",
                    other,
                    "must be a string: sweep, comparison, scaling or silencing",
                ))
            }
            None => {
                return Err(SpindleError::invalid(
                    "kind",
                    "(missing)",
                    "every experiment names its type: kind = \"sweep\" | \"comparison\" | \"scaling\" | \"silencing\"",
                ))
            }
        };
        Ok((kind, table))
    }
}

/// A typed config from its table (strict: unknown keys are errors naming them).
pub fn typed<T: serde::de::DeserializeOwned>(table: toml::Table, origin: &str) -> Result<T> {
    toml::Value::Table(table)
        .try_into()
        .map_err(|e| parse_error(origin, e))
}

/// A parse error, its message cut so a huge offending value is not echoed whole.
pub fn parse_error(origin: &str, e: impl std::fmt::Display) -> SpindleError {
    let message: Vec<String> = e.to_string().lines().map(crate::error::clip).collect();
    SpindleError::ConfigParse {
        path: crate::error::clip(origin),
        message: message.join("\n"),
    }
}

fn read_bounded(path: &Path) -> Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| SpindleError::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| SpindleError::io(path, e))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(SpindleError::invalid(
            path.display().to_string(),
            format!("more than {MAX_FILE_BYTES} bytes"),
            "a config or parameter file this large is not one",
        ));
    }
    String::from_utf8(bytes).map_err(|_| {
        SpindleError::invalid(path.display().to_string(), "(binary)", "is not UTF-8 text")
    })
}

/// The folder of a config file (`.` for a bare file name).
pub fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// What a run folder keeps to rebuild its config anywhere: the kind, the typed config as
/// TOML, and the text of every file it referenced, by the reference as written.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Replay {
    pub kind: String,
    pub config: String,
    pub files: BTreeMap<String, String>,
}

/// Resolves file references (module docs).
pub struct Files {
    base_dir: Option<PathBuf>,
    replay: Option<BTreeMap<String, String>>,
    read: Mutex<BTreeMap<String, String>>,
}

/// The shipped files, by their path relative to `experiments/`.
fn shipped_file(reference: &str) -> Option<&'static str> {
    let name = reference.strip_prefix("../")?;
    if let Some(n) = name
        .strip_prefix("networks/")
        .and_then(|n| n.strip_suffix(".toml"))
    {
        return crate::network::spec::SHIPPED_NETWORKS
            .iter()
            .find(|(k, _)| *k == n)
            .map(|(_, t)| *t);
    }
    match name {
        "plants/cip.toml" => Some(super::CIP_TOML),
        "plants/bdp.toml" => Some(super::BDP_TOML),
        "plants/sdp.toml" => Some(super::SDP_TOML),
        "plants/whipple_benchmark.toml" => Some(super::WHIPPLE_TOML),
        _ => None,
    }
}

impl Files {
    /// References resolve against `base_dir` (None: shipped files only).
    pub fn new(base_dir: Option<PathBuf>) -> Self {
        Files {
            base_dir,
            replay: None,
            read: Mutex::new(BTreeMap::new()),
        }
    }

    /// References resolve to the texts a run folder recorded.
    pub fn replay(files: BTreeMap<String, String>) -> Self {
        Files {
            base_dir: None,
            replay: Some(files),
            read: Mutex::new(BTreeMap::new()),
        }
    }

    /// The text of `reference` (as written in the config's `field`) and a name for errors.
    pub fn read(&self, field: &str, reference: &str) -> Result<(String, String)> {
        let (text, origin) = if let Some(replay) = &self.replay {
            let text = replay.get(reference).ok_or_else(|| {
                SpindleError::invalid(field, reference, "the run folder did not record this file")
            })?;
            (
                text.clone(),
                format!("{reference} (recorded in the run folder)"),
            )
        } else if let Some(base) = &self.base_dir {
            let path = base.join(reference);
            // The error names the field that points at the file, not only the path.
            let text = read_bounded(&path)
                .map_err(|e| SpindleError::invalid(field, reference, e.to_string()))?;
            (text, path.display().to_string())
        } else {
            let text = shipped_file(reference).ok_or_else(|| {
                SpindleError::invalid(
                    field,
                    reference,
                    "an embedded config can only name the shipped files (../plants/NAME.toml, ../networks/NAME.toml)",
                )
            })?;
            (text.to_string(), format!("{reference} (shipped)"))
        };
        if let Ok(mut read) = self.read.lock() {
            read.insert(reference.to_string(), text.clone());
        }
        Ok((text, origin))
    }

    /// Every text read so far, by reference.
    pub fn recorded(&self) -> BTreeMap<String, String> {
        self.read.lock().map(|r| r.clone()).unwrap_or_default()
    }
}

/// Whether `name` is a plain file name: non-empty, no path separators, not `.`/`..`, not
/// hidden, printable, at most 100 characters.
pub fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && name.chars().count() <= 100
        && !name.starts_with('.')
        && !name.contains(['/', '\\', '\0'])
        && !name.chars().any(char::is_control)
}

/// Checks an experiment `name`, which becomes `out/<name>` when `--out` is omitted.
pub fn check_name(name: &str) -> Result<()> {
    if is_plain_file_name(name) {
        Ok(())
    } else {
        Err(SpindleError::invalid(
            "name",
            format!("{name:?}"),
            "must be a plain file name (1-100 characters, no '/', '\\', leading '.' or control characters): it names the default output folder out/<name>",
        ))
    }
}
