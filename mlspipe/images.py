"""Test images drawn in code (no data files): a gingerbread man and a coloured checkerboard.

Both are deterministic for a given seed. The gingerbread man is drawn in the pixel frame
of the exercise's ``ginger.png`` (348 x 404, the figure filling the frame, joints at about
the same places), so one handle file suits both; it has a transparent background.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gingerbread", "checker", "make_image", "IMAGES", "GINGER_JOINTS"]

#: Joints of the drawn gingerbread man, (x, y) pixels (also close to those of ginger.png).
GINGER_JOINTS = {
    "head": (165.0, 55.0), "neck": (165.0, 118.0), "belly": (165.0, 205.0), "crotch": (165.0, 285.0),
    "left_hand": (22.0, 160.0), "left_elbow": (68.0, 160.0), "left_shoulder": (112.0, 160.0),
    "right_shoulder": (222.0, 160.0), "right_elbow": (272.0, 160.0), "right_hand": (322.0, 160.0),
    "left_knee": (128.0, 335.0), "left_foot": (112.0, 385.0),
    "right_knee": (212.0, 335.0), "right_foot": (250.0, 385.0),
}


def _capsule(x, y, a, b, r):
    """Signed distance to the capsule of radius r around segment ab."""
    ax, ay = a
    bx, by = b
    ex, ey = bx - ax, by - ay
    t = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    return np.hypot(x - ax - t * ex, y - ay - t * ey) - r


def _smooth_union(d1, d2, k):
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 * (1 - h) + d1 * h - k * h * (1 - h)


def _coverage(d):
    """Anti-aliased coverage of the region d < 0 (one pixel wide ramp)."""
    return np.clip(0.5 - d, 0.0, 1.0)


def gingerbread(*, width: int = 348, height: int = 404, seed: int = 0) -> np.ndarray:
    """A gingerbread man with icing, eyes, smile and buttons, RGBA uint8, transparent outside.

    Parameters
    ----------
    width, height : int
        Image size; the figure is drawn for 348 x 404 and scaled to the size given.
    seed : int
        Seed of the grain of the dough.

    Returns
    -------
    (height, width, 4) uint8 ndarray
    """
    if width < 16 or height < 16:
        raise ValueError(f"width and height must be >= 16, got {width} x {height}")
    rng = np.random.default_rng(seed)
    sx, sy = width / 348.0, height / 404.0
    s = min(sx, sy)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = xx / sx, yy / sy  # drawing frame 348 x 404
    J = GINGER_JOINTS
    d = np.hypot(x - 165, y - 62) - 60  # head
    d = _smooth_union(d, _capsule(x, y, (165, 150), (165, 245), 66), 18)  # body
    d = _smooth_union(d, _capsule(x, y, (150, 160), J["left_hand"], 33), 14)
    d = _smooth_union(d, _capsule(x, y, (180, 160), J["right_hand"], 33), 14)
    d = _smooth_union(d, _capsule(x, y, (140, 255), J["left_foot"], 36), 14)
    d = _smooth_union(d, _capsule(x, y, (190, 255), J["right_foot"], 36), 14)
    d = d * s  # distances in output pixels
    cover = _coverage(d)
    # dough: warm brown, darker near the rim (baked), with grain
    depth = np.clip(-d / (18 * s), 0, 1)
    grain = 0.5 + 0.5 * np.sin(x * 0.9 + 2.5 * np.sin(y * 0.05) + rng.uniform(0, 6.28))
    noise = rng.normal(0, 1, (height // 4 + 2, width // 4 + 2))
    import cv2

    noise = cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)[:height, :width]
    base = np.array([196.0, 128.0, 62.0])
    rim = np.array([120.0, 66.0, 26.0])
    shade = (0.35 + 0.65 * depth ** 0.6)[..., None]
    rgb = rim + (base - rim) * shade
    rgb = rgb * (0.93 + 0.07 * grain[..., None]) + 6.0 * noise[..., None]
    # icing: wavy bands across arms and legs, white
    icing = np.zeros_like(d)
    for (cx, cy), vertical in (((52, 160), True), ((292, 160), True), ((118, 365), False), ((246, 365), False)):
        if vertical:
            u = x - cx
            band = np.abs(u - 5 * np.sin((y - cy) * 0.35)) - 3.2
            band = np.maximum(band, np.abs(y - cy) - 26)
        else:
            u = y - cy
            band = np.abs(u - 5 * np.sin((x - cx) * 0.35)) - 3.2
            band = np.maximum(band, np.abs(x - cx) - 26)
        icing = np.maximum(icing, _coverage(band * s))
    # eyes, smile, buttons
    eyes = np.maximum(_coverage((np.hypot(x - 143, y - 50) - 8) * s), _coverage((np.hypot(x - 187, y - 50) - 8) * s))
    r = np.hypot(x - 165, y - 62)
    smile = _coverage(np.maximum(np.abs(r - 32) - 3.5, 78 - y) * s)
    buttons = np.zeros_like(d)
    colours = ([220, 40, 40], [40, 160, 60], [40, 90, 220])
    out = rgb
    out = out * (1 - icing[..., None]) + 250 * icing[..., None]
    out = out * (1 - eyes[..., None]) + 30 * eyes[..., None]
    out = out * (1 - smile[..., None]) + np.array([250, 250, 250]) * smile[..., None]
    for k, by in enumerate((160, 205, 250)):
        b = _coverage((np.hypot(x - 165, y - by) - 10) * s)
        ring = _coverage((np.abs(np.hypot(x - 165, y - by) - 10) - 1.5) * s)
        out = out * (1 - b[..., None]) + np.array(colours[k], float) * b[..., None]
        out = out * (1 - ring[..., None]) + 250 * ring[..., None]
        buttons = np.maximum(buttons, b)
    rgba = np.empty((height, width, 4), np.uint8)
    rgba[..., :3] = np.clip(np.rint(out), 0, 255)
    rgba[..., 3] = np.clip(np.rint(255 * cover), 0, 255)
    rgba[cover == 0, :3] = 0
    return rgba


def checker(*, width: int = 400, height: int = 400, squares: int = 10, seed: int = 0) -> np.ndarray:
    """A coloured checkerboard with concentric rings, RGB uint8: deformations show in its lines.

    Parameters
    ----------
    width, height : int
        Image size.
    squares : int
        Squares along the longer side.
    seed : int
        Seed of the colour offset (hue) of the board.
    """
    if width < 16 or height < 16 or squares < 2:
        raise ValueError(f"need width, height >= 16 and squares >= 2, got {width}, {height}, {squares}")
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    side = max(width, height) / squares
    board = ((np.floor(xx / side) + np.floor(yy / side)) % 2).astype(float)
    hue = (xx / width * 0.8 + yy / height * 0.2 + rng.uniform(0, 1)) % 1.0
    # HSV to RGB with s = 0.55, v = 0.95 / 0.45
    v = np.where(board > 0, 0.95, 0.45)
    sat = 0.55
    h6 = hue * 6
    i = np.floor(h6).astype(int) % 6
    f = h6 - np.floor(h6)
    pp, qq, tt = v * (1 - sat), v * (1 - sat * f), v * (1 - sat * (1 - f))
    table = [(v, tt, pp), (qq, v, pp), (pp, v, tt), (pp, qq, v), (tt, pp, v), (v, pp, qq)]
    rgb = np.zeros((height, width, 3))
    for k, (r, g, b) in enumerate(table):
        m = i == k
        rgb[m, 0], rgb[m, 1], rgb[m, 2] = r[m], g[m], b[m]
    cx, cy = (width - 1) / 2, (height - 1) / 2
    rad = np.hypot(xx - cx, yy - cy)
    ring = np.clip(1.5 - np.abs(((rad + side / 2) % side) - side / 2), 0, 1)
    rgb = rgb * (1 - ring[..., None]) + 1.0 * ring[..., None]
    return np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)


#: Image generators by name, for ``mlspipe make-image``.
IMAGES = {"gingerbread": gingerbread, "checker": checker}


def make_image(kind: str, **kwargs) -> np.ndarray:
    """Draw the image ``kind`` (``'gingerbread'`` or ``'checker'``) with its keyword options."""
    if kind not in IMAGES:
        raise ValueError(f"kind must be one of {', '.join(sorted(IMAGES))}, got {kind!r}")
    return IMAGES[kind](**kwargs)
