"""RIMLS speed at MeshLab's settings, side by side with PyMeshLab in the same run (issue 4, item 6).

Projects every vertex of the pymeshlab bunny (28k) and its midpoint subdivisions (112k,
449k) onto the RIMLS surface of the vertices and their unit normals, with MeshLab's
defaults (compact kernel, filter scale 2, sigma_n 0.75, 3 refits, 15 projection steps,
normalised-gradient step):

* PyMeshLab: ``compute_mls_projection_rimls`` called the working way
  (:func:`mlspipe.reference.meshlab_mls_projection`), single-threaded;
* ours: ``RIMLSSurface.meshlab(v, n).project(v)``, everything included (per-sample
  radius, grid, projection), with the default stop rule (a step below 1e-6 of the
  support ends the projection) and with ``tol=0`` (always 15 steps, as MeshLab);
  on all cores, and on one thread (a per-core comparison with single-threaded
  PyMeshLab, less sensitive to other load on the machine).

Times are the best of several runs (PyMeshLab at 449k: one run); peak memory is the
resident growth while the call runs, in a second pass after all timings. The last
columns check that both give the same points (fraction within 1e-4 of the
bounding-box diagonal, and the largest distance).

PyMeshLab is called with ``projectionaccuracy=0``: its stop test multiplies that value
by an uninitialised member (``mAveragePointSpacing``), so with the default 1e-4 it may
stop projections early, run up to 7x faster and give other points once the process has
used its heap for other work (seen after our kernels had run in the same process); with
0 every vertex takes all 15 steps, as in a fresh process.

Run: ``.venv/bin/python benchmarks/bench_rimls.py [--levels 3]``
"""

from __future__ import annotations

import argparse
import os

import numba
import numpy as np
from _common import Runs, best_time, bunny_levels, core_probe, machine_line, print_table

from mlspipe.metrics import bbox_diagonal
from mlspipe.mls import RIMLSSurface
from mlspipe.reference import meshlab_mls_projection


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--levels", type=int, default=3, help="bunny levels: 1 = 28k, 2 = +112k, 3 = +449k")
    args = ap.parse_args(argv)
    print(machine_line())
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(core_probe())
    rows = []
    runs = Runs()  # all times first, then the peak memory of each call (a second pass)
    for v, _, n in bunny_levels(args.levels):
        m = len(v)
        reps = 3 if m < 200_000 else 1
        t_ml, mem_ml, ref = runs.measure(lambda v=v, n=n: meshlab_mls_projection(v, n, v, projection_accuracy=0.0),
                                         repeat=reps, warmup=0)
        t_ours, mem_ours, res = runs.measure(lambda v=v, n=n: RIMLSSurface.meshlab(v, n).project(v), repeat=3)
        t_15, res15 = best_time(lambda: RIMLSSurface.meshlab(v, n, tol=0.0).project(v), repeat=3 if reps > 1 else 2)
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        t_1, _ = best_time(lambda: RIMLSSurface.meshlab(v, n).project(v), repeat=3 if reps > 1 else 2)
        numba.set_num_threads(threads)
        diag = bbox_diagonal(v)
        err = np.linalg.norm(res.positions - ref, axis=1) / diag
        err15 = np.linalg.norm(res15.positions - ref, axis=1) / diag
        rows.append([f"{m:,}", t_ml, mem_ml, t_ours, t_ml / t_ours, mem_ours, float(res.iterations.mean()),
                     t_15, t_ml / t_15, t_1, t_ml / t_1, f"{np.mean(err <= 1e-4):.4f}",
                     f"{max(err.max(), err15.max()):.1e}"])
    runs.measure_memory()
    print_table(["vertices", "PyMeshLab s", "PyMeshLab MB", "ours s", "speed-up", "ours MB", "steps (mean)",
                 "ours, 15 steps s", "speed-up (15 steps)", "ours, 1 thread s", "speed-up (1 thread)",
                 "within 1e-4 diag", "max diff / diag"], rows,
                title="RIMLS projection at MeshLab's settings (bunny and midpoint subdivisions)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(core_probe())


if __name__ == "__main__":
    main()
