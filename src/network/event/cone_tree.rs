//! The cone-tree index of the event engine: per population, a binary tree over the unit
//! readout directions with threshold and self-reset-trace bounds per node, and the three
//! queries the stepper asks of it.
//!
//! Contracts (z̃ = Uᵀz the readout coordinates, scaled margins as in [`super`]):
//! - [`Forest::max_exact`]: the exact maximum of a caller's per-neuron value over eligible
//!   neurons, visiting only nodes whose bound can reach the best so far (ties are visited).
//! - [`Forest::collect_pair`]: every eligible neuron whose upper scaled margin at either of two
//!   readout points reaches a lower limit, or `false` once a population exceeds its limit.
//! - [`Forest::first_roots`]: per population, the smallest of the neurons' own crossing-bound
//!   roots, best first over node lower bounds. A planar tree (positions in angle order, every
//!   node an arc) first takes a window of positions around the readout's direction, outside
//!   which it proves no root is below the window's reach, and searches only it (its lanes,
//!   or its nodes when wide); only when the window holds fewer roots than the list needs
//!   does the whole tree's search run.
//!
//! Node bounds are upper bounds to rounding (allowances of 1e-12 relative and the span's
//! residual): they only prune, so every query returns what a scan over all neurons returns.

use std::cell::Cell;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::spans::{project, unit_readouts, Spans};
use super::{quadratic_root, EventStats};
use crate::network::latent::LatentNetwork;

/// Leaf size for spans of one or two dimensions: the root query bounds a leaf's positions
/// side by side for little more than one node's bound and heap step (bench scn, leaves of
/// 16 against 8: −4.7 % instructions at N = 1 600, −9 % at 1e4 and 1e5; 32 against 16: +4 %
/// at 1 600).
const LEAF_SIZE: usize = 16;
/// Leaf size within one direction of a pool (split by threshold, recruits in order): the
/// lowest thresholds decide, and 16 there cost the closed loop 0.3 %.
const LEAF_SIZE_POOL: usize = 8;
/// Leaf size for spans of more than two dimensions: there a leaf's cone is wide, so small
/// leaves are opened for nothing, while the root query bounds a leaf's positions side by side
/// (at d_p = 6, 500 neurons: 4 costs +13 % instructions against 8, 16 −6 %, 32 −10 %, 64 −8 %).
const LEAF_SIZE_WIDE: usize = 32;
const NONE: u32 = u32::MAX;
/// A node's second chord ends this factor past the first chord's root (bench scn, tree
/// nodes per query at N = 1 600 / 1e4 / 1e5: one chord 17.8 / 45.3 / 77.7; a second at
/// 1.05× 13.3 / 21.5 / 29.0, at 1.1× 13.0 / 22.0, at 1.3× 13.9 / 26.4, at 2× 16.0 / 34.8;
/// two more at 1.05× 12.6 / 19.9 / 28.2, for another bound each).
const CHORD_REACH: f64 = 1.05;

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
/// is dismissed at its root. The leaves of the candidate and maximum queries still score uᵀz̃
/// in full coordinates; the root query's leaf bounds take (Pᵀu)ᵀ(Pᵀz̃), d_p products, with the
/// span's allowance. Leaves only bound or pre-filter (the caller's exact values decide), so
/// the set of neurons a query returns is the same as without the projection; only fewer
/// nodes are visited. The bound's rounding allowance is relative to the full ‖z̃‖ and also
/// covers how far the directions stick out of the computed span.
#[derive(Debug, Clone)]
struct ReadoutTree {
    /// Index of the population.
    population: usize,
    /// No pool spike can move these neurons' voltages, now or later (see [`Forest::build`]).
    blind: bool,
    d: usize,
    /// Dimension d_p of the population's span.
    dp: usize,
    /// Pᵀ, d_p × d, row-major (P[k][j] at j·d + k); `None` when the span is everything.
    proj: Option<Vec<f64>>,
    /// Relative rounding allowance of the node bounds (times the full ‖z̃‖).
    tol: f64,
    lambda: f64,
    /// (1 − 1e-9)/λ: how far a node's root may use the smallest trace of its members for
    /// the slope as well (+∞ without decay).
    trace_reach: f64,
    t_base: f64,
    /// (bits of t, e^{−λ(t − t_base)}) of the last query: the stepper asks at one time
    /// several times in a row, and the same inputs give the same number.
    decay_at: Cell<(u64, f64)>,
    nodes: Vec<Node>,
    /// Cone axes, d_p numbers per node.
    centers: Vec<f64>,
    ids: Vec<u32>,
    /// Unit directions in full coordinates, d per position.
    dirs: Vec<f64>,
    /// Pᵀu of each position (the directions themselves without a projection), coordinate
    /// by coordinate: k-th coordinate of position p at k·n + p. The root query's leaf bounds
    /// take the readout in the span's coordinates, a leaf's positions side by side.
    span_dirs: Vec<f64>,
    /// θ of each position while its neuron may fire, +∞ while it may not (refractory or
    /// silenced): leaves and node bounds then dismiss it without asking the caller.
    theta: Vec<f64>,
    /// θ of each position, whatever the neuron's state.
    theta_fixed: Vec<f64>,
    coef: Vec<f64>,
    trace: Vec<f64>,
    leaf_of: Vec<u32>,
    /// Smallest and largest readout norm ‖Uᵀa_i‖ of the population (excess = norm × margin).
    norm_range: (f64, f64),
    /// A plane's positions by angle, for the root query's window (`None` off the plane).
    arcs: Option<Arcs>,
}

/// The angles of a planar tree's positions (its nodes are arcs, its positions in angle
/// order), and what the root query's window needs to stay a bound.
#[derive(Debug, Clone)]
struct Arcs {
    /// atan2 of Pᵀu per position, ascending, rounded to f32 (half the memory; the arcs are
    /// widened by far more than its rounding).
    angle: Vec<f32>,
    /// Smallest and largest ‖Pᵀu‖ (1 up to rounding and the span's residual).
    unit_range: (f64, f64),
    /// The window's half-width in positions at the mean spacing, adapted to its misses.
    half: Cell<f64>,
}

/// A candidate query: upper scaled margins ≥ `lower`, traces at `t_rho`, stop once some
/// population has more than `limits[population]`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Collect<'a> {
    pub(super) lower: f64,
    pub(super) t_rho: f64,
    pub(super) limits: &'a [usize],
}

/// z̃ as one tree's node bounds see it: Pᵀz̃ and its norm, the full norm for the allowance.
#[derive(Debug, Clone, Default)]
struct Projected {
    zp: Vec<f64>,
    zpn: f64,
    full: f64,
    /// The tree's rounding allowance for this point, tol·‖z̃‖.
    slack: f64,
}

/// A blind tree's last root query, kept while it holds: until `until` (absolute) no neuron
/// of the tree can reach threshold except those in `roots` (neuron, absolute own root).
#[derive(Debug, Clone)]
struct Proof {
    until: f64,
    roots: Vec<(u32, f64)>,
}

impl Default for Proof {
    /// No proof: it stands at no time.
    fn default() -> Self {
        Proof {
            until: f64::NEG_INFINITY,
            roots: Vec::new(),
        }
    }
}

/// One tree per population (two where some of its neurons are blind to the pools), and
/// where each neuron sits.
#[derive(Debug, Clone)]
pub(super) struct Forest {
    trees: Vec<ReadoutTree>,
    /// Per tree, its standing proof (blind trees only; `until` = −∞ when there is none).
    proofs: Vec<Proof>,
    /// (tree, position) of each neuron.
    place: Vec<(u32, u32)>,
    /// Depth-first stack of (node, its bound when pushed).
    stack: Vec<(u32, f64)>,
    near: Projected,
    far: Projected,
    /// The readout's acceleration ã = UᵀFw as the root query's node and leaf curvatures see it.
    accel: Projected,
    scratch: RootScratch,
}

impl Projected {
    fn fill(&mut self, tree: &ReadoutTree, z_read: &[f64], full: f64) {
        let dp = tree.dp;
        if self.zp.len() < dp {
            self.zp.resize(dp, 0.0);
        }
        let zp = &mut self.zp[..dp];
        match &tree.proj {
            None => zp.copy_from_slice(z_read),
            Some(p) => project(p, dp, z_read, zp),
        }
        let mut n2 = 0.0;
        for v in zp.iter() {
            n2 += v * v;
        }
        self.zpn = n2.sqrt();
        self.full = full;
        self.slack = tree.tol * full;
    }
}

