//! Event-driven simulation of a [`LatentNetwork`]: exact between spikes, spike times located
//! to `time_tol_s` (default 1e-12 s) by steps that are proven crossing-free.
//!
//! **Bounds.** Work in scaled margins m_i = (a_iᵀz − κρ_i − T_i)/‖Uᵀa_i‖ (U: orthonormal
//! basis of the readout span, z̃ = Uᵀz); neuron i fires when m_i ≥ 0. Over a substep from s
//! with w = ż(s) = F z(s) + b and φ ≥ ‖F‖₂, ż(s+τ) = e^{Fτ}w, so
//!
//! ```text
//!   first order:  ‖Uᵀ(z(s+τ) − z(s))‖ ≤ τ‖Uᵀw‖ + ‖UᵀF‖₂‖w‖(e^{φτ} − 1 − φτ)/φ²
//!   second order: ũᵀUᵀz(s+τ) ≤ ũᵀz̃ + τũᵀUᵀw + C(ũ)τ²/2  for unit ũ, τ ≤ h,
//!                 C(ũ) = ũᵀUᵀFw + δ,  δ = ‖UᵀF‖₂‖w‖(e^{φh} − 1)
//! ```
//!
//! (the Grönwall form (e^{φτ} − 1)/φ·‖w‖ is looser still). The readout's second derivative
//! UᵀFe^{Fσ}w is UᵀFw plus UᵀF(e^{Fσ} − I)w, of norm ≤ δ; so each neuron's curvature is its
//! own part of the acceleration now (negative where the readout decelerates, as a leaky
//! voltage does) plus a drift that vanishes with the step, not the ‖UᵀF‖₂‖w‖e^{φh} of all
//! directions at once. ρ only decays, so
//! −κρ_i(s+τ) ≤ −κρ_i(s+h), and κρ_i(s+τ) ≥ κρ_i(s)(1 − λτ) for a linear bound.
//!
//! **Step.** After the spikes of an instant, each eligible neuron's own second-order bound
//! m_i + τ·slope_i + C_iτ²/2 (traces linearised, τ ≤ h₀ ≤ 1/‖F‖) has a first root r_i, with
//! its own curvature C_i = ũ_iᵀUᵀFw + δ_g. δ_g is one number per group of neurons (a
//! population, blind or not): δ for a group over the whole readout, and for a group whose
//! readouts lie in a smaller span P, δ with ‖PᵀUᵀF‖ in place of ‖UᵀF‖ (`spans`). On the CIP
//! and the bicycles the recurrent spans drift 5–22× less than the whole readout. The own part
//! ũ_iᵀUᵀFw is negative toward the next spiker (a leaky voltage decelerates as it nears
//! threshold: −60 … −200 against ‖UᵀFw‖ = 65 … 235 in `bench scn` at N = 1 600), so the
//! second neuron's root is far later than with one curvature ‖UᵀFw‖ + δ for all, and fewer
//! substeps end at it without a spike (2.13 → 1.32 per spike there). The step h is the
//! smallest of h₀, the end of the call, the next refractory end and, per population, the
//! (k + 1)-th smallest r_i (k = min(`max_list_candidates`, 1), larger for pools); the
//! candidates are the neurons with r_i < h, and every other neuron is proven silent over
//! [s, s+h] by its own bound. The tree finds these roots best first (its nodes bound the
//! members' curvatures by the cone's bound of UᵀFw), so one query
//! gives both the length and the list. No candidates: take the step exactly. If more than k
//! roots fall within 64 `time_tol_s` (a dense cap about to cross), the length comes instead
//! from the leader's bound and the extrapolated-readout test: neuron i can only fire in
//! [s, s+h] if max(m_i(z̃), m_i(z̃ + hUᵀw)) + Ch²/2 ≥ 0 (traces at s+h), shortened by
//! Newton and halving while that lists too many.
//!
//! **Locating the spike.** Few candidates (≤ `max_list_candidates`): advance by the smallest
//! root of the candidates' second-order bounds, each with its own curvature C(ũ_c),
//! recomputed from each new state. Each advance
//! is provably crossing-free, and near a crossing it is a Newton step from the safe side
//! (quadratic convergence, typically 1–3 iterations). Once the safe advance is below
//! `time_tol_s`, the state moves by `time_tol_s` and fires there if some candidate is at or
//! above threshold (so a spike is at most `time_tol_s` late). Many candidates (a dense cap
//! of readout directions, large N in low d): the step is halved a few times, then bisected
//! depth first with the first-order bound, left half first, down to `time_tol_s`.
//! Either way an excursion above threshold lasting at least `time_tol_s` is never missed; a
//! graze shorter than that can be.
//!
//! **Instants.** At a spike time the eligible neuron furthest above threshold fires, its jump
//! is applied, and all neurons are checked again, until none is at or above threshold. At a
//! crossing located by refinement the first pick is among the substep's candidates: every
//! other neuron is proven below threshold over the whole substep. So is it at a refractory
//! end a substep stops at without a spike (its list complete). Neurons released at that
//! instant join the list: they are the only others not proven below threshold.
//!
//! **Candidate search.** [`CandidateSearch::Scan`] evaluates all N voltages (O(N·d));
//! [`CandidateSearch::Tree`] keeps one cone tree per population over the unit readout
//! directions (the index, in `cone_tree`), with threshold and self-reset-trace bounds per
//! node, so the roots, the leading margin and the candidates cost O(d log N) plus the
//! neurons actually near threshold. Both give the same spikes and substeps (tested).
//! On a plane the tree's root query first tries a window: the positions (in angle order)
//! within an arc about z̃ and z̃ + Tṽ, for T when ‖z̃ + Tṽ‖ reaches θ_min/cos W, hold every
//! neuron that can cross by T; W adapts to about one miss in fifty. In `bench scn` at
//! N = 1 600 it answers 98 % of the queries it is tried on from about 100 positions, where
//! the tree descended seven levels twice (−30 % CPU). A window over 256 positions (440 at
//! N = 10 000, 1 000 at 100 000) seeds the tree's search with the nodes that make up its
//! ranges instead, so the descent starts log₂(n/window) levels down (−36 % and −30 % CPU).
//! The node bounds count only neurons that may fire now: a spike that starts a refractory
//! period, its end (popped at the first substep or instant at or after it) and silencing
//! update the tree's flags, so a pool whose low-threshold units are refractory is searched
//! in O(log n), not by visiting each refractory unit.
//!
//! **Feedforward pools** (`pools`). Neurons that read one coordinate that evolves on its own
//! and that only their own spikes move (the afferent pools: they see only the held sensory
//! input) are left out of every search. Their next spike has a closed form; a substep stops
//! there (half `time_tol_s` after the exact time, so rounding cannot leave the state below
//! threshold), and the instant fires the pool's due members before anyone else. Their
//! refractory ends are not substep boundaries. On the SDP signal network (7 500 afferents)
//! this took the substeps per spike from 1.75 to 1.06 and the CPU down by 28 %, with the
//! same spikes over the first 0.12 s (tested against the search, `schedule_pools = false`).
//!
//! **Blind trees** (`keep_blind_proofs`). A neuron whose readout is zero on every coordinate
//! a pool's jump reaches through F (exact structural zeros) never feels a pool spike, now or
//! later: with the pools' jumps Δ, a_iᵀe^{Fτ}Δ = 0. Such neurons get a tree of their own per
//! population, and that tree's root query is kept as a proof, in absolute time: nobody in it
//! reaches threshold before the query's length, except the neurons it listed, each not
//! before its own root. The proof holds across pool spikes, so a substep that ends at a pool
//! spike asks only the other trees again, and the instant after pool spikes checks only
//! those trees plus the listed neurons whose root has come. Any other spike, an eligibility
//! change in the tree, a new input or a new silencing mask ends it. In a compiled controller
//! the motor pools are blind to the afferents, and with `recurrent.axis_neurons` so is the
//! recurrent layer off the afferent axis: on the BDP signal network this took the tree nodes
//! per spike from 55 to 18.
//!
//! **Arithmetic.** The stepper's products (F z + b, Uᵀz, the propagator's terms) run on slices
//! in nalgebra's own operation order (`kernels`, `flow`): the same numbers as the nalgebra
//! calls they replace. The propagator's series stops at half an ulp, and a term early when the
//! rest is provably below that (`flow`), so it matches
//! [`crate::network::latent::Propagator`] to within about an ulp of max|z|, not bit for bit.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

