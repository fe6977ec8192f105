//! The compiled spike coding network as a closed-loop [`Controller`].
//!
//! Per control period k: the command u_k is the motor readout at t_k; `update(sat(u_k), y_k)`
//! holds (y_k, sat(u_k)) as the latent input b_k and advances the event-driven (or clocked)
//! simulation to t_{k+1} = (k+1)·dt. Times are products k·dt, so they never drift.
//!
//! Spikes go through a per-period scratch recorder into per-neuron statistics (counts, ISI
//! moments) from `stats_from_s` on, and optionally into a stored raster window.

use nalgebra::DVector;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::clocked::{ClockedSim, ClockedStats};
use super::compile::{CompiledController, LAYER_RECURRENT};
use super::event::{EventOptions, EventSim, EventStats};
use super::spec::SimMode;
use super::Simulator;
use crate::error::{Result, SpindleError};
use crate::record::spikes::SpikeRecorder;
use crate::sim::closed_loop::Controller;

/// The simulator behind the controller.
#[derive(Debug, Clone)]
enum Engine {
    Event(Box<EventSim>),
    Clocked(Box<ClockedSim>),
}

impl Engine {
    fn sim(&self) -> &dyn Simulator {
        match self {
            Engine::Event(s) => s.as_ref(),
            Engine::Clocked(s) => s.as_ref(),
        }
    }
    fn sim_mut(&mut self) -> &mut dyn Simulator {
        match self {
            Engine::Event(s) => s.as_mut(),
            Engine::Clocked(s) => s.as_mut(),
        }
    }
}

/// What the engine cost, whichever mode ran.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub enum EngineStats {
    Event(EventStats),
    Clocked(ClockedStats),
}

/// Silencing a fraction of the recurrent layer from a given time on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Silencing {
    pub at_s: f64,
    /// Fraction of recurrent neurons silenced, in [0, 1].
    pub fraction: f64,
    /// Which neurons (a seeded random subset).
    pub seed: u64,
}

/// Options of a [`SpikingController`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpikingOptions {
    /// Per-neuron statistics count spikes at t ≥ this (e.g. the end of the warm-up).
    pub stats_from_s: f64,
    /// Store every spike with t in [start, end) for a raster.
    pub raster_window_s: Option<(f64, f64)>,
    pub silencing: Option<Silencing>,
}

/// Spike statistics per neuron since `stats_from_s`.
#[derive(Debug, Clone)]
struct NeuronStats {
    count: Vec<u64>,
    last: Vec<f64>,
    isi_n: Vec<u64>,
    isi_sum: Vec<f64>,
    isi_sq: Vec<f64>,
}

/// Spike statistics of one layer.
#[derive(Debug, Clone, Serialize)]
pub struct LayerSpikeStats {
    pub layer: String,
    pub neurons: usize,
    pub spikes: u64,
    /// Mean spikes per neuron per second over the counted time.
    pub rate_hz: f64,
    /// Fraction of the layer's neurons that never fired in the counted time.
    pub silent_fraction: f64,
    /// Mean over neurons with ≥ 3 ISIs of CV = sd/mean of the ISIs (NaN if none).
    pub cv_isi: f64,
}

/// The spiking controller (module docs).
#[derive(Debug, Clone)]
pub struct SpikingController {
    net: CompiledController,
    engine: Engine,
    dt_s: f64,
    k: u64,
    opts: SpikingOptions,
    u: DVector<f64>,
    x_hat: DVector<f64>,
    scratch: SpikeRecorder,
    raster: SpikeRecorder,
    /// Most spikes the raster stores; the first spike beyond it ends the raster there.
    raster_max: usize,
    raster_cut_s: Option<f64>,
    stats: NeuronStats,
    silenced: bool,
}

