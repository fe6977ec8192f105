//! Silencing study: a fraction of the recurrent layer is silenced at a chosen moment, several
//! seeds per fraction, on the same noise as the rate reference. Per fraction: whether the
//! body stays upright, the RMSD and the θ difference to the rate run after the silencing,
//! and how the surviving neurons' rates change (their mean rate before vs after).
//!
//! Within a seed every fraction uses the same network, the same noise, and nested silenced
//! sets (the neurons silenced at 10 % are among those silenced at 20 %), so the fractions
//! differ in one thing only.
//!
//! Config (`experiments/silencing_cip.toml`, `version = 1`, strict):
//!
//! ```toml
//! version = 1
//! study = "silencing"
//! name = "silencing_cip"
//! network = "../networks/default.toml"
//! neurons = 1000            # recurrent size (overrides the spec's)
//! sigma = 1e-2
//! seed = 1
//! seeds = 4
//! fractions = [0.0, 0.5, 0.95]
//! at_s = 20.0               # from the start of the run, warm-up included; > warm-up
//! [plant] / [control] / [sim]   # as in a comparison
//! [output]
//! raster = "window"          # or "all" or "none" (super::raster)
//! raster_window_s = 2.0
//! raster_fraction = 0.5      # the raster run: nearest fraction (default: nearest 0.5)
//! raster_seed = 0            # seed index (default 0)
//! ```
//!
//! The raster (`spikes.npz`, `raster.json`) is of one (fraction, seed) run, recorded by a
//! point of its own ([`super::raster`]) with the same silenced set at the same instant. The
//! default window (2 s after the warm-up) usually ends before `at_s`; `raster = "all"` shows
//! the silencing.

use super::compare::ComparisonConfig;
use super::mix_seed;
use super::raster::{RasterChoice, RasterMode, RasterPlan, RasterRun, RecordedSpikes, WithSpikes};
use super::run_folder::Stage;
use super::runner::{Experiment, Failure, PointSpec};
use super::study::{
    load_study, parse_study, resolved, run_study, study_experiment, study_identity, write_array,
    write_tally, Shared, Study, StudyPrep,
};
use super::sweep::Setup;
use crate::analysis::stats;
use crate::config::{replay_of, ControlSection, Kind, PlantSection, Replay, SimSection};
use crate::control::lqg::LqgDesign;
use crate::error::{Result, SpindleError};
use crate::export::figures::{save, Figure, Legend, Panel, Series, Style};
use crate::network::compile::{compile_controller, LAYER_RECURRENT};
use crate::network::controller::{Silencing, SpikingController, SpikingOptions};
use crate::network::spec::NetworkSpec;
use crate::plants::Plant;
use crate::record::TraceRecorder;
use crate::sim::closed_loop::{
    run_closed_loop, Controller, LoopOutcome, NoiseSource, RateController,
};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The silencing config format this build reads.
pub const SILENCING_VERSION: u32 = 1;

/// A silencing study config.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SilencingConfig {
    pub version: u32,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub network: String,
    /// Recurrent size (overrides the spec's).
    pub neurons: i64,
    pub sigma: f64,
    /// Seed index j: noise mix_seed(seed, 0, j), decoders mix_seed(spec seed, 1, j),
    /// silenced subset mix_seed(seed, 2, j).
    pub seed: u64,
    pub seeds: i64,
    /// Fractions of the recurrent layer silenced, each in [0, 1].
    pub fractions: Vec<f64>,
    /// When the neurons are silenced (s from the start, warm-up included).
    pub at_s: f64,
    pub plant: PlantSection,
    pub control: ControlSection,
    pub sim: SimSection,
    #[serde(default)]
    pub output: SilencingOutputSection,
    #[serde(skip)]
    pub base: Option<ComparisonConfig>,
}

/// What to write.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SilencingOutputSection {
    #[serde(default)]
    pub no_figures: bool,
    /// "window" (default), "all" or "none" ([`super::raster`]).
    #[serde(default)]
    pub raster: RasterMode,
    #[serde(default = "super::raster::default_window_s")]
    pub raster_window_s: f64,
    /// Fraction of the raster run (nearest of `fractions`; default: nearest 0.5).
    #[serde(default)]
    pub raster_fraction: Option<f64>,
    /// Seed index of the raster run (default 0).
    #[serde(default)]
    pub raster_seed: Option<i64>,
}

impl Default for SilencingOutputSection {
    fn default() -> Self {
        SilencingOutputSection {
            no_figures: false,
            raster: RasterMode::default(),
            raster_window_s: super::raster::default_window_s(),
            raster_fraction: None,
            raster_seed: None,
        }
    }
}

/// Parses and validates silencing TOML; paths resolve against `base_dir`.
pub fn parse_silencing(
    text: &str,
    origin: &str,
    base_dir: Option<&Path>,
) -> Result<SilencingConfig> {
    parse_study(text, origin, base_dir)
}

