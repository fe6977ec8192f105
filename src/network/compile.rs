//! Closed-form compiler from a discrete LQG design to a three-layer spike coding network in
//! latent form (see [`super::latent`]).
//!
//! **Continuous equivalent.** The rate reference is the discrete predictor
//! x̂_{k+1} = M x̂_k + B_dt u_k + L y_k with M = A_dt − L C. With A_c = logm(M)/dt (principal
//! real logarithm) and [B_c L_c] = Ψ⁻¹[B_dt L], Ψ = ∫₀^dt e^{A_c s} ds, the ODE
//! x̂̇ = A_c x̂ + B_c u + L_c y with u, y held over each period reproduces the predictor exactly
//! at the samples. The spiking error is then the only difference between the two controllers.
//!
//! **Afferent code** (spec `afferent_code`). `signal` (default, the paper's sensory model):
//! afferents code y and the network runs the predictor above. `innovation`: the fusimotor
//! drive also subtracts the internal sensory model's prediction, so afferents code
//! e_k = y_k − C x̂(t_k) (x̂ read from the recurrent layer at the sample, held), and the network
//! runs the continuous equivalent of x̂_{k+1} = A_dt x̂_k + B_dt u_k + L e_k (A_c = logm(A_dt)/dt).
//! Both equal the rate predictor at the samples; they differ in what the spikes must resolve.
//! On the bicycles the pelvic signal is almost fully predictable (sd(e)/sd(y) = 4e-4 on the
//! BDP), so afferents coding y must resolve it far more finely (see "Afferent budget").
//! With `prediction = "sampled"` the signal code runs the second predictor too: afferents
//! still code y, and the held −L̃·C(x̂(t_k) − x̄)/s_y enters the recurrent layer beside the
//! efference copy. This removes the swing of the first form between samples (x̂(t) relaxing
//! toward the held y's equilibrium), at the price of one internal sampled path.
//!
//! **Coordinates.** The network codes ξ = T⁻¹(x̂ − x̄), the deviation from the estimator's
//! equilibrium x̄. Under `metric = "stationary"` T = S = diag(stationary sd of x̂) from the
//! discrete Lyapunov equation of the linear closed loop, so decoder norms are resolutions
//! relative to the signal's spread. Under `metric = "sensitivity"` T = S V diag(1/w): V the
//! eigendirections of the closed loop's sensitivity to a coding error of x̂
//! ([`estimate_sensitivity`]), w the per-direction weights of [`Metric::Sensitivity`]; the
//! formulas below hold with S replaced by T. With `afferent_axis_resolution`, V's first
//! column is S⁻¹L_c normalised (the direction every afferent spike moves the estimate) and
//! the others are the sensitivity's eigendirections within its orthogonal complement, so an
//! afferent spike moves ξ along one axis only. With `axis_neurons` as well, that many
//! recurrent neurons code the axes alone (decoders ±‖Γ‖e_c, thresholds staggered as a pool's
//! recruits, [`AXIS_SPREAD`]) and the others code the complement alone (decoders with zero
//! axis components), and L̃'s rounding off the axes is set to zero. An afferent spike then
//! moves the axis neurons' voltages only, exactly, so the event engine keeps the other
//! neurons' proofs across afferent spikes (`network::event`, "Blind trees"); the large
//! in- and outflows of the signal code along the axis (afferent kicks against the sampled
//! prediction) are absorbed by the axis neurons, one at a time. After a spike the error
//! along the axis lies (cost)/‖Γ‖ inside the opposite threshold; [`AXIS_KICK_GAP`] keeps that
//! gap at 1.5 afferent kicks, as the kicks would otherwise fire the opposite sign at once (on
//! the BDP with a gap of 0.1‖Γ‖ against kicks of 0.27‖Γ‖: 1.7e5 axis spikes per second,
//! alternating in sign; with the gap, 50).
//! Afferents code δy/s_y and motor pools δu/s_u the same way, δ meaning "about the operating
//! point" (y₀ = C x̄, ū = −K(x̄ − c)).
//!
//! **Afferent budget** ([`CompiledController::afferent_budget`]). A pool of n units with
//! decoder γ_a, leak λ_a and refractory period t_ref codes at most |δy| = n·γ_a/(λ_a·t_ref)
//! (units of s_y): beyond it every unit fires at 1/t_ref, the residual grows, and the estimate
//! receives the sensory input late. The loop's |δy| must stay inside that range for the whole
//! run (about 5 s_y for a minute). Each afferent spike kicks the recurrent layer by L̃γ_a/λ_a,
//! so once the layer follows it the motor target jumps by q = |W L̃|·γ_a/λ_a (units of s_u).
//! Under the signal code |W L̃| is the estimator's whole gain on y (7.7e3 on the SDP, 5.2e4 on
//! the BDP for the steer), and a q near the motor resolution keeps the motor pools chasing the
//! saw-tooth of kicks and prediction. The total afferent rate is λ_a·E|δy|/γ_a whatever n is,
//! so q sets the afferent spike count: |W L̃|·E|δy|/q spikes per second.
//!
//! **Layers and latent state** (all blocks of one z; D = 2p + 2n + 3m):
//!
//! ```text
//!  afferent (per channel c, sign s = ±):  ṗ_cs = −λ_V p_cs + λ_a [s·δy_c/s_y]₊   (held input)
//!      unit u: V = γ_a p_cs, spike: p_cs −= γ_a, p_r += s·L̃_c γ_a/λ_a
//!  recurrent:  ṗ_r = −λ_V p_r + (Ã + λI) ξ̂ + B̃ δu_sat                           (held input)
//!              (efference = "motor_spikes": B̃ s_u (m̂⁺ − m̂⁻) in place of B̃ δu_sat;
//!               prediction = "sampled": also − L̃ C T ξ̂(t_k)/s_y, held)
//!              ξ̂̇ = −λ ξ̂
//!      neuron i: V = Γ_iᵀ p_r, spike: p_r −= Γ_i, ξ̂ += Γ_i, p_m += W Γ_i
//!  motor (per joint j): ṗ_j = −λ_V p_j + λ_m (m̂⁺_j − m̂⁻_j) − λ (W ξ̂)_j
//!              m̂̇^±_j = −λ_m m̂^±_j
//!      agonist: V = +γ_m p_j, spike: p_j −= γ_m, m̂⁺_j += γ_m; antagonist: V = −γ_m p_j,
//!      spike: p_j += γ_m, m̂⁻_j += γ_m
//! ```
//!
//! with Ã = S⁻¹A_cS, B̃ = S⁻¹B_c, L̃ = S⁻¹L_c diag(s_y), W = −diag(1/s_u) K S. The recurrent
//! layer is the standard SCN of Boerlin et al. (2013) for ξ̇ = Ãξ + B̃δu + L̃δy: thresholds
//! (‖Γ_i‖² + νλ + μλ²)/2, fast weights ΓᵀΓ + μλ²I, slow weights Γᵀ(Ã + λI)Γ, with the
//! spec's costs relative to the decoder: ν = nu·‖Γ_i‖², μ = mu·‖Γ_i‖². A small ν matters in
//! a dense layer: with equal thresholds ‖Γ_i‖²/2 a spike of i leaves a near-opposite
//! neuron exactly at threshold, and at N = 1000 in 2-D the two ping-pong (30× the spikes
//! measured on the CIP); νλ = 0.1‖Γ_i‖² opens a gap that stops it.
//!
//! Why these choices:
//! - Pool units share one decoder γ but are recruited in order: unit u's threshold is
//!   γ²(1 + spread·(u+1)/n)/2, so the lowest-threshold unit fires first and others join while it
//!   is refractory. Equal thresholds would make a whole pool a candidate at every instant (a
//!   dense cap of one direction: ~10× slower event search). Staggering thresholds rather than
//!   decoder sizes keeps the push-pull motor pools from ping-ponging: after any agonist
//!   spike the error is > −γ/2·(1 + spread/n), strictly inside the antagonists' thresholds.
//! - Each afferent pool is an SCN of the low-pass x_a with ẋ_a = λ_a([δy]₊ − x_a), so
//!   A + λ_a I = 0 and its voltage just integrates the drive. The recurrent layer reads the
//!   afferent *spikes* with weight γ_a/λ_a: that is â + â̇/λ_a, which equals [δy]₊ itself for
//!   a perfect code (x_a + ẋ_a/λ_a = [δy]₊). So the 1/λ_a lag of the afferent readout does
//!   not reach the estimator, and the per-period input error stays below γ_a/λ_a (the
//!   residual carries over to the next period rather than being lost). Nothing reads the
//!   afferent readout â itself, so it is not simulated: it would only add D and raise ‖F‖
//!   to λ_a, shortening the event-driven steps.
//! - The rectification [·]₊ of the afferents is the spindle transduction, applied to the held
//!   input. The motor target w = Wξ̂ is a state of the network, so a rectified copy is not
//!   linear; instead both motor pools share one error p_j = w − m̂ (push-pull: agonists can
//!   only raise m̂, antagonists lower it), and in steady state m̂⁺ ≈ [w]₊, m̂⁻ ≈ [−w]₊.
//!   The motor error is exact: ṗ_j = ẇ + λ_m m̂ − γ o with ẇ = W(−λξ̂ + Γo_r), so the pools
//!   code w without lag (up to the voltage leak).

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use super::latent::{LatentNetwork, Population, Propagator};
use super::spec::{AfferentCode, Efference, Metric, NetworkSpec, Prediction, Readout};
use crate::control::lqg::LqgDesign;
// Re-exported: callers and tests name them through this module too.
pub use crate::control::linalg::{discrete_lyapunov, real_logm};
use crate::error::{Result, SpindleError};