impl SpikingController {
    /// Starts at t = 0 at the network's operating point (x̂ = x̄, u = ū).
    pub fn new(net: CompiledController, dt_s: f64, opts: SpikingOptions) -> Result<Self> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(SpindleError::invalid(
                "dt_s",
                dt_s,
                "must be finite and > 0",
            ));
        }
        if (net.predictor.dt_s - dt_s).abs() > 1e-12 * dt_s {
            return Err(SpindleError::invalid(
                "dt_s",
                dt_s,
                format!("the network was compiled for {} s", net.predictor.dt_s),
            ));
        }
        if let Some(s) = opts.silencing {
            if !(0.0..=1.0).contains(&s.fraction) || !s.at_s.is_finite() {
                return Err(SpindleError::invalid(
                    "silencing.fraction",
                    s.fraction,
                    "must lie in [0, 1] (and at_s be finite)",
                ));
            }
        }
        let engine = match net.spec.mode {
            SimMode::Event { time_tol_s, audit } => Engine::Event(Box::new(EventSim::new(
                net.network.clone(),
                net.z0.clone(),
                EventOptions {
                    time_tol_s,
                    audit_instants: audit,
                    // Pools get their larger candidate lists from the engine's own rule.
                    ..EventOptions::default()
                },
            )?)),
            SimMode::Clocked { dt_s: h } => {
                let ratio = dt_s / h;
                if (ratio - ratio.round()).abs() > 1e-9 * ratio {
                    return Err(SpindleError::invalid(
                        "simulation.dt_s",
                        h,
                        format!("must divide the control period {dt_s} s"),
                    ));
                }
                Engine::Clocked(Box::new(ClockedSim::new(
                    net.network.clone(),
                    net.z0.clone(),
                    h,
                )?))
            }
        };
        let nn = net.layout.neurons();
        let z = engine.sim().z().clone();
        Ok(SpikingController {
            u: net.command(&z),
            x_hat: net.estimate(&z),
            engine,
            dt_s,
            k: 0,
            opts,
            scratch: SpikeRecorder::new(),
            raster: SpikeRecorder::new(),
            raster_max: usize::MAX,
            raster_cut_s: None,
            stats: NeuronStats {
                count: vec![0; nn],
                last: vec![f64::NAN; nn],
                isi_n: vec![0; nn],
                isi_sum: vec![0.0; nn],
                isi_sq: vec![0.0; nn],
            },
            silenced: false,
            net,
        })
    }

    pub fn compiled(&self) -> &CompiledController {
        &self.net
    }

    /// Current time t_k (s).
    pub fn t_s(&self) -> f64 {
        self.k as f64 * self.dt_s
    }

    /// The full latent state z.
    pub fn z(&self) -> &DVector<f64> {
        self.engine.sim().z()
    }

    /// Silences `fraction` of the recurrent neurons now (a seeded random subset); returns
    /// their global indices.
    pub fn silence_recurrent(&mut self, fraction: f64, seed: u64) -> Result<Vec<usize>> {
        if !(0.0..=1.0).contains(&fraction) {
            return Err(SpindleError::invalid(
                "fraction",
                fraction,
                "must lie in [0, 1]",
            ));
        }
        let lay = self.net.layout;
        let off = lay.layer_offsets()[LAYER_RECURRENT as usize];
        let mut ids: Vec<usize> = (off..off + lay.n_rec).collect();
        ids.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        ids.truncate((fraction * lay.n_rec as f64).round() as usize);
        ids.sort_unstable();
        let mut mask = vec![false; lay.neurons()];
        for &i in &ids {
            mask[i] = true;
        }
        self.engine.sim_mut().set_silenced_mask(&mask)?;
        self.silenced = true;
        Ok(ids)
    }

    /// Spikes so far per layer (afferent, recurrent, motor), whole run.
    pub fn spike_counts(&self) -> [u64; 3] {
        let s = self.engine.sim().state().counts();
        [s[0], s[1], s[2]]
    }

    pub fn engine_stats(&self) -> EngineStats {
        match &self.engine {
            Engine::Event(e) => EngineStats::Event(e.stats()),
            Engine::Clocked(c) => EngineStats::Clocked(c.stats()),
        }
    }

    /// The stored raster window (empty unless requested).
    pub fn raster(&self) -> &SpikeRecorder {
        &self.raster
    }

    /// Bounds the stored raster at `max_spikes`: once a spike would exceed it, the raster
    /// ends at that spike's time (spikes stored at the same instant are dropped too), so it
    /// stays a complete record of [window start, [`SpikingController::raster_cut_s`]).
    pub fn limit_raster(&mut self, max_spikes: usize) {
        self.raster_max = max_spikes;
    }

    /// Where the raster was cut by [`SpikingController::limit_raster`] (None: not cut).
    pub fn raster_cut_s(&self) -> Option<f64> {
        self.raster_cut_s
    }

    /// Per-neuron spike counts since `stats_from_s`.
    pub fn neuron_counts(&self) -> &[u64] {
        &self.stats.count
    }

    /// Per-layer statistics over [stats_from_s, now].
    pub fn layer_stats(&self) -> Vec<LayerSpikeStats> {
        let lay = self.net.layout;
        let span = (self.t_s() - self.opts.stats_from_s).max(0.0);
        let offs = lay.layer_offsets();
        lay.layer_sizes()
            .iter()
            .enumerate()
            .map(|(l, &size)| {
                let r = offs[l]..offs[l] + size;
                let spikes: u64 = self.stats.count[r.clone()].iter().sum();
                let silent = self.stats.count[r.clone()]
                    .iter()
                    .filter(|&&c| c == 0)
                    .count();
                let cvs: Vec<f64> = r
                    .clone()
                    .filter(|&i| self.stats.isi_n[i] >= 3)
                    .map(|i| {
                        let k = self.stats.isi_n[i] as f64;
                        let mean = self.stats.isi_sum[i] / k;
                        let var = (self.stats.isi_sq[i] / k - mean * mean).max(0.0) * k / (k - 1.0);
                        var.sqrt() / mean
                    })
                    .filter(|v| v.is_finite())
                    .collect();
                LayerSpikeStats {
                    layer: super::compile::LAYER_NAMES[l].to_string(),
                    neurons: size,
                    spikes,
                    rate_hz: if span > 0.0 && size > 0 {
                        spikes as f64 / size as f64 / span
                    } else {
                        f64::NAN
                    },
                    silent_fraction: if size > 0 && span > 0.0 {
                        silent as f64 / size as f64
                    } else {
                        f64::NAN
                    },
                    cv_isi: if cvs.is_empty() {
                        f64::NAN
                    } else {
                        cvs.iter().sum::<f64>() / cvs.len() as f64
                    },
                }
            })
            .collect()
    }

    fn absorb_spikes(&mut self) {
        let from = self.opts.stats_from_s;
        let window = self.opts.raster_window_s;
        let st = &mut self.stats;
        for ((&t, &i), &p) in self
            .scratch
            .times_s()
            .iter()
            .zip(self.scratch.neurons())
            .zip(self.scratch.populations())
        {
            if let Some((a, b)) = window {
                if t >= a && t < b && self.raster_cut_s.is_none() {
                    if self.raster.times_s().len() < self.raster_max {
                        self.raster.record(t, i, p);
                    } else {
                        self.raster.truncate_from(t);
                        self.raster_cut_s = Some(t);
                    }
                }
            }
            if t < from {
                continue;
            }
            let i = i as usize;
            st.count[i] += 1;
            let last = st.last[i];
            if last.is_finite() {
                let isi = t - last;
                st.isi_n[i] += 1;
                st.isi_sum[i] += isi;
                st.isi_sq[i] += isi * isi;
            }
            st.last[i] = t;
        }
        self.scratch.clear();
    }
}

impl Controller for SpikingController {
    fn command(&self) -> &[f64] {
        self.u.as_slice()
    }
    fn estimate(&self) -> &[f64] {
        self.x_hat.as_slice()
    }
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()> {
        if let Some(s) = self.opts.silencing {
            if !self.silenced && self.t_s() >= s.at_s - 1e-9 * self.dt_s {
                self.silence_recurrent(s.fraction, s.seed)?;
            }
        }
        let b = self.net.input(u_sat, y, self.engine.sim().z())?;
        self.engine.sim_mut().set_input(b)?;
        let t_next = (self.k + 1) as f64 * self.dt_s;
        self.engine
            .sim_mut()
            .advance(t_next, Some(&mut self.scratch))?;
        self.k += 1;
        self.absorb_spikes();
        let z = self.engine.sim().z();
        self.u = self.net.command(z);
        self.x_hat = self.net.estimate(z);
        Ok(())
    }
}
