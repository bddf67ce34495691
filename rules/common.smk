# Helpers shared by the rules: the validated config and the plan of the run.
import shlex
import sys
import time
from pathlib import Path

from snakemake.exceptions import WorkflowError

BASE = Path(workflow.basedir)
sys.path.insert(0, str(BASE))

from pipeline.errors import ConfigError, FolderBusyError, InputFileError
from pipeline.workflow.configfiles import read_config
from pipeline.workflow.ending import freeze_at_exit
from pipeline.workflow.lock import hold_folder
from pipeline.workflow.plan import Plan

# Stages run with the interpreter running Snakemake (so with the same installed packages, as
# $FLOORE_PYTHON) and import the `pipeline` package beside this Snakefile, whatever copy of it is
# installed, so that the code a rule depends on (its `code` inputs) is the code it runs. Neither
# path is part of a rule's tracked inputs or params, so a moved project reruns nothing.
# (Snakemake formats the prefix, hence the doubled braces; its default is `set -euo pipefail; `.)
shell.prefix(
    f"set -euo pipefail; export FLOORE_PYTHON={shlex.quote(sys.executable)}; "
    f"export PYTHONPATH={shlex.quote(str(BASE))}${{{{PYTHONPATH:+:$PYTHONPATH}}}}; "
)


def _load():
    # With --configfile, the config is exactly those files (so their scenes replace the
    # defaults); otherwise config.yaml beside this Snakefile. Both re-read here with the
    # pipeline's own reader (file and line in errors, no key twice), then any --config overrides.
    files = [Path(f) for f in workflow.overwrite_configfiles] or [BASE / "config.yaml"]
    try:
        return read_config(files, dict(workflow.config_settings.config), command_line=bool(workflow.overwrite_configfiles))
    except (ConfigError, InputFileError) as err:
        raise WorkflowError(str(err)) from None


RUN_STARTED = time.time()  # the outputs of jobs built before it, from a job that now fails, are stale
CFG = _load()
PLAN = Plan(CFG, BASE)
# however the run ends (a no-op, a dry run, a failure), the process then exits without a last
# garbage collection of Snakemake's objects (pipeline/workflow/ending.py)
freeze_at_exit()


onstart:
    # Snakemake's own lock can be taken by two runs started in the same second; this one is an
    # exclusive flock, held until this process ends (not taken by a dry run)
    try:
        hold_folder(Path.cwd())
    except FolderBusyError as err:
        raise WorkflowError(str(err)) from None
    # a local run's jobs start in children of one process that has imported the packages they
    # use (pipeline/workflow/warm.py; FLOORE_WARM=0 turns it off); while it imports, on one
    # core, the jobs on the run's other cores start in their own processes
    if workflow.local_exec:
        from pipeline.workflow.warm import idle_cores, start_server

        WARM.append(
            start_server(str(BASE), "logs/warm_start.log", PLAN.imported_packages(), own_slots=idle_cores(workflow.cores))
        )


WARM = []  # the warm-start server of this run, once it is started


def end_run():
    # the run is over: stop the warm-start server, and let this process exit now rather than
    # after the scheduler's last timer (pipeline/workflow/ending.py)
    if WARM:
        from pipeline.workflow.warm import stop_server

        stop_server(WARM.pop())
    from pipeline.workflow.ending import cancel_schedule_timers

    cancel_schedule_timers()


onsuccess:
    end_run()


onerror:
    end_run()
    # what later stages built from a failed job's earlier outputs no longer follows from the
    # scene's files: removed, so that it is not read as a result (pipeline/workflow/stale.py)
    from pipeline.workflow.stale import remove_stale_outputs

    _stale = remove_stale_outputs(PLAN, RUN_STARTED)
    if _stale:
        _shown = ", ".join(_stale[:8]) + (f" and {len(_stale) - 8} more" if len(_stale) > 8 else "")
        print(
            f"removed {len(_stale)} output(s) that later stages had built from the failed job's earlier outputs "
            f"(the next run that succeeds rebuilds them): {_shown}",
            file=sys.stderr,
        )

NONE_MATCHES = "(?!x)x"


def one_of(names):
    """A wildcard constraint matching exactly these scene names (or nothing)."""
    return "|".join(sorted(names)) or NONE_MATCHES



# The pieces of the derived rules of rules/stages.smk. Report entries, and input, job and memory
# functions of the scene wildcard, all answered by the plan.


def _report(patterns, out):
    if out.caption is None:
        return patterns if out.many else patterns[0]
    caption = f"../report/{out.caption}"
    wrapped = [report(p, caption=caption, category="{scene}", subcategory=out.section) for p in patterns]
    return wrapped if out.many else wrapped[0]


def _inputs(stage, name):
    def files(wildcards):
        try:
            return PLAN.inputs(stage, wildcards.scene)[name]
        except InputFileError as err:  # a folder scene's missing files, all at once
            raise WorkflowError(str(err)) from None

    return files


def _job(stage):
    def job(wildcards):
        return PLAN.job(stage, wildcards.scene)

    return job


def _mem_mb(stage):
    def mem_mb(wildcards):
        return PLAN.mem_mb(stage, wildcards.scene)

    return mem_mb


def _priority(stage):
    def priority(wildcards):
        return PLAN.priority(stage, wildcards.scene)

    return priority
