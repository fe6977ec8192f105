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
    /// The first word of `eligible` with a bit set (its length if none): the lowest members
    /// of a busy pool are the refractory ones, and a pool of 25 000 has 391 words.
    first_word: usize,
    /// (release time, position) of refractory members, earliest first: one refractory period
    /// for all, so they end in the order they started.
    releases: VecDeque<(f64, u32)>,
    /// The position in `releases` of the lowest threshold and, after it, of the lowest of
    /// those queued later, recursively (a monotone queue). A member is queued at most once
    /// (it is refractory until released), so a position names its entry.
    lowest_queued: VecDeque<u32>,
    refractory_s: f64,
}

impl Pool {
    /// The position of the lowest eligible threshold.
    fn lowest(&self) -> Option<usize> {
        let k = self.first_word;
        let w = *self.eligible.get(k)?;
        Some(64 * k + w.trailing_zeros() as usize)
    }

    fn set_bit(&mut self, pos: usize, on: bool) {
        let (k, bit) = (pos / 64, 1u64 << (pos % 64));
        if on {
            self.eligible[k] |= bit;
            self.first_word = self.first_word.min(k);
        } else {
            self.eligible[k] &= !bit;
            while self.eligible.get(self.first_word) == Some(&0) {
                self.first_word += 1;
            }
        }
    }

    /// Ends the refractory periods over by t (silenced members stay off).
    pub(super) fn release(&mut self, t: f64, state: &LatentState) {
        while let Some(pos) = self.pop_release(t) {
            let silenced = state.silenced()[self.members[pos] as usize];
            self.set_bit(pos, !silenced);
        }
    }

    /// The first queued release, if it is due by t.
    fn pop_release(&mut self, t: f64) -> Option<usize> {
        let &(r, pos) = self.releases.front()?;
        if r > t {
            return None;
        }
        self.releases.pop_front();
        if self.lowest_queued.front() == Some(&pos) {
            self.lowest_queued.pop_front();
        }
        Some(pos as usize)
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
        let reach = self.reach(v0, drive);
        match self
            .lowest_queued
            .front()
            .map(|&p| self.thresholds[p as usize])
        {
            Some(th) if th <= v0 || th < reach => {}
            _ => return best,
        }
        for &(r, pos) in &self.releases {
            if r >= best {
                break;
            }
            let th = self.thresholds[pos as usize];
            if th > v0 && th >= reach {
                // `time_to` is +∞ there: no logarithm.
                continue;
            }
            let cross = t + self.time_to(v0, drive, th) + late;
            best = best.min(cross.max(r));
        }
        best
    }

