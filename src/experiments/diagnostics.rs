//! Test aids for the experiments' failure handling, never set in a shipped experiment.
//!
//! `[diagnostics]` in a comparison (or `[spiking.diagnostics]` in a sweep) makes the spiking
//! runs at chosen σ fail the way a diverging network does: at `engine_runaway_at_s` the run
//! returns the engine's own runaway error ([`SpindleError::EngineRunaway`], its detail saying
//! it was injected). Everything after that is the real path: the point is recorded as failed
//! with the reason, the other points finish. A real runaway depends on the network and its
//! tuning, so a test that needs one at a known point cannot rely on it.

use crate::error::{Result, SpindleError};
use crate::sim::closed_loop::Controller;
use serde::{Deserialize, Serialize};

/// The `[diagnostics]` section (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Diagnostics {
    /// When the spiking engine reports a runaway (s from the start of the run, warm-up
    /// included).
    pub engine_runaway_at_s: f64,
    /// The σ of the runs that get it (each matched to 1e-9 relative); default: every run.
    #[serde(default)]
    pub engine_runaway_sigmas: Option<Vec<f64>>,
}

impl Diagnostics {
    /// Checks the values; `section` names the table in errors (`diagnostics`, …).
    pub fn validate(&self, section: &str) -> Result<()> {
        let t = self.engine_runaway_at_s;
        if !(t.is_finite() && t >= 0.0) {
            return Err(SpindleError::invalid(
                format!("{section}.engine_runaway_at_s"),
                t,
                "must be finite and ≥ 0",
            ));
        }
        for (i, s) in self.engine_runaway_sigmas.iter().flatten().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(SpindleError::invalid(
                    format!("{section}.engine_runaway_sigmas[{i}]"),
                    s,
                    "must be finite and > 0",
                ));
            }
        }
        Ok(())
    }

    /// When a spiking run at `sigma` fails, if it is to (`None`: no diagnostics, or σ not
    /// selected).
    pub fn runaway_at_s(diagnostics: Option<&Self>, sigma: f64) -> Option<f64> {
        let d = diagnostics?;
        let chosen = match &d.engine_runaway_sigmas {
            None => true,
            Some(list) => list
                .iter()
                .any(|s| (s - sigma).abs() <= 1e-9 * s.abs().max(sigma.abs())),
        };
        chosen.then_some(d.engine_runaway_at_s)
    }
}

/// A controller that fails with an engine runaway in the control period holding `at_s`
/// (`None`: never; it is then `inner` unchanged).
pub struct Injected<C> {
    pub inner: C,
    at_s: Option<f64>,
    dt_s: f64,
    k: u64,
}

impl<C> Injected<C> {
    pub fn new(inner: C, at_s: Option<f64>, dt_s: f64) -> Self {
        Injected {
            inner,
            at_s,
            dt_s,
            k: 0,
        }
    }
}

impl<C: Controller> Controller for Injected<C> {
    fn command(&self) -> &[f64] {
        self.inner.command()
    }
    fn estimate(&self) -> &[f64] {
        self.inner.estimate()
    }
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()> {
        // Times are k·dt as in the controllers, so they never drift.
        let (start, end) = (self.k as f64 * self.dt_s, (self.k + 1) as f64 * self.dt_s);
        if let Some(at) = self.at_s.filter(|&at| at < end) {
            return Err(SpindleError::EngineRunaway {
                time_s: at.max(start),
                detail: "injected by diagnostics.engine_runaway_at_s (a test aid)".into(),
            });
        }
        self.k += 1;
        self.inner.update(u_sat, y)
    }
}