/// Reads a silencing config file.
pub fn load_silencing(path: &Path) -> Result<SilencingConfig> {
    load_study(path)
}

impl Study for SilencingConfig {
    const KIND: Kind = Kind::Silencing;
    const VERSION: u32 = SILENCING_VERSION;
    fn shared(&self) -> Shared<'_> {
        Shared {
            version: self.version,
            name: &self.name,
            description: &self.description,
            network: &self.network,
            sigma: self.sigma,
            seed: self.seed,
            plant: &self.plant,
            control: &self.control,
            sim: &self.sim,
        }
    }
    fn set_base(&mut self, base: ComparisonConfig) {
        self.base = Some(base);
    }
    fn validate(&self) -> Result<()> {
        SilencingConfig::validate(self)
    }
}

impl SilencingConfig {
    /// Checks what serde cannot.
    pub fn validate(&self) -> Result<()> {
        if self.neurons < 1 || self.neurons > (1 << 28) {
            return Err(SpindleError::invalid(
                "neurons",
                self.neurons,
                "must be a whole number ≥ 1",
            ));
        }
        if self.seeds < 1 || self.seeds > 10_000 {
            return Err(SpindleError::invalid(
                "seeds",
                self.seeds,
                "must be a whole number in [1, 10000]",
            ));
        }
        if self.fractions.is_empty() {
            return Err(SpindleError::invalid(
                "fractions",
                "[]",
                "need at least one fraction",
            ));
        }
        for (i, f) in self.fractions.iter().enumerate() {
            if !(0.0..=1.0).contains(f) {
                return Err(SpindleError::invalid(
                    format!("fractions[{i}]"),
                    f,
                    "must lie in [0, 1]",
                ));
            }
        }
        let (w, d) = (self.sim.warmup_s, self.sim.duration_s);
        if !(self.at_s.is_finite() && self.at_s > w && self.at_s < w + d) {
            return Err(SpindleError::invalid(
                "at_s",
                self.at_s,
                format!(
                    "must lie strictly inside the recorded span ({w} s, {} s), so rates before and after exist",
                    w + d
                ),
            ));
        }
        self.spec_for(0)?.validate()?;
        self.raster_choice().map(|_| ())
    }

    /// The raster's plan and (fraction index, seed index), or None (module docs).
    pub fn raster_choice(&self) -> Result<RasterChoice<(usize, usize)>> {
        let o = &self.output;
        super::raster::check_window("output.raster_window_s", o.raster_window_s)?;
        let want = o.raster_fraction.unwrap_or(0.5);
        if !(0.0..=1.0).contains(&want) {
            return Err(SpindleError::invalid(
                "output.raster_fraction",
                want,
                "must lie in [0, 1]",
            ));
        }
        let f = stats::nearest_by(&self.fractions, |v| *v, want);
        let j = o.raster_seed.unwrap_or(0);
        if j < 0 || j >= self.seeds {
            return Err(SpindleError::invalid(
                "output.raster_seed",
                j,
                format!("the study runs seed indices 0..{} (seeds)", self.seeds),
            ));
        }
        Ok(RasterPlan::new(
            o.raster,
            o.raster_window_s,
            self.sim.duration_s,
            self.control.dt_s,
        )
        .map(|plan| (plan, (f, j as usize))))
    }

    /// The balance-experiment view of the shared sections (plant file and network as
    /// resolved at parse time; control and sim as they are now, so edits after parsing count).
    pub fn experiment(&self) -> Result<crate::config::ExperimentConfig> {
        study_experiment(self.base()?, &self.control, &self.sim)
    }

    fn base(&self) -> Result<&ComparisonConfig> {
        resolved(&self.base, "silencing")
    }

    /// The network of seed index `j`.
    pub fn spec_for(&self, j: usize) -> Result<NetworkSpec> {
        let mut spec = self.base()?.spec()?.clone();
        spec.set_recurrent_neurons(self.neurons as usize);
        spec.seed = mix_seed(spec.seed, 1, j as u64);
        Ok(spec)
    }

    /// What the points depend on (see [`study_identity`]): the fits' ranges, the output
    /// options, the name and the description are left out.
    pub fn identity(&self) -> Result<serde_json::Value> {
        study_identity(self, self.base()?, |c| {
            c.output = SilencingOutputSection::default();
        })
    }
}

fn point_key((f, j): (usize, usize)) -> String {
    format!("f{f:02}_s{j:03}")
}

