"""The RIMLS command-line options, shared by every subcommand that offers ``--method rimls``.

``add_rimls_options(parser)`` adds ``--kernel``, ``--filter-scale``, ``--sigma-n``,
``--sigma-r``, ``--max-refit`` and ``--max-iters`` (with the library's defaults in
their help); ``rimls_kwargs(args, sigma=...)`` turns them into keyword arguments of
:class:`mlspipe.mls.RIMLSSurface`. ``mlspipe field`` uses both; ``mlspipe smooth
--method rimls`` can do the same, keeping ``--iterations`` for passes over the mesh.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["add_rimls_options", "rimls_kwargs", "RIMLS_DEFAULTS"]

#: The library defaults the help texts quote: RIMLSSurface's keyword defaults, written
#: out so that ``--help`` does not import numba (a test checks they agree).
RIMLS_DEFAULTS = dict(kernel="gaussian", filter_scale=2.0, sigma_n=0.4, sigma_r=0.5, max_refit=3, max_iters=15)


def _float_or_inf(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError("must not be NaN")
    return value


def add_rimls_options(parser: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    """Add the RIMLS options (used with ``--method rimls``) as an argument group."""
    d = RIMLS_DEFAULTS
    auto = issubclass(parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter)

    def default(text: str) -> str:
        """The help's own '(default X)', unless the parser's formatter adds one."""
        return "" if auto else f" ({text})"

    g = parser.add_argument_group("RIMLS options (with --method rimls)")
    g.add_argument("--kernel", choices=["gaussian", "meshlab"], default=d["kernel"],
                   help="spatial weight: 'gaussian' exp(-r^2/sigma^2) with one global sigma, or MeshLab's "
                        "compact (1 - r^2/R_i^2)^4 with R_i = filter_scale x d16/2 per sample"
                        + default(f"default {d['kernel']}"))
    g.add_argument("--filter-scale", type=float, default=d["filter_scale"],
                   help="MeshLab kernel support in units of the sample radius d16/2"
                        + default(f"default {d['filter_scale']:g}"))
    g.add_argument("--sigma-n", type=_float_or_inf, default=d["sigma_n"],
                   help="width of the normal weight exp(-|n_i - grad f|^2/sigma_n^2); 0.5 sharp .. 2 smooth, "
                        "inf disables it" + default(f"default {d['sigma_n']:g}"))
    g.add_argument("--sigma-r", type=_float_or_inf, default=d["sigma_r"],
                   help="width of the residual weight, relative to the kernel scale (sigma, or R_i); "
                        "0 or inf disables it, as MeshLab does" + default(f"default {d['sigma_r']:g}"))
    g.add_argument("--max-refit", type=int, default=d["max_refit"],
                   help="robust fits per evaluation at most, the first plain fit included"
                        + default(f"default {d['max_refit']}"))
    g.add_argument("--max-iters", type=int, default=d["max_iters"],
                   help="projection steps per point at most, MeshLab's MaxProjectionIters"
                        + default(f"default {d['max_iters']}"))
    return g


def rimls_kwargs(args: argparse.Namespace, *, sigma: float | None = None) -> dict:
    """Keyword arguments of :class:`~mlspipe.mls.RIMLSSurface` from parsed options.

    ``sigma`` (Gaussian kernel) is None for the data-scaled default. Values are
    checked by ``RIMLSSurface`` itself, whose ``ValueError`` names the argument.
    """
    for flag, value, low in (("--max-refit", args.max_refit, 1), ("--max-iters", args.max_iters, 1)):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}")
    for flag, value in (("--filter-scale", args.filter_scale), ("--sigma-n", args.sigma_n)):
        if not value > 0:
            raise ValueError(f"{flag} must be > 0, got {value:g}")
    if args.sigma_r < 0:
        raise ValueError(f"--sigma-r must be >= 0, got {args.sigma_r:g}")
    return dict(kernel=args.kernel, sigma=sigma, filter_scale=args.filter_scale, sigma_n=args.sigma_n,
                sigma_r=args.sigma_r, max_refit=args.max_refit, max_iters=args.max_iters)