/// Threshold spread of the axis neurons (spec `recurrent.axis_neurons`): the k-th of each
/// sign has threshold (1 + AXIS_SPREAD·k/(n/2))‖Γ‖²/2 + costs, as a pool's recruits.
pub const AXIS_SPREAD: f64 = 0.5;
/// After an axis neuron's spike the opposite sign's threshold lies this many afferent kicks
/// away (spec costs permitting more): with the costs' usual gap of 0.1‖Γ‖ against kicks of
/// 0.27‖Γ‖ on the BDP, every spike was answered by one of the other sign at the next kick.
pub const AXIS_KICK_GAP: f64 = 1.5;

/// Layer (= population) indices, as recorded in spike rasters.
pub const LAYER_AFFERENT: u8 = 0;
pub const LAYER_RECURRENT: u8 = 1;
pub const LAYER_MOTOR: u8 = 2;
/// Layer names in population order.
pub const LAYER_NAMES: [&str; 3] = ["afferent", "recurrent", "motor"];

/// The continuous equivalent of the discrete predictor.
#[derive(Clone, Debug)]
pub struct ContinuousPredictor {
    /// A_c = logm(A_dt − L C)/dt.
    pub a_c: DMatrix<f64>,
    /// B_c (n × m).
    pub b_c: DMatrix<f64>,
    /// L_c (n × p).
    pub l_c: DMatrix<f64>,
    pub dt_s: f64,
}

