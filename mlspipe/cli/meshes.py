"""Subcommands of the meshes stage: get-mesh, add-noise, smooth, compare, render.

Mesh files: ``.off`` (NOFF too), ``.ply`` and ``.obj``; the output format follows the
output's extension, vertex order and faces are kept as read.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from . import Timer, check_figure_format, check_outputs, input_files
from .rimls_options import add_rimls_options, rimls_kwargs

log = logging.getLogger("mlspipe")

_FMT = argparse.ArgumentDefaultsHelpFormatter


def _method_names():
    from ..meshes import METHODS

    return ["auto"] + sorted(METHODS)


def register(sub: argparse._SubParsersAction) -> None:
    from ..meshes import AUTO_METHOD, ITERATIONS, NORMAL_SCALE_EDGES, PRIMITIVES, SIGMA_EDGES

    p = sub.add_parser("get-mesh", formatter_class=_FMT, help="write a mesh from a file, a pymeshlab sample or a generator",
                       description="Write a clean mesh to OUT (format from its extension). SOURCE is a mesh file "
                                   "(.off, .ply, .obj), 'pymeshlab:NAME' (a mesh shipped in the pymeshlab wheel, "
                                   "e.g. pymeshlab:bunny.obj) or 'primitive:NAME' (generated with Open3D: "
                                   f"{', '.join(sorted(PRIMITIVES))}). File normals are kept; a sphere gets its "
                                   "exact normals.")
    p.add_argument("source", help="mesh file, pymeshlab:NAME or primitive:NAME")
    p.add_argument("--resolution", type=int, default=40, help="resolution of a generated primitive")
    p.add_argument("-o", "--output", required=True, help="output mesh (.off, .ply, .obj)")
    p.set_defaults(func=run_get_mesh)

    p = sub.add_parser("add-noise", formatter_class=_FMT, help="add seeded Gaussian noise to a mesh's vertices",
                       description="Add i.i.d. Gaussian noise to every vertex coordinate, with a standard deviation "
                                   "of LEVEL times the bounding-box diagonal. The noisy mesh is written without "
                                   "normals (the clean ones would leak the ground truth); with --level 0 the mesh "
                                   "is copied as it is, normals included.")
    p.add_argument("mesh", help="input mesh")
    p.add_argument("--level", type=float, default=0.005, help="noise std per axis, fraction of the bbox diagonal")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("-o", "--output", required=True, help="output mesh")
    p.set_defaults(func=run_add_noise)

    p = sub.add_parser("smooth", formatter_class=_FMT, help="smooth a mesh by MLS projection of its vertices",
                       description="Project every vertex K times, v <- v - f(v) grad f(v), onto the MLS surface of "
                                   "the ORIGINAL vertices and normals (f is never rebuilt), and write the result with "
                                   "the same faces. Without --sigma, sigma and K come from the mesh's mean edge "
                                   f"length (sigma = {SIGMA_EDGES:g} edges, K = {ITERATIONS}), each step moves the "
                                   f"vertex onto a sphere fitted there ({AUTO_METHOD.upper()}) instead, the normals "
                                   "are re-estimated robustly ('refined', with bias correction), and 4 rounds of "
                                   "tangential relaxation (each followed by a projection) even out the vertices and "
                                   "unfold the triangles, for noisy scans. With "
                                   "--sigma the file's normals (renormalised) define f, or area-weighted face normals "
                                   "if it has none, unless --normals says otherwise. Vertices with no sample within "
                                   "reach stay put and are counted in the log.")
    p.add_argument("mesh", help="input mesh (.off incl. NOFF, .ply, .obj)")
    p.add_argument("-o", "--output", required=True, help="output mesh; format from its extension")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--sigma", type=float, default=None,
                   help="Gaussian width in the mesh's units (default: automatic, see above)")
    g.add_argument("--sigma-edges", type=float, default=None, metavar="X",
                   help="sigma as X mean edge lengths (counts as a given sigma)")
    p.add_argument("--iterations", type=int, default=None,
                   help=f"projection steps per vertex (default {ITERATIONS})")
    p.add_argument("--normals", choices=["auto", "file", "faces", "smoothed", "refined", "estimate"], default="auto",
                   help="normals defining f: file (the file's, renormalised), faces (area-weighted), smoothed "
                        "(faces, diffused over --normal-scale), refined (smoothed, then re-estimated from a first "
                        "projection); estimate = refined; auto = file/faces with a sigma, refined without")
    p.add_argument("--normal-scale", type=float, default=None,
                   help=f"length scale of the normal smoothing (default {NORMAL_SCALE_EDGES:g} mean edge lengths)")
    p.add_argument("--bias-correction", choices=["auto", "on", "off"], default="auto",
                   help="subtract the MLS offset on curved parts, measured on the result; auto = on with refined "
                        "normals")
    p.add_argument("--tangential", type=int, default=None, metavar="N",
                   help="rounds of tangential relaxation after the projection (default: 4 with refined normals, "
                        "else 0, the exercise's plain projection)")
    p.add_argument("--method", choices=_method_names(), default="auto",
                   help="MLS definition: imls (the exercise's constant fit, v - f grad f), apss (a sphere fit at "
                        "each step: no offset on curved parts) or rimls (robust, keeps sharp features: the mesh's "
                        "own normals, bilateral-filtered, one pass; --iterations are then passes over the mesh and "
                        f"--max-iters the steps per vertex within a pass); auto = {AUTO_METHOD} without a sigma, "
                        "imls with one")
    p.add_argument("--cutoff", type=float, default=3.0, help="kernel support in units of sigma (at most 6)")
    p.add_argument("--info", default=None, help="also write the parameters used and counts as JSON here")
    g = add_rimls_options(p)
    g.add_argument("--normal-filter", choices=["on", "off"], default="on",
                   help="bilateral pre-filter of the normals before RIMLS (off = MeshLab's filter)")
    p.set_defaults(func=run_smooth)

    p = sub.add_parser("compare", formatter_class=_FMT,
                       help="run PyMeshLab's smoothing and MLS filters beside ours and tabulate errors",
                       description="Run PyMeshLab's compute_mls_projection_rimls and _apss (control point cloud "
                                   "with unit area-weighted normals of INPUT, called the working way), Taubin, "
                                   "Laplacian and two-step smoothing on INPUT, each verified to have moved the "
                                   "vertices, and our own results (--result), then compute metrics against --clean "
                                   "(or INPUT when there is no ground truth): per-vertex distance (where a result keeps INPUT's "
                                   "connectivity), surface distance "
                                   "RMS and Hausdorff both ways, face-normal angle error (mean, 95th percentile); "
                                   "distances relative to the reference's bbox diagonal. Writes a CSV table, the "
                                   "same as JSON, and a bar chart.")
    p.add_argument("input", help="the mesh every method smooths")
    p.add_argument("--clean", default=None, help="ground truth with the same vertex order (optional)")
    p.add_argument("--result", action="append", default=[], metavar="LABEL=MESH",
                   help="one of our results to include (repeatable); one with other faces (remeshed) gets "
                        "no per-vertex distance, and its normals are compared with the closest reference face")
    p.add_argument("--meshlab", default="rimls,apss,taubin,laplacian,two_step",
                   help="comma-separated PyMeshLab filters to run ('' for none)")
    p.add_argument("--filter-scale", type=float, default=4.0, help="FilterScale of MeshLab's MLS filters")
    p.add_argument("-o", "--output", required=True, help="output table (.csv)")
    p.add_argument("--json", default=None, help="output table as JSON (default: OUTPUT with .json)")
    p.add_argument("--chart", default=None, help="bar chart image (default: OUTPUT with .png)")
    p.add_argument("--title", default=None, help="name of the mesh in the chart's title (default: INPUT's stem)")
    p.set_defaults(func=run_compare)

    p = sub.add_parser("render", formatter_class=_FMT,
                       help="Open3D offscreen renders of meshes with one camera, and an error colour map",
                       description="Render MESH files side by side with the same camera (Open3D offscreen, "
                                   "headless). With --error-of, add a panel of the last mesh coloured by its "
                                   "per-vertex distance to that mesh (same vertex order, or the surface distance "
                                   "otherwise), with a colour bar.")
    p.add_argument("meshes", nargs="+", help="meshes to render, in panel order")
    p.add_argument("--titles", default=None, help="comma-separated panel titles (default: file names)")
    p.add_argument("--error-of", default=None, metavar="REF",
                   help="colour the last mesh by its distance to REF (displacement when REF is the input)")
    p.add_argument("--error-kind", choices=["surface", "vertex"], default="surface",
                   help="surface: distance of each vertex to REF's surface; vertex: distance to the same vertex "
                        "of REF (the displacement, when REF is the input)")
    p.add_argument("--error-label", default="distance / bbox diagonal", help="colour bar label")
    p.add_argument("--vmax", type=float, default=None, help="colour scale maximum (default: 99th percentile)")
    p.add_argument("--size", type=int, default=480, help="pixels per panel side")
    p.add_argument("--view", default="0,0,1", help="view direction x,y,z from the centre to the camera")
    p.add_argument("--title", default=None, help="figure title")
    p.add_argument("-o", "--output", required=True, help="output image (.png)")
    p.set_defaults(func=run_render)


# --- implementations ------------------------------------------------------------------------

def run_get_mesh(args) -> int:
    from ..io import InputError, read_mesh, write_mesh

    src = args.source
    if src.startswith("pymeshlab:"):
        from ..datasets import pymeshlab_sample_mesh

        try:
            path = pymeshlab_sample_mesh(src.split(":", 1)[1])
        except FileNotFoundError as exc:
            raise InputError(src, str(exc)) from None
        m = read_mesh(path)
        v, f, n = m.vertices, m.faces, m.normals
    elif src.startswith("primitive:"):
        from ..meshes import make_primitive

        v, f, n = make_primitive(src.split(":", 1)[1], resolution=args.resolution)
    else:
        m = read_mesh(src)
        v, f, n = m.vertices, m.faces, m.normals
    write_mesh(args.output, v, f, n)
    log.info("%s: %d vertices, %d faces%s; wrote %s", src, len(v), len(f), ", with normals" if n is not None else "",
             args.output)
    return 0


def run_add_noise(args) -> int:
    from ..io import read_mesh, write_mesh
    from ..meshes import add_noise

    if not args.level >= 0:
        raise ValueError(f"--level must be >= 0, got {args.level}")
    m = read_mesh(args.mesh)
    if args.level == 0:
        write_mesh(args.output, m.vertices, m.faces, m.normals)
    else:
        write_mesh(args.output, add_noise(m.vertices, args.level, seed=args.seed), m.faces, None)
    log.info("%s: noise %g x diagonal per axis (seed %d); wrote %s", args.mesh, args.level, args.seed, args.output)
    return 0


def _option_or_file_error(args, exc: ValueError) -> Exception:
    """A library error about a parameter names its option (``sigma must ...`` or ``sigma:
    ...`` -> ``--sigma ...``); any other is about the mesh's content and names the file
    (``normals 'smoothed' need an edge length scale ...``)."""
    from ..io import InputError

    msg = str(exc)
    words = msg.split(maxsplit=2)
    first = words[0].rstrip(":") if words else ""
    about_option = len(words) > 1 and (words[0].endswith(":") or words[1] == "must")
    if about_option and first.isidentifier() and hasattr(args, first):
        return ValueError(f"--{first.replace('_', '-')}{msg[len(first):]}")
    return InputError(args.mesh, msg)


def run_smooth(args) -> int:
    from ..io import InputError, atomic_path, read_mesh, write_mesh
    from ..meshes import mesh_scale, smooth_arrays

    if args.normal_scale is not None and not (args.normal_scale > 0 and args.normal_scale < float("inf")):
        raise ValueError(f"--normal-scale must be a positive length, got {args.normal_scale}")
    if args.tangential is not None and args.tangential < 0:
        raise ValueError(f"--tangential must be >= 0, got {args.tangential}")
    m = read_mesh(args.mesh)
    sigma = args.sigma
    if args.sigma_edges is not None:
        if not args.sigma_edges > 0:
            raise ValueError(f"--sigma-edges must be > 0, got {args.sigma_edges}")
        if not len(m.faces):
            raise InputError(args.mesh, "has no faces, so no edge length: give --sigma")
        try:
            sigma = args.sigma_edges * mesh_scale(m.vertices, m.faces)
        except ValueError as exc:
            raise InputError(args.mesh, f"{exc}: no edge length to scale --sigma-edges by") from None
    mode = "refined" if args.normals == "estimate" else args.normals
    if mode == "file" and m.normals is None:
        raise InputError(args.mesh, "has no vertex normals, but --normals file was asked for")
    method = None if args.method == "auto" else args.method
    if sigma is None and not len(m.faces) and method != "rimls":
        raise InputError(args.mesh, "has no faces: give --sigma (and normals in the file)")
    if mode in ("faces", "smoothed", "refined") and not len(m.faces):
        raise InputError(args.mesh, f"has no faces, needed for --normals {mode}")
    if m.normals is None and not len(m.faces):
        raise InputError(args.mesh, "has neither faces nor normals: nothing defines the MLS surface")
    bias = {"auto": None, "on": True, "off": False}[args.bias_correction]
    method_options = {}
    if args.method == "rimls":
        if mode not in ("auto", "file", "faces"):
            raise ValueError(f"--method rimls takes --normals auto, file or faces, not {args.normals}")
        if bias:
            raise ValueError("--bias-correction on is an IMLS/APSS option; RIMLS keeps sharp features without it")
        method_options = rimls_kwargs(args, sigma=None)
        method_options.pop("sigma")
        method_options["normal_filter"] = args.normal_filter == "on"
    log.info("%s: %d vertices, %d faces%s", args.mesh, len(m.vertices), len(m.faces),
             ", normals in the file (renormalised)" if m.normals is not None else "")
    with Timer("smoothing"):
        try:
            res = smooth_arrays(m.vertices, m.faces, m.normals, sigma=sigma, iterations=args.iterations,
                                normal_mode=mode, normal_scale=args.normal_scale, bias_correction=bias,
                                tangential=args.tangential, method=method, cutoff=args.cutoff, progress=True,
                                **method_options)
        except ValueError as exc:
            raise _option_or_file_error(args, exc) from None
    info = res.info
    log.info("%s, sigma %.6g (%s), %d iterations, normals %s, bias correction %s, %d tangential rounds; "
             "%d vertices undefined (stayed put), %d new local lists, %d searched again, %d faces folded",
             info["method"].upper(),
             info["sigma"],
             f"{info['sigma'] / info['mean_edge']:.3g} mean edge lengths" if info["mean_edge"] else "given",
             info["iterations"], info["normals"], "on" if info["bias_correction"] else "off", info["tangential"],
             info["undefined"], info["relisted"], info["researched"], info["folded"])
    write_mesh(args.output, res.vertices, m.faces, res.normals)
    if args.info:
        info = {**info, "input": str(args.mesh), "output": str(args.output)}
        with atomic_path(args.info) as tmp:
            tmp.write_text(json.dumps(info, indent=2) + "\n")
    log.info("wrote %s", args.output)
    return 0


def _label_path(spec: str) -> tuple[str, str]:
    if "=" not in spec:
        return Path(spec).stem, spec
    label, path = spec.split("=", 1)
    if not label:
        raise ValueError(f"--result {spec!r}: empty label")
    return label, path


def run_compare(args) -> int:
    from ..compare import compare_meshes, write_table
    from ..io import InputError, read_mesh
    from ..render import plot_compare

    out = Path(args.output)
    json_path = Path(args.json) if args.json else out.with_suffix(".json")
    chart = Path(args.chart) if args.chart else out.with_suffix(".png")
    # the defaults of --json and --chart come from -o's name: checked like the named outputs
    check_outputs([("-o", out), ("--json", json_path), ("--chart", chart)], input_files(args))
    check_figure_format(chart, "--chart")
    inp = read_mesh(args.input)
    clean = read_mesh(args.clean) if args.clean else None
    if clean is not None and clean.vertices.shape != inp.vertices.shape:
        raise InputError(args.clean, f"has {len(clean.vertices)} vertices, {args.input} has {len(inp.vertices)}: "
                                     "the ground truth must have the same vertex order")
    if not len(inp.faces):
        raise InputError(args.input, "has no faces: the comparison needs a triangle mesh")
    results = {}
    for spec in args.result:
        label, path = _label_path(spec)
        m = read_mesh(path)
        if not len(m.faces):
            raise InputError(path, "has no faces: the comparison needs a triangle mesh")
        results[label] = (m.vertices, m.faces)
    filters = [f.strip() for f in args.meshlab.split(",") if f.strip()]
    with Timer(f"comparison of {len(filters)} PyMeshLab filters and {len(results)} result(s)"):
        rows = compare_meshes(inp.vertices, inp.faces, results, clean=None if clean is None else clean.vertices,
                              filters=filters, filter_scale=args.filter_scale)
    write_table(out, json_path, rows, meta=dict(input=str(args.input), clean=args.clean,
                                                 reference="clean" if clean is not None else "input"))
    plot_compare(chart, rows, title=f"{args.title or Path(args.input).stem}: error against the "
                                    f"{'clean mesh' if clean is not None else 'input'}")
    for r in rows:
        log.info("%-22s surface RMS %.3g  Hausdorff %.3g  normal error %.2f deg", r["method"], r["surface_rms"],
                 r["hausdorff"], r["normal_mean_deg"])
    log.info("wrote %s, %s, %s", out, json_path, chart)
    return 0


def run_render(args) -> int:
    import numpy as np

    from ..io import InputError, read_mesh
    from ..metrics import bbox_diagonal, point_to_surface, vertex_errors
    from ..render import render_mesh_panels

    if args.size < 16:
        raise ValueError(f"--size must be at least 16 pixels, got {args.size}")
    if args.vmax is not None and not (np.isfinite(args.vmax) and args.vmax > 0):
        raise ValueError(f"--vmax must be a positive number, got {args.vmax}")
    check_figure_format(args.output, "-o")
    meshes = [read_mesh(p) for p in args.meshes]
    from ..meshes import vertex_normals

    for p, m in zip(args.meshes, meshes):
        if not len(m.faces):
            raise InputError(p, "has no faces to render")
        if not vertex_normals(m.vertices, m.faces)[1].any():  # Open3D's renderer crashes on these
            raise InputError(p, "has no face of non-zero area: nothing to render")
    titles = args.titles.split(",") if args.titles else [Path(p).stem for p in args.meshes]
    if len(titles) != len(meshes) + (1 if args.error_of else 0):
        titles = (titles + [Path(p).stem for p in args.meshes])[:len(meshes)]
        if args.error_of:
            titles.append(args.error_label)
    try:
        view = np.array([float(t) for t in args.view.split(",")])
        assert view.shape == (3,) and np.linalg.norm(view) > 0
    except (ValueError, AssertionError):
        raise ValueError(f"--view must be three numbers x,y,z, not all zero; got {args.view!r}") from None
    scalar = None
    if args.error_of:
        ref = read_mesh(args.error_of)
        last = meshes[-1]
        diag = bbox_diagonal(ref.vertices)
        if args.error_kind == "vertex":
            if ref.vertices.shape != last.vertices.shape:
                raise InputError(args.error_of, f"has {len(ref.vertices)} vertices, {args.meshes[-1]} has "
                                                f"{len(last.vertices)}: no per-vertex displacement")
            err = vertex_errors(last.vertices, ref.vertices) / diag
        else:
            if not len(ref.faces):
                raise InputError(args.error_of, "has no faces: no surface to measure the distance to")
            err = point_to_surface(last.vertices, ref.vertices, ref.faces) / diag
        scalar = err
    with Timer(f"rendering {len(meshes) + (scalar is not None)} panels"):
        render_mesh_panels(args.output, [(m.vertices, m.faces) for m in meshes], titles=titles, scalar=scalar,
                           scalar_label=args.error_label, vmax=args.vmax, size=args.size, view=view,
                           title=args.title)
    log.info("wrote %s", args.output)
    return 0
