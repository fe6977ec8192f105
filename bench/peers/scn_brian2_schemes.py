"""The benchmark SCN in Brian2 cpp_standalone with a choice of clocked scheme.

Issue 14: a clocked peer's error is set by its discretisation, so the comparison must use
each peer's best scheme. This script runs the same network as `scn_brian2.py` (one-element
`readout` group with p and x̂, N-element `neurons` group with the self-reset traces, low-rank
synapses, the one-spike-per-step arbiter) with

- `--scheme euler`: forward Euler for p, x̂ and ρ (c(t) as sin/cos of t);
- `--scheme exponential_euler`: Brian2's exponential Euler for the same equations;
- `--scheme exact`: p, x̂ and the four oscillator states that generate c(t) advanced by the
  exact 8 × 8 propagator e^{F dt} (a `run_regularly` in the `groups` slot with the matrix
  written into the code), ρ by Brian2's exact method;

and `--spike-at end` (Brian2's default schedule: integrate, then threshold, synapses,
reset) or `--spike-at start` (threshold, synapses and reset on the state at the start of the
step, then integrate). `wall_s` is the loop time the compiled binary measures itself;
`build_s` is code generation, compilation and start-up (run() total minus wall_s).
"""

import math
import shutil
import tempfile
import time

import numpy as np
from scipy.linalg import expm

import common


def extra_args(p):
    p.add_argument("--scheme", choices=["euler", "exponential_euler", "exact"], default="euler")
    p.add_argument("--spike-at", choices=["start", "end"], default="end")


def latent_matrix():
    """F of the latent state [px, py, xx, xy, s0, s1, s2, s3] (see scn_numpy.py)."""
    g, c, _ = common.generator_system()
    f = np.zeros((8, 8))
    f[0:2, 0:2] = -common.LAMBDA_V * np.eye(2)
    f[0:2, 2:4] = common.A + common.LAMBDA_D * np.eye(2)
    f[0:2, 4:8] = c
    f[2:4, 2:4] = -common.LAMBDA_D * np.eye(2)
    f[4:8, 4:8] = g
    return f


def main():
    args = common.parse_args(__doc__.splitlines()[0], extra=extra_args)
    import brian2 as b2

    b2.BrianLogger.log_level_error()
    workdir = tempfile.mkdtemp(prefix="spindle-brian2-schemes-")
    b2.set_device("cpp_standalone", directory=workdir, build_on_run=True)
    b2.defaultclock.dt = args.dt_s * b2.second

    par = common.Params(args.neurons, args.seed)
    n = args.neurons
    ns = {"lv": common.LAMBDA_V, "ld": common.LAMBDA_D, "thr": par.threshold, "kappa": par.kappa}
    names = ["px", "py", "xx", "xy", "s0", "s1", "s2", "s3"]
    common_vars = "best_i : 1\nbest_exc : 1\nnspikes : 1\n"
    if args.scheme == "exact":
        readout = b2.NeuronGroup(
            1, "\n".join(f"{v} : 1" for v in names) + "\n" + common_vars, name="readout"
        )
        _, _, s0 = common.generator_system()
        readout.s0, readout.s1, readout.s2, readout.s3 = s0
        phi = expm(latent_matrix() * args.dt_s)
        lines = []
        for r, v in enumerate(names):
            terms = " + ".join(f"({float(phi[r, k])!r})*{names[k]}" for k in range(8) if phi[r, k] != 0.0)
            lines.append(f"{v}_next = {terms}")
        lines += [f"{v} = {v}_next" for v in names]
        readout.run_regularly("\n".join(lines), when="groups", name="propagate")
        rho_method = "exact"
    else:
        readout = b2.NeuronGroup(
            1,
            """
            dpx/dt = (-lv*px + ld*xx + xy + 2*sin(2*pi*t/second)) / second : 1
            dpy/dt = (-lv*py - xx + (ld - 0.1)*xy + 3*cos(pi*t/second)) / second : 1
            dxx/dt = -ld*xx / second : 1
            dxy/dt = -ld*xy / second : 1
            """
            + common_vars,
            method=args.scheme,
            namespace=ns,
            name="readout",
        )
        rho_method = args.scheme
    neurons = b2.NeuronGroup(
        n,
        """
        drho/dt = -lv*rho / second : 1
        gx : 1 (constant)
        gy : 1 (constant)
        px : 1 (linked)
        py : 1 (linked)
        best_i : 1 (linked)
        excess = gx*px + gy*py - kappa*rho - thr : 1
        """,
        threshold="excess >= 0 and abs(i - best_i) < 0.5",
        reset="rho += 1",
        events={"above": "excess >= 0"},
        method=rho_method,
        namespace=ns,
        name="neurons",
    )
    zeros = np.zeros(n, dtype=int)
    neurons.px = b2.linked_var(readout, "px", index=zeros)
    neurons.py = b2.linked_var(readout, "py", index=zeros)
    neurons.best_i = b2.linked_var(readout, "best_i", index=zeros)
    neurons.gx = par.gamma[0]
    neurons.gy = par.gamma[1]
    neurons.set_event_schedule("above", when="before_thresholds", order=-1)
    clear = readout.run_regularly(
        "best_i = -1\nbest_exc = -1e300", when="before_thresholds", order=-2, name="clear"
    )
    arbiter = b2.Synapses(
        neurons,
        readout,
        on_pre="""
        exc = gx_pre*px_post + gy_pre*py_post - kappa*rho_pre - thr
        better = int(exc > best_exc_post)
        best_i_post = better*i + (1 - better)*best_i_post
        best_exc_post = better*exc + (1 - better)*best_exc_post
        """,
        on_event="above",
        namespace=ns,
        name="arbiter",
    )
    arbiter.connect()
    arbiter.pre.when = "before_thresholds"
    arbiter.pre.order = 0
    effect = b2.Synapses(
        neurons,
        readout,
        on_pre="""
        px_post -= gx_pre
        py_post -= gy_pre
        xx_post += gx_pre
        xy_post += gy_pre
        nspikes_post += 1
        """,
        namespace=ns,
        name="effect",
    )
    effect.connect()
    mon = b2.StateMonitor(
        readout, ["xx", "xy"], record=[0], dt=common.SAMPLE_DT_S * b2.second, when="start"
    )
    net = b2.Network(readout, neurons, clear, arbiter, effect, mon)
    if args.spike_at == "start":
        net.schedule = ["start", "thresholds", "synapses", "resets", "groups", "end"]

    samples = int(math.floor(args.duration_s / common.SAMPLE_DT_S + 1e-9))
    t0 = time.perf_counter()
    net.run((args.duration_s + args.dt_s) * b2.second, namespace=ns)
    total = time.perf_counter() - t0
    wall = float(b2.device._last_run_time)
    xhat = np.column_stack([np.asarray(mon.xx[0]), np.asarray(mon.xy[0])])[1 : samples + 1]
    spikes = int(round(float(readout.nspikes[0])))
    shutil.rmtree(workdir, ignore_errors=True)
    if xhat.shape[0] != samples:
        raise SystemExit(f"recorded {xhat.shape[0]} samples, expected {samples}")
    rel = common.rel_rmse(xhat, args.duration_s)
    common.report(
        "brian2",
        "cpp_standalone",
        args,
        spikes,
        rel,
        wall,
        build_s=total - wall,
        scheme=args.scheme,
        spike_at=args.spike_at,
        brian2=b2.__version__,
    )


if __name__ == "__main__":
    main()