impl Forest {
    /// The forest of `net`; `blind[i]`: no feedforward pool's spike moves neuron i's voltage
    /// at any later time (its readout is orthogonal to every F-invariant span a pool's jump
    /// starts). Blind neurons of a population get a tree of their own, whose root query
    /// holds across pool spikes: it is kept until a spike of anyone else, an eligibility
    /// change in it, or [`Self::drop_proofs`].
    pub(super) fn build(net: &LatentNetwork, spans: &Spans) -> Self {
        let d = net.readout_rank();
        let n = net.neurons();
        let unit = unit_readouts(net);
        let th: Vec<f64> = (0..n)
            .map(|i| net.thresholds()[i] / net.readout_norms()[i])
            .collect();
        let mut place = vec![(0, 0); n];
        let mut trees = Vec::new();
        for (g, group) in spans.groups.iter().enumerate() {
            let (p, dp) = (group.population, group.dp);
            let pop = &net.populations()[p];
            let mut ids = group.ids.clone();
            let cone_dirs = spans.cone_dirs(g, &unit);
            let mut t = ReadoutTree {
                population: p,
                blind: group.blind,
                d,
                dp,
                proj: group.proj.clone(),
                tol: group.tol,
                lambda: pop.lambda_rho_per_s,
                trace_reach: (1.0 - 1e-9) / pop.lambda_rho_per_s,
                t_base: 0.0,
                decay_at: Cell::new((f64::NAN.to_bits(), 0.0)),
                nodes: Vec::new(),
                centers: Vec::new(),
                ids: Vec::new(),
                dirs: Vec::new(),
                span_dirs: Vec::new(),
                theta: Vec::new(),
                theta_fixed: Vec::new(),
                coef: Vec::new(),
                trace: vec![0.0; ids.len()],
                leaf_of: vec![0; ids.len()],
                norm_range: ids.iter().fold((f64::INFINITY, 0.0), |(lo, hi), &i| {
                    let nr = net.readout_norms()[i as usize];
                    (lo.min(nr), hi.max(nr))
                }),
                arcs: None,
            };
            let len = ids.len();
            t.split(&cone_dirs, &th, &mut ids, 0, len, NONE);
            // Freed before the per-position arrays are built: at N = 1e5 it is 1.6 MB of the
            // peak memory.
            drop(cone_dirs);
            t.dirs = ids
                .iter()
                .flat_map(|&i| unit[i as usize * d..(i as usize + 1) * d].to_vec())
                .collect();
            let len = ids.len();
            t.span_dirs = vec![0.0; len * dp];
            let mut pu = vec![0.0; dp];
            for (pos, u) in t.dirs.chunks_exact(d).enumerate() {
                match &t.proj {
                    None => pu.copy_from_slice(u),
                    Some(pm) => project(pm, dp, u, &mut pu),
                }
                for (k, &v) in pu.iter().enumerate() {
                    t.span_dirs[k * len + pos] = v;
                }
            }
            t.theta_fixed = ids.iter().map(|&i| th[i as usize]).collect();
            t.theta = t.theta_fixed.clone();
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
            t.arcs = Arcs::of(&t);
            t.refresh_all();
            trees.push(t);
        }
        Forest {
            proofs: vec![Proof::default(); trees.len()],
            trees,
            place,
            stack: Vec::new(),
            near: Projected::default(),
            far: Projected::default(),
            accel: Projected::default(),
            scratch: RootScratch::default(),
        }
    }

    /// Records neuron i's new trace value ρ_i(t) right after its spike at t, and whether it
    /// may fire again at t (`eligible`: false while refractory).
    pub(super) fn on_spike(&mut self, i: usize, rho: f64, t: f64, eligible: bool) {
        self.drop_proofs();
        let (ti, pos) = self.place[i];
        let tree = &mut self.trees[ti as usize];
        let pos = pos as usize;
        let live = tree.set_live(pos, eligible);
        if tree.coef[pos] == 0.0 {
            if live {
                tree.refresh_up(pos);
            }
            return;
        }
        // Keep e^{λ(t − t_base)} far from overflow by moving the base now and then.
        if tree.lambda * (t - tree.t_base) > 200.0 {
            tree.rebase(t);
        }
        tree.trace[pos] = tree.coef[pos] * rho * (tree.lambda * (t - tree.t_base)).exp();
        tree.refresh_up(pos);
    }

    /// Neuron i may (or may not) fire from now on: a refractory period ended, or its
    /// silencing changed. Every query assumes these flags match the stepper's eligibility at
    /// the query's time (a neuron flagged out is pruned unseen).
    pub(super) fn set_eligible(&mut self, i: usize, eligible: bool) {
        let (ti, pos) = self.place[i];
        self.proofs[ti as usize].until = f64::NEG_INFINITY;
        let tree = &mut self.trees[ti as usize];
        if tree.set_live(pos as usize, eligible) {
            tree.refresh_up(pos as usize);
        }
    }

    /// Every neuron's flag at once (a new silencing mask).
    pub(super) fn set_all_eligible(&mut self, eligible: impl Fn(usize) -> bool) {
        self.drop_proofs();
        for tree in self.trees.iter_mut() {
            for pos in 0..tree.ids.len() {
                tree.set_live(pos, eligible(tree.ids[pos] as usize));
            }
            tree.refresh_all();
        }
    }

    /// Forgets every standing proof (the input or the state changed).
    pub(super) fn drop_proofs(&mut self) {
        self.proofs
            .iter_mut()
            .for_each(|p| p.until = f64::NEG_INFINITY);
    }

    /// The candidates of a substep in one pass: every neuron whose upper scaled margin is
    /// ≥ `lower` at `z_read` or at `z_read_far` (traces at `t_rho`), appended once to `out`. Returns
    /// false as soon as more than its population's limit pass at either end on its own.
    pub(super) fn collect_pair(
        &mut self,
        z_read: &[f64],
        z_read_far: &[f64],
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
        let (zn, zfn) = (norm(z_read), norm(z_read_far));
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
            let decay = tree.decay(t_rho);
            near.fill(tree, z_read, zn);
            far.fill(tree, z_read_far, zfn);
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
                        let a = tree.leaf_score(pos, z_read, decay) >= lower;
                        let b = tree.leaf_score(pos, z_read_far, decay) >= lower;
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
    pub(super) fn max_exact(
        &mut self,
        z_read: &[f64],
        q: MaxQuery,
        stats: &mut EventStats,
        mut exact: impl FnMut(usize) -> Option<f64>,
    ) -> f64 {
        let znorm = z_read.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut best = q.floor;
        let Forest {
            trees,
            proofs,
            stack,
            near,
            ..
        } = self;
        for (tree, proof) in trees.iter().zip(proofs.iter()) {
            if q.proofs && tree.blind && proof.until > q.t_rho {
                // Only the neurons whose own root the proof has reached can be over.
                for &(id, r) in &proof.roots {
                    if r <= q.t_rho {
                        stats.voltage_evals += 1;
                        if let Some(s) = exact(id as usize) {
                            best = best.max(s);
                        }
                    }
                }
                continue;
            }
            let decay = tree.decay(q.t_rho);
            // Upper bound of norm × m over the population, given an upper bound of m.
            let (w_lo, w_hi) = if q.by_excess {
                tree.norm_range
            } else {
                (1.0, 1.0)
            };
            let weigh = |m: f64| if m >= 0.0 { w_hi * m } else { w_lo * m };
            near.fill(tree, z_read, znorm);
            stack.clear();
            let root = weigh(tree.node_bound(0, near, decay));
            // −∞: nobody in the population may fire.
            if root > f64::NEG_INFINITY {
                stack.push((0, root));
            }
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
                        // 1e-12 keeps rounding from skipping the true maximum. A neuron that
                        // may not fire scores −∞ and is skipped even before any best.
                        let score = tree.leaf_score(pos, z_read, decay);
                        if score == f64::NEG_INFINITY || weigh(score + 1e-12 * znorm) < best {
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
                    // −∞ bounds (nobody in the node may fire) are never pushed.
                    if second.1 >= best && second.1 > f64::NEG_INFINITY {
                        stack.push(second);
                    }
                    if first.1 >= best && first.1 > f64::NEG_INFINITY {
                        stack.push(first);
                    }
                }
            }
        }
        best
    }
}

/// A lower bound lb ≥ 0 (or −0, or +∞) rounded down to f32, in the high half, above `code`:
/// keys order as the bounds do (f32 bits of non-negative numbers order as the numbers).
#[inline]
fn heap_key(lb: f64, code: u32) -> u64 {
    let lb = lb + 0.0;
    let mut f = lb as f32;
    if f as f64 > lb {
        // Rounded up: one step down (f > lb ≥ 0, so f > 0).
        f = f32::from_bits(f.to_bits() - 1);
    }
    ((f.to_bits() as u64) << 32) | code as u64
}

