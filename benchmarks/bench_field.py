"""IMLS field on regular grids: ours vs a dense brute-force numpy evaluation, same run.

    .venv/bin/python benchmarks/bench_field.py [--quick]

Cases: grids of 512² and 1024² nodes over 101 and 10,000 samples of a noisy sine
curve in [-1, 1] (mlspipe.datasets.sine), at sigma = 0.05 and 0.1 (2.5% and 5% of
the curve's width; the truncation radius is 3 sigma). Columns:

* ``ours (grid)``: ``IMLSSurface.grid``, the separable splat used by ``mlspipe field``;
* ``ours (KD-tree)``: the general path for arbitrary queries (Open3D radius search
  in chunks + the numba CSR kernel) on the same nodes;
* ``dense numpy``: every node against every sample, in chunks of nodes, written
  here as the reference; its result is compared with ours (max abs difference).

Peak memory is the resident-set growth during the call, measured in a second pass
after all timings (``_common.Runs``). Goal (issue 2): a 1024² grid over 10,000
samples in under 0.5 s on 2 cores.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import Runs, machine_line, print_table

from mlspipe.datasets import sine
from mlspipe.grid import grid_axes
from mlspipe.mls import IMLSSurface


def dense_numpy(x, y, points, normals, sigma, cutoff=3.0, chunk=256):
    """Brute force: all node-sample pairs, vectorised over a chunk of nodes at a time."""
    X, Y = np.meshgrid(x, y)
    q = np.c_[X.ravel(), Y.ravel()]
    f = np.zeros(len(q))
    den = np.zeros(len(q))
    r2max = (cutoff * sigma) ** 2
    for s in range(0, len(q), chunk):
        d = q[s:s + chunk, None, :] - points[None, :, :]
        r2 = np.einsum("ijk,ijk->ij", d, d)
        w = np.where(r2 < r2max, np.exp(-r2 / sigma**2), 0.0)
        g = np.einsum("ijk,jk->ij", d, normals)
        den[s:s + chunk] = w.sum(axis=1)
        f[s:s + chunk] = (w * g).sum(axis=1)
    defined = den > 0
    np.divide(f, den, out=f, where=defined)
    return f.reshape(X.shape), defined.reshape(X.shape)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the dense reference at 10,000 samples x 1024²")
    args = ap.parse_args()
    print(machine_line())
    rows = []
    runs = Runs()  # all times first, then the peak memory of each call (a second pass)
    for n in (101, 10_000):
        pts, nrm = sine(n, noise=0.005, seed=1)
        for res in (512, 1024):
            x, y = grid_axes(pts, resolution=res, margin=0.1)
            for sigma in (0.05, 0.1):
                surf = IMLSSurface(pts, nrm, sigma=sigma)
                surf.grid(x[:8], y[:8])                      # compile once, outside the timing
                t_grid, m_grid, (f, ok) = runs.measure(lambda surf=surf, x=x, y=y: surf.grid(x, y), repeat=3)
                X, Y = np.meshgrid(x, y)
                q = np.c_[X.ravel(), Y.ravel()]
                t_kd, m_kd, r = runs.measure(lambda surf=surf, q=q: surf(q, gradient=False), repeat=1, warmup=0)
                pairs = int(np.pi * (3 * sigma) ** 2 / (x[1] - x[0]) ** 2 * n)   # about, for scale
                if args.quick and n * x.size * y.size > 2e9:
                    t_ref = m_ref = err = float("nan")
                else:
                    t_ref, m_ref, (f_ref, ok_ref) = runs.measure(
                        lambda x=x, y=y, pts=pts, nrm=nrm, sigma=sigma: dense_numpy(x, y, pts, nrm, sigma),
                        repeat=1, warmup=0)
                    assert np.array_equal(ok, ok_ref)
                    err = float(np.abs(f - f_ref).max())
                err_kd = float(np.abs(r.value.reshape(f.shape) - f).max())
                rows.append([n, f"{x.size}x{y.size}", sigma, f"{pairs / 1e6:.1f}M", t_grid, t_kd, t_ref,
                             t_ref / t_grid, m_grid, m_kd, m_ref, err, err_kd])
                print(f"  done n={n} grid={x.size}x{y.size} sigma={sigma}", flush=True)
    runs.measure_memory()
    print_table(["samples", "grid", "sigma", "pairs", "ours grid (s)", "ours KD-tree (s)", "dense numpy (s)",
                 "speed-up", "peak MB grid", "peak MB KD", "peak MB dense", "max |diff| dense", "max |diff| KD"],
                rows, title="IMLS field on a grid: ours vs dense numpy")


if __name__ == "__main__":
    main()
