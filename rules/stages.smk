# One rule per declared stage (pipeline/stages/*.py: STAGE = Stage(...)), or one per group of its
# scenes whose outputs differ (a calibration-only folder has no extrinsics). Every rule runs the
# same entry point with the job the plan made: the stage's sections for the scene, its files.


def _report(patterns, out):
    if out.caption is None:
        return patterns if out.many else patterns[0]
    caption = f"../report/{out.caption}"
    wrapped = [report(p, caption=caption, category="{scene}", subcategory=out.section) for p in patterns]
    return wrapped if out.many else wrapped[0]


def _inputs(stage, name):
    def files(wildcards):
        return PLAN.inputs(stage, wildcards.scene)[name]

    return files


def _job(stage):
    def job(wildcards):
        return PLAN.job(stage, wildcards.scene)

    return job


def _mem_mb(stage):
    def mem_mb(wildcards):
        return PLAN.mem_mb(stage, wildcards.scene)

    return mem_mb


for _stage in PLAN.stages.values():
    for _group in PLAN.rule_groups(_stage):

        rule:
            name:
                _group.rule
            input:
                **{name: _inputs(_stage, name) for name in _stage.inputs},
                code=PLAN.code(_stage),
            output:
                **{name: _report(ps, _stage.outputs[name]) for name, ps in _group.outputs.items()},
            params:
                job=_job(_stage),
            wildcard_constraints:
                scene=one_of(_group.scenes),
            log:
                f"logs/{{scene}}/{_stage.name}.log",
            resources:
                mem_mb=_mem_mb(_stage),
            shell:
                "{PY:q} -m pipeline.workflow.run {params.job:q} 2> {log:q}"
