# Meshes stage (exercise 1.3, 1.4): source -> (noise) -> smooth over sigma x iterations
# -> renders, reference checks against PyMeshLab, tables.


rule get_mesh:
    input:
        source=mesh_source_input,
    output:
        mesh=f"{RESULTS}/meshes/{{mesh}}/clean.{mesh_ext()}",
    params:
        code=CODE_VERSION,
        source=mesh_source,
        resolution=lambda wc: mesh_datasets()[wc.mesh].get("resolution", 40),
    log:
        f"{LOGS}/get_mesh/{{mesh}}.log",
    benchmark:
        f"{BENCH}/get_mesh/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe get-mesh '{params.source}' --resolution {params.resolution} -o {output.mesh} 2> {log}"


rule get_mesh_source:
    # only for datasets with a 'clean' file: their source is the noisy input itself
    input:
        source=mesh_noisy_source_input,
    output:
        mesh=f"{RESULTS}/meshes/{{mesh}}/source.{mesh_ext()}",
    params:
        code=CODE_VERSION,
        source=mesh_noisy_source,
    log:
        f"{LOGS}/get_mesh_source/{{mesh}}.log",
    benchmark:
        f"{BENCH}/get_mesh_source/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe get-mesh '{params.source}' -o {output.mesh} 2> {log}"


rule add_mesh_noise:
    input:
        mesh=mesh_noise_input,
    output:
        mesh=f"{RESULTS}/meshes/{{mesh}}/input.{mesh_ext()}",
    params:
        code=CODE_VERSION,
        level=mesh_noise,
        seed=lambda wc: mesh_datasets()[wc.mesh].get("seed", 0),
    log:
        f"{LOGS}/add_mesh_noise/{{mesh}}.log",
    benchmark:
        f"{BENCH}/add_mesh_noise/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe add-noise {input.mesh} --level {params.level} --seed {params.seed} -o {output.mesh} 2> {log}"


rule smooth_mesh:
    input:
        mesh=rules.add_mesh_noise.output.mesh,
    output:
        mesh=f"{RESULTS}/meshes/{{mesh}}/smooth/sigma~{{msigma}}_iters~{{miters}}.{mesh_ext()}",
        info=f"{RESULTS}/meshes/{{mesh}}/smooth/sigma~{{msigma}}_iters~{{miters}}.json",
    params:
        code=CODE_VERSION,
        args=smooth_args,
        # the method this job runs (auto resolved per sweep point, as the CLI does), so that
        # changing meshes.method reruns only the jobs whose method changes
        method=lambda wc: smooth_method(wc.msigma),
        cutoff=config["meshes"]["cutoff"],
    threads: 2
    log:
        f"{LOGS}/smooth_mesh/{{mesh}}_sigma~{{msigma}}_iters~{{miters}}.log",
    benchmark:
        f"{BENCH}/smooth_mesh/{{mesh}}_sigma~{{msigma}}_iters~{{miters}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe --threads {threads} smooth {input.mesh} -o {output.mesh} {params.args}"
        " --method {params.method} --cutoff {params.cutoff} --info {output.info} 2> {log}"


rule render_smoothing:
    input:
        noisy=rules.add_mesh_noise.output.mesh,
        smoothed=rules.smooth_mesh.output.mesh,
        clean=rules.get_mesh.output.mesh,
    output:
        figure=report(
            f"{RESULTS}/meshes/{{mesh}}/figures/smooth_sigma~{{msigma}}_iters~{{miters}}.png",
            caption="../report/mesh_smooth.rst",
            category="Meshes",
            subcategory="{mesh}",
            labels={
                "mesh": "{mesh}",
                "sigma": "{msigma}",
                "iterations": "{miters}",
                "figure": "render",
            },
        ),
    params:
        code=CODE_VERSION,
        # against the clean mesh where noise was added, else the displacement from the input
        error=lambda wc, input: (
            f"--error-of {input.clean} --error-kind surface --error-label 'distance to clean / diagonal'"
            if mesh_has_truth(wc)
            else f"--error-of {input.noisy} --error-kind vertex --error-label 'displacement / diagonal'"
        ),
        size=config["meshes"]["render"]["size"],
        view=mesh_view,
        method=lambda wc: smooth_method(wc.msigma),  # for the caption
    log:
        f"{LOGS}/render_smoothing/{{mesh}}_sigma~{{msigma}}_iters~{{miters}}.log",
    benchmark:
        f"{BENCH}/render_smoothing/{{mesh}}_sigma~{{msigma}}_iters~{{miters}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe render {input.noisy} {input.smoothed} {params.error} --size {params.size} --view={params.view}"
        " --titles 'input,smoothed (sigma {wildcards.msigma}; {wildcards.miters} iterations)'"
        " --title '{wildcards.mesh}' -o {output.figure} 2> {log}"


rule compare_meshes:
    input:
        noisy=rules.add_mesh_noise.output.mesh,
        clean=rules.get_mesh.output.mesh,
        results=mesh_results,
    output:
        table=f"{RESULTS}/meshes/{{mesh}}/tables/compare.csv",
        json=f"{RESULTS}/meshes/{{mesh}}/tables/compare.json",
        chart=report(
            f"{RESULTS}/meshes/{{mesh}}/figures/compare.png",
            caption="../report/mesh_compare.rst",
            category="Meshes",
            subcategory="{mesh}",
            labels={"mesh": "{mesh}", "sigma": "all", "iterations": "all", "figure": "comparison"},
        ),
    params:
        code=CODE_VERSION,
        args=compare_args,
        filters=",".join(config["meshes"]["compare"]["filters"]),
        filter_scale=config["meshes"]["compare"]["filter_scale"],
    log:
        f"{LOGS}/compare_meshes/{{mesh}}.log",
    benchmark:
        f"{BENCH}/compare_meshes/{{mesh}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe compare {input.noisy} {params.args} --meshlab '{params.filters}'"
        " --filter-scale {params.filter_scale} -o {output.table} --json {output.json}"
        " --chart {output.chart} --title '{wildcards.mesh}' 2> {log}"
