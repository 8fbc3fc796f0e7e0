"""The Snakemake workflow: lint, dry run, config validation and a real tiny run."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import REPO
from mlspipe.io import load_field

SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def snakemake(*args, cwd=REPO, check=True, project=REPO):
    proc = subprocess.run([*SNAKEMAKE, "--snakefile", str(project / "Snakefile"), *map(str, args)],
                          cwd=cwd, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def write_config(path: Path, cfg: dict) -> Path:
    path.write_text(yaml.safe_dump(cfg))
    return path


TINY = {"curves": {"datasets": {"sq": {"generate": {"shape": "square", "n": 40, "noise": 0.005, "seed": 1}},
                                "sn": {"generate": {"shape": "sine", "n": 30, "seed": 2}, "sigmas": [0.3]}},
                   "sigmas": [0.15, 0.3], "resolution": 24}}


def test_lint_is_clean():
    proc = snakemake("--lint")
    assert "Congratulations, your workflow is in a good condition!" in proc.stdout + proc.stderr


def test_default_config_dry_run_plans_the_curve_stage(tmp_path):
    # in an empty directory, so that nothing is up to date
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config.yaml", "--directory", tmp_path)
    out = proc.stdout + proc.stderr
    for rule in ("generate_curve", "load_points", "field", "plot_field", "plot_fields"):
        assert f"rule {rule}:" in out or f"\n{rule} " in out, rule


def test_default_config_has_three_generated_curves_at_three_sigmas():
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())["curves"]
    assert len(cfg["datasets"]) >= 3 and len(cfg["sigmas"]) >= 3
    assert all("generate" in spec for spec in cfg["datasets"].values())


def test_misspelled_key_is_an_error_naming_it(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", {"curves": {"sigmaz": [0.1]}})
    proc = snakemake("-n", "--configfile", cfg, "--directory", tmp_path, check=False)
    assert proc.returncode != 0
    assert "sigmaz" in proc.stdout + proc.stderr


def test_dataset_needs_path_or_generator(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", {"curves": {"datasets": {"a": {"sigmas": [0.1]}}}})
    proc = snakemake("-n", "--configfile", cfg, "--directory", tmp_path, check=False)
    assert proc.returncode != 0 and "exactly one of 'path' or 'generate'" in proc.stdout + proc.stderr


@pytest.mark.parametrize("cfg, needle", [
    ({"curves": {"datasets": {"my curve": {"generate": {"shape": "square", "n": 40}}}}}, "my curve"),
    ({"curves": {"sigmas": [0.1, 0.1]}}, "non-unique"),
    ({"meshes": {"datasets": {"c": {"source": "primitive:cube"}}}}, "primitive:cube"),
    ({"warps": {"fill": "notacolour"}}, "config warps.fill: fill: 'notacolour' is not a colour"),
])
def test_config_values_that_would_fail_late_are_errors_up_front(tmp_path, cfg, needle):
    """A name that cannot be a file name, a repeated sweep value, an unknown primitive or
    fill colour stop the dry run with a message naming them, before any job."""
    path = write_config(tmp_path / "c.yaml", cfg)
    proc = snakemake("-n", "--configfile", path, "--directory", tmp_path, check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0 and needle in out, out[-2000:]
    assert "MissingInputException" not in out


def test_mesh_sigmas_with_an_exponent_or_many_digits_are_planned_as_given(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", {"meshes": {"datasets": {"s": {"source": "primitive:sphere"}},
                                                        "sigmas": [2e-5, 1.23456789], "iterations": [1],
                                                        "auto": False}})
    out = snakemake("-n", "--configfile", cfg, "--directory", tmp_path).stdout
    assert "sigma~2e-05_iters~1" in out and "sigma~1.23456789_iters~1" in out


def test_exercise_config_dry_run(shared_data):
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config" / "exercise.yaml",
                     "--config", f"shared_data={shared_data}")
    assert "curve_data3" in proc.stdout + proc.stderr


@pytest.mark.slow
def test_tiny_run_in_a_temporary_directory(tmp_path):
    cfg = write_config(tmp_path / "tiny.yaml", TINY)
    snakemake("--cores", "2", "--configfile", cfg, "--directory", tmp_path)
    res = tmp_path / "results" / "curves"
    figures = sorted(p.relative_to(res).as_posix() for p in res.glob("*/figures/*.png"))
    assert figures == ["sn/figures/field_sigma~0.3.png", "sn/figures/sweep.png",
                       "sq/figures/field_sigma~0.15.png", "sq/figures/field_sigma~0.3.png",
                       "sq/figures/sweep.png"]
    field = load_field(res / "sq" / "field" / "sigma~0.15.npz")
    assert field["x"].size == 24 and float(field["sigma"]) == 0.15 and np.isfinite(field["f"]).all()
    # logs and per-rule benchmarks were written
    assert (tmp_path / "results" / "logs" / "field" / "sq_sigma~0.15.log").exists()
    assert (tmp_path / "results" / "benchmarks" / "field" / "sq_sigma~0.15.tsv").exists()
    # a second run has nothing to do
    again = snakemake("--cores", "2", "--configfile", cfg, "--directory", tmp_path, "-n")
    assert "Nothing to be done" in again.stdout + again.stderr


def test_a_change_of_mlspipe_code_remakes_results(tmp_path):
    """Results of an older mlspipe are remade, not kept: the rules carry a hash of the
    package's sources as a parameter. A copy of the project (whose Snakefile imports its
    own mlspipe/) makes one file, then has one source file edited."""
    project = tmp_path / "project"
    shutil.copytree(REPO, project, ignore=shutil.ignore_patterns(".*", "__pycache__", "*.egg-info", "results"))
    cfg = write_config(tmp_path / "tiny.yaml", TINY)
    args = ("--cores", "1", "--configfile", cfg, "--directory", tmp_path / "work", "results/curves/sq/points.csv")
    snakemake(*args, project=project)
    again = snakemake(*args, "-n", project=project)
    assert "Nothing to be done" in again.stdout + again.stderr
    with open(project / "mlspipe" / "kernels" / "imls.py", "a") as f:
        f.write("\n# an edit\n")
    changed = snakemake(*args, "-n", project=project)
    out = changed.stdout + changed.stderr
    assert "Nothing to be done" not in out and "Params have changed" in out, out


# --- meshes stage ---------------------------------------------------------------------------

TINY_MESH = {"curves": {"datasets": {"sq": {"generate": {"shape": "square", "n": 40, "seed": 1}}}, "sigmas": [0.3],
                        "resolution": 16},
             "meshes": {"datasets": {"ball": {"source": "primitive:sphere", "resolution": 12, "noise": 0.01,
                                              "seed": 3}},
                        "sigmas": [2.0], "iterations": [2], "auto": True, "format": "off",
                        "render": {"enabled": False},
                        "compare": {"filters": ["laplacian"]}},
             "rimls": {"meshes": {"datasets": ["ball"]}}}


def test_default_config_plans_the_mesh_stage(tmp_path):
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config.yaml", "--directory", tmp_path)
    out = proc.stdout + proc.stderr
    for target in ("results/meshes/bunny/smooth/sigma~auto_iters~auto.ply",
                   "results/meshes/bunny/smooth/sigma~2.5_iters~5.ply",
                   "results/meshes/sphere/figures/smooth_sigma~1.5_iters~5.png",
                   "results/meshes/bunny/tables/compare.csv", "results/meshes/bunny/figures/compare.png"):
        assert target in out, target


def test_exercise_config_writes_smoothed_off_files(shared_data, tmp_path):
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config" / "exercise.yaml",
                     "--config", f"shared_data={shared_data}", "--directory", tmp_path)
    out = proc.stdout + proc.stderr
    assert "results/meshes/ex_bunny/smooth/sigma~2_iters~3.off" in out
    assert "results/meshes/ex_cat/smooth/sigma~1_iters~3.off" in out


@pytest.mark.slow
def test_tiny_mesh_run(tmp_path):
    cfg = write_config(tmp_path / "tiny.yaml", TINY_MESH)
    snakemake("--cores", "2", "--configfile", cfg, "--directory", tmp_path)
    res = tmp_path / "results" / "meshes" / "ball"
    assert sorted(p.name for p in (res / "smooth").glob("*.off")) == ["sigma~2_iters~2.off",
                                                                      "sigma~auto_iters~auto.off"]
    import csv

    rows = list(csv.DictReader(open(res / "tables" / "compare.csv")))
    assert [r["method"] for r in rows][:2] == ["input (noisy)", "meshlab laplacian"]
    # IMLS sweep point, IMLS auto, and the RIMLS stage's row
    assert len(rows) == 5 and rows[-1]["method"].startswith("rimls") and (res / "figures" / "compare.png").exists()
    assert (res / "rimls" / "smooth.off").exists() and (res / "rimls" / "smooth.json").exists()
    assert (tmp_path / "results" / "logs" / "smooth_mesh" / "ball_sigma~2_iters~2.log").exists()


def test_rimls_mesh_stage_is_planned_for_the_box(tmp_path):
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config.yaml", "--directory", tmp_path)
    out = proc.stdout + proc.stderr
    assert "results/meshes/box/rimls/smooth.ply" in out and "results/meshes/box/figures/rimls.png" in out


def test_rimls_meshes_must_name_known_meshes(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", {"rimls": {"meshes": {"datasets": ["nope"]}}})
    proc = snakemake("-n", "--configfile", cfg, "--directory", tmp_path, check=False)
    assert proc.returncode != 0 and "'nope' is not in meshes.datasets" in proc.stdout + proc.stderr


def test_exercise_config_runs_rimls_on_fandisk_against_its_clean_file(shared_data):
    proc = snakemake("-n", "--cores", "1", "--configfile", REPO / "config" / "exercise.yaml",
                     "--config", f"shared_data={shared_data}")
    out = proc.stdout + proc.stderr
    assert "results/meshes/fandisk/source.off" in out and "results/meshes/fandisk/rimls/smooth.off" in out
