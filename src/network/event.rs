//! Event-driven simulation of a [`LatentNetwork`]: exact between spikes, spike times located
//! to `time_tol_s` (default 1e-12 s) by steps that are proven crossing-free.
//!
//! **Bounds.** Work in scaled margins m_i = (a_iᵀz − κρ_i − T_i)/‖Uᵀa_i‖ (U: orthonormal
//! basis of the readout span, z̃ = Uᵀz); neuron i fires when m_i ≥ 0. Over a substep from s
//! with w = ż(s) = F z(s) + b and φ ≥ ‖F‖₂, ż(s+τ) = e^{Fτ}w, so
//!
//! ```text
//!   first order:  ‖Uᵀ(z(s+τ) − z(s))‖ ≤ τ‖Uᵀw‖ + ‖UᵀF‖₂‖w‖(e^{φτ} − 1 − φτ)/φ²
//!   second order: Uᵀz(s+τ) = z̃ + τUᵀw + r,  ‖r‖ ≤ Cτ²/2,  C = ‖UᵀF‖₂‖w‖e^{φh}  (τ ≤ h)
//! ```
//!
//! (the Grönwall form (e^{φτ} − 1)/φ·‖w‖ is looser still). ρ only decays, so
//! −κρ_i(s+τ) ≤ −κρ_i(s+h), and κρ_i(s+τ) ≥ κρ_i(s)(1 − λτ) for a linear bound.
//!
//! **Step.** After the spikes of an instant, the leading neuron (largest margin) gives the
//! step h: the first root of its second-order bound m + τ·slope + Cτ²/2, cut at h₀ ≤ 1/‖F‖,
//! at the end of the call and at refractory ends. Since each margin is linear in the
//! extrapolated readout z̃ + τUᵀw, neuron i can only fire in [s, s+h] if
//! max(m_i(z̃), m_i(z̃ + hUᵀw)) + Ch²/2 ≥ 0 (traces at s+h): these are the candidates, all
//! others are proven silent over the step. No candidates: take the step exactly.
//!
//! **Locating the spike.** Few candidates (≤ `max_list_candidates`): advance by the smallest
//! root of the candidates' second-order bounds, recomputed from each new state. Each advance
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
//! is applied, and all neurons are checked again, until none is at or above threshold.
//!
//! **Candidate search.** [`CandidateSearch::Scan`] evaluates all N voltages (O(N·d));
//! [`CandidateSearch::Tree`] keeps one cone tree per population over the unit readout
//! directions, with threshold and self-reset-trace bounds per node, so the leading margin and
//! the candidates cost O(d log N) plus the neurons actually near threshold. Both give the
//! same spikes (tested).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::latent::{check_input, furthest_above_scan, LatentNetwork, LatentState, Propagator};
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
}

impl Default for EventOptions {
    fn default() -> Self {
        EventOptions {
            time_tol_s: 1e-12,
            max_step_s: 1.0 / 64.0,
            search: CandidateSearch::Tree,
            max_spikes_per_instant: 0,
            max_list_candidates: 24,
        }
    }
}

/// What the simulation cost so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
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
    /// Tree nodes visited.
    pub tree_nodes: u64,
    /// Substeps whose candidates were resolved by second-order advancement (few candidates).
    pub refined_substeps: u64,
    /// Substeps resolved by bisection over the tree (many candidates).
    pub bisected_substeps: u64,
    /// Substeps shortened because the first length had too many candidates (dense caps).
    pub shortened_substeps: u64,
}

const LEAF_SIZE: usize = 8;
/// Most candidates a substep lists from the neurons' own bounds (per population).
const ROOT_LIST: usize = 1;
const NONE: u32 = u32::MAX;

#[derive(Debug, Clone)]
struct Node {
    lo: u32,
    hi: u32,
    left: u32,
    right: u32,
    parent: u32,
    cos_a: f64,
    sin_a: f64,
    theta_min: f64,
    /// min and max over the node of c_i R_i (the trace term, see [`ReadoutTree`]).
    trace_min: f64,
    trace_max: f64,
}

/// Cone tree over the unit readout directions u_i = Uᵀa_i/‖Uᵀa_i‖ of one population, with
/// offsets θ_i = T_i/‖Uᵀa_i‖ and trace terms κρ_i(t)/‖Uᵀa_i‖ = c_i R_i e^{−λ(t − t_base)}
/// (all traces of a population decay at the same rate, so R_i only changes at i's spikes).
/// For a node (cone of half-angle α about ĉ, z̃ at angle β from ĉ) every scaled margin is
/// ≤ ‖z̃‖cos(max(0, β − α)) − min θ − e^{−λ(t − t_base)} min c R. Near the maximum this is
/// much tighter than a ball bound, and including the traces matters because they (κρ ≈ 1 %
/// of a decoder norm) dwarf the margin differences between neighbouring directions.
///
/// **Own span.** The cones live in the span of the population's own directions (an
/// orthonormal basis P, d × d_p; d_p = 2 for a planar recurrent layer, 1 per pool axis),
/// and z̃ enters the node bounds only as Pᵀz̃: uᵀz̃ = (Pᵀu)ᵀ(Pᵀz̃) for u in the span, so the
/// part of the error that lies along other populations' readouts (an afferent error seen by
/// the recurrent tree, say) no longer loosens the bound, and a population that cannot fire
/// is dismissed at its root. The leaves still score uᵀz̃ in full coordinates, so the set of
/// neurons a query returns is the same as without the projection; only fewer nodes are
/// visited. The bound's rounding allowance is relative to the full ‖z̃‖ and also covers how
/// far the directions stick out of the computed span.
#[derive(Debug, Clone)]
struct ReadoutTree {
    /// Index of the population.
    population: usize,
    d: usize,
    /// Dimension d_p of the population's span.
    dp: usize,
    /// Pᵀ, d_p × d, row-major (P[k][j] at j·d + k); `None` when the span is everything.
    proj: Option<Vec<f64>>,
    /// Relative rounding allowance of the node bounds (times the full ‖z̃‖).
    tol: f64,
    lambda: f64,
    t_base: f64,
    nodes: Vec<Node>,
    /// Cone axes, d_p numbers per node.
    centers: Vec<f64>,
    ids: Vec<u32>,
    /// Unit directions in full coordinates, d per position.
    dirs: Vec<f64>,
    theta: Vec<f64>,
    coef: Vec<f64>,
    trace: Vec<f64>,
    leaf_of: Vec<u32>,
    /// Smallest and largest readout norm ‖Uᵀa_i‖ of the population (excess = norm × margin).
    norm_range: (f64, f64),
}

