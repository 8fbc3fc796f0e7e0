"""Shared fixtures. Tests that need ../shared/data skip cleanly where it is absent."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mlspipe.datasets import shared_data_dir

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def rng():
    """A seeded generator: every random test input is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture
def shared_data() -> Path:
    """The shared real-data folder (``$MLSPIPE_SHARED_DATA`` or ``../shared/data``); skips if absent."""
    path = shared_data_dir()
    if path is None:
        pytest.skip("shared data not found (../shared/data or $MLSPIPE_SHARED_DATA)")
    return path


def run_cli(*args: str, check: bool = True, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m mlspipe ARGS`` in a subprocess, as a user would."""
    proc = subprocess.run([sys.executable, "-m", "mlspipe", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)
    if check and proc.returncode != 0:
        raise AssertionError(f"mlspipe {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def near_line_handles():
    """Three handles 0.1 px off a 100 px line (seeded): accepted (spread 2e-3 of their extent),
    yet with alpha = 5 the affine moment matrix is singular at 35 of the 128^2 nodes."""
    rng = np.random.default_rng(37)
    n = int(rng.integers(3, 7))
    t = np.sort(rng.uniform(0, 1, n))
    side = rng.choice([-1, 1], n)[:, None] * np.array([-0.6, 0.8])
    return np.array([20.0, 30.0]) + 100 * t[:, None] * np.array([0.8, 0.6]) + 0.1 * side
