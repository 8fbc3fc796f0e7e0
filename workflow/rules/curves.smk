# Curves stage (exercise 1.1, 1.2): load -> field -> figure, over datasets x sigma.


rule generate_curve:
    output:
        points=f"{RESULTS}/curves/{{dataset}}/generated.csv",
    params:
        code=CODE_VERSION,
        args=generate_args,
    log:
        f"{LOGS}/generate_curve/{{dataset}}.log",
    benchmark:
        f"{BENCH}/generate_curve/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe generate-curve {params.args} -o {output.points} 2> {log}"


rule load_points:
    input:
        points=curve_source,
    output:
        points=f"{RESULTS}/curves/{{dataset}}/points.csv",
    params:
        code=CODE_VERSION,
    log:
        f"{LOGS}/load_points/{{dataset}}.log",
    benchmark:
        f"{BENCH}/load_points/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe load-points {input.points} -o {output.points} 2> {log}"


rule field:
    input:
        points=rules.load_points.output.points,
    output:
        field=f"{RESULTS}/curves/{{dataset}}/field/sigma~{{sigma}}.npz",
    params:
        code=CODE_VERSION,
        resolution=config["curves"]["resolution"],
        margin=config["curves"]["margin"],
        cutoff=config["curves"]["cutoff"],
    threads: 2
    log:
        f"{LOGS}/field/{{dataset}}_sigma~{{sigma}}.log",
    benchmark:
        f"{BENCH}/field/{{dataset}}_sigma~{{sigma}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe --threads {threads} field {input.points} -o {output.field} --sigma {wildcards.sigma}"
        " --resolution {params.resolution} --margin {params.margin} --cutoff {params.cutoff} 2> {log}"


rule plot_field:
    input:
        field=rules.field.output.field,
        points=rules.load_points.output.points,
    output:
        figure=report(
            f"{RESULTS}/curves/{{dataset}}/figures/field_sigma~{{sigma}}.png",
            caption="../report/curve_field.rst",
            category="Curves",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "sigma": "{sigma}", "figure": "field"},
        ),
    params:
        code=CODE_VERSION,
    log:
        f"{LOGS}/plot_field/{{dataset}}_sigma~{{sigma}}.log",
    benchmark:
        f"{BENCH}/plot_field/{{dataset}}_sigma~{{sigma}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe plot-field {input.field} --points {input.points} -o {output.figure} 2> {log}"


rule plot_fields:
    input:
        fields=curve_fields,
        points=rules.load_points.output.points,
    output:
        figure=report(
            f"{RESULTS}/curves/{{dataset}}/figures/sweep.png",
            caption="../report/curve_sweep.rst",
            category="Curves",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "sigma": "all", "figure": "sigma sweep"},
        ),
    params:
        code=CODE_VERSION,
    log:
        f"{LOGS}/plot_fields/{{dataset}}.log",
    benchmark:
        f"{BENCH}/plot_fields/{{dataset}}.tsv"
    conda:
        "../envs/mlspipe.yaml"
    shell:
        "mlspipe plot-fields {input.fields} --points {input.points}"
        " --title 'IMLS field of {wildcards.dataset}: effect of sigma' -o {output.figure} 2> {log}"
