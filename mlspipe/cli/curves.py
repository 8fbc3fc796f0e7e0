"""Subcommands of the curves stage: generate-curve, load-points, field, plot-field, plot-fields."""

from __future__ import annotations

import argparse
import logging

import numpy as np

from . import Timer
from .rimls_options import add_rimls_options, rimls_kwargs

log = logging.getLogger("mlspipe")


def register(sub: argparse._SubParsersAction) -> None:
    from ..datasets import CURVES

    p = sub.add_parser("generate-curve", help="write a generated 2D oriented point set (seeded)",
                       description="Write a generated 2D curve with normals as CSV (x,y,nx,ny). "
                                   "Shapes lie within about [-1, 1]^2.")
    p.add_argument("--shape", required=True, choices=sorted(CURVES), help="curve to sample")
    p.add_argument("--n", type=int, default=None, help="number of samples (default: the shape's own)")
    p.add_argument("--noise", type=float, default=0.0, help="std of Gaussian position noise (default 0)")
    p.add_argument("--normal-noise", type=float, default=0.0, help="std of normal rotation, radians (default 0)")
    p.add_argument("--outliers", type=float, default=0.0, help="fraction of samples made outliers (default 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="output .csv")
    p.set_defaults(func=run_generate_curve)

    p = sub.add_parser("load-points", help="read, check and normalise an oriented point set",
                       description="Read an oriented point set (.csv with header x,y,nx,ny or x,y,z,nx,ny,nz; "
                                   "the exercise's .mat with xi, yi, nix, niy; .xyzn/.ply/.pcd through Open3D), "
                                   "check it, renormalise its normals and write it as CSV.")
    p.add_argument("points", help="input point set")
    p.add_argument("-o", "--output", required=True, help="output .csv")
    p.set_defaults(func=run_load_points)

    p = sub.add_parser("field", help="evaluate the implicit MLS function on a regular grid",
                       description="Evaluate f(x) on a regular grid over the points' bounding box plus a margin "
                                   "and save x (W,), y (H,), f (H, W) and defined (H, W) to .npz, "
                                   "with f[j, i] = f(x[i], y[j]).")
    p.add_argument("points", help="2D oriented point set (any format load-points reads)")
    p.add_argument("-o", "--output", required=True, help="output .npz")
    p.add_argument("--sigma", type=float, default=None,
                   help="Gaussian width, in the points' units (required with --method imls; with --method "
                        "rimls --kernel gaussian the default is 2 x the mean sample spacing)")
    p.add_argument("--resolution", type=int, default=256,
                   help="grid nodes along the longer side (default 256)")
    p.add_argument("--margin", type=float, default=0.1,
                   help="margin around the bounding box, fraction of its longer side (default 0.1)")
    p.add_argument("--cutoff", type=float, default=3.0,
                   help="kernel support in units of sigma (default 3)")
    p.add_argument("--method", choices=["imls", "rimls"], default="imls",
                   help="MLS definition: 'imls' (constant fit, exercise 1.1) or 'rimls' (robust, feature "
                        "preserving, Oztireli et al. 2009) (default imls)")
    add_rimls_options(p)
    p.set_defaults(func=run_field)

    p = sub.add_parser("plot-field", help="draw a field as a heatmap with samples, normals and f = 0",
                       description="Heatmap of a field .npz (diverging colours centred on 0, colour bar), "
                                   "the samples with their normals, and the zero level set.")
    p.add_argument("field", help="field .npz written by `mlspipe field`")
    p.add_argument("--points", help="point set to overlay (optional)")
    p.add_argument("--title", help="figure title (default: method and sigma)")
    p.add_argument("-o", "--output", required=True, help="output image (.png, .pdf, .svg)")
    p.set_defaults(func=run_plot_field)

    p = sub.add_parser("plot-fields", help="draw several fields side by side (a sigma sweep)",
                       description="Several field .npz files side by side, each with samples, normals and "
                                   "its zero level set; used for sigma sweeps and method comparisons.")
    p.add_argument("fields", nargs="+", help="field .npz files, in panel order")
    p.add_argument("--points", help="point set to overlay (optional)")
    p.add_argument("--title", help="overall title")
    p.add_argument("-o", "--output", required=True, help="output image")
    p.set_defaults(func=run_plot_fields)


def run_generate_curve(args) -> int:
    from ..datasets import make_curve
    from ..io import write_points

    kw = dict(noise=args.noise, normal_noise=args.normal_noise, outliers=args.outliers, seed=args.seed)
    if args.n is not None:
        if args.n < 3:
            raise ValueError(f"--n must be >= 3, got {args.n}")
        kw["n"] = args.n
    points, normals = make_curve(args.shape, **kw)
    write_points(args.output, points, normals)
    log.info("wrote %d samples of %s to %s", len(points), args.shape, args.output)
    return 0


def run_load_points(args) -> int:
    from ..io import read_points, write_points

    points, normals = read_points(args.points)
    write_points(args.output, points, normals)
    lo, hi = points.min(axis=0), points.max(axis=0)
    log.info("%s: %d points in %dD, bounding box %s to %s; normals renormalised; wrote %s",
             args.points, len(points), points.shape[1], lo.round(4).tolist(), hi.round(4).tolist(), args.output)
    return 0


def _read_2d(path: str):
    from ..io import InputError, read_points

    points, normals = read_points(path)
    if points.shape[1] != 2:
        raise InputError(path, f"needs 2D points (x,y,nx,ny) for a grid field; these are {points.shape[1]}D")
    return points, normals


def run_field(args) -> int:
    from ..grid import grid_axes
    from ..io import save_field

    points, normals = _read_2d(args.points)
    x, y = grid_axes(points, resolution=args.resolution, margin=args.margin)
    meta = dict(cutoff=args.cutoff, method=args.method)
    if args.method == "imls":
        from ..mls import IMLSSurface

        if args.sigma is None:
            raise ValueError("--sigma is required with --method imls")
        surf = IMLSSurface(points, normals, sigma=args.sigma, cutoff=args.cutoff)
        what = f"sigma={args.sigma:g}"
        meta["sigma"] = args.sigma
        support = surf.support
    else:
        from ..mls import RIMLSSurface

        kw = rimls_kwargs(args, sigma=args.sigma)
        surf = RIMLSSurface(points, normals, cutoff=args.cutoff, **kw)
        if surf.kernel == "gaussian":
            what = f"gaussian sigma={surf.sigma:g}"
            meta["sigma"] = surf.sigma
        else:
            what = f"meshlab kernel, filter scale {surf.filter_scale:g}"
            meta["filter_scale"] = surf.filter_scale
        what += f", sigma_n={surf.sigma_n:g}, sigma_r={surf.sigma_r:g}, max_refit={surf.max_refit}"
        meta.update(kernel=surf.kernel, sigma_n=surf.sigma_n, sigma_r=surf.sigma_r, max_refit=surf.max_refit,
                    max_iters=surf.max_iters)
        support = float(surf.support.max())
    with Timer(f"{args.method} field on a {x.size}x{y.size} grid over {len(points)} samples, {what}"):
        f, defined = surf.grid(x, y)
    if not defined.all():
        log.info("%d of %d nodes have no sample within reach (support %g): marked undefined",
                 (~defined).sum(), defined.size, support)
    if args.method == "rimls":
        # a diagnostic that uses --max-iters: how far the samples are from the curve f = 0
        proj = surf.project(points)
        moved = np.linalg.norm(proj.positions - points, axis=1)
        log.info("samples projected onto f = 0 (at most %d steps): displacement mean %.3g, max %.3g; "
                 "%d not converged, %d undefined", surf.max_iters, moved.mean(), moved.max(),
                 int((~proj.converged & proj.defined).sum()), int((~proj.defined).sum()))
    save_field(args.output, x, y, f, defined, **meta)
    log.info("wrote %s", args.output)
    return 0


def run_plot_field(args) -> int:
    from ..io import load_field
    from ..render import plot_field

    field = load_field(args.field)
    points, normals = _read_2d(args.points) if args.points else (None, None)
    plot_field(args.output, field, points, normals, title=args.title)
    log.info("wrote %s", args.output)
    return 0


def run_plot_fields(args) -> int:
    from ..io import load_field
    from ..render import plot_fields

    fields = [load_field(p) for p in args.fields]
    points, normals = _read_2d(args.points) if args.points else (None, None)
    plot_fields(args.output, fields, points, normals, suptitle=args.title)
    log.info("wrote %s", args.output)
    return 0
