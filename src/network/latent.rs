//! The latent form of a spiking network: every voltage is a readout of a small linear system.
//!
//! ```text
//!   ż = F z + b                       z ∈ R^D, b constant over each `advance` call
//!   V_i(t) = a_iᵀ z(t) − κ_i ρ_i(t)   neuron i fires when V_i ≥ T_i
//!   ρ̇_i = −λ_ρ ρ_i                    at a spike of i: ρ_i += 1, z += j_i
//! ```
//!
//! Readouts a_i and jumps j_i are the columns of two D × N matrices, so memory and work per
//! event are O(N·D); no N × N matrix exists. The standard spike coding network of Boerlin,
//! Machens & Denève (2013) maps onto this form through [`Scn::compile`].
//!
//! ```
//! use nalgebra::{DMatrix, DVector};
//! use spindle::network::event::{EventOptions, EventSim};
//! use spindle::network::latent::{Scn, ScnInput};
//! use spindle::record::spikes::SpikeRecorder;
//!
//! // 8 neurons tracking a leaky 1-D integrator driven by c = 1. μ = 0: with a slow voltage
//! // leak the μ self-reset (which decays at λ_V) would pile up and silence the network.
//! let n = 8;
//! let gamma = DMatrix::from_fn(1, n, |_, i| if i % 2 == 0 { 0.1 } else { -0.1 });
//! let scn = Scn {
//!     gamma,
//!     a: DMatrix::from_element(1, 1, -1.0),
//!     lambda_d_per_s: 10.0,
//!     lambda_v_per_s: 2.0,
//!     mu: 0.0,
//!     nu: 1e-3,
//!     refractory_s: 0.0,
//! };
//! let net = scn.compile(&ScnInput::constant(DVector::from_element(1, 1.0)))?;
//! let mut sim = EventSim::new(net.network, net.z0, EventOptions::default())?;
//! sim.set_input(net.b)?;
//! let mut spikes = SpikeRecorder::new();
//! sim.advance(2.0, Some(&mut spikes))?;
//! // x(t) = 1 − e^{−t} ≈ 0.86 at t = 2 s; the leak λ_V biases x̂ low by about λ_V·p̄.
//! let xhat = net.layout.estimate(sim.z())[0];
//! assert!((xhat - (1.0 - (-2.0f64).exp())).abs() < 0.2, "{xhat}");
//! assert!(spikes.total() > 50);
//! # Ok::<(), spindle::SpindleError>(())
//! ```

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector};

use crate::error::{Result, SpindleError};

/// Parameters shared by the neurons of one population (afferent, recurrent, motor, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct Population {
    pub name: String,
    /// Decay rate of the self-reset trace ρ (the μ term), 1/s. Must be > 0.
    pub lambda_rho_per_s: f64,
    /// Weight κ ≥ 0 of the self-reset trace in the voltage.
    pub kappa: f64,
    /// Absolute refractory period, s (0 = none).
    pub refractory_s: f64,
}

impl Population {
    /// A population without refractoriness.
    pub fn new(name: impl Into<String>, lambda_rho_per_s: f64, kappa: f64) -> Self {
        Population {
            name: name.into(),
            lambda_rho_per_s,
            kappa,
            refractory_s: 0.0,
        }
    }
}

/// A validated latent network description. Only [`LatentNetwork::new`] makes one, so the
/// simulators never see bad shapes or non-finite numbers.
#[derive(Debug, Clone)]
pub struct LatentNetwork {
    f: DMatrix<f64>,
    readout: DMatrix<f64>,
    jumps: DMatrix<f64>,
    thresholds: Vec<f64>,
    population_of: Vec<u8>,
    populations: Vec<Population>,
    // Derived once: an orthonormal basis U (D × d) of the readout span, the readouts in it
    // (d × N), their norms, and spectral-norm upper bounds used by the crossing bound.
    basis: DMatrix<f64>,
    readout_proj: DMatrix<f64>,
    readout_norms: Vec<f64>,
    f_norm: f64,
    uf_norm: f64,
}

fn check_shape(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(SpindleError::Shape {
            name: name.to_string(),
            rows: m.nrows(),
            cols: m.ncols(),
            expected: format!("{rows}x{cols}"),
        });
    }
    Ok(())
}

fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SpindleError::NotFinite {
            name: name.to_string(),
        })
    }
}

