//! The raster of an experiment: one chosen spiking run's spikes, written as the standard
//! spike file `spikes.npz` ([`crate::export::spikes`]) with `raster.json` beside it.
//!
//! Contract, the same for every kind with spiking runs (comparison, sweep with `[spiking]`,
//! scaling, silencing):
//! - `[output] raster = "window" | "all" | "none"` (default `"window"`) and
//!   `raster_window_s` (default 2, ≥ 0) choose the recorded period: `"window"` records from
//!   the end of the warm-up for `raster_window_s`, rounded up to whole control periods and
//!   cut at the end of the run; `"all"` records from the end of the warm-up to the end of the
//!   run; `"none"` (or a window of 0) writes no raster. `raster_window_s` is ignored unless
//!   the mode is `"window"`.
//! - One file per experiment, of one run chosen by the kind's `raster_*` options (nearest
//!   grid point; defaults in each kind's docs): a raster analysis looks at one run in
//!   detail, and one run bounds the file (at most [`MAX_RASTER_SPIKES`] spikes, 13 bytes
//!   each; a run that fires more is cut at the first spike beyond, `t_stop` marks the cut and
//!   `raster.json` says `truncated`).
//! - The raster comes from a point of its own, appended after the experiment's points:
//!   the chosen run rerun with every spike stored, on the same network, noise and silencing,
//!   simulated only to the end of the recorded period. Storing spikes does not touch the
//!   dynamics and a run's prefix does not depend on its length, so these are exactly the
//!   chosen run's spikes, while the run's own point (its statistics, wall time and heap)
//!   stays as it would be without a raster. Its key, `spikes_<run key>_<all | pK>` (K
//!   recorded control periods), names what it holds, so changing the raster options
//!   recomputes that one point and nothing else, and shards and `spindle merge` rebuild the
//!   same bytes from the stored point.
//! - `raster.json` gives the run, the period [`t_start_s`, `t_stop_s`], the spikes per layer
//!   in the file, and `run_spikes_per_layer`: what the controller's own statistics counted
//!   over the same period (from the end of the warm-up to the end of the raster run). The
//!   two agree unless the raster was truncated.
//!
//! [`t_start_s`]: RecordedSpikes::t_start_s
//! [`t_stop_s`]: RecordedSpikes::t_stop_s

use super::run_folder::Stage;
use super::runner::Failure;
use super::sweep::Setup;
use crate::config::MAX_RASTER_SPIKES;
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::export::spikes::{SpikeView, SPIKES_FILE};
use crate::network::compile::{compile_controller, LAYER_NAMES};
use crate::network::controller::{Silencing, SpikingController, SpikingOptions};
use crate::network::spec::NetworkSpec;
use crate::record::spikes::SpikeRecorder;
use crate::record::{Recorder, Sample};
use crate::sim::closed_loop::{run_closed_loop, NoiseSource};
use serde::{Deserialize, Serialize};

/// What `[output] raster` asks for (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RasterMode {
    #[default]
    Window,
    All,
    None,
}

impl RasterMode {
    pub fn name(self) -> &'static str {
        match self {
            RasterMode::Window => "window",
            RasterMode::All => "all",
            RasterMode::None => "none",
        }
    }
}

impl Serialize for RasterMode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

// By hand, so a bad value is named with the field and the choices.
impl<'de> Deserialize<'de> for RasterMode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let text = String::deserialize(d).map_err(|e| {
            serde::de::Error::custom(format!(
                "raster: expected \"window\", \"all\" or \"none\" ({e})"
            ))
        })?;
        match text.as_str() {
            "window" => Ok(RasterMode::Window),
            "all" => Ok(RasterMode::All),
            "none" => Ok(RasterMode::None),
            // The parser adds where: "in `output.raster`".
            other => Err(serde::de::Error::custom(format!(
                "raster = {other:?}: expected \"window\", \"all\" or \"none\""
            ))),
        }
    }
}

/// The default `raster_window_s` (s).
pub fn default_window_s() -> f64 {
    2.0
}

/// Checks `raster_window_s` (`field` names it in the error).
pub fn check_window(field: &str, window_s: f64) -> Result<()> {
    if window_s.is_finite() && window_s >= 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(
            field,
            window_s,
            "must be finite and ≥ 0 (s from the end of the warm-up; 0 records nothing)",
        ))
    }
}

/// The recorded period of a raster run, in control periods after the warm-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RasterPlan {
    pub mode: RasterMode,
    /// Control periods recorded (and simulated) after the warm-up.
    pub periods: usize,
}

