"""What a job is and how it runs: the work of ``python -m pipeline.workflow.run JOB``
(:mod:`pipeline.workflow.run`, the one entry point every rule runs).

``JOB`` is the canonical JSON the plan made for one stage and one scene
(:meth:`pipeline.workflow.plan.Plan.job`): the stage's name, the scene, its config sections,
the scene fields it reads and its named input and output files. This module validates the
sections with the stage's own models, calls the stage's ``run(job)``, and logs progress to
stderr (Snakemake sends it to the job's log). On an expected failure (bad input, degenerate
geometry, a too-large canvas) it ends with one line ``ERROR <stage>: <what went wrong>`` and
exit status 1, leaving none of the stage's outputs behind.

It imports only the stage's own module, never the registry, so a job's code inputs are that
module's import closure.
"""

from __future__ import annotations

import importlib
import json
import logging
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from pipeline.errors import CanvasTooLargeError, PipelineError

__all__ = ["Job", "execute", "load_job", "make_job", "peak_memory_mb", "run_here"]

log = logging.getLogger("pipeline")


def _paths(files: dict) -> SimpleNamespace:
    def one(v):
        if v is None:
            return None
        return [Path(p) for p in v] if isinstance(v, list) else Path(v)

    return SimpleNamespace(**{k: one(v) for k, v in files.items()})


@dataclass(frozen=True)
class Job:
    """What a stage's ``run`` receives.

    Attributes
    ----------
    stage, scene : str
        The stage's name and the scene's (the recording id).
    config : dict
        Section name -> validated model, the scene's own settings.
    scene_fields : dict
        The fields of the scene's entry that the stage declared (``seed``, ``tile_size_m``).
    params : dict
        Values the declaration computed from the scene's context (the blueprint's tabs).
    inputs, outputs : namespace
        Named files as :class:`~pathlib.Path` (lists where the declaration has many; ``None``
        for an optional input the scene lacks, such as truth for a folder scene).
    max_input_pixels : int or None
        A folder scene's limit on the images the stage decodes (``None``: the readers' default).
    """

    stage: str
    scene: str
    config: dict[str, Any]
    scene_fields: dict[str, Any]
    params: dict[str, Any]
    inputs: SimpleNamespace
    outputs: SimpleNamespace
    max_input_pixels: int | None = None

    @property
    def output_files(self) -> list[Path]:
        out = []
        for v in vars(self.outputs).values():
            out += v if isinstance(v, list) else [v]
        return [p for p in out if p is not None]


def load_job(text: str) -> tuple[Any, Job]:
    """The stage's declaration and its :class:`Job`, from the job JSON."""
    from pipeline.config import parse_section  # pydantic and NumPy: not for a warm start's client

    data = json.loads(text)
    stage = data["stage"]
    module = importlib.import_module(data["module"])
    declared = getattr(module, "STAGES", None) or (module.STAGE,)
    decl = next((s for s in declared if s.name == stage), None)
    if decl is None:
        raise SystemExit(f"ERROR: module {module.__name__} declares no stage {stage!r}")
    config = {
        name: parse_section(model, data["config"].get(name, {}), f"scenes.{data['scene']}.{name}")
        for name, model in decl.config.items()
    }
    job = Job(
        stage, data["scene"], config, data["scene_fields"], data["params"], _paths(data["inputs"]), _paths(data["outputs"]),
        data.get("max_input_pixels"),
    )  # fmt: skip
    return decl, job


def make_job(decl, scene: str, inputs: dict, outputs: dict, *, config: dict | None = None, scene_fields: dict | None = None, params: dict | None = None) -> str:
    """The job JSON for running ``decl`` by hand (tests, a user's one-off run): named files as
    paths (lists where the input or output has many), each section's settings (its defaults
    where ``config`` leaves it out). Names the declaration has and ``inputs``/``outputs`` lack
    are passed as ``None``; unknown names are refused."""
    for what, given, declared in (("input", inputs, decl.inputs), ("output", outputs, decl.outputs)):
        unknown = set(given) - set(declared)
        if unknown:
            raise KeyError(f"stage {decl.name!r} has no {what} {sorted(unknown)}; it has {sorted(declared)}")

    def norm(v):
        if v is None:
            return None
        return [str(x) for x in v] if isinstance(v, (list, tuple)) else str(v)

    config = config or {}
    job = {
        "stage": decl.name,
        "module": decl.module,
        "scene": scene,
        "config": {name: model.model_validate(config.get(name, {})).model_dump(mode="json") for name, model in decl.config.items()},
        "scene_fields": scene_fields or {},
        "params": params or {},
        "inputs": {name: norm(inputs.get(name)) for name in decl.inputs},
        "outputs": {name: norm(outputs.get(name)) for name in decl.outputs},
    }
    return json.dumps(job, sort_keys=True)


def peak_memory_mb() -> float:
    """This process's peak resident memory so far, in MB (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak * 1024 / 1e6


def execute(decl, job: Job) -> None:
    """Run ``job``; on failure remove its outputs and exit 1 with a one-line reason."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {job.stage} %(levelname)s %(message)s", stream=sys.stderr)
    t0 = time.perf_counter()
    log.info("start (scene %s)", job.scene)
    module, func = decl.run.split(":")
    if job.max_input_pixels is not None:
        from pipeline import io

        io.set_max_input_pixels(job.max_input_pixels)
    try:
        getattr(importlib.import_module(module), func)(job)
    except (PipelineError, ValueError, MemoryError, FileNotFoundError) as err:
        for out in job.output_files:
            if out.is_file():
                out.unlink()
        if not isinstance(err, PipelineError):
            log.exception("unexpected failure")
        msg = str(err).replace("\n", " | ")
        own = job.config.get(job.stage)
        if isinstance(err, CanvasTooLargeError) and hasattr(own, "max_output_pixels"):
            msg += f" ({job.stage}.max_output_pixels in the config)"
        print(f"ERROR {job.stage}: {msg}", file=sys.stderr)
        sys.exit(1)
    log.info("done in %.2f s, peak memory %.0f MB", time.perf_counter() - t0, peak_memory_mb())


def run_here(argv: list[str]) -> None:
    """Run the job ``argv`` (as :func:`pipeline.workflow.run.main`'s) in this process."""
    text = argv[0]
    if text.startswith("@"):
        text = Path(text[1:]).read_text(encoding="utf-8")
    decl, job = load_job(text)
    execute(decl, job)
