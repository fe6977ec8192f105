//! One error type for the whole crate. Variants carry the names and numbers a user needs to
//! find the offending input without reading the source.

use thiserror::Error;

/// Every failure spindle reports. The binary maps any of these to a non-zero exit code.
#[derive(Debug, Error)]
pub enum SpindleError {
    /// A configuration value is out of range or not finite.
    #[error("invalid parameter `{field}` = {value}: {reason}")]
    InvalidParameter {
        field: String,
        value: String,
        reason: String,
    },

    /// A configuration file could not be parsed (syntax, unknown key, wrong type).
    #[error("cannot parse config {path}: {message}")]
    ConfigParse { path: String, message: String },

    /// A matrix has the wrong shape at an API boundary.
    #[error("matrix `{name}` has shape {rows}x{cols}, expected {expected}")]
    Shape {
        name: String,
        rows: usize,
        cols: usize,
        expected: String,
    },

    /// A matrix contains NaN or infinity.
    #[error("matrix `{name}` is not finite")]
    NotFinite { name: String },

    /// (A, B) has an uncontrollable mode that is not stable.
    #[error("({a}, {b}) is not stabilisable: mode {mode_re:+.6}{mode_im:+.6}i (|z| or Re as appropriate) is unstable and uncontrollable")]
    NotStabilisable {
        a: String,
        b: String,
        mode_re: f64,
        mode_im: f64,
    },

    /// (A, C) has an unobservable mode that is not stable.
    #[error("({a}, {c}) is not detectable: mode {mode_re:+.6}{mode_im:+.6}i is unstable and unobservable")]
    NotDetectable {
        a: String,
        c: String,
        mode_re: f64,
        mode_im: f64,
    },

    /// A Riccati iteration did not converge or its solution failed verification.
    #[error("Riccati equation for `{equation}` failed: {reason}")]
    Riccati { equation: String, reason: String },

    /// A matrix that must be inverted is singular.
    #[error("matrix `{name}` is singular")]
    Singular { name: String },

    /// The continuous equivalent of a discrete map does not exist as a real matrix.
    #[error("matrix `{name}` has no real logarithm: {reason}")]
    NoRealLogarithm { name: String, reason: String },

    /// The ODE integrator could not meet its tolerance.
    #[error("ODE integrator step size fell below {h_min:e} s at t = {time} s")]
    StepSizeTooSmall { time: f64, h_min: f64 },

    /// The spike engine fired more spikes at one instant than its guard allows: the run's
    /// voltages diverged (a property of that run, not of its inputs).
    #[error("engine runaway at t = {} s: {detail}", short_time(.time_s))]
    EngineRunaway { time_s: f64, detail: String },

    /// The event engine's exactness audit found a neuron past threshold that no spike
    /// located: an engine bug, never a property of the run.
    #[error("engine audit failed at t = {} s: {detail}", short_time(.time_s))]
    EngineAudit { time_s: f64, detail: String },

    /// Reading or writing a file failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },

    /// A failure inside a computation, with the inputs that led to it (which config field
    /// and value), so a user can find what to change.
    #[error("{context}: {source}")]
    Context {
        context: String,
        #[source]
        source: Box<SpindleError>,
    },

    /// Anything else that is a usage error (bad CLI combination, unknown plant name).
    #[error("{0}")]
    Usage(String),
}

/// Longest echo of a user's value in an error: enough to recognise it, never megabytes.
const CLIP_CHARS: usize = 120;

/// `text`, cut to [`CLIP_CHARS`] characters with a note of how much was left out.
pub fn clip(text: &str) -> String {
    let n = text.chars().count();
    if n <= CLIP_CHARS {
        return text.to_string();
    }
    let head: String = text.chars().take(CLIP_CHARS).collect();
    format!("{head}… ({} more characters)", n - CLIP_CHARS)
}

/// A time for a message: to the µs, without trailing zeros (4.31, not 4.310000000000001).
fn short_time(t: &f64) -> f64 {
    (t * 1e6).round() / 1e6
}

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, SpindleError>;

impl SpindleError {
    /// Shorthand for an [`SpindleError::InvalidParameter`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> Self {
        SpindleError::InvalidParameter {
            field: clip(&field.into()),
            value: clip(&value.to_string()),
            reason: reason.into(),
        }
    }

    /// The reason, if this is a failure of a simulation itself (the run diverged: an engine
    /// runaway, the integrator's step size collapsing), which the experiments record as that
    /// run's result; `None` for failures of the inputs, the usage or the disk, which must
    /// stop a run. The whole message is the reason, context included.
    pub fn simulation_failure(&self) -> Option<String> {
        match self {
            SpindleError::EngineRunaway { .. } | SpindleError::StepSizeTooSmall { .. } => {
                Some(self.to_string())
            }
            SpindleError::Context { source, .. } => {
                source.simulation_failure().map(|_| self.to_string())
            }
            _ => None,
        }
    }

    /// Wraps an error with the inputs it arose from.
    pub fn context(self, context: impl Into<String>) -> Self {
        SpindleError::Context {
            context: context.into(),
            source: Box::new(self),
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        SpindleError::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}