/// One (fraction, seed) run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SilencingPoint {
    pub fraction_index: usize,
    pub fraction: f64,
    pub seed_index: usize,
    /// Noise seed (decimal text).
    pub seed: String,
    pub silenced_neurons: usize,
    pub fell_rate: bool,
    pub fell_spiking: bool,
    /// Fall time of the spiking run (s from the start; NaN if it stayed up).
    pub fall_time_s: f64,
    /// θ RMSD about its mean over the whole record, and after the silencing (deg).
    pub rmsd_deg_spiking: f64,
    pub rmsd_deg_rate: f64,
    pub rmsd_after_deg_spiking: f64,
    pub rmsd_after_deg_rate: f64,
    /// RMS θ difference to the rate run before and after the silencing (deg).
    pub theta_diff_before_deg: f64,
    pub theta_diff_after_deg: f64,
    /// Mean spikes per neuron per second of the surviving recurrent neurons before
    /// (warm-up end → at_s) and after (at_s → end of run or fall).
    pub survivor_rate_before_hz: f64,
    pub survivor_rate_after_hz: f64,
    /// Recurrent population rate (spikes per second of the whole layer) before and after.
    pub population_rate_before_hz: f64,
    pub population_rate_after_hz: f64,
    /// Per-layer rates before/after (spikes per neuron per second, all neurons of the layer).
    pub afferent_rate_before_hz: f64,
    pub afferent_rate_after_hz: f64,
    pub motor_rate_before_hz: f64,
    pub motor_rate_after_hz: f64,
    /// Whether a simulation failed (then every metric is NaN).
    #[serde(flatten)]
    pub failure: Failure,
}

impl SilencingPoint {
    /// The (fraction, seed) point whose simulation failed: NaN metrics and the reason.
    fn failed(
        cfg: &SilencingConfig,
        fraction_index: usize,
        seed_index: usize,
        failure: Failure,
    ) -> Self {
        let nan = f64::NAN;
        SilencingPoint {
            fraction_index,
            fraction: cfg.fractions[fraction_index],
            seed_index,
            seed: mix_seed(cfg.seed, 0, seed_index as u64).to_string(),
            silenced_neurons: 0,
            fell_rate: false,
            fell_spiking: false,
            fall_time_s: nan,
            rmsd_deg_spiking: nan,
            rmsd_deg_rate: nan,
            rmsd_after_deg_spiking: nan,
            rmsd_after_deg_rate: nan,
            theta_diff_before_deg: nan,
            theta_diff_after_deg: nan,
            survivor_rate_before_hz: nan,
            survivor_rate_after_hz: nan,
            population_rate_before_hz: nan,
            population_rate_after_hz: nan,
            afferent_rate_before_hz: nan,
            afferent_rate_after_hz: nan,
            motor_rate_before_hz: nan,
            motor_rate_after_hz: nan,
            failure,
        }
    }
}

/// The spiking controller with a snapshot of its spike counts at the silencing moment.
struct Probe {
    ctl: SpikingController,
    at_s: f64,
    fraction: f64,
    silence_seed: u64,
    dt_s: f64,
    before: Option<Vec<u64>>,
    silenced: Vec<usize>,
}

impl Controller for Probe {
    fn command(&self) -> &[f64] {
        self.ctl.command()
    }
    fn estimate(&self) -> &[f64] {
        self.ctl.estimate()
    }
    fn update(&mut self, u_sat: &[f64], y: &[f64]) -> Result<()> {
        // The same instant rule as the controller's own silencing option.
        if self.before.is_none() && self.ctl.t_s() >= self.at_s - 1e-9 * self.dt_s {
            self.before = Some(self.ctl.neuron_counts().to_vec());
            self.silenced = self
                .ctl
                .silence_recurrent(self.fraction, self.silence_seed)?;
        }
        self.ctl.update(u_sat, y)
    }
}

/// One closed loop of `ctl` from the equilibrium on the noise of `seed`: its θ trace and outcome.
fn balance_run(
    setup: &Setup,
    design: &LqgDesign,
    ctl: &mut impl Controller,
    seed: u64,
) -> Result<(Vec<f64>, LoopOutcome)> {
    let x_bar = design.equilibrium(&setup.target)?;
    let n = setup.lin.a.nrows();
    let mut rec = TraceRecorder::new(n, setup.plant.inputs(), setup.sensing.nrows());
    let mut noise = NoiseSource::new(&design.noise, seed);
    let out = run_closed_loop(
        &setup.plant,
        design,
        &setup.sensing,
        ctl,
        &mut noise,
        &setup.loop_spec,
        x_bar.as_slice(),
        &mut rec,
    )?;
    Ok((rec.balance_angle, out))
}

/// The rate reference's θ trace for seed index `j`.
fn rate_trace(setup: &Setup, design: &LqgDesign, seed: u64) -> Result<(Vec<f64>, bool)> {
    let x_bar = design.equilibrium(&setup.target)?;
    let mut rate = RateController::new(design, &setup.target, &x_bar);
    let (theta, out) = balance_run(setup, design, &mut rate, seed)?;
    Ok((theta, out.fell))
}

