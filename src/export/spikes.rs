//! `spikes.npz`, the standard spike file of a run: one row per spike in time order, in the
//! layout Brian2's `SpikeMonitor` (`i`, `t`) and NEST's spike recorder (`senders`, `times`)
//! use, so any of their analysis code reads it after renaming.
//!
//! | array | dtype | shape | meaning |
//! |---|---|---|---|
//! | `t` | `<f8` | [spikes] | spike time, s from the start of the run (warm-up included) |
//! | `i` | `<u4` | [spikes] | global neuron index (layer `l` holds `[layer_offsets[l], layer_offsets[l] + layer_sizes[l])`) |
//! | `layer` | `\|u1` | [spikes] | layer index into `layer_names` |
//! | `t_start`, `t_stop` | `<f8` | [] | the recorded period [t_start, t_stop) (s); a spike-free stretch inside it is silence, not missing data |
//! | `layer_names` | `<U…` | [layers] | e.g. `afferent`, `recurrent`, `motor` |
//! | `layer_offsets`, `layer_sizes` | `<u4` | [layers] | first global index and neuron count per layer |
//!
//! NEST's convention differs only in units and origin: `times` = 1000·`t` (ms) and
//! `senders` = `i` + 1 (node ids start at 1).

use crate::error::{Result, SpindleError};
use crate::export::npy::{read_npz, write_npz, NpzData, NpzEntry};
use crate::record::spikes::SpikeRecorder;
use std::path::Path;

/// The file name every run folder uses.
pub const SPIKES_FILE: &str = "spikes.npz";

/// Spikes borrowed from a recorder, with what a reader needs to interpret them.
#[derive(Debug, Clone, Copy)]
pub struct SpikeView<'a> {
    pub t_s: &'a [f64],
    pub i: &'a [u32],
    pub layer: &'a [u8],
    pub t_start_s: f64,
    pub t_stop_s: f64,
    pub layer_names: &'a [&'a str],
    pub layer_sizes: &'a [usize],
}

impl<'a> SpikeView<'a> {
    /// The stored spikes of `rec` over the recorded period [t_start_s, t_stop_s).
    pub fn of_recorder(
        rec: &'a SpikeRecorder,
        t_start_s: f64,
        t_stop_s: f64,
        layer_names: &'a [&'a str],
        layer_sizes: &'a [usize],
    ) -> Self {
        SpikeView {
            t_s: rec.times_s(),
            i: rec.neurons(),
            layer: rec.populations(),
            t_start_s,
            t_stop_s,
            layer_names,
            layer_sizes,
        }
    }
}

/// A spike file read back (owned).
#[derive(Debug, Clone, PartialEq)]
pub struct SpikeFile {
    pub t_s: Vec<f64>,
    pub i: Vec<u32>,
    pub layer: Vec<u8>,
    pub t_start_s: f64,
    pub t_stop_s: f64,
    pub layer_names: Vec<String>,
    pub layer_offsets: Vec<u32>,
    pub layer_sizes: Vec<u32>,
}

impl SpikeFile {
    /// Spikes per layer, in `layer_names` order.
    pub fn counts_per_layer(&self) -> Vec<u64> {
        let mut counts = vec![0u64; self.layer_names.len()];
        for &l in &self.layer {
            if let Some(c) = counts.get_mut(l as usize) {
                *c += 1;
            }
        }
        counts
    }

    /// Spike times and layer-local indices of the layer called `name` (Brian2's `t`, `i` of
    /// one group).
    pub fn layer_spikes(&self, name: &str) -> Option<(Vec<f64>, Vec<u32>)> {
        let l = self.layer_names.iter().position(|n| n == name)?;
        let off = self.layer_offsets[l];
        Some(
            self.t_s
                .iter()
                .zip(&self.i)
                .zip(&self.layer)
                .filter(|(_, &p)| p as usize == l)
                .map(|((&t, &i), _)| (t, i - off))
                .unzip(),
        )
    }
}

fn bad(path: &Path, what: &str, why: impl Into<String>) -> SpindleError {
    SpindleError::Usage(format!(
        "spike file {}: `{what}`: {}",
        path.display(),
        why.into()
    ))
}

/// Checks what a reader relies on: equal lengths, every layer known and every index inside
/// its layer's range, times ordered and inside [t_start, t_stop].
fn check(
    path: &Path,
    t: &[f64],
    i: &[u32],
    layer: &[u8],
    span: (f64, f64),
    offsets: &[u64],
    sizes: &[u64],
) -> Result<()> {
    if t.len() != i.len() || t.len() != layer.len() {
        return Err(bad(
            path,
            "t, i, layer",
            format!("lengths differ: {} {} {}", t.len(), i.len(), layer.len()),
        ));
    }
    if !(span.0.is_finite() && span.1.is_finite() && span.0 <= span.1) {
        return Err(bad(
            path,
            "t_start, t_stop",
            format!("[{}, {}] is not a finite interval", span.0, span.1),
        ));
    }
    for k in 0..t.len() {
        let l = layer[k] as usize;
        let (Some(&off), Some(&size)) = (offsets.get(l), sizes.get(l)) else {
            return Err(bad(path, "layer", format!("spike {k} names layer {l}")));
        };
        let idx = i[k] as u64;
        if idx < off || idx >= off + size {
            return Err(bad(
                path,
                "i",
                format!(
                    "spike {k}: neuron {idx} is outside layer {l} [{off}, {})",
                    off + size
                ),
            ));
        }
        if !(t[k] >= span.0 && t[k] <= span.1) || (k > 0 && t[k] < t[k - 1]) {
            return Err(bad(
                path,
                "t",
                format!(
                    "spike {k} at {} s is out of order or outside the period",
                    t[k]
                ),
            ));
        }
    }
    Ok(())
}