/// A candidate query: upper scaled margins ≥ `lower`, traces at `t_rho`, stop once some
/// population has more than `limits[population]`.
#[derive(Debug, Clone, Copy)]
struct Collect<'a> {
    lower: f64,
    t_rho: f64,
    limits: &'a [usize],
}

/// z̃ as one tree's node bounds see it: Pᵀz̃ and its norm, the full norm for the allowance.
#[derive(Debug, Clone, Default)]
struct Projected {
    zp: Vec<f64>,
    zpn: f64,
    full: f64,
}

/// One tree per population, and where each neuron sits.
#[derive(Debug, Clone)]
struct Forest {
    trees: Vec<ReadoutTree>,
    /// (tree, position) of each neuron.
    place: Vec<(u32, u32)>,
    /// Depth-first stack of (node, its bound when pushed).
    stack: Vec<(u32, f64)>,
    near: Projected,
    far: Projected,
    /// Max-heap of (root bits, neuron) kept by [`Forest::first_roots`].
    kept: BinaryHeap<(u64, u32)>,
    /// Min-heap of (lower bound bits, node or neuron code) of [`Forest::first_roots`].
    frontier: BinaryHeap<Reverse<(u64, u32)>>,
}

/// Orthonormal basis of the span of the unit directions `ids` (rows of `unit`, d each), as
/// (d_p, Pᵀ row-major, largest ‖(I − PPᵀ)u_i‖); `None` for P when the span is all of R^d or
/// the directions do not sit in a smaller span to within 1e-9.
fn population_span(unit: &[f64], ids: &[u32], d: usize) -> (usize, Option<Vec<f64>>, f64) {
    let mut gram = DMatrix::<f64>::zeros(d, d);
    for &i in ids {
        let u = &unit[i as usize * d..(i as usize + 1) * d];
        for r in 0..d {
            for c in 0..d {
                gram[(r, c)] += u[r] * u[c];
            }
        }
    }
    let eig = gram.symmetric_eigen();
    let max = eig.eigenvalues.amax();
    let keep: Vec<usize> = (0..d)
        .filter(|&k| eig.eigenvalues[k] > 1e-12 * max)
        .collect();
    if keep.is_empty() || keep.len() == d {
        return (d, None, 0.0);
    }
    let dp = keep.len();
    let mut p = vec![0.0; d * dp];
    for r in 0..d {
        for (j, &k) in keep.iter().enumerate() {
            p[j * d + r] = eig.eigenvectors[(r, k)];
        }
    }
    let mut worst: f64 = 0.0;
    let mut c = vec![0.0; dp];
    for &i in ids {
        let u = &unit[i as usize * d..(i as usize + 1) * d];
        project(&p, dp, u, &mut c);
        let mut res2 = 0.0;
        for r in 0..d {
            let back: f64 = (0..dp).map(|j| p[j * d + r] * c[j]).sum();
            res2 += (u[r] - back) * (u[r] - back);
        }
        worst = worst.max(res2.sqrt());
    }
    if worst > 1e-9 {
        return (d, None, 0.0);
    }
    (dp, Some(p), worst)
}

/// out = Pᵀv, with Pᵀ given row-major (d_p rows of len(v)).
#[inline]
fn project(pt: &[f64], dp: usize, v: &[f64], out: &mut [f64]) {
    let d = v.len();
    for (j, o) in out[..dp].iter_mut().enumerate() {
        let mut acc = 0.0;
        for (a, b) in pt[j * d..(j + 1) * d].iter().zip(v) {
            acc += a * b;
        }
        *o = acc;
    }
}

impl Projected {
    fn fill(&mut self, tree: &ReadoutTree, zt: &[f64], full: f64) {
        let dp = tree.dp;
        if self.zp.len() < dp {
            self.zp.resize(dp, 0.0);
        }
        let zp = &mut self.zp[..dp];
        match &tree.proj {
            None => zp.copy_from_slice(zt),
            Some(p) => project(p, dp, zt, zp),
        }
        let mut n2 = 0.0;
        for v in zp.iter() {
            n2 += v * v;
        }
        self.zpn = n2.sqrt();
        self.full = full;
    }
}

impl Forest {
    fn build(net: &LatentNetwork) -> Self {
        let d = net.readout_rank();
        let n = net.neurons();
        let ap = net.readout_proj();
        let mut unit = vec![0.0; n * d];
        let mut th = vec![0.0; n];
        for i in 0..n {
            let nr = net.readout_norms()[i];
            for k in 0..d {
                unit[i * d + k] = ap[(k, i)] / nr;
            }
            th[i] = net.thresholds()[i] / nr;
        }
        let mut place = vec![(0, 0); n];
        let mut trees = Vec::new();
        for (p, pop) in net.populations().iter().enumerate() {
            let mut ids: Vec<u32> = (0..n as u32)
                .filter(|&i| net.population_of()[i as usize] as usize == p)
                .collect();
            if ids.is_empty() {
                continue;
            }
            let (dp, proj, resid) = population_span(&unit, &ids, d);
            // Directions as the cones see them: projected and renormalised. A direction's
            // projection has norm ≥ 1 − resid, which the allowance absorbs.
            let mut cone_dirs = vec![0.0; n * dp];
            let mut shortest: f64 = 1.0;
            for &i in &ids {
                let i = i as usize;
                let u = &unit[i * d..(i + 1) * d];
                let c = &mut cone_dirs[i * dp..(i + 1) * dp];
                match &proj {
                    None => c.copy_from_slice(u),
                    Some(pm) => project(pm, dp, u, c),
                }
                let cn = c.iter().map(|v| v * v).sum::<f64>().sqrt();
                shortest = shortest.min(cn);
                if cn > 0.0 {
                    c.iter_mut().for_each(|v| *v /= cn);
                }
            }
            let mut t = ReadoutTree {
                population: p,
                d,
                dp,
                proj,
                tol: 1e-12 + 2.0 * (resid + (1.0 - shortest).max(0.0)),
                lambda: pop.lambda_rho_per_s,
                t_base: 0.0,
                nodes: Vec::new(),
                centers: Vec::new(),
                ids: Vec::new(),
                dirs: Vec::new(),
                theta: Vec::new(),
                coef: Vec::new(),
                trace: vec![0.0; ids.len()],
                leaf_of: vec![0; ids.len()],
                norm_range: ids.iter().fold((f64::INFINITY, 0.0), |(lo, hi), &i| {
                    let nr = net.readout_norms()[i as usize];
                    (lo.min(nr), hi.max(nr))
                }),
            };
            let len = ids.len();
            t.split(&cone_dirs, &th, &mut ids, 0, len, NONE);
            t.dirs = ids
                .iter()
                .flat_map(|&i| unit[i as usize * d..(i as usize + 1) * d].to_vec())
                .collect();
            t.theta = ids.iter().map(|&i| th[i as usize]).collect();
            t.coef = ids
                .iter()
                .map(|&i| pop.kappa / net.readout_norms()[i as usize])
                .collect();
            for (k, nd) in t.nodes.iter().enumerate() {
                if nd.left == NONE {
                    for pos in nd.lo..nd.hi {
                        t.leaf_of[pos as usize] = k as u32;
                    }
                }
            }
            for (pos, &i) in ids.iter().enumerate() {
                place[i as usize] = (trees.len() as u32, pos as u32);
            }
            t.ids = ids;
            trees.push(t);
        }
        Forest {
            trees,
            place,
            stack: Vec::new(),
            near: Projected::default(),
            far: Projected::default(),
            kept: BinaryHeap::new(),
            frontier: BinaryHeap::new(),
        }
    }