/// Runs one silenced spiking closed loop (and its rate reference) and summarises it.
pub fn silencing_point(
    cfg: &SilencingConfig,
    setup: &Setup,
    design: &LqgDesign,
    fraction_index: usize,
    seed_index: usize,
) -> Result<(SilencingPoint, Vec<f64>)> {
    let ls = &setup.loop_spec;
    let fraction = cfg.fractions[fraction_index];
    let seed = mix_seed(cfg.seed, 0, seed_index as u64);
    let (theta_rate, fell_rate) = rate_trace(setup, design, seed)?;
    let spec = cfg.spec_for(seed_index)?;
    let net = compile_controller(design, ls.dt_s, &setup.target, &spec)?;
    let layout = net.layout;
    let mut probe = Probe {
        ctl: SpikingController::new(
            net,
            ls.dt_s,
            SpikingOptions {
                stats_from_s: ls.warmup_s,
                raster_window_s: None,
                silencing: None,
            },
        )?,
        at_s: cfg.at_s,
        fraction,
        silence_seed: mix_seed(cfg.seed, 2, seed_index as u64),
        dt_s: ls.dt_s,
        before: None,
        silenced: Vec::new(),
    };
    let (theta, out) = balance_run(setup, design, &mut probe, seed)?;
    let t_end = probe.ctl.t_s();
    let split = ((cfg.at_s - ls.warmup_s) / ls.dt_s).round() as usize;
    let after = |v: &[f64]| -> Vec<f64> { v.get(split..).map(<[f64]>::to_vec).unwrap_or_default() };
    let nan_empty = |v: &[f64], f: fn(&[f64]) -> f64| if v.is_empty() { f64::NAN } else { f(v) };
    let common = theta.len().min(theta_rate.len());
    let diff = |a: usize, b: usize| -> f64 {
        if b <= a {
            f64::NAN
        } else {
            stats::rms_difference(&theta[a..b], &theta_rate[a..b]).to_degrees()
        }
    };
    let (sa, sr) = (after(&theta), after(&theta_rate));

    // Rates before and after, from the snapshot (a run that fell before at_s has none).
    let counts = probe.ctl.neuron_counts().to_vec();
    let before = probe.before.clone().unwrap_or_else(|| counts.clone());
    let span_before = cfg.at_s - ls.warmup_s;
    let span_after = t_end - cfg.at_s;
    let offs = layout.layer_offsets();
    let sizes = layout.layer_sizes();
    let mut silenced_mask = vec![false; counts.len()];
    for &i in &probe.silenced {
        silenced_mask[i] = true;
    }
    let rec_range = offs[LAYER_RECURRENT as usize]..offs[LAYER_RECURRENT as usize] + sizes[1];
    let survivors: Vec<usize> = rec_range.clone().filter(|&i| !silenced_mask[i]).collect();
    let per_neuron = |ids: &[usize], c: &dyn Fn(usize) -> u64, span: f64| -> f64 {
        if ids.is_empty() || span <= 0.0 {
            f64::NAN
        } else {
            ids.iter().map(|&i| c(i)).sum::<u64>() as f64 / ids.len() as f64 / span
        }
    };
    let c_before = |i: usize| before[i];
    let c_after = |i: usize| counts[i] - before[i];
    let layer = |l: usize| -> Vec<usize> { (offs[l]..offs[l] + sizes[l]).collect() };
    let all_rec: Vec<usize> = rec_range.collect();
    let span_after_ok = if probe.before.is_some() {
        span_after
    } else {
        0.0
    };
    let point = SilencingPoint {
        fraction_index,
        fraction,
        seed_index,
        seed: seed.to_string(),
        silenced_neurons: probe.silenced.len(),
        fell_rate,
        fell_spiking: out.fell,
        fall_time_s: out.fall_time_s.unwrap_or(f64::NAN),
        rmsd_deg_spiking: nan_empty(&theta, stats::rmsd_about_mean).to_degrees(),
        rmsd_deg_rate: nan_empty(&theta_rate, stats::rmsd_about_mean).to_degrees(),
        rmsd_after_deg_spiking: nan_empty(&sa, stats::rmsd_about_mean).to_degrees(),
        rmsd_after_deg_rate: nan_empty(&sr, stats::rmsd_about_mean).to_degrees(),
        theta_diff_before_deg: diff(0, split.min(common)),
        theta_diff_after_deg: diff(split, common),
        survivor_rate_before_hz: per_neuron(&survivors, &c_before, span_before),
        survivor_rate_after_hz: per_neuron(&survivors, &c_after, span_after_ok),
        population_rate_before_hz: per_neuron(&all_rec, &c_before, span_before)
            * all_rec.len() as f64,
        population_rate_after_hz: per_neuron(&all_rec, &c_after, span_after_ok)
            * all_rec.len() as f64,
        afferent_rate_before_hz: per_neuron(&layer(0), &c_before, span_before),
        afferent_rate_after_hz: per_neuron(&layer(0), &c_after, span_after_ok),
        motor_rate_before_hz: per_neuron(&layer(2), &c_before, span_before),
        motor_rate_after_hz: per_neuron(&layer(2), &c_after, span_after_ok),
        failure: Failure::default(),
    };
    Ok((point, theta))
}

