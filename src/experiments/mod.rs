//! Experiments: σ sweeps, comparisons and studies, each a list of independent points run by
//! one harness ([`runner`]) into one kind of run folder ([`run_folder`]); reproducible from
//! the seed at any thread count (every run owns a noise stream derived from the base seed and
//! its seed index, which σ only scales, and results are collected in point order).

pub mod balance;
pub mod diagnostics;
pub mod dispatch;
pub mod fig_stats;
pub mod figures;
pub mod raster;
pub mod report;
pub mod run_folder;
pub mod runner;
pub mod spiking_half;
pub mod sweep;

/// SplitMix64 finaliser: decorrelates seeds derived from nearby integers.
pub fn mix_seed(base: u64, a: u64, b: u64) -> u64 {
    let mut z =
        base ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The LQG design of `spindle synth cip|bdp|sdp` at control period `dt_s` and noise scale
/// σ, with the weights and sensing of the shipped experiment for that plant (Fig. 2 or
/// Fig. 4), plus the plant's own description under `plant`.
pub fn synth_plant(kind: &str, dt_s: f64, sigma: f64) -> crate::Result<serde_json::Value> {
    use crate::config::{ExperimentConfig, SHIPPED_EXPERIMENTS};
    let file = match kind {
        "cip" => "fig2_cip_quick.toml",
        "bdp" => "fig4_bdp.toml",
        "sdp" => "fig4_sdp.toml",
        other => {
            return Err(crate::SpindleError::invalid(
                "plant",
                other,
                "known plants: cip, bdp, sdp",
            ))
        }
    };
    let text = SHIPPED_EXPERIMENTS
        .iter()
        .find(|(name, _)| *name == file)
        .map(|(_, t)| *t)
        .unwrap_or_default();
    let mut cfg = ExperimentConfig::parse(text, file)?;
    cfg.control.dt_s = dt_s;
    cfg.validate()?;
    let setup = sweep::Setup::new(&cfg)?;
    let mut value = setup.design(&cfg, sigma)?.to_json();
    let extra = match &setup.plant {
        crate::plants::AnyPlant::Cip(_) => None,
        crate::plants::AnyPlant::Bdp(p) => Some(crate::plants::bdp::synth_json(p)?),
        crate::plants::AnyPlant::Sdp(p) => Some(crate::plants::sdp::synth_json(p)?),
    };
    if let (Some(obj), Some(extra)) = (value.as_object_mut(), extra) {
        obj.insert("plant".into(), extra);
    }
    Ok(value)
}
pub mod compare;
pub mod scaling;
pub mod silencing;
pub mod study;