/// Index of the smallest bound of a non-empty leaf block (the first of equals; bounds are
/// never NaN): the smallest value in four independent chains of selects, then its first
/// lane. A compare chain through the block cost 5 % of `bench scn` at N = 1 600.
#[inline]
fn min_lane(block: &[f64]) -> usize {
    let low = |a: f64, b: f64| if b < a { b } else { a };
    let mut m = [f64::INFINITY; 4];
    let quads = block.chunks_exact(4);
    let rest = quads.remainder();
    for q in quads {
        for k in 0..4 {
            m[k] = low(m[k], q[k]);
        }
    }
    for (k, &b) in rest.iter().enumerate() {
        m[k] = low(m[k], b);
    }
    let v = low(low(m[0], m[1]), low(m[2], m[3]));
    block.iter().position(|&b| b == v).unwrap_or(0)
}

/// Bits of a root (≥ 0 or −0) that order as the numbers do: −0 becomes +0.
#[inline]
fn order_bits(r: f64) -> u64 {
    (r + 0.0).to_bits()
}

/// A [`Forest::first_roots`] query: own roots (`OwnBounds::root`) below `horizon`,
/// traces at `t_rho`, at most `limits[population] + 1` kept per population.
#[derive(Debug, Clone, Copy)]
pub(super) struct RootQuery<'a> {
    pub(super) horizon: f64,
    /// The readout's acceleration ã = UᵀFw at the query's state: neuron i's curvature is
    /// its own ũ_iᵀã plus its tree's drift.
    pub(super) accel: &'a [f64],
    /// (‖z̃‖, ‖ṽ‖, ‖ã‖) of the two readout points and the acceleration, as the stepper has
    /// them, for the bounds' rounding allowances.
    pub(super) norms: (f64, f64, f64),
    /// The drift bound δ over `horizon` of each tree (tree k is span group k,
    /// [`super::spans`]).
    pub(super) drifts: &'a [f64],
    pub(super) slack: f64,
    pub(super) t_rho: f64,
    pub(super) limits: &'a [usize],
    /// Use and keep the blind trees' proofs (the query is at `t_rho`, from the current
    /// state, with every bound valid over `horizon`).
    pub(super) proofs: bool,
}

impl Forest {
    /// Per population, the `limit + 1` smallest own roots below the running length h (from
    /// `horizon`), by best-first branch and bound on each node's root lower bound; h drops
    /// to a population's (limit + 1)-th root when it has that many. Appends (neuron, root)
    /// for the roots kept (callers keep those < the returned h) and returns h.
    pub(super) fn first_roots(
        &mut self,
        z_read: &[f64],
        v_read: &[f64],
        q: RootQuery,
        out: &mut Vec<(u32, f64)>,
        stats: &mut EventStats,
        mut exact: impl FnMut(usize, f64) -> Option<f64>,
    ) -> f64 {
        let norms = q.norms;
        let mut h = q.horizon;
        let Forest {
            trees,
            proofs,
            near,
            far,
            accel,
            scratch,
            ..
        } = self;
        let now = q.t_rho;
        for (k, (tree, proof)) in trees.iter().zip(proofs.iter_mut()).enumerate() {
            let keep = q.proofs && tree.blind;
            if keep && proof.until > now {
                // Nothing that happened since moved these voltages: the proof stands.
                h = h.min(proof.until - now);
                out.extend(proof.roots.iter().map(|&(id, r)| (id, (r - now).max(0.0))));
                continue;
            }
            // A blind tree is queried under the running length too: its kept proof is then
            // shorter, but a longer span of its own (to the end of the call, past the pools'
            // spikes) loosened its curvature and cost the BDP 1.4× the substeps.
            near.fill(tree, z_read, norms.0);
            far.fill(tree, v_read, norms.1);
            accel.fill(tree, q.accel, norms.2);
            let cx = RootCtx {
                near,
                far,
                accel,
                norms,
                decay: tree.decay(q.t_rho),
                q: &q,
                drift: q.drifts[k],
                keep: q.limits[tree.population] + 1,
            };
            // Spans of small dimension compiled apart (planar recurrent layers, pool axes,
            // the bicycles' 6-D estimate), so the per-node and per-leaf arithmetic has no
            // dispatch on the dimension.
            let h_tree = match tree.dp {
                1 => tree.roots_in::<1>(&cx, scratch, h, stats, &mut exact),
                2 => tree.roots_in::<2>(&cx, scratch, h, stats, &mut exact),
                3 => tree.roots_in::<3>(&cx, scratch, h, stats, &mut exact),
                4 => tree.roots_in::<4>(&cx, scratch, h, stats, &mut exact),
                6 => tree.roots_in::<6>(&cx, scratch, h, stats, &mut exact),
                _ => tree.roots_in::<0>(&cx, scratch, h, stats, &mut exact),
            };
            h = h.min(h_tree);
            let kept = scratch
                .kept
                .iter()
                .map(|&(bits, id)| (id, f64::from_bits(bits)));
            out.extend(kept.clone());
            if keep {
                proof.until = now + h_tree;
                proof.roots.clear();
                proof.roots.extend(kept.map(|(id, r)| (id, now + r)));
            }
        }
        h
    }
}

/// One tree's part of a [`Forest::first_roots`] query.
struct RootCtx<'a> {
    near: &'a Projected,
    far: &'a Projected,
    accel: &'a Projected,
    norms: (f64, f64, f64),
    decay: f64,
    q: &'a RootQuery<'a>,
    /// This tree's drift bound (a neuron's curvature is ũᵀã plus it).
    drift: f64,
    /// Roots kept: the population's limit + 1.
    keep: usize,
}

/// Heaps and runs of [`Forest::first_roots`], kept so the query does not allocate.
#[derive(Debug, Clone, Default)]
struct RootScratch {
    /// Max-heap of (root bits, neuron).
    kept: BinaryHeap<(u64, u32)>,
    /// Min-heap of [`heap_key`]s (lower bound, node or run code).
    frontier: BinaryHeap<Reverse<u64>>,
    /// The runs' leaf lower bounds lane by lane, one block after another (+∞ once taken).
    blocks: Vec<f64>,
    /// Per run: (its leaf's first position, the lane of its next position, its length, where
    /// its block starts).
    runs: Vec<[u32; 4]>,
}

impl ReadoutTree {
    /// [`Forest::first_roots`] over this tree from the running length `h`; returns the new h
    /// and leaves the kept roots in `sc.kept`. `DP`: the span's dimension when fixed at
    /// compile time, 0 for any. A planar tree first tries its window (see [`Window`]).
    fn roots_in<const DP: usize>(
        &self,
        cx: &RootCtx,
        sc: &mut RootScratch,
        h: f64,
        stats: &mut EventStats,
        exact: &mut impl FnMut(usize, f64) -> Option<f64>,
    ) -> f64 {
        let root_lb = self.node_root::<DP>(0, cx, h);
        // The root's bound first: a tree that cannot fire by h (a quiet population) is
        // dismissed by it alone, without a window.
        if DP == 2 && root_lb < h {
            if let Some(arcs) = self
                .arcs
                .as_ref()
                .filter(|a| a.worth_trying(self.ids.len()))
            {
                if let Some(w) = Window::of(self, arcs, cx, h) {
                    let done =
                        self.best_first::<DP>(cx, sc, w.reach, Seed::Window(&w), stats, exact);
                    let hit = sc.kept.len() == cx.keep || w.reach >= h;
                    arcs.adapt(hit, self.ids.len());
                    if hit {
                        stats.window_hits += 1;
                        return done;
                    }
                    stats.window_misses += 1;
                }
            }
        }
        self.best_first::<DP>(cx, sc, h, Seed::Root(root_lb), stats, exact)
    }