mod cone_tree;
mod flow;
mod kernels;
mod pools;
mod spans;

use cone_tree::{Collect, Forest, MaxQuery, RootQuery};
use flow::Flow;
use kernels::Mat;
use pools::{feedforward_pools, Pool};
use spans::Spans;

use super::latent::{check_input, furthest_above_among, LatentNetwork, LatentState};
use crate::error::{Result, SpindleError};
use crate::record::spikes::SpikeRecorder;

/// How the simulator finds neurons near threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum CandidateSearch {
    /// Evaluate every voltage: O(N·d) per query. The reference.
    Scan,
    /// Branch and bound over a cone tree of readout directions.
    Tree,
}

/// Options of the event-driven simulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventOptions {
    /// Spikes are located to within this time, s (they are at most this late).
    pub time_tol_s: f64,
    /// Longest substep, s (rounded down to a power of two and to ≤ 1/‖F‖).
    pub max_step_s: f64,
    pub search: CandidateSearch,
    /// Error out if more spikes than this happen at one instant (runaway); 0 = 16·N + 1024.
    pub max_spikes_per_instant: usize,
    /// Most candidates per population resolved by second-order advancement; a substep with
    /// more in some population is first shortened, then bisected (0 = always bisect, for
    /// testing that path). A population whose neurons share readout directions (pools) may
    /// list up to 4× its largest such group + 64: those can all be near threshold at once,
    /// and the tree cannot tell them apart.
    pub max_list_candidates: usize,
    /// Check the contract at every spike instant, before anyone fires: no eligible neuron
    /// that was eligible just before is further above threshold than its slope over
    /// `time_tol_s` allows. A violation (a crossing the bounds let through) is an
    /// [`SpindleError::EngineAudit`]. Costs one scan of all neurons per instant. The first
    /// instant of a run and the first after a silencing change are not checked.
    pub audit_instants: bool,
    /// Schedule the feedforward pools in closed form (module docs); off, they are searched
    /// like every other neuron (the reference the schedule is tested against).
    pub schedule_pools: bool,
    /// Keep the root query of the neurons no pool spike can reach (module docs, "Blind
    /// trees") across pool spikes; off, every substep asks every tree again.
    pub keep_blind_proofs: bool,
}

impl Default for EventOptions {
    fn default() -> Self {
        EventOptions {
            time_tol_s: 1e-12,
            max_step_s: 1.0 / 64.0,
            search: CandidateSearch::Tree,
            max_spikes_per_instant: 0,
            max_list_candidates: 24,
            audit_instants: false,
            schedule_pools: true,
            keep_blind_proofs: true,
        }
    }
}

/// What the simulation cost so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventStats {
    /// Spikes fired.
    pub spikes: u64,
    /// Distinct spike instants.
    pub instants: u64,
    /// Top-level substeps.
    pub substeps: u64,
    /// Single-neuron voltage (or margin) evaluations.
    pub voltage_evals: u64,
    /// Bisection nodes visited while locating spikes.
    pub root_iters: u64,
    /// Tree nodes visited (and window runs scanned).
    pub tree_nodes: u64,
    /// Root queries of a planar tree answered by its window alone.
    pub window_hits: u64,
    /// Root queries on a plane whose window kept too few roots, so the tree ran after all.
    pub window_misses: u64,
    /// Substeps whose candidates were resolved by second-order advancement (few candidates).
    pub refined_substeps: u64,
    /// Substeps resolved by bisection over the tree (many candidates).
    pub bisected_substeps: u64,
    /// Substeps shortened because the first length had too many candidates (dense caps).
    pub shortened_substeps: u64,
}

/// Most candidates a substep lists from the neurons' own bounds (per population).
const ROOT_LIST: usize = 1;

/// The event-driven simulator.
#[derive(Debug, Clone)]
pub struct EventSim {
    net: LatentNetwork,
    state: LatentState,
    flow: Flow,
    /// The readout basis U for z̃ = Uᵀz.
    basis: Mat,
    /// FᵀU, for the readout's second derivative UᵀFw at a step's start (as r dot products).
    basis_f: Mat,
    opts: EventOptions,
    stats: EventStats,
    b: DVector<f64>,
    tree: Option<Forest>,
    h0: f64,
    /// Start of the current substep (eligibility is fixed over it).
    t_step_s: f64,
    /// The candidate list was cut short: the bisection asks the tree instead.
    many_candidates: bool,
    /// The last substep proved every eligible neuron below threshold at its end.
    end_proven: bool,
    /// The last substep ended at a crossing located by `refine`, or at a refractory end with a
    /// complete list: every eligible neuron off `cand` is proven below threshold there, so
    /// the instant's first pick is from `cand` and the neurons released then.
    fired_from_list: bool,
    /// `z_read` is Uᵀz of the current state (an instant's last check read it, nothing moved).
    z_read_current: bool,
    /// The audit applies at the next instant: the last one left every eligible neuron below
    /// threshold and no eligibility changed from outside since (start, silencing).
    audit_armed: bool,
    /// `w` is F z + b of the current state (the last velocity was taken there).
    w_current: bool,
    /// (bits of the time its refractory period ends, neuron), earliest first.
    refractory_ends: BinaryHeap<Reverse<(u64, u32)>>,
    // Scratch, so the inner loop does not allocate.
    /// z̃ = Uᵀz, the readout coordinates of the state being examined.
    z_read: DVector<f64>,
    /// w = ż = F z + b there.
    w: DVector<f64>,
    /// Uᵀw, the readout velocity.
    v_read: DVector<f64>,
    /// UᵀFw, the readout acceleration.
    a_read: DVector<f64>,
    /// z̃ + τUᵀw, the extrapolated readout at the far end of a step.
    z_read_far: DVector<f64>,
    /// States at the start of each bisection level (depth-first search).
    states: Vec<DVector<f64>>,
    /// Candidate neurons of the current substep.
    cand: Vec<u32>,
    /// The state at a located crossing.
    z_fire: DVector<f64>,
    /// Most candidates listed per population (see [`EventOptions::max_list_candidates`]).
    list_limits: Vec<usize>,
    /// Per population, most candidates listed from own roots (≤ [`ROOT_LIST`]).
    root_limits: Vec<usize>,
    list_counts: Vec<usize>,
    /// (neuron, own root) of a substep's first crossings, and one population's roots.
    roots: Vec<(u32, f64)>,
    pop_roots: Vec<f64>,
    /// The feedforward pools, scheduled in closed form (`pools`).
    pools: Vec<Pool>,
    /// Per neuron, (pool, position) if it is in a feedforward pool, else `NOT_POOLED`.
    pooled: Vec<(u32, u32)>,
    /// Neurons in blind trees (module docs, "Blind trees").
    blind_neurons: usize,
    /// The neuron groups' readout spans.
    spans: Spans,
    /// Per span group, the drift bound δ of the substep's roots.
    drifts: Vec<f64>,
}

const NOT_POOLED: (u32, u32) = (u32::MAX, u32::MAX);

/// Whether the search may consider neuron i at t: eligible and not in a feedforward pool.
#[inline]
fn searchable(
    pooled: &[(u32, u32)],
    net: &LatentNetwork,
    state: &LatentState,
    i: usize,
    t: f64,
) -> bool {
    pooled[i] == NOT_POOLED && state.eligible(net, i, t)
}

