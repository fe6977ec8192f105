"""Shared fixtures: the repository root (tests run from any directory) and one run of the
shipped short comparison reused by several tests."""

import os
import subprocess
import tomllib
from pathlib import Path

import pytest

import spindle

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def cli(root) -> Path:
    """The release binary (built by `cargo build --release` first, as .ci/run does)."""
    exe = Path(os.environ.get("SPINDLE_BIN", root / "target" / "release" / "spindle"))
    if not exe.is_file():
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=root, check=True)
    return exe


@pytest.fixture(scope="session")
def quick_config(root) -> dict:
    return tomllib.loads((root / "experiments" / "cip_spiking_vs_rate_quick.toml").read_text())


@pytest.fixture(scope="session")
def whole_run(tmp_path_factory, root, quick_config):
    """The shipped short comparison with spikes.npz over the whole recorded period."""
    cfg = dict(quick_config)
    cfg["output"] = dict(cfg["output"], raster_window_s=cfg["sim"]["duration_s"], no_figures=True)
    out = tmp_path_factory.mktemp("runs") / "quick_whole"
    return spindle.run(cfg, out=out, threads=2, base_dir=root / "experiments")