impl ContinuousPredictor {
    /// One period of x̂̇ = A_c x̂ + B_c u + L_c y with u, y held: (Φ, Ψ) applied exactly.
    pub fn step(&self, x_hat: &DVector<f64>, u: &DVector<f64>, y: &DVector<f64>) -> DVector<f64> {
        let (phi, psi) = Propagator::phi_psi(&self.a_c, self.dt_s);
        &phi * x_hat + psi * (&self.b_c * u + &self.l_c * y)
    }
}

/// The continuous equivalent of the design's predictor (module docs); `dt_s` is the control
/// period the design was discretised with.
pub fn continuous_predictor(design: &LqgDesign, dt_s: f64) -> Result<ContinuousPredictor> {
    let m = &design.a_dt - &design.l * &design.c;
    continuous_equivalent(&m, "A_dt - L C", design, dt_s)
}

/// The continuous equivalent of the predictor written on the innovation,
/// x̂_{k+1} = A_dt x̂_k + B_dt u_k + L e_k with e_k = y_k − C x̂_k held: A_c = logm(A_dt)/dt, and
/// `l_c` multiplies e instead of y.
pub fn continuous_innovation_predictor(
    design: &LqgDesign,
    dt_s: f64,
) -> Result<ContinuousPredictor> {
    continuous_equivalent(&design.a_dt, "A_dt", design, dt_s)
}

fn continuous_equivalent(
    m: &DMatrix<f64>,
    name: &str,
    design: &LqgDesign,
    dt_s: f64,
) -> Result<ContinuousPredictor> {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(SpindleError::invalid(
            "dt_s",
            dt_s,
            "must be finite and > 0",
        ));
    }
    let dt = dt_s;
    let a_c = real_logm(m, name)? / dt;
    let (_, psi) = Propagator::phi_psi(&a_c, dt);
    let lu = psi.lu();
    let b_c = lu
        .solve(&design.b_dt)
        .ok_or_else(|| SpindleError::Singular {
            name: "∫₀^dt exp(A_c s) ds".into(),
        })?;
    let l_c = lu.solve(&design.l).ok_or_else(|| SpindleError::Singular {
        name: "∫₀^dt exp(A_c s) ds".into(),
    })?;
    crate::control::check_finite("A_c", &a_c)?;
    crate::control::check_finite("B_c", &b_c)?;
    crate::control::check_finite("L_c", &l_c)?;
    Ok(ContinuousPredictor {
        a_c,
        b_c,
        l_c,
        dt_s: dt,
    })
}

/// Stationary covariance of the linear closed loop [x; x̂] under the design's noise
/// (no saturation), from X = A_cl X A_clᵀ + G W Gᵀ with
/// A_cl = [[A, −BK], [LC, A − BK − LC]], G = [[B, 0, 0], [L B_lo, −L B_lo, L]].
pub fn closed_loop_covariance(design: &LqgDesign) -> Result<DMatrix<f64>> {
    let n = design.a_dt.nrows();
    let m = design.b_dt.ncols();
    let p = design.c.nrows();
    let (b, l) = (&design.b_dt, &design.l);
    let acl = closed_loop_matrix(design);
    let mut g = DMatrix::zeros(2 * n, 2 * m + p);
    g.view_mut((0, 0), (n, m)).copy_from(b);
    let lb = l * &design.b_lo;
    g.view_mut((n, 0), (n, m)).copy_from(&lb);
    g.view_mut((n, m), (n, m)).copy_from(&(-&lb));
    g.view_mut((n, 2 * m), (n, p)).copy_from(l);
    let w = noise_covariance(design);
    discrete_lyapunov(&acl, &(&g * w * g.transpose()))
}

/// A_cl = [[A, −BK], [LC, A − BK − LC]]: one period of the linear closed loop [x; x̂].
fn closed_loop_matrix(design: &LqgDesign) -> DMatrix<f64> {
    let n = design.a_dt.nrows();
    let (a, b, c, l, k) = (&design.a_dt, &design.b_dt, &design.c, &design.l, &design.k);
    let mut acl = DMatrix::zeros(2 * n, 2 * n);
    acl.view_mut((0, 0), (n, n)).copy_from(a);
    acl.view_mut((0, n), (n, n)).copy_from(&(-(b * k)));
    acl.view_mut((n, 0), (n, n)).copy_from(&(l * c));
    acl.view_mut((n, n), (n, n)).copy_from(&(a - b * k - l * c));
    acl
}

