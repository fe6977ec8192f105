"""The Python package against the CLI and the run folders it writes."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import spindle


def test_synth_k_equals_the_cli_to_the_last_digit(cli):
    out = subprocess.run(
        [str(cli), "synth", "cip", "--dt-s", "0.01", "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    ref = json.loads(out)
    got = spindle.synth("cip", dt_s=0.01)
    assert isinstance(got["K"], np.ndarray) and got["K"].dtype == np.float64
    assert got["K"].tolist() == ref["K"]  # exact, not approximate
    assert set(ref) <= set(got)
    for key in ("A", "B", "A_dt", "B_dt", "L", "Q", "R"):
        assert np.array_equal(got[key], np.array(ref[key])), key


def test_synth_bicycles_and_whipple():
    bdp = spindle.synth("bdp", sigma=1e-7)
    assert bdp["K"].shape == (2, 6) and "plant" in bdp
    w = spindle.synth("whipple", speed_mps=5.0)
    assert w["M"].shape == (2, 2) and w["speed_mps"] == 5.0


def test_errors_carry_the_cli_message(cli, tmp_path):
    with pytest.raises(spindle.SpindleError, match="known plants"):
        spindle.synth("unicycle")
    bad = tmp_path / "bad.toml"
    bad.write_text("version = 1\nname = 'x'\nbogus = 3\n")
    r = subprocess.run([str(cli), "run", str(bad)], capture_output=True, text=True)
    assert r.returncode != 0
    with pytest.raises(spindle.SpindleError) as e:
        spindle.run(bad, out=tmp_path / "never")
    assert r.stderr == f"error: {e.value}\n"  # the CLI prints `error: <message>`
    assert not (tmp_path / "never").exists()


def test_run_spikes_match_comparison_counts(whole_run, quick_config):
    run = whole_run
    assert run.complete and len(run.summary) == 4
    s = run.spikes
    assert s["t"].dtype == np.float64 and s["i"].dtype == np.uint32 and s["layer"].dtype == np.uint8
    assert s["layer_names"] == ["afferent", "recurrent", "motor"]
    assert s["t_start"] == quick_config["sim"]["warmup_s"]
    assert s["t_stop"] == quick_config["sim"]["warmup_s"] + quick_config["sim"]["duration_s"]
    out = quick_config["output"]
    row = next(
        r for r in run.summary
        if r["sigma"] == out["raster_sigma"] and r["neurons"] == out["raster_neurons"]
    )
    assert run.spike_counts() == row["spikes_per_layer"]
    assert s["layer_sizes"].tolist() == [row["neurons_per_layer"][n] for n in s["layer_names"]]
    assert np.all(np.diff(s["t"]) >= 0)
    assert np.all((s["t"] >= s["t_start"]) & (s["t"] <= s["t_stop"]))
    lo = s["layer_offsets"][s["layer"]]
    assert np.all((s["i"] >= lo) & (s["i"] < lo + s["layer_sizes"][s["layer"]]))


def test_run_of_the_shipped_file_writes_the_raster_window(root, tmp_path, whole_run):
    run = spindle.run(root / "experiments" / "cip_spiking_vs_rate_quick.toml",
                      out=tmp_path / "quick", threads=2)
    s = run.spikes
    assert (s["t_start"], s["t_stop"]) == (5.0, 7.0)  # the default 2 s window
    # The window's spikes are the whole run's spikes before 7 s: same engine, same seed.
    w = whole_run.spikes
    keep = w["t"] < 7.0
    assert np.array_equal(s["t"], w["t"][keep]) and np.array_equal(s["i"], w["i"][keep])
    assert (run.folder / "raster.png").is_file()


def test_load_arrays_equal_numpy_load(whole_run):
    run = spindle.load(whole_run.folder)
    npys = sorted(whole_run.folder.glob("*.npy"))
    assert npys and sorted(run.arrays) == sorted(p.stem for p in npys)
    for p in npys:
        ref = np.load(p)
        assert run.arrays[p.stem].dtype == ref.dtype
        assert np.array_equal(run.arrays[p.stem], ref)
    assert run.summary == json.loads((whole_run.folder / "comparison.json").read_text())


def test_load_balance_sweep_arrays_from_manifest(root, tmp_path, quick_config):
    import tomllib

    cfg = tomllib.loads((root / "experiments" / "fig2_cip_quick.toml").read_text())
    cfg["sweep"].update(sigma_min=1e-3, sigma_max=1e-2, per_decade=1, seeds=1)
    cfg["sim"]["duration_s"] = 5.0
    cfg["output"]["no_figures"] = True
    run = spindle.run(cfg, out=tmp_path / "sweep", threads=2)
    assert run.manifest is not None and run.manifest["arrays"]
    for entry in run.manifest["arrays"]:
        ref = np.load(run.folder / entry["file"])
        assert np.array_equal(run.arrays[Path(entry["file"]).stem], ref, equal_nan=True)
        assert list(ref.shape) == entry["shape"]
    assert len(run.summary) == 2 and run.spikes is None


def test_load_reads_the_raster_of_a_sweeps_spiking_half(root, tmp_path):
    import tomllib

    cfg = tomllib.loads((root / "experiments" / "fig2_cip_quick.toml").read_text())
    cfg["sweep"].update(sigma_min=1e-3, sigma_max=1e-2, per_decade=1, seeds=1)
    cfg["sim"].update(warmup_s=1.0, duration_s=2.0)
    cfg["output"].update(no_figures=True, raster="all")
    cfg["spiking"] = {"network": "small", "seeds": 1}
    run = spindle.run(cfg, out=tmp_path / "sweep_raster", threads=2)
    s = spindle.load(run.folder).spikes
    assert s is not None and (s["t_start"], s["t_stop"]) == (1.0, 3.0)
    meta = json.loads((run.folder / "raster.json").read_text())
    assert run.spike_counts() == meta["run_spikes_per_layer"]


def test_compile_network_arrays():
    net = spindle.compile_network("cip", "small", sigma=1e-2)
    sizes = net["layer_sizes"]
    n = int(sizes.sum())
    assert net["thresholds"].shape == (n,) and net["population"].shape == (n,)
    assert net["decoders"]["recurrent"].shape == (2, sizes[1])
    assert net["decoders"]["afferent"].shape[1] == sizes[0]
    assert net["decoders"]["motor"].shape[1] == sizes[2]
    c = net["continuous"]
    # The continuous equivalent reproduces the discrete predictor: expm(A_c dt) = A_dt - L C.
    d = spindle.synth("cip", dt_s=0.01, sigma=1e-2)
    m = d["A_dt"] - d["L"] @ d["C"]
    w, v = np.linalg.eig(c["A_c"] * c["dt_s"])
    expm = (v @ np.diag(np.exp(w)) @ np.linalg.inv(v)).real
    assert np.allclose(expm, m, atol=1e-10)
    assert np.array_equal(net["K"], d["K"])
    with pytest.raises(spindle.SpindleError, match="no_such_network"):
        spindle.compile_network("cip", "no_such_network")


def test_compile_network_from_a_dict(root):
    import tomllib

    spec = tomllib.loads((root / "networks" / "small.toml").read_text())
    spec["recurrent"]["neurons"] = 20
    net = spindle.compile_network("cip", spec, sigma=1e-2)
    assert net["layer_sizes"][1] == 20 and net["decoders"]["recurrent"].shape == (2, 20)
    spec["recurrent"]["bogus"] = 1
    with pytest.raises(spindle.SpindleError, match="bogus"):
        spindle.compile_network("cip", spec)


def test_nir_round_trip(tmp_path):
    nir = pytest.importorskip("nir")
    net = spindle.compile_network("cip", "small", sigma=1e-2)
    g = spindle.to_nir(net)
    assert isinstance(g, nir.NIRGraph)
    assert {"input", "afferent", "recurrent", "motor", "xi_hat", "motor_hat", "x_hat",
            "torque"} <= set(g.nodes)
    assert isinstance(g.nodes["recurrent"], nir.LIF) and isinstance(g.nodes["xi_hat"], nir.LI)
    assert isinstance(g.nodes["w_recurrent_recurrent"], nir.Affine)
    off, n_rec = net["layer_offsets"][1], net["layer_sizes"][1]
    assert np.array_equal(g.nodes["recurrent"].v_threshold,
                          net["thresholds"][off:off + n_rec])
    path = tmp_path / "cip_small.nir"
    nir.write(path, g)
    back = nir.read(path)
    assert set(back.nodes) == set(g.nodes)
    assert sorted(map(tuple, back.edges)) == sorted(map(tuple, g.edges))
    for name, node in g.nodes.items():
        for field in ("weight", "bias", "tau", "r", "v_threshold", "v_reset", "v_leak"):
            if hasattr(node, field):
                assert np.array_equal(getattr(back.nodes[name], field), getattr(node, field)), (
                    name, field)


def test_nir_graph_matches_the_latent_dynamics():
    """The graph's voltage equation is the engine's: for a random state, input and spike,
    dV/dt and the jumps assembled from the NIR nodes equal readoutᵀ(F z + b) and readoutᵀ J."""
    pytest.importorskip("nir")
    net = spindle.compile_network("cip", "small", sigma=1e-2)
    g = spindle.to_nir(net)
    lat = net["latent"]
    F, R, J = lat["F"], lat["readout"], lat["jumps"]
    rng = np.random.default_rng(1)
    z = rng.normal(size=F.shape[0])
    from spindle._nir import _blocks

    volt, slow = _blocks(lat)
    b = np.zeros(F.shape[0])
    b[volt] = rng.normal(size=len(volt))
    names = net["layer_names"]
    lam_v = net["lambda_v_per_s"]["recurrent"]
    for dst, o, s in zip(names, net["layer_offsets"], net["layer_sizes"]):
        di = np.r_[o:o + s]
        v = R[:, di].T @ z
        dv = -lam_v * v + g.nodes[f"w_input_{dst}"].weight @ b[volt]
        for sname, gi in slow.items():
            key = f"w_{sname}_{dst}"
            if key in g.nodes:
                dv += g.nodes[key].weight @ z[gi]
        assert np.allclose(dv, R[:, di].T @ (F @ z + b), atol=1e-9), dst
        for src, so, ss in zip(names, net["layer_offsets"], net["layer_sizes"]):
            key = f"w_{src}_{dst}"
            ref = R[:, di].T @ J[:, so:so + ss]
            if src == dst:
                np.fill_diagonal(ref, 0.0)
            got = g.nodes[key].weight if key in g.nodes else np.zeros_like(ref)
            assert np.allclose(got, ref, atol=1e-12), (src, dst)


def test_readme_snippets_run(root, whole_run):
    snippet = root / "docs" / "snippets" / "spikes_npz.py"
    r = subprocess.run([sys.executable, str(snippet), str(whole_run.folder)],
                       capture_output=True, text=True, check=True)
    assert "recurrent" in r.stdout and "spikes in" in r.stdout
    # The notebook example, from the repository root as the README says.
    notebook = root / "python" / "examples" / "notebook.py"
    r = subprocess.run([sys.executable, str(notebook)], cwd=root, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "K =" in r.stdout and "spikes per layer" in r.stdout


def test_ctrl_c_stops_a_run_cleanly(root, tmp_path):
    """SIGINT during spindle.run raises KeyboardInterrupt within a point or two, and the
    run folder holds no results (its finished points stay stored for a resume)."""
    config = root / "experiments" / "cip_spiking_vs_rate_quick.toml"
    out = tmp_path / "run"
    script = f"""
