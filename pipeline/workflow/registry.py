"""The registry: every stage declared in :mod:`pipeline.stages`, the config model made of their
sections, and the validation of a whole config.

Only the Snakefile (and tools that plan a run) import this module; a running stage never does,
so a job's code inputs are its own stage's import closure and not every stage's.
"""

from __future__ import annotations

import difflib
import importlib
import pkgutil
from functools import cache

from pipeline.config import build_config_model, validate_config
from pipeline.errors import ConfigError
from pipeline.workflow.declare import Stage

__all__ = ["config_model", "load_config", "sections", "selectable_stages", "stages"]


@cache
def stages() -> dict[str, Stage]:
    """Stage name -> declaration, from every module of :mod:`pipeline.stages` that has a
    ``STAGE`` (or a ``STAGES`` tuple), in module order."""
    import pipeline.stages as pkg

    found: dict[str, Stage] = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{pkg.__name__}.{info.name}")
        declared = getattr(module, "STAGES", None) or ((module.STAGE,) if hasattr(module, "STAGE") else ())
        for stage in declared:
            if stage.name in found:
                raise RuntimeError(f"stage {stage.name!r} is declared twice ({module.__name__})")
            if stage.module != module.__name__:
                raise RuntimeError(f"stage {stage.name!r} in {module.__name__} runs {stage.run!r}; expected its own module")
            found[stage.name] = stage
    return found


@cache
def sections() -> dict[str, type]:
    """Config section name -> model, over every stage; a section read by several stages must
    have one model."""
    out: dict[str, type] = {}
    for stage in stages().values():
        for name, model in stage.config.items():
            if out.setdefault(name, model) is not model:
                raise RuntimeError(f"config section {name!r} has two models ({out[name].__name__}, {model.__name__})")
    return out


def folder_sections() -> set[str]:
    """Sections a folder scene may override: those read by a stage that runs on folder scenes."""
    return {name for s in stages().values() if "folder" in s.sources for name in s.config}


@cache
def config_model():
    """The pydantic model of a whole config file (scenes and every stage's section)."""
    return build_config_model(sections(), folder_sections())


def load_config(data, source: str = "config"):
    """Validate a parsed config mapping; see :func:`pipeline.config.validate_config`. A folder
    scene's ``stages`` must name stages of its kind."""
    cfg = validate_config(config_model(), data, source)
    problems = []
    for name, scene in cfg.scenes.items():
        chosen = getattr(scene, "stages", None) or []
        kind = selectable_stages(scene)
        for k, stage in enumerate(chosen):
            if stage not in kind:
                close = difflib.get_close_matches(stage, kind, n=1, cutoff=0.6)
                hint = f"did you mean {close[0]!r}? " if close else ""
                problems.append(
                    f"  scenes.{name}.stages.{k}: {stage!r} is not a stage of a {scene.kind} scene; {hint}"
                    f"its stages: {', '.join(kind)}"
                )
        if len(set(chosen)) < len(chosen):
            problems.append(f"  scenes.{name}.stages: a stage is named twice ({', '.join(chosen)})")
    if problems:
        raise ConfigError(f"{source}: {len(problems)} invalid value(s):\n" + "\n".join(problems))
    return cfg


def selectable_stages(scene) -> list[str]:
    """The stages a scene's ``stages`` may name: those of its kind and source, the run-level
    summaries (which every scene has) left out."""
    return [s.name for s in stages().values() if s.applies_to(scene) and not s.summary]