/// Sensitivity of the closed loop to a coding error of the estimate, in stationary units:
/// M such that an error x̂ += S ε injected at one sample (and seen by both the command and the
/// predictor) adds εᵀMε to the expected LQR cost Σ_k x_kᵀQx_k + u_kᵀRu_k that follows.
/// M = G_eᵀ O G_e with G_e = [−BKS; (A − BK − LC)S] and O = A_clᵀ O A_cl + diag(Q, KᵀRK).
pub fn estimate_sensitivity(design: &LqgDesign, x_scale: &[f64]) -> Result<DMatrix<f64>> {
    let n = design.a_dt.nrows();
    let (a, b, c, l, k) = (&design.a_dt, &design.b_dt, &design.c, &design.l, &design.k);
    let s = DMatrix::from_diagonal(&DVector::from_column_slice(x_scale));
    let mut ge = DMatrix::zeros(2 * n, n);
    ge.view_mut((0, 0), (n, n)).copy_from(&(-(b * k) * &s));
    ge.view_mut((n, 0), (n, n))
        .copy_from(&((a - b * k - l * c) * &s));
    let mut cost = DMatrix::zeros(2 * n, 2 * n);
    cost.view_mut((0, 0), (n, n)).copy_from(&design.q);
    cost.view_mut((n, n), (n, n))
        .copy_from(&(k.transpose() * &design.r * k));
    let o = discrete_lyapunov(&closed_loop_matrix(design).transpose(), &cost)?;
    let m = ge.transpose() * o * &ge;
    let m = (&m + m.transpose()) * 0.5;
    crate::control::check_finite("estimate sensitivity M", &m)?;
    Ok(m)
}

/// The recurrent layer's coordinates ξ = T⁻¹(x̂ − x̄): (T, T⁻¹).
fn coordinates(
    spec: &NetworkSpec,
    design: &LqgDesign,
    x_scale: &[f64],
    cov_xh: &DMatrix<f64>,
    l_c: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = x_scale.len();
    let s = DMatrix::from_diagonal(&DVector::from_column_slice(x_scale));
    let s_inv = DMatrix::from_diagonal(&DVector::from_iterator(n, x_scale.iter().map(|v| 1.0 / v)));
    if spec.metric == Metric::Stationary {
        return Ok((s, s_inv));
    }
    let sensitivity = estimate_sensitivity(design, x_scale)?;
    let (axes, rest) = match spec.recurrent.afferent_axis_resolution {
        Some(_) => split_off_span(&(&s_inv * l_c)),
        None => (DMatrix::zeros(n, 0), DMatrix::identity(n, n)),
    };
    // The sensitivity's eigendirections within the complement of the afferent axes.
    let eig = (rest.transpose() * &sensitivity * &rest).symmetric_eigen();
    let v_rest = &rest * &eig.eigenvectors;
    let p_xi = &s_inv * cov_xh * &s_inv;
    // Along eigendirection v_i (sensitivity m_i, spread s_i) the resolution r_i ∝ (s_i/m_i)^⅓
    // minimises Σ m_i r_i² at fixed Σ s_i/r_i; w_i = r_finest/r_i, floored by the cap.
    let mut w: Vec<f64> = (0..v_rest.ncols())
        .map(|i| {
            let v = v_rest.column(i);
            let spread = (v.transpose() * &p_xi * v)[(0, 0)].max(0.0).sqrt();
            (eig.eigenvalues[i].max(0.0) / spread.max(f64::MIN_POSITIVE)).cbrt()
        })
        .collect();
    let w_max = w.iter().cloned().fold(0.0, f64::max);
    if !(w_max.is_finite() && w_max > 0.0) {
        return Err(SpindleError::invalid(
            "metric",
            "sensitivity",
            "the closed loop's sensitivity to the estimate is zero or not finite",
        ));
    }
    let floor = spec.recurrent.resolution / spec.recurrent.resolution_cap;
    for wi in w.iter_mut() {
        *wi = (*wi / w_max).max(floor);
    }
    if let Some(r_axis) = spec.recurrent.afferent_axis_resolution {
        let w_axis = spec.recurrent.resolution / r_axis;
        w.splice(0..0, std::iter::repeat_n(w_axis, axes.ncols()));
    }
    let v = &DMatrix::from_columns(
        &axes
            .column_iter()
            .chain(v_rest.column_iter())
            .collect::<Vec<_>>(),
    );
    let t = &s * v * DMatrix::from_diagonal(&DVector::from_iterator(n, w.iter().map(|x| 1.0 / x)));
    let t_inv = DMatrix::from_diagonal(&DVector::from_column_slice(&w)) * v.transpose() * &s_inv;
    Ok((t, t_inv))
}

/// Orthonormal bases of span(l) and of its orthogonal complement (Gram–Schmidt over l's
/// columns, then the unit vectors).
fn split_off_span(l: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = l.nrows();
    let units = (0..n).map(|i| DVector::from_fn(n, |k, _| if k == i { 1.0 } else { 0.0 }));
    let mut basis: Vec<DVector<f64>> = Vec::with_capacity(n);
    for mut c in l.column_iter().map(|c| c.into_owned()).chain(units) {
        for b in &basis {
            c -= b * b.dot(&c);
        }
        let norm = c.norm();
        if norm > 1e-8 && basis.len() < n {
            basis.push(c / norm);
        }
    }
    let all = DMatrix::from_columns(&basis);
    let p = l.ncols();
    (
        all.columns(0, p).into_owned(),
        all.columns(p, n - p).into_owned(),
    )
}

