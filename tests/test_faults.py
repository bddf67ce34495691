"""Reproducibility and interrupted runs: the same deliverables from --cores 1 and --cores 2, and
from a run killed in the middle and started again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from tests.conftest import (
    ROOT,
    SMALL_CONFIG,
    snakemake,
    snakemake_command,
    write_config,
)

pytestmark = pytest.mark.workflow

CONFIG = {"scenes": {"mini": SMALL_CONFIG["scenes"]["mini"]}, "render": SMALL_CONFIG["render"]}


def deliverables(work: Path) -> dict[str, Path]:
    root = work / "results" / "mini"
    files = sorted((root / "deliverables").iterdir()) + sorted((root / "metrics").iterdir())
    return {f.relative_to(root).as_posix(): f for f in files}


def assert_same_deliverables(a: Path, b: Path) -> None:
    da, db = deliverables(a), deliverables(b)
    assert sorted(da) == sorted(db)
    for name in da:
        if name.endswith(".mat"):  # the .mat header carries a creation time; compare contents
            ma, mb = scipy.io.loadmat(da[name]), scipy.io.loadmat(db[name])
            keys = sorted(k for k in ma if not k.startswith("__"))
            assert keys == sorted(k for k in mb if not k.startswith("__"))
            for k in keys:
                np.testing.assert_array_equal(ma[k], mb[k], err_msg=name)
        else:
            assert da[name].read_bytes() == db[name].read_bytes(), name


def assert_same_recordings(a: Path, b: Path) -> None:
    """Recordings carry run-specific stamps, so they are compared by content (rerun rrd compare)."""
    import shutil

    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    ra = sorted((a / "results" / "mini" / "recordings").glob("*.rrd"))
    assert [r.name for r in ra] == [r.name for r in sorted((b / "results" / "mini" / "recordings").glob("*.rrd"))]
    for r in ra:
        proc = subprocess.run(
            [exe, "rrd", "compare", "--unordered", str(r), str(b / "results" / "mini" / "recordings" / r.name)],
            capture_output=True,
            text=True,
            env=dict(os.environ, CI="1"),
        )
        assert proc.returncode == 0, f"{r.name}: {proc.stdout[-500:]} {proc.stderr[-500:]}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    work = tmp_path_factory.mktemp("ref")
    snakemake(work, configfile=write_config(work / "c.yaml", CONFIG))
    return work


def test_one_core_and_two_cores_give_identical_deliverables(reference, tmp_path):
    cmd_cfg = write_config(tmp_path / "c.yaml", CONFIG)
    snakemake(tmp_path, configfile=cmd_cfg, cores=1)
    assert_same_deliverables(reference, tmp_path)
    assert_same_recordings(reference, tmp_path)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="warm starts are for Linux")
def test_warm_and_cold_starts_give_identical_deliverables(reference, tmp_path):
    """The reference build ran its jobs (all but the first few) in children of the warm-start
    server; with warm starts off, every job in its own process, the deliverables are the same."""
    log = (reference / "logs" / "warm_start.log").read_text()
    served = int(log.split("stopped after ")[1].split()[0])
    assert served >= 5, log
    cfg = write_config(tmp_path / "c.yaml", CONFIG)
    proc = subprocess.run(
        snakemake_command(tmp_path, configfile=cfg), capture_output=True, text=True, env=dict(os.environ, CI="1", FLOORE_WARM="0")
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not (tmp_path / "logs" / "warm_start.log").exists()
    assert_same_deliverables(reference, tmp_path)
    assert_same_recordings(reference, tmp_path)


def test_a_killed_run_finishes_when_started_again(reference, tmp_path):
    cfg = write_config(tmp_path / "c.yaml", CONFIG)
    cmd = snakemake_command(tmp_path, configfile=cfg)
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ, CI="1"), start_new_session=True
    )
    # wait until a stage after the renders is running, then kill the whole run; the objects
    # stage, which the calibration (sec4_3.mat) waits for, so the kill comes before that
    marker = tmp_path / "logs" / "mini" / "objects.log"
    deadline = time.time() + 120
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "results" / "mini" / "deliverables" / "sec4_3.mat").exists()
    # a killed Snakemake leaves its lock; --unlock removes it, and the workflow profile's
    # rerun-incomplete redoes the jobs the kill interrupted
    snakemake(tmp_path, "--unlock", configfile=cfg)
    snakemake(tmp_path, configfile=cfg)
    assert_same_deliverables(reference, tmp_path)


def test_the_generic_cluster_executor_gives_the_same_deliverables(reference, tmp_path):
    """Every job goes through a submit command (here one that starts it as a local background
    process, as a scheduler would start it on a node) and the outputs equal a local run's."""
    ledger = tmp_path / "submitted.txt"
    submit = f"sh {ROOT / 'tests' / 'local_submit.sh'} {ledger} {{rule}}"
    cfg = write_config(tmp_path / "c.yaml", CONFIG)
    proc = snakemake(
        tmp_path / "work",
        "--executor",
        "cluster-generic",
        "--cluster-generic-submit-cmd",
        submit,
        "--jobs",
        "4",
        "--seconds-between-status-checks",
        "1",
        configfile=cfg,
    )
    submitted = [line.split()[0] for line in ledger.read_text().splitlines()]
    # every job Snakemake submitted went through the submit command; the local target did not
    planned = [
        line.split()[0]
        for line in proc.stdout.splitlines() + proc.stderr.splitlines()
        if line.startswith("Submitted job")
    ]
    assert len(submitted) == len(planned) > 0
    assert "all" not in submitted
    assert {"render_floore", "homography", "objects", "calibration", "mosaic"} <= set(submitted)
    assert_same_deliverables(reference, tmp_path / "work")
    assert_same_recordings(reference, tmp_path / "work")