impl RasterPlan {
    /// The plan of `mode` and `window_s` for runs of `duration_s` at control period `dt_s`
    /// (None: no raster).
    pub fn new(mode: RasterMode, window_s: f64, duration_s: f64, dt_s: f64) -> Option<Self> {
        // As the closed loop counts its periods.
        let full = (duration_s / dt_s).round() as usize;
        let periods = match mode {
            RasterMode::None => return None,
            RasterMode::All => full,
            // Whole periods, not one more for a window that is a multiple of dt in decimal.
            RasterMode::Window => ((window_s / dt_s - 1e-9).ceil().max(0.0) as usize).min(full),
        };
        (periods > 0).then_some(RasterPlan { mode, periods })
    }

    /// The key of the raster point of the run stored under `run_key`.
    pub fn key(&self, run_key: &str) -> String {
        match self.mode {
            RasterMode::All => format!("spikes_{run_key}_all"),
            _ => format!("spikes_{run_key}_p{}", self.periods),
        }
    }

    /// Simulated seconds of the raster run (for the cost model).
    pub fn sim_s(&self, warmup_s: f64, dt_s: f64) -> f64 {
        warmup_s + self.periods as f64 * dt_s
    }
}

/// A kind's raster: its plan and which run (the kind's point coordinates), or None.
pub type RasterChoice<T> = Option<(RasterPlan, T)>;

/// The spikes of one raster run, as stored in its point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedSpikes {
    /// Key of the point whose run this reruns.
    pub raster_of: String,
    pub mode: RasterMode,
    /// The recorded period [t_start_s, t_stop_s] (s from the start of the run).
    pub t_start_s: f64,
    pub t_stop_s: f64,
    pub fell: bool,
    /// The stored spikes stop early: [`MAX_RASTER_SPIKES`] were reached at `t_stop_s`.
    pub truncated: bool,
    /// Spikes per layer counted by the controller's statistics over the run after the
    /// warm-up (independently of the stored spikes).
    pub run_spikes_per_layer: [u64; 3],
    pub layer_sizes: [usize; 3],
    pub spikes: SpikeRecorder,
    /// The raster run's simulation failed: no spikes, and no file is written.
    #[serde(default)]
    pub failure: Failure,
}

impl RecordedSpikes {
    /// The raster point of a run whose simulation failed.
    pub fn failed(plan: RasterPlan, of: &str, failure: Failure) -> Self {
        RecordedSpikes {
            raster_of: of.to_string(),
            mode: plan.mode,
            t_start_s: f64::NAN,
            t_stop_s: f64::NAN,
            fell: false,
            truncated: false,
            run_spikes_per_layer: [0; 3],
            layer_sizes: [0; 3],
            spikes: SpikeRecorder::new(),
            failure,
        }
    }
}

/// A stored point of a kind with a raster: one of its own points, or the raster point.
/// Untagged, so points stored before rasters existed still decode (the two forms share no
/// required field).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
pub enum WithSpikes<P> {
    Spikes(Box<RecordedSpikes>),
    Point(P),
}

impl<P> WithSpikes<P> {
    /// What the point records of a failure: `own` for a kind's point, the raster point's own.
    pub fn failure<'p>(&'p self, own: impl FnOnce(&'p P) -> &'p Failure) -> &'p Failure {
        match self {
            WithSpikes::Point(p) => own(p),
            WithSpikes::Spikes(s) => &s.failure,
        }
    }
}

/// Splits a kind's points (grid order, the raster point last when `with_raster`) into its
/// own points and the raster.
pub fn split<P>(
    mut points: Vec<WithSpikes<P>>,
    with_raster: bool,
) -> Result<(Vec<P>, Option<RecordedSpikes>)> {
    let spikes = if with_raster {
        match points.pop() {
            Some(WithSpikes::Spikes(s)) if s.failure.failed => None,
            Some(WithSpikes::Spikes(s)) => Some(*s),
            _ => return Err(misplaced()),
        }
    } else {
        None
    };
    let own = points
        .into_iter()
        .map(|p| match p {
            WithSpikes::Point(p) => Ok(p),
            WithSpikes::Spikes(_) => Err(misplaced()),
        })
        .collect::<Result<_>>()?;
    Ok((own, spikes))
}

fn misplaced() -> SpindleError {
    SpindleError::Usage(
        "a stored point holds spikes where a run was expected (or the reverse); \
         the points/ folder was changed by hand: remove it to recompute"
            .into(),
    )
}

/// A closed loop that keeps no trace.
struct NoTrace;

impl Recorder for NoTrace {
    fn record(&mut self, _: &Sample) {}
}

/// Which run a raster reruns: everything that makes its spikes.
pub struct RasterRun<'a> {
    pub setup: &'a Setup,
    pub design: &'a LqgDesign,
    pub spec: &'a NetworkSpec,
    pub noise_seed: u64,
    pub silencing: Option<Silencing>,
    /// Key of the rerun point.
    pub of: &'a str,
}