    /// Best-first search of the own roots below `h`, from the root node or over a window's
    /// ranges only (then valid below `h` = the window's reach).
    fn best_first<const DP: usize>(
        &self,
        cx: &RootCtx,
        sc: &mut RootScratch,
        h: f64,
        seed: Seed,
        stats: &mut EventStats,
        exact: &mut impl FnMut(usize, f64) -> Option<f64>,
    ) -> f64 {
        let RootScratch {
            kept,
            frontier,
            blocks,
            runs,
        } = sc;
        let keep = cx.keep;
        kept.clear();
        // Roots ≥ the cut cannot be among the kept ones.
        let cut = |kept: &BinaryHeap<(u64, u32)>| {
            if kept.len() == keep {
                h.min(f64::from_bits(kept.peek().expect("full").0))
            } else {
                h
            }
        };
        // Best first over nodes and single neurons alike (a leaf run's code has the top
        // bit set), so exact roots are computed in the order of their lower bounds and
        // the search stops at the first bound that cannot beat the kept ones. Keys pack
        // the bound, rounded down to f32, above the code: one integer comparison per heap
        // step, and a smaller lower bound is still a lower bound.
        // A leaf whose smallest bound is below the cut becomes one run: its block of bounds
        // is kept as the lanes computed it, and the heap holds the run once, keyed by its
        // next position's bound (the smallest not taken), so a leaf costs one heap entry plus
        // one per exact root, and no position is sorted or copied one by one.
        frontier.clear();
        blocks.clear();
        runs.clear();
        let mut fr = Frontier {
            queued: None,
            heap: frontier,
            runs,
            blocks,
        };
        match seed {
            Seed::Root(lb) => fr.queued = Some(heap_key(lb, 0)),
            Seed::Window(w) if w.scan => {
                for &(lo, hi) in &w.ranges[..w.len] {
                    let mut a = lo;
                    while a < hi {
                        let b = hi.min(a + LEAF_SIZE_WIDE as u32);
                        stats.tree_nodes += 1;
                        fr.open_run::<DP>(self, a, b, cx, h);
                        a = b;
                    }
                }
            }
            Seed::Window(w) => {
                for &(lo, hi) in &w.ranges[..w.len] {
                    self.cover::<DP>(0, lo, hi, &mut fr, cx, h, stats);
                }
            }
        }
        loop {
            let key = match fr.queued.take() {
                Some(k) => match fr.heap.peek_mut() {
                    Some(mut top) if top.0 < k => std::mem::replace(&mut *top, Reverse(k)).0,
                    _ => k,
                },
                None => match fr.heap.pop() {
                    Some(Reverse(k)) => k,
                    None => break,
                },
            };
            let c = cut(kept);
            if f32::from_bits((key >> 32) as u32) as f64 >= c {
                break;
            }
            let code = key as u32;
            if code & RUN != 0 {
                let run = (code & !RUN) as usize;
                let [lo, lane, len, at] = fr.runs[run];
                let pos = (lo + lane) as usize;
                let block = &mut fr.blocks[at as usize..(at + len) as usize];
                block[lane as usize] = f64::INFINITY;
                let next = min_lane(block);
                if block[next] < f64::INFINITY {
                    let key = heap_key(block[next], code);
                    fr.runs[run][1] = next as u32;
                    fr.offer(key);
                }
                stats.voltage_evals += 1;
                let id = self.ids[pos];
                if let Some(r) = exact(id as usize, cx.drift) {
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
            let nd = &self.nodes[code as usize];
            if nd.left == NONE {
                fr.open_run::<DP>(self, nd.lo, nd.hi, cx, c);
            } else {
                for child in [nd.left, nd.right] {
                    let lb = self.node_root::<DP>(child as usize, cx, c);
                    if lb < c {
                        fr.offer(heap_key(lb, child));
                    }
                }
            }
        }
        cut(kept)
    }
}

/// A leaf run's code has the top bit set (nodes have it clear).
const RUN: u32 = 1 << 31;

/// The open ends of a [`ReadoutTree::best_first`] search: the heap of keys, the smallest key
/// offered since the last pop (`queued`: a descent's best child is usually taken next, and
/// then costs no heap step; keys are distinct, so the order of expansion is the heap's), and
/// the leaf runs with their blocks of lane bounds.
struct Frontier<'s> {
    queued: Option<u64>,
    heap: &'s mut BinaryHeap<Reverse<u64>>,
    runs: &'s mut Vec<[u32; 4]>,
    blocks: &'s mut Vec<f64>,
}

impl Frontier<'_> {
    #[inline(always)]
    fn offer(&mut self, k: u64) {
        match &mut self.queued {
            Some(n) if *n <= k => self.heap.push(Reverse(k)),
            Some(n) => {
                self.heap.push(Reverse(*n));
                *n = k;
            }
            None => self.queued = Some(k),
        }
    }

    /// Positions lo..hi (at most `LEAF_SIZE_WIDE`) as one run, offered if any lane bound
    /// is below the cut `c`.
    #[inline(always)]
    fn open_run<const DP: usize>(
        &mut self,
        tree: &ReadoutTree,
        lo: u32,
        hi: u32,
        cx: &RootCtx,
        c: f64,
    ) {
        let len = hi - lo;
        let mut lbs = [f64::INFINITY; LEAF_SIZE_WIDE];
        tree.leaf_roots::<DP>(lo as usize, hi as usize, cx, c, &mut lbs);
        let first = min_lane(&lbs[..len as usize]);
        if lbs[first] < c {
            let run = self.runs.len() as u32;
            self.runs
                .push([lo, first as u32, len, self.blocks.len() as u32]);
            self.blocks.extend_from_slice(&lbs[..len as usize]);
            self.offer(heap_key(lbs[first], run | RUN));
        }
    }
}

impl ReadoutTree {
    /// Offers the nodes that make up positions a..b (the largest within it, and runs over
    /// the parts of leaves at its ends) under node k.
    #[allow(clippy::too_many_arguments)]
    fn cover<const DP: usize>(
        &self,
        k: usize,
        a: u32,
        b: u32,
        fr: &mut Frontier,
        cx: &RootCtx,
        h: f64,
        stats: &mut EventStats,
    ) {
        let nd = &self.nodes[k];
        if nd.hi <= a || nd.lo >= b {
            return;
        }
        if a <= nd.lo && nd.hi <= b {
            let lb = self.node_root::<DP>(k, cx, h);
            if lb < h {
                fr.offer(heap_key(lb, k as u32));
            }
            return;
        }
        if nd.left == NONE {
            stats.tree_nodes += 1;
            fr.open_run::<DP>(self, a.max(nd.lo), b.min(nd.hi), cx, h);
            return;
        }
        self.cover::<DP>(nd.left as usize, a, b, fr, cx, h, stats);
        self.cover::<DP>(nd.right as usize, a, b, fr, cx, h, stats);
    }
}

/// Where [`ReadoutTree::best_first`] starts.
#[derive(Clone, Copy)]
enum Seed<'a> {
    /// The root node, with its bound.
    Root(f64),
    Window(&'a Window),
}

/// The window's first half-width, in positions at the mean spacing.
const WINDOW_HALF: f64 = 64.0;
/// A window of at most this many positions is scanned lane by lane; a wider one seeds the
/// tree's search with the nodes that make up its ranges. In `bench scn` the next two spikers
/// lie about 100 positions out at n = 1 600, 440 at 10 000 and 1 000 at 100 000 (the reset
/// traces of the nearer ones hold them back): there the window's nodes start the descent
/// log₂(n/window) levels down.
const WINDOW_MAX: u32 = 256;

/// The most positions a window of a planar tree of n may hold: a quarter of the tree, and
/// at least the lane cap.
fn window_cap(n: usize) -> u32 {
    ((n / 4) as u32).max(WINDOW_MAX)
}

/// The root query's window on a plane: position ranges (at most four, disjoint, ascending)
/// outside which no neuron's own root is below `reach`.
///
/// Over [0, T] each lane bound of [`ReadoutTree::leaf_roots`] (an upper bound of a neuron's
/// own crossing bound) is at most max(uᵀz̃, uᵀ(z̃ + Tṽ)) − a: the readout part is linear in
/// τ, θ ≥ the tree's θ_min, for T ≤ 1/λ a trace lowers the margin by more than its decay
/// raises it over T, and the curvature is at most ‖ã‖·max‖u‖ plus its allowances. So a
/// neuron can only reach threshold by T if uᵀy ≥ a for y = z̃ or y = z̃ + Tṽ, which on a
/// plane is an arc of half-width arccos(a/(‖u‖‖y‖)) about y's angle (widened against
/// rounding). T is when ‖z̃ + Tṽ‖ reaches θ_min/cos W, W the angle of `Arcs::half`
/// positions; when the window keeps fewer roots than the list needs, the tree runs after
/// all, and W widens.
struct Window {
    reach: f64,
    ranges: [(u32, u32); 4],
    len: usize,
    /// Scan the ranges' lanes (a narrow window) rather than search their tree nodes.
    scan: bool,
}

