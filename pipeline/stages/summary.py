"""Stages: the run's summary of a scene: every metric as one table row (for Snakemake's
report), and the scene's default Rerun blueprint (one tab per stage)."""

from __future__ import annotations

import json

from pipeline.workflow.declare import Memory, Stage, Work, inputs_from, metrics, recording

ALL_KINDS = ("floore", "worksheet", "calibration", "panorama")


def _metrics_files(ctx) -> list[str]:
    return ctx.plan.scene_targets(ctx.name, folder="metrics", suffix=".json")


STAGES = (
    Stage(
        name="metrics_table",
        run="pipeline.stages.summary:run_table",
        kinds=ALL_KINDS,
        summary=True,
        inputs={"metrics": inputs_from(_metrics_files)},
        outputs={"table": metrics("summary.tsv", caption="metrics.rst", section="metrics")},
        memory=Memory(300),
        work=Work(0.05),
    ),
    Stage(
        name="blueprint",
        run="pipeline.stages.summary:run_blueprint",
        kinds=ALL_KINDS,
        summary=True,
        outputs={"rbl": recording("blueprint.rbl")},
        params=lambda ctx: {"stages": ctx.plan.recorded_stages(ctx.name)},
        memory=Memory(300),
        work=Work(0.05),
    ),
)


def flatten(prefix: str, value, rows: list) -> None:
    """``(key path, value)`` rows; short numeric lists stay one value, matrices become JSON."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, rows)
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, v in enumerate(value):
            flatten(f"{prefix}[{i}]", v, rows)
    else:
        rows.append((prefix, json.dumps(value) if isinstance(value, list) else value))


def run_table(job) -> None:
    from pipeline import io

    lines = ["stage\tmetric\tvalue"]
    for path in job.inputs.metrics:
        rows: list = []
        flatten("", io.read_json(path), rows)
        lines += [f"{path.stem}\t{k}\t{v}" for k, v in rows]
    io.write_text(job.outputs.table, "\n".join(lines) + "\n")


def run_blueprint(job) -> None:
    from pipeline import record

    record.save_run_blueprint(job.outputs.rbl, job.params["stages"])
