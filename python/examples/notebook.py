# A notebook-sized session (the README quotes this file; python/tests runs it).
import tomllib
from pathlib import Path

import spindle

# 1. The standing body's LQG controller, as `spindle synth cip --json`.
design = spindle.synth("cip", dt_s=0.01, sigma=1e-2)
print("K =", design["K"], " L =", design["L"].ravel())

# 2. The short spiking-vs-rate comparison (σ 1e-3 and 1e-2, N 200 and 1000, 30 s each),
#    with spikes.npz covering the whole recorded period instead of the 2 s raster window.
# Run from the repository root; relative paths in the dict resolve against base_dir.
config = tomllib.loads(Path("experiments/cip_spiking_vs_rate_quick.toml").read_text())
config["output"]["raster_window_s"] = config["sim"]["duration_s"]
run = spindle.run(config, out="out/notebook_quick", base_dir="experiments")
for row in run.summary:
    print(f"sigma {row['sigma']:.0e}  N {row['neurons']:5d}  theta RMSD rate "
          f"{row['rmsd_deg_rate']:.3f} deg, spiking {row['rmsd_deg_spiking']:.3f} deg")
print("spikes per layer:", run.spike_counts())

# 3. A raster of the recorded spikes, if matplotlib is installed.
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    plt = None
if plt is not None:
    s = run.spikes
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.scatter(s["t"], s["i"], c=s["layer"], s=1, marker="|", cmap="viridis")
    ax.set(xlabel="time (s)", ylabel="neuron (afferent | recurrent | motor)",
           xlim=(s["t_start"], s["t_start"] + 2.0))
    fig.savefig(run.folder / "raster_notebook.png", dpi=120)
    print("raster:", run.folder / "raster_notebook.png")
