# Helpers shared by the rules: the validated config and the plan of the run.
import shlex
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

BASE = Path(workflow.basedir)
sys.path.insert(0, str(BASE))

from pipeline.errors import ConfigError, InputFileError
from pipeline.io import read_yaml
from pipeline.workflow.plan import Plan
from pipeline.workflow.registry import load_config

# Stages run with the interpreter running Snakemake (so with the same installed packages, as
# $FLOORE_PYTHON) and import the `pipeline` package beside this Snakefile, whatever copy of it is
# installed, so that the code a rule depends on (its `code` inputs) is the code it runs. Neither
# path is part of a rule's tracked inputs or params, so a moved project reruns nothing.
# (Snakemake formats the prefix, hence the doubled braces; its default is `set -euo pipefail; `.)
shell.prefix(
    f"set -euo pipefail; export FLOORE_PYTHON={shlex.quote(sys.executable)}; "
    f"export PYTHONPATH={shlex.quote(str(BASE))}${{{{PYTHONPATH:+:$PYTHONPATH}}}}; "
)


def _deep_update(base, extra):
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
    return base


def _load():
    # With --configfile, the config is exactly those files (so their scenes replace the
    # defaults); otherwise config.yaml beside this Snakefile, with any --config overrides.
    if workflow.overwrite_configfiles:
        source = ", ".join(str(f) for f in workflow.overwrite_configfiles)
        raw = dict(config)
    else:
        default = BASE / "config.yaml"
        source = str(default)
        raw = _deep_update(read_yaml(default), dict(config))
    try:
        return load_config(raw, source)
    except (ConfigError, InputFileError) as err:
        raise WorkflowError(str(err)) from None


CFG = _load()
PLAN = Plan(CFG, BASE)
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