/// Largest singular value, inflated slightly so it is a safe upper bound despite rounding.
fn spectral_norm_bound(m: &DMatrix<f64>) -> f64 {
    if m.is_empty() {
        return 0.0;
    }
    let s = m.clone().svd(false, false).singular_values.max();
    s * (1.0 + 1e-10) + f64::MIN_POSITIVE
}

impl LatentNetwork {
    /// Checks every shape and number and derives the quantities the simulators need.
    ///
    /// `f` is D × D, `readout` and `jumps` are D × N, `thresholds` has N entries (> 0),
    /// `population_of[i]` indexes `populations` (at most 256 populations).
    pub fn new(
        f: DMatrix<f64>,
        readout: DMatrix<f64>,
        jumps: DMatrix<f64>,
        thresholds: Vec<f64>,
        population_of: Vec<u8>,
        populations: Vec<Population>,
    ) -> Result<Self> {
        let d = f.nrows();
        if d == 0 {
            return Err(SpindleError::invalid(
                "f",
                "0x0",
                "latent dimension must be ≥ 1",
            ));
        }
        check_shape("f", &f, d, d)?;
        check_finite("f", &f)?;
        let n = readout.ncols();
        if n == 0 {
            return Err(SpindleError::invalid(
                "readout",
                "0 columns",
                "need ≥ 1 neuron",
            ));
        }
        check_shape("readout", &readout, d, n)?;
        check_finite("readout", &readout)?;
        check_shape("jumps", &jumps, d, n)?;
        check_finite("jumps", &jumps)?;
        if thresholds.len() != n {
            return Err(SpindleError::Shape {
                name: "thresholds".into(),
                rows: thresholds.len(),
                cols: 1,
                expected: format!("{n}x1"),
            });
        }
        if let Some((i, t)) = thresholds
            .iter()
            .enumerate()
            .find(|(_, t)| !(t.is_finite() && **t > 0.0))
        {
            return Err(SpindleError::invalid(
                format!("thresholds[{i}]"),
                t,
                "must be finite and > 0",
            ));
        }
        if populations.is_empty() || populations.len() > 256 {
            return Err(SpindleError::invalid(
                "populations",
                populations.len(),
                "need between 1 and 256 populations",
            ));
        }
        for (k, p) in populations.iter().enumerate() {
            if !(p.lambda_rho_per_s.is_finite() && p.lambda_rho_per_s > 0.0) {
                return Err(SpindleError::invalid(
                    format!("populations[{k}].lambda_rho_per_s"),
                    p.lambda_rho_per_s,
                    "must be finite and > 0",
                ));
            }
            if !(p.kappa.is_finite() && p.kappa >= 0.0) {
                return Err(SpindleError::invalid(
                    format!("populations[{k}].kappa"),
                    p.kappa,
                    "must be finite and ≥ 0",
                ));
            }
            if !(p.refractory_s.is_finite() && p.refractory_s >= 0.0) {
                return Err(SpindleError::invalid(
                    format!("populations[{k}].refractory_s"),
                    p.refractory_s,
                    "must be finite and ≥ 0",
                ));
            }
        }
        if population_of.len() != n {
            return Err(SpindleError::Shape {
                name: "population_of".into(),
                rows: population_of.len(),
                cols: 1,
                expected: format!("{n}x1"),
            });
        }
        if let Some((i, p)) = population_of
            .iter()
            .enumerate()
            .find(|(_, p)| **p as usize >= populations.len())
        {
            return Err(SpindleError::invalid(
                format!("population_of[{i}]"),
                p,
                format!("only {} populations", populations.len()),
            ));
        }
        for i in 0..n {
            if readout.column(i).norm() == 0.0 {
                return Err(SpindleError::invalid(
                    format!("readout[:, {i}]"),
                    0,
                    "a neuron with a zero readout can never fire",
                ));
            }
        }

        let basis = readout_basis(&readout);
        let readout_proj = basis.transpose() * &readout;
        let readout_norms = (0..n).map(|i| readout_proj.column(i).norm()).collect();
        let f_norm = spectral_norm_bound(&f);
        let uf_norm = spectral_norm_bound(&(basis.transpose() * &f));
        Ok(LatentNetwork {
            f,
            readout,
            jumps,
            thresholds,
            population_of,
            populations,
            basis,
            readout_proj,
            readout_norms,
            f_norm,
            uf_norm,
        })
    }