/// Covariance of [m; f; s].
fn noise_covariance(design: &LqgDesign) -> DMatrix<f64> {
    let m = design.b_dt.ncols();
    let p = design.c.nrows();
    let nz = &design.noise;
    let mut w = DMatrix::zeros(2 * m + p, 2 * m + p);
    for j in 0..m {
        w[(j, j)] = nz.var_m;
        w[(m + j, m + j)] = nz.var_f;
        w[(j, m + j)] = nz.cov_mf;
        w[(m + j, j)] = nz.cov_mf;
    }
    for i in 0..p {
        w[(2 * m + i, 2 * m + i)] = nz.var_s;
    }
    w
}

/// Operating point and scales of the network's coordinates.
#[derive(Clone, Debug, Serialize)]
pub struct Normalisation {
    /// Estimator equilibrium x̄.
    pub x_bar: Vec<f64>,
    /// Command at the equilibrium, ū = −K(x̄ − c) (N m).
    pub u_bar: Vec<f64>,
    /// Sensed signal at the equilibrium, y₀ = C x̄.
    pub y0: Vec<f64>,
    /// Stationary sd of x̂ per state (the diagonal of S).
    pub x_scale: Vec<f64>,
    /// Stationary sd of the coded afferent signal per channel (y, or e = y − C x̂).
    pub y_scale: Vec<f64>,
    /// Stationary sd of u per joint (N m).
    pub u_scale: Vec<f64>,
}

/// Where each block lives in z and each layer in the neuron index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Layout {
    /// States n, sensed channels p, joints m.
    pub n: usize,
    pub p: usize,
    pub m: usize,
    /// z offsets.
    pub aff_p: usize,
    pub rec_p: usize,
    pub rec_hat: usize,
    pub mot_p: usize,
    pub mot_hat: usize,
    pub dim: usize,
    /// Neuron index ranges: afferents [0, n_aff), recurrent [n_aff, n_aff + n_rec), motor after.
    pub n_aff: usize,
    pub n_rec: usize,
    pub n_mot: usize,
    pub aff_per_sign: usize,
    pub mot_per_sign: usize,
}

impl Layout {
    fn new(
        n: usize,
        p: usize,
        m: usize,
        aff_per_sign: usize,
        n_rec: usize,
        mot_per_sign: usize,
    ) -> Self {
        let aff_p = 0;
        let rec_p = 2 * p;
        let rec_hat = rec_p + n;
        let mot_p = rec_hat + n;
        let mot_hat = mot_p + m;
        Layout {
            n,
            p,
            m,
            aff_p,
            rec_p,
            rec_hat,
            mot_p,
            mot_hat,
            dim: mot_hat + 2 * m,
            n_aff: 2 * p * aff_per_sign,
            n_rec,
            n_mot: 2 * m * mot_per_sign,
            aff_per_sign,
            mot_per_sign,
        }
    }

    /// Total neurons.
    pub fn neurons(&self) -> usize {
        self.n_aff + self.n_rec + self.n_mot
    }

    /// Neurons per layer in population order (afferent, recurrent, motor).
    pub fn layer_sizes(&self) -> [usize; 3] {
        [self.n_aff, self.n_rec, self.n_mot]
    }

    /// First neuron index of each layer.
    pub fn layer_offsets(&self) -> [usize; 3] {
        [0, self.n_aff, self.n_aff + self.n_rec]
    }
}

/// The afferent code's two limits ([`CompiledController::afferent_budget`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AfferentBudget {
    /// Largest |δy| one pool codes at its refractory limit, in units of s_y
    /// (n·γ_a/(λ_a·t_ref); infinite without a refractory period).
    pub range_sd: f64,
    /// Per joint, how far one afferent spike moves the motor target, in units of s_u
    /// (|W L̃|·γ_a/λ_a, the largest over sensed channels).
    pub torque_quantum_su: Vec<f64>,
}

/// A compiled controller network and everything needed to drive and read it.
#[derive(Clone, Debug)]
pub struct CompiledController {
    pub network: LatentNetwork,
    pub z0: DVector<f64>,
    pub layout: Layout,
    pub norm: Normalisation,
    pub predictor: ContinuousPredictor,
    pub spec: NetworkSpec,
    /// Recurrent decoders Γ (n × N) in normalised units.
    pub gamma: DMatrix<f64>,
    /// Ã, B̃, L̃ (normalised predictor) and W (normalised torque readout).
    pub a_norm: DMatrix<f64>,
    pub b_norm: DMatrix<f64>,
    pub l_norm: DMatrix<f64>,
    pub w_norm: DMatrix<f64>,
    /// The recurrent layer's coordinates: x̂ = x̄ + T ξ̂ (T = S under the stationary metric).
    pub coords: DMatrix<f64>,
    /// Physical readout pieces: K, target c; C for the innovation code.
    k: DMatrix<f64>,
    c: DMatrix<f64>,
    target: DVector<f64>,
}

