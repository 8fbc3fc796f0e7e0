"""The ``mlspipe`` command: argparse subcommands that parse, read, compute and write.

Each stage has its own module here (``curves``, ...) with a ``register(subparsers)``
function; every subcommand is one function ``run(args) -> int``. Errors in the
input end the command with one line, ``mlspipe <command>: error: <file>: <problem>``,
and exit status 1; outputs are written atomically, so nothing partial is left.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from typing import Sequence

from .. import __version__

#: Stage modules, each with ``register(subparsers)``.
_STAGES = ("curves", "meshes", "warp")

log = logging.getLogger("mlspipe")


class Timer:
    """Log how long a step took: ``with Timer("field"): ...``."""

    def __init__(self, what: str):
        self.what = what

    def __enter__(self):
        self.t0 = time.perf_counter()
        log.info("%s ...", self.what)
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            log.info("%s: done in %.2f s", self.what, time.perf_counter() - self.t0)


def check_figure_format(path, option: str) -> None:
    """A figure's extension must be one matplotlib writes: checked before the work is done,
    so that a bad one costs nothing and leaves nothing behind."""
    from pathlib import Path

    from matplotlib.backend_bases import FigureCanvasBase

    ext = Path(path).suffix.lower().lstrip(".")
    kinds = FigureCanvasBase.get_supported_filetypes()
    if ext not in kinds:
        raise ValueError(f"{option} {path}: cannot write a .{ext or '(none)'} image; use one of "
                         f"{', '.join(sorted(kinds))}")


#: argparse destinations that name files a command writes, and their options.
_OUTPUTS = {"output": "-o", "info": "--info", "json": "--json", "chart": "--chart"}
#: ... and files it reads.
_INPUTS = ("points", "field", "fields", "source", "mesh", "input", "clean", "result", "meshes", "error_of", "image",
           "handles", "warped")
#: Inputs given as LABEL=PATH or METHOD=PATH (the path may be the part after "=").
_SPEC_INPUTS = ("result", "warped")


def _values(value) -> list[str]:
    if value is None:
        return []
    return [str(v) for v in value] if isinstance(value, (list, tuple)) else [str(value)]


def input_files(args) -> list[str]:
    """The existing files a command's arguments name as inputs."""
    inputs = []
    for dest in _INPUTS:
        for value in _values(getattr(args, dest, None)):
            names = {value, value.partition("=")[2]} if dest in _SPEC_INPUTS else {value}
            inputs += [c for c in names if c and os.path.isfile(c)]
    return inputs


def check_output_paths(args) -> None:
    """The outputs named on the command line, checked by :func:`check_outputs`."""
    check_outputs([(option, value) for dest, option in _OUTPUTS.items()
                   for value in _values(getattr(args, dest, None))], input_files(args))


def check_outputs(outputs, inputs) -> None:
    """Outputs ``(option, path)`` checked before any work, so that a bad one leaves nothing
    behind: not a directory, inside a directory that exists or can be made and is
    writable, not the same file as another output, and not one of ``inputs`` (inputs are
    never overwritten)."""
    from pathlib import Path

    seen: dict[str, str] = {}
    for option, value in outputs:
        path = Path(value)
        if path.is_dir():
            raise ValueError(f"{option} {value}: is a directory")
        parent = path.absolute().parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise ValueError(f"{option} {value}: {parent} is not a directory")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ValueError(f"{option} {value}: cannot write in {parent}")
        key = os.path.realpath(path)
        if key in seen:
            raise ValueError(f"{option} {value}: the same file as {seen[key]}")
        seen[key] = f"{option} {value}"
        for src in inputs:
            if os.path.realpath(src) == key or (path.exists() and os.path.samefile(src, path)):
                raise ValueError(f"{option} {value}: is the input {src}; inputs are never overwritten")


def limit_threads(n: int) -> None:
    """At most ``n`` threads for numba's kernels, OpenCV and the OpenMP libraries.

    numba is imported by then (the parser imports the stages), and changing
    ``NUMBA_NUM_THREADS`` after its import is ignored or, once its pool has started, an
    error: its threads are limited with ``numba.set_num_threads``. OpenCV and the OpenMP
    pools of PyMeshLab and Open3D read their variables when they start.
    """
    import numba

    os.environ["OMP_NUM_THREADS"] = str(n)
    os.environ["OPENCV_FOR_THREADS_NUM"] = str(n)
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(n)


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="mlspipe", description="Moving Least Squares geometry processing on curves, meshes and images.")
    parser.add_argument("--version", action="version", version=f"mlspipe {__version__}")
    parser.add_argument("--threads", type=int, default=None, metavar="N",
                        help="threads for the numerical kernels (default: all cores)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only print errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for stage in _STAGES:
        importlib.import_module(f".{stage}", __name__).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR if args.quiet else logging.INFO, stream=sys.stderr,
                        format=f"mlspipe {args.command}: %(message)s", force=True)
    if args.threads is not None:
        if args.threads < 1:
            parser.error(f"--threads must be >= 1, got {args.threads}")
        limit_threads(args.threads)
    from ..io import InputError

    try:
        check_output_paths(args)
        return int(args.func(args) or 0)
    except (InputError, ValueError, OSError, RuntimeError) as exc:
        # RuntimeError: a PyMeshLab filter that did nothing (mlspipe.reference.ReferenceError),
        # Open3D's renderer failing; one line like every other error
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in msg:
            msg = f"{exc.filename}: {msg}"
        print(f"mlspipe {args.command}: error: {msg}", file=sys.stderr)
        return 1
