"""Running the repository's workflow from a benchmark script: one command line for all of them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_workflow(
    work: Path, *args: str, configfile: Path | None = None, what: str = "snakemake"
) -> subprocess.CompletedProcess:
    """Run the repository's Snakefile in ``work`` with ``--cores 2``; on failure exit with
    ``what`` and the end of Snakemake's log."""
    cmd = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(work), "--cores", "2", *args]
    if configfile is not None:  # last: --configfile takes every following word as a file
        cmd += ["--configfile", str(configfile)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CI="1"))
    if proc.returncode != 0:
        sys.exit(f"{what} failed in {work}:\n{proc.stderr[-3000:]}")
    return proc


def timed_run(
    snakefile_root: Path, work: Path, *args: str, configfile: Path | None = None, cores: int = 2
) -> float:
    """Wall time (s) of one Snakemake run of ``snakefile_root``'s Snakefile in ``work``; on
    failure exit with the end of Snakemake's log."""
    return timed_run_cpu(snakefile_root, work, *args, configfile=configfile, cores=cores)[0]


def timed_run_cpu(
    snakefile_root: Path, work: Path, *args: str, configfile: Path | None = None, cores: int = 2
) -> tuple[float, float]:
    """Wall time and CPU time (s: user and system, of Snakemake and every job it ran) of one
    Snakemake run, as :func:`timed_run`. The CPU time moves far less than the wall time on a
    shared machine, so it tells a change's effect where the wall time cannot."""
    import resource
    import time

    def cpu() -> float:
        use = resource.getrusage(resource.RUSAGE_CHILDREN)
        return use.ru_utime + use.ru_stime

    c0 = cpu()
    cmd = [sys.executable, "-m", "snakemake", "-s", str(snakefile_root / "Snakefile"), "-d", str(work), "--cores", str(cores), *args]
    if configfile is not None:  # last: --configfile takes every following word as a file
        cmd += ["--configfile", str(configfile)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CI="1"))
    secs = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"run of {snakefile_root / 'Snakefile'} in {work} failed:\n{proc.stderr[-3000:]}")
    return secs, cpu() - c0