    /// Records neuron i's new trace value ρ_i(t) right after its spike at t.
    fn on_spike(&mut self, i: usize, rho: f64, t: f64) {
        let (ti, pos) = self.place[i];
        let tree = &mut self.trees[ti as usize];
        if tree.coef[pos as usize] == 0.0 {
            return;
        }
        // Keep e^{λ(t − t_base)} far from overflow by moving the base now and then.
        if tree.lambda * (t - tree.t_base) > 200.0 {
            tree.rebase(t);
        }
        tree.trace[pos as usize] =
            tree.coef[pos as usize] * rho * (tree.lambda * (t - tree.t_base)).exp();
        let mut k = tree.leaf_of[pos as usize];
        while k != NONE {
            tree.refresh(k as usize);
            k = tree.nodes[k as usize].parent;
        }
    }

    /// The candidates of a substep in one pass: every neuron whose upper scaled margin is
    /// ≥ `lower` at `zt` or at `zt_far` (traces at `t_rho`), appended once to `out`. Returns
    /// false as soon as more than its population's limit pass at either end on its own.
    fn collect_pair(
        &mut self,
        zt: &[f64],
        zt_far: &[f64],
        q: Collect,
        out: &mut Vec<u32>,
        stats: &mut EventStats,
        eligible: impl Fn(usize) -> bool,
    ) -> bool {
        let Collect {
            lower,
            t_rho,
            limits,
        } = q;
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let (zn, zfn) = (norm(zt), norm(zt_far));
        let Forest {
            trees,
            stack,
            near,
            far,
            ..
        } = self;
        for tree in trees.iter() {
            let limit = limits[tree.population];
            let (mut n_near, mut n_far) = (0usize, 0usize);
            let decay = (-tree.lambda * (t_rho - tree.t_base)).exp();
            near.fill(tree, zt, zn);
            far.fill(tree, zt_far, zfn);
            stack.clear();
            stack.push((0, 0.0));
            while let Some((k, _)) = stack.pop() {
                let k = k as usize;
                stats.tree_nodes += 1;
                if tree.node_bound(k, near, decay) < lower && tree.node_bound(k, far, decay) < lower
                {
                    continue;
                }
                let nd = &tree.nodes[k];
                if nd.left == NONE {
                    for pos in nd.lo as usize..nd.hi as usize {
                        let a = tree.leaf_score(pos, zt, decay) >= lower;
                        let b = tree.leaf_score(pos, zt_far, decay) >= lower;
                        if (a || b) && eligible(tree.ids[pos] as usize) {
                            out.push(tree.ids[pos]);
                            n_near += a as usize;
                            n_far += b as usize;
                        }
                    }
                    if n_near > limit || n_far > limit {
                        return false;
                    }
                } else {
                    stack.push((nd.left, 0.0));
                    stack.push((nd.right, 0.0));
                }
            }
        }
        true
    }

    /// max over eligible i of `exact(i)` by best-first branch and bound, where `exact(i)` is
    /// neuron i's scaled margin (traces at `t_rho`) times its readout norm when `by_excess`
    /// (the voltage excess V_i − T_i), the margin itself otherwise. Only values ≥ `floor`
    /// matter: the result is max(floor, the largest value), −∞ floor for a plain maximum.
    fn max_exact(
        &mut self,
        zt: &[f64],
        q: MaxQuery,
        stats: &mut EventStats,
        mut exact: impl FnMut(usize) -> Option<f64>,
    ) -> f64 {
        let znorm = zt.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut best = q.floor;
        let Forest {
            trees, stack, near, ..
        } = self;
        for tree in trees.iter() {
            let decay = (-tree.lambda * (q.t_rho - tree.t_base)).exp();
            // Upper bound of norm × m over the population, given an upper bound of m.
            let (w_lo, w_hi) = if q.by_excess {
                tree.norm_range
            } else {
                (1.0, 1.0)
            };
            let weigh = |m: f64| if m >= 0.0 { w_hi * m } else { w_lo * m };
            near.fill(tree, zt, znorm);
            stack.clear();
            stack.push((0, weigh(tree.node_bound(0, near, decay))));
            // A node's bound is computed once, when it is pushed, and compared with the best
            // value known when it is popped.
            while let Some((k, bound)) = stack.pop() {
                let k = k as usize;
                stats.tree_nodes += 1;
                // Strict, so that ties with the best are visited (ties go to the lowest index).
                if bound < best {
                    continue;
                }
                let nd = &tree.nodes[k];
                if nd.left == NONE {
                    for pos in nd.lo as usize..nd.hi as usize {
                        // The leaf score equals the exact margin up to rounding; the
                        // 1e-12 keeps rounding from skipping the true maximum.
                        if weigh(tree.leaf_score(pos, zt, decay) + 1e-12 * znorm) < best {
                            continue;
                        }
                        stats.voltage_evals += 1;
                        if let Some(s) = exact(tree.ids[pos] as usize) {
                            best = best.max(s);
                        }
                    }
                } else {
                    let (l, r) = (nd.left, nd.right);
                    let (bl, br) = (
                        weigh(tree.node_bound(l as usize, near, decay)),
                        weigh(tree.node_bound(r as usize, near, decay)),
                    );
                    // Visit the more promising child first (pushed last); children that
                    // cannot beat the best are not pushed at all.
                    let (first, second) = if bl >= br {
                        ((l, bl), (r, br))
                    } else {
                        ((r, br), (l, bl))
                    };
                    if second.1 >= best {
                        stack.push(second);
                    }
                    if first.1 >= best {
                        stack.push(first);
                    }
                }
            }
        }
        best
    }
}