impl CompiledController {
    /// The held input b for one period, from the efference copy sat(u), the sensed y and the
    /// network state z at the sample (read only by the innovation code, for C x̂).
    pub fn input(&self, u_sat: &[f64], y: &[f64], z: &DVector<f64>) -> Result<DVector<f64>> {
        let lay = &self.layout;
        if u_sat.len() != lay.m || y.len() != lay.p {
            return Err(SpindleError::Shape {
                name: "controller input (u_sat, y)".into(),
                rows: u_sat.len(),
                cols: y.len(),
                expected: format!("{} torques and {} channels", lay.m, lay.p),
            });
        }
        let mut b = DVector::zeros(lay.dim);
        let la = self.spec.afferent.lambda_per_s;
        let innovation = self.spec.afferent_code == AfferentCode::Innovation;
        let sampled = self.spec.prediction == Prediction::Sampled;
        let predicted = if innovation || sampled {
            &self.c * (&self.coords * self.xi_hat(z))
        } else {
            DVector::zeros(lay.p)
        };
        for c in 0..lay.p {
            // The innovation code subtracts the prediction in the afferents; the signal code's
            // sampled prediction reaches the recurrent layer instead (below).
            let own = if innovation { predicted[c] } else { 0.0 };
            let dy = (y[c] - self.norm.y0[c] - own) / self.norm.y_scale[c];
            b[lay.aff_p + 2 * c] = la * dy.max(0.0);
            b[lay.aff_p + 2 * c + 1] = la * (-dy).max(0.0);
        }
        if self.spec.efference == Efference::Sampled {
            let du =
                DVector::from_iterator(lay.m, (0..lay.m).map(|j| u_sat[j] - self.norm.u_bar[j]));
            let drive = &self.b_norm * du;
            b.rows_mut(lay.rec_p, lay.n).copy_from(&drive);
        }
        if sampled {
            let e = DVector::from_iterator(
                lay.p,
                (0..lay.p).map(|c| predicted[c] / self.norm.y_scale[c]),
            );
            let mut rows = b.rows_mut(lay.rec_p, lay.n);
            rows -= &self.l_norm * e;
        }
        Ok(b)
    }

    /// Decoded state in normalised units ξ̂.
    pub fn xi_hat(&self, z: &DVector<f64>) -> DVector<f64> {
        z.rows(self.layout.rec_hat, self.layout.n).into_owned()
    }

    /// Decoded estimate in physical units, x̂ = x̄ + S ξ̂.
    pub fn estimate(&self, z: &DVector<f64>) -> DVector<f64> {
        DVector::from_column_slice(&self.norm.x_bar) + &self.coords * self.xi_hat(z)
    }

    /// Torque command u (N m, before saturation) from the configured readout.
    pub fn command(&self, z: &DVector<f64>) -> DVector<f64> {
        let lay = &self.layout;
        match self.spec.readout {
            Readout::MotorPools => DVector::from_iterator(
                lay.m,
                (0..lay.m).map(|j| {
                    let w = z[lay.mot_hat + 2 * j] - z[lay.mot_hat + 2 * j + 1];
                    self.norm.u_bar[j] + self.norm.u_scale[j] * w
                }),
            ),
            Readout::Linear => -(&self.k * (self.estimate(z) - &self.target)),
        }
    }

    /// What the afferent code can carry (module docs, "Afferent budget").
    pub fn afferent_budget(&self) -> AfferentBudget {
        let a = &self.spec.afferent;
        let (ga, la) = (self.spec.afferent_decoder(), a.lambda_per_s);
        let range_sd = if a.refractory_s > 0.0 {
            a.neurons_per_sign as f64 * ga / (la * a.refractory_s)
        } else {
            f64::INFINITY
        };
        let wl = &self.w_norm * &self.l_norm;
        let torque_quantum_su = (0..wl.nrows())
            .map(|j| wl.row(j).iter().fold(0.0_f64, |q, v| q.max(v.abs())) * ga / la)
            .collect();
        AfferentBudget {
            range_sd,
            torque_quantum_su,
        }
    }

    /// The torque the motor pools are meant to code, ū + s_u W ξ̂ = −K(x̂ − c) (N m).
    pub fn command_target(&self, z: &DVector<f64>) -> DVector<f64> {
        -(&self.k * (self.estimate(z) - &self.target))
    }
}