    /// Latent dimension D.
    pub fn dim(&self) -> usize {
        self.f.nrows()
    }
    /// Number of neurons N.
    pub fn neurons(&self) -> usize {
        self.readout.ncols()
    }
    /// Dimension d of the readout span (≤ D).
    pub fn readout_rank(&self) -> usize {
        self.basis.ncols()
    }
    pub fn f(&self) -> &DMatrix<f64> {
        &self.f
    }
    pub fn readout(&self) -> &DMatrix<f64> {
        &self.readout
    }
    pub fn jumps(&self) -> &DMatrix<f64> {
        &self.jumps
    }
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }
    pub fn populations(&self) -> &[Population] {
        &self.populations
    }
    pub fn population_of(&self) -> &[u8] {
        &self.population_of
    }
    /// Orthonormal basis U (D × d) of the readout span.
    pub fn basis(&self) -> &DMatrix<f64> {
        &self.basis
    }
    /// Readouts in the basis, Uᵀ a_i (d × N).
    pub fn readout_proj(&self) -> &DMatrix<f64> {
        &self.readout_proj
    }
    pub fn readout_norms(&self) -> &[f64] {
        &self.readout_norms
    }
    /// Upper bound on ‖F‖₂.
    pub fn f_norm(&self) -> f64 {
        self.f_norm
    }
    /// Upper bound on ‖UᵀF‖₂.
    pub fn uf_norm(&self) -> f64 {
        self.uf_norm
    }
    pub(crate) fn pop(&self, i: usize) -> &Population {
        &self.populations[self.population_of[i] as usize]
    }

    /// A new state: z0 at t = 0, no spikes yet, nothing silenced.
    pub fn initial_state(&self, z0: DVector<f64>) -> Result<LatentState> {
        if z0.len() != self.dim() {
            return Err(SpindleError::Shape {
                name: "z0".into(),
                rows: z0.len(),
                cols: 1,
                expected: format!("{}x1", self.dim()),
            });
        }
        if !z0.iter().all(|v| v.is_finite()) {
            return Err(SpindleError::NotFinite { name: "z0".into() });
        }
        let n = self.neurons();
        Ok(LatentState {
            t_s: 0.0,
            z: z0,
            spikes: vec![
                LastSpike {
                    rho: 0.0,
                    t_s: f64::NEG_INFINITY,
                };
                n
            ],
            silenced: vec![false; n],
            counts: vec![0; self.populations.len()],
        })
    }
}

/// Orthonormal basis of the column span of `r`. Falls back to the identity when dropping
/// small directions would leave any readout less than exactly represented, because the
/// crossing bound relies on a_i = U Uᵀ a_i.
fn readout_basis(r: &DMatrix<f64>) -> DMatrix<f64> {
    let d = r.nrows();
    let gram = r * r.transpose();
    let eig = gram.symmetric_eigen();
    let max = eig.eigenvalues.amax();
    let keep: Vec<usize> = (0..d)
        .filter(|&k| eig.eigenvalues[k] > 1e-13 * max)
        .collect();
    if keep.len() < d {
        let u = DMatrix::from_fn(d, keep.len(), |row, c| eig.eigenvectors[(row, keep[c])]);
        let resid = r - &u * (u.transpose() * r);
        let ok = (0..r.ncols()).all(|i| resid.column(i).norm() <= 1e-12 * r.column(i).norm());
        if ok {
            return u;
        }
    }
    DMatrix::identity(d, d)
}

/// A neuron's self-reset trace ρ as of its last spike, and that spike's time (−∞ before
/// the first, when ρ = 0): ρ is decayed on demand, O(1) per spike.
#[derive(Debug, Clone, Copy)]
struct LastSpike {
    rho: f64,
    t_s: f64,
}

/// The state shared by the event-driven and clocked simulators.
#[derive(Debug, Clone)]
pub struct LatentState {
    pub(crate) t_s: f64,
    pub(crate) z: DVector<f64>,
    /// Per neuron, its trace and last spike time side by side (a voltage reads both).
    spikes: Vec<LastSpike>,
    pub(crate) silenced: Vec<bool>,
    pub(crate) counts: Vec<u64>,
}