/// One row per fraction: over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SilencingRow {
    pub fraction: f64,
    pub runs: usize,
    pub fell_fraction: f64,
    pub fell_rate_fraction: f64,
    /// Fraction of the runs whose simulation failed (in no mean, and no fraction with one
    /// counts as upright).
    pub failed_fraction: f64,
    /// Means over the upright runs (NaN if all fell).
    pub rmsd_after_deg_spiking: f64,
    pub rmsd_after_deg_spiking_sd: f64,
    pub rmsd_after_deg_rate: f64,
    pub theta_diff_after_deg: f64,
    pub theta_diff_after_deg_sd: f64,
    /// Means over all runs with a rate after the silencing.
    pub survivor_rate_before_hz: f64,
    pub survivor_rate_after_hz: f64,
    /// Mean over seeds of survivor rate after / before.
    pub survivor_rate_ratio: f64,
    pub survivor_rate_ratio_sd: f64,
    pub population_rate_before_hz: f64,
    pub population_rate_after_hz: f64,
    pub afferent_rate_after_hz: f64,
    pub motor_rate_after_hz: f64,
}

/// The study's results.
pub struct SilencingOutput {
    /// The raster point's spikes (None: no raster).
    pub spikes: Option<RecordedSpikes>,
    pub points: Vec<SilencingPoint>,
    pub rows: Vec<SilencingRow>,
    /// Largest fraction at which every seed stayed upright (None if even the smallest fell).
    pub largest_upright_fraction: Option<f64>,
    /// Smallest fraction at which some seed fell.
    pub first_fall_fraction: Option<f64>,
    pub computed: usize,
    pub wall_s: f64,
}

fn mean_finite(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (stats::mean(&v), stats::sample_sd(&v))
    }
}

fn summarise(cfg: &SilencingConfig, points: &[SilencingPoint]) -> Vec<SilencingRow> {
    (0..cfg.fractions.len())
        .map(|f| {
            let here: Vec<&SilencingPoint> =
                points.iter().filter(|p| p.fraction_index == f).collect();
            let up: Vec<&SilencingPoint> = here
                .iter()
                .copied()
                .filter(|p| !p.fell_spiking && !p.fell_rate && !p.failure.failed)
                .collect();
            let k = here.len().max(1) as f64;
            let m = |rs: &[&SilencingPoint], g: fn(&SilencingPoint) -> f64| {
                mean_finite(rs.iter().map(|p| g(p)))
            };
            SilencingRow {
                fraction: cfg.fractions[f],
                runs: here.len(),
                fell_fraction: here.iter().filter(|p| p.fell_spiking).count() as f64 / k,
                fell_rate_fraction: here.iter().filter(|p| p.fell_rate).count() as f64 / k,
                failed_fraction: here.iter().filter(|p| p.failure.failed).count() as f64 / k,
                rmsd_after_deg_spiking: m(&up, |p| p.rmsd_after_deg_spiking).0,
                rmsd_after_deg_spiking_sd: m(&up, |p| p.rmsd_after_deg_spiking).1,
                rmsd_after_deg_rate: m(&up, |p| p.rmsd_after_deg_rate).0,
                theta_diff_after_deg: m(&up, |p| p.theta_diff_after_deg).0,
                theta_diff_after_deg_sd: m(&up, |p| p.theta_diff_after_deg).1,
                survivor_rate_before_hz: m(&here, |p| p.survivor_rate_before_hz).0,
                survivor_rate_after_hz: m(&here, |p| p.survivor_rate_after_hz).0,
                survivor_rate_ratio: m(&here, |p| {
                    p.survivor_rate_after_hz / p.survivor_rate_before_hz
                })
                .0,
                survivor_rate_ratio_sd: m(&here, |p| {
                    p.survivor_rate_after_hz / p.survivor_rate_before_hz
                })
                .1,
                population_rate_before_hz: m(&here, |p| p.population_rate_before_hz).0,
                population_rate_after_hz: m(&here, |p| p.population_rate_after_hz).0,
                afferent_rate_after_hz: m(&here, |p| p.afferent_rate_after_hz).0,
                motor_rate_after_hz: m(&here, |p| p.motor_rate_after_hz).0,
            }
        })
        .collect()
}

impl SilencingConfig {
    /// Every (fraction index, seed index) point, fraction major.
    pub fn points(&self) -> Vec<(usize, usize)> {
        (0..self.fractions.len())
            .flat_map(|f| (0..self.seeds as usize).map(move |j| (f, j)))
            .collect()
    }
}

impl Experiment for SilencingConfig {
    type Point = WithSpikes<SilencingPoint>;
    type Prepared = StudyPrep;
    type Output = SilencingOutput;

