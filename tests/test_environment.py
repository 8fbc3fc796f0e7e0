"""The environment that ``scripts/bootstrap.sh`` sets up is the one the benchmarks measured.

numba picks its threading layer at the first parallel call and falls back silently:
without the system's libgomp (``libgomp1``, which bootstrap installs) it runs every
kernel on its own work queue instead of OpenMP, which is slower for the image warp's
short parallel loops. A fresh Debian image has no libgomp, so this catches a
bootstrap that forgot it.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_PROBE = """
import numpy as np
from mlspipe.kernels import imls
queries = np.zeros((4, 3))
imls.imls_csr(queries, np.ones((1, 3)), np.ones((1, 3)), np.zeros(5, np.int64), np.zeros(0, np.int64), sigma=1.0,
              cutoff=3.0)
import numba
print(numba.threading_layer())
"""


@pytest.mark.skipif("NUMBA_THREADING_LAYER" in os.environ, reason="the user chose a threading layer")
def test_numba_runs_on_openmp():
    proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "omp", (
        f"numba's threading layer is {proc.stdout.strip()!r}, not OpenMP: is libgomp1 installed "
        "(scripts/bootstrap.sh)?")


def test_openmp_threads_wait_passively_unless_the_user_chose():
    # libgomp's default spinning after each parallel loop takes the second core from the
    # cv2.remap that follows the raster (docs/warps.md); mlspipe sets the policy at import,
    # before libgomp loads, and leaves a user's own choice alone
    probe = "import os, mlspipe; print(os.environ.get('OMP_WAIT_POLICY'))"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "passive"
    env["OMP_WAIT_POLICY"] = "active"
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "active"


_THREADS = """
import sys
import cv2, numba
from mlspipe.cli import main
rc = main(["--threads", "1", "warp", sys.argv[1], "--handles", sys.argv[2], "-o", sys.argv[3], "--grid", "5"])
print(rc, numba.get_num_threads(), cv2.getNumThreads())
"""


def test_threads_option_limits_numba_and_opencv_even_with_a_cold_cache(tmp_path):
    """``mlspipe --threads N`` (every Snakemake rule with ``threads:``) used to set
    NUMBA_NUM_THREADS after numba's import: ignored with a warm compile cache, and with a
    cold one (a fresh clone) the warp failed ("Cannot set NUMBA_NUM_THREADS ...")."""
    import numpy as np

    from mlspipe.io import Handles, write_handles, write_image

    write_image(tmp_path / "i.png", np.full((40, 50, 3), 90, np.uint8))
    p = np.array([[5.0, 5.0], [40.0, 8.0], [20.0, 30.0]])
    write_handles(tmp_path / "h.json", Handles(p, p + 2.0, np.zeros((0, 2, 2)), np.zeros((0, 2, 2))))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cold-cache"))
    env.pop("NUMBA_NUM_THREADS", None)
    proc = subprocess.run([sys.executable, "-c", _THREADS, str(tmp_path / "i.png"), str(tmp_path / "h.json"),
                           str(tmp_path / "o.png")], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-3:] == ["0", "1", "1"], proc.stdout + proc.stderr
