//! The readout spans of the engine's neuron groups, shared by the cone tree and the scan.
//!
//! Contract: a group is one population's neurons, blind or not ("Blind trees" in
//! [`super`]), in neuron order. Its members' unit readouts ũ_i lie in a span P of dimension
//! d_p (or the whole readout, `proj` = `None`) to within `tol`, and for every member
//! - ũ_iᵀa ≤ ‖Pᵀa‖ + tol·‖a‖ for any a in readout coordinates,
//! - ‖ũ_iᵀUᵀF v‖ ≤ `uf_norm`·‖v‖ for any latent v.
//!
//! So a member's curvature ũ_iᵀUᵀFw + δ_g, with the group's drift δ_g = `uf_norm`·‖w‖(e^{φh} − 1)
//! ([`Spans::group_drift`]), is ≥ its C(ũ_i) of the module docs of [`super`], and δ_g is far
//! below the whole readout's when the group's span is off the fast coordinates (the bicycles'
//! recurrent complement: ‖PᵀUᵀF‖ = 1.4e3 against ‖UᵀF‖ = 9.1e3; the CIP's recurrent layer:
//! 6.3 against 142). A group over the whole readout uses the stepper's own δ, number for
//! number. The tree and the scan take their bounds from the same groups, so they give the same
//! spikes.

use nalgebra::DMatrix;

use super::kernels::norm;

use crate::network::latent::LatentNetwork;

/// One group's span.
#[derive(Debug, Clone)]
pub(super) struct Group {
    pub(super) population: usize,
    pub(super) blind: bool,
    /// Members in neuron order.
    pub(super) ids: Vec<u32>,
    /// Dimension d_p of the span.
    pub(super) dp: usize,
    /// Pᵀ, d_p × d, row-major (P[k][j] at j·d + k); `None` when the span is everything.
    pub(super) proj: Option<Vec<f64>>,
    /// Relative allowance for the members' distance from the span and the renormalisation
    /// of their projections.
    pub(super) tol: f64,
    /// ‖PᵀUᵀF‖₂ + tol·‖UᵀF‖₂ (‖UᵀF‖₂ without a projection).
    pub(super) uf_norm: f64,
}

/// The groups of a network and the group of each neuron.
#[derive(Debug, Clone)]
pub(super) struct Spans {
    pub(super) groups: Vec<Group>,
    /// Group index of each neuron.
    group_of: Vec<u32>,
}

/// The unit readouts ũ_i in readout coordinates, d per neuron (kept only while building: at
/// 1e5 neurons they are megabytes).
pub(super) fn unit_readouts(net: &LatentNetwork) -> Vec<f64> {
    let d = net.readout_rank();
    let ap = net.readout_proj();
    let mut unit = vec![0.0; net.neurons() * d];
    if d == 0 {
        return unit;
    }
    for (i, u) in unit.chunks_exact_mut(d).enumerate() {
        let nr = net.readout_norms()[i];
        for (k, v) in u.iter_mut().enumerate() {
            *v = ap[(k, i)] / nr;
        }
    }
    unit
}

impl Spans {
    /// Groups by population and `blind[i]`, blind first within a population; empty groups
    /// are left out.
    pub(super) fn new(net: &LatentNetwork, blind: &[bool]) -> Self {
        let d = net.readout_rank();
        let n = net.neurons();
        let unit = unit_readouts(net);
        let uf = net.basis().transpose() * net.f();
        let mut groups = Vec::new();
        let mut group_of = vec![0u32; n];
        for p in 0..net.populations().len() {
            for is_blind in [true, false] {
                let ids: Vec<u32> = (0..n as u32)
                    .filter(|&i| {
                        net.population_of()[i as usize] as usize == p
                            && blind[i as usize] == is_blind
                    })
                    .collect();
                if ids.is_empty() {
                    continue;
                }
                let (dp, proj, resid) = population_span(&unit, &ids, d);
                let mut group = Group {
                    population: p,
                    blind: is_blind,
                    ids,
                    dp,
                    proj,
                    tol: 0.0,
                    uf_norm: net.uf_norm(),
                };
                // A direction's projection has norm ≥ 1 − resid; the allowance absorbs both.
                let shortest = cone_dirs(&group, &unit, d, n).1;
                group.tol = 1e-12 + 2.0 * (resid + (1.0 - shortest).max(0.0));
                if let Some(pm) = &group.proj {
                    group.uf_norm = span_uf_norm(&uf, pm, dp) + group.tol * net.uf_norm();
                }
                for &i in &group.ids {
                    group_of[i as usize] = groups.len() as u32;
                }
                groups.push(group);
            }
        }
        Spans { groups, group_of }
    }