    fn kind(&self) -> Kind {
        Kind::Silencing
    }
    fn name(&self) -> &str {
        &self.name
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn identity(&self) -> Result<serde_json::Value> {
        SilencingConfig::identity(self)
    }
    fn replay(&self) -> Result<Replay> {
        replay_of(Kind::Silencing, self, &self.base()?.recorded_files)
    }
    fn config_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }
    fn prepare(&self) -> Result<StudyPrep> {
        StudyPrep::new(&self.experiment()?, self.sigma)
    }
    fn points(&self, _: &StudyPrep) -> Vec<PointSpec> {
        let sim_s = self.sim.warmup_s + self.sim.duration_s;
        let cost = self.spec_for(0).map_or(1.0, |s| {
            sim_s * super::spiking_half::cost_per_sim_s(&s, &self.plant.kind)
        });
        let raster = self
            .raster_choice()
            .ok()
            .flatten()
            .map(|(plan, at)| PointSpec {
                key: plan.key(&point_key(at)),
                cost_s: cost * plan.sim_s(self.sim.warmup_s, self.control.dt_s) / sim_s.max(1e-9),
            });
        SilencingConfig::points(self)
            .into_iter()
            .map(|at| PointSpec {
                key: point_key(at),
                cost_s: cost,
            })
            .chain(raster)
            .collect()
    }
    fn compute(&self, prep: &StudyPrep, k: usize) -> Result<WithSpikes<SilencingPoint>> {
        if let Some(&(f, j)) = SilencingConfig::points(self).get(k) {
            return silencing_point(self, &prep.setup, &prep.design, f, j)
                .map(|(p, _)| WithSpikes::Point(p));
        }
        let (plan, (f, j)) = self
            .raster_choice()?
            .ok_or_else(|| SpindleError::Usage(format!("no point {k} in this study")))?;
        let spec = self.spec_for(j)?;
        let run = RasterRun {
            setup: &prep.setup,
            design: &prep.design,
            spec: &spec,
            noise_seed: mix_seed(self.seed, 0, j as u64),
            // The silenced set and instant of the run's own point (see `silencing_point`).
            silencing: Some(Silencing {
                at_s: self.at_s,
                fraction: self.fractions[f],
                seed: mix_seed(self.seed, 2, j as u64),
            }),
            of: &point_key((f, j)),
        };
        super::raster::record(&run, plan).map(|s| WithSpikes::Spikes(Box::new(s)))
    }
    fn failed(&self, _: &StudyPrep, k: usize, failure: Failure) -> WithSpikes<SilencingPoint> {
        if let Some(&(f, j)) = SilencingConfig::points(self).get(k) {
            return WithSpikes::Point(SilencingPoint::failed(self, f, j, failure));
        }
        // Only the raster point follows the grid, and its choice was valid when it ran.
        let (plan, at) = self
            .raster_choice()
            .ok()
            .flatten()
            .expect("a failed point past the grid is the raster point");
        WithSpikes::Spikes(Box::new(RecordedSpikes::failed(
            plan,
            &point_key(at),
            failure,
        )))
    }
    fn failure_of<'p>(&self, p: &'p WithSpikes<SilencingPoint>) -> &'p Failure {
        p.failure(|p| &p.failure)
    }
    fn describe(&self, p: &WithSpikes<SilencingPoint>) -> Option<String> {
        let p = match p {
            WithSpikes::Point(p) => p,
            WithSpikes::Spikes(s) => return Some(super::scaling::raster_line(s)),
        };
        Some(format!(
            "  {:.0} % silenced, seed {}: {}, survivors {:.2} → {:.2} Hz",
            100.0 * p.fraction,
            p.seed_index,
            match (p.failure.failed, p.fell_spiking) {
                (true, _) => "FAILED",
                (false, true) => "FELL",
                (false, false) => "upright",
            },
            p.survivor_rate_before_hz,
            p.survivor_rate_after_hz
        ))
    }
    fn summarise(
        &self,
        prep: &StudyPrep,
        points: Vec<WithSpikes<SilencingPoint>>,
        computed: usize,
    ) -> Result<SilencingOutput> {
        let with_raster = self.raster_choice()?.is_some();
        let (points, spikes) = super::raster::split(points, with_raster)?;
        let rows = summarise(self, &points);
        // Fractions in increasing order for the two headline numbers.
        let mut by_fraction: Vec<&SilencingRow> = rows.iter().collect();
        by_fraction.sort_by(|a, b| a.fraction.total_cmp(&b.fraction));
        let first_fall_fraction = by_fraction
            .iter()
            .find(|r| r.fell_fraction > 0.0)
            .map(|r| r.fraction);
        let largest_upright_fraction = by_fraction
            .iter()
            .filter(|r| r.fell_fraction == 0.0 && r.failed_fraction == 0.0)
            .filter(|r| first_fall_fraction.is_none_or(|f| r.fraction < f))
            .map(|r| r.fraction)
            .next_back();
        Ok(SilencingOutput {
            spikes,
            points,
            rows,
            largest_upright_fraction,
            first_fall_fraction,
            computed,
            wall_s: prep.started.elapsed().as_secs_f64(),
        })
    }
    fn write(&self, _: &StudyPrep, out: &SilencingOutput, stage: &mut Stage) -> Result<()> {
        write_folder(stage, self, out)
    }
}

