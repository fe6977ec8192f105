//! Feedforward pools: neurons whose next spike is known in closed form, scheduled outside
//! the search.
//!
//! **Contract.** A feedforward pool is every neuron of one population that reads one latent
//! coordinate c with one weight a (V_i = a·z_c, no reset trace: κ = 0), where
//! - z_c evolves on its own: row c of F is f·e_cᵀ, so ż_c = f·z_c + b_c;
//! - only the pool's own spikes move z_c, each by the same j with a·j < 0.
//!
//! The afferent pools of a compiled controller are such pools (each codes one sign of one
//! held sensory channel). Between the pool's own spikes V(t) is then known in closed form,
//! whatever the rest of the network does, and the pool's next spike is the first time its
//! lowest eligible threshold is reached, or the release of a refractory member with a lower
//! threshold that V has already passed. The engine ends a substep there (a little after the
//! exact time, by half `time_tol_s`, so that the state at the spike is above threshold
//! despite rounding), fires the pool's members that are then at or above threshold, lowest
//! threshold first, and leaves the pool's neurons out of every search. A pool spike costs one
//! logarithm instead of a tree query and a located root, and its members' refractory ends
//! are not substep boundaries.

use std::collections::VecDeque;

use crate::network::latent::{LatentNetwork, LatentState};

/// One feedforward pool (module docs).
#[derive(Debug, Clone)]
pub(super) struct Pool {
    /// The coordinate c it reads.
    coord: usize,
    /// Readout weight a: V = a·z_c.
    weight: f64,
    /// f = F_cc.
    leak: f64,
    /// Members by threshold, lowest first (ties by index).
    members: Vec<u32>,
    thresholds: Vec<f64>,
    /// Bit p: member p may fire (not refractory, not silenced).
    eligible: Vec<u64>,
    /// (release time, position) of refractory members, earliest first: one refractory period
    /// for all, so they end in the order they started.
    releases: VecDeque<(f64, u32)>,
    refractory_s: f64,
}

impl Pool {
    /// The position of the lowest eligible threshold.
    fn lowest(&self) -> Option<usize> {
        self.eligible
            .iter()
            .enumerate()
            .find(|(_, &w)| w != 0)
            .map(|(k, &w)| 64 * k + w.trailing_zeros() as usize)
    }

    fn set_bit(&mut self, pos: usize, on: bool) {
        let (k, bit) = (pos / 64, 1u64 << (pos % 64));
        if on {
            self.eligible[k] |= bit;
        } else {
            self.eligible[k] &= !bit;
        }
    }

    /// Ends the refractory periods over by t (silenced members stay off).
    pub(super) fn release(&mut self, t: f64, state: &LatentState) {
        while let Some(&(r, pos)) = self.releases.front() {
            if r > t {
                break;
            }
            self.releases.pop_front();
            let silenced = state.silenced()[self.members[pos as usize] as usize];
            self.set_bit(pos as usize, !silenced);
        }
    }

    /// Time from now until V reaches `th` from V = `v0` with drive b_c = `drive`, ∞ if never
    /// under this input.
    fn time_to(&self, v0: f64, drive: f64, th: f64) -> f64 {
        if v0 >= th {
            return 0.0;
        }
        let tau = if self.leak == 0.0 {
            (th - v0) / (self.weight * drive)
        } else {
            // V(τ) = V∞ + (v0 − V∞)e^{fτ}: τ = ln(1 + (th − v0)/(v0 − V∞))/f.
            let v_inf = -self.weight * drive / self.leak;
            ((th - v0) / (v0 - v_inf)).ln_1p() / self.leak
        };
        if tau >= 0.0 {
            tau
        } else {
            f64::INFINITY
        }
    }

    /// The time of the pool's next spike after t (module docs), +∞ if none under the
    /// current input; `late` is added to a crossing so the state there is above threshold.
    pub(super) fn next_spike(&self, t: f64, z: &[f64], b: &[f64], late: f64) -> f64 {
        let v0 = self.weight * z[self.coord];
        let drive = b[self.coord];
        let mut best = match self.lowest() {
            Some(p) => t + self.time_to(v0, drive, self.thresholds[p]) + late,
            None => f64::INFINITY,
        };
        // A member released before `best` fires at its release if V has passed its
        // threshold by then; the queue is in time order, so stop at the first release
        // after `best`.
        for &(r, pos) in &self.releases {
            if r >= best {
                break;
            }
            let cross = t + self.time_to(v0, drive, self.thresholds[pos as usize]) + late;
            best = best.min(cross.max(r));
        }
        best
    }