/// Per neuron, whether no pool spike can move its voltage, now or at any later time: its
/// readout is zero on every coordinate a pool's jump reaches through F (structural zeros, so
/// the answer is exact). All false without pools.
fn blind_to_pools(net: &LatentNetwork, pools: &[Pool]) -> Vec<bool> {
    let (d, f, jumps, readout) = (net.dim(), net.f(), net.jumps(), net.readout());
    let mut reached = vec![false; d];
    let mut open = Vec::new();
    for pool in pools {
        for pos in 0..pool.len() {
            let m = pool.neuron(pos);
            for r in 0..d {
                if jumps[(r, m)] != 0.0 && !reached[r] {
                    reached[r] = true;
                    open.push(r);
                }
            }
        }
    }
    while let Some(c) = open.pop() {
        for r in 0..d {
            if f[(r, c)] != 0.0 && !reached[r] {
                reached[r] = true;
                open.push(r);
            }
        }
    }
    (0..net.neurons())
        .map(|i| !pools.is_empty() && (0..d).all(|r| !reached[r] || readout[(r, i)] == 0.0))
        .collect()
}

fn positive_time(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and > 0"))
    }
}

/// a_iᵀv in the readout basis (column i of `readout_proj`), as nalgebra's `dot` rounds it.
#[inline]
fn readout_dot(net: &LatentNetwork, i: usize, v: &DVector<f64>) -> f64 {
    let d = net.readout_rank();
    kernels::dot(
        &net.readout_proj().as_slice()[i * d..(i + 1) * d],
        v.as_slice(),
    )
}

/// Per population: `base`, or 4× the largest group of its neurons with one readout direction
/// + 64 if that is more and such a group exists (pools).
fn list_limits(net: &LatentNetwork, base: usize) -> Vec<usize> {
    let d = net.readout_rank();
    let ap = net.readout_proj().as_slice();
    let dir = |i: u32| {
        let i = i as usize;
        let nr = net.readout_norms()[i];
        ap[i * d..(i + 1) * d]
            .iter()
            .map(move |v| (v / nr).to_bits())
    };
    // Neurons ordered by population, then direction (bitwise): groups are runs.
    let mut order: Vec<u32> = (0..net.neurons() as u32).collect();
    let pop = |i: u32| net.population_of()[i as usize];
    order.sort_unstable_by(|&a, &b| pop(a).cmp(&pop(b)).then_with(|| dir(a).cmp(dir(b))));
    let mut largest = vec![0usize; net.populations().len()];
    for run in order.chunk_by(|&a, &b| pop(a) == pop(b) && dir(a).eq(dir(b))) {
        let p = pop(run[0]) as usize;
        largest[p] = largest[p].max(run.len());
    }
    largest
        .iter()
        .map(|&m| if m > 1 { base.max(4 * m + 64) } else { base })
        .collect()
}

/// Smallest τ > 0 with Cτ²/2 + slope·τ + m = 0 for m ≤ 0, in the cancellation-free form;
/// +∞ if the bound never reaches 0 (for C < 0 a negative discriminant or a falling bound),
/// 0 if m = 0. It falls as m, slope or C grow, so upper bounds of them give a lower bound.
pub(super) fn quadratic_root(m: f64, slope: f64, curv: f64) -> f64 {
    let r = -2.0 * m / (slope + (slope * slope - 2.0 * curv * m).sqrt());
    if r.is_nan() {
        // 0/0: m = 0 with slope ≤ 0 and C = 0.
        if m == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    } else if r < 0.0 {
        f64::INFINITY
    } else {
        r
    }
}

/// What a neuron's own crossing bound reads from the stepper, borrowed apart from the tree
/// and the counters so a tree query can call it.
struct OwnBounds<'a> {
    net: &'a LatentNetwork,
    pooled: &'a [(u32, u32)],
    state: &'a LatentState,
    z_read: &'a DVector<f64>,
    v_read: &'a DVector<f64>,
    a_read: &'a DVector<f64>,
}

impl OwnBounds<'_> {
    /// The first root of m_i + slack + τ·slope_i + C_iτ²/2 (traces at t, linearised;
    /// C_i = ũ_iᵀã + `drift`, its own curvature), ∞ if never; `None` if i may not fire at t.
    #[inline]
    fn root(&self, i: usize, t: f64, drift: f64, slack: f64) -> Option<f64> {
        let net = self.net;
        if !searchable(self.pooled, net, self.state, i, t) {
            return None;
        }
        let reset = self.state.reset_term(net, i, t);
        let m = (EventSim::margin_given_reset(net, self.z_read, i, reset) + slack).min(0.0);
        let curv = EventSim::curvature_with(net, self.a_read, i, drift);
        let slope = EventSim::slope_with(net, self.v_read, i, reset);
        Some(quadratic_root(m, slope, curv))
    }
}

/// e^x − 1 − x, rounded up, for x ≥ 0.
fn expm1_minus_x(x: f64) -> f64 {
    let v = if x < 1e-3 {
        // Series; the next term is < x⁴/360·(x²/2) relative, far below the inflation.
        0.5 * x * x * (1.0 + x / 3.0 + x * x / 12.0 + x * x * x / 60.0)
    } else {
        x.exp_m1() - x
    };
    v * (1.0 + 1e-9)
}

impl EventSim {
    /// A simulator at t = 0 with state z0, constant input b = 0.
    pub fn new(net: LatentNetwork, z0: DVector<f64>, opts: EventOptions) -> Result<Self> {
        positive_time("time_tol_s", opts.time_tol_s)?;
        positive_time("max_step_s", opts.max_step_s)?;
        let state = net.initial_state(z0)?;
        let d = net.dim();
        let r = net.readout_rank();
        // A power of two ≤ min(max_step, 1/‖F‖), so every step stays in the Taylor
        // propagator's range (‖F‖h ≤ 1) and the curvature bound's e^{φh} − 1 ≤ e − 1.
        let cap = opts.max_step_s.min(1.0 / net.f_norm());
        let h0 = 2f64.powi(cap.log2().floor() as i32);
        // Steps of arbitrary length go through the propagator's Taylor path; only the longest
        // (quiet stretches) recurs often enough to cache.
        let flow = Flow::new(&net, h0);
        let basis = Mat::new(net.basis().as_slice(), d, r);
        let basis_f = Mat::new((net.f().transpose() * net.basis()).as_slice(), d, r);
        let pools = if opts.schedule_pools {
            feedforward_pools(&net, &state)
        } else {
            Vec::new()
        };
        let mut pooled = vec![NOT_POOLED; net.neurons()];
        for (k, pool) in pools.iter().enumerate() {
            for pos in 0..pool.len() {
                pooled[pool.neuron(pos)] = (k as u32, pos as u32);
            }
        }
        // The scan groups as the tree does, so both bound each neuron by its group's span.
        let blind = if opts.keep_blind_proofs {
            blind_to_pools(&net, &pools)
        } else {
            vec![false; net.neurons()]
        };
        let blind_neurons = match opts.search {
            CandidateSearch::Tree => blind.iter().filter(|&&b| b).count(),
            CandidateSearch::Scan => 0,
        };
        let spans = Spans::new(&net, &blind);
        let tree = match opts.search {
            CandidateSearch::Tree => {
                let mut forest = Forest::build(&net, &spans);
                forest.set_all_eligible(|i| searchable(&pooled, &net, &state, i, state.t_s));
                Some(forest)
            }
            CandidateSearch::Scan => None,
        };
        Ok(EventSim {
            b: DVector::zeros(d),
            z_read: DVector::zeros(r),
            w: DVector::zeros(d),
            v_read: DVector::zeros(r),
            a_read: DVector::zeros(r),
            z_read_far: DVector::zeros(r),
            states: (0..80).map(|_| DVector::zeros(d)).collect(),
            cand: Vec::new(),
            z_fire: DVector::zeros(d),
            list_limits: list_limits(&net, opts.max_list_candidates),
            root_limits: list_limits(&net, opts.max_list_candidates)
                .iter()
                .map(|&l| l.min(ROOT_LIST))
                .collect(),
            list_counts: vec![0; net.populations().len()],
            roots: Vec::new(),
            pop_roots: Vec::new(),
            pools,
            pooled,
            blind_neurons,
            drifts: vec![0.0; spans.groups.len()],
            spans,
            net,
            state,
            flow,
            basis,
            basis_f,
            opts,
            stats: EventStats::default(),
            tree,
            h0,
            t_step_s: 0.0,
            many_candidates: false,
            end_proven: false,
            fired_from_list: false,
            z_read_current: false,
            audit_armed: false,
            w_current: false,
            refractory_ends: BinaryHeap::new(),
        })
    }