/// Bits of a root (≥ 0 or −0) that order as the numbers do: −0 becomes +0.
#[inline]
fn order_bits(r: f64) -> u64 {
    (r + 0.0).to_bits()
}

/// A [`Forest::first_roots`] query: own roots (see `EventSim::own_root`) below `horizon`,
/// traces at `t_rho`, at most `limits[population] + 1` kept per population.
#[derive(Debug, Clone, Copy)]
struct RootQuery<'a> {
    horizon: f64,
    curv: f64,
    slack: f64,
    t_rho: f64,
    limits: &'a [usize],
}

impl Forest {
    /// Per population, the `limit + 1` smallest own roots below the running length h (from
    /// `horizon`), by depth-first branch and bound on each node's root lower bound; h drops
    /// to a population's (limit + 1)-th root when it has that many. Appends (neuron, root)
    /// for the roots kept (callers keep those < the returned h) and returns h.
    fn first_roots(
        &mut self,
        zt: &[f64],
        uw: &[f64],
        q: RootQuery,
        out: &mut Vec<(u32, f64)>,
        stats: &mut EventStats,
        mut exact: impl FnMut(usize) -> Option<f64>,
    ) -> f64 {
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let norms = (norm(zt), norm(uw));
        let mut h = q.horizon;
        let Forest {
            trees,
            near,
            far,
            kept,
            frontier,
            ..
        } = self;
        for tree in trees.iter() {
            let keep = q.limits[tree.population].min(ROOT_LIST) + 1;
            let decay = (-tree.lambda * (q.t_rho - tree.t_base)).exp();
            near.fill(tree, zt, norms.0);
            far.fill(tree, uw, norms.1);
            kept.clear();
            // Roots ≥ the cut cannot be among the kept ones.
            let cut = |kept: &BinaryHeap<(u64, u32)>| {
                if kept.len() == keep {
                    h.min(f64::from_bits(kept.peek().expect("full").0))
                } else {
                    h
                }
            };
            // Best first over nodes and single neurons alike (a neuron's code has the top
            // bit set), so exact roots are computed in the order of their lower bounds and
            // the search stops at the first bound that cannot beat the kept ones.
            const ENTRY: u32 = 1 << 31;
            frontier.clear();
            frontier.push(Reverse((
                order_bits(tree.node_root(0, near, far, decay, &q)),
                0,
            )));
            while let Some(Reverse((lb_bits, code))) = frontier.pop() {
                let c = cut(kept);
                if f64::from_bits(lb_bits) >= c {
                    break;
                }
                if code & ENTRY != 0 {
                    let pos = (code & !ENTRY) as usize;
                    stats.voltage_evals += 1;
                    let id = tree.ids[pos];
                    if let Some(r) = exact(id as usize) {
                        if r < c {
                            kept.push((order_bits(r), id));
                            if kept.len() > keep {
                                kept.pop();
                            }
                        }
                    }
                    continue;
                }
                stats.tree_nodes += 1;
                let nd = &tree.nodes[code as usize];
                if nd.left == NONE {
                    for pos in nd.lo..nd.hi {
                        let lb = tree.leaf_root(pos as usize, zt, uw, norms, decay, &q);
                        if lb < c {
                            frontier.push(Reverse((order_bits(lb), pos | ENTRY)));
                        }
                    }
                } else {
                    for child in [nd.left, nd.right] {
                        let lb = tree.node_root(child as usize, near, far, decay, &q);
                        if lb < c {
                            frontier.push(Reverse((order_bits(lb), child)));
                        }
                    }
                }
            }
            if kept.len() == keep {
                h = h.min(f64::from_bits(kept.peek().expect("full").0));
            }
            out.extend(kept.iter().map(|&(bits, id)| (id, f64::from_bits(bits))));
        }
        h
    }
}

/// A [`Forest::max_exact`] query: traces at `t_rho`, values below `floor` are of no interest,
/// and the value is the voltage excess rather than the scaled margin when `by_excess`.
#[derive(Debug, Clone, Copy)]
struct MaxQuery {
    t_rho: f64,
    floor: f64,
    by_excess: bool,
}

impl MaxQuery {
    fn margin(t_rho: f64) -> Self {
        MaxQuery {
            t_rho,
            floor: f64::NEG_INFINITY,
            by_excess: false,
        }
    }
}

impl ReadoutTree {
    /// Builds the node for ids[lo..hi] and returns its index (preorder: parents first).
    /// `unit` holds the cone directions (d_p per neuron).
    fn split(
        &mut self,
        unit: &[f64],
        th: &[f64],
        ids: &mut [u32],
        lo: usize,
        hi: usize,
        parent: u32,
    ) -> u32 {
        let d = self.dp;
        let part = &mut ids[lo..hi];
        let mut c = vec![0.0; d];
        for &i in part.iter() {
            for k in 0..d {
                c[k] += unit[i as usize * d + k];
            }
        }
        // Cone around the normalised mean direction: for unit u within angle α of ĉ and z̃ at
        // angle β from ĉ, uᵀz̃ ≤ ‖z̃‖ cos(max(0, β − α)).
        let cn = c.iter().map(|v| v * v).sum::<f64>().sqrt();
        if cn > 1e-9 {
            for ck in c.iter_mut() {
                *ck /= cn;
            }
        } else {
            c.iter_mut().for_each(|v| *v = 0.0);
            c[0] = 1.0;
        }
        let mut cos_min: f64 = 1.0;
        let mut theta_min = f64::INFINITY;
        for &i in part.iter() {
            let dot: f64 = (0..d).map(|k| unit[i as usize * d + k] * c[k]).sum();
            cos_min = cos_min.min(dot);
            theta_min = theta_min.min(th[i as usize]);
        }
        // Widen α a little against rounding: the bound must stay an upper bound.
        let alpha = (cos_min.clamp(-1.0, 1.0).acos() + 1e-9).min(std::f64::consts::PI);
        let (sin_a, cos_a) = alpha.sin_cos();
        let idx = self.nodes.len() as u32;
        self.nodes.push(Node {
            lo: lo as u32,
            hi: hi as u32,
            left: NONE,
            right: NONE,
            parent,
            cos_a,
            sin_a,
            theta_min,
            trace_min: 0.0,
            trace_max: 0.0,
        });
        self.centers.extend_from_slice(&c);
        if hi - lo > LEAF_SIZE {
            // Split at the median along the coordinate of largest spread.
            let spread = |k: usize| {
                let (mut mn, mut mx) = (f64::INFINITY, f64::NEG_INFINITY);
                for &i in part.iter() {
                    let v = unit[i as usize * d + k];
                    mn = mn.min(v);
                    mx = mx.max(v);
                }
                mx - mn
            };
            let axis = (0..d)
                .max_by(|&a, &b| spread(a).total_cmp(&spread(b)))
                .unwrap_or(0);
            let mid = part.len() / 2;
            if spread(axis) <= 1e-12 {
                // One direction (a pool): split by threshold instead, so that the nodes of
                // the later recruits are dismissed by their θ_min.
                part.select_nth_unstable_by(mid, |&a, &b| {
                    th[a as usize].total_cmp(&th[b as usize]).then(a.cmp(&b))
                });
            } else {
                part.select_nth_unstable_by(mid, |&a, &b| {
                    unit[a as usize * d + axis].total_cmp(&unit[b as usize * d + axis])
                });
            }
            let l = self.split(unit, th, ids, lo, lo + mid, idx);
            let r = self.split(unit, th, ids, lo + mid, hi, idx);
            self.nodes[idx as usize].left = l;
            self.nodes[idx as usize].right = r;
        }
        idx
    }

