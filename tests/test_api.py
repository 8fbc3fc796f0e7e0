"""The top-level namespace: every public name resolves, and importing it stays light."""

import subprocess
import sys

import mlspipe


def test_every_public_name_resolves():
    for name in mlspipe.__all__:
        assert getattr(mlspipe, name) is not None, name


def test_import_does_not_load_heavy_dependencies():
    code = ("import sys, mlspipe; heavy = [m for m in ('open3d', 'pymeshlab', 'cv2', 'matplotlib', 'numba') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