impl LatentState {
    pub fn t_s(&self) -> f64 {
        self.t_s
    }
    pub fn z(&self) -> &DVector<f64> {
        &self.z
    }
    /// Spikes so far per population.
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }
    pub fn silenced(&self) -> &[bool] {
        &self.silenced
    }
    pub fn last_spike_s(&self, i: usize) -> f64 {
        self.spikes[i].t_s
    }

    /// ρ_i at time t ≥ its last update.
    #[inline]
    pub(crate) fn rho_at(&self, net: &LatentNetwork, i: usize, t: f64) -> f64 {
        let LastSpike { rho, t_s } = self.spikes[i];
        if rho == 0.0 {
            0.0
        } else {
            rho * (-net.pop(i).lambda_rho_per_s * (t - t_s)).exp()
        }
    }

    /// κ_i ρ_i(t): what the self-reset subtracts from the readout.
    #[inline]
    pub(crate) fn reset_term(&self, net: &LatentNetwork, i: usize, t: f64) -> f64 {
        let k = net.pop(i).kappa;
        if k == 0.0 {
            0.0
        } else {
            k * self.rho_at(net, i, t)
        }
    }

    /// May neuron i fire at time t (not silenced, not refractory)?
    #[inline]
    pub(crate) fn eligible(&self, net: &LatentNetwork, i: usize, t: f64) -> bool {
        !self.silenced[i] && t >= self.spikes[i].t_s + net.pop(i).refractory_s
    }

    /// V_i at the current time, given z̃ = Uᵀz.
    #[inline]
    pub(crate) fn voltage(&self, net: &LatentNetwork, zt: &DVector<f64>, i: usize) -> f64 {
        net.readout_proj.column(i).dot(zt) - self.reset_term(net, i, self.t_s)
    }

    /// Applies a spike of neuron i at the current time.
    pub(crate) fn spike(&mut self, net: &LatentNetwork, i: usize) {
        let t = self.t_s;
        self.spikes[i] = LastSpike {
            rho: self.rho_at(net, i, t) + 1.0,
            t_s: t,
        };
        self.z.axpy(1.0, &net.jumps.column(i), 1.0);
        self.counts[net.population_of[i] as usize] += 1;
    }

    pub(crate) fn set_silenced(&mut self, i: usize, on: bool) -> Result<()> {
        let n = self.silenced.len();
        match self.silenced.get_mut(i) {
            Some(s) => {
                *s = on;
                Ok(())
            }
            None => Err(SpindleError::invalid(
                "neuron",
                i,
                format!("network has {n} neurons"),
            )),
        }
    }

    pub(crate) fn set_silenced_mask(&mut self, mask: &[bool]) -> Result<()> {
        if mask.len() != self.silenced.len() {
            return Err(SpindleError::Shape {
                name: "silenced".into(),
                rows: mask.len(),
                cols: 1,
                expected: format!("{}x1", self.silenced.len()),
            });
        }
        self.silenced.copy_from_slice(mask);
        Ok(())
    }
}

/// Checks a constant input b against the network.
pub(crate) fn check_input(net: &LatentNetwork, b: &DVector<f64>) -> Result<()> {
    if b.len() != net.dim() {
        return Err(SpindleError::Shape {
            name: "b".into(),
            rows: b.len(),
            cols: 1,
            expected: format!("{}x1", net.dim()),
        });
    }
    if !b.iter().all(|v| v.is_finite()) {
        return Err(SpindleError::NotFinite { name: "b".into() });
    }
    Ok(())
}

/// Exact propagation of ż = F z + b over an interval h:
/// z(h) = Φ(h) z0 + Ψ(h) b with Φ = e^{Fh}, Ψ = ∫₀ʰ e^{Fs} ds, both read off the matrix
/// exponential of the augmented matrix [[F, I], [0, 0]]·h (valid for singular F).
///
/// Lengths used repeatedly (the clock period, the event mode's longest step) are cached via
/// [`Propagator::prepare`]. A one-off length h with ‖F‖h ≤ 1 is applied as the Taylor series
/// z(h) = z0 + Σ_k h^{k+1}/(k+1)! F^k (F z0 + b), summed until the next term is below 1e-17
/// of ‖z‖ (the same map to rounding, at O(K·D²) instead of a (2D)³ exponential).
#[derive(Debug, Clone)]
pub struct Propagator {
    f: DMatrix<f64>,
    f_norm: f64,
    cache: HashMap<u64, (DMatrix<f64>, DMatrix<f64>)>,
    w: DVector<f64>,
    tmp: DVector<f64>,
    out: DVector<f64>,
    /// Matrix exponentials computed (cache misses with ‖F‖h > 1 or explicit prepares).
    pub exponentials: u64,
}

