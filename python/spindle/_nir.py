"""Export of a compiled spindle network to NIR (the Neuromorphic Intermediate Representation)."""

from __future__ import annotations

from typing import Any, Dict, Union

import numpy as np


def _blocks(lat: Dict[str, Any]):
    """Index sets of z: the voltage sources (afferent and recurrent p, motor p) and the
    filtered readouts (ξ̂ of the recurrent layer, m̂± of the motor pools)."""
    aff_p, rec_p, rec_hat, mot_p, mot_hat, dim = (
        int(lat[k]) for k in ("aff_p", "rec_p", "rec_hat", "mot_p", "mot_hat", "dim")
    )
    volt = np.r_[aff_p:rec_hat, mot_p:mot_hat]
    slow = {"xi_hat": np.r_[rec_hat:mot_p], "motor_hat": np.r_[mot_hat:dim]}
    del rec_p
    return volt, slow


def to_nir(network: Union[str, Dict[str, Any]], **compile_kwargs: Any):
    """Build a ``nir.NIRGraph`` of a compiled spindle network (needs the ``nir`` package).

    Parameters
    ----------
    network : the dict returned by ``spindle.compile_network``, or a plant name
        (``"cip"``, ``"bdp"``, ``"sdp"``) to compile first with ``compile_kwargs``
        (``network=``, ``sigma=``, ``dt_s=``, ``neurons=``).

    The graph is the engine's latent form rewritten node by node, exact in continuous time:

    - ``input`` (Input): the held drive b on the voltage blocks (2p afferent channels, then the
      n recurrent drive entries B̃ δu); the rectifying fusimotor stage that computes it from y
      and sat(u) once per control period stays outside the graph;
    - ``afferent``, ``recurrent``, ``motor`` (LIF): τ = 1/λ_V, r = τ (so v̇ = −v/τ + I),
      v_leak = 0, thresholds as compiled, v_reset = threshold minus the neuron's own decoder
      norm (fired exactly at threshold, reset-to equals spindle's subtractive reset);
    - ``w_input_<layer>`` (Affine): the readouts of the drive; ``w_<from>_<to>`` (Affine): the
      fast connections, a spike of j moving V_i by readout_iᵀ jumps_j (self terms are the
      reset, so the diagonal is zero);
    - ``xi_hat`` and ``motor_hat`` (LI, r = τ): the filtered readouts — ξ̂ (τ = 1/λ of the
      recurrent layer) and the motor pools' m̂± (τ = 1/λ_m) — fed by ``w_<layer>_<readout>``
      and feeding the voltages back through ``w_<readout>_<layer>`` (the slow connections);
    - ``x_hat`` (Affine x̄ + S ξ̂) and ``torque`` (Affine ū + s_u (m̂⁺ − m̂⁻)) into Output nodes
      of the same names.

    What NIR cannot carry, so a NIR simulator runs a different network:

    - **one spike per instant**: spindle fires at most one neuron at any instant and applies its
      jumps before deciding who fires next; NIR (and clocked simulators) let every neuron
      above threshold fire in the same step;
    - **exact event times**: spindle finds each threshold crossing to ``time_tol_s`` in
      continuous time; NIR has no event semantics, so a clocked run with step dt shifts
      spikes by up to dt and merges near-coincident ones (spindle fires at V ≥ T, NIR at
      V > T);
    - **the reset trace**: spindle's voltage is V_i − κ ρ_i with a self-reset trace ρ_i that
      jumps by 1 at each spike of i and decays at λ_V; NIR's LIF has no such term, so it is
      dropped (exact for κ = 0, the shipped specs' recurrent layer); κ per layer is in the
      graph's metadata;
    - **refractoriness**: the pools' absolute refractory periods (``refractory_s`` in the
      metadata) have no NIR field.
    """
    import nir  # optional dependency: `pip install nir`

    if isinstance(network, str):
        from . import compile_network

        network = compile_network(network, **compile_kwargs)
    net = network
    lat = net["latent"]
    F, R, J = lat["F"], lat["readout"], lat["jumps"]
    volt, slow = _blocks(lat)
    names = list(net["layer_names"])
    sizes = [int(s) for s in net["layer_sizes"]]
    offs = [int(o) for o in net["layer_offsets"]]
    th = net["thresholds"]
    lam_v = net["lambda_v_per_s"]
    lam = net["lambda_per_s"]
    # The rewrite is exact only for this structure; check it rather than assume it.
    fv = F[np.ix_(volt, volt)]
    rate = lam_v[names[1]]
    if not np.allclose(fv, -rate * np.eye(len(volt)), rtol=0, atol=1e-12 * max(1.0, rate)):
        raise ValueError("voltage blocks of F are not a uniform leak: not expressible as LIF")
    for g in slow.values():
        if np.any(F[np.ix_(g, volt)]) or np.any(R[g, :]):
            raise ValueError("a readout block depends on the voltages: not expressible")
        fg = F[np.ix_(g, g)]
        if np.any(fg - np.diag(np.diag(fg))):
            raise ValueError("readout blocks are coupled: not expressible as LI nodes")

    def aff(weight: np.ndarray, bias=None) -> Any:
        """An Affine node (zero bias unless given)."""
        weight = np.ascontiguousarray(weight, dtype=np.float64)
        b = np.zeros(weight.shape[0]) if bias is None else np.asarray(bias, dtype=np.float64)
        return nir.Affine(weight=weight, bias=b)

    nodes: Dict[str, Any] = {"input": nir.Input(input_type=np.array([len(volt)]))}
    edges = []
    layer = {n: np.r_[o : o + s] for n, o, s in zip(names, offs, sizes) if s > 0}
    for n, idx in layer.items():
        self_jump = np.einsum("di,di->i", R[:, idx], J[:, idx])
        tau = np.full(len(idx), 1.0 / lam_v[n])
        nodes[n] = nir.LIF(
            tau=tau,
            r=tau.copy(),
            v_leak=np.zeros(len(idx)),
            v_threshold=np.asarray(th[idx], dtype=np.float64),
            v_reset=np.asarray(th[idx] + self_jump, dtype=np.float64),
        )
        nodes[f"w_input_{n}"] = aff(R[np.ix_(volt, idx)].T)
        edges += [("input", f"w_input_{n}"), (f"w_input_{n}", n)]
    for src, si in layer.items():
        for dst, di in layer.items():
            w = R[:, di].T @ J[:, si]
            if src == dst:
                np.fill_diagonal(w, 0.0)
            if np.any(w):
                nodes[f"w_{src}_{dst}"] = aff(w)
                edges += [(src, f"w_{src}_{dst}"), (f"w_{src}_{dst}", dst)]
    readout_tau = {"xi_hat": 1.0 / lam[names[1]], "motor_hat": 1.0 / lam[names[2]]}
    for g, gi in slow.items():
        if len(gi) == 0:
            continue
        tau = np.full(len(gi), readout_tau[g])
        nodes[g] = nir.LI(tau=tau, r=tau.copy(), v_leak=np.zeros(len(gi)))
        for src, si in layer.items():
            w = J[np.ix_(gi, si)]
            if np.any(w):
                nodes[f"w_{src}_{g}"] = aff(w)
                edges += [(src, f"w_{src}_{g}"), (f"w_{src}_{g}", g)]
        for dst, di in layer.items():
            w = R[:, di].T @ F[:, gi]
            if np.any(w):
                nodes[f"w_{g}_{dst}"] = aff(w)
                edges += [(g, f"w_{g}_{dst}"), (f"w_{g}_{dst}", dst)]
    norm = net["normalisation"]
    if len(slow["xi_hat"]):
        nodes["estimate"] = aff(np.diag(norm["x_scale"]), norm["x_bar"])
        nodes["x_hat"] = nir.Output(output_type=np.array([len(norm["x_bar"])]))
        edges += [("xi_hat", "estimate"), ("estimate", "x_hat")]
    m = len(norm["u_bar"])
    if len(slow["motor_hat"]):
        w = np.zeros((m, 2 * m))
        for j in range(m):
            w[j, 2 * j], w[j, 2 * j + 1] = norm["u_scale"][j], -norm["u_scale"][j]
        nodes["command"] = aff(w, norm["u_bar"])
        nodes["torque"] = nir.Output(output_type=np.array([m]))
        edges += [("motor_hat", "command"), ("command", "torque")]
    metadata = {
        "source": "spindle",
        "kappa": np.array([net["kappa"][n] for n in names], dtype=np.float64),
        "refractory_s": np.array([net["refractory_s"][n] for n in names], dtype=np.float64),
        "layer_names": ",".join(names),
        "dt_s": float(net["continuous"]["dt_s"]),
    }
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=metadata)