    pub(super) fn group_of(&self, i: usize) -> usize {
        self.group_of[i] as usize
    }

    /// The members' directions as the cones see them: projected and renormalised, d_p per
    /// neuron at the neuron's index (n × d_p), from the `unit` readouts (d per neuron).
    pub(super) fn cone_dirs(&self, g: usize, unit: &[f64]) -> Vec<f64> {
        let n = self.group_of.len();
        cone_dirs(&self.groups[g], unit, unit.len() / n.max(1), n).0
    }

    /// Neuron i's drift bound δ over a spread (`spread` = ‖w‖(e^{φh} − 1)(1 + 1e-9)): its
    /// group's `uf_norm`·`spread` + `rounding`, or `global` (the whole readout's δ) when its
    /// group spans the whole readout. Its curvature is then ũ_iᵀUᵀFw + δ.
    pub(super) fn drift(&self, i: usize, spread: f64, rounding: f64, global: f64) -> f64 {
        self.group_drift(self.group_of(i), spread, rounding, global)
    }

    /// [`Self::drift`] of group g's neurons.
    pub(super) fn group_drift(&self, g: usize, spread: f64, rounding: f64, global: f64) -> f64 {
        match self.groups[g].proj {
            None => global,
            Some(_) => self.groups[g].uf_norm * spread + rounding,
        }
    }
}

/// out = Pᵀv, with Pᵀ given row-major (d_p rows of len(v)).
#[inline]
pub(super) fn project(pt: &[f64], dp: usize, v: &[f64], out: &mut [f64]) {
    let d = v.len();
    for (j, o) in out[..dp].iter_mut().enumerate() {
        let mut acc = 0.0;
        for (a, b) in pt[j * d..(j + 1) * d].iter().zip(v) {
            acc += a * b;
        }
        *o = acc;
    }
}

/// (cone directions, n × d_p by neuron; the shortest projection before renormalising).
fn cone_dirs(group: &Group, unit: &[f64], d: usize, n: usize) -> (Vec<f64>, f64) {
    let dp = group.dp;
    let mut dirs = vec![0.0; n * dp];
    let mut shortest: f64 = 1.0;
    for &i in &group.ids {
        let i = i as usize;
        let u = &unit[i * d..(i + 1) * d];
        let c = &mut dirs[i * dp..(i + 1) * dp];
        match &group.proj {
            None => c.copy_from_slice(u),
            Some(pm) => project(pm, dp, u, c),
        }
        let cn = norm(c);
        shortest = shortest.min(cn);
        if cn > 0.0 {
            c.iter_mut().for_each(|v| *v /= cn);
        }
    }
    (dirs, shortest)
}

/// ‖PᵀM‖₂ (bounded above) for M = UᵀF, P the span's basis (`pm` as [`Group::proj`]).
fn span_uf_norm(uf: &DMatrix<f64>, pm: &[f64], dp: usize) -> f64 {
    let mut out = DMatrix::<f64>::zeros(dp, uf.ncols());
    let mut c = vec![0.0; dp];
    for (j, col) in uf.column_iter().enumerate() {
        project(pm, dp, col.as_slice(), &mut c);
        out.column_mut(j).copy_from_slice(&c);
    }
    let s = out.svd(false, false).singular_values.max();
    s * (1.0 + 1e-10) + f64::MIN_POSITIVE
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
