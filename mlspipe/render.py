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


# --- MLS image deformation ---------------------------------------------------------------------

__all__ += ["plot_warps"]


def _show_image(ax, image: np.ndarray) -> None:
    """Draw an image (grey, RGB or RGBA, uint8/uint16) in pixel coordinates, on a light checker."""
    img = np.asarray(image)
    if img.dtype == np.uint16:
        img = (img / 257.0).astype(np.uint8)
    h, w = img.shape[:2]
    if img.ndim == 3 and img.shape[2] == 4:
        yy, xx = np.mgrid[0:h, 0:w]
        bg = np.where(((xx // 12 + yy // 12) % 2)[..., None] == 0, 235, 210).astype(np.float64)
        a = img[..., 3:4] / 255.0
        img = (img[..., :3] * a + bg * (1 - a)).astype(np.uint8)
    ax.imshow(img, cmap="gray" if img.ndim == 2 else None, extent=(-0.5, w - 0.5, h - 0.5, -0.5),
              interpolation="nearest")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_handles(ax, source: FloatArray, target: FloatArray, segments: FloatArray, target_segments: FloatArray,
                  *, arrows: bool, at: str) -> None:
    """Handles as dots (at 'source' or 'target') with arrows p -> q; segments as lines."""
    arrow_kw = dict(arrowstyle="-|>", color="#d62728", lw=1.3, mutation_scale=9, shrinkA=0, shrinkB=0)
    pts, other = (source, target) if at == "source" else (target, source)
    segs, other_segs = (segments, target_segments) if at == "source" else (target_segments, segments)
    if arrows:
        for a, b in zip(source, target):
            if np.hypot(*(b - a)) > 0.5:
                ax.annotate("", xy=b, xytext=a, arrowprops=arrow_kw, zorder=4)
        for sa, sb in zip(segments, target_segments):
            for k in range(2):
                if np.hypot(*(sb[k] - sa[k])) > 0.5:
                    ax.annotate("", xy=sb[k], xytext=sa[k], arrowprops=arrow_kw, zorder=4)
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], s=22, color="#1f77b4" if at == "source" else "#d62728",
                   edgecolors="white", linewidths=0.8, zorder=5)
    for seg in segs:
        ax.plot(seg[:, 0], seg[:, 1], color="#1f77b4" if at == "source" else "#d62728", lw=2.2,
                solid_capstyle="round", zorder=5)
    if at == "source" and arrows:
        if len(target):
            ax.scatter(target[:, 0], target[:, 1], s=14, facecolors="none", edgecolors="#d62728", linewidths=1.0,
                       zorder=5)
        for seg in target_segments:
            ax.plot(seg[:, 0], seg[:, 1], color="#d62728", lw=1.2, ls="--", zorder=5)


def plot_warps(path: PathType, source_image: np.ndarray, warped: dict, handles, *,
               suptitle: str | None = None, dpi: int = 130) -> None:
    """The source image with its handles and arrows p -> q, then each warped image beside it.

    Parameters
    ----------
    path : str or path-like
        Output figure.
    source_image : ndarray
        The undeformed image (grey, RGB or RGBA).
    warped : dict
        Panel title (e.g. the method) -> warped image, in panel order.
    handles : mlspipe.io.Handles
        Source and target handles (points and segments).
    """
    p, q, s, t = (np.asarray(a, np.float64) for a in handles)
    p, q, s, t = p.reshape(-1, 2), q.reshape(-1, 2), s.reshape(-1, 2, 2), t.reshape(-1, 2, 2)
    plt = _pyplot()
    k = 1 + len(warped)
    h, w = np.asarray(source_image).shape[:2]
    width = 3.3 * k
    fig, axes = plt.subplots(1, k, figsize=(width, 3.3 * h / w + 0.6), constrained_layout=True, squeeze=False)
    _show_image(axes[0, 0], source_image)
    _draw_handles(axes[0, 0], p, q, s, t, arrows=True, at="source")
    axes[0, 0].set_title("source, handles p → q", fontsize=9)
    for ax, (title, image) in zip(axes[0, 1:], warped.items()):
        _show_image(ax, image)
        _draw_handles(ax, p, q, s, t, arrows=False, at="target")
        ax.set_title(title, fontsize=9)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
