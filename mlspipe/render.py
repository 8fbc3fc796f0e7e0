"""Figures (matplotlib, Agg backend). Nothing here computes MLS quantities.

Later stages add Open3D offscreen mesh renders beside these.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._typing import FloatArray, PathType
from .io import atomic_path

__all__ = ["plot_field", "plot_fields", "FIELD_CMAP"]

#: Diverging colormap, centred on 0 by symmetric limits.
FIELD_CMAP = "RdBu_r"
_MAX_ARROWS = 400


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _draw_field(ax, field: dict, points: FloatArray | None, normals: FloatArray | None, *,
                vmax: float | None = None, title: str | None = None):
    from .grid import zero_level_set

    x, y, f, defined = field["x"], field["y"], field["f"], field["defined"]
    masked = np.ma.array(f, mask=~defined)
    if vmax is None:
        vmax = float(np.abs(f[defined]).max()) if defined.any() else 1.0
    vmax = vmax if vmax > 0 else 1.0
    plt = _pyplot()
    cmap = plt.get_cmap(FIELD_CMAP).copy()
    cmap.set_bad("0.85")
    dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2
    im = ax.imshow(masked, origin="lower", extent=(x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy),
                   cmap=cmap, vmin=-vmax, vmax=vmax, interpolation="nearest")
    for k, line in enumerate(zero_level_set(x, y, f, defined)):
        ax.plot(line[:, 0], line[:, 1], color="black", lw=1.4, label="f = 0" if k == 0 else None)
    if points is not None:
        ax.scatter(points[:, 0], points[:, 1], s=7, color="#ffb000", edgecolors="black", linewidths=0.3,
                   zorder=3, label="samples")
        if normals is not None:
            step = max(1, len(points) // _MAX_ARROWS)
            span = max(x[-1] - x[0], y[-1] - y[0])
            ax.quiver(points[::step, 0], points[::step, 1], normals[::step, 0], normals[::step, 1],
                      angles="xy", scale_units="xy", scale=1 / (0.04 * span), width=0.0025,
                      color="#333333", zorder=2)
    ax.set_xlim(x[0] - dx, x[-1] + dx)
    ax.set_ylim(y[0] - dy, y[-1] + dy)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    return im


def _sigma_title(field: dict, prefix: str = "") -> str:
    parts = []
    if "method" in field:
        parts.append(str(field["method"]).upper())
    if "sigma" in field:
        parts.append(f"σ = {float(field['sigma']):g}")
    return prefix + ", ".join(parts)


def plot_field(path: PathType, field: dict, points: FloatArray | None = None, normals: FloatArray | None = None,
               *, title: str | None = None, dpi: int = 150) -> None:
    """Heatmap of a gridded field with samples, normals and the zero level set.

    Parameters
    ----------
    path : str or path-like
        Output image (``.png``, ``.pdf``, ``.svg``).
    field : dict
        As returned by :func:`mlspipe.io.load_field`: ``x``, ``y``, ``f``, ``defined``
        and optionally ``sigma``.
    points, normals : (n, 2) ndarray, optional
        Samples to overlay, with their normals as arrows.
    title : str, optional
        Defaults to the field's σ.
    """
    plt = _pyplot()
    aspect = float(np.ptp(field["y"]) / max(np.ptp(field["x"]), 1e-300))
    fig, ax = plt.subplots(figsize=(6.6, float(np.clip(5.2 * aspect + 1.0, 2.8, 9.0))), constrained_layout=True)
    im = _draw_field(ax, field, points, normals, title=title or _sigma_title(field, "f(x), "))
    fig.colorbar(im, ax=ax, shrink=0.85, label="f(x)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)


def plot_fields(path: PathType, fields: Sequence[dict], points: FloatArray | None = None,
                normals: FloatArray | None = None, *, titles: Sequence[str] | None = None,
                suptitle: str | None = None, dpi: int = 120) -> None:
    """Several fields side by side (a σ sweep, or IMLS beside RIMLS), each on its own scale."""
    if not fields:
        raise ValueError("fields must not be empty")
    plt = _pyplot()
    k = len(fields)
    aspect = float(np.ptp(fields[0]["y"]) / max(np.ptp(fields[0]["x"]), 1e-300))
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, float(np.clip(3.4 * aspect + 1.0, 2.4, 7.0))),
                             constrained_layout=True, squeeze=False)
    for j, (ax, field) in enumerate(zip(axes[0], fields)):
        im = _draw_field(ax, field, points, normals, title=titles[j] if titles else _sigma_title(field))
        fig.colorbar(im, ax=ax, shrink=0.8)
    if suptitle:
        fig.suptitle(suptitle)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
