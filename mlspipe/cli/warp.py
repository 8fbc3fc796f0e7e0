"""Subcommands of the warps stage: make-image, warp, warp-figure."""

from __future__ import annotations

import argparse
import logging

from . import Timer, check_figure_format

log = logging.getLogger("mlspipe")

_FILL_HELP = ("colour of pixels outside the source image and of pixels nothing maps to: 'auto' (transparent "
              "for images with alpha, white otherwise), 'transparent' (adds alpha to RGB images), 'white', "
              "'black', '#rrggbb[aa]' or 'r,g,b[,a]' (default auto)")


def _add_mls_options(p: argparse.ArgumentParser, *, method: bool = True) -> None:
    from ..warp import INVERSES, METHODS

    if method:
        p.add_argument("--method", choices=METHODS, default="rigid", help="MLS deformation (default rigid)")
    p.add_argument("--alpha", type=float, default=1.0,
                   help="weight exponent of point handles, w = 1/|p - v|^(2 alpha), in (0, 5] "
                        "(default 1; segments use 2)")
    p.add_argument("--grid", type=int, default=1, metavar="STEP",
                   help="grid step in pixels where the map is evaluated (default 1 = every pixel)")
    p.add_argument("--inverse", choices=INVERSES, default="exact",
                   help="backward map: 'exact' inverts the paper's forward map by rasterising the deformed grid; "
                        "'swap' solves MLS from the targets to the sources (default exact)")


def _add_remap_options(p: argparse.ArgumentParser) -> None:
    from ..warp import BORDERS, INTERPOLATIONS

    p.add_argument("--interpolation", choices=INTERPOLATIONS, default="linear",
                   help="cv2.remap interpolation (default linear)")
    p.add_argument("--border", choices=BORDERS, default="constant",
                   help="how source positions outside the image are read (default constant: the fill "
                        "colour); with --inverse exact and another mode the grid is widened until every "
                        "output pixel has a source position")
    p.add_argument("--fill", default="auto", help=_FILL_HELP)


def register(sub: argparse._SubParsersAction) -> None:
    from ..images import IMAGES

    p = sub.add_parser("make-image", help="draw a test image in code (gingerbread man, checkerboard)",
                       description="Draw one of the test images of the warps stage and write it as PNG: "
                                   "'gingerbread' (RGBA, transparent background, in the 348 x 404 frame of the "
                                   "exercise's ginger.png) or 'checker' (RGB checkerboard with rings).")
    p.add_argument("--kind", required=True, choices=sorted(IMAGES), help="image to draw")
    p.add_argument("--width", type=int, default=None, help="width in pixels (default: 348 gingerbread, 400 checker)")
    p.add_argument("--height", type=int, default=None,
                   help="height in pixels (default: 404 gingerbread, 400 checker)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the texture (default 0)")
    p.add_argument("-o", "--output", required=True, help="output image (.png)")
    p.set_defaults(func=run_make_image)

    p = sub.add_parser("warp", help="deform an image with moving least squares (point and segment handles)",
                       description="Deform IMAGE so that the source handles of H.json move to its targets "
                                   "(Schaefer, McPhail, Warren 2006), through cv2.remap. H.json is "
                                   '{"source": [[x, y], ...], "target": [[x, y], ...]} with an optional '
                                   '"segments": {"source": [[[x, y], [x, y]], ...], "target": [...]}; '
                                   "coordinates in pixels, x right, y down, (0, 0) the centre of the top-left "
                                   "pixel.")
    p.add_argument("image", help="input image (.png, .jpg, .tif, ...)")
    p.add_argument("--handles", required=True, metavar="H.json", help="handle file")
    _add_mls_options(p)
    _add_remap_options(p)
    p.add_argument("-o", "--output", required=True, help="output image (.png keeps transparency)")
    p.set_defaults(func=run_warp)

    p = sub.add_parser("warp-figure", help="figure: the source with its handles and the three MLS methods side by side",
                       description="Draw the source image with its handles and arrows p -> q, then the image "
                                   "deformed by affine, similarity and rigid MLS. Warped images already made "
                                   "can be given with --warped METHOD=PATH; the others are computed.")
    p.add_argument("image", help="source image")
    p.add_argument("--handles", required=True, metavar="H.json", help="handle file")
    p.add_argument("--warped", action="append", default=[], metavar="METHOD=PATH",
                   help="a warped image to show for METHOD (repeatable; default: compute it)")
    _add_mls_options(p, method=False)
    _add_remap_options(p)
    p.add_argument("--title", help="figure title (default: the handle file's description, else its name)")
    p.add_argument("-o", "--output", required=True, help="output figure (.png, .pdf, .svg)")
    p.set_defaults(func=run_warp_figure)


