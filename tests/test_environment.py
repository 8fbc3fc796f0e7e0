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
