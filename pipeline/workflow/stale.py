"""After a run with a failed job: remove what later stages built from that job's earlier outputs.

A stage that refuses its inputs leaves none of its own outputs (:func:`pipeline.workflow.job.execute`),
but the stages that read them kept theirs from an earlier run that succeeded: a summary table,
a world map or a ``.mat`` that no longer follows from the scene's files, until the next run that
succeeds rebuilds them. Snakemake's ``onerror`` hook calls :func:`remove_stale_outputs`, which
removes them, so that nothing on disk reads as a result of inputs the pipeline has refused.

A job refused its inputs in this run where its log was written since the run started and ends
with the ``ERROR <stage>: ...`` line the entry point writes for a refusal. A job that was
interrupted, killed (out of memory, a cluster's time limit) or crashed says nothing against its
inputs, and the outputs built from it are kept. Only files older than the run's start are
removed: none of them was built in this run.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["failed_jobs", "remove_stale_outputs"]


def failed_jobs(plan, started: float) -> list[tuple[str, str]]:
    """``(stage, scene)`` of the jobs of ``plan`` that refused their inputs in the run started
    at ``started`` (seconds since the epoch), in the working directory."""
    failed = []
    for stage, scene in plan.readers:
        log = Path(plan.stages[stage].log.format(scene=scene))
        try:
            if log.stat().st_mtime < started:
                continue
            lines = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except OSError:
            continue
        if lines and lines[-1].startswith(f"ERROR {stage}: "):
            failed.append((stage, scene))
    return sorted(failed)


def remove_stale_outputs(plan, started: float) -> list[str]:
    """Remove the outputs, older than ``started``, of every job built from the outputs of a job
    that refused its inputs; the paths removed."""
    removed = []
    for stage, scene in failed_jobs(plan, started):
        for later, later_scene in plan.downstream(stage, scene):
            for p in plan.job_outputs(later, later_scene):
                path = Path(p)
                try:
                    if path.is_file() and path.stat().st_mtime < started:
                        path.unlink()
                        removed.append(p)
                except OSError:
                    continue
    return removed