impl Window {
    fn of(tree: &ReadoutTree, arcs: &Arcs, cx: &RootCtx, h: f64) -> Option<Window> {
        let root = &tree.nodes[0];
        let (near, far, accel) = (cx.near, cx.far, cx.accel);
        // The reach: when ‖z̃ + Tṽ‖ grows to θ_min/cos W, W the angle of `half` positions at
        // the mean spacing.
        let half_w = (std::f64::consts::TAU * arcs.half.get() / tree.ids.len() as f64).min(1.0);
        let rho = root.theta_min / half_w.cos();
        let (zz, zv, vv) = (
            near.zp[0] * near.zp[0] + near.zp[1] * near.zp[1],
            near.zp[0] * far.zp[0] + near.zp[1] * far.zp[1],
            far.zp[0] * far.zp[0] + far.zp[1] * far.zp[1],
        );
        let disc = zv * zv - vv * (zz - rho * rho);
        // Within 1/λ a trace lowers its neuron's bound more than its decay raises it.
        let longest = h.min(tree.trace_reach);
        let reach = if vv > 0.0 && disc >= 0.0 {
            longest.min((-zv + disc.sqrt()) / vv)
        } else if zz <= rho * rho {
            longest
        } else {
            0.0
        };
        if reach.is_nan() || reach <= 0.0 || root.theta_min == f64::INFINITY {
            return None;
        }
        let (u_lo, u_hi) = arcs.unit_range;
        let n = cx.norms;
        let m_allow = 1e-12 * n.0 + near.slack + cx.q.slack;
        let s_allow = 1e-12 * n.1 + far.slack;
        let curv = (accel.zpn * u_hi + 1e-12 * n.2 + accel.slack + cx.drift).max(0.0);
        let terms = [
            root.theta_min,
            m_allow,
            reach * s_allow,
            0.5 * curv * reach * reach,
        ];
        let a = terms[0] - terms[1] - terms[2] - terms[3];
        // Rounding of a, and of y and its angle.
        let a =
            a - 1e-12 * (terms.iter().map(|v| v.abs()).sum::<f64>() + near.zpn + reach * far.zpn);
        let mut w = Window {
            reach,
            ranges: [(0, 0); 4],
            len: 0,
            scan: true,
        };
        for y in [
            [near.zp[0], near.zp[1]],
            [
                near.zp[0] + reach * far.zp[0],
                near.zp[1] + reach * far.zp[1],
            ],
        ] {
            let ny = y[0].hypot(y[1]);
            let unit = if a >= 0.0 { u_hi } else { u_lo };
            let cos_w = a / (ny * unit) - 1e-12;
            if cos_w.is_nan() || cos_w <= -1.0 {
                // Half the plane or more, or no direction: the tree does better.
                return None;
            }
            if cos_w >= 1.0 {
                continue;
            }
            // Widened past the rounding of acos and atan2 and of the stored f32 angles
            // (≤ 1.2e-7 rad).
            let half = cos_w.acos() + 1e-6;
            w.add_arc(&arcs.angle, y[1].atan2(y[0]), half)?;
        }
        let total: u32 = w.ranges[..w.len].iter().map(|&(lo, hi)| hi - lo).sum();
        if total > window_cap(tree.ids.len()) {
            // As good as a miss: the tree answers, and the width grows toward giving up.
            arcs.adapt(false, tree.ids.len());
            return None;
        }
        w.scan = total <= WINDOW_MAX;
        Some(w)
    }

    /// Adds the positions with angle in [φ − w, φ + w] (about the circle), merging ranges;
    /// `None` if they take more than four.
    fn add_arc(&mut self, angle: &[f32], phi: f64, half: f64) -> Option<()> {
        use std::f64::consts::PI;
        let n = angle.len() as u32;
        let (lo, hi) = (phi - half, phi + half);
        let index = |x: f64| angle.partition_point(|&v| (v as f64) < x) as u32;
        let above = |x: f64| angle.partition_point(|&v| (v as f64) <= x) as u32;
        let mut add = |a: u32, b: u32| -> Option<()> {
            if a < b {
                self.insert(a, b)?;
            }
            Some(())
        };
        if hi - lo >= 2.0 * PI {
            return add(0, n);
        }
        if lo < -PI {
            add(index(lo + 2.0 * PI), n)?;
            add(0, above(hi))
        } else if hi > PI {
            add(index(lo), n)?;
            add(0, above(hi - 2.0 * PI))
        } else {
            add(index(lo), above(hi))
        }
    }

    fn insert(&mut self, a: u32, b: u32) -> Option<()> {
        let (mut a, mut b) = (a, b);
        // Merge with every range it touches, keep the rest.
        let mut kept = [(0, 0); 4];
        let mut k = 0;
        for &(lo, hi) in &self.ranges[..self.len] {
            if hi < a || lo > b {
                kept[k] = (lo, hi);
                k += 1;
            } else {
                a = a.min(lo);
                b = b.max(hi);
            }
        }
        if k == 4 {
            return None;
        }
        kept[k] = (a, b);
        k += 1;
        kept[..k].sort_unstable();
        self.ranges = kept;
        self.len = k;
        Some(())
    }
}

impl Arcs {
    /// The arcs of a planar tree whose positions are in angle order, else `None`.
    fn of(tree: &ReadoutTree) -> Option<Arcs> {
        let n = tree.ids.len();
        if tree.dp != 2 || n <= 2 * LEAF_SIZE {
            return None;
        }
        let (x, y) = tree.span_dirs.split_at(n);
        // In order, or no arcs (without a list of the f64 angles: 0.8 MB of the peak at
        // N = 1e5). Rounding is monotone, so the f32 angles stay in order.
        let mut angle = Vec::with_capacity(n);
        let mut prev = f64::NEG_INFINITY;
        for p in 0..n {
            let a = y[p].atan2(x[p]);
            if prev.is_nan() || prev > a {
                return None;
            }
            angle.push(a as f32);
            prev = a;
        }
        let norms = (0..n).map(|p| x[p].hypot(y[p]));
        let unit_range = norms.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        // Widened against the rounding of the norms themselves.
        let unit_range = (unit_range.0 * (1.0 - 1e-12), unit_range.1 * (1.0 + 1e-12));
        Some(Arcs {
            angle,
            unit_range,
            half: Cell::new(WINDOW_HALF),
        })
    }

    /// Narrows the window a little after a hit, widens it after a miss: about one miss in
    /// fifty at the balance.
    fn adapt(&self, hit: bool, n: usize) {
        let f = if hit { 0.995 } else { 1.245 };
        self.half
            .set((self.half.get() * f).clamp(4.0, window_cap(n) as f64 / 2.0));
    }

    /// Whether the window is narrow enough to beat the tree; a window too wide for its cap
    /// (large n: the next spikers lie further out in positions) narrows a little at each
    /// query it sits out, so it is tried again about once in 45.
    fn worth_trying(&self, n: usize) -> bool {
        let half = self.half.get();
        if 2.0 * half <= window_cap(n) as f64 {
            return true;
        }
        self.half.set(half * 0.995);
        false
    }
}

/// A [`Forest::max_exact`] query: traces at `t_rho`, values below `floor` are of no interest,
/// and the value is the voltage excess rather than the scaled margin when `by_excess`.
#[derive(Debug, Clone, Copy)]
pub(super) struct MaxQuery {
    pub(super) t_rho: f64,
    pub(super) floor: f64,
    pub(super) by_excess: bool,
    /// Skip the blind trees whose proof stands at `t_rho` (but for the neurons it leaves
    /// open): valid whenever the state is the one the proofs followed, as at any instant
    /// (whatever else moved it dropped them).
    pub(super) proofs: bool,
}

