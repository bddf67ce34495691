"""What every stage entry point shares: argument parsing, logging and the one-line failure.

A stage is run as ``python -m pipeline.stages.<name> --params JSON --scene NAME ...``. It logs
its progress to stderr (Snakemake sends that to the rule's ``log:`` file); on an expected
failure (bad input, degenerate geometry, a too-large canvas) it ends with one line
``ERROR <stage>: <what went wrong>`` and exit status 1, leaving none of its outputs behind.
"""

from __future__ import annotations

import argparse
import logging
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pipeline.errors import CanvasTooLargeError, PipelineError

log = logging.getLogger("pipeline")


def parser(stage: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m pipeline.stages.{stage}", description=description)
    p.add_argument("--scene", required=True, help="scene name (the recording id)")
    p.add_argument("--params", required=True, help="the stage's config slice as JSON")
    return p


def optional_path(value: str | None) -> Path | None:
    return Path(value) if value else None


def run(stage: str, main: Callable[[argparse.Namespace], None], args: argparse.Namespace, outputs: list[Path]) -> None:
    """Run ``main(args)``; on failure remove ``outputs`` and exit 1 with a one-line reason."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {stage} %(levelname)s %(message)s", stream=sys.stderr)
    t0 = time.perf_counter()
    log.info("start (scene %s)", args.scene)
    try:
        main(args)
    except (PipelineError, ValueError, MemoryError, FileNotFoundError) as err:
        for out in outputs:
            if out.is_file():
                out.unlink()
        if not isinstance(err, PipelineError):
            log.exception("unexpected failure")
        msg = str(err).replace("\n", " | ")
        if isinstance(err, CanvasTooLargeError):  # every stage's limit is <stage>.max_output_pixels
            msg += f" ({stage}.max_output_pixels in the config)"
        print(f"ERROR {stage}: {msg}", file=sys.stderr)
        sys.exit(1)
    log.info("done in %.2f s, peak memory %.0f MB", time.perf_counter() - t0, peak_memory_mb())


def peak_memory_mb() -> float:
    """This process's peak resident memory so far, in MB (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak * 1024 / 1e6
