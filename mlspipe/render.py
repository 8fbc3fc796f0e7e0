"""Figures (matplotlib, Agg backend). Nothing here computes MLS quantities.

Later stages add Open3D offscreen mesh renders beside these.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._typing import FloatArray, PathType
from .io import atomic_path

__all__ = ["plot_field", "plot_fields", "FIELD_CMAP", "render_mesh_images", "render_mesh_panels", "plot_compare",
           "ERROR_CMAP"]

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


# --- Open3D offscreen mesh renders ----------------------------------------------------------

#: Colormap of error / displacement panels (sequential, light = small).
ERROR_CMAP = "viridis"
_MESH_GREY = (0.72, 0.74, 0.78)


def _renderer(width: int, height: int):
    """An Open3D offscreen renderer (headless; Mesa's llvmpipe Vulkan here).

    Post-processing is switched off: with it, the first frame on llvmpipe took
    minutes (shader compilation) and colours were tone-mapped; without it the
    first frame takes about a second.
    """
    from ._optional import require

    o3d = require("open3d", "mesh renders")
    import os

    from open3d.visualization import rendering

    # Filament and Mesa print start-up banners on fds 1 and 2: keep them out of the logs
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            r = rendering.OffscreenRenderer(int(width), int(height))
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
    r.scene.view.set_post_processing(False)
    r.scene.set_background([1.0, 1.0, 1.0, 1.0])
    return o3d, rendering, r


def _frame(view: np.ndarray):
    """Orthonormal camera frame (right, up, back) for a view direction."""
    d = np.asarray(view, np.float64) / np.linalg.norm(view)
    up0 = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    right = np.cross(up0, d)
    right /= np.linalg.norm(right)
    return right, np.cross(d, right), d


def _render_frame(meshes, colors, size: int, view, subdivide: int) -> list[np.ndarray]:
    k = len(meshes)
    right, up, back = _frame(np.asarray(view, float))
    lo = np.min([np.asarray(v).min(axis=0) for v, _ in meshes], axis=0)
    hi = np.max([np.asarray(v).max(axis=0) for v, _ in meshes], axis=0)
    centre = (lo + hi) / 2
    radius = 0.5 * float(np.linalg.norm(hi - lo)) * 1.03
    pitch = 2 * radius
    o3d, rendering, r = _renderer(size * k, size)
    mat = rendering.MaterialRecord()
    mat.shader = "defaultLit"
    colors = colors or [None] * k
    for j, ((v, f), c) in enumerate(zip(meshes, colors)):
        v = np.asarray(v, np.float64) + (j - (k - 1) / 2) * pitch * right
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(np.asarray(f, np.int32)))
        col = np.tile(_MESH_GREY, (len(v), 1)) if c is None else np.clip(np.asarray(c, np.float64), 0, 1)
        m.vertex_colors = o3d.utility.Vector3dVector(col)
        if subdivide:
            m = m.subdivide_midpoint(number_of_iterations=subdivide)  # same surface, colours interpolated
        m.compute_vertex_normals()
        r.scene.add_geometry(f"mesh{j}", m, mat)
    # The panels stand side by side in one scene: without this each mesh would cast its
    # shadow on its neighbour. The sun shines from above the camera, over its shoulder.
    sun = -(back + 0.6 * up + 0.3 * right)
    r.scene.set_lighting(rendering.Open3DScene.LightingProfile.NO_SHADOWS, (sun / np.linalg.norm(sun)).astype(np.float32))
    eye = centre + 4 * radius * back
    r.setup_camera(30.0, centre.astype(np.float32), eye.astype(np.float32), up.astype(np.float32))
    cam = rendering.Camera
    r.scene.camera.set_projection(cam.Projection.Ortho, -k * radius, k * radius, -radius, radius, 0.5 * radius,
                                  8 * radius)
    img = np.asarray(r.render_to_image()).copy()
    return [img[:, j * size:(j + 1) * size] for j in range(k)]


def _render_child(conn, meshes, colors, size, view, subdivide):  # pragma: no cover - runs in a child process
    import os

    # Open3D prints its warnings (e.g. "GLFW init failed ... headless mode") on stdout:
    # send them to stderr, which the command's log captures, not to the user's terminal
    os.dup2(2, 1)
    try:
        conn.send(("ok", _render_frame(meshes, colors, size, view, subdivide)))
    except BaseException as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


#: Seconds one render may take before it is retried (see :func:`render_mesh_images`).
RENDER_TIMEOUT = 30.0


def render_mesh_images(meshes, *, colors=None, size: int = 480, view=(0.0, 0.0, 1.0),
                       timeout: float | None = None) -> list[np.ndarray]:
    """Render meshes with one orthographic camera, in one frame, and cut it into panels.

    The frame is drawn in a child process: Open3D 0.20's offscreen renderer on
    llvmpipe hangs for good on some inputs (a second frame from one renderer,
    and some small meshes, e.g. Open3D's sphere at resolution 16-22). A render
    that has not finished after ``timeout`` seconds is stopped and retried once
    with every mesh midpoint-subdivided (the same surface, the colours
    interpolated), or without subdivision if it was subdivided (meshes under
    200,000 vertices are subdivided once from the start).

    All meshes are framed by the same box (the union of their bounds), so every
    panel shows the same view at the same scale. The meshes are placed side by
    side in one scene and drawn in a single ``render_to_image`` call: a second
    frame from the same Open3D 0.20 offscreen renderer hangs on llvmpipe.

    Parameters
    ----------
    meshes : list of (V, F)
    colors : list of (n, 3) float arrays in [0, 1] or None, optional
        Per-vertex colours (flat grey where None).
    size : int
        Panel side in pixels.
    view : 3 floats
        Direction from the centre to the camera.

    Returns
    -------
    list of (size, size, 3) uint8 arrays
    """
    import multiprocessing as mp

    if len(meshes) == 0:
        raise ValueError("nothing to render")
    meshes = [(np.asarray(v, np.float64), np.asarray(f, np.int64)) for v, f in meshes]
    colors = None if colors is None else [None if c is None else np.asarray(c, np.float64) for c in colors]
    timeout = RENDER_TIMEOUT if timeout is None else float(timeout)
    ctx = mp.get_context("spawn")
    last = "no attempt"
    # small meshes hung more often than large ones: start them subdivided
    first = 1 if max(len(v) for v, _ in meshes) < 200_000 else 0
    for subdivide in (first, 1 - first):
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_render_child, args=(child, meshes, colors, int(size), tuple(view), subdivide),
                           daemon=True)
        proc.start()
        child.close()
        try:
            if parent.poll(timeout):
                status, payload = parent.recv()
                proc.join(10)
                if status == "ok":
                    return payload
                raise RuntimeError(f"Open3D render failed: {payload}")
            last = f"no frame after {timeout:g} s"
        except EOFError:
            last = f"the render process died (exit code {proc.exitcode})"
        finally:
            if proc.is_alive():
                proc.kill()
                proc.join()
            parent.close()
    raise RuntimeError(f"Open3D offscreen render failed twice ({last})")


def render_mesh_panels(path: PathType, meshes, *, titles: Sequence[str] | None = None, scalar=None,
                       scalar_label: str = "distance", vmax: float | None = None, size: int = 480,
                       view=(0.0, 0.0, 1.0), title: str | None = None, dpi: int = 110) -> None:
    """Panels of meshes rendered with the same camera, and optionally the last mesh
    coloured by ``scalar`` (per vertex) with a colour bar.

    Parameters
    ----------
    path : output image
    meshes : list of (V, F)
    titles : panel titles (one per mesh, plus one for the scalar panel)
    scalar : (n,) array for the last mesh, optional
        E.g. displacement from the input, or error against the clean mesh.
    vmax : colour scale maximum (default: the 99th percentile of ``scalar``)
    """
    plt = _pyplot()
    items = list(meshes)
    colors = [None] * len(items)
    if scalar is not None:
        s = np.nan_to_num(np.asarray(scalar, np.float64), nan=0.0, posinf=0.0)
        top = float(np.percentile(s, 99)) if vmax is None else float(vmax)
        top = top if top > 0 else 1.0
        cmap = plt.get_cmap(ERROR_CMAP)
        items.append(items[-1])
        colors.append(cmap(np.clip(s / top, 0, 1))[:, :3])
    images = render_mesh_images(items, colors=colors, size=size, view=view)
    k = len(images)
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k + (0.6 if scalar is not None else 0), 3.9),
                             constrained_layout=True, squeeze=False)
    for j, (ax, img) in enumerate(zip(axes[0], images)):
        ax.imshow(img)
        ax.set_axis_off()
        if titles and j < len(titles):
            ax.set_title(titles[j], fontsize=10)
    if scalar is not None:
        import matplotlib as mpl

        sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(0, top), cmap=cmap)
        fig.colorbar(sm, ax=axes[0, -1], shrink=0.8, label=scalar_label)
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)


def plot_compare(path: PathType, rows: Sequence[dict], *, title: str | None = None, dpi: int = 120) -> None:
    """Bar chart of a comparison table: surface RMS and Hausdorff (relative to the
    diagonal, log scale) and the mean face-normal error, one bar per method."""
    plt = _pyplot()
    labels = [r["method"] for r in rows]
    metrics = [("out_to_ref_rms", "output → reference RMS"), ("hausdorff", "Hausdorff (both ways)"),
               ("normal_mean_deg", "mean normal error (°)")]
    if any(r.get("sharp_normal_mean_deg") is not None for r in rows):
        metrics.append(("sharp_normal_mean_deg", "normal error at sharp edges (°)"))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.4 * len(metrics), 0.42 * len(rows) + 1.8),
                             constrained_layout=True, sharey=True)
    y = np.arange(len(rows))
    for ax, (key, name) in zip(axes, metrics):
        vals = np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)
        colors = ["#d95f02" if not lab.startswith(("meshlab", "input")) else
                  ("#999999" if lab.startswith("input") else "#1b9e77") for lab in labels]
        ax.barh(y, np.nan_to_num(vals), color=colors)
        for yi, v in zip(y, vals):
            if np.isfinite(v):
                ax.text(v, yi, f" {v:.3g}", va="center", fontsize=7)
        ax.set_title(name, fontsize=10)
        if not key.endswith("_deg"):
            from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

            ax.set_xscale("log")
            # labels at 1, 2 and 5 x 10^k only: within a decade matplotlib labels every minor
            # tick, and the labels run into each other
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, labels, fontsize=8)
    axes[0].invert_yaxis()
    if title:
        fig.suptitle(title)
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
    # grey: the 8-bit range, not each panel's own min..max (the same level must look the same)
    ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255, extent=(-0.5, w - 0.5, h - 0.5, -0.5),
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