    /// The member to fire now, if the lowest eligible threshold is reached at `z`.
    pub(super) fn due(&self, z: &[f64]) -> Option<usize> {
        let p = self.lowest()?;
        (self.weight * z[self.coord] >= self.thresholds[p]).then_some(p)
    }

    /// The neuron at position `pos`.
    pub(super) fn neuron(&self, pos: usize) -> usize {
        self.members[pos] as usize
    }

    /// Member `pos` fired at t.
    pub(super) fn fired(&mut self, pos: usize, t: f64) {
        if self.refractory_s > 0.0 {
            self.set_bit(pos, false);
            self.releases.push_back((t + self.refractory_s, pos as u32));
        }
    }

    /// Silencing of member `pos` changed: its bit follows its eligibility now, and a
    /// refractory member let go is released at the end of its period.
    pub(super) fn silencing_changed(
        &mut self,
        pos: usize,
        net: &LatentNetwork,
        state: &LatentState,
    ) {
        let neuron = self.members[pos] as usize;
        let t = state.t_s();
        self.set_bit(pos, state.eligible(net, neuron, t));
        let queued = self.releases.iter().any(|&(_, p)| p as usize == pos);
        if !state.silenced()[neuron] && !state.eligible(net, neuron, t) && !queued {
            let r = state.last_spike_s(neuron) + self.refractory_s;
            let at = self.releases.partition_point(|&(q, _)| q <= r);
            self.releases.insert(at, (r, pos as u32));
        }
    }

    pub(super) fn len(&self) -> usize {
        self.members.len()
    }
}

/// The feedforward pools of `net` (module docs), with the members' eligibility in `state`.
pub(super) fn feedforward_pools(net: &LatentNetwork, state: &LatentState) -> Vec<Pool> {
    let n = net.neurons();
    let (f, readout, jumps) = (net.f(), net.readout(), net.jumps());
    // (population, coordinate, weight bits) → members.
    let mut groups: Vec<((u8, usize, u64), Vec<u32>)> = Vec::new();
    for i in 0..n {
        if net.pop(i).kappa != 0.0 {
            continue;
        }
        let col = readout.column(i);
        let mut nz = col.iter().enumerate().filter(|(_, &v)| v != 0.0);
        let (Some((c, &a)), None) = (nz.next(), nz.next()) else {
            continue;
        };
        let key = (net.population_of()[i], c, a.to_bits());
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, m)) => m.push(i as u32),
            None => groups.push((key, vec![i as u32])),
        }
    }
    let mut pools = Vec::new();
    for ((_, c, a_bits), mut ids) in groups {
        let a = f64::from_bits(a_bits);
        let own_row = (0..f.ncols()).all(|k| k == c || f[(c, k)] == 0.0);
        let j = jumps[(c, ids[0] as usize)];
        let self_reset = a * j < 0.0 && ids.iter().all(|&i| jumps[(c, i as usize)] == j);
        let mut inside = vec![false; n];
        ids.iter().for_each(|&i| inside[i as usize] = true);
        let others_still = (0..n).all(|k| inside[k] || jumps[(c, k)] == 0.0);
        if !(own_row && self_reset && others_still) {
            continue;
        }
        let th = net.thresholds();
        ids.sort_by(|&x, &y| th[x as usize].total_cmp(&th[y as usize]).then(x.cmp(&y)));
        let refractory_s = net.pop(ids[0] as usize).refractory_s;
        let mut pool = Pool {
            coord: c,
            weight: a,
            leak: f[(c, c)],
            thresholds: ids.iter().map(|&i| th[i as usize]).collect(),
            eligible: vec![0; ids.len().div_ceil(64)],
            releases: VecDeque::new(),
            refractory_s,
            members: ids,
        };
        // Members refractory at the start end in the order they started.
        let mut pending: Vec<(f64, u32)> = Vec::new();
        for pos in 0..pool.members.len() {
            let i = pool.members[pos] as usize;
            if state.eligible(net, i, state.t_s) {
                pool.set_bit(pos, true);
            } else if !state.silenced()[i] {
                pending.push((state.last_spike_s(i) + refractory_s, pos as u32));
            }
        }
        pending.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        pool.releases.extend(pending);
        pools.push(pool);
    }
    pools
}