    fn refresh(&mut self, k: usize) {
        let nd = &self.nodes[k];
        let (lo, hi) = if nd.left == NONE {
            self.trace[nd.lo as usize..nd.hi as usize]
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)))
        } else {
            let (l, r) = (
                &self.nodes[nd.left as usize],
                &self.nodes[nd.right as usize],
            );
            (l.trace_min.min(r.trace_min), l.trace_max.max(r.trace_max))
        };
        self.nodes[k].trace_min = lo;
        self.nodes[k].trace_max = hi;
    }

    fn rebase(&mut self, t: f64) {
        let f = (-self.lambda * (t - self.t_base)).exp();
        self.trace.iter_mut().for_each(|v| *v *= f);
        self.t_base = t;
        // Children come after parents, so a reverse sweep refreshes bottom up.
        for k in (0..self.nodes.len()).rev() {
            self.refresh(k);
        }
    }

    /// Upper bound of every scaled margin in node k, for z̃ as `z` holds it.
    #[inline]
    fn node_bound(&self, k: usize, z: &Projected, decay: f64) -> f64 {
        let nd = &self.nodes[k];
        // Traces are lowered by 1e-12 relative so rounding cannot make the bound too tight.
        let offset = nd.theta_min + decay * nd.trace_min * (1.0 - 1e-12);
        self.cone_max(k, z) - offset
    }

    /// Upper bound of uᵀv over the node's unit directions u, for v as `v` holds it:
    /// ‖v‖cos(max(0, β − α)), β the angle of v from the axis ĉ. Written without a division
    /// or (in a plane) a square root: ‖v‖cos(β − α) = (ĉᵀv)cos α + ‖v‖sin β·sin α, and
    /// ‖v‖sin β is the part of v off the axis, a cross product when d_p = 2.
    #[inline]
    fn cone_max(&self, k: usize, v: &Projected) -> f64 {
        let nd = &self.nodes[k];
        let slack = self.tol * v.full;
        let c = &self.centers[k * self.dp..(k + 1) * self.dp];
        let along: f64 = c.iter().zip(&v.zp).map(|(a, b)| a * b).sum();
        if along >= v.zpn * nd.cos_a {
            return v.zpn + slack;
        }
        let off = if self.dp == 2 {
            (c[0] * v.zp[1] - c[1] * v.zp[0]).abs()
        } else {
            (v.zpn * v.zpn - along * along).max(0.0).sqrt()
        };
        (along * nd.cos_a + off * nd.sin_a).min(v.zpn) + slack
    }

    /// Lower bound of the own roots (see `EventSim::own_root`) over node k.
    #[inline]
    fn node_root(&self, k: usize, z: &Projected, v: &Projected, decay: f64, q: &RootQuery) -> f64 {
        let m = self.node_bound(k, z, decay) + q.slack;
        let s = self.cone_max(k, v) + self.lambda * decay * self.nodes[k].trace_max * (1.0 + 1e-12);
        quadratic_root(m.min(0.0), s, q.curv) * (1.0 - 1e-9)
    }

    /// Lower bound of neuron `pos`'s own root from its leaf data (no exponential).
    #[inline]
    fn leaf_root(
        &self,
        pos: usize,
        zt: &[f64],
        uw: &[f64],
        norms: (f64, f64),
        decay: f64,
        q: &RootQuery,
    ) -> f64 {
        let u = &self.dirs[pos * self.d..(pos + 1) * self.d];
        let m = self.leaf_score(pos, zt, decay) + 1e-12 * norms.0 + q.slack;
        let s = u.iter().zip(uw).map(|(a, b)| a * b).sum::<f64>()
            + 1e-12 * norms.1
            + self.lambda * decay * self.trace[pos] * (1.0 + 1e-12);
        quadratic_root(m.min(0.0), s, q.curv) * (1.0 - 1e-9)
    }

    #[inline]
    fn leaf_score(&self, pos: usize, zt: &[f64], decay: f64) -> f64 {
        let u = &self.dirs[pos * self.d..(pos + 1) * self.d];
        u.iter().zip(zt).map(|(a, b)| a * b).sum::<f64>()
            - self.theta[pos]
            - decay * self.trace[pos] * (1.0 - 1e-12)
    }
}

/// The event-driven simulator.
#[derive(Debug, Clone)]
pub struct EventSim {
    net: LatentNetwork,
    state: LatentState,
    prop: Propagator,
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
    refractory_ends: BinaryHeap<Reverse<u64>>,
    // Scratch, so the inner loop does not allocate.
    zt: DVector<f64>,
    w: DVector<f64>,
    uw: DVector<f64>,
    zt_far: DVector<f64>,
    bufs: Vec<DVector<f64>>,
    cand: Vec<u32>,
    z_fire: DVector<f64>,
    /// Most candidates listed per population (see [`EventOptions::max_list_candidates`]).
    list_limits: Vec<usize>,
    list_counts: Vec<usize>,
    /// (neuron, own root) of a substep's first crossings, and one population's roots.
    roots: Vec<(u32, f64)>,
    pop_roots: Vec<f64>,
}

fn positive_time(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpindleError::invalid(field, v, "must be finite and > 0"))
    }
}

