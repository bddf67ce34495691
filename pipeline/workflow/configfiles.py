"""Reading the config a run asks for: its files, then the command line's overrides.

The Snakefile (``rules/common.smk``) and ``python -m pipeline.workflow.check`` read configs the
same way:

- each file with :func:`pipeline.io.read_yaml` (no key twice, a cap on alias expansion, the
  file and line in every syntax error);
- a folder scene's relative ``path`` is taken from the folder of the file that names it (so a
  config and its photographs can move together), ``~`` is the user's home;
- the files alone are validated first, so that an error in them is blamed on them; then the
  ``--config`` overrides are merged over them and validated again, and an error that only the
  overrides bring in is blamed on ``--config``.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline import io
from pipeline.config import deep_merge
from pipeline.errors import InputFileError
from pipeline.workflow.registry import load_config

__all__ = ["read_config", "resolve_scene_paths"]


def resolve_scene_paths(data: dict, folder: Path) -> dict:
    """``data`` with each scene's ``path`` made absolute: ``~`` expanded, a relative path
    taken from ``folder``."""
    scenes = data.get("scenes") if isinstance(data, dict) else None
    if not isinstance(scenes, dict):
        return data
    out = dict(data, scenes=dict(scenes))
    for name, entry in scenes.items():
        if isinstance(entry, dict) and isinstance(entry.get("path"), str) and entry["path"].strip():
            p = Path(os.path.expanduser(entry["path"]))
            out["scenes"][name] = dict(entry, path=str(p if p.is_absolute() else Path(folder) / p))
    return out


#: what a config file's name ends with; anything else after --configfile is likely a target
CONFIG_SUFFIXES = (".yaml", ".yml", ".json")


def _not_a_target(f: Path) -> None:
    """Refuse a ``--configfile`` word that looks like one of the run's targets: Snakemake reads
    every word after ``--configfile`` as a config file, so ``--configfile my.yaml
    results/s/deliverables/sec2_3.mat`` reads the deliverable as a second config (its keys
    then come out as unknown config keys)."""
    try:
        parts = f.resolve().relative_to(Path.cwd().resolve()).parts
    except ValueError:
        parts = ()
    in_results = len(parts) >= 4 and parts[0] == "results"  # results/<scene>/<kind>/<file>: the run's own outputs
    if f.suffix.lower() not in CONFIG_SUFFIXES or in_results:
        raise InputFileError(
            f"{f}: read as a config file, since it follows --configfile; if it is a target, put the targets "
            "before --configfile, or after --: snakemake TARGET --configfile my.yaml"
            + ("" if f.suffix.lower() in CONFIG_SUFFIXES else f" (a config file ends with {', '.join(CONFIG_SUFFIXES)})")
        )


def read_config(files: list[Path], overrides: dict | None = None, *, command_line: bool = False):
    """The validated config of ``files`` (merged in order) with ``overrides`` (Snakemake's
    ``--config KEY=VALUE`` values) merged over them; ``command_line``: the files are the
    ``--configfile`` words, of which one that looks like a target is refused as one.

    Raises
    ------
    pipeline.errors.InputFileError, pipeline.errors.ConfigError
        Naming the file (and line) or ``--config`` and the key path.
    """
    raw: dict = {}
    for f in files:
        f = Path(f)
        if command_line:  # the files given with --configfile
            _not_a_target(f)
        raw = deep_merge(raw, resolve_scene_paths(io.read_yaml(f, what="YAML config"), f.resolve().parent))
    source = ", ".join(str(f) for f in files)
    if not overrides:
        return load_config(raw, source)
    cfg_files_error = None
    try:
        load_config(raw, source)
    except ValueError as err:  # the files alone are wrong: say so, whatever the overrides do
        cfg_files_error = err
    merged = deep_merge(raw, resolve_scene_paths(dict(overrides), Path.cwd()))
    if cfg_files_error is not None:
        try:
            return load_config(merged, source)  # an override may mend what the files lack
        except ValueError:
            raise cfg_files_error from None
    keys = ", ".join(sorted(overrides))
    return load_config(merged, f"--config ({keys}) over {source}")
