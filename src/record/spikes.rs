//! Spike recorder, kept apart from the integrators: the simulators only call
//! [`SpikeRecorder::record`]; whether times are stored is the recorder's business.

/// Spike times (s), neuron indices and population indices, plus per-population counts.
///
/// Counting costs one add per spike; storing times costs 13 bytes per spike. Use
/// [`SpikeRecorder::counts_only`] for long runs where only the cost matters.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpikeRecorder {
    store: bool,
    times_s: Vec<f64>,
    neurons: Vec<u32>,
    populations: Vec<u8>,
    counts: Vec<u64>,
}

impl SpikeRecorder {
    /// Records every spike.
    pub fn new() -> Self {
        SpikeRecorder {
            store: true,
            ..Default::default()
        }
    }

    /// Counts spikes per population without storing them.
    pub fn counts_only() -> Self {
        SpikeRecorder::default()
    }

    /// Called by a simulator for each spike, in time order.
    #[inline]
    pub fn record(&mut self, t_s: f64, neuron: u32, population: u8) {
        let p = population as usize;
        if p >= self.counts.len() {
            self.counts.resize(p + 1, 0);
        }
        self.counts[p] += 1;
        if self.store {
            self.times_s.push(t_s);
            self.neurons.push(neuron);
            self.populations.push(population);
        }
    }

    pub fn is_storing(&self) -> bool {
        self.store
    }
    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }
    pub fn neurons(&self) -> &[u32] {
        &self.neurons
    }
    pub fn populations(&self) -> &[u8] {
        &self.populations
    }
    /// Spikes per population index (length = highest population seen + 1).
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }
    /// All spikes counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
    /// Spikes of one neuron (stored spikes only).
    pub fn count_of(&self, neuron: u32) -> usize {
        self.neurons.iter().filter(|&&n| n == neuron).count()
    }
    /// Drops the stored spikes at t ≥ `t_s` (the last ones: spikes arrive in time order) and
    /// their counts, so that what stays is every spike before `t_s`.
    pub fn truncate_from(&mut self, t_s: f64) {
        while let Some(&t) = self.times_s.last() {
            if t < t_s {
                break;
            }
            self.times_s.pop();
            self.neurons.pop();
            if let Some(p) = self.populations.pop() {
                if let Some(c) = self.counts.get_mut(p as usize) {
                    *c -= 1;
                }
            }
        }
    }

    /// Forgets everything recorded so far, keeping the mode.
    pub fn clear(&mut self) {
        self.times_s.clear();
        self.neurons.clear();
        self.populations.clear();
        self.counts.clear();
    }
}
