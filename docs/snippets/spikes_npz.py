# Reading spikes.npz with numpy alone (the README quotes this file; python/tests runs it).
import sys
import numpy as np

run = sys.argv[1] if len(sys.argv) > 1 else "out/cip_spiking_vs_rate_quick"
with np.load(f"{run}/spikes.npz") as s:
    t, i, layer = s["t"], s["i"], s["layer"]        # s, global neuron index, layer index
    names = [str(n) for n in s["layer_names"]]     # afferent, recurrent, motor
    offsets, sizes = s["layer_offsets"], s["layer_sizes"]
    t_start, t_stop = float(s["t_start"]), float(s["t_stop"])
rec = names.index("recurrent")
t_rec, i_rec = t[layer == rec], i[layer == rec] - offsets[rec]  # Brian2's t, i of one group
rate_hz = len(t_rec) / sizes[rec] / (t_stop - t_start)
senders, times_ms = i + 1, 1e3 * t                 # NEST's 1-based senders, times in ms
print(f"{len(t)} spikes in [{t_start}, {t_stop}) s; recurrent {rate_hz:.2f} Hz per neuron")
