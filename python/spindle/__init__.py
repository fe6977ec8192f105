"""spindle from Python: the same Rust engine as the ``spindle`` command line.

An LQG balance controller that sees the body only through muscle-spindle feedback, run as the
paper's rate network or compiled into an event-driven spiking network (Maris, arXiv
2403.00951). Plants: ``cip`` (standing body), ``bdp`` and ``sdp`` (rider-bicycle models).

Functions
---------
synth(plant, dt_s, sigma, params)       the LQG design, as ``spindle synth --json``
compile_network(plant, network, ...)    the compiled spiking network's arrays
run(config, out, threads)               run an experiment config, return its ``Run``
load(folder)                            read a run folder
to_nir(network)                         the compiled network as a ``nir.NIRGraph``
bench_scn(neurons, duration_s, ...)     one run of the SCN benchmark, as ``spindle bench scn``
bench_sweep(neurons, ...)               the benchmark over several N, as ``spindle bench sweep``

Errors raise ``spindle.SpindleError`` with the message the command line prints. Runs release
the GIL, and Ctrl-C stops them (``KeyboardInterrupt``) without leaving a half-written folder.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Union

import numpy as np

from . import _native
from ._native import SpindleError, __version__

__all__ = [
    "SpindleError",
    "Run",
    "synth",
    "compile_network",
    "run",
    "load",
    "to_nir",
    "bench_scn",
    "bench_sweep",
    "__version__",
]

PathLike = Union[str, "os.PathLike[str]"]


def _toml_text(config: dict) -> str:
    """TOML text of a dict with a config file's structure (Rust does the writing, so the
    config meets exactly the parser a file meets)."""
    return _native.json_to_toml(json.dumps(config))


def synth(
    plant: str,
    dt_s: float = 0.01,
    sigma: float = 1.0,
    params: Optional[Union[PathLike, dict]] = None,
    speed_mps: float = 5.0,
) -> Dict[str, Any]:
    """Synthesise the LQG controller of a plant, as ``spindle synth PLANT --json`` does.

    Parameters
    ----------
    plant : ``"cip"``, ``"bdp"``, ``"sdp"`` or ``"whipple"``.
    dt_s : control period (s).
    sigma : noise scale σ, the variance of the pure sensory noise ((rad/s²)²).
    params : a plant parameter file (path) or a dict with its TOML structure; default the
        shipped parameters. With ``params`` the design is solved for that plant (the CLI's
        ``--params`` prints the bicycles' plant alone).
    speed_mps : forward speed, for ``whipple`` only (m/s).

    Returns
    -------
    dict with the keys of ``spindle synth --json`` (``A``, ``B``, ``C_sens``, ``C_comp``,
    ``B_lo``, ``A_dt``, ``B_dt``, ``C``, ``Q``, ``R``, ``K``, ``L``, ``noise``, ``poles_lqr``,
    ``poles_kalman``, ``riccati``; the bicycles add ``plant``). Every matrix is a 2-D
    ``numpy.ndarray`` (float64) equal bit for bit to the CLI's numbers.
    """
    if isinstance(params, dict):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "params.toml"
            path.write_text(_toml_text(params))
            return _native.synth(plant, dt_s, sigma, speed_mps, str(path))
    return _native.synth(
        plant, dt_s, sigma, speed_mps, None if params is None else os.fspath(params)
    )


def compile_network(
    plant: str,
    network: Optional[Union[PathLike, dict]] = None,
    sigma: Optional[float] = None,
    dt_s: float = 0.01,
    neurons: Optional[int] = None,
) -> Dict[str, Any]:
    """Compile the plant's LQG predictor into its spike coding network (no simulation).

    Parameters
    ----------
    plant : ``"cip"``, ``"bdp"`` or ``"sdp"`` (shipped parameters and Fig. 2 / Fig. 4 weights).
    network : a shipped spec name (``"small"``, ``"default"``, ``"large"``, ``"bicycle"``,
        ``"bicycle_sparse"``),
        a spec file path, or a dict with the spec's TOML structure; default ``"default"`` for
        the CIP and ``"bicycle"`` for the bicycles.
    sigma : noise scale σ of the design; default 1e-2 (CIP) or 1e-7 (bicycles).
    dt_s : control period (s).
    neurons : override of the recurrent layer size N.

    Returns
    -------
    dict of numpy arrays and dicts:

    - ``layer_names``, ``layer_sizes``, ``layer_offsets`` (first global index per layer),
      ``population`` (layer of each neuron, u8), ``thresholds`` (per neuron);
    - ``decoders``: per layer, in its coded space — ``afferent`` (2p × units: each unit's
      decoder onto its channel and sign), ``recurrent`` (Γ, n × N, in units of the stationary
      spread of x̂), ``motor`` (2m × units: onto each joint's agonist/antagonist readout);
    - the rates: ``lambda_per_s`` (readout decay per layer, 1/s), ``lambda_v_per_s`` (voltage
      leak), ``kappa`` (weight of the self-reset trace), ``refractory_s``;
    - ``continuous``: the continuous equivalent of the discrete predictor, ``A_c``, ``B_c``,
      ``L_c`` (exact at the samples), ``dt_s``, and the normalised ``A_norm``, ``B_norm``,
      ``L_norm``, ``W_norm`` the network implements;
    - ``normalisation``: ``x_bar``, ``u_bar``, ``y0``, ``x_scale``, ``y_scale``, ``u_scale``;
    - ``latent``: the engine's exact form ż = F z + b, V = readoutᵀ z − κρ, a spike of i adds
      ``jumps[:, i]`` to z: ``F``, ``readout``, ``jumps``, ``z0`` and the block offsets;
    - ``K``, ``L`` (the design's gains) and ``spec`` (the resolved network spec).
    """
    text = False
    if isinstance(network, dict):
        network, text = _toml_text(network), True
    elif network is not None:
        network = os.fspath(network)
    return _native.compile_network(plant, network, text, sigma, dt_s, neurons)


def _read_json(path: Path) -> Any:
    """The parsed JSON file at ``path``."""
    with open(path) as f:
        return json.load(f)


def _read_spikes(path: Path) -> Dict[str, Any]:
    """``spikes.npz`` as a dict: arrays as stored, ``t_start``/``t_stop`` as floats and
    ``layer_names`` as a list of str."""
    with np.load(path) as z:
        out = {k: z[k] for k in z.files}
    for k in ("t_start", "t_stop"):
        out[k] = float(out[k])
    out["layer_names"] = [str(n) for n in out["layer_names"]]
    return out


class Run:
    """A run folder read back.

    Attributes
    ----------
    folder : pathlib.Path of the run folder.
    summary : list of dicts, one per row of ``summary.json`` (sweeps and studies) or
        ``comparison.json`` (spiking-vs-rate comparisons).
    arrays : dict name → numpy array of every ``.npy`` listed in ``manifest.json`` (every
        ``.npy`` in the folder when it has no manifest); the name is the file stem.
    spikes : dict from ``spikes.npz`` (``t`` s f64, ``i`` neuron index u32, ``layer`` u8,
        ``t_start``, ``t_stop``, ``layer_names``, ``layer_offsets``, ``layer_sizes``), or None.
    manifest : dict from ``manifest.json``, or None.
    summary_text : what ``spindle run`` prints for it ("" for a folder read by ``load``).
    complete : False when a run stopped before its grid was done.
    """

    def __init__(self, folder: PathLike, summary_text: str = "", complete: bool = True):
        """Reads the folder (see the class docstring)."""
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise SpindleError(f"no run folder at {self.folder}")
        self.summary_text = summary_text
        self.complete = complete
        m = self.folder / "manifest.json"
        self.manifest: Optional[dict] = _read_json(m) if m.is_file() else None
        self.summary: List[dict] = []
        for name in ("summary.json", "comparison.json"):
            p = self.folder / name
            if p.is_file():
                rows = _read_json(p)
                self.summary = rows if isinstance(rows, list) else [rows]
                break
        if self.manifest is not None and "arrays" in self.manifest:
            files = [a["file"] for a in self.manifest["arrays"]]
        else:
            files = sorted(p.name for p in self.folder.glob("*.npy"))
        self.arrays: Dict[str, np.ndarray] = {
            Path(f).stem: np.load(self.folder / f) for f in files
        }
        s = self.folder / "spikes.npz"
        self.spikes: Optional[Dict[str, Any]] = _read_spikes(s) if s.is_file() else None

    def spike_counts(self) -> Dict[str, int]:
        """Spikes per layer name in ``spikes`` (empty without a spike file)."""
        if self.spikes is None:
            return {}
        counts = np.bincount(self.spikes["layer"], minlength=len(self.spikes["layer_names"]))
        return {n: int(c) for n, c in zip(self.spikes["layer_names"], counts)}

    def __repr__(self) -> str:
        """Folder and what was found in it."""
        return (
            f"Run({str(self.folder)!r}, {len(self.summary)} summary rows, "
            f"{len(self.arrays)} arrays, spikes={'yes' if self.spikes else 'no'})"
        )


def load(folder: PathLike) -> Run:
    """Read a run folder written by ``spindle run`` or ``spindle.run``; returns a ``Run``."""
    return Run(folder)


def run(
    config: Optional[Union[PathLike, dict]] = None,
    out: Optional[PathLike] = None,
    threads: Optional[int] = None,
    base_dir: Optional[PathLike] = None,
) -> Run:
    """Run an experiment config, exactly as ``spindle run`` does, and return its ``Run``.

    Parameters
    ----------
    config : a config file path, a dict with the TOML's structure (e.g. ``tomllib.load`` of
        a shipped experiment, edited), or None for the embedded default (the short
        spiking-vs-rate comparison).
    out : the run folder; default ``out/<name>`` under the current directory, like the CLI.
        It is built under a temporary name and appears only when complete.
    threads : worker threads (default all cores); results do not depend on it.
    base_dir : for a dict config, the folder its relative paths (plant file, network spec)
        are relative to; default None uses the shipped plant and network files by name.

    The GIL is released while the engine runs; Ctrl-C raises ``KeyboardInterrupt`` once the
    run has stopped. A bad config raises ``SpindleError`` with the CLI's message.
    """
    o = None if out is None else os.fspath(out)
    if isinstance(config, dict):
        origin = f"config dict ({config.get('name', 'unnamed')})"
        b = None if base_dir is None else os.fspath(base_dir)
        folder, text, complete = _native.run_config(
            None, _toml_text(config), origin, b, o, threads
        )
    elif config is None:
        folder, text, complete = _native.run_config(None, None, "embedded default", None, o, threads)
    else:
        folder, text, complete = _native.run_config(
            os.fspath(config), None, "", None, o, threads
        )
    return Run(folder, summary_text=text, complete=complete)


from ._nir import to_nir  # noqa: E402  (needs the functions above)


def bench_scn(
    neurons: int = 400,
    duration_s: float = 10.0,
    mode: str = "event",
    dt_s: float = 1e-4,
    seed: int = 1,
    time_tol_s: float = 1e-12,
) -> Dict[str, Any]:
    """One run of the standard SCN tracking benchmark, as ``spindle bench scn --json`` prints it.

    The 2-D system of Boerlin et al. (2013) tracked by ``neurons`` neurons (‖Γ_i‖ = 3/N,
    decoder angles seeded), for ``duration_s`` simulated seconds. ``mode`` is ``"event"``
    (exact spike times, to ``time_tol_s``) or ``"clocked"`` (forward Euler, one spike per
    step of ``dt_s``; ``dt_s`` must divide the 1 ms readout period).

    Returns
    -------
    dict with ``spikes``, ``rel_rmse`` (x̂ against the exact x at 1 ms samples, t ≥ T/10),
    ``wall_s`` (the simulation loop alone), ``peak_rss_mb``, ``rate_hz`` and the engine's
    counters (``substeps``, ``voltage_evals``, ``root_iters``, ``tree_nodes``,
    ``window_hits``). Everything but ``wall_s`` and ``peak_rss_mb`` equals the CLI's output
    for the same arguments.
    """
    return _native.bench_scn(neurons, duration_s, mode, dt_s, seed, time_tol_s)


def bench_sweep(
    neurons: List[int],
    duration_s: float = 2.0,
    reps: int = 3,
    dt_s: Optional[float] = 1e-4,
    clocked_max: int = 1600,
    seed: int = 1,
) -> Dict[str, Any]:
    """The benchmark over several N, as ``spindle bench sweep --json``.

    Each N runs ``reps`` times in the event mode and, up to ``clocked_max`` neurons, as often
    clocked at ``dt_s`` (``None``: event mode only), the two alternating.

    Returns
    -------
    dict with ``rows`` (one dict per N: ``neurons``, ``spikes``, ``event_wall_s`` (median),
    ``us_per_spike``, ``event_rel_rmse``, ``clocked_wall_s``, ``clocked_rel_rmse``,
    ``clocked_over_event``; the clocked keys are ``None`` above ``clocked_max``) and
    ``slope``: ``wall_slope``, ``wall_slope_ci95`` and ``points``, the event wall time's
    log–log slope in N, the half-width of its 95 % interval and the sizes fitted (``None``
    with fewer than three N).
    """
    return _native.bench_sweep(list(neurons), duration_s, reps, dt_s, clocked_max, seed)
