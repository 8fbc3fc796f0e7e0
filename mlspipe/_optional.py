"""Soft imports of the heavy optional components, with one clear error when absent."""

from __future__ import annotations

import importlib
from types import ModuleType

_HINTS = {
    "open3d": "pip install 'mlspipe[cpu]' (the open3d-cpu wheel) or pip install open3d; "
              "on Debian it also needs: apt-get install libusb-1.0-0 libvulkan1 mesa-vulkan-drivers",
    "pymeshlab": "pip install pymeshlab",
    "cv2": "pip install opencv-contrib-python-headless",
    "PIL.Image": "pip install pillow",
}


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise ``ImportError`` naming what it is needed for.

    Parameters
    ----------
    module : str
        Top-level module name, e.g. ``"open3d"``.
    purpose : str
        What the caller needs it for, used in the error message.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised only without the package
        hint = _HINTS.get(module, f"pip install {module}")
        raise ImportError(f"{purpose} needs {module!r}, which failed to import ({exc}); {hint}") from exc
