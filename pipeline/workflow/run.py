"""The one entry point every rule runs: ``python -m pipeline.workflow.run JOB``.

``JOB`` is the canonical JSON the plan made for one stage and one scene
(:meth:`pipeline.workflow.plan.Plan.job`), or ``@file`` holding it. The job runs in a child of
the run's warm-start server where a local run has one (:mod:`pipeline.workflow.warm`), else in
this process (:func:`pipeline.workflow.job.run_here`: validate the stage's sections, call its
``run``, one ``ERROR`` line and no outputs on failure).

Every job starts this module in a new interpreter, and most of them only hand their job to the
server: so it imports nothing at the top but :mod:`sys`, and :mod:`pipeline.workflow.job` (with
:mod:`logging`, :mod:`dataclasses`, :mod:`pathlib`) only for a job it runs itself.
"""

from __future__ import annotations

import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> None:
    """Run the job ``argv`` (one word: the job JSON, or ``@file`` holding it) in a warm-start
    server's child where a local run has one (:mod:`pipeline.workflow.warm`), else here."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: python -m pipeline.workflow.run JOB_JSON  (or @file holding it)")
    from pipeline.workflow.warm import run_warm

    status = run_warm(argv)
    if status is not None:
        sys.exit(status)
    from pipeline.workflow.job import run_here

    run_here(argv)


if __name__ == "__main__":
    main()
    from pipeline.workflow.ending import exit_now

    exit_now(0)  # without tearing down the packages the job imported (0.2 s)