/// Runs (or resumes) the study and, if `out` is given, writes its run folder there.
pub fn run_silencing(
    cfg: &SilencingConfig,
    out: Option<&Path>,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<SilencingOutput> {
    run_study(cfg, out, progress)
}

fn write_folder(stage: &mut Stage, cfg: &SilencingConfig, out: &SilencingOutput) -> Result<()> {
    let dir_buf = stage.dir().to_path_buf();
    let dir = dir_buf.as_path();
    stage.json("summary.json", &out.rows)?;
    stage.json("runs.json", &out.points)?;
    if let (Some(rec), Some((_, (f, j)))) = (&out.spikes, cfg.raster_choice()?) {
        let run = serde_json::json!({
            "point": point_key((f, j)),
            "fraction": cfg.fractions[f],
            "seed_index": j,
            "seed": mix_seed(cfg.seed, 0, j as u64).to_string(),
            "at_s": cfg.at_s,
            "neurons": cfg.neurons,
            "sigma": cfg.sigma,
        });
        super::raster::write(stage, rec, cfg.output.raster_window_s, run)?;
    }
    let report = serde_json::json!({
        "experiment": cfg.name,
        "neurons": cfg.neurons,
        "sigma": cfg.sigma,
        "at_s": cfg.at_s,
        "largest_upright_fraction": out.largest_upright_fraction,
        "first_fall_fraction": out.first_fall_fraction,
        "wall_s": out.wall_s,
    });
    stage.json("report.json", &report)?;
    let mut csv = String::from(
        "fraction,runs,fell_fraction,fell_rate_fraction,rmsd_after_deg_spiking,rmsd_after_deg_spiking_sd,\
         rmsd_after_deg_rate,theta_diff_after_deg,theta_diff_after_deg_sd,survivor_rate_before_hz,\
         survivor_rate_after_hz,survivor_rate_ratio,survivor_rate_ratio_sd,population_rate_before_hz,\
         population_rate_after_hz,afferent_rate_after_hz,motor_rate_after_hz,failed_fraction\n",
    );
    for r in &out.rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.fraction,
            r.runs,
            r.fell_fraction,
            r.fell_rate_fraction,
            r.rmsd_after_deg_spiking,
            r.rmsd_after_deg_spiking_sd,
            r.rmsd_after_deg_rate,
            r.theta_diff_after_deg,
            r.theta_diff_after_deg_sd,
            r.survivor_rate_before_hz,
            r.survivor_rate_after_hz,
            r.survivor_rate_ratio,
            r.survivor_rate_ratio_sd,
            r.population_rate_before_hz,
            r.population_rate_after_hz,
            r.afferent_rate_after_hz,
            r.motor_rate_after_hz,
            r.failed_fraction
        );
    }
    stage.text("summary.csv", &csv)?;
    let fr: Vec<f64> = out.rows.iter().map(|r| r.fraction).collect();
    type Column = (&'static str, fn(&SilencingRow) -> f64, &'static str);
    let cols: [Column; 4] = [
        (
            "fell_fraction.npy",
            |r| r.fell_fraction,
            "fraction of seeds that fell",
        ),
        (
            "rmsd_after_deg.npy",
            |r| r.rmsd_after_deg_spiking,
            "θ RMSD after silencing, upright runs (deg)",
        ),
        (
            "survivor_rate_before_hz.npy",
            |r| r.survivor_rate_before_hz,
            "surviving recurrent neurons' mean rate before silencing (Hz)",
        ),
        (
            "survivor_rate_after_hz.npy",
            |r| r.survivor_rate_after_hz,
            "surviving recurrent neurons' mean rate after silencing (Hz)",
        ),
    ];
    write_array(
        stage,
        "fractions.npy".into(),
        vec![fr.len() as u64],
        &fr,
        "silenced fraction of the recurrent layer".into(),
    )?;
    for (file, g, what) in cols {
        let v: Vec<f64> = out.rows.iter().map(g).collect();
        write_array(
            stage,
            file.into(),
            vec![v.len() as u64],
            &v,
            format!("{what}, per fraction (fractions.npy order)"),
        )?;
    }
    if !cfg.output.no_figures {
        figure(dir, cfg, out)?;
        stage.record_figure("silencing");
    }
    Ok(())
}

