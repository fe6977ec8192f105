//! Writers for everything a run leaves behind: `.npy` arrays, JSON/CSV tables, figures.
//! All of them go through [`atomic`], so outputs are never half-written.

pub mod atomic;
pub mod figures;
pub mod manifest;
pub mod npy;
pub mod spikes;

use crate::error::{Result, SpindleError};

/// Pretty JSON of any serialisable value; a failure (non-string map keys) is a usage error.
pub fn pretty_json<T: serde::Serialize + ?Sized>(v: &T) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| SpindleError::Usage(e.to_string()))
}