    /// Sets the constant input b used from now on.
    pub fn set_input(&mut self, b: DVector<f64>) -> Result<()> {
        check_input(&self.net, &b)?;
        self.b = b;
        if let Some(tree) = self.tree.as_mut() {
            tree.drop_proofs();
        }
        Ok(())
    }

    /// Silences (or releases) one neuron from the current time on.
    pub fn set_silenced(&mut self, neuron: usize, silenced: bool) -> Result<()> {
        self.state.set_silenced(neuron, silenced)?;
        self.audit_armed = false;
        let (k, pos) = self.pooled[neuron];
        if (k, pos) != NOT_POOLED {
            self.pools[k as usize].silencing_changed(pos as usize, &self.net, &self.state);
        } else if let Some(tree) = self.tree.as_mut() {
            let t = self.state.t_s;
            tree.set_eligible(neuron, self.state.eligible(&self.net, neuron, t));
        }
        Ok(())
    }

    /// Replaces the whole silenced mask (length N).
    pub fn set_silenced_mask(&mut self, mask: &[bool]) -> Result<()> {
        self.state.set_silenced_mask(mask)?;
        self.audit_armed = false;
        let (net, state, pooled) = (&self.net, &self.state, &self.pooled);
        if let Some(tree) = self.tree.as_mut() {
            tree.set_all_eligible(|i| searchable(pooled, net, state, i, state.t_s));
        }
        for pool in self.pools.iter_mut() {
            for pos in 0..pool.len() {
                pool.silencing_changed(pos, net, state);
            }
        }
        Ok(())
    }

