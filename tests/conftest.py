"""Shared fixtures: the repository root, the real-data folder, and a small run of the pipeline."""

from __future__ import annotations

import contextlib
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"

#: a config small enough to build in seconds: 320 x 240 images, one sample per pixel
SMALL_CONFIG = {
    "scenes": {
        "mini": {"source": "synthetic", "kind": "floore", "seed": 3},
        "sheet": {"source": "synthetic", "kind": "worksheet", "seed": 3},
    },
    "render": {"image_width": 320, "image_height": 240, "supersample": 1},
    "render_worksheet": {"supersample": 1},
}


def shared_data(*parts: str) -> Path:
    """A path under ``../shared/data``; the test skips with a reason where it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real test data not available: {path} is absent")
    return path


def snakemake_command(
    workdir: Path, *args: str, configfile: Path | None = None, cores: int = 2, snakefile: Path | None = None
) -> list[str]:
    """The command line that runs a Snakefile (the repository's by default) in ``workdir``."""
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "-s",
        str(snakefile or ROOT / "Snakefile"),
        "-d",
        str(workdir),
        "--cores",
        str(cores),
        *args,
    ]
    if configfile is not None:  # last: --configfile takes every following word as a file
        cmd += ["--configfile", str(configfile)]
    return cmd


def snakemake(
    workdir: Path,
    *args: str,
    configfile: Path | None = None,
    check: bool = True,
    cores: int = 2,
    snakefile: Path | None = None,
) -> subprocess.CompletedProcess:
    """Run a Snakefile (the repository's by default) with ``workdir`` as its working directory."""
    cmd = snakemake_command(workdir, *args, configfile=configfile, cores=cores, snakefile=snakefile)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CI="1"))
    if check and proc.returncode != 0:
        raise AssertionError(f"snakemake failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


def run_stage(stage: str, inputs: dict, outputs: dict, *, config: dict | None = None, scene: str = "t", **kw):
    """Run one declared stage by hand through the rules' own entry point (its job built from
    the declaration); returns the finished process (check=True: a failure raises with its log)."""
    from pipeline.workflow.registry import stages
    from pipeline.workflow.job import make_job

    job = make_job(stages()[stage], scene, inputs, outputs, config=config, **kw)
    cmd = [sys.executable, "-m", "pipeline.workflow.run", job]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CI="1"))
    if proc.returncode != 0:
        raise AssertionError(f"stage {stage} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return proc


def write_config(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """One complete build of the small config, shared by the read-only workflow tests."""
    work = tmp_path_factory.mktemp("small_run")
    cfg = write_config(work / "config.yaml", SMALL_CONFIG)
    snakemake(work, configfile=cfg)
    return work


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def copy_workflow(dst: Path) -> Path:
    """A copy of the workflow's files (Snakefile, rules, pipeline sources, config) under ``dst``."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("Snakefile", "config.yaml"):
        shutil.copy2(ROOT / name, dst / name)
    for folder in ("rules", "pipeline", "report", "profiles", "envs"):
        shutil.copytree(ROOT / folder, dst / folder, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


# ------------------------------------------------------------ crafted files and a busy folder


def png_header_only(path: Path, width: int, height: int) -> None:
    """A file whose PNG header claims ``width`` x ``height`` (a few bytes on disk: the pixels
    are never needed by a reader that checks the header first)."""
    chunk = b"IHDR" + struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk)))


def jpeg_with_orientation(jpeg: bytes, orientation: int) -> bytes:
    """A JPEG with an EXIF block (APP1) holding only the Orientation tag (0x0112, SHORT)."""
    ifd = struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack("<I", 0)
    payload = b"Exif\x00\x00" + b"II*\x00" + struct.pack("<I", 8) + ifd
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + jpeg[2:]


@contextlib.contextmanager
def folder_held_by_another_process(folder: Path):
    """Another process holding ``folder``'s run lock for the block; yields its pid."""
    code = f"from pipeline.workflow.lock import hold_folder; hold_folder({str(folder)!r}); print('held', flush=True); input()"
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield holder.pid
    finally:
        holder.communicate("\n")