def run_make_image(args) -> int:
    from ..images import make_image
    from ..io import write_image

    kw = {"seed": args.seed}
    if args.width is not None:
        kw["width"] = args.width
    if args.height is not None:
        kw["height"] = args.height
    image = make_image(args.kind, **kw)
    write_image(args.output, image)
    log.info("drew %s, %d x %d, %d channels; wrote %s", args.kind, image.shape[1], image.shape[0],
             image.shape[2] if image.ndim == 3 else 1, args.output)
    return 0


def _warper(path_handles: str, handles, shape, args, method: str, path_image: str):
    """An ImageWarper; handle problems are reported against the handle file, size problems
    against the image."""
    from ..io import InputError
    from ..warp import ImageWarper

    try:
        return ImageWarper(shape, handles.source, segments=handles.segments, method=method, alpha=args.alpha,
                           grid=args.grid, inverse=args.inverse)
    except ValueError as exc:
        msg = str(exc)
        first = msg.split()[0].rstrip(":")
        if first in ("alpha", "grid"):
            raise ValueError(f"--{msg}") from None
        if first in ("source", "segments", "target", "target_segments"):
            raise InputError(path_handles, msg) from None
        if first == "shape":
            raise InputError(path_image, msg.split(": ", 1)[-1]) from None
        raise


def _warp_one(image, handles, args, method: str, path_handles: str, path_image: str):
    import numpy as np

    from ..io import InputError
    from ..warp import covering_map, remap

    warper = _warper(path_handles, handles, image.shape, args, method, path_image)
    h, w = image.shape[:2]
    outside = np.concatenate([handles.source, handles.segments.reshape(-1, 2)])
    n_out = int(((outside[:, 0] < -0.5) | (outside[:, 0] > w - 0.5) | (outside[:, 1] < -0.5)
                 | (outside[:, 1] > h - 0.5)).sum()) if len(outside) else 0
    if n_out:
        log.info("%d source control point(s) lie outside the %d x %d image (allowed)", n_out, w, h)
    with Timer(f"{method} MLS, {len(handles.source)} point + {len(handles.segments)} segment handle(s), "
               f"alpha={args.alpha:g}, grid step {args.grid}, {args.inverse} inverse, {w} x {h}"):
        try:
            if args.inverse == "exact" and args.border != "constant":  # a source position at every pixel
                bmap = covering_map(warper, handles.target, target_segments=handles.target_segments)
            else:
                bmap = warper.map(handles.target, target_segments=handles.target_segments)
        except ValueError as exc:
            if args.inverse == "swap":  # the targets are the reverse map's handles (named so by the warper)
                raise InputError(path_handles, str(exc)) from None
            raise InputError(path_handles, f"the deformed grid cannot be inverted ({exc})") from None
        out = remap(image, bmap, interpolation=args.interpolation, border=args.border, fill=args.fill)
    covered = bmap.covered
    if args.inverse == "exact":
        log.info("output pixels: %.1f%% covered by the deformed image, %.2f%% in fold-overs",
                 100 * covered.mean(), 100 * (covered & ~bmap.regular).mean())
    return out


def _check_fill(args, image) -> None:
    """--fill is parsed before any work, and its errors name the option."""
    from ..warp import parse_fill

    try:
        parse_fill(args.fill, 1 if image.ndim == 2 else image.shape[2])
    except ValueError as exc:
        raise ValueError(f"--{exc}") from None


def run_warp(args) -> int:
    from ..io import check_image_format, read_handles, read_image, write_image

    image = read_image(args.image)
    check_image_format(args.output, image.dtype)  # before the work: a 16-bit image needs .png or .tif
    _check_fill(args, image)
    handles = read_handles(args.handles)
    out = _warp_one(image, handles, args, args.method, args.handles, args.image)
    write_image(args.output, out)
    log.info("wrote %s", args.output)
    return 0


def run_warp_figure(args) -> int:
    from ..io import InputError, read_handles, read_image
    from ..render import plot_warps
    from ..warp import METHODS

    check_figure_format(args.output, "-o")
    image = read_image(args.image)
    _check_fill(args, image)
    handles = read_handles(args.handles)
    given = {}
    for item in args.warped:
        method, sep, path = item.partition("=")
        if not sep or method not in METHODS:
            raise ValueError(f"--warped must be METHOD=PATH with METHOD in {', '.join(METHODS)}, got {item!r}")
        given[method] = read_image(path)
        if given[method].shape[:2] != image.shape[:2]:
            raise InputError(path, f"is {given[method].shape[1]} x {given[method].shape[0]} px, the source "
                                   f"{args.image} {image.shape[1]} x {image.shape[0]}: not its warp")
    panels = {}
    for method in METHODS:
        panels[method] = (given[method] if method in given
                          else _warp_one(image, handles, args, method, args.handles, args.image))
    title = args.title
    if title is None:
        import json
        from pathlib import Path

        title = json.loads(Path(args.handles).read_text(encoding="utf-8")).get("description") or Path(args.handles).stem
        if len(title) > 110:
            title = title[:107] + "..."
    plot_warps(args.output, image, panels, handles, suptitle=title)
    log.info("wrote %s", args.output)
    return 0