impl MaxQuery {
    pub(super) fn margin(t_rho: f64) -> Self {
        MaxQuery {
            t_rho,
            floor: f64::NEG_INFINITY,
            by_excess: false,
            proofs: false,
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
        let one_direction = spread(axis) <= 1e-12;
        let leaf_size = if self.dp > 2 {
            LEAF_SIZE_WIDE
        } else if one_direction {
            LEAF_SIZE_POOL
        } else {
            LEAF_SIZE
        };
        if hi - lo > leaf_size {
            let mid = part.len() / 2;
            if one_direction {
                // One direction (a pool): split by threshold instead, so that the nodes of
                // the later recruits are dismissed by their θ_min.
                part.select_nth_unstable_by(mid, |&a, &b| {
                    th[a as usize].total_cmp(&th[b as usize]).then(a.cmp(&b))
                });
            } else if d == 2 {
                // A plane: positions in the order of their angle, every node an arc, so
                // an arc of directions is a range of positions.
                if parent == NONE {
                    let angle = |i: u32| unit[i as usize * 2 + 1].atan2(unit[i as usize * 2]);
                    part.sort_unstable_by(|&a, &b| angle(a).total_cmp(&angle(b)).then(a.cmp(&b)));
                }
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

    /// Node k's θ_min and trace range over the positions that may fire (θ_min = +∞, and
    /// traces 0, when none may: its bound is then −∞).
    fn refresh(&mut self, k: usize) -> bool {
        let nd = &self.nodes[k];
        let (th, lo, hi) = if nd.left == NONE {
            let (a, b) = (nd.lo as usize, nd.hi as usize);
            let (mut th, mut lo, mut hi) = (f64::INFINITY, f64::INFINITY, 0.0f64);
            for (&t, &v) in self.theta[a..b].iter().zip(&self.trace[a..b]) {
                if t < f64::INFINITY {
                    th = th.min(t);
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            (th, lo, hi)
        } else {
            let (l, r) = (
                &self.nodes[nd.left as usize],
                &self.nodes[nd.right as usize],
            );
            (
                l.theta_min.min(r.theta_min),
                l.trace_min.min(r.trace_min),
                l.trace_max.max(r.trace_max),
            )
        };
        let nd = &mut self.nodes[k];
        // No position may fire: a zero trace keeps decay × trace finite when decay is 0.
        let lo = if th < f64::INFINITY { lo } else { 0.0 };
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let changed = !(same(nd.theta_min, th) && same(nd.trace_min, lo) && same(nd.trace_max, hi));
        nd.theta_min = th;
        nd.trace_min = lo;
        nd.trace_max = hi;
        changed
    }

    /// Marks position `pos` as able to fire or not; true if that changed.
    fn set_live(&mut self, pos: usize, live: bool) -> bool {
        let th = if live {
            self.theta_fixed[pos]
        } else {
            f64::INFINITY
        };
        let changed = self.theta[pos].to_bits() != th.to_bits();
        self.theta[pos] = th;
        changed
    }

    /// Refreshes the nodes from position `pos`'s leaf up to the root, stopping at the first
    /// that comes out unchanged: a node's values are its children's, and only this path's
    /// position changed.
    fn refresh_up(&mut self, pos: usize) {
        let mut k = self.leaf_of[pos];
        while k != NONE && self.refresh(k as usize) {
            k = self.nodes[k as usize].parent;
        }
    }

    fn refresh_all(&mut self) {
        // Children come after parents, so a reverse sweep refreshes bottom up.
        for k in (0..self.nodes.len()).rev() {
            self.refresh(k);
        }
    }

    /// e^{−λ(t − t_base)}, the traces' common decay since the base.
    #[inline]
    fn decay(&self, t: f64) -> f64 {
        let (bits, d) = self.decay_at.get();
        if bits == t.to_bits() {
            return d;
        }
        let d = (-self.lambda * (t - self.t_base)).exp();
        self.decay_at.set((t.to_bits(), d));
        d
    }

    fn rebase(&mut self, t: f64) {
        let f = (-self.lambda * (t - self.t_base)).exp();
        self.trace.iter_mut().for_each(|v| *v *= f);
        self.t_base = t;
        self.decay_at.set((f64::NAN.to_bits(), 0.0));
        self.refresh_all();
    }

    /// Upper bound of every scaled margin in node k, for z̃ as `z` holds it.
    #[inline]
    fn node_bound(&self, k: usize, z: &Projected, decay: f64) -> f64 {
        match self.dp {
            2 => self.node_bound_in::<2>(k, z, decay),
            1 => self.node_bound_in::<1>(k, z, decay),
            _ => self.node_bound_in::<0>(k, z, decay),
        }
    }

    /// [`Self::node_bound`] for a span of dimension `DP` (0: any, read from the tree).
    #[inline(always)]
    fn node_bound_in<const DP: usize>(&self, k: usize, z: &Projected, decay: f64) -> f64 {
        let nd = &self.nodes[k];
        // Traces are lowered by 1e-12 relative so rounding cannot make the bound too tight.
        let offset = nd.theta_min + decay * nd.trace_min * (1.0 - 1e-12);
        self.cone_max::<DP>(k, z) - offset
    }

    /// Upper bound of uᵀv over the node's unit directions u, for v as `v` holds it:
    /// ‖v‖cos(max(0, β − α)), β the angle of v from the axis ĉ. Written without a division
    /// or (in a plane) a square root: ‖v‖cos(β − α) = (ĉᵀv)cos α + ‖v‖sin β·sin α, and
    /// ‖v‖sin β is the part of v off the axis, a cross product when d_p = 2.
    #[inline(always)]
    fn cone_max<const DP: usize>(&self, k: usize, v: &Projected) -> f64 {
        let nd = &self.nodes[k];
        let slack = v.slack;
        let (along, off) = match DP {
            2 => {
                let c = &self.centers[2 * k..2 * k + 2];
                let (c0, c1) = (c[0], c[1]);
                let (z0, z1) = (v.zp[0], v.zp[1]);
                (c0 * z0 + c1 * z1, (c0 * z1 - c1 * z0).abs())
            }
            1 => (self.centers[k] * v.zp[0], 0.0),
            _ => {
                let dp = if DP > 0 { DP } else { self.dp };
                let c = &self.centers[k * dp..(k + 1) * dp];
                let along = dot_bound::<DP>(c, &v.zp[..dp]);
                if along >= v.zpn * nd.cos_a {
                    return v.zpn + slack;
                }
                (along, (v.zpn * v.zpn - along * along).max(0.0).sqrt())
            }
        };
        if along >= v.zpn * nd.cos_a {
            return v.zpn + slack;
        }
        (along * nd.cos_a + off * nd.sin_a).min(v.zpn) + slack
    }

    /// Lower bound of the own roots (`OwnBounds::root`) over node k, or +∞ when
    /// none can be below the cut `c`.
    ///
    /// g(τ) = max over the node's directions of uᵀ(z̃ + τṽ) is convex, so on [0, T] it lies
    /// below its chord: g(τ) ≤ g(0) + τ(g(T) − g(0))/T. With T the cut (raised by 1e-9, so a
    /// member dismissed has its exact root above the cut) that chord is the node's readout
    /// part of margin plus slope, taken jointly: the members' maxima of margin and of slope
    /// are reached by different directions, and near a tie (a state moving along a cap of
    /// directions) their sum is far looser than g(T). A member's trace enters its bound as
    /// −decay·c_iR_i(1 − λτ), which for λτ ≤ 1 is largest for the smallest trace: margin
    /// and slope both take the node's smallest trace, and T is at most 1/λ (lowered by
    /// 1e-9). The curvature is the cone's bound of ã = UᵀFw plus the tree's drift, ≥ each
    /// member's own ũᵀã + δ (and negative for a node the readout decelerates along). No
    /// member's root is below the root of that quadratic, or below T if it has none before
    /// T; +∞ says T is the cut. Planar spans only (see below); other nodes keep the maxima
    /// taken apart.
    #[inline(always)]
    fn node_root<const DP: usize>(&self, k: usize, cx: &RootCtx, c: f64) -> f64 {
        let q = cx.q;
        let nd = &self.nodes[k];
        let (near, far) = (cx.near, cx.far);
        // In a plane, z̃ and ṽ along and across the axis once: z̃ + τṽ's are then two
        // products away.
        let (mut az, mut xz, mut av, mut xv) = (0.0, 0.0, 0.0, 0.0);
        let g0 = if DP == 2 {
            let (c0, c1) = (self.centers[2 * k], self.centers[2 * k + 1]);
            (az, xz) = (
                c0 * near.zp[0] + c1 * near.zp[1],
                c0 * near.zp[1] - c1 * near.zp[0],
            );
            (av, xv) = (
                c0 * far.zp[0] + c1 * far.zp[1],
                c0 * far.zp[1] - c1 * far.zp[0],
            );
            if az >= near.zpn * nd.cos_a {
                near.zpn + near.slack
            } else {
                (az * nd.cos_a + xz.abs() * nd.sin_a).min(near.zpn) + near.slack
            }
        } else {
            self.cone_max::<DP>(k, near)
        };
        let m = g0 - (nd.theta_min + cx.decay * nd.trace_min * (1.0 - 1e-12)) + q.slack;
        if m >= 0.0 {
            return 0.0;
        }
        if m == f64::NEG_INFINITY {
            // Nobody in the node may fire.
            return f64::INFINITY;
        }
        // The members' curvatures ũᵀã + δ are at most the cone's bound of ã plus δ: negative
        // where the readout decelerates along the node, as it does toward the next spiker.
        let curv = self.cone_max::<DP>(k, cx.accel) + 1e-12 * cx.norms.2 + cx.drift;
        let cut = c * (1.0 + 1e-9);
        let t = cut.min(self.trace_reach);
        if DP != 2 || nd.sin_a < 1e-6 || t.is_nan() || t <= 0.0 {
            // Planar spans only: in one direction (a pool's nodes) or the whole circle the
            // chord is no tighter than the maxima taken apart (g is linear, or the bound is
            // ‖z̃ + τṽ‖), and in the closed loop's pools it cost 1.5 % for nothing; in the
            // BDP's 6-D span a chord's norm and root cost 7.5 % of the run for 4.6 % fewer
            // nodes.
            let s =
                self.cone_max::<DP>(k, far) + self.lambda * cx.decay * nd.trace_max * (1.0 + 1e-12);
            return quadratic_root(m, s, curv) * (1.0 - 1e-9);
        }
        let g = |t: f64| {
            let (a, x) = (az + t * av, (xz + t * xv).abs());
            // Within the cone (β ≤ α, sin α ≥ 0) the bound is ‖z̃ + τṽ‖.
            let top = if a * nd.sin_a >= x * nd.cos_a {
                (a * a + x * x).sqrt()
            } else {
                a * nd.cos_a + x * nd.sin_a
            };
            top + near.slack + t * far.slack
        };
        let trace_slope = self.lambda * cx.decay * nd.trace_min * (1.0 + 1e-12);
        // Each chord's root in units of its T (m + ρ(ΔT + trace·T) + Cρ²T²/2): one division,
        // the root's own.
        let r = t * quadratic_root(m, g(t) - g0 + trace_slope * t, curv * t * t);
        if r < t {
            // The chord over the whole cut is loose for a root well inside it: once more
            // over [0, T₂], T₂ just past that root. No root is below T₂ if this chord has
            // none before it.
            let t2 = CHORD_REACH * r;
            if t2 < t {
                let r2 = t2 * quadratic_root(m, g(t2) - g0 + trace_slope * t2, curv * t2 * t2);
                return r.max(r2.min(t2)) * (1.0 - 1e-9);
            }
            r * (1.0 - 1e-9)
        } else if t < cut {
            t * (1.0 - 1e-9)
        } else {
            f64::INFINITY
        }
    }

    /// Lower bounds of the own roots (`OwnBounds::root`) of leaf positions lo..hi
    /// into `out`, from their leaf data (no exponential), with the readouts taken in the span
    /// (Pᵀu against Pᵀz̃: d_p products, not d; the span's allowance covers what the
    /// projection leaves out). The positions go side by side through each coordinate and
    /// then through a root without branches, so the loops run over lanes. In wide spans only
    /// the positions whose bound reaches threshold by `cut` get a root (a square root and a
    /// division), the others +∞: their root is past the cut, so no query keeps them.
    #[inline(always)]
    fn leaf_roots<const DP: usize>(
        &self,
        lo: usize,
        hi: usize,
        cx: &RootCtx,
        cut: f64,
        out: &mut [f64],
    ) {
        let (q, decay) = (cx.q, cx.decay);
        let (dp, n) = (if DP > 0 { DP } else { self.dp }, self.ids.len());
        let (near, far, accel) = (cx.near, cx.far, cx.accel);
        let len = hi - lo;
        let (mut along, mut vel) = ([0.0; LEAF_SIZE_WIDE], [0.0; LEAF_SIZE_WIDE]);
        let mut acc = [0.0; LEAF_SIZE_WIDE];
        let (along, vel, acc) = (&mut along[..len], &mut vel[..len], &mut acc[..len]);
        for k in 0..dp {
            let col = &self.span_dirs[k * n + lo..k * n + hi];
            let (zk, vk, ak) = (near.zp[k], far.zp[k], accel.zp[k]);
            for (((a, v), c), &u) in along
                .iter_mut()
                .zip(vel.iter_mut())
                .zip(acc.iter_mut())
                .zip(col)
            {
                *a += u * zk;
                *v += u * vk;
                *c += u * ak;
            }
        }
        let m_allow = 1e-12 * cx.norms.0 + near.slack + q.slack;
        let s_allow = 1e-12 * cx.norms.1 + far.slack;
        let c_allow = 1e-12 * cx.norms.2 + accel.slack + cx.drift;
        let (theta, trace) = (&self.theta[lo..hi], &self.trace[lo..hi]);
        if dp <= 2 {
            // Narrow spans: the tree opens few leaves, and most of their positions are near.
            for j in 0..len {
                let m = leaf_margin(along[j], theta[j], trace[j], decay) + m_allow;
                let s = vel[j] + s_allow + self.lambda * decay * trace[j] * (1.0 + 1e-12);
                out[j] = root_no_branch(m.min(0.0), s, acc[j] + c_allow) * (1.0 - 1e-9);
            }
            return;
        }
        // Wide spans (BDP: −4 % CPU; bench scn in 2-D: +3.5 %, hence not there): with C ≥ 0
        // the bound m + sτ + Cτ²/2 is convex and starts below 0 unless m ≥ 0, so its root is
        // below the cut only if it is ≥ 0 at the cut; tested a little past the cut, with the
        // rounding of its three terms allowed for. A concave bound (C < 0) may cross and
        // fall back before the cut, so it always gets its root.
        let at = if cut.is_finite() {
            cut * (1.0 + 1e-6)
        } else {
            f64::MAX
        };
        let mut any = false;
        for j in 0..len {
            let m = leaf_margin(along[j], theta[j], trace[j], decay) + m_allow;
            let s = vel[j] + s_allow + self.lambda * decay * trace[j] * (1.0 + 1e-12);
            let c = acc[j] + c_allow;
            let (lin, quad) = (at * s, 0.5 * c * at * at);
            let reach = m + lin + quad + 1e-12 * (m.abs() + lin.abs() + quad.abs());
            let near_cut = m >= 0.0 || reach >= 0.0 || c < 0.0 || !cut.is_finite();
            along[j] = m;
            vel[j] = s;
            acc[j] = c;
            out[j] = if near_cut { f64::NAN } else { f64::INFINITY };
            any |= near_cut;
        }
        if any {
            for j in 0..len {
                if out[j].is_nan() {
                    out[j] = root_no_branch(along[j].min(0.0), vel[j], acc[j]) * (1.0 - 1e-9);
                }
            }
        }
    }

    #[inline]
    fn leaf_score(&self, pos: usize, z_read: &[f64], decay: f64) -> f64 {
        self.leaf_score_in::<0>(pos, z_read, decay)
    }

    /// [`Self::leaf_score`] for readouts of dimension `D` (0: any).
    #[inline(always)]
    fn leaf_score_in<const D: usize>(&self, pos: usize, z_read: &[f64], decay: f64) -> f64 {
        self.margin_of(pos, dot_in::<D>(self.dir::<D>(pos), z_read), decay)
    }

    /// Scaled margin of position `pos` given its readout uᵀz̃ (traces lowered by 1e-12).
    #[inline(always)]
    fn margin_of(&self, pos: usize, along: f64, decay: f64) -> f64 {
        leaf_margin(along, self.theta[pos], self.trace[pos], decay)
    }

    /// Unit direction of position `pos` (full coordinates).
    #[inline(always)]
    fn dir<const D: usize>(&self, pos: usize) -> &[f64] {
        let d = if D > 0 { D } else { self.d };
        &self.dirs[pos * d..(pos + 1) * d]
    }
}

/// A position's margin from its readout `along`, threshold and reset trace (the trace's
/// decay rounded so the margin is not underestimated): one formula for single positions and
/// for a leaf's lanes.
#[inline(always)]
fn leaf_margin(along: f64, theta: f64, trace: f64, decay: f64) -> f64 {
    along - theta - decay * trace * (1.0 - 1e-12)
}

/// [`quadratic_root`] as selects rather than branches (the same numbers), for lanes.
#[inline(always)]
fn root_no_branch(m: f64, slope: f64, curv: f64) -> f64 {
    let r = -2.0 * m / (slope + (slope * slope - 2.0 * curv * m).sqrt());
    let nan = if m == 0.0 { 0.0 } else { f64::INFINITY };
    let r = if r < 0.0 { f64::INFINITY } else { r };
    if r.is_nan() {
        nan
    } else {
        r
    }
}

/// uᵀv for a bound that allows 1e-12·‖v‖ of rounding (‖u‖ = 1): four partial sums, so a
/// long readout is not one chain of dependent additions. Fixed lengths as [`dot_in`].
#[inline(always)]
fn dot_bound<const D: usize>(u: &[f64], v: &[f64]) -> f64 {
    if D > 0 {
        return dot_in::<D>(u, v);
    }
    let n4 = u.len() / 4 * 4;
    let mut acc = [0.0; 4];
    for (a, b) in u[..n4].chunks_exact(4).zip(v[..n4].chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += a[k] * b[k];
        }
    }
    let tail: f64 = u[n4..].iter().zip(&v[n4..]).map(|(a, b)| a * b).sum();
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// uᵀv summed left to right, unrolled when the length `D` is fixed (0: any length).
#[inline(always)]
fn dot_in<const D: usize>(u: &[f64], v: &[f64]) -> f64 {
    if D == 0 {
        return u.iter().zip(v).map(|(a, b)| a * b).sum();
    }
    let (u, v) = (&u[..D], &v[..D]);
    // −0 + x = x: the same sum as the iterator's.
    u[1..]
        .iter()
        .zip(&v[1..])
        .fold(u[0] * v[0], |s, (a, b)| s + a * b)
}

#[cfg(test)]
mod tests {
    use super::super::kernels;
    use super::*;
    use crate::network::bench::standard_network;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Runs `f` on a root query of `tree` at time t from the readout point, velocity and
    /// acceleration `zva`, with one drift and a list of two.
    fn with_query(
        tree: &ReadoutTree,
        zva: [&[f64]; 3],
        drift: f64,
        horizon: f64,
        t: f64,
        f: impl FnOnce(&RootCtx),
    ) {
        let [z, v, a] = zva;
        let norms = (kernels::norm(z), kernels::norm(v), kernels::norm(a));
        let (mut near, mut far, mut accel) = Default::default();
        Projected::fill(&mut near, tree, z, norms.0);
        Projected::fill(&mut far, tree, v, norms.1);
        Projected::fill(&mut accel, tree, a, norms.2);
        let q = RootQuery {
            horizon,
            accel: a,
            norms,
            drifts: &[drift],
            slack: 0.0,
            t_rho: t,
            limits: &[1],
            proofs: false,
        };
        f(&RootCtx {
            near: &near,
            far: &far,
            accel: &accel,
            norms,
            decay: tree.decay(t),
            q: &q,
            drift,
            keep: 2,
        });
    }

    /// The forest of the `bench scn` network of n neurons (one planar tree), and n.
    fn benchmark_forest(n: usize, seed: u64) -> (usize, Forest) {
        let net = standard_network(n, seed).unwrap().network;
        let spans = Spans::new(&net, &vec![false; n]);
        (n, Forest::build(&net, &spans))
    }

    fn random_vec(rng: &mut ChaCha8Rng, d: usize, norm: f64) -> Vec<f64> {
        let v: Vec<f64> = (0..d).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.iter().map(|x| x * norm / n).collect()
    }

    /// A refresh that stops at the first unchanged node leaves every node as a full
    /// bottom-up refresh would, bit for bit, through spikes (traces), refractory periods and
    /// silencing (θ to +∞ and back).
    #[test]
    fn refresh_up_stops_only_where_nothing_above_changes() {
        let (n, mut forest) = benchmark_forest(600, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let key = |nd: &Node| [nd.theta_min, nd.trace_min, nd.trace_max].map(f64::to_bits);
        for step in 0..3000 {
            let i = rng.gen_range(0..n);
            let t = 1e-3 * step as f64;
            if rng.gen_bool(0.7) {
                forest.on_spike(i, rng.gen_range(0.1..2.0), t, rng.gen_bool(0.8));
            } else {
                forest.set_eligible(i, rng.gen_bool(0.5));
            }
            let tree = &forest.trees[0];
            let mut full = tree.clone();
            full.refresh_all();
            for (a, b) in tree.nodes.iter().zip(&full.nodes) {
                assert_eq!(key(a), key(b), "step {step}: a node is stale");
            }
        }
    }

    /// The nodes and leaf runs a wide window seeds the search with make up its ranges
    /// exactly: every position once, none outside.
    #[test]
    fn window_cover_is_exactly_its_ranges() {
        let (n, forest) = benchmark_forest(10_000, 2);
        let tree = &forest.trees[0];
        // At rest with a large curvature every bound is finite, so every piece is offered.
        let zero = vec![0.0; tree.d];
        let drift = 1e6 * tree.theta_fixed[0];
        with_query(
            tree,
            [&zero, &zero, &zero],
            drift,
            f64::INFINITY,
            0.0,
            |cx| {
                let mut rng = ChaCha8Rng::seed_from_u64(3);
                let (mut heap, mut runs, mut blocks) = (BinaryHeap::new(), Vec::new(), Vec::new());
                let mut stats = EventStats::default();
                for _ in 0..500 {
                    let a = rng.gen_range(0..n as u32);
                    let b = rng.gen_range(a..=n as u32);
                    heap.clear();
                    runs.clear();
                    blocks.clear();
                    let mut fr = Frontier {
                        queued: None,
                        heap: &mut heap,
                        runs: &mut runs,
                        blocks: &mut blocks,
                    };
                    tree.cover::<2>(0, a, b, &mut fr, cx, f64::INFINITY, &mut stats);
                    let queued = fr.queued;
                    let mut pieces: Vec<(u32, u32)> = heap
                        .iter()
                        .map(|r| r.0)
                        .chain(queued)
                        .map(|key| {
                            let code = key as u32;
                            if code & RUN != 0 {
                                let [lo, _, len, _] = runs[(code & !RUN) as usize];
                                (lo, lo + len)
                            } else {
                                let nd = &tree.nodes[code as usize];
                                (nd.lo, nd.hi)
                            }
                        })
                        .collect();
                    pieces.sort_unstable();
                    let mut at = a;
                    for (lo, hi) in pieces {
                        assert_eq!(lo, at, "range {a}..{b}");
                        at = hi;
                    }
                    assert_eq!(at, b, "range {a}..{b}");
                }
            },
        );
    }

    /// A planar tree's window leaves out only positions whose lane bound (a lower bound of
    /// the own root) is at or past the window's reach, over random readout points near
    /// threshold, velocities, accelerations, drifts, traces, refractory flags and widths.
    #[test]
    fn window_leaves_out_only_positions_that_cannot_cross_by_its_reach() {
        let (n, mut forest) = benchmark_forest(1600, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let t = 0.05;
        for i in 0..n {
            if rng.gen_bool(0.5) {
                let rho = rng.gen_range(0.0..1e3) * (rng.gen_range(-10.0..0.0f64)).exp();
                forest.on_spike(i, rho, t - rng.gen_range(0.0..0.05), rng.gen_bool(0.9));
            }
        }
        let tree = &forest.trees[0];
        let arcs = tree.arcs.as_ref().expect("a planar tree of 1600");
        let theta = tree.theta_fixed[0];
        let d = tree.d;
        let (mut windows, mut inside_early, mut outside) = (0, 0, 0);
        for _ in 0..3000 {
            let (zn, vn, an) = (
                theta * rng.gen_range(0.8..1.1),
                theta / 1e-4 * 10f64.powf(rng.gen_range(-4.0..0.5)),
                theta / 1e-5 * rng.gen_range(0.0..1.0),
            );
            let z = random_vec(&mut rng, d, zn);
            let v = random_vec(&mut rng, d, vn);
            let a = random_vec(&mut rng, d, an);
            let drift = rng.gen_range(0.0..1.0) * theta / 1e-5;
            with_query(tree, [&z, &v, &a], drift, 1.0, t, |cx| {
                arcs.half.set(rng.gen_range(4.0..120.0));
                let Some(w) = Window::of(tree, arcs, cx, cx.q.horizon) else {
                    return;
                };
                windows += 1;
                let inside = |p: u32| w.ranges[..w.len].iter().any(|&(lo, hi)| lo <= p && p < hi);
                let mut lbs = [f64::INFINITY; LEAF_SIZE_WIDE];
                for lo in (0..n).step_by(LEAF_SIZE_WIDE) {
                    let hi = n.min(lo + LEAF_SIZE_WIDE);
                    tree.leaf_roots::<2>(lo, hi, cx, f64::INFINITY, &mut lbs);
                    for (j, &lb) in lbs[..hi - lo].iter().enumerate() {
                        let p = (lo + j) as u32;
                        if inside(p) {
                            inside_early += (lb < w.reach) as usize;
                        } else {
                            outside += 1;
                            assert!(
                                lb >= w.reach,
                                "position {p}: bound {lb} < reach {}",
                                w.reach
                            );
                        }
                    }
                }
            });
        }
        println!("{windows} windows, {inside_early} early inside, {outside} left out");
        // The windows are narrow and meet crossings, so the check is not empty.
        assert!(windows > 1000, "{windows} windows");
        assert!(inside_early > 1000, "{inside_early} early positions inside");
        assert!(outside > 100 * windows, "{outside} positions left out");
    }
}
