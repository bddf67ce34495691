# One rule per declared stage (pipeline/stages/*.py: STAGE = Stage(...)), or one per group of its
# scenes whose outputs differ (a calibration-only folder has no extrinsics). Every rule runs the
# same entry point with the job the plan made: the stage's sections for the scene, its files.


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
                _stage.log,
            resources:
                mem_mb=_mem_mb(_stage),
            priority: _priority(_stage)
            conda:
                "../envs/pipeline.yaml"
            # a failed job also shows its ERROR line (or, without one, its log's end) where
            # Snakemake reports the failure, not only in its log
            shell:
                '"$FLOORE_PYTHON" -m pipeline.workflow.run {params.job:q} 2> {log:q} '
                '|| {{ status=$?; grep "^ERROR " {log:q} >&2 || tail -n 5 {log:q} >&2; exit $status; }}'
