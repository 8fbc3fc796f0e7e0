# Shared set-up of the workflow: config validation, sweep expansion, helpers. No rules here.
import sys
from pathlib import Path

from snakemake.utils import validate

from mlspipe.meshes import default_method  # mlspipe is installed beside Snakemake (see below)
from mlspipe.warp import parse_fill


report: "../report/workflow.rst"


validate(config, schema="../schemas/config.schema.yaml", set_default=True)
# what a pattern cannot say, checked before any job runs (the same parser as mlspipe warp)
try:
    parse_fill(config["warps"]["fill"], 3)
except ValueError as exc:
    raise ValueError(f"config warps.fill: {exc}") from None

# Rules call the `mlspipe` command installed beside the Python that runs Snakemake
# (the project's .venv), even when that venv is not activated.
shell.prefix(f'set -euo pipefail; export PATH="{Path(sys.executable).parent}:$PATH"; ')


def code_version():
    """mlspipe's version and a hash of its source files (the package Snakemake imports).

    Every rule carries it as a parameter, so Snakemake's params trigger (on by default)
    remakes the results of an older mlspipe instead of keeping them: the library's code
    is not part of a rule's own code, which is all the code trigger sees.
    """
    import hashlib

    import mlspipe

    root = Path(mlspipe.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        for part in (path.relative_to(root).as_posix().encode(), b"\0", path.read_bytes()):
            digest.update(part)
    return f"{mlspipe.__version__}+{digest.hexdigest()[:12]}"


CODE_VERSION = code_version()

RESULTS = "results"
LOGS = f"{RESULTS}/logs"
BENCH = f"{RESULTS}/benchmarks"


wildcard_constraints:
    dataset=r"[A-Za-z0-9_.-]+",
    sigma=r"[0-9.eE+-]+",


def fmt(value):
    """Number as it appears in file names: 0.1 -> '0.1', 1e-05 -> '1e-05'; all its digits
    where %g would round it (1.23456789 stays, so the job runs the configured value)."""
    short = f"{float(value):g}"
    return short if float(short) == float(value) else repr(float(value))


PROJECT = Path(workflow.basedir)


def data_path(path):
    """A file named in the config.

    '{shared_data}' expands to config['shared_data']. A relative path is taken from
    the working directory if it exists there, else from the project directory, so
    the project's own data/ (and ../shared/data beside it) are found from anywhere.
    """
    path = Path(path.format(shared_data=config["shared_data"]))
    if path.is_absolute() or path.exists() or not (PROJECT / path).exists():
        return str(path)
    return str(PROJECT / path)


# --- curves -------------------------------------------------------------------------


def curve_datasets():
    out = config["curves"]["datasets"]
    for name, spec in out.items():
        if ("path" in spec) == ("generate" in spec):
            raise ValueError(
                f"config curves.datasets.{name}: give exactly one of 'path' or 'generate'"
            )
    return out


def curve_sigmas(dataset):
    spec = curve_datasets()[dataset]
    return [fmt(s) for s in spec.get("sigmas", config["curves"]["sigmas"])]


def curve_source(wildcards):
    spec = curve_datasets()[wildcards.dataset]
    if "path" in spec:
        return data_path(spec["path"])
    return f"{RESULTS}/curves/{wildcards.dataset}/generated.csv"


def generate_args(wildcards):
    spec = dict(curve_datasets()[wildcards.dataset]["generate"])
    args = [f"--shape {spec.pop('shape')}"]
    args += [f"--{key.replace('_', '-')} {value}" for key, value in spec.items()]
    return " ".join(args)


def curve_fields(wildcards):
    return expand(
        "{results}/curves/{dataset}/field/sigma~{sigma}.npz",
        results=RESULTS,
        dataset=wildcards.dataset,
        sigma=curve_sigmas(wildcards.dataset),
    )


def curve_targets():
    targets = []
    for name in curve_datasets():
        targets += expand(
            "{results}/curves/{dataset}/figures/field_sigma~{sigma}.png",
            results=RESULTS,
            dataset=name,
            sigma=curve_sigmas(name),
        )
        targets.append(f"{RESULTS}/curves/{name}/figures/sweep.png")
    return targets


# --- meshes -------------------------------------------------------------------------


wildcard_constraints:
    mesh=r"[A-Za-z0-9_.-]+",
    msigma=r"auto|[0-9.eE+-]+",
    miters=r"auto|[0-9]+",


def mesh_datasets():
    return config["meshes"]["datasets"]


def mesh_ext():
    return config["meshes"]["format"]


def _mesh_argument(src):
    return data_path(src) if not src.startswith(("pymeshlab:", "primitive:")) else src


def mesh_source(wildcards):
    """get-mesh's SOURCE argument for the clean mesh: the dataset's 'clean' file if it has
    one, else its source (pymeshlab:NAME, primitive:NAME or a path)."""
    spec = mesh_datasets()[wildcards.mesh]
    return _mesh_argument(spec.get("clean", spec["source"]))


def mesh_noisy_source(wildcards):
    """get-mesh's SOURCE argument for a dataset whose source is itself the noisy mesh."""
    return _mesh_argument(mesh_datasets()[wildcards.mesh]["source"])


def _as_input(src):
    """A source as a Snakemake input (files only; samples and primitives have none)."""
    return [] if src.startswith(("pymeshlab:", "primitive:")) else [src]


def mesh_source_input(wildcards):
    return _as_input(mesh_source(wildcards))


def mesh_noisy_source_input(wildcards):
    return _as_input(mesh_noisy_source(wildcards))


def mesh_noise_input(wildcards):
    """What noise is added to: the clean mesh, or the given noisy source (with 'clean')."""
    name = "source" if "clean" in mesh_datasets()[wildcards.mesh] else "clean"
    return f"{RESULTS}/meshes/{wildcards.mesh}/{name}.{mesh_ext()}"


def mesh_noise(wildcards):
    return mesh_datasets()[wildcards.mesh].get("noise", 0.0)


def mesh_has_truth(wildcards):
    """True if the clean mesh is a ground truth (noise was added, or a clean file given)."""
    return float(mesh_noise(wildcards)) > 0 or "clean" in mesh_datasets()[wildcards.mesh]


def mesh_runs(mesh):
    """(sigma, iterations) pairs of the sweep, as they appear in file names."""
    spec = mesh_datasets()[mesh]
    cfg = config["meshes"]
    runs = [("auto", "auto")] if spec.get("auto", cfg["auto"]) else []
    for s in spec.get("sigmas", cfg["sigmas"]):
        for k in spec.get("iterations", cfg["iterations"]):
            runs.append((fmt(s), str(int(k))))
    return runs


def smooth_args(wildcards):
    """--sigma-edges / --iterations of one sweep point ('auto' leaves the choice to mlspipe)."""
    args = []
    if wildcards.msigma != "auto":
        args.append(f"--sigma-edges {wildcards.msigma}")
    if wildcards.miters != "auto":
        args.append(f"--iterations {wildcards.miters}")
    return " ".join(args)


def mesh_results(wildcards):
    """Our results in the comparison table: the sweep (and the automatic run), then RIMLS if the mesh has it."""
    out = [
        f"{RESULTS}/meshes/{wildcards.mesh}/smooth/sigma~{s}_iters~{k}.{mesh_ext()}"
        for s, k in mesh_runs(wildcards.mesh)
    ]
    if wildcards.mesh in rimls_mesh_datasets():
        out.append(f"{RESULTS}/meshes/{wildcards.mesh}/rimls/smooth.{mesh_ext()}")
    return out


def smooth_method(sigma):
    """The projection `mlspipe smooth --method` runs for a sweep value: meshes.method, with
    auto resolved as the CLI does (the sphere fit without a sigma, the constant fit with one)."""
    method = config["meshes"]["method"]
    return default_method(None if method == "auto" else method, automatic=sigma == "auto")


def compare_args(wildcards, input):
    labels = [
        f"{smooth_method(s)} sigma {s}{'' if s == 'auto' else ' edges'}, {k} iterations"
        for s, k in mesh_runs(wildcards.mesh)
    ]
    if wildcards.mesh in rimls_mesh_datasets():
        labels.append(rimls_mesh_label())
    parts = [f"--result '{lab}={path}'" for lab, path in zip(labels, input.results)]
    if mesh_has_truth(wildcards):
        parts.append(f"--clean {input.clean}")
    return " ".join(parts)


def mesh_targets():
    targets = []
    for name in mesh_datasets():
        for s, k in mesh_runs(name):
            targets.append(f"{RESULTS}/meshes/{name}/smooth/sigma~{s}_iters~{k}.{mesh_ext()}")
            if config["meshes"]["render"]["enabled"]:
                targets.append(f"{RESULTS}/meshes/{name}/figures/smooth_sigma~{s}_iters~{k}.png")
        if config["meshes"]["compare"]["enabled"]:
            targets += [
                f"{RESULTS}/meshes/{name}/tables/compare.csv",
                f"{RESULTS}/meshes/{name}/figures/compare.png",
            ]
    return targets


# --- warps --------------------------------------------------------------------------


wildcard_constraints:
    image=r"[A-Za-z0-9_.-]+",
    handles=r"[A-Za-z0-9_.-]+",
    method=r"affine|similarity|rigid",


def warp_images():
    out = config["warps"]["images"]
    for name, spec in out.items():
        if ("path" in spec) == ("generate" in spec):
            raise ValueError(
                f"config warps.images.{name}: give exactly one of 'path' or 'generate'"
            )
    return out


def warp_image_source(wildcards):
    spec = warp_images()[wildcards.image]
    if "path" in spec:
        return data_path(spec["path"])
    return f"{RESULTS}/warps/images/{wildcards.image}.png"


def make_image_args(wildcards):
    spec = dict(warp_images()[wildcards.image]["generate"])
    args = [f"--kind {spec.pop('kind')}"]
    args += [f"--{key} {value}" for key, value in spec.items()]
    return " ".join(args)


def warp_handles(wildcards):
    return data_path(warp_images()[wildcards.image]["handles"][wildcards.handles])


def warp_options():
    """The science options of the warps stage as mlspipe warp flags."""
    w = config["warps"]
    return (
        f"--alpha {w['alpha']} --grid {w['grid']} --inverse {w['inverse']}"
        f" --interpolation {w['interpolation']} --border {w['border']} --fill '{w['fill']}'"
    )


def warp_methods_of(wildcards):
    return expand(
        "{results}/warps/{image}/{handles}/method~{method}.png",
        results=RESULTS,
        image=wildcards.image,
        handles=wildcards.handles,
        method=config["warps"]["methods"],
    )


def warp_figure_args(wildcards, input):
    return " ".join(
        f"--warped {m}={path}"
        for m, path in zip(config["warps"]["methods"], input.warped)
    )


def warp_targets():
    targets = []
    for name, spec in warp_images().items():
        for handles in spec["handles"]:
            targets += expand(
                "{results}/warps/{image}/{handles}/method~{method}.png",
                results=RESULTS,
                image=name,
                handles=handles,
                method=config["warps"]["methods"],
            )
            targets.append(f"{RESULTS}/warps/{name}/{handles}/figure.png")
    return targets


# --- RIMLS (curves) -----------------------------------------------------------------


def rimls_curve_datasets():
    names = config["rimls"]["curves"]["datasets"]
    known = curve_datasets()
    for name in names:
        if name not in known:
            raise ValueError(
                f"config rimls.curves.datasets: {name!r} is not in curves.datasets "
                f"({', '.join(known)})"
            )
    return names


def rimls_curve_args(wildcards=None):
    """The `mlspipe field --method rimls` options from config['rimls']['curves']."""
    c = config["rimls"]["curves"]
    return (
        f"--sigma {c['sigma']} --kernel {c['kernel']} --filter-scale {c['filter_scale']}"
        f" --sigma-n {c['sigma_n']} --sigma-r {c['sigma_r']} --max-refit {c['max_refit']}"
        f" --max-iters {c['max_iters']}"
    )


def rimls_imls_field(wildcards):
    """The IMLS field at the same sigma (the curves stage's `field` rule makes it)."""
    sigma = fmt(config["rimls"]["curves"]["sigma"])
    return f"{RESULTS}/curves/{wildcards.dataset}/field/sigma~{sigma}.npz"


def rimls_curve_targets():
    return [
        f"{RESULTS}/curves/{name}/figures/imls_vs_rimls.png"
        for name in rimls_curve_datasets()
    ]


# --- RIMLS (meshes) -----------------------------------------------------------------


def rimls_mesh_datasets():
    names = config["rimls"]["meshes"]["datasets"]
    known = mesh_datasets()
    for name in names:
        if name not in known:
            raise ValueError(
                f"config rimls.meshes.datasets: {name!r} is not in meshes.datasets "
                f"({', '.join(known) or 'none'})"
            )
    return names


def rimls_mesh_args(wildcards=None):
    """The `mlspipe smooth --method rimls` options from config['rimls']['meshes']."""
    c = config["rimls"]["meshes"]
    return (
        f"--kernel {c['kernel']} --filter-scale {c['filter_scale']} --sigma-n {c['sigma_n']}"
        f" --sigma-r {c['sigma_r']} --max-refit {c['max_refit']} --max-iters {c['max_iters']}"
        f" --iterations {c['passes']} --normal-filter {'on' if c['normal_filter'] else 'off'}"
    )


def rimls_mesh_label():
    c = config["rimls"]["meshes"]
    return f"rimls {c['kernel']} sigma_n {c['sigma_n']:g}"  # no comma: render --titles splits on it


def rimls_mesh_targets():
    targets = []
    for name in rimls_mesh_datasets():
        targets.append(f"{RESULTS}/meshes/{name}/rimls/smooth.{mesh_ext()}")
        if config["meshes"]["render"]["enabled"]:
            targets.append(f"{RESULTS}/meshes/{name}/figures/rimls.png")
    return targets


def mesh_view(wildcards):
    """Camera direction of the renders: the dataset's own 'view', else meshes.render.view."""
    view = mesh_datasets()[wildcards.mesh].get("view", config["meshes"]["render"]["view"])
    return ",".join(str(x) for x in view)
