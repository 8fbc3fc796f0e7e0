"""Helpers shared by the benchmark scripts: timing, peak memory, test meshes, tables.

Benchmarks print tables; they never assert. Run one with ``.venv/bin/python benchmarks/bench_X.py``.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Callable, Sequence

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

_PAGE = os.sysconf("SC_PAGE_SIZE")


def _rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _PAGE


_memory_mode = False


def _enter_memory_mode() -> None:
    """Make resident memory track live memory, for the rest of the process.

    glibc keeps freed memory for reuse, so a later call's peak would be invisible.
    With every allocation >= 128 KiB served by mmap and returned on free, the
    resident set follows the live arrays; but every large array then costs fresh
    page faults (11-13% of a 28k-vertex projection, measured), which the process's
    default allocator does not pay. Hence :class:`Runs`: times first, in the
    default state, then memory in this one.
    """
    global _memory_mode
    if _memory_mode:
        return
    _memory_mode = True
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 128 * 1024)   # M_MMAP_THRESHOLD: fixed, disables the dynamic threshold
        libc.malloc_trim(0)
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


class PeakMemory:
    """Peak memory above the starting level while the block runs: the larger of two views.

    The resident set, sampled every 2 ms, sees native allocations (numba, Open3D,
    PyMeshLab) that ``tracemalloc`` misses; ``tracemalloc``'s peak sees numpy's arrays
    however briefly they live (a call of a few ms can fall between two samples) and
    counts them even where their pages were never touched (``np.zeros``). Switches the
    process to memory mode (see :func:`_enter_memory_mode`): time nothing after it.
    """

    def __enter__(self):
        _enter_memory_mode()
        gc.collect()
        self._traced = not tracemalloc.is_tracing()
        if self._traced:
            tracemalloc.start()
        tracemalloc.reset_peak()
        self._traced_start = tracemalloc.get_traced_memory()[0]
        self.start = _rss()
        self.peak = self.start
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss())
            time.sleep(0.002)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss())
        self.traced_peak = tracemalloc.get_traced_memory()[1] - self._traced_start
        if self._traced:
            tracemalloc.stop()

    @property
    def mb(self) -> float:
        return max(self.peak - self.start, self.traced_peak) / 2**20


def best_time(fn: Callable[[], object], *, repeat: int = 3, warmup: int = 1) -> tuple[float, object]:
    """Best wall time (s) of ``repeat`` runs after ``warmup`` runs, and the last result.

    Nothing else runs meanwhile (no memory sampler), in the allocator's default state.
    """
    if _memory_mode:
        raise RuntimeError("timing after a memory measurement: time everything first (see Runs)")
    result = None
    for _ in range(warmup):
        result = fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


class Memory:
    """A peak-memory cell of a table, filled in by :meth:`Runs.measure_memory`.

    ``Memory(a, b)`` is the larger of two cells.
    """

    def __init__(self, *parts: "Memory"):
        self._parts = parts
        self._mb = float("nan")

    @property
    def mb(self) -> float:
        return max(p.mb for p in self._parts) if self._parts else self._mb

    @mb.setter
    def mb(self, value: float) -> None:
        self._mb = float(value)

    def __format__(self, spec: str) -> str:
        return format(self.mb, spec or ".0f")

    def __str__(self) -> str:
        return format(self)


class Runs:
    """Time calls now, measure their peak memory later, each in its own pass.

    ``t, mem, result = runs.measure(fn)`` times ``fn`` at once (:func:`best_time`)
    and queues it; :meth:`measure_memory` then runs every queued call once more
    under :class:`PeakMemory` and fills in each ``mem`` (a :class:`Memory`, printed
    by :func:`print_table` as MB). Bind loop variables into ``fn`` (default
    arguments): it runs again after the loop.
    """

    def __init__(self):
        self._queue: list[tuple[Callable[[], object], Memory]] = []

    def measure(self, fn: Callable[[], object], *, repeat: int = 3, warmup: int = 1
                ) -> tuple[float, Memory, object]:
        t, result = best_time(fn, repeat=repeat, warmup=warmup)
        mem = Memory()
        self._queue.append((fn, mem))
        return t, mem, result

    def measure_memory(self) -> None:
        print(f"  peak memory: running {len(self._queue)} calls once more", flush=True)
        for fn, mem in self._queue:
            with PeakMemory() as pm:
                result = fn()  # held until the last sample: the output is part of the peak
            mem.mb = pm.mb
            del result
        self._queue.clear()


def print_table(headers: Sequence[str], rows: Sequence[Sequence[object]], *, title: str | None = None) -> None:
    """Print a Markdown table (pasteable into the README/docs)."""
    def cell(v):
        if isinstance(v, Memory):
            return f"{v:.0f}"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    body = [[cell(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(headers)]
    if title:
        print(f"\n### {title}\n")
    print("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in body:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |")
    sys.stdout.flush()


def machine_line() -> str:
    """One line naming the machine and library versions, printed above each table."""
    import platform

    import mlspipe

    parts = [f"{os.cpu_count()} cores", platform.python_version(), f"mlspipe {mlspipe.__version__}",
             f"numba {numba.__version__} ({numba.get_num_threads()} threads)"]
    from importlib.metadata import PackageNotFoundError, version

    for dist in ("open3d-cpu", "open3d", "pymeshlab", "opencv-contrib-python-headless"):
        try:
            parts.append(f"{dist} {version(dist)}")
        except PackageNotFoundError:
            pass
    return ", ".join(parts)


@numba.njit(parallel=True, fastmath=True)
def _probe_kernel(n):
    # a compute-bound loop like the projection's (a polynomial per element, in SIMD lanes)
    total = 0.0
    for i in numba.prange(n):
        z = (i % 1024) * (1.0 / 2048)
        p = 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6 + z * (1.0 / 24 + z * (1.0 / 120)))))
        total += p * p
    return total


_last_stat: list[int] | None = None


def _cpu_times() -> list[int] | None:
    """The machine's aggregate CPU times from ``/proc/stat`` (jiffies), or None off Linux."""
    try:
        with open("/proc/stat") as fh:
            first = fh.readline().split()
    except OSError:
        return None
    return [int(x) for x in first[1:]] if first and first[0] == "cpu" else None