    /// A level that no threshold above v0 and at or above it is ever reached from: `time_to`
    /// is +∞ for such a threshold, to the bit (V∞ when V rises toward it, v0 when it does not
    /// rise, +∞ when it rises without bound or a case is undecided). When nothing drives
    /// the pool's channel, its refractory members would otherwise each cost a logarithm
    /// at every substep.
    fn reach(&self, v0: f64, drive: f64) -> f64 {
        if self.leak == 0.0 {
            return if self.weight * drive > 0.0 || drive.is_nan() {
                f64::INFINITY
            } else {
                v0
            };
        }
        let v_inf = -self.weight * drive / self.leak;
        if v0 < v_inf {
            if self.leak < 0.0 {
                v_inf
            } else {
                v0
            }
        } else if v0 > v_inf {
            if self.leak < 0.0 {
                v0
            } else {
                f64::INFINITY
            }
        } else if v0 == v_inf {
            v0
        } else {
            f64::INFINITY
        }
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
            self.queue_lowest(pos as u32);
        }
    }

    fn queue_lowest(&mut self, pos: u32) {
        let th = self.thresholds[pos as usize];
        while let Some(&b) = self.lowest_queued.back() {
            if self.thresholds[b as usize] < th {
                break;
            }
            self.lowest_queued.pop_back();
        }
        self.lowest_queued.push_back(pos);
    }

    /// `lowest_queued` anew, after a release was queued out of order.
    fn requeue_lowest(&mut self) {
        self.lowest_queued.clear();
        for k in 0..self.releases.len() {
            self.queue_lowest(self.releases[k].1);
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
            self.requeue_lowest();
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
            first_word: ids.len().div_ceil(64),
            releases: VecDeque::new(),
            lowest_queued: VecDeque::new(),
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
        pool.requeue_lowest();
        pools.push(pool);
    }
    pools
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn pool(weight: f64, leak: f64, members: usize) -> Pool {
        Pool {
            coord: 0,
            weight,
            leak,
            members: (0..members as u32).collect(),
            thresholds: (0..members).map(|k| 0.1 * k as f64).collect(),
            eligible: vec![0; members.div_ceil(64)],
            first_word: members.div_ceil(64),
            releases: VecDeque::new(),
            lowest_queued: VecDeque::new(),
            refractory_s: 1e-3,
        }
    }

    /// The filter may only skip thresholds whose crossing time is +∞: drawn over every
    /// sign of leak, drive and distance, and at the edges (V∞ itself, v0 itself, no drive).
    #[test]
    fn reach_skips_only_thresholds_never_reached() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut skipped = 0;
        for case in 0..200_000 {
            let leak = [0.0, -300.0, 2.0, -1e-3][case % 4] * rng.gen_range(0.5..2.0);
            let p = pool([1.0, -0.7][case / 4 % 2], leak, 1);
            let v0: f64 = rng.gen_range(-2.0..2.0);
            let drive = match case / 8 % 3 {
                0 => 0.0,
                _ => rng.gen_range(-700.0..700.0),
            };
            let reach = p.reach(v0, drive);
            let v_inf = -p.weight * drive / p.leak;
            let th = match case / 24 % 5 {
                0 => v_inf,
                1 => v0,
                4 => v_inf - rng.gen_range(1e-12..1e-6),
                2 => v0 + rng.gen_range(0.0..1e-9),
                _ => rng.gen_range(-3.0..3.0),
            };
            if th > v0 && th >= reach {
                skipped += 1;
                let tau = p.time_to(v0, drive, th);
                assert_eq!(
                    tau,
                    f64::INFINITY,
                    "leak {leak}, v0 {v0}, drive {drive}, th {th}: skipped but reached"
                );
            }
        }
        assert!(skipped > 50_000, "the filter skipped only {skipped} cases");
    }

    fn bit(p: &Pool, pos: usize) -> bool {
        p.eligible[pos / 64] >> (pos % 64) & 1 == 1
    }

    /// The lowest eligible member and the lowest queued threshold, kept incrementally,
    /// against a scan, over random firings, releases and silencings.
    #[test]
    fn lowest_eligible_and_queued_match_a_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 300;
        let mut p = pool(1.0, -10.0, n);
        p.thresholds = (0..n).map(|_| rng.gen_range(0.0..1.0)).collect();
        for pos in 0..n {
            p.set_bit(pos, rng.gen_bool(0.5));
        }
        let mut t = 0.0;
        for step in 0..20_000 {
            t += rng.gen_range(0.0..2e-5);
            if step % 97 == 0 {
                // Out of order, as a silencing change queues a release: of a refractory
                // member not queued yet.
                let pos = rng.gen_range(0..n) as u32;
                if p.releases.iter().any(|&(_, q)| q == pos) {
                    continue;
                }
                p.set_bit(pos as usize, false);
                let r = t + rng.gen_range(0.0..1e-3);
                let at = p.releases.partition_point(|&(q, _)| q <= r);
                p.releases.insert(at, (r, pos));
                p.requeue_lowest();
            } else if let Some(pos) = (0..n).filter(|&q| bit(&p, q)).nth(rng.gen_range(0..4)) {
                p.fired(pos, t);
            }
            while let Some(pos) = p.pop_release(t) {
                p.set_bit(pos, rng.gen_bool(0.9));
            }
            let scan = (0..n).find(|&q| bit(&p, q));
            assert_eq!(p.lowest(), scan, "step {step}");
            let queued = p
                .releases
                .iter()
                .map(|&(_, pos)| p.thresholds[pos as usize])
                .fold(f64::INFINITY, f64::min);
            let kept = p
                .lowest_queued
                .front()
                .map_or(f64::INFINITY, |&q| p.thresholds[q as usize]);
            assert_eq!(kept, queued, "step {step}");
        }
    }
}