const MAX_CACHE: usize = 4096;

impl Propagator {
    pub fn new(net: &LatentNetwork) -> Self {
        let d = net.dim();
        Propagator {
            f: net.f.clone(),
            f_norm: net.f_norm,
            cache: HashMap::new(),
            w: DVector::zeros(d),
            tmp: DVector::zeros(d),
            out: DVector::zeros(d),
            exponentials: 0,
        }
    }

    /// Φ(h), Ψ(h) from one augmented exponential.
    pub fn phi_psi(f: &DMatrix<f64>, h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let d = f.nrows();
        let mut m = DMatrix::zeros(2 * d, 2 * d);
        m.view_mut((0, 0), (d, d)).copy_from(&(f * h));
        for k in 0..d {
            m[(k, d + k)] = h;
        }
        let e = m.exp();
        (
            e.view((0, 0), (d, d)).into_owned(),
            e.view((0, d), (d, d)).into_owned(),
        )
    }

    /// Caches Φ(h), Ψ(h) for a step length that will recur.
    pub fn prepare(&mut self, h: f64) {
        let key = h.to_bits();
        if !self.cache.contains_key(&key) {
            if self.cache.len() >= MAX_CACHE {
                self.cache.clear();
            }
            self.exponentials += 1;
            let pp = Self::phi_psi(&self.f, h);
            self.cache.insert(key, pp);
        }
    }

    /// z ← z(h) in place.
    pub fn advance(&mut self, z: &mut DVector<f64>, b: &DVector<f64>, h: f64) {
        if h == 0.0 {
            return;
        }
        if let Some((phi, psi)) = self.cache.get(&h.to_bits()) {
            self.out.gemv(1.0, phi, z, 0.0);
            self.out.gemv(1.0, psi, b, 1.0);
            z.copy_from(&self.out);
            return;
        }
        if self.f_norm * h <= 1.0 {
            self.taylor(z, b, h);
            return;
        }
        self.prepare(h);
        self.advance(z, b, h);
    }

    fn taylor(&mut self, z: &mut DVector<f64>, b: &DVector<f64>, h: f64) {
        // w = F z + b is ż; term_k = h^{k+1}/(k+1)! F^k w.
        self.w.copy_from(b);
        self.w.gemv(1.0, &self.f, z, 1.0);
        self.w *= h;
        self.out.copy_from(z);
        self.out += &self.w;
        let scale = 1e-17 * self.out.amax();
        let mut k = 1.0;
        loop {
            if k > 1.0 {
                self.out += &self.w;
            }
            let size = self.w.amax();
            // Tail after this term is < size·x/(1−x) with x = ‖F‖h/(k+1) ≤ 1/2.
            if size <= scale || size == 0.0 || k > 60.0 {
                break;
            }
            k += 1.0;
            self.tmp.gemv(h / k, &self.f, &self.w, 0.0);
            std::mem::swap(&mut self.w, &mut self.tmp);
        }
        z.copy_from(&self.out);
    }
}

/// The standard spike coding network of Boerlin, Machens & Denève (2013) with a leaky
/// voltage (rate λ_V) and readout decay λ_d, tracking ẋ = A x + c(t):
///
/// ```text
///   V̇ = −λ_V V + Γᵀ(A + λ_d I)Γ r − (ΓᵀΓ + μλ_d² I) o + Γᵀ c(t),  ṙ = −λ_d r + o,  x̂ = Γ r
///   T_i = (‖Γ_i‖² + νλ_d + μλ_d²)/2
/// ```
///
/// compiled to the latent form with z = [p; x̂; s]: ṗ = −λ_V p + (A + λ_d I) x̂ + C s + c₀,
/// ẋ̂ = −λ_d x̂, ṡ = G s (an input generator, e.g. harmonic oscillators, which makes a
/// sinusoidal c(t) = C s(t) + c₀ exact), a_i = [Γ_i; 0; 0], j_i = [−Γ_i; Γ_i; 0], κ = μλ_d²,
/// λ_ρ = λ_V. Then V = Γᵀp − κρ satisfies the voltage equation above exactly.
#[derive(Debug, Clone)]
pub struct Scn {
    /// Decoder Γ, K × N.
    pub gamma: DMatrix<f64>,
    /// Target dynamics A, K × K.
    pub a: DMatrix<f64>,
    pub lambda_d_per_s: f64,
    pub lambda_v_per_s: f64,
    pub mu: f64,
    pub nu: f64,
    pub refractory_s: f64,
}