def _steal(before: list[int] | None, after: list[int] | None) -> str:
    """The share of CPU time stolen (this VM ready to run, the hypervisor running others) between two readings."""
    if not before or not after or len(before) < 8:
        return "steal n/a"
    total = sum(after[:8]) - sum(before[:8])  # guest times are already in user and nice
    return f"steal {100.0 * (after[7] - before[7]) / total:.1f}%" if total > 0 else "steal n/a"


def core_probe(n: int = 1 << 26, repeat: int = 7) -> str:
    """One line: a fixed compute loop on 1 thread and on all threads, fastest of ``repeat``.

    Printed before and after a benchmark's timings: on this 2-vCPU machine the second
    core is sometimes not fully ours (the parallel speed-up then drops well below 2),
    and every multi-threaded number of the run with it, while single-threaded
    references (MeshLab's filters) hardly change. The line also names numba's
    threading layer (OpenMP where libgomp is installed, else numba's work queue) and the
    CPU time stolen by the hypervisor (``/proc/stat``) since the previous probe (the
    first probe: during itself), so a run on a contended host shows as one.
    """
    global _last_stat
    start = _cpu_times()
    threads = numba.get_num_threads()
    _probe_kernel(1024)
    times = {}
    try:
        for t in (1, threads):
            numba.set_num_threads(t)
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                _probe_kernel(n)
                best = min(best, time.perf_counter() - t0)
            times[t] = best
    finally:
        numba.set_num_threads(threads)
    now = _cpu_times()
    steal = _steal(_last_stat if _last_stat is not None else start, now)
    since = "since the last probe" if _last_stat is not None else "during the probe"
    _last_stat = now
    return (f"core probe: 1 thread {times[1] * 1e3:.1f} ms, {threads} threads {times[threads] * 1e3:.1f} ms "
            f"(speed-up {times[1] / times[threads]:.2f}, {numba.threading_layer()} layer), "
            f"load average {os.getloadavg()[0]:.2f}, CPU {steal} {since}")


def bunny_levels(levels: int = 3):
    """The pymeshlab bunny (28,088 vertices) and its midpoint subdivisions (112k, 449k, ...).

    Returns a list of ``(vertices, faces, unit_normals)``; normals are area-weighted
    vertex normals of each level, computed by Open3D.
    """
    import open3d as o3d

    from mlspipe.datasets import pymeshlab_sample_mesh
    from mlspipe.io import read_mesh

    m = read_mesh(pymeshlab_sample_mesh("bunny.obj"))
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices),
                                     o3d.utility.Vector3iVector(m.faces.astype(np.int32)))
    out = []
    for level in range(levels):
        if level:
            mesh = mesh.subdivide_midpoint(number_of_iterations=1)
        mesh.compute_vertex_normals()
        v = np.asarray(mesh.vertices).copy()
        f = np.asarray(mesh.triangles).astype(np.int64)
        n = np.asarray(mesh.vertex_normals).copy()
        out.append((v, f, n / np.linalg.norm(n, axis=1, keepdims=True)))
    return out
