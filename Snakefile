# mlspipe workflow: entry point only. Rules live in workflow/rules/, one file per stage.
# Run with the defaults:     snakemake --cores 2
# Another experiment:        snakemake --cores 2 --configfile config/exercise.yaml
# (a --configfile replaces config.yaml; --config key=value overrides single keys)
from snakemake.utils import min_version

min_version("9.0")


if not workflow.overwrite_configfiles:

    configfile: "config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/curves.smk"
include: "workflow/rules/meshes.smk"
include: "workflow/rules/warps.smk"
include: "workflow/rules/rimls.smk"


rule all:
    default_target: True
    input:
        curve_targets(),
        mesh_targets(),
        warp_targets(),
        rimls_curve_targets(),
        rimls_mesh_targets(),
