//! Measures computed from recorded runs: RMSD, time outside limits, spectra, spike statistics.

pub mod fit;
pub mod intervals;
pub mod psd;
pub mod stats;