fn figure(dir: &Path, cfg: &SilencingConfig, out: &SilencingOutput) -> Result<()> {
    let pct: Vec<f64> = out.rows.iter().map(|r| 100.0 * r.fraction).collect();
    let finite = |g: fn(&SilencingRow) -> f64, e: Option<fn(&SilencingRow) -> f64>| {
        let mut x = Vec::new();
        let mut y = Vec::new();
        let mut err = Vec::new();
        for (r, &p) in out.rows.iter().zip(&pct) {
            let v = g(r);
            if v.is_finite() {
                x.push(p);
                y.push(v);
                err.push(e.map(|e| e(r)).filter(|s| s.is_finite()).unwrap_or(0.0));
            }
        }
        (x, y, err)
    };
    let mut a = Panel::new(
        format!(
            "θ RMSD after silencing at {} s (N = {})",
            cfg.at_s, cfg.neurons
        ),
        "recurrent neurons silenced (%)",
        "deg",
    );
    let (x, y, e) = finite(
        |r| r.rmsd_after_deg_spiking,
        Some(|r| r.rmsd_after_deg_spiking_sd),
    );
    if !x.is_empty() {
        a.series.push(
            Series::new("spiking (upright runs)", x, y)
                .style(Style::LinePoints)
                .y_err(e),
        );
    }
    let (x, y, _) = finite(|r| r.rmsd_after_deg_rate, None);
    if !x.is_empty() {
        a.series.push(
            Series::new("rate reference", x, y)
                .style(Style::Line)
                .color(1),
        );
    }
    let (x, y, e) = finite(
        |r| r.theta_diff_after_deg,
        Some(|r| r.theta_diff_after_deg_sd),
    );
    if !x.is_empty() {
        a.series.push(
            Series::new("RMS θ difference", x, y)
                .style(Style::LinePoints)
                .color(2)
                .y_err(e),
        );
    }
    // Head room above the traces for the legend.
    let top = out
        .rows
        .iter()
        .map(|r| r.rmsd_after_deg_spiking + r.rmsd_after_deg_spiking_sd.max(0.0))
        .chain(out.rows.iter().map(|r| r.rmsd_after_deg_rate))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    if top > 0.0 {
        a.y_range = Some((0.0, 1.6 * top));
    }
    a.legend = Legend::UpperLeft;
    let mut b = Panel::new(
        "surviving recurrent neurons' rate",
        "recurrent neurons silenced (%)",
        "spikes / neuron / s",
    );
    let (x, y, _) = finite(|r| r.survivor_rate_before_hz, None);
    if !x.is_empty() {
        b.series.push(
            Series::new("before silencing", x, y)
                .style(Style::LinePoints)
                .color(0),
        );
    }
    let (x, y, _) = finite(|r| r.survivor_rate_after_hz, None);
    if !x.is_empty() {
        b.series.push(
            Series::new("after silencing", x, y)
                .style(Style::LinePoints)
                .color(3),
        );
    }
    b.y_log = true;
    b.legend = Legend::UpperLeft;
    let mut c = Panel::new(
        "runs that fell",
        "recurrent neurons silenced (%)",
        "fraction of seeds",
    );
    c.series.push(
        Series::new(
            "",
            pct.clone(),
            out.rows.iter().map(|r| r.fell_fraction).collect(),
        )
        .style(Style::LinePoints)
        .color(5),
    );
    c.y_range = Some((-0.05, 1.05));
    c.legend = Legend::Hidden;
    let fig = Figure {
        panels: vec![a, b, c],
        columns: 3,
        width_px: 1500,
        height_px: 500,
    };
    save(&fig, &dir.join("silencing"))?;
    Ok(())
}

/// The human-readable summary (also what the CLI prints).
pub fn summary_text(cfg: &SilencingConfig, out: &SilencingOutput) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} — silencing the recurrent layer at {} s (N = {}, σ = {:e}, {} seeds)",
        cfg.name, cfg.at_s, cfg.neurons, cfg.sigma, cfg.seeds
    );
    let _ = writeln!(
        s,
        "{:>9} {:>6} {:>13} {:>11} {:>11} {:>12} {:>12} {:>8} {:>14}",
        "silenced",
        "fell",
        "RMSD after",
        "rate ref",
        "Δθ after",
        "survivor Hz",
        "→ after Hz",
        "ratio",
        "population Hz"
    );
    for r in &out.rows {
        let _ = writeln!(
            s,
            "{:>8.0}% {:>5.0}% {:>12.4}° {:>10.4}° {:>10.4}° {:>12.3} {:>12.3} {:>8.2} {:>7.0}→{:<7.0}",
            100.0 * r.fraction,
            100.0 * r.fell_fraction,
            r.rmsd_after_deg_spiking,
            r.rmsd_after_deg_rate,
            r.theta_diff_after_deg,
            r.survivor_rate_before_hz,
            r.survivor_rate_after_hz,
            r.survivor_rate_ratio,
            r.population_rate_before_hz,
            r.population_rate_after_hz
        );
    }
    let _ = writeln!(s);
    match out.largest_upright_fraction {
        Some(f) => {
            let _ = writeln!(
                s,
                "largest silenced fraction with every seed upright: {:.0} %",
                100.0 * f
            );
        }
        None => {
            let _ = writeln!(s, "some seed fell even at the smallest fraction");
        }
    }
    if let Some(f) = out.first_fall_fraction {
        let _ = writeln!(s, "first fraction with a fall: {:.0} %", 100.0 * f);
    }
    // The raster point is a point too.
    let total = out.points.len() + usize::from(out.spikes.is_some());
    write_tally(&mut s, out.computed, total, out.wall_s);
    s
}
