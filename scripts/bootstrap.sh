#!/usr/bin/env bash
# Set up everything mlspipe needs on a Debian/Ubuntu machine, idempotently:
#   1. the system libraries Open3D loads (apt when root, otherwise print the command and stop),
#   2. a virtual environment in $VENV (default .venv),
#   3. the package, editable, with its pinned dependency ranges and the test extras.
# Re-running is fast: each step checks first and skips what is already done.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
# libusb, EGL and GL are linked by open3d.pybind; Vulkan + Mesa run its offscreen renderer;
# PyMeshLab's I/O and filter plugins link libOpenGL (without it they silently fail to load);
# libgomp is numba's OpenMP threading layer (without it numba silently falls back to its
# work queue, slower for the image warp's several short parallel loops).
SYSTEM_PACKAGES=(libusb-1.0-0 libvulkan1 mesa-vulkan-drivers libegl1 libgl1 libopengl0 libgomp1)
STAMP="$VENV/.mlspipe-installed"

say() { printf 'bootstrap: %s\n' "$*" >&2; }

# --- 1. system libraries ------------------------------------------------------------
if command -v dpkg-query >/dev/null 2>&1; then
    missing=()
    for pkg in "${SYSTEM_PACKAGES[@]}"; do
        status=$(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null || true)
        [[ "$status" == "install ok installed" ]] || missing+=("$pkg")
    done
    if ((${#missing[@]})); then
        if [[ $(id -u) -eq 0 ]]; then
            say "installing system libraries: ${missing[*]}"
            export DEBIAN_FRONTEND=noninteractive
            apt-get update -qq
            apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
        else
            say "missing system libraries for Open3D: ${missing[*]}"
            say "run this once, then re-run the same make command:"
            printf '    sudo apt-get install -y %s\n' "${missing[*]}" >&2
            exit 1
        fi
    fi
else
    say "not a Debian-like system: make sure libusb-1.0, libvulkan, a Vulkan driver (Mesa) and libgomp are installed"
fi

# --- 2. virtual environment -----------------------------------------------------------
if [[ ! -x "$VENV/bin/python" ]]; then
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
        say "Python >= 3.11 is needed; $PYTHON is $("$PYTHON" --version 2>&1)"; exit 1; }
    say "creating virtual environment $VENV"
    "$PYTHON" -m venv "$VENV"
fi

# --- 3. the package --------------------------------------------------------------------
# The stamp records the hash of pyproject.toml: a changed dependency list reinstalls.
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$want" ]]; then
    say "installing mlspipe and its dependencies into $VENV (first time: a few minutes)"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade "pip>=23.1"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -e ".[cpu,test]"
    # Proves the system libraries are there: Open3D imports, PyMeshLab's plugins load.
    "$VENV/bin/python" - <<'PY' >&2
import cv2, open3d, pymeshlab
import mlspipe
from mlspipe.datasets import pymeshlab_sample_mesh
ms = pymeshlab.MeshSet()
ms.load_new_mesh(str(pymeshlab_sample_mesh("bunny.obj")))
print("bootstrap: ok, mlspipe", mlspipe.__version__, "open3d", open3d.__version__, "opencv", cv2.__version__)
PY
    echo "$want" > "$STAMP"
fi