/// The input c(t) = C s(t) + c₀ with ṡ = G s, s(0) = s₀.
#[derive(Debug, Clone)]
pub struct ScnInput {
    /// G, m × m.
    pub generator: DMatrix<f64>,
    /// C, K × m.
    pub output: DMatrix<f64>,
    /// s₀, m.
    pub initial: DVector<f64>,
    /// c₀, K (goes into the constant input b).
    pub constant: DVector<f64>,
}

impl ScnInput {
    /// A constant input c(t) = c₀.
    pub fn constant(c0: DVector<f64>) -> Self {
        let k = c0.len();
        ScnInput {
            generator: DMatrix::zeros(0, 0),
            output: DMatrix::zeros(k, 0),
            initial: DVector::zeros(0),
            constant: c0,
        }
    }

    /// c_k(t) = Σ amplitude·sin(ω t + phase) over the given terms, each term
    /// (channel k, amplitude, ω rad/s, phase rad), exact through one oscillator per term.
    pub fn harmonics(channels: usize, terms: &[(usize, f64, f64, f64)]) -> Result<Self> {
        let m = 2 * terms.len();
        let mut g = DMatrix::zeros(m, m);
        let mut c = DMatrix::zeros(channels, m);
        let mut s0 = DVector::zeros(m);
        for (q, &(k, amp, w, ph)) in terms.iter().enumerate() {
            if k >= channels {
                return Err(SpindleError::invalid(
                    format!("harmonics[{q}].channel"),
                    k,
                    format!("only {channels} channels"),
                ));
            }
            if !(amp.is_finite() && w.is_finite() && ph.is_finite()) {
                return Err(SpindleError::invalid(
                    format!("harmonics[{q}]"),
                    format!("({amp}, {w}, {ph})"),
                    "must be finite",
                ));
            }
            // (sin(ωt+φ), cos(ωt+φ)) rotates at ω.
            g[(2 * q, 2 * q + 1)] = w;
            g[(2 * q + 1, 2 * q)] = -w;
            s0[2 * q] = ph.sin();
            s0[2 * q + 1] = ph.cos();
            c[(k, 2 * q)] = amp;
        }
        Ok(ScnInput {
            generator: g,
            output: c,
            initial: s0,
            constant: DVector::zeros(channels),
        })
    }
}

/// Where things live in the latent state of a compiled [`Scn`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScnLayout {
    /// Signal dimension K.
    pub k: usize,
    /// Input generator dimension m.
    pub m: usize,
}

impl ScnLayout {
    /// x̂ = z[K..2K].
    pub fn estimate(&self, z: &DVector<f64>) -> DVector<f64> {
        z.rows(self.k, self.k).into_owned()
    }
    /// The input generator state s = z[2K..2K+m].
    pub fn input_state(&self, z: &DVector<f64>) -> DVector<f64> {
        z.rows(2 * self.k, self.m).into_owned()
    }
}

/// A compiled SCN: the network, its initial state z₀ and constant input b.
#[derive(Debug, Clone)]
pub struct CompiledScn {
    pub network: LatentNetwork,
    pub z0: DVector<f64>,
    pub b: DVector<f64>,
    pub layout: ScnLayout,
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and ≥ 0"))
    }
}

