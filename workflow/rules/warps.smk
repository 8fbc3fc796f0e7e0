# Warps stage (exercise part 2): MLS image deformation over images x handle sets x methods.


rule make_image:
    output:
        image=f"{RESULTS}/warps/images/{{image}}.png",
    params:
        code=CODE_VERSION,
        args=make_image_args,
    log:
        f"{LOGS}/make_image/{{image}}.log",
    benchmark:
        f"{BENCH}/make_image/{{image}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe make-image {params.args} -o {output.image} 2> {log}"


rule warp:
    input:
        image=warp_image_source,
        handles=warp_handles,
    output:
        image=report(
            f"{RESULTS}/warps/{{image}}/{{handles}}/method~{{method}}.png",
            caption="../report/warp.rst",
            category="Warps",
            subcategory="{image}",
            labels={"image": "{image}", "handles": "{handles}", "method": "{method}"},
        ),
    params:
        code=CODE_VERSION,
        options=warp_options(),
    threads: 2
    log:
        f"{LOGS}/warp/{{image}}_{{handles}}_method~{{method}}.log",
    benchmark:
        f"{BENCH}/warp/{{image}}_{{handles}}_method~{{method}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe --threads {threads} warp {input.image} --handles {input.handles}"
        " --method {wildcards.method} {params.options} -o {output.image} 2> {log}"


rule warp_figure:
    input:
        image=warp_image_source,
        handles=warp_handles,
        warped=warp_methods_of,
    output:
        figure=report(
            f"{RESULTS}/warps/{{image}}/{{handles}}/figure.png",
            caption="../report/warp_figure.rst",
            category="Warps",
            subcategory="{image}",
            labels={"image": "{image}", "handles": "{handles}", "method": "all"},
        ),
    params:
        code=CODE_VERSION,
        warped=warp_figure_args,
        options=warp_options(),
    log:
        f"{LOGS}/warp_figure/{{image}}_{{handles}}.log",
    benchmark:
        f"{BENCH}/warp_figure/{{image}}_{{handles}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe warp-figure {input.image} --handles {input.handles} {params.warped}"
        " {params.options} -o {output.figure} 2> {log}"
