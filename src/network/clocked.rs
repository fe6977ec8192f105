//! Clocked simulation of a [`LatentNetwork`], the cross-check of the event-driven mode: a
//! fixed step dt, the exact latent update z ← Φ(dt) z + Ψ(dt) b per step, then at most one
//! spike per step (the eligible neuron furthest above threshold, found by a full scan).
//!
//! A crossing is seen at the end of the step it falls in, so spike times lag by up to dt and
//! the readout error against the event-driven solution is O(dt).

use nalgebra::DVector;
use serde::Serialize;

use super::latent::{check_input, furthest_above_scan, LatentNetwork, LatentState, Propagator};
use crate::error::{Result, SpindleError};
use crate::record::spikes::SpikeRecorder;

/// What the clocked simulation cost so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ClockedStats {
    pub steps: u64,
    pub spikes: u64,
    pub voltage_evals: u64,
}

/// The clocked simulator. Time is kept as a step count, so it does not drift.
#[derive(Debug, Clone)]
pub struct ClockedSim {
    net: LatentNetwork,
    state: LatentState,
    prop: Propagator,
    b: DVector<f64>,
    dt_s: f64,
    step: u64,
    stats: ClockedStats,
    zt: DVector<f64>,
    max_norm: f64,
    min_threshold: f64,
}

impl ClockedSim {
    /// A simulator at t = 0 with state z0, constant input b = 0, step `dt_s`.
    pub fn new(net: LatentNetwork, z0: DVector<f64>, dt_s: f64) -> Result<Self> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(SpindleError::invalid(
                "dt_s",
                dt_s,
                "must be finite and > 0",
            ));
        }
        let state = net.initial_state(z0)?;
        let mut prop = Propagator::new(&net);
        prop.prepare(dt_s);
        let max_norm = net.readout_norms().iter().fold(0.0, |a: f64, &b| a.max(b)) * (1.0 + 1e-12);
        let min_threshold = net
            .thresholds()
            .iter()
            .fold(f64::INFINITY, |a, &b| a.min(b));
        Ok(ClockedSim {
            max_norm,
            min_threshold,
            b: DVector::zeros(net.dim()),
            zt: DVector::zeros(net.readout_rank()),
            net,
            state,
            prop,
            dt_s,
            step: 0,
            stats: ClockedStats::default(),
        })
    }

    /// Sets the constant input b used from now on.
    pub fn set_input(&mut self, b: DVector<f64>) -> Result<()> {
        check_input(&self.net, &b)?;
        self.b = b;
        Ok(())
    }

    /// Silences (or releases) one neuron from the current time on.
    pub fn set_silenced(&mut self, neuron: usize, silenced: bool) -> Result<()> {
        self.state.set_silenced(neuron, silenced)
    }

    /// Replaces the whole silenced mask (length N).
    pub fn set_silenced_mask(&mut self, mask: &[bool]) -> Result<()> {
        self.state.set_silenced_mask(mask)
    }

    pub fn network(&self) -> &LatentNetwork {
        &self.net
    }
    pub fn state(&self) -> &LatentState {
        &self.state
    }
    pub fn t_s(&self) -> f64 {
        self.state.t_s
    }
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    pub fn z(&self) -> &DVector<f64> {
        &self.state.z
    }
    pub fn stats(&self) -> ClockedStats {
        self.stats
    }

    /// Takes every whole step that ends at or before `t_end_s` (to 1e-9 of a step).
    pub fn advance(&mut self, t_end_s: f64, mut rec: Option<&mut SpikeRecorder>) -> Result<()> {
        if !t_end_s.is_finite() || t_end_s < self.state.t_s - 1e-9 * self.dt_s {
            return Err(SpindleError::invalid(
                "t_end_s",
                t_end_s,
                format!("must be finite and ≥ the current time {}", self.state.t_s),
            ));
        }
        let last = (t_end_s / self.dt_s + 1e-9).floor() as u64;
        while self.step < last {
            self.step_once(rec.as_deref_mut());
        }
        Ok(())
    }

    fn step_once(&mut self, rec: Option<&mut SpikeRecorder>) {
        self.prop.advance(&mut self.state.z, &self.b, self.dt_s);
        self.step += 1;
        self.stats.steps += 1;
        self.state.t_s = self.step as f64 * self.dt_s;
        self.zt.gemv_tr(1.0, self.net.basis(), &self.state.z, 0.0);
        // Latent test: V_i ≤ ‖Uᵀa_i‖‖z̃‖ (κρ ≥ 0), so below the smallest threshold nobody
        // can fire and the O(N) scan is skipped.
        if self.zt.norm() * self.max_norm < self.min_threshold {
            return;
        }
        self.stats.voltage_evals += self.net.neurons() as u64;
        if let Some((i, _)) = furthest_above_scan(&self.net, &self.state, &self.zt) {
            self.state.spike(&self.net, i);
            self.stats.spikes += 1;
            if let Some(r) = rec {
                r.record(self.state.t_s, i as u32, self.net.population_of()[i]);
            }
        }
    }
}
