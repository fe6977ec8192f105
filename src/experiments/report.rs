//! What a balance experiment reports: the headline numbers, the per-σ rows and the
//! statistics with their intervals, and the spiking half beside them.

use super::sweep::{RunResult, SigmaRow, SweepOutput};
use serde::Serialize;

/// The headline numbers of a balance run.
#[derive(Clone, Debug, Serialize)]
pub struct BalanceReport {
    pub experiment: String,
    pub plant: String,
    /// Joint checked against its limits (CIP `theta`, bicycle `delta`).
    pub limit_joint: String,
    /// The limit joint's interval (CIP: critical interval; bicycle: ± critical steer angle).
    pub limit_interval_rad: (f64, f64),
    /// Smallest grid σ at which some seed left the limit interval (CIP: the CoG left the AoS).
    /// Depends on the seed count and the duration: see `first_exit` for the statistic.
    pub critical_sigma: Option<f64>,
    /// Mean RMSD about the run mean at the critical σ (deg).
    pub rmsd_deg_at_critical: Option<f64>,
    /// σ of the PSD and trace panels (the paper's "V").
    pub example_sigma: f64,
    pub rmsd_deg_at_example: f64,
    /// Frequency of the PSD maximum above 0.05 Hz at the example σ (Hz).
    pub psd_peak_hz: Option<f64>,
    /// Mean frequency of the PSD, ∫f P df / ∫P df, a standard posturography measure (Hz).
    pub psd_mean_frequency_hz: Option<f64>,
    /// Smallest grid σ at which a run fell (depends on the seed count: see
    /// `first_lost_sigma` and `first_fall_sigma_for_runs`).
    pub first_fall_sigma: Option<f64>,
    /// Statistics with intervals over seeds (module `fig_stats`), as top-level keys.
    #[serde(flatten)]
    pub statistics: super::fig_stats::Statistics,
    pub rows: Vec<SigmaRow>,
    pub wall_s: f64,
    pub started_utc: String,
    /// Points computed by this invocation (the others were resumed from `points/`).
    pub points_computed: usize,
    /// The spiking controller on the same noise (`[spiking]` in the config).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spiking: Option<SpikingHalf>,
    #[serde(skip)]
    pub psd: Option<crate::analysis::psd::Psd>,
    #[serde(skip)]
    pub example_trace: Vec<f64>,
    /// Every run, for the writers.
    #[serde(skip)]
    pub sweep: Option<SweepOutput>,
    /// The spiking half's raster run, for the writers (`raster.json` describes it).
    #[serde(skip)]
    pub spikes: Option<super::raster::RecordedSpikes>,
}

/// The spiking runs of a sweep, summarised like the rate runs.
#[derive(Clone, Debug, Serialize)]
pub struct SpikingHalf {
    pub network: String,
    pub recurrent_neurons: usize,
    /// Rows for the σ that were run (grid order).
    pub rows: Vec<SigmaRow>,
    /// Smallest σ at which a spiking run fell.
    pub first_fall_sigma: Option<f64>,
    /// Largest mean RMSD (deg) at a σ where no spiking run fell or failed.
    pub largest_controlled_rmsd_deg: Option<f64>,
    /// Same-noise example: σ, and the balance-angle traces (rad) of the rate and the spiking
    /// run at that σ with seed 0 (the upright spiking run nearest the rate example σ).
    pub example_sigma: Option<f64>,
    #[serde(skip)]
    pub example_traces: Option<(Vec<f64>, Vec<f64>)>,
    #[serde(skip)]
    pub runs: Vec<RunResult>,
}
