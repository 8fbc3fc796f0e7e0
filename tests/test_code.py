"""The project's own Python passes pyflakes (unused imports and names, undefined names,
shadowed loop variables): the style check that CI runs with the tests."""

from __future__ import annotations

import subprocess
import sys

from conftest import REPO


def test_pyflakes_finds_nothing():
    proc = subprocess.run([sys.executable, "-m", "pyflakes", "mlspipe", "tests", "benchmarks"], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
