# Shared set-up of the workflow: config validation, sweep expansion, helpers. No rules here.
import sys
from pathlib import Path

from snakemake.utils import validate


report: "../report/workflow.rst"


validate(config, schema="../schemas/config.schema.yaml", set_default=True)

# Rules call the `mlspipe` command installed beside the Python that runs Snakemake
# (the project's .venv), even when that venv is not activated.
shell.prefix(f'set -euo pipefail; export PATH="{Path(sys.executable).parent}:$PATH"; ')

RESULTS = "results"
LOGS = f"{RESULTS}/logs"
BENCH = f"{RESULTS}/benchmarks"


wildcard_constraints:
    dataset=r"[A-Za-z0-9_.-]+",
    sigma=r"[0-9.eE+-]+",


def fmt(value):
    """Number as it appears in file names: 0.1 -> '0.1', 1e-05 -> '1e-05'."""
    return f"{float(value):g}"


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
