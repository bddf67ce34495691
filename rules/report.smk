# The run's summary: metric tables for the report, and one Rerun blueprint per scene.


def scene_metrics(wildcards):
    return [t for t in scene_targets(wildcards.scene) if "/metrics/" in t and t.endswith(".json")]


def scene_stages(wildcards):
    return ",".join(Path(t).stem for t in scene_targets(wildcards.scene) if t.endswith(".rrd"))


rule metrics_table:
    input:
        metrics=scene_metrics,
        code=code("stages/summary.py"),
    output:
        table=report("results/{scene}/metrics/summary.tsv", caption="../report/metrics.rst", category="{scene}", subcategory="metrics"),
    log:
        "logs/{scene}/metrics_table.log",
    resources:
        mem_mb=200,
    shell:
        "{PY:q} -m pipeline.stages.summary --scene {wildcards.scene} --params '{{}}' --out {output.table} {input.metrics} 2> {log}"


rule blueprint:
    input:
        code=code("stages/summary.py"),
    output:
        rbl="results/{scene}/recordings/blueprint.rbl",
    params:
        stages=scene_stages,
    log:
        "logs/{scene}/blueprint.log",
    resources:
        mem_mb=200,
    shell:
        "{PY:q} -m pipeline.stages.summary --scene {wildcards.scene} --params '{{}}' --blueprint {output.rbl}"
        " --stages {params.stages:q} 2> {log}"