/// Reruns `run` from the equilibrium, storing every spike after the warm-up, for the
/// periods of `plan` (module docs).
pub fn record(run: &RasterRun, plan: RasterPlan) -> Result<RecordedSpikes> {
    let setup = run.setup;
    let mut ls = setup.loop_spec.clone();
    ls.duration_s = plan.periods as f64 * ls.dt_s;
    let x_bar = run.design.equilibrium(&setup.target)?;
    let net = compile_controller(run.design, ls.dt_s, &setup.target, run.spec)?;
    let layer_sizes = net.layout.layer_sizes();
    let opts = SpikingOptions {
        stats_from_s: ls.warmup_s,
        // Open-ended, so the stored spikes are exactly those the statistics count.
        raster_window_s: Some((ls.warmup_s, f64::INFINITY)),
        silencing: run.silencing,
    };
    let mut ctl = SpikingController::new(net, ls.dt_s, opts)?;
    ctl.limit_raster(MAX_RASTER_SPIKES as usize);
    let mut noise = NoiseSource::new(&run.design.noise, run.noise_seed);
    let out = run_closed_loop(
        &setup.plant,
        run.design,
        &setup.sensing,
        &mut ctl,
        &mut noise,
        &ls,
        x_bar.as_slice(),
        &mut NoTrace,
    )?;
    let stats = ctl.layer_stats();
    let t_stop_s = ctl.raster_cut_s().unwrap_or(ctl.t_s()).max(ls.warmup_s);
    Ok(RecordedSpikes {
        raster_of: run.of.to_string(),
        mode: plan.mode,
        t_start_s: ls.warmup_s,
        t_stop_s,
        fell: out.fell,
        truncated: ctl.raster_cut_s().is_some(),
        run_spikes_per_layer: [stats[0].spikes, stats[1].spikes, stats[2].spikes],
        layer_sizes,
        spikes: ctl.raster().clone(),
        failure: Failure::default(),
    })
}

/// Writes `spikes.npz` of `rec`.
pub fn write_spike_file(stage: &mut Stage, rec: &RecordedSpikes) -> Result<()> {
    stage.spikes(&SpikeView::of_recorder(
        &rec.spikes,
        rec.t_start_s,
        rec.t_stop_s,
        &LAYER_NAMES,
        &rec.layer_sizes,
    ))
}

/// The `raster.json` fields every kind writes (module docs); `window_s` is the requested
/// window, `run` describes the chosen run.
pub fn meta(rec: &RecordedSpikes, window_s: f64, run: serde_json::Value) -> serde_json::Value {
    let counts = rec.spikes.counts();
    let per_layer = |c: &dyn Fn(usize) -> u64| -> serde_json::Map<String, serde_json::Value> {
        LAYER_NAMES
            .iter()
            .enumerate()
            .map(|(l, n)| (n.to_string(), c(l).into()))
            .collect()
    };
    let mut offset = 0;
    let layers: Vec<serde_json::Value> = (0..3)
        .map(|l| {
            let v = serde_json::json!({
                "index": l,
                "name": LAYER_NAMES[l],
                "neurons": rec.layer_sizes[l],
                "first_neuron": offset,
            });
            offset += rec.layer_sizes[l];
            v
        })
        .collect();
    let requested = (rec.mode == RasterMode::Window).then_some(window_s);
    serde_json::json!({
        "file": SPIKES_FILE,
        "run": run,
        "mode": rec.mode.name(),
        "requested_window_s": requested,
        "t_start_s": rec.t_start_s,
        "t_stop_s": rec.t_stop_s,
        "fell": rec.fell,
        "truncated": rec.truncated,
        "spikes": rec.spikes.total(),
        "spikes_per_layer": per_layer(&|l| counts.get(l).copied().unwrap_or(0)),
        "run_spikes_per_layer": per_layer(&|l| rec.run_spikes_per_layer[l]),
        "layers": layers,
    })
}

/// Writes `spikes.npz` and `raster.json` of `rec`.
pub fn write(
    stage: &mut Stage,
    rec: &RecordedSpikes,
    window_s: f64,
    run: serde_json::Value,
) -> Result<()> {
    write_spike_file(stage, rec)?;
    stage.json("raster.json", &meta(rec, window_s, run))
}

/// The index of `options` nearest `want` on a log scale (σ, N).
pub fn nearest_log(options: &[f64], want: f64) -> usize {
    crate::analysis::stats::nearest_by(options, |v| v.max(f64::MIN_POSITIVE).ln(), want.ln())
}
