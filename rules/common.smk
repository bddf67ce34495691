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

#: the interpreter running Snakemake, so stages run with the same installed packages
PY = sys.executable

# Stages import the `pipeline` package beside this Snakefile, whatever copy of it is installed,
# so that the code a rule depends on (its `code` inputs) is the code it runs. (Snakemake formats
# the prefix, hence the doubled braces; the default prefix is `set -euo pipefail; `.)
shell.prefix(f"set -euo pipefail; export PYTHONPATH={shlex.quote(str(BASE))}${{{{PYTHONPATH:+:$PYTHONPATH}}}}; ")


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


wildcard_constraints:
    scene=one_of(CFG.scenes),