import os, signal, threading, time, tomllib
import spindle
# Python leaves SIGINT ignored if it started ignored (a job launched in the background by a
# non-interactive shell): the test is of spindle's handling, so it sets Python's own.
signal.signal(signal.SIGINT, signal.default_int_handler)
cfg = tomllib.loads(open({str(config)!r}).read())
cfg["sigmas"] = [1e-3 * 1.05 ** k for k in range(50)]  # 100 points: minutes on one thread
cfg["output"]["no_figures"] = True
threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
t0 = time.time()
try:
    spindle.run(cfg, out={str(out)!r}, threads=1)
    print("finished")
except KeyboardInterrupt:
    print("interrupted after", time.time() - t0)
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=300)
    assert r.stdout.startswith("interrupted after"), (r.stdout, r.stderr)
    assert float(r.stdout.split()[-1]) < 20
    assert not (out / "comparison.json").exists()


def test_bench_scn_equals_the_cli(cli):
    out = subprocess.run(
        [str(cli), "bench", "scn", "--neurons", "60", "--duration-s", "0.3", "--seed", "2"],
        check=True, capture_output=True, text=True,
    ).stdout
    ref = json.loads(out)
    got = spindle.bench_scn(neurons=60, duration_s=0.3, seed=2)
    for key in ("spikes", "rel_rmse", "substeps", "root_iters", "voltage_evals", "time_tol_s"):
        assert got[key] == ref[key], key
    clocked = spindle.bench_scn(60, 0.3, mode="clocked", dt_s=2e-4, seed=2)
    assert clocked["mode"] == "clocked" and clocked["dt_s"] == 2e-4
    assert clocked["time_tol_s"] is None and clocked["rel_rmse"] != got["rel_rmse"]
    with pytest.raises(spindle.SpindleError, match="mode"):
        spindle.bench_scn(60, 0.3, mode="euler")
    with pytest.raises(spindle.SpindleError, match="dt_s"):
        spindle.bench_scn(60, 0.3, mode="clocked", dt_s=3e-4)


def test_bench_sweep_rows_are_the_single_runs():
    sweep = spindle.bench_sweep([30, 60, 120], duration_s=0.2, reps=1, clocked_max=60, seed=4)
    rows = sweep["rows"]
    assert [r["neurons"] for r in rows] == [30, 60, 120]
    for r in rows:
        single = spindle.bench_scn(r["neurons"], 0.2, seed=4)
        assert (r["spikes"], r["event_rel_rmse"]) == (single["spikes"], single["rel_rmse"])
    assert rows[2]["clocked_wall_s"] is None and rows[0]["clocked_over_event"] > 0
    assert sweep["slope"]["points"] == 3 and sweep["slope"]["wall_slope_ci95"] > 0
    with pytest.raises(spindle.SpindleError, match="neurons"):
        spindle.bench_sweep([])
