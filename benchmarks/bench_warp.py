"""Speed and accuracy of MLS image warping, side by side in one run.

    .venv/bin/python benchmarks/bench_warp.py [--quick] [--threads T] [--goal-checks N]

Compares, on 16 seeded random handles:

* a straightforward per-pixel numpy implementation of rigid MLS, written here the way
  the popular public implementations are (every pixel, every handle, as (n, H, W) arrays,
  solving q -> p so that the result is directly a backward map);
* mlspipe: the same per-pixel swap map, the paper's forward map inverted exactly by
  rasterising the deformed grid (per pixel, from scratch), and one update of a
  precomputed :class:`mlspipe.warp.ImageWarper` on a grid (``warper.warp(image, q)``:
  forward map, exact inverse into reused buffers, cv2.remap);
* OpenCV's ThinPlateSplineShapeTransformer (estimate + warpImage).

Then the step-5 goal with the reference timed between the updates (see goal_check), and
the grid-versus-per-pixel map error (mean, p99, max in px) for each grid step.
Times are medians of repeated runs (and the minimum), in milliseconds, each including
cv2.remap of an RGB uint8 image. The machine's load is printed: other processes on a
2-core machine inflate every number, so compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numba
import numpy as np

from _common import core_probe
from mlspipe.kernels.deform import deform
from mlspipe.warp import BackwardMap, ImageWarper, _axis, exact_inverse, upsample
from mlspipe.warp import remap as warp_remap

SEED = 20261213


def numpy_rigid_backward(shape, p, q, alpha=1.0):
    """Per-pixel rigid MLS from q to p (the common shortcut), plain numpy over (n, H, W)."""
    h, w = shape
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float64)
    v = np.stack([gx, gy])  # (2, H, W)
    src, dst = q, p  # solve q -> p: the result maps output pixels to source pixels
    d2 = ((src[:, :, None, None] - v[None]) ** 2).sum(axis=1)  # (n, H, W)
    with np.errstate(divide="ignore"):
        wgt = 1.0 / d2 ** alpha
    on = ~np.isfinite(wgt)
    wgt[on] = 1e300
    wsum = wgt.sum(axis=0)
    pstar = np.einsum("nhw,nc->chw", wgt, src) / wsum
    qstar = np.einsum("nhw,nc->chw", wgt, dst) / wsum
    phat = src[:, :, None, None] - pstar[None]  # (n, 2, H, W)
    qhat = dst[:, :, None, None] - qstar[None]
    d = v - pstar
    # A_i = w_i [p^_i; -p^_i perp] [d; -d perp]^T; f = sum q^_i A_i
    a = phat[:, 0] * d[0] + phat[:, 1] * d[1]
    b = phat[:, 0] * d[1] - phat[:, 1] * d[0]
    fx = (wgt * (qhat[:, 0] * a - qhat[:, 1] * b)).sum(axis=0)
    fy = (wgt * (qhat[:, 0] * b + qhat[:, 1] * a)).sum(axis=0)
    norm = np.hypot(fx, fy)
    scale = np.divide(np.hypot(d[0], d[1]), norm, out=np.zeros_like(norm), where=norm > 0)
    mx = (fx * scale + qstar[0]).astype(np.float32)
    my = (fy * scale + qstar[1]).astype(np.float32)
    return mx, my


def timed(fn, repeat):
    fn()  # warm-up (compilation, caches)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.min(ts))


def handles(n_pix, rng):
    p = rng.uniform(0.1 * n_pix, 0.9 * n_pix, (16, 2))
    return p, p + rng.normal(0, 0.03 * n_pix, p.shape)


def image(n_pix, rng):
    small = rng.integers(0, 256, (n_pix // 16, n_pix // 16, 3), dtype=np.uint8)
    return cv2.resize(small, (n_pix, n_pix), interpolation=cv2.INTER_CUBIC)


def tps_warp(img, p, q):
    tps = cv2.createThinPlateSplineShapeTransformer()
    src = p.astype(np.float32)[None]
    dst = q.astype(np.float32)[None]
    matches = [cv2.DMatch(i, i, 0) for i in range(len(p))]
    tps.estimateTransformation(dst, src, matches)  # warpImage maps with the inverse of the estimate
    return tps.warpImage(img)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no 1024^2 numpy reference")
    ap.add_argument("--threads", type=int, default=None, help="threads for numba and OpenCV (default: all cores)")
    ap.add_argument("--goal-checks", type=int, default=0, metavar="N",
                    help="run only the step-5 goal check, N times (no table, no map errors)")
    args = ap.parse_args()
    if args.goal_checks < 0:
        ap.error(f"--goal-checks must be >= 0, got {args.goal_checks}")
    if args.threads:
        numba.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)
    repeat = 3 if args.quick else 7
    print(f"# bench_warp: numba {numba.__version__} ({numba.get_num_threads()} threads), "
          f"OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads), numpy {np.__version__}, "
          f"{os.cpu_count()} cores")
    print(f"# load average at start: {os.getloadavg()[0]:.2f} (2 cores; > 0.5 means other work competes)")
    print(f"# {core_probe()}")
    if args.goal_checks:
        for _ in range(args.goal_checks):
            goal_check(args.quick)
        print()
        print(f"load average at end: {os.getloadavg()[0]:.2f}")
        print(f"{core_probe()} (at the end)")
        return
    print()
    rows = []

    def add(name, size, ms, ref=None, tps=None):
        rows.append((name, size, ms, ref, tps))

    results = {}
    for n in (512, 1024):
        p, q = handles(n, np.random.default_rng(SEED + n))
        img = image(n, np.random.default_rng(SEED))
        shape = (n, n)

        once, unflipped = np.ones(shape, np.uint16), np.zeros(shape, np.bool_)

        def remap(mx, my):
            # the same remap for every row: the library's (cv2.remap; for 3 channels through
            # a fourth, see mlspipe.warp.remap), white outside
            return warp_remap(img, BackwardMap(mx, my, once, unflipped), fill="white")

        if not (args.quick and n == 1024):
            ref_ms = timed(lambda: remap(*numpy_rigid_backward(shape, p, q)), max(1, repeat // 3))
        else:
            ref_ms = (float("nan"), float("nan"))
        tps_ms = timed(lambda: tps_warp(img, p, q), max(1, repeat // 2))
        results[n] = {"numpy": ref_ms, "tps": tps_ms}
        add("numpy per-pixel rigid (swap), reference", n, ref_ms)
        add("OpenCV ThinPlateSpline estimate + warpImage", n, tps_ms)

        swap = ImageWarper(shape, p, method="rigid", inverse="swap")
        add("mlspipe rigid swap, per pixel", n, timed(lambda: remap(*_maps(swap.map(q))), repeat))

        x = _axis(n, 1, 1)
        nodes = np.stack(np.meshgrid(x, x), -1).reshape(-1, 2)

        def exact_from_scratch():
            f = deform(nodes, p, q, method="rigid").reshape(x.size, x.size, 2)
            mx, my, _, _ = exact_inverse(f[..., 0], f[..., 1], shape, x0=x[0], y0=x[0], step=1)
            return remap(mx, my)

        add("mlspipe rigid exact, per pixel, from scratch", n, timed(exact_from_scratch, repeat))

        def exact_map_only():
            f = deform(nodes, p, q, method="rigid").reshape(x.size, x.size, 2)
            return exact_inverse(f[..., 0], f[..., 1], shape, x0=x[0], y0=x[0], step=1)

        add("  of which the map alone (no remap)", n, timed(exact_map_only, repeat))
        for method in ("affine", "similarity", "rigid"):
            ImageWarper((16, 16), p, method=method, grid=2)  # compile the precomputation (not timed)
            for step in ((1, 5) if n == 1024 else (1, 2, 5, 10)):
                t0 = time.perf_counter()
                warper = ImageWarper(shape, p, method=method, grid=step)
                pre_ms = 1e3 * (time.perf_counter() - t0)
                # warp(): the library's one-update call (map into the warper's reused buffers,
                # then the same remap as the other rows; checked equal)
                assert np.array_equal(warper.warp(img, q), remap(*_maps(warper.map(q))))
                ms = timed(lambda: warper.warp(img, q), repeat * (15 if step > 1 else 1))
                how = f"precomputed in {pre_ms:.0f} ms" if warper.precomputed else "not precomputed"
                add(f"mlspipe {method} exact, ImageWarper grid {step}: update + remap ({how})", n, ms)
        if n == 512:
            # an image with alpha (a transparent quarter): interpolated premultiplied, which
            # costs two passes over the image around the float32 remap
            rgba = np.dstack([img, np.full(shape, 255, np.uint8)])
            rgba[: n // 2, : n // 2, 3] = 0
            warper = ImageWarper(shape, p, method="rigid", grid=5)
            add("mlspipe rigid exact, ImageWarper grid 5, RGBA image: update + remap", n,
                timed(lambda: warper.warp(rgba, q), repeat * 15))
        for name, size, ms, _, _ in rows:
            if size == n:
                rows[rows.index((name, size, ms, None, None))] = (name, size, ms, ref_ms[0], tps_ms[0])

    print(f"| {'what':<78} | size  | median ms | min ms | vs numpy | vs TPS |")
    print(f"|{'-' * 80}|-------|-----------|--------|----------|--------|")
    for name, size, (med, mn), ref, tps in rows:
        r = f"{ref / med:7.1f}x" if ref and np.isfinite(ref) and med > 0 else "      - "
        t = f"{tps / med:5.1f}x" if tps and med > 0 else "    - "
        print(f"| {name:<78} | {size}² | {med:9.2f} | {mn:6.2f} | {r} | {t} |")

    goal_check(args.quick)

    # --- accuracy: grid versus per-pixel ------------------------------------------------------
    print()
    print("Map error of a grid of step s against per-pixel evaluation, 512², px:")
    print("| method     | step | forward f, bilinear: mean | p99 | max | backward exact map: mean | p99 | max |")
    print("|------------|------|---------------------------|-----|-----|--------------------------|-----|-----|")
    n = 512
    p, q = handles(n, np.random.default_rng(SEED + n))
    shape = (n, n)
    yy, xx = np.mgrid[0:n, 0:n]
    pix = np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64)
    for method in ("affine", "similarity", "rigid"):
        f_exact = deform(pix, p, q, method=method).reshape(n, n, 2)
        fine = ImageWarper(shape, p, method=method, grid=1).map(q)
        for step in (2, 5, 10, 20):
            ax = _axis(n, step, 0)
            nodes = np.stack(np.meshgrid(ax, ax), -1).reshape(-1, 2)
            f = deform(nodes, p, q, method=method).reshape(ax.size, ax.size, 2)
            fx, fy = upsample(f[..., 0], f[..., 1], shape, step)
            e_fwd = np.hypot(fx - f_exact[..., 0], fy - f_exact[..., 1]).ravel()
            coarse = ImageWarper(shape, p, method=method, grid=step).map(q)
            both = fine.regular & coarse.regular
            e_bwd = np.hypot(coarse.map_x - fine.map_x, coarse.map_y - fine.map_y)[both]
            print(f"| {method:<10} | {step:4d} | {e_fwd.mean():25.3f} | {np.percentile(e_fwd, 99):.2f} "
                  f"| {e_fwd.max():.2f} | {e_bwd.mean():24.3f} | {np.percentile(e_bwd, 99):.2f} | {e_bwd.max():.2f} |")
    swap = ImageWarper(shape, p, method="rigid", inverse="swap").map(q)  # against fine: rigid, the last above
    reg = fine.regular
    d = np.hypot(swap.map_x - fine.map_x, swap.map_y - fine.map_y)[reg]
    print()
    print(f"swap versus exact backward map (rigid, 512², per pixel): median {np.median(d):.2f} px, "
          f"p99 {np.percentile(d, 99):.2f} px, max {d.max():.2f} px")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    print(f"{core_probe()} (at the end)")


#: OpenCV's TPS (estimate + warpImage) at 512² on this host when the issue set the 3 ms goal
TPS_AT_GOAL_MS = 50.0
GOAL_MS = 3.0


def goal_check(quick: bool) -> None:
    """The step-5 goal, with the reference timed between the updates.

    The host's speed changes within seconds (OpenCV's TPS, which runs on one thread, took
    60 and 93 ms in two consecutive measurements), so a median of consecutive calls says
    as much about the host's state during them as about the code. Here each round times
    one TPS call and then 20 updates of each method: per round, the update's median, and
    the same scaled to the TPS speed at which the goal was set (x 50 ms / that round's TPS
    time). The scaled figure answers "at the speed the goal was set on"; the unscaled one
    is what this host gave now.
    """
    n = 512
    p, q = handles(n, np.random.default_rng(SEED + n))
    img = image(n, np.random.default_rng(SEED))
    warpers = {m: ImageWarper((n, n), p, method=m, grid=5) for m in ("affine", "similarity", "rigid")}
    for w in warpers.values():
        w.warp(img, q)
    tps_warp(img, p, q)
    rounds = 5 if quick else 15
    res = {m: [] for m in warpers}
    for _ in range(rounds):
        for m, w in warpers.items():
            t0 = time.perf_counter()
            tps_warp(img, p, q)
            tps = 1e3 * (time.perf_counter() - t0)
            ts = []
            for _ in range(20):
                t0 = time.perf_counter()
                w.warp(img, q)
                ts.append(time.perf_counter() - t0)
            res[m].append((tps, 1e3 * float(np.median(ts))))
    print()
    print(f"Goal check, 512², step 5 (<= {GOAL_MS:g} ms): {rounds} rounds, each one TPS call then 20 updates per "
          f"method; 'scaled' is the update x {TPS_AT_GOAL_MS:g} ms / that round's TPS time:")
    print("| method     | update, median of rounds ms | rounds <= 3 ms | TPS median ms | TPS / update | "
          "scaled median ms | scaled rounds <= 3 ms |")
    print("|------------|-----------------------------|----------------|---------------|--------------|"
          "------------------|-----------------------|")
    for m, r in res.items():
        tps = np.array([a for a, _ in r])
        upd = np.array([b for _, b in r])
        scaled = upd * TPS_AT_GOAL_MS / tps
        print(f"| {m:<10} | {np.median(upd):27.2f} | {int(np.sum(upd <= GOAL_MS)):>6d} of {rounds:<4d} | "
              f"{np.median(tps):13.1f} | {np.median(tps / upd):11.1f}x | {np.median(scaled):16.2f} | "
              f"{int(np.sum(scaled <= GOAL_MS)):>9d} of {rounds:<8d} |")


def _maps(bmap):
    return bmap.map_x, bmap.map_y


if __name__ == "__main__":
    main()