/// a_iᵀv in the readout basis (column i of `readout_proj`). Below 8 dimensions nalgebra's
/// dot product of dynamic vectors is a plain left-to-right sum from 0, so this loop gives the
/// same number bit for bit without its shape checks; longer vectors go through nalgebra.
#[inline]
fn readout_dot(net: &LatentNetwork, i: usize, v: &DVector<f64>) -> f64 {
    let d = net.readout_rank();
    if d < 8 {
        let a = &net.readout_proj().as_slice()[i * d..(i + 1) * d];
        let mut s = 0.0;
        for (x, y) in a.iter().zip(v.as_slice()) {
            s += x * y;
        }
        s
    } else {
        net.readout_proj().column(i).dot(v)
    }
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

/// Smallest τ > 0 with Cτ²/2 + slope·τ + m = 0 for m ≤ 0, C ≥ 0, in the cancellation-free
/// form; +∞ if the bound never reaches 0, 0 if m = 0.
fn quadratic_root(m: f64, slope: f64, curv: f64) -> f64 {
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
        // propagator's range (‖F‖h ≤ 1) and the curvature bound's e^{φh} ≤ e.
        let cap = opts.max_step_s.min(1.0 / net.f_norm());
        let h0 = 2f64.powi(cap.log2().floor() as i32);
        // Steps of arbitrary length go through the propagator's Taylor path; only the longest
        // (quiet stretches) recurs often enough to cache.
        let mut prop = Propagator::new(&net);
        prop.prepare(h0);
        let tree = match opts.search {
            CandidateSearch::Tree => Some(Forest::build(&net)),
            CandidateSearch::Scan => None,
        };
        Ok(EventSim {
            b: DVector::zeros(d),
            zt: DVector::zeros(r),
            w: DVector::zeros(d),
            uw: DVector::zeros(r),
            zt_far: DVector::zeros(r),
            bufs: (0..80).map(|_| DVector::zeros(d)).collect(),
            cand: Vec::new(),
            z_fire: DVector::zeros(d),
            list_limits: list_limits(&net, opts.max_list_candidates),
            list_counts: vec![0; net.populations().len()],
            roots: Vec::new(),
            pop_roots: Vec::new(),
            net,
            state,
            prop,
            opts,
            stats: EventStats::default(),
            tree,
            h0,
            t_step_s: 0.0,
            many_candidates: false,
            end_proven: false,
            refractory_ends: BinaryHeap::new(),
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
    pub fn z(&self) -> &DVector<f64> {
        &self.state.z
    }
    pub fn stats(&self) -> EventStats {
        self.stats
    }
    /// Matrix exponentials computed so far (setup and cache misses).
    pub fn exponentials(&self) -> u64 {
        self.prop.exponentials
    }

    /// All voltages V_i at the current time (O(N·d); for inspection).
    pub fn voltages(&self) -> DVector<f64> {
        let zt = self.net.basis().transpose() * &self.state.z;
        DVector::from_fn(self.net.neurons(), |i, _| {
            self.state.voltage(&self.net, &zt, i)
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

    fn update_zt(&mut self) {
        self.zt.gemv_tr(1.0, self.net.basis(), &self.state.z, 0.0);
    }

    /// Fires, one at a time, every neuron at or above threshold now.
    fn fire_instant(&mut self, mut rec: Option<&mut SpikeRecorder>) -> Result<()> {
        let cap = self.max_spikes_per_instant();
        let mut fired = 0usize;
        loop {
            self.update_zt();
            let best = match self.opts.search {
                CandidateSearch::Scan => {
                    self.stats.voltage_evals += self.net.neurons() as u64;
                    furthest_above_scan(&self.net, &self.state, &self.zt)
                }
                CandidateSearch::Tree => self.furthest_above_tree(),
            };
            let Some((i, _)) = best else { break };
            if fired >= cap {
                return Err(SpindleError::invalid(
                    "network",
                    format!("{fired} spikes at t = {} s", self.state.t_s),
                    "runaway: jumps do not bring voltages below threshold",
                ));
            }
            self.state.spike(&self.net, i);
            if let Some(tree) = self.tree.as_mut() {
                let t = self.state.t_s;
                tree.on_spike(i, self.state.rho_at(&self.net, i, t), t);
            }
            fired += 1;
            self.stats.spikes += 1;
            let refr = self.net.pop(i).refractory_s;
            if refr > 0.0 {
                self.refractory_ends
                    .push(Reverse((self.state.t_s + refr).to_bits()));
            }
            if let Some(r) = rec.as_deref_mut() {
                r.record(self.state.t_s, i as u32, self.net.population_of()[i]);
            }
        }
        if fired > 0 {
            self.stats.instants += 1;
        }
        Ok(())
    }

    /// The eligible neuron furthest above threshold (largest V_i − T_i ≥ 0, ties to the lowest
    /// index, as the scan decides it), by best-first search: after a large kick many
    /// neurons can be above threshold at once, and only the furthest matters.
    fn furthest_above_tree(&mut self) -> Option<(usize, f64)> {
        let tree = self.tree.as_mut().expect("tree search has a tree");
        let (net, state, zt) = (&self.net, &self.state, &self.zt);
        let t = state.t_s;
        let mut best: Option<(usize, f64)> = None;
        let q = MaxQuery {
            t_rho: t,
            floor: 0.0,
            by_excess: true,
        };
        tree.max_exact(zt.as_slice(), q, &mut self.stats, |i| {
            if !state.eligible(net, i, t) {
                return None;
            }
            let ex = state.voltage(net, zt, i) - net.thresholds()[i];
            if ex >= 0.0 && best.is_none_or(|(bi, bx)| ex > bx || (ex == bx && i < bi)) {
                best = Some((i, ex));
            }
            Some(ex)
        });
        best
    }

    /// Scaled margin of neuron i with z̃ = `zt`, its trace evaluated at `t_rho`.
    #[inline]
    fn scaled_margin(
        net: &LatentNetwork,
        state: &LatentState,
        zt: &DVector<f64>,
        i: usize,
        t_rho: f64,
    ) -> f64 {
        Self::margin_given_reset(net, zt, i, state.reset_term(net, i, t_rho))
    }

    /// [`Self::scaled_margin`] with the reset term κρ_i already evaluated (the same number,
    /// so callers that need it twice at one time pay for one exponential).
    #[inline]
    fn margin_given_reset(net: &LatentNetwork, zt: &DVector<f64>, i: usize, reset: f64) -> f64 {
        let v = readout_dot(net, i, zt) - reset;
        (v - net.thresholds()[i]) / net.readout_norms()[i]
    }

    /// B(h) in scaled units for the current w = ż and its readout part, plus rounding slack.
    fn bound(&self, h: f64, wn: f64, uwn: f64, ztn: f64) -> f64 {
        let phi = self.net.f_norm();
        h * uwn
            + self.net.uf_norm() * wn * expm1_minus_x(phi * h) / (phi * phi)
            + 1e-12 * ztn
            + f64::MIN_POSITIVE
    }

    /// w = F z + b for z = `z`, returns (‖w‖, ‖Uᵀw‖).
    fn velocity(&mut self, z_index: Option<usize>) -> (f64, f64) {
        let z = match z_index {
            Some(k) => &self.bufs[k],
            None => &self.state.z,
        };
        self.w.copy_from(&self.b);
        self.w.gemv(1.0, self.net.f(), z, 1.0);
        self.uw.gemv_tr(1.0, self.net.basis(), &self.w, 0.0);
        (self.w.norm(), self.uw.norm())
    }

    /// One substep from the current time: choose a length, prove the non-candidates safe
    /// over it, and resolve the candidates (second-order advancement if few, bisection if
    /// many). Ends at the substep's end or at a spike time.
    fn substep(&mut self, t_end_s: f64) {
        self.stats.substeps += 1;
        let t = self.state.t_s;
        self.t_step_s = t;
        let tol = self.opts.time_tol_s;
        // The step may not run past the end of the call or a refractory end.
        while let Some(&Reverse(bits)) = self.refractory_ends.peek() {
            if f64::from_bits(bits) <= t {
                self.refractory_ends.pop();
            } else {
                break;
            }
        }
        let mut t_stop = t_end_s;
        if let Some(&Reverse(bits)) = self.refractory_ends.peek() {
            t_stop = t_stop.min(f64::from_bits(bits));
        }
        let h_lim = t_stop - t;
        let full = h_lim.min(self.h0);

        self.update_zt();
        let (wn, _) = self.velocity(None);
        let phi = self.net.f_norm();
        // Bounds the second derivative of the readout over any τ ≤ full (φ·full ≤ 1).
        let curv = self.net.uf_norm() * wn * (phi * full).exp() * (1.0 + 1e-9);
        let slack = 1e-12 * self.zt.norm();

        // Length and list in one query: the step ends where the (limit + 1)-th neuron's own
        // bound could first reach threshold, and lists those that could before.
        let h_first = self.first_crossings(t, full, curv, slack);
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
            self.bufs[0].copy_from(&self.state.z);
            if let Some(tf) = self.search(t, h, 0) {
                self.state.z.copy_from(&self.z_fire);
                // Sums of halves may round past the step's end.
                self.state.t_s = tf.min(t_new);
                self.end_proven = false;
                return;
            }
        } else if !self.cand.is_empty() {
            self.stats.refined_substeps += 1;
            if let Some(tf) = self.refine(t, t_new, h) {
                self.state.z.copy_from(&self.z_fire);
                self.state.t_s = tf;
                self.end_proven = false;
                return;
            }
        }
        self.prop.advance(&mut self.state.z, &self.b, h);
        self.state.t_s = t_new;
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
                self.zt_far.copy_from(&self.zt);
                self.zt_far.axpy(tau, &self.uw, 1.0);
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

    /// Neuron i's own crossing bound from the current state: the first root of
    /// m_i + slack + τ·slope_i + Cτ²/2 (traces at t, linearised), ∞ if never; `None` if i
    /// may not fire at t.
    #[inline]
    fn own_root(&self, i: usize, t: f64, curv: f64, slack: f64) -> Option<f64> {
        if !self.state.eligible(&self.net, i, t) {
            return None;
        }
        let reset = self.state.reset_term(&self.net, i, t);
        let m = (Self::margin_given_reset(&self.net, &self.zt, i, reset) + slack).min(0.0);
        Some(quadratic_root(m, self.slope_given_reset(i, reset), curv))
    }

    /// Step length and candidate list of a substep from the neurons' own bounds: h is the
    /// smallest of `full` and, per population, the (limit + 1)-th smallest root; `cand` gets
    /// every eligible neuron whose root is < h. Every other neuron is proven below threshold
    /// over [t, t + h] by its own bound. Scan and tree give the same h and the same set.
    fn first_crossings(&mut self, t: f64, full: f64, curv: f64, slack: f64) -> f64 {
        self.cand.clear();
        self.roots.clear();
        let mut h = full;
        if self.tree.is_some() {
            let mut tree = self.tree.take().expect("checked");
            let q = RootQuery {
                horizon: full,
                curv,
                slack,
                t_rho: t,
                limits: &self.list_limits,
            };
            let mut stats = self.stats;
            let mut roots = std::mem::take(&mut self.roots);
            h = tree.first_roots(
                self.zt.as_slice(),
                self.uw.as_slice(),
                q,
                &mut roots,
                &mut stats,
                |i| self.own_root(i, t, curv, slack),
            );
            self.roots = roots;
            self.stats = stats;
            self.tree = Some(tree);
        } else {
            let pops = self.net.populations().len();
            for p in 0..pops {
                self.pop_roots.clear();
                for i in 0..self.net.neurons() {
                    if self.net.population_of()[i] as usize != p {
                        continue;
                    }
                    self.stats.voltage_evals += 1;
                    if let Some(r) = self.own_root(i, t, curv, slack) {
                        if r < full {
                            self.pop_roots.push(r);
                            self.roots.push((i as u32, r));
                        }
                    }
                }
                let k = self.list_limits[p].min(ROOT_LIST) + 1;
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
    /// `uw`) and its trace decay.
    fn margin_slope(&self, i: usize, t: f64) -> f64 {
        self.slope_given_reset(i, self.state.reset_term(&self.net, i, t))
    }

    /// [`Self::margin_slope`] with the reset term κρ_i(t) already evaluated.
    #[inline]
    fn slope_given_reset(&self, i: usize, reset: f64) -> f64 {
        let nr = self.net.readout_norms()[i];
        readout_dot(&self.net, i, &self.uw) / nr + self.net.pop(i).lambda_rho_per_s * reset / nr
    }

    /// The eligible neuron (eligibility at t) with the largest scaled margin at z̃ (or at the
    /// extrapolated z̃ + τUᵀw in `zt_far` when `far`), traces at `t_rho`; ties: lowest index.
    fn leading_margin(&mut self, t: f64, t_rho: f64, far: bool) -> (f64, Option<usize>) {
        let (mut best, mut arg) = (f64::NEG_INFINITY, None);
        let zt = if far { &self.zt_far } else { &self.zt };
        match self.opts.search {
            CandidateSearch::Scan => {
                for i in 0..self.net.neurons() {
                    if self.state.eligible(&self.net, i, t) {
                        self.stats.voltage_evals += 1;
                        let m = Self::scaled_margin(&self.net, &self.state, zt, i, t_rho);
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
                    zt.as_slice(),
                    MaxQuery::margin(t_rho),
                    &mut self.stats,
                    |i| {
                        if !state.eligible(net, i, t) {
                            return None;
                        }
                        let m = Self::scaled_margin(net, state, zt, i, t_rho);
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
        self.zt_far.copy_from(&self.zt);
        self.zt_far.axpy(tau, &self.uw, 1.0);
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
                self.zt.as_slice(),
                self.zt_far.as_slice(),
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
        let (net, state, near, far) = (&self.net, &self.state, &self.zt, &self.zt_far);
        let stats = &mut self.stats;
        self.cand.retain(|&c| {
            let i = c as usize;
            state.eligible(net, i, t) && {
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

    /// Largest scaled margin among the candidates for z̃ = `zt`, traces taken at `t_rho` (the
    /// end of the sub-interval: the relaxation). Few candidates are tested one by one; many (a dense
    /// cap of directions near the maximum) through the tree over all eligible neurons, which
    /// only adds neurons already proven safe, so the answer can only be more cautious.
    fn max_candidate_margin(&mut self, t_rho: f64) -> f64 {
        let use_list = !self.many_candidates || self.tree.is_none();
        if use_list {
            self.stats.voltage_evals += self.cand.len() as u64;
            let (net, state, zt) = (&self.net, &self.state, &self.zt);
            self.cand
                .iter()
                .map(|&c| Self::scaled_margin(net, state, zt, c as usize, t_rho))
                .fold(f64::NEG_INFINITY, f64::max)
        } else {
            let t0 = self.t_step_s;
            let tree = self.tree.as_mut().expect("checked above");
            let (net, state, zt) = (&self.net, &self.state, &self.zt);
            tree.max_exact(
                zt.as_slice(),
                MaxQuery::margin(t_rho),
                &mut self.stats,
                |i| {
                    state
                        .eligible(net, i, t0)
                        .then(|| Self::scaled_margin(net, state, zt, i, t_rho))
                },
            )
        }
    }

    /// First crossing of a (short, complete) candidate list in [t, t+h] by conservative
    /// advancement on a second-order bound. With w = ż(s), ũ_c the unit readout and
    /// C = ‖UᵀF‖‖w‖e^{φ(t+h−s)} bounding the readout's second derivative, the scaled margin
    /// obeys m_c(s+τ) ≤ m_c(s) + τ(ũ_cᵀUᵀw + κρ_c λ/‖Uᵀa_c‖) + Cτ²/2 (the trace term uses
    /// e^{−x} ≥ 1 − x), so the smallest positive root over the candidates is a provably safe
    /// advance. Near a crossing this is a Newton step from the safe side and converges
    /// quadratically; once the safe advance is below `time_tol_s` the state is moved by
    /// `time_tol_s` and fires there if some candidate is at or above threshold.
    fn refine(&mut self, t: f64, t_stop: f64, h: f64) -> Option<f64> {
        let tol = self.opts.time_tol_s;
        let phi = self.net.f_norm();
        let t_end = t + h;
        let mut s = t;
        self.bufs[0].copy_from(&self.state.z);
        loop {
            self.stats.root_iters += 1;
            let (wn, _) = self.velocity(Some(0));
            self.zt.gemv_tr(1.0, self.net.basis(), &self.bufs[0], 0.0);
            let rem = t_end - s;
            let curv = self.net.uf_norm() * wn * (phi * rem).exp() * (1.0 + 1e-9);
            let slack = 1e-12 * self.zt.norm();
            let mut tau = f64::INFINITY;
            self.stats.voltage_evals += self.cand.len() as u64;
            for &c in &self.cand {
                let i = c as usize;
                let reset = self.state.reset_term(&self.net, i, s);
                let m = (Self::margin_given_reset(&self.net, &self.zt, i, reset) + slack).min(0.0);
                tau = tau.min(quadratic_root(m, self.slope_given_reset(i, reset), curv));
            }
            if s + tau >= t_end {
                return None;
            }
            let step = if tau > tol { tau } else { tol.min(rem) };
            self.prop.advance(&mut self.bufs[0], &self.b, step);
            s += step;
            if s >= t_end {
                // Moved by the tolerance onto the end without a proof: check there.
                self.end_proven = false;
                return None;
            }
            if tau <= tol {
                // Within the tolerance of a possible crossing: fire if someone is over.
                self.zt.gemv_tr(1.0, self.net.basis(), &self.bufs[0], 0.0);
                self.stats.voltage_evals += self.cand.len() as u64;
                let over = self.cand.iter().any(|&c| {
                    Self::scaled_margin(&self.net, &self.state, &self.zt, c as usize, s) >= 0.0
                });
                if over {
                    self.z_fire.copy_from(&self.bufs[0]);
                    return Some(s.min(t_stop));
                }
            }
        }
    }

    /// First crossing among the candidates in [s, s+len], with bufs[depth] = z(s).
    /// On success z at the crossing is in `z_fire` and its time is returned.
    fn search(&mut self, s: f64, len: f64, depth: usize) -> Option<f64> {
        self.stats.root_iters += 1;
        let (wn, uwn) = self.velocity(Some(depth));
        self.zt
            .gemv_tr(1.0, self.net.basis(), &self.bufs[depth], 0.0);
        let ztn = self.zt.norm();
        let bnd = self.bound(len, wn, uwn, ztn);
        if self.max_candidate_margin(s + len) + bnd < 0.0 {
            return None;
        }
        let deepest = depth + 2 >= self.bufs.len();
        let (lower, upper) = self.bufs.split_at_mut(depth + 1);
        let (zs, znext) = (&lower[depth], &mut upper[0]);
        if len <= self.opts.time_tol_s || deepest {
            znext.copy_from(zs);
            self.prop.advance(znext, &self.b, len);
            self.zt.gemv_tr(1.0, self.net.basis(), znext, 0.0);
            let t_end = s + len;
            if self.max_candidate_margin(t_end) >= 0.0 {
                self.z_fire.copy_from(&self.bufs[depth + 1]);
                return Some(t_end);
            }
            return None;
        }
        let half = 0.5 * len;
        znext.copy_from(zs);
        if let Some(tf) = self.search(s, half, depth + 1) {
            return Some(tf);
        }
        let (lower, upper) = self.bufs.split_at_mut(depth + 1);
        upper[0].copy_from(&lower[depth]);
        self.prop.advance(&mut upper[0], &self.b, half);
        self.search(s + half, half, depth + 1)
    }
}
