"""Mesh smoothing: speed of the IMLS projection beside PyMeshLab, and quality on the noisy bunny.

Run: ``.venv/bin/python benchmarks/bench_smooth.py [--levels 3] [--repeat 3] [--million]``

Table 1 (issue 3, item 9): the pymeshlab bunny (28k vertices) and its midpoint
subdivisions (112k, 449k), with unit area-weighted normals; our IMLS projection at
σ = 2 mean edge lengths (1 and 5 iterations: per vertex and per iteration; each timed
call builds its surface, so the samples' Open3D index is always in the time) beside
PyMeshLab's RIMLS, APSS (FilterScale 2, MeshLab's defaults) and Taubin (10 steps),
timed in the same run, best of ``--repeat`` (ours: and of at least 1 s of calls, so 20
calls at 28k); peak extra resident memory, measured
afterwards in a second pass over the same calls (``_common.Runs``: the accounting
that makes resident memory follow live memory slows large allocations, so nothing
is timed under it).

Table 2 (item 10): the bunny with Gaussian noise of 0.5% of the bbox diagonal per
axis (seed 1), normals only from the noisy mesh; RMS distance of each output's
vertices to the clean surface, relative to the diagonal. ``--seeds 1,2,3`` adds one
row per seed for our defaults and the constant fit.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from _common import Memory, Runs, bunny_levels, core_probe, machine_line, print_table


#: Each of our timings is the best of at least this many seconds of calls (and of --repeat calls)
_MIN_TIMED = 1.0


def speed(levels: int, repeat: int, million: bool) -> None:
    from mlspipe.meshes import mean_edge_length
    from mlspipe.mls import IMLSSurface
    from mlspipe.reference import meshlab_mls_projection, meshlab_smoothing

    rows = []
    base = None
    meshes = bunny_levels(levels)
    probes = [core_probe()]  # is the second core ours? (before and after the timings)
    runs = Runs()  # all times first, then the peak memory of each call (a second pass)
    for v, f, n in meshes:
        e = mean_edge_length(v, f)
        sigma = 2.0 * e
        IMLSSurface(v, n, sigma=sigma).project(v[:2000], iterations=1)  # compile

        # each call builds its surface, as mlspipe.meshes.project_imls does: a surface keeps
        # its samples' index between calls, and a reused one would leave the index out
        def ours(iterations, v=v, n=n, sigma=sigma):
            return IMLSSurface(v, n, sigma=sigma).project(v, iterations=iterations)

        # best of at least --repeat calls and of at least _MIN_TIMED s of calls: a 28k call takes
        # 50 ms, and three of them fit inside one stretch of a busy second core
        t0 = time.perf_counter()
        ours(5)
        reps = max(repeat, int(np.ceil(_MIN_TIMED / (time.perf_counter() - t0))))
        t1, m1, _ = runs.measure(lambda ours=ours: ours(1), repeat=reps)
        t5, m5, res = runs.measure(lambda ours=ours: ours(5), repeat=reps)
        per_it = t5 / 5 / len(v) * 1e6
        marginal = (t5 - t1) / 4 / len(v) * 1e6
        r = 1 if len(v) > 120_000 else repeat
        tr, mr, _ = runs.measure(lambda v=v, n=n: meshlab_mls_projection(v, n, v, method="rimls", filter_scale=2.0),
                                 repeat=r, warmup=0)
        ta, ma, _ = runs.measure(lambda v=v, n=n: meshlab_mls_projection(v, n, v, method="apss", filter_scale=2.0),
                                 repeat=r, warmup=0)
        tt, mt, _ = runs.measure(lambda v=v, f=f: meshlab_smoothing(v, f, "taubin"), repeat=r, warmup=0)
        if base is None:
            base = per_it
        rows.append([len(v), f"{t1:.3f}", f"{t5:.3f}", f"{per_it:.3f}", f"{marginal:.3f}",
                     f"{per_it / base:.2f}", Memory(m1, m5), f"{tr:.2f}", f"{ta:.2f}", f"{tt:.3f}",
                     f"{tr / t5:.1f}", Memory(mr, ma, mt), f"{res.relisted} / {res.researched}"])
        print(f"  timed {len(v)} vertices", flush=True)
    big = None
    if million:
        # Open3D's sphere at resolution 710 has 2 * 710 * 709 + 2 = 1.0M vertices
        from mlspipe.meshes import make_primitive

        sphere = make_primitive("sphere", resolution=710)
        v, f, n = sphere.vertices, sphere.faces, sphere.normals
        sigma = 2 * mean_edge_length(v, f)
        dt, mem, _ = runs.measure(lambda v=v, n=n, sigma=sigma: IMLSSurface(v, n, sigma=sigma).project(v, iterations=5),
                                  repeat=1, warmup=0)
        big = [[len(v), f"{dt:.2f}", f"{dt / 5 / len(v) * 1e6:.3f}", mem]]
    probes.append(core_probe())
    runs.measure_memory()
    print(f"\n{machine_line()}")
    for when, line in zip(("before", "after"), probes):
        print(f"{line} ({when} the timings)")
    print_table(["vertices", "ours 1 it (s)", "ours 5 it (s)", "µs/vertex/it (5 it)", "µs/vertex/extra it",
                 "per-vertex cost vs 28k", "ours peak MB", "MeshLab RIMLS (s)", "MeshLab APSS (s)",
                 "MeshLab Taubin (s)", "RIMLS / ours 5 it", "MeshLab peak MB",
                  "new lists / searched again"], rows,
                title="IMLS projection, σ = 2 mean edge lengths (cut-off 3σ), 2 cores")
    if big:
        print_table(["vertices", "5 iterations (s)", "µs/vertex/it", "peak extra MB"], big,
                    title="Memory bound: ~1M-vertex sphere, σ = 2 mean edge lengths")


def quality(seeds=()) -> None:
    from mlspipe.compare import run_meshlab
    from mlspipe.datasets import pymeshlab_sample_mesh
    from mlspipe.io import read_mesh
    from mlspipe.meshes import add_noise, mesh_scale, smooth_arrays
    from mlspipe.metrics import bbox_diagonal, point_to_surface

    m = read_mesh(pymeshlab_sample_mesh("bunny.obj"))
    v, f = m.vertices, m.faces
    diag = bbox_diagonal(v)
    noisy = add_noise(v, 0.005, seed=1)

    def err(x):
        return float(np.sqrt(np.mean(point_to_surface(x, v, f) ** 2)) / diag)

    rows = [["input (noisy)", f"{err(noisy):.5f}", ""]]
    e = mesh_scale(noisy, f)
    ours = [("ours: mlspipe smooth defaults (APSS sphere fit, σ 2.5 e, 8 it, refined normals, bias correction "
             "at 1.6 σ with the noise gain)", {}),
            ("ours: the same recipe with the constant fit (--method imls)", dict(method="imls")),
            ("ours: defaults without bias correction", dict(bias_correction=False)),
            ("ours: σ 2 e, 5 it, smoothed normals (4 e)", dict(sigma=2 * e, iterations=5, normal_mode="smoothed")),
            ("ours: σ 2 e, 5 it, face normals", dict(sigma=2 * e, iterations=5, normal_mode="faces")),
            ("ours: σ 2.5 e, 8 it, smoothed normals + bias correction (IMLS)",
             dict(sigma=2.5 * e, iterations=8, normal_mode="smoothed", bias_correction=True))]
    for label, kw in ours:
        t0 = time.perf_counter()
        out = smooth_arrays(noisy, f, **kw).vertices
        rows.append([label, f"{err(out):.5f}", f"{time.perf_counter() - t0:.2f}"])
    for seed in seeds:  # the same noise level, other seeds: is seed 1 typical?
        other = add_noise(v, 0.005, seed=seed)
        for label, kw in (("defaults", {}), ("constant fit", dict(method="imls"))):
            t0 = time.perf_counter()
            out = smooth_arrays(other, f, **kw).vertices
            rows.append([f"ours: {label}, noise seed {seed}", f"{err(out):.5f}", f"{time.perf_counter() - t0:.2f}"])
    for name, scale in (("laplacian", None), ("taubin", None), ("two_step", None), ("rimls", 4.0), ("rimls", 6.0),
                        ("apss", 4.0), ("apss", 6.0)):
        t0 = time.perf_counter()
        out = run_meshlab(name, noisy, f, filter_scale=scale or 4.0)
        label = f"MeshLab {name}" + (f" (FilterScale {scale:g}, face normals)" if scale else "")
        rows.append([label, f"{err(out):.5f}", f"{time.perf_counter() - t0:.2f}"])
    print_table(["method", "RMS output → clean surface / diagonal", "seconds"], rows,
                title="Quality: pymeshlab bunny, Gaussian noise 0.5% of the diagonal per axis (seed 1); "
                      "goal < 0.00129")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=3, help="bunny levels: 28k, 112k, 449k (default 3)")
    ap.add_argument("--repeat", type=int, default=3, help="best of at least this many runs (default 3)")
    ap.add_argument("--million", action="store_true", help="also project a ~1M-vertex sphere (peak memory)")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-quality", action="store_true")
    ap.add_argument("--seeds", default="", help="comma-separated extra noise seeds for the quality table")
    args = ap.parse_args(argv)
    # quality first: its times, like all others, are taken before the memory pass of speed()
    if not args.skip_quality:
        quality([int(x) for x in args.seeds.split(",") if x.strip()])
    if not args.skip_speed:
        speed(args.levels, args.repeat, args.million)
    return 0


if __name__ == "__main__":
    sys.exit(main())
