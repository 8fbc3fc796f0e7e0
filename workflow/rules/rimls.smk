# RIMLS stage, curves (exercise 1.5, issue 4): robust field of each configured data set
# and a side-by-side IMLS | RIMLS figure at the same sigma.


rule rimls_field:
    input:
        points=rules.load_points.output.points,
    output:
        field=f"{RESULTS}/curves/{{dataset}}/rimls/field.npz",
    params:
        code=CODE_VERSION,
        args=rimls_curve_args,
        resolution=config["curves"]["resolution"],
        margin=config["curves"]["margin"],
        cutoff=config["curves"]["cutoff"],
    threads: 2
    log:
        f"{LOGS}/rimls_field/{{dataset}}.log",
    benchmark:
        f"{BENCH}/rimls_field/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe --threads {threads} field {input.points} -o {output.field} --method rimls {params.args}"
        " --resolution {params.resolution} --margin {params.margin} --cutoff {params.cutoff} 2> {log}"


rule rimls_compare_figure:
    input:
        imls=rimls_imls_field,
        rimls=rules.rimls_field.output.field,
        points=rules.load_points.output.points,
    output:
        figure=report(
            f"{RESULTS}/curves/{{dataset}}/figures/imls_vs_rimls.png",
            caption="../report/rimls_curve.rst",
            category="RIMLS",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "figure": "IMLS | RIMLS"},
        ),
    params:
        code=CODE_VERSION,
    log:
        f"{LOGS}/rimls_compare_figure/{{dataset}}.log",
    benchmark:
        f"{BENCH}/rimls_compare_figure/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe plot-fields {input.imls} {input.rimls} --points {input.points}"
        " --title 'IMLS (left) and RIMLS (right) of {wildcards.dataset}' -o {output.figure} 2> {log}"


# RIMLS stage, meshes: feature-preserving smoothing of the configured meshes, a render,
# and a row in the meshes stage's comparison table (compare_meshes).


rule rimls_smooth_mesh:
    input:
        mesh=rules.add_mesh_noise.output.mesh,
    output:
        mesh=f"{RESULTS}/meshes/{{mesh}}/rimls/smooth.{mesh_ext()}",
        info=f"{RESULTS}/meshes/{{mesh}}/rimls/smooth.json",
    params:
        code=CODE_VERSION,
        args=rimls_mesh_args,
        cutoff=config["meshes"]["cutoff"],
    threads: 2
    log:
        f"{LOGS}/rimls_smooth_mesh/{{mesh}}.log",
    benchmark:
        f"{BENCH}/rimls_smooth_mesh/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe --threads {threads} smooth {input.mesh} -o {output.mesh} --method rimls {params.args}"
        " --cutoff {params.cutoff} --info {output.info} 2> {log}"


rule render_rimls_smoothing:
    input:
        noisy=rules.add_mesh_noise.output.mesh,
        smoothed=rules.rimls_smooth_mesh.output.mesh,
        clean=rules.get_mesh.output.mesh,
    output:
        figure=report(
            f"{RESULTS}/meshes/{{mesh}}/figures/rimls.png",
            caption="../report/mesh_rimls.rst",
            category="RIMLS",
            subcategory="{mesh}",
            labels={"mesh": "{mesh}", "figure": "render"},
        ),
    params:
        code=CODE_VERSION,
        error=lambda wc, input: (
            f"--error-of {input.clean} --error-kind surface --error-label 'distance to clean / diagonal'"
            if mesh_has_truth(wc)
            else f"--error-of {input.noisy} --error-kind vertex --error-label 'displacement / diagonal'"
        ),
        size=config["meshes"]["render"]["size"],
        view=mesh_view,
        label=rimls_mesh_label(),
    log:
        f"{LOGS}/render_rimls_smoothing/{{mesh}}.log",
    benchmark:
        f"{BENCH}/render_rimls_smoothing/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe render {input.noisy} {input.smoothed} {params.error} --size {params.size} --view={params.view}"
        " --titles 'input,{params.label}' --title '{wildcards.mesh}: RIMLS' -o {output.figure} 2> {log}"