/// Writes `spikes` to `path` (normally `<run folder>/spikes.npz`), atomically.
pub fn write_spikes(path: &Path, spikes: &SpikeView) -> Result<()> {
    let layers = spikes.layer_names.len();
    if spikes.layer_sizes.len() != layers || layers > 256 {
        return Err(bad(
            path,
            "layer_names, layer_sizes",
            format!(
                "{} names for {} sizes (at most 256 layers)",
                layers,
                spikes.layer_sizes.len()
            ),
        ));
    }
    let mut offsets = Vec::with_capacity(layers);
    let mut next = 0u64;
    for &s in spikes.layer_sizes {
        offsets.push(next);
        next += s as u64;
    }
    if next > u64::from(u32::MAX) {
        return Err(bad(path, "layer_sizes", "more neurons than u32 indices"));
    }
    let sizes: Vec<u64> = spikes.layer_sizes.iter().map(|&s| s as u64).collect();
    check(
        path,
        spikes.t_s,
        spikes.i,
        spikes.layer,
        (spikes.t_start_s, spikes.t_stop_s),
        &offsets,
        &sizes,
    )?;
    let offsets: Vec<u32> = offsets.iter().map(|&o| o as u32).collect();
    let sizes: Vec<u32> = sizes.iter().map(|&s| s as u32).collect();
    let n = [spikes.t_s.len() as u64];
    let l = [layers as u64];
    let (start, stop) = ([spikes.t_start_s], [spikes.t_stop_s]);
    write_npz(
        path,
        &[
            NpzEntry {
                name: "t",
                shape: &n,
                data: NpzData::F64(spikes.t_s),
            },
            NpzEntry {
                name: "i",
                shape: &n,
                data: NpzData::U32(spikes.i),
            },
            NpzEntry {
                name: "layer",
                shape: &n,
                data: NpzData::U8(spikes.layer),
            },
            NpzEntry {
                name: "t_start",
                shape: &[],
                data: NpzData::F64(&start),
            },
            NpzEntry {
                name: "t_stop",
                shape: &[],
                data: NpzData::F64(&stop),
            },
            NpzEntry {
                name: "layer_names",
                shape: &l,
                data: NpzData::Str(spikes.layer_names),
            },
            NpzEntry {
                name: "layer_offsets",
                shape: &l,
                data: NpzData::U32(&offsets),
            },
            NpzEntry {
                name: "layer_sizes",
                shape: &l,
                data: NpzData::U32(&sizes),
            },
        ],
    )
}

/// Reads and checks a spike file written by [`write_spikes`] (or by anyone following the
/// module's table).
pub fn read_spikes(path: &Path) -> Result<SpikeFile> {
    let scalar = |name: &str| -> Result<f64> {
        let (shape, v) = read_npz::<f64>(path, name)?;
        match (shape.is_empty(), v.as_slice()) {
            (true, [x]) => Ok(*x),
            _ => Err(bad(path, name, "must be a scalar")),
        }
    };
    let (_, t_s) = read_npz::<f64>(path, "t")?;
    let (_, i) = read_npz::<u32>(path, "i")?;
    let (_, layer) = read_npz::<u8>(path, "layer")?;
    let (_, layer_names) = read_npz::<String>(path, "layer_names")?;
    let (_, layer_offsets) = read_npz::<u32>(path, "layer_offsets")?;
    let (_, layer_sizes) = read_npz::<u32>(path, "layer_sizes")?;
    let file = SpikeFile {
        t_s,
        i,
        layer,
        t_start_s: scalar("t_start")?,
        t_stop_s: scalar("t_stop")?,
        layer_names,
        layer_offsets,
        layer_sizes,
    };
    if file.layer_offsets.len() != file.layer_names.len()
        || file.layer_sizes.len() != file.layer_names.len()
    {
        return Err(bad(
            path,
            "layer_names, layer_offsets, layer_sizes",
            "lengths differ",
        ));
    }
    let offsets: Vec<u64> = file.layer_offsets.iter().map(|&o| o as u64).collect();
    let sizes: Vec<u64> = file.layer_sizes.iter().map(|&s| s as u64).collect();
    check(
        path,
        &file.t_s,
        &file.i,
        &file.layer,
        (file.t_start_s, file.t_stop_s),
        &offsets,
        &sizes,
    )?;
    Ok(file)
}