/// Compiles the spiking controller for `design` about `target` (module docs).
pub fn compile_controller(
    design: &LqgDesign,
    dt_s: f64,
    target: &DVector<f64>,
    spec: &NetworkSpec,
) -> Result<CompiledController> {
    spec.validate()?;
    let n = design.a_dt.nrows();
    let m = design.b_dt.ncols();
    let p = design.c.nrows();
    if target.len() != n {
        return Err(SpindleError::Shape {
            name: "target".into(),
            rows: target.len(),
            cols: 1,
            expected: format!("{n}x1"),
        });
    }
    let innovation = spec.afferent_code == AfferentCode::Innovation;
    let pred = if innovation || spec.prediction == Prediction::Sampled {
        continuous_innovation_predictor(design, dt_s)?
    } else {
        continuous_predictor(design, dt_s)?
    };
    let x_bar = design.equilibrium(target)?;
    let u_bar = -(&design.k * (&x_bar - target));
    let y0 = &design.c * &x_bar;
    let cov = closed_loop_covariance(design)?;
    let cov_x = cov.view((0, 0), (n, n)).into_owned();
    let cov_xh = cov.view((n, n), (n, n)).into_owned();
    let x_scale: Vec<f64> = (0..n).map(|i| cov_xh[(i, i)].sqrt()).collect();
    let w = noise_covariance(design);
    // y = C x + B_lo (m − f) + s, with x independent of this sample's noise.
    let mut g = DMatrix::zeros(p, 2 * m + p);
    g.view_mut((0, 0), (p, m)).copy_from(&design.b_lo);
    g.view_mut((0, m), (p, m)).copy_from(&(-&design.b_lo));
    for i in 0..p {
        g[(i, 2 * m + i)] = 1.0;
    }
    // Afferents code y or e = y − C x̂ = C(x − x̂) + B_lo(m − f) + s.
    let coded = if innovation {
        let cov_xxh = cov.view((0, n), (n, n)).into_owned();
        &cov_x - &cov_xxh - cov_xxh.transpose() + &cov_xh
    } else {
        cov_x.clone()
    };
    let cov_y = &design.c * &coded * design.c.transpose() + &g * w * g.transpose();
    let y_scale: Vec<f64> = (0..p).map(|i| cov_y[(i, i)].sqrt()).collect();
    let cov_u = &design.k * &cov_xh * design.k.transpose();
    let u_scale: Vec<f64> = (0..m).map(|j| cov_u[(j, j)].sqrt()).collect();
    for (name, v) in [
        ("x_scale", &x_scale),
        ("y_scale", &y_scale),
        ("u_scale", &u_scale),
    ] {
        if let Some(bad) = v.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(SpindleError::invalid(
                name,
                bad,
                "stationary spread must be finite and > 0 (is the signal driven by noise?)",
            ));
        }
    }
    let (s, s_inv) = coordinates(spec, design, &x_scale, &cov_xh, &pred.l_c)?;
    let a_norm = &s_inv * &pred.a_c * &s;
    let b_norm = &s_inv * &pred.b_c;
    let mut l_norm =
        &s_inv * &pred.l_c * DMatrix::from_diagonal(&DVector::from_column_slice(&y_scale));
    let axis_neurons = spec.recurrent.axis_neurons;
    if axis_neurons > 0 {
        // L̃ lies on the first p axes by construction; what is off them is rounding, and the
        // axis neurons' split needs it to be exactly nothing.
        l_norm.view_mut((p, 0), (n - p, p)).fill(0.0);
    }
    let w_norm =
        -(DMatrix::from_diagonal(&DVector::from_iterator(m, u_scale.iter().map(|v| 1.0 / v)))
            * &design.k
            * &s);

    let lay = Layout::new(
        n,
        p,
        m,
        spec.afferent.neurons_per_sign,
        spec.recurrent.neurons,
        spec.motor.neurons_per_sign,
    );
    let rec = &spec.recurrent;
    let (lam, lam_v) = (rec.lambda_per_s, rec.lambda_v_per_s);
    let (la, lm) = (spec.afferent.lambda_per_s, spec.motor.lambda_per_s);

    // Recurrent decoders: random unit directions (seeded) × resolution; with axis neurons,
    // the first of them within the afferent axes, the rest within their complement.
    let gnorm = spec.recurrent_decoder_norm();
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let gamma = DMatrix::from_fn(n, lay.n_rec, |_, _| 0.0);
    let mut gamma = gamma;
    for i in 0..lay.n_rec {
        let (on_axis, off_axis) = (i < axis_neurons, axis_neurons > 0 && i >= axis_neurons);
        let v = loop {
            let mut v = DVector::from_fn(n, |_, _| rng.sample::<f64, _>(StandardNormal));
            if on_axis {
                v.rows_mut(p, n - p).fill(0.0);
                if p == 1 {
                    v[0] = if i % 2 == 0 { 1.0 } else { -1.0 };
                }
            } else if off_axis {
                v.rows_mut(0, p).fill(0.0);
            }
            let nv = v.norm();
            if nv > 1e-6 {
                break v / nv;
            }
        };
        gamma.column_mut(i).copy_from(&(v * gnorm));
    }

    let d = lay.dim;
    let mut f = DMatrix::zeros(d, d);
    for k in 0..2 * p {
        f[(lay.aff_p + k, lay.aff_p + k)] = -lam_v;
    }
    let mut apl = a_norm.clone();
    for i in 0..n {
        apl[(i, i)] += lam;
        f[(lay.rec_p + i, lay.rec_p + i)] = -lam_v;
        f[(lay.rec_hat + i, lay.rec_hat + i)] = -lam;
    }
    f.view_mut((lay.rec_p, lay.rec_hat), (n, n)).copy_from(&apl);
    for j in 0..m {
        let pj = lay.mot_p + j;
        f[(pj, pj)] = -lam_v;
        f[(pj, lay.mot_hat + 2 * j)] = lm;
        f[(pj, lay.mot_hat + 2 * j + 1)] = -lm;
        f[(lay.mot_hat + 2 * j, lay.mot_hat + 2 * j)] = -lm;
        f[(lay.mot_hat + 2 * j + 1, lay.mot_hat + 2 * j + 1)] = -lm;
        for i in 0..n {
            f[(pj, lay.rec_hat + i)] = -lam * w_norm[(j, i)];
        }
        if spec.efference == Efference::MotorSpikes {
            // B̃ δu with δu_j = s_u (m̂⁺_j − m̂⁻_j), the pools' decoded command.
            for i in 0..n {
                let g = b_norm[(i, j)] * u_scale[j];
                f[(lay.rec_p + i, lay.mot_hat + 2 * j)] += g;
                f[(lay.rec_p + i, lay.mot_hat + 2 * j + 1)] -= g;
            }
        }
    }

    let nn = lay.neurons();
    let mut readout = DMatrix::zeros(d, nn);
    let mut jumps = DMatrix::zeros(d, nn);
    let mut thresholds = Vec::with_capacity(nn);
    let mut population_of = Vec::with_capacity(nn);
    let ga = spec.afferent_decoder();
    let gm = spec.motor_decoder();
    let pool_threshold =
        |g: f64, factor: f64, mu: f64, lam: f64| 0.5 * g * g * (factor + mu * lam * lam);

    let mut col = 0;
    for c in 0..p {
        for sign in [1.0, -1.0] {
            let k = if sign > 0.0 { 2 * c } else { 2 * c + 1 };
            for u in 0..lay.aff_per_sign {
                readout[(lay.aff_p + k, col)] = ga;
                jumps[(lay.aff_p + k, col)] = -ga;
                for i in 0..n {
                    jumps[(lay.rec_p + i, col)] = sign * l_norm[(i, c)] * ga / la;
                }
                thresholds.push(pool_threshold(
                    ga,
                    spec.afferent.recruitment_factor(u),
                    spec.afferent.mu,
                    la,
                ));
                population_of.push(LAYER_AFFERENT);
                col += 1;
            }
        }
    }
    let wg = &w_norm * &gamma;
    // How far one afferent spike moves ξ along the axes (ξ units).
    let axis_kick = (0..p)
        .map(|c| l_norm.column(c).norm() * ga / la)
        .fold(0.0, f64::max);
    // Costs are relative to ‖Γ_i‖² (spec docs), so a spec keeps its meaning under inverse_n.
    let g2 = gnorm * gnorm;
    let extra = g2 * (rec.nu * lam + rec.mu * lam * lam);
    for i in 0..lay.n_rec {
        for r in 0..n {
            readout[(lay.rec_p + r, col)] = gamma[(r, i)];
            jumps[(lay.rec_p + r, col)] = -gamma[(r, i)];
            jumps[(lay.rec_hat + r, col)] = gamma[(r, i)];
        }
        for j in 0..m {
            jumps[(lay.mot_p + j, col)] = wg[(j, i)];
        }
        // Axis neurons share a few directions: staggered like a pool's, so one fires at a time,
        // and a gap after each spike wider than an afferent kick (module docs).
        let (stagger, cost) = if i < axis_neurons {
            let rank = (i / 2 + 1) as f64 / (axis_neurons / 2) as f64;
            (
                1.0 + AXIS_SPREAD * rank,
                extra.max(AXIS_KICK_GAP * gnorm * axis_kick),
            )
        } else {
            (1.0, extra)
        };
        thresholds.push(0.5 * (stagger * gamma.column(i).norm_squared() + cost));
        population_of.push(LAYER_RECURRENT);
        col += 1;
    }
    for j in 0..m {
        for (s_idx, sign) in [1.0, -1.0].into_iter().enumerate() {
            for u in 0..lay.mot_per_sign {
                readout[(lay.mot_p + j, col)] = sign * gm;
                jumps[(lay.mot_p + j, col)] = -sign * gm;
                jumps[(lay.mot_hat + 2 * j + s_idx, col)] = gm;
                thresholds.push(pool_threshold(
                    gm,
                    spec.motor.recruitment_factor(u),
                    spec.motor.mu,
                    lm,
                ));
                population_of.push(LAYER_MOTOR);
                col += 1;
            }
        }
    }
    debug_assert_eq!(col, nn);
    let populations = vec![
        Population {
            name: LAYER_NAMES[0].into(),
            lambda_rho_per_s: lam_v,
            kappa: ga * ga * spec.afferent.mu * la * la,
            refractory_s: spec.afferent.refractory_s,
        },
        Population {
            name: LAYER_NAMES[1].into(),
            lambda_rho_per_s: lam_v,
            kappa: g2 * rec.mu * lam * lam,
            refractory_s: rec.refractory_s,
        },
        Population {
            name: LAYER_NAMES[2].into(),
            lambda_rho_per_s: lam_v,
            kappa: gm * gm * spec.motor.mu * lm * lm,
            refractory_s: spec.motor.refractory_s,
        },
    ];
    let network = LatentNetwork::new(f, readout, jumps, thresholds, population_of, populations)?;
    Ok(CompiledController {
        network,
        z0: DVector::zeros(d),
        layout: lay,
        norm: Normalisation {
            x_bar: x_bar.as_slice().to_vec(),
            u_bar: u_bar.as_slice().to_vec(),
            y0: y0.as_slice().to_vec(),
            x_scale,
            y_scale,
            u_scale,
        },
        predictor: pred,
        spec: spec.clone(),
        gamma,
        a_norm,
        b_norm,
        l_norm,
        w_norm,
        coords: s,
        k: design.k.clone(),
        c: design.c.clone(),
        target: target.clone(),
    })
}
