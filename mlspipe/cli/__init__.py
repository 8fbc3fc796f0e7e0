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
        for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS"):
            os.environ[var] = str(args.threads)
    from ..io import InputError

    try:
        return int(args.func(args) or 0)
    except (InputError, ValueError, OSError, RuntimeError) as exc:
        # RuntimeError: a PyMeshLab filter that did nothing (mlspipe.reference.ReferenceError),
        # Open3D's renderer failing; one line like every other error
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in msg:
            msg = f"{exc.filename}: {msg}"
        print(f"mlspipe {args.command}: error: {msg}", file=sys.stderr)
        return 1
