# RIMLS stage, curves (exercise 1.5, issue 4): robust field of each configured data set
# and a side-by-side IMLS | RIMLS figure at the same sigma.


rule rimls_field:
    input:
        points=rules.load_points.output.points,
    output:
        field=f"{RESULTS}/curves/{{dataset}}/rimls/field.npz",
    params:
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
    log:
        f"{LOGS}/rimls_compare_figure/{{dataset}}.log",
    benchmark:
        f"{BENCH}/rimls_compare_figure/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe plot-fields {input.imls} {input.rimls} --points {input.points}"
        " --title 'IMLS (left) and RIMLS (right) of {wildcards.dataset}' -o {output.figure} 2> {log}"