impl Scn {
    /// Validates the parameters and builds the latent network (x̂(0) = 0, p(0) = 0).
    pub fn compile(&self, input: &ScnInput) -> Result<CompiledScn> {
        let k = self.gamma.nrows();
        let n = self.gamma.ncols();
        if k == 0 || n == 0 {
            return Err(SpindleError::Shape {
                name: "gamma".into(),
                rows: k,
                cols: n,
                expected: "KxN with K, N ≥ 1".into(),
            });
        }
        check_finite("gamma", &self.gamma)?;
        check_shape("a", &self.a, k, k)?;
        check_finite("a", &self.a)?;
        positive("lambda_d_per_s", self.lambda_d_per_s)?;
        positive("lambda_v_per_s", self.lambda_v_per_s)?;
        non_negative("mu", self.mu)?;
        non_negative("nu", self.nu)?;
        non_negative("refractory_s", self.refractory_s)?;
        let m = input.generator.nrows();
        check_shape("input.generator", &input.generator, m, m)?;
        check_finite("input.generator", &input.generator)?;
        check_shape("input.output", &input.output, k, m)?;
        check_finite("input.output", &input.output)?;
        if input.initial.len() != m {
            return Err(SpindleError::Shape {
                name: "input.initial".into(),
                rows: input.initial.len(),
                cols: 1,
                expected: format!("{m}x1"),
            });
        }
        if input.constant.len() != k {
            return Err(SpindleError::Shape {
                name: "input.constant".into(),
                rows: input.constant.len(),
                cols: 1,
                expected: format!("{k}x1"),
            });
        }
        if !input
            .initial
            .iter()
            .chain(input.constant.iter())
            .all(|v| v.is_finite())
        {
            return Err(SpindleError::NotFinite {
                name: "input.initial/constant".into(),
            });
        }

        let (ld, lv) = (self.lambda_d_per_s, self.lambda_v_per_s);
        let dim = 2 * k + m;
        let mut f = DMatrix::zeros(dim, dim);
        for r in 0..k {
            f[(r, r)] = -lv;
            f[(k + r, k + r)] = -ld;
        }
        let mut apl = self.a.clone();
        for r in 0..k {
            apl[(r, r)] += ld;
        }
        f.view_mut((0, k), (k, k)).copy_from(&apl);
        f.view_mut((0, 2 * k), (k, m)).copy_from(&input.output);
        f.view_mut((2 * k, 2 * k), (m, m))
            .copy_from(&input.generator);

        let mut readout = DMatrix::zeros(dim, n);
        let mut jumps = DMatrix::zeros(dim, n);
        readout.view_mut((0, 0), (k, n)).copy_from(&self.gamma);
        jumps.view_mut((0, 0), (k, n)).copy_from(&(-&self.gamma));
        jumps.view_mut((k, 0), (k, n)).copy_from(&self.gamma);

        let extra = self.nu * ld + self.mu * ld * ld;
        let thresholds: Vec<f64> = (0..n)
            .map(|i| 0.5 * (self.gamma.column(i).norm_squared() + extra))
            .collect();
        if let Some(i) = (0..n).find(|&i| thresholds[i] <= 0.0) {
            return Err(SpindleError::invalid(
                format!("gamma[:, {i}]"),
                0,
                "zero decoder column with μ = ν = 0 gives a zero threshold",
            ));
        }
        let pop = Population {
            name: "recurrent".into(),
            lambda_rho_per_s: lv,
            kappa: self.mu * ld * ld,
            refractory_s: self.refractory_s,
        };
        let network = LatentNetwork::new(f, readout, jumps, thresholds, vec![0; n], vec![pop])?;
        let mut z0 = DVector::zeros(dim);
        z0.rows_mut(2 * k, m).copy_from(&input.initial);
        let mut b = DVector::zeros(dim);
        b.rows_mut(0, k).copy_from(&input.constant);
        Ok(CompiledScn {
            network,
            z0,
            b,
            layout: ScnLayout { k, m },
        })
    }
}

/// The eligible neuron furthest above threshold (largest V_i − T_i ≥ 0; ties go to the lowest
/// index), by an O(N·d) scan. `zt` is Uᵀz at the state's time.
pub(crate) fn furthest_above_scan(
    net: &LatentNetwork,
    state: &LatentState,
    zt: &DVector<f64>,
) -> Option<(usize, f64)> {
    furthest_above_among(net, state, zt, 0..net.neurons())
}

/// [`furthest_above_scan`] over the neurons `ids` only, in any order.
pub(crate) fn furthest_above_among(
    net: &LatentNetwork,
    state: &LatentState,
    zt: &DVector<f64>,
    ids: impl IntoIterator<Item = usize>,
) -> Option<(usize, f64)> {
    let t = state.t_s;
    let mut best: Option<(usize, f64)> = None;
    for i in ids {
        if !state.eligible(net, i, t) {
            continue;
        }
        let excess = state.voltage(net, zt, i) - net.thresholds[i];
        if excess >= 0.0 && best.is_none_or(|(bi, b)| excess > b || (excess == b && i < bi)) {
            best = Some((i, excess));
        }
    }
    best
}