    /// Ends the refractory periods that are over by t (the tree's eligibility flags follow),
    /// and appends those neurons to `cand` if `onto_list`.
    fn release(&mut self, t: f64, onto_list: bool) {
        while let Some(&Reverse((bits, i))) = self.refractory_ends.peek() {
            if f64::from_bits(bits) > t {
                break;
            }
            self.refractory_ends.pop();
            if onto_list {
                self.cand.push(i);
            }
            if let Some(tree) = self.tree.as_mut() {
                let i = i as usize;
                tree.set_eligible(i, self.state.eligible(&self.net, i, t));
            }
        }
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
    pub fn z(&self) -> &DVector<f64> {
        &self.state.z
    }
    pub fn stats(&self) -> EventStats {
        self.stats
    }
    /// How many neurons the feedforward pools hold (scheduled in closed form, module docs).
    pub fn scheduled_neurons(&self) -> usize {
        self.pools.iter().map(|p| p.len()).sum()
    }
    /// How many neurons no pool spike can reach, whose root queries outlast pool spikes
    /// (module docs, "Blind trees"; 0 with the option off or the scan).
    pub fn blind_neurons(&self) -> usize {
        self.blind_neurons
    }
    /// Matrix exponentials computed so far (setup and cache misses).
    pub fn exponentials(&self) -> u64 {
        self.flow.exponentials()
    }

    /// All voltages V_i at the current time (O(N·d); for inspection).
    pub fn voltages(&self) -> DVector<f64> {
        let z_read = self.net.basis().transpose() * &self.state.z;
        DVector::from_fn(self.net.neurons(), |i, _| {
            self.state.voltage(&self.net, &z_read, i)
        })
    }

    /// Simulates up to `t_end_s`, firing the spikes due at the start time first. Spikes due
    /// exactly at `t_end_s` are fired by the next call.
    pub fn advance(&mut self, t_end_s: f64, mut rec: Option<&mut SpikeRecorder>) -> Result<()> {
        if !t_end_s.is_finite() || t_end_s < self.state.t_s {
            return Err(SpindleError::invalid(
                "t_end_s",
                t_end_s,
                format!("must be finite and ≥ the current time {}", self.state.t_s),
            ));
        }
        // Inputs, masks or the state may have changed since the last call.
        self.end_proven = false;
        self.fired_from_list = false;
        self.z_read_current = false;
        loop {
            // A substep that proved everyone below threshold at its end needs no check there.
            if !self.end_proven {
                self.fire_instant(rec.as_deref_mut())?;
            }
            let t = self.state.t_s;
            if t >= t_end_s {
                break;
            }
            self.substep(t_end_s);
        }
        Ok(())
    }

    fn max_spikes_per_instant(&self) -> usize {
        if self.opts.max_spikes_per_instant == 0 {
            16 * self.net.neurons() + 1024
        } else {
            self.opts.max_spikes_per_instant
        }
    }

    fn update_z_read(&mut self) {
        Self::read(&self.basis, &self.state.z, &mut self.z_read);
    }

    /// z̃ = Uᵀz (as `gemv_tr` rounds it).
    #[inline]
    fn read(basis: &Mat, z: &DVector<f64>, z_read: &mut DVector<f64>) {
        basis.gemv_tr(z_read.as_mut_slice(), z.as_slice());
    }

    /// Fires, one at a time, every neuron at or above threshold now.
    fn fire_instant(&mut self, mut rec: Option<&mut SpikeRecorder>) -> Result<()> {
        let cap = self.max_spikes_per_instant();
        let mut fired = 0usize;
        let mut from_list = std::mem::take(&mut self.fired_from_list);
        self.release(self.state.t_s, from_list);
        if self.opts.audit_instants && self.audit_armed {
            self.audit_instant()?;
        }
        let pooled_spikes = self.fire_pools(cap, rec.as_deref_mut())?;
        if pooled_spikes > 0 {
            // The pools' jumps moved the rest: the list no longer bounds who is over.
            from_list = false;
            fired += pooled_spikes;
        }
        loop {
            self.update_z_read();
            let best = match self.opts.search {
                CandidateSearch::Scan => {
                    self.stats.voltage_evals += self.net.neurons() as u64;
                    let pooled = &self.pooled;
                    let free = (0..self.net.neurons()).filter(|&i| pooled[i] == NOT_POOLED);
                    furthest_above_among(&self.net, &self.state, &self.z_read, free)
                }
                CandidateSearch::Tree if from_list => self.furthest_above_list(),
                CandidateSearch::Tree => self.furthest_above_tree(),
            };
            // After the first spike the jumps can lift anyone: the tree decides.
            from_list = false;
            let Some((i, _)) = best else {
                self.z_read_current = true;
                break;
            };
            if fired >= cap {
                // A failure of this run (its state diverged), not of the network's inputs:
                // experiments record it as the run's result.
                return Err(SpindleError::EngineRunaway {
                    time_s: self.state.t_s,
                    detail: format!(
                        "{fired} spikes at one instant; the jumps do not bring voltages below threshold"
                    ),
                });
            }
            self.state.spike(&self.net, i);
            let t = self.state.t_s;
            if let Some(tree) = self.tree.as_mut() {
                let again = self.state.eligible(&self.net, i, t);
                tree.on_spike(i, self.state.rho_at(&self.net, i, t), t, again);
            }
            fired += 1;
            self.stats.spikes += 1;
            let refr = self.net.pop(i).refractory_s;
            if refr > 0.0 {
                self.refractory_ends
                    .push(Reverse(((t + refr).to_bits(), i as u32)));
            }
            if let Some(r) = rec.as_deref_mut() {
                r.record(self.state.t_s, i as u32, self.net.population_of()[i]);
            }
        }
        if fired > 0 {
            self.stats.instants += 1;
        }
        self.audit_armed = true;
        Ok(())
    }

    /// Fires every feedforward pool member due now, lowest threshold first, pool by pool
    /// (their coordinates are apart, so the order between pools does not matter). Returns
    /// how many fired.
    fn fire_pools(&mut self, cap: usize, mut rec: Option<&mut SpikeRecorder>) -> Result<usize> {
        let t = self.state.t_s;
        let mut fired = 0usize;
        for k in 0..self.pools.len() {
            self.pools[k].release(t, &self.state);
            while let Some(pos) = self.pools[k].due(self.state.z.as_slice()) {
                if fired >= cap {
                    return Err(SpindleError::EngineRunaway {
                        time_s: t,
                        detail: format!("{fired} pool spikes at one instant"),
                    });
                }
                let i = self.pools[k].neuron(pos);
                self.state.spike(&self.net, i);
                self.pools[k].fired(pos, t);
                fired += 1;
                self.stats.spikes += 1;
                if let Some(r) = rec.as_deref_mut() {
                    r.record(t, i as u32, self.net.population_of()[i]);
                }
            }
        }
        Ok(fired)
    }

    /// [`EventOptions::audit_instants`]: a spike is at most `time_tol_s` late, so at an
    /// instant no neuron's scaled margin may exceed its slope times `time_tol_s` (twice that,
    /// plus rounding), unless its refractory period ended just now (it may have risen past
    /// threshold while refractory). Not applied at the first instant of a run or the first
    /// after a silencing change (`audit_armed`): a neuron may start, or be let go, above
    /// threshold.
    fn audit_instant(&self) -> Result<()> {
        let (net, state, t) = (&self.net, &self.state, self.state.t_s);
        let mut z_read = DVector::zeros(self.z_read.len());
        let mut w = DVector::zeros(state.z.len());
        let mut v_read = DVector::zeros(self.v_read.len());
        Self::read(&self.basis, &state.z, &mut z_read);
        self.flow
            .velocity(state.z.as_slice(), self.b.as_slice(), w.as_mut_slice());
        Self::read(&self.basis, &w, &mut v_read);
        let slack = 1e-10 * (kernels::norm(z_read.as_slice()) + 1.0);
        for i in 0..net.neurons() {
            let refr = net.pop(i).refractory_s;
            let released_now = refr > 0.0 && t - (state.last_spike_s(i) + refr) < 1e-9;
            if !state.eligible(net, i, t) || released_now {
                continue;
            }
            let reset = state.reset_term(net, i, t);
            let margin = Self::margin_given_reset(net, &z_read, i, reset);
            let slope = Self::slope_with(net, &v_read, i, reset);
            let allowed = 2.0 * slope.max(0.0) * self.opts.time_tol_s + slack;
            if margin > allowed {
                return Err(SpindleError::EngineAudit {
                    time_s: t,
                    detail: format!(
                        "neuron {i} is {margin:.3e} above threshold (scaled), {allowed:.3e} allowed"
                    ),
                });
            }
        }
        Ok(())
    }

    /// [`Self::furthest_above_tree`] when only `cand` can be at or above threshold (the
    /// others proven below by the substep that located this crossing): the same answer.
    fn furthest_above_list(&mut self) -> Option<(usize, f64)> {
        self.stats.voltage_evals += self.cand.len() as u64;
        let ids = self.cand.iter().map(|&c| c as usize);
        furthest_above_among(&self.net, &self.state, &self.z_read, ids)
    }

    /// The eligible neuron furthest above threshold (largest V_i − T_i ≥ 0, ties to the lowest
    /// index, as the scan decides it), by best-first search: after a large kick many
    /// neurons can be above threshold at once, and only the furthest matters.
    fn furthest_above_tree(&mut self) -> Option<(usize, f64)> {
        let tree = self.tree.as_mut().expect("tree search has a tree");
        let (net, state, z_read) = (&self.net, &self.state, &self.z_read);
        let t = state.t_s;
        let mut best: Option<(usize, f64)> = None;
        let q = MaxQuery {
            t_rho: t,
            floor: 0.0,
            by_excess: true,
            proofs: self.opts.keep_blind_proofs,
        };
        tree.max_exact(z_read.as_slice(), q, &mut self.stats, |i| {
            if !state.eligible(net, i, t) {
                return None;
            }
            let ex = state.voltage(net, z_read, i) - net.thresholds()[i];
            if ex >= 0.0 && best.is_none_or(|(bi, bx)| ex > bx || (ex == bx && i < bi)) {
                best = Some((i, ex));
            }
            Some(ex)
        });
        best
    }

    /// Scaled margin of neuron i with z̃ = `z_read`, its trace evaluated at `t_rho`.
    #[inline]
    fn scaled_margin(
        net: &LatentNetwork,
        state: &LatentState,
        z_read: &DVector<f64>,
        i: usize,
        t_rho: f64,
    ) -> f64 {
        Self::margin_given_reset(net, z_read, i, state.reset_term(net, i, t_rho))
    }

    /// [`Self::scaled_margin`] with the reset term κρ_i already evaluated (the same number,
    /// so callers that need it twice at one time pay for one exponential).
    #[inline]
    fn margin_given_reset(net: &LatentNetwork, z_read: &DVector<f64>, i: usize, reset: f64) -> f64 {
        let v = readout_dot(net, i, z_read) - reset;
        (v - net.thresholds()[i]) / net.readout_norms()[i]
    }

    /// B(h) in scaled units for the current w = ż and its readout part, plus rounding slack.
    fn bound(&self, h: f64, wn: f64, v_read_norm: f64, z_read_norm: f64) -> f64 {
        let phi = self.net.f_norm();
        h * v_read_norm
            + self.net.uf_norm() * wn * expm1_minus_x(phi * h) / (phi * phi)
            + 1e-12 * z_read_norm
            + f64::MIN_POSITIVE
    }

    /// Sets `a_read` = UᵀFw (w = ż in `w`, ‖w‖ = `wn`) and returns the drift δ ≥
    /// ‖UᵀF(e^{Fσ} − I)w‖ for σ ≤ `horizon`: the readout's second derivative UᵀFe^{Fσ}w is
    /// UᵀFw + that, so neuron i's scaled margin has curvature ≤ ũ_iᵀUᵀFw + δ (ũ_i unit).
    /// The 1e-10 covers the rounding of UᵀFw and of ũ_iᵀUᵀFw (their size can be far below
    /// ‖UᵀF‖‖w‖) and of e^x − 1, whose cancellation costs less than 1e-15 (cheaper than expm1).
    /// Also returns the spread ‖w‖(e^{φh} − 1)(1 + 1e-9), δ/‖UᵀF‖ without the rounding
    /// allowance, from which the span groups take their own drift (`spans`).
    fn curvature(&mut self, wn: f64, horizon: f64) -> (f64, f64) {
        Self::read(&self.basis_f, &self.w, &mut self.a_read);
        let grown = (self.net.f_norm() * horizon).exp() - 1.0;
        let drift = self.net.uf_norm() * wn * (grown + 1e-10) * (1.0 + 1e-9);
        (drift, wn * grown * (1.0 + 1e-9))
    }

    /// The part of δ that covers rounding, ‖UᵀF‖‖w‖·1e-10(1 + 1e-9).
    fn rounding(&self, wn: f64) -> f64 {
        self.net.uf_norm() * wn * 1e-10 * (1.0 + 1e-9)
    }

    /// w = F z + b for z = `z` and its readout `v_read` = Uᵀw; returns ‖w‖ (‖Uᵀw‖ is the
    /// caller's to take: the refinement does not need it).
    fn velocity(&mut self, z_index: Option<usize>) -> f64 {
        self.w_current = z_index.is_none();
        let z = match z_index {
            Some(k) => &self.states[k],
            None => &self.state.z,
        };
        self.flow
            .velocity(z.as_slice(), self.b.as_slice(), self.w.as_mut_slice());
        Self::read(&self.basis, &self.w, &mut self.v_read);
        kernels::norm(self.w.as_slice())
    }

    /// One substep from the current time: choose a length, prove the non-candidates safe
    /// over it, and resolve the candidates (second-order advancement if few, bisection if
    /// many). Ends at the substep's end or at a spike time.
    fn substep(&mut self, t_end_s: f64) {
        self.stats.substeps += 1;
        let t = self.state.t_s;
        self.t_step_s = t;
        let tol = self.opts.time_tol_s;
        // The step may not run past the end of the call, a refractory end or a pool spike.
        self.release(t, false);
        let mut t_stop = t_end_s;
        if let Some(&Reverse((bits, _))) = self.refractory_ends.peek() {
            t_stop = t_stop.min(f64::from_bits(bits));
        }
        for pool in self.pools.iter_mut() {
            pool.release(t, &self.state);
            let next = pool.next_spike(t, self.state.z.as_slice(), self.b.as_slice(), 0.5 * tol);
            t_stop = t_stop.min(next);
        }
        let h_lim = t_stop - t;
        let full = h_lim.min(self.h0);

        if !std::mem::take(&mut self.z_read_current) {
            self.update_z_read();
        }
        let wn = self.velocity(None);
        let vn = kernels::norm(self.v_read.as_slice());
        let (drift, spread) = self.curvature(wn, full);
        // The dense path's common curvature (≥ every neuron's); the roots take each neuron's
        // own ũᵀã plus its group's drift.
        let an = kernels::norm(self.a_read.as_slice());
        let curv = an + drift;
        let zn = kernels::norm(self.z_read.as_slice());
        let slack = 1e-12 * zn;

        // Length and list in one query: the step ends where the (limit + 1)-th neuron's own
        // bound could first reach threshold, and lists those that could before.
        let rounding = self.rounding(wn);
        for g in 0..self.drifts.len() {
            self.drifts[g] = self.spans.group_drift(g, spread, rounding, drift);
        }
        let h_first = self.first_crossings(t, full, slack, (zn, vn, an));
        let tau = if h_first >= full || h_first >= 64.0 * tol {
            self.many_candidates = false;
            h_first.min(full)
        } else {
            self.dense_step(t, full, curv, slack)
        };
        let (h, t_new) = if tau >= h_lim {
            (h_lim, t_stop)
        } else {
            (tau, t + tau)
        };
        // At a refractory end a neuron becomes eligible, possibly above threshold.
        self.end_proven = t_new < t_stop || t_stop >= t_end_s;

        if self.many_candidates {
            self.stats.bisected_substeps += 1;
            self.states[0].copy_from(&self.state.z);
            if let Some(tf) = self.search(t, h, 0) {
                self.state.z.copy_from(&self.z_fire);
                // Sums of halves may round past the step's end.
                self.state.t_s = tf.min(t_new);
                self.end_proven = false;
                return;
            }
        } else if !self.cand.is_empty() {
            self.stats.refined_substeps += 1;
            if let Some(tf) = self.refine(t, t_new, h, wn) {
                self.state.z.copy_from(&self.z_fire);
                self.state.t_s = tf;
                self.end_proven = false;
                self.fired_from_list = true;
                return;
            }
        }
        if self.w_current {
            // No refinement or bisection moved `w` off the substep's start: the series
            // starts from it, as it would from its own product.
            self.flow
                .advance_from(&mut self.state.z, &self.b, h, self.w.as_slice());
        } else {
            self.flow.advance(&mut self.state.z, &self.b, h);
        }
        self.state.t_s = t_new;
        // Stopped at a refractory end: only the list and the released can be at threshold.
        self.fired_from_list = !self.end_proven && !self.many_candidates;
    }

    /// A dense cap of readouts, more than the limit about to cross within 64 `time_tol_s`:
    /// the length from the leader's bound, shortened by Newton on the extrapolated maximum
    /// and halving, then bisection if the list is still too long. Returns the length and
    /// leaves `cand` / `many_candidates` set.
    fn dense_step(&mut self, t: f64, full: f64, curv: f64, slack: f64) -> f64 {
        let tol = self.opts.time_tol_s;
        let (m_lead, lead) = self.leading_margin(t, t, false);
        let mut tau = match lead {
            None => full,
            Some(i) => {
                let slope = self.margin_slope(i, t);
                quadratic_root(m_lead.min(0.0), slope, curv).min(full)
            }
        };
        tau = tau.max(tol.min(full));
        self.collect_candidates(t, tau, curv, slack);
        if self.many_candidates {
            self.stats.shortened_substeps += 1;
        }
        if self.many_candidates && lead.is_some() {
            // Directions other than the leader's reach threshold first (a dense cap of
            // readouts): g(τ) = max_i m_i(z̃ + τUᵀw) is convex and piecewise linear, so Newton
            // from the right walks down to its root, the first linearised crossing of anyone.
            for _ in 0..4 {
                self.z_read_far.copy_from(&self.z_read);
                self.z_read_far.axpy(tau, &self.v_read, 1.0);
                let (g, arg) = self.leading_margin(t, t, true);
                let Some(i) = arg else { break };
                let slope = self.margin_slope(i, t);
                if g <= 0.0 || slope <= 0.0 {
                    break;
                }
                tau = (tau - g / slope).max(tol.min(full));
            }
            self.collect_candidates(t, tau, curv, slack);
        }
        // Still too many: shorter steps; give up halving near the tolerance.
        while self.many_candidates && tau > 64.0 * tol {
            tau *= 0.5;
            self.collect_candidates(t, tau, curv, slack);
        }
        tau
    }

    /// C_i = ũ_iᵀ`a_read` + `drift`, neuron i's curvature bound.
    #[inline]
    fn own_curvature(&self, i: usize, drift: f64) -> f64 {
        Self::curvature_with(&self.net, &self.a_read, i, drift)
    }

    /// [`Self::own_curvature`] for a readout acceleration `a_read` other than the stepper's.
    #[inline]
    fn curvature_with(net: &LatentNetwork, a_read: &DVector<f64>, i: usize, drift: f64) -> f64 {
        readout_dot(net, i, a_read) / net.readout_norms()[i] + drift
    }

    /// Step length and candidate list of a substep from the neurons' own bounds: h is the
    /// smallest of `full` and, per population, the (limit + 1)-th smallest root; `cand` gets
    /// every eligible neuron whose root is < h. Every other neuron is proven below threshold
    /// over [t, t + h] by its own bound. Scan and tree give the same h and the same set.
    /// `norms`: ‖z̃‖, ‖ṽ‖ and ‖ã‖ at t.
    fn first_crossings(&mut self, t: f64, full: f64, slack: f64, norms: (f64, f64, f64)) -> f64 {
        self.cand.clear();
        self.roots.clear();
        let mut h = full;
        // Borrowed field by field, so the tree, the roots and the counters are not moved
        // out and back around every query.
        let own = OwnBounds {
            net: &self.net,
            pooled: &self.pooled,
            state: &self.state,
            z_read: &self.z_read,
            v_read: &self.v_read,
            a_read: &self.a_read,
        };
        if let Some(tree) = self.tree.as_mut() {
            let q = RootQuery {
                horizon: full,
                accel: self.a_read.as_slice(),
                norms,
                drifts: &self.drifts,
                slack,
                t_rho: t,
                limits: &self.root_limits,
                proofs: self.opts.keep_blind_proofs,
            };
            h = tree.first_roots(
                self.z_read.as_slice(),
                self.v_read.as_slice(),
                q,
                &mut self.roots,
                &mut self.stats,
                |i, drift| own.root(i, t, drift, slack),
            );
        } else {
            let pops = self.net.populations().len();
            for p in 0..pops {
                self.pop_roots.clear();
                for i in 0..self.net.neurons() {
                    if self.net.population_of()[i] as usize != p {
                        continue;
                    }
                    self.stats.voltage_evals += 1;
                    let drift = self.drifts[self.spans.group_of(i)];
                    if let Some(r) = own.root(i, t, drift, slack) {
                        if r < full {
                            self.pop_roots.push(r);
                            self.roots.push((i as u32, r));
                        }
                    }
                }
                let k = self.root_limits[p] + 1;
                if self.pop_roots.len() >= k {
                    let (_, kth, _) = self.pop_roots.select_nth_unstable_by(k - 1, f64::total_cmp);
                    h = h.min(*kth);
                }
            }
        }
        for &(i, r) in &self.roots {
            if r < h {
                self.cand.push(i);
            }
        }
        h
    }

    /// d/dτ upper bound of neuron i's scaled margin from the current z̃ (readout velocity
    /// `v_read`) and its trace decay.
    fn margin_slope(&self, i: usize, t: f64) -> f64 {
        self.slope_given_reset(i, self.state.reset_term(&self.net, i, t))
    }

    /// [`Self::margin_slope`] with the reset term κρ_i(t) already evaluated.
    #[inline]
    fn slope_given_reset(&self, i: usize, reset: f64) -> f64 {
        Self::slope_with(&self.net, &self.v_read, i, reset)
    }

    /// [`Self::slope_given_reset`] for a readout velocity `v_read` other than the stepper's.
    #[inline]
    fn slope_with(net: &LatentNetwork, v_read: &DVector<f64>, i: usize, reset: f64) -> f64 {
        let nr = net.readout_norms()[i];
        readout_dot(net, i, v_read) / nr + net.pop(i).lambda_rho_per_s * reset / nr
    }

    /// The eligible neuron (eligibility at t) with the largest scaled margin at z̃ (or at the
    /// extrapolated z̃ + τUᵀw in `z_read_far` when `far`), traces at `t_rho`; ties: lowest index.
    fn leading_margin(&mut self, t: f64, t_rho: f64, far: bool) -> (f64, Option<usize>) {
        let (mut best, mut arg) = (f64::NEG_INFINITY, None);
        let z_read = if far { &self.z_read_far } else { &self.z_read };
        match self.opts.search {
            CandidateSearch::Scan => {
                for i in 0..self.net.neurons() {
                    if searchable(&self.pooled, &self.net, &self.state, i, t) {
                        self.stats.voltage_evals += 1;
                        let m = Self::scaled_margin(&self.net, &self.state, z_read, i, t_rho);
                        if m > best {
                            (best, arg) = (m, Some(i));
                        }
                    }
                }
            }
            CandidateSearch::Tree => {
                let tree = self.tree.as_mut().expect("tree search has a tree");
                let (net, state) = (&self.net, &self.state);
                tree.max_exact(
                    z_read.as_slice(),
                    MaxQuery::margin(t_rho),
                    &mut self.stats,
                    |i| {
                        if !state.eligible(net, i, t) {
                            return None;
                        }
                        let m = Self::scaled_margin(net, state, z_read, i, t_rho);
                        if m > best || (m == best && arg.is_some_and(|a| i < a)) {
                            (best, arg) = (m, Some(i));
                        }
                        Some(m)
                    },
                );
            }
        }
        (best, arg)
    }

    /// Candidates for [t, t+τ]: neuron i can only reach threshold there if
    /// max(m_i(z̃), m_i(z̃ + τUᵀw)) + Cτ²/2 ≥ 0, margins with traces at t+τ (each margin is
    /// linear in the extrapolated readout, so its maximum over the step is at an end). Sets
    /// `cand` and `many_candidates`.
    fn collect_candidates(&mut self, t: f64, tau: f64, curv: f64, slack: f64) {
        let lower = -(0.5 * curv * tau * tau + slack);
        self.z_read_far.copy_from(&self.z_read);
        self.z_read_far.axpy(tau, &self.v_read, 1.0);
        self.cand.clear();
        let t_rho = t + tau;
        if let Some(tree) = self.tree.as_mut() {
            let (net, state) = (&self.net, &self.state);
            // Each end on its own may hold at most the limit, so that an early cut-off
            // always means the union is over the limit too (as the scan decides it).
            let q = Collect {
                lower,
                t_rho,
                limits: &self.list_limits,
            };
            let complete = tree.collect_pair(
                self.z_read.as_slice(),
                self.z_read_far.as_slice(),
                q,
                &mut self.cand,
                &mut self.stats,
                |i| state.eligible(net, i, t),
            );
            // Each neuron is listed at most once, and every use of the list (a minimum, a
            // maximum, an any) is independent of its order: no sort needed.
            if !complete {
                // Too many already: the list is not used (the tree answers instead).
                self.cand.clear();
                self.many_candidates = true;
                return;
            }
        } else {
            self.cand.extend(0..self.net.neurons() as u32);
        }
        let (net, state, near, far) = (&self.net, &self.state, &self.z_read, &self.z_read_far);
        let (stats, pooled) = (&mut self.stats, &self.pooled);
        self.cand.retain(|&c| {
            let i = c as usize;
            searchable(pooled, net, state, i, t) && {
                stats.voltage_evals += 2;
                let reset = state.reset_term(net, i, t_rho);
                Self::margin_given_reset(net, near, i, reset)
                    .max(Self::margin_given_reset(net, far, i, reset))
                    >= lower
            }
        });
        let counts = &mut self.list_counts;
        counts.iter_mut().for_each(|c| *c = 0);
        for &c in &self.cand {
            counts[net.population_of()[c as usize] as usize] += 1;
        }
        self.many_candidates = counts.iter().zip(&self.list_limits).any(|(c, l)| c > l);
    }

    /// Largest scaled margin among the candidates for z̃ = `z_read`, traces taken at `t_rho` (the
    /// end of the sub-interval: the relaxation). Few candidates are tested one by one; many (a dense
    /// cap of directions near the maximum) through the tree over all eligible neurons, which
    /// only adds neurons already proven safe, so the answer can only be more cautious.
    fn max_candidate_margin(&mut self, t_rho: f64) -> f64 {
        let use_list = !self.many_candidates || self.tree.is_none();
        if use_list {
            self.stats.voltage_evals += self.cand.len() as u64;
            let (net, state, z_read) = (&self.net, &self.state, &self.z_read);
            self.cand
                .iter()
                .map(|&c| Self::scaled_margin(net, state, z_read, c as usize, t_rho))
                .fold(f64::NEG_INFINITY, f64::max)
        } else {
            let t0 = self.t_step_s;
            let tree = self.tree.as_mut().expect("checked above");
            let (net, state, z_read) = (&self.net, &self.state, &self.z_read);
            tree.max_exact(
                z_read.as_slice(),
                MaxQuery::margin(t_rho),
                &mut self.stats,
                |i| {
                    state
                        .eligible(net, i, t0)
                        .then(|| Self::scaled_margin(net, state, z_read, i, t_rho))
                },
            )
        }
    }

    /// First crossing of a (short, complete) candidate list in [t, t+h] by conservative
    /// advancement on a second-order bound. With w = ż(s), ũ_c the unit readout and C_c its
    /// curvature bound ([`Self::own_curvature`], drift over the horizon t+h−s), the scaled
    /// margin obeys m_c(s+τ) ≤ m_c(s) + τ(ũ_cᵀUᵀw + κρ_c λ/‖Uᵀa_c‖) + C_cτ²/2 (the trace term uses
    /// e^{−x} ≥ 1 − x), so the smallest positive root over the candidates is a provably safe
    /// advance. Near a crossing this is a Newton step from the safe side and converges
    /// quadratically; once the safe advance is below `time_tol_s` the state is moved by
    /// `time_tol_s` and fires there if some candidate is at or above threshold.
    ///
    /// `wn` = ‖w‖ at the substep's start, where `w`, `v_read` and `z_read` still hold that
    /// state's numbers: the first iteration reuses them.
    fn refine(&mut self, t: f64, t_stop: f64, h: f64, wn: f64) -> Option<f64> {
        let tol = self.opts.time_tol_s;
        let t_end = t + h;
        let mut s = t;
        self.states[0].copy_from(&self.state.z);
        let mut wn = Some(wn);
        loop {
            self.stats.root_iters += 1;
            let wn = match wn.take() {
                Some(wn) => wn,
                None => {
                    let wn = self.velocity(Some(0));
                    Self::read(&self.basis, &self.states[0], &mut self.z_read);
                    wn
                }
            };
            let rem = t_end - s;
            let (drift, spread) = self.curvature(wn, rem);
            let rounding = self.rounding(wn);
            let slack = 1e-12 * kernels::norm(self.z_read.as_slice());
            let mut tau = f64::INFINITY;
            self.stats.voltage_evals += self.cand.len() as u64;
            for &c in &self.cand {
                let i = c as usize;
                let reset = self.state.reset_term(&self.net, i, s);
                let m =
                    (Self::margin_given_reset(&self.net, &self.z_read, i, reset) + slack).min(0.0);
                // A neuron in a smaller span drifts only as that span's dynamics allow.
                let own_drift = self.spans.drift(i, spread, rounding, drift);
                tau = tau.min(quadratic_root(
                    m,
                    self.slope_given_reset(i, reset),
                    self.own_curvature(i, own_drift),
                ));
            }
            if s + tau >= t_end {
                return None;
            }
            let step = if tau > tol { tau } else { tol.min(rem) };
            // w = ż at states[0] is still in `w`: the series starts from it.
            self.flow
                .advance_from(&mut self.states[0], &self.b, step, self.w.as_slice());
            s += step;
            if s >= t_end {
                // Moved by the tolerance onto the end without a proof: check there.
                self.end_proven = false;
                return None;
            }
            if tau <= tol {
                // Within the tolerance of a possible crossing: fire if someone is over.
                Self::read(&self.basis, &self.states[0], &mut self.z_read);
                self.stats.voltage_evals += self.cand.len() as u64;
                let over = self.cand.iter().any(|&c| {
                    Self::scaled_margin(&self.net, &self.state, &self.z_read, c as usize, s) >= 0.0
                });
                if over {
                    self.z_fire.copy_from(&self.states[0]);
                    return Some(s.min(t_stop));
                }
            }
        }
    }

    /// First crossing among the candidates in [s, s+len], with states[depth] = z(s).
    /// On success z at the crossing is in `z_fire` and its time is returned.
    fn search(&mut self, s: f64, len: f64, depth: usize) -> Option<f64> {
        self.stats.root_iters += 1;
        let wn = self.velocity(Some(depth));
        let v_read_norm = kernels::norm(self.v_read.as_slice());
        Self::read(&self.basis, &self.states[depth], &mut self.z_read);
        let z_read_norm = kernels::norm(self.z_read.as_slice());
        let bnd = self.bound(len, wn, v_read_norm, z_read_norm);
        if self.max_candidate_margin(s + len) + bnd < 0.0 {
            return None;
        }
        let deepest = depth + 2 >= self.states.len();
        let (lower, upper) = self.states.split_at_mut(depth + 1);
        let (zs, znext) = (&lower[depth], &mut upper[0]);
        if len <= self.opts.time_tol_s || deepest {
            znext.copy_from(zs);
            self.flow.advance(znext, &self.b, len);
            Self::read(&self.basis, znext, &mut self.z_read);
            let t_end = s + len;
            if self.max_candidate_margin(t_end) >= 0.0 {
                self.z_fire.copy_from(&self.states[depth + 1]);
                return Some(t_end);
            }
            return None;
        }
        let half = 0.5 * len;
        znext.copy_from(zs);
        if let Some(tf) = self.search(s, half, depth + 1) {
            return Some(tf);
        }
        let (lower, upper) = self.states.split_at_mut(depth + 1);
        upper[0].copy_from(&lower[depth]);
        self.flow.advance(&mut upper[0], &self.b, half);
        self.search(s + half, half, depth + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::bench::standard_network;
    use crate::network::latent::Population;

    /// The benchmark network of `n` neurons with even neurons in a population refractory for
    /// 4 ms and odd ones free: (the compiled benchmark, the two-population network).
    fn alternating_refractory(n: usize) -> (crate::network::latent::CompiledScn, LatentNetwork) {
        let base = standard_network(n, 3).unwrap();
        let net0 = &base.network;
        let kappa = net0.populations()[0].kappa;
        let pops = vec![
            Population {
                refractory_s: 4e-3,
                ..Population::new("refractory", 20.0, kappa)
            },
            Population::new("free", 20.0, kappa),
        ];
        let net = LatentNetwork::new(
            net0.f().clone(),
            net0.readout().clone(),
            net0.jumps().clone(),
            net0.thresholds().to_vec(),
            (0..n).map(|i| (i % 2) as u8).collect(),
            pops,
        )
        .unwrap();
        (base, net)
    }

    /// The tree's eligibility flags (refractory ends, silencing switched mid-run, one neuron
    /// and the whole mask) prune exactly what the scan skips: identical spikes and substeps.
    #[test]
    fn refractory_and_silencing_flags_keep_tree_equal_to_scan() {
        let n = 300;
        let (base, net) = alternating_refractory(n);
        let mut runs = Vec::new();
        for search in [CandidateSearch::Scan, CandidateSearch::Tree] {
            let opts = EventOptions {
                search,
                ..EventOptions::default()
            };
            let mut sim = EventSim::new(net.clone(), base.z0.clone(), opts).unwrap();
            sim.set_input(base.b.clone()).unwrap();
            let mut rec = SpikeRecorder::new();
            sim.advance(0.2, Some(&mut rec)).unwrap();
            let mask: Vec<bool> = (0..n).map(|i| i % 3 == 0).collect();
            sim.set_silenced_mask(&mask).unwrap();
            sim.advance(0.4, Some(&mut rec)).unwrap();
            sim.set_silenced(3, false).unwrap();
            sim.set_silenced(4, true).unwrap();
            sim.advance(0.6, Some(&mut rec)).unwrap();
            let cleared: Vec<bool> = mask.iter().map(|_| false).collect();
            sim.set_silenced_mask(&cleared).unwrap();
            sim.advance(0.8, Some(&mut rec)).unwrap();
            runs.push((rec, sim.stats()));
        }
        let ((a, sa), (b, sb)) = (&runs[0], &runs[1]);
        assert!(a.total() > 300, "{}", a.total());
        assert_eq!(a.neurons(), b.neurons());
        assert_eq!(a.times_s(), b.times_s());
        assert_eq!(sa.substeps, sb.substeps);
        // Silenced neurons stayed silent while silenced.
        for (&t, &i) in a.times_s().iter().zip(a.neurons()) {
            if (0.2..0.6).contains(&t) && i % 3 == 0 && i != 3 {
                panic!("silenced neuron {i} fired at {t}");
            }
        }
    }

    /// The audit passes a correct run (refractory pools included) and catches a neuron put
    /// past threshold behind the engine's back.
    #[test]
    fn the_instant_audit_passes_the_engine_and_catches_a_skipped_crossing() {
        let n = 300;
        let (base, net) = alternating_refractory(n);
        let opts = EventOptions {
            audit_instants: true,
            ..EventOptions::default()
        };
        let mut sim = EventSim::new(net, base.z0.clone(), opts).unwrap();
        sim.set_input(base.b.clone()).unwrap();
        sim.advance(0.3, None).unwrap();
        assert!(sim.stats().instants > 200, "{:?}", sim.stats());
        sim.audit_instant().unwrap();
        // Lift neuron 1 (no refractory period) a tenth of its threshold above it.
        let i = 1;
        let v = sim.voltages()[i];
        let th = sim.network().thresholds()[i];
        // dV_i/dz is column i of the readout: move z along it.
        let g = sim.network().readout().column(i).into_owned();
        let lift = (1.1 * th - v) / g.norm_squared();
        sim.state.z += &g * lift;
        assert!(sim.voltages()[i] > th);
        match sim.audit_instant() {
            Err(SpindleError::EngineAudit { detail, .. }) => {
                assert!(detail.contains("neuron"), "{detail}")
            }
            other => panic!("expected an audit failure, got {other:?}"),
        }
        // Lifted again while silenced, then let go: the caller changed the state and the
        // eligibility, not the engine's bounds, so the next instant fires unaudited.
        sim.set_silenced(i, true).unwrap();
        sim.advance(0.31, None).unwrap();
        let v = sim.voltages()[i];
        sim.state.z += &g * ((1.1 * th - v) / g.norm_squared());
        sim.set_silenced(i, false).unwrap();
        sim.advance(0.32, None).unwrap();
    }
}
