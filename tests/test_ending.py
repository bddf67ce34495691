"""The end of a run (pipeline/workflow/ending.py): Snakemake's scheduler timers are cancelled,
and no other thread is touched; Snakemake's own process skips its last garbage collections. The timers are made by Snakemake's own scheduler code, so a
Snakemake that changes them fails here rather than in every run's last second."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest
from snakemake.scheduling.job_scheduler import JobScheduler

from pipeline.workflow.ending import cancel_schedule_timers

ROOT = Path(__file__).resolve().parents[1]


def test_the_schedulers_timers_are_cancelled_and_no_other_thread():
    before = set(threading.enumerate())
    scheduler = SimpleNamespace(_open_jobs=threading.Semaphore(0))
    JobScheduler._schedule_reevalutation(scheduler, 60)  # the timer Snakemake starts after each pass
    JobScheduler._schedule_reevalutation(scheduler, 60)
    fired = threading.Event()
    other = threading.Timer(60, fired.set)
    other.start()
    try:
        ours = [t for t in set(threading.enumerate()) - before if t is not other]
        assert len(ours) == 2 and all(t.is_alive() for t in ours)
        assert cancel_schedule_timers() == 2
        for t in ours:
            t.join(timeout=30)
            assert not t.is_alive()
        assert not scheduler._open_jobs.acquire(blocking=False)  # cancelled: the scheduler was not woken
        assert other.is_alive() and not fired.is_set()
        assert cancel_schedule_timers() == 0
    finally:
        other.cancel()


# the last exit function to run reports whether the objects were frozen by then (exit
# functions run last registered first, so this one, registered before, runs after ours)
FREEZE_SNAKEFILE = """
import atexit, gc
atexit.register(lambda: print(f"frozen at exit: {gc.get_freeze_count() > 0}", flush=True))
from pipeline.workflow.ending import freeze_at_exit
freeze_at_exit()
freeze_at_exit()

rule all:
    output: "done.txt"
    shell: "echo done > {output}"
"""


@pytest.mark.parametrize("command", ["console script", "python -m"])
def test_snakemakes_process_is_frozen_when_it_exits(tmp_path, command):
    """A run, then its no-op rerun, each exit with Snakemake's objects frozen (either way of
    starting Snakemake)."""
    (tmp_path / "Snakefile").write_text(FREEZE_SNAKEFILE)
    script = Path(sys.executable).with_name("snakemake")
    if command == "console script" and not script.exists():
        pytest.skip(f"no console script beside {sys.executable}")
    cmd = [str(script)] if command == "console script" else [sys.executable, "-m", "snakemake"]
    env = dict(os.environ, CI="1", PYTHONPATH=str(ROOT))
    for _ in ("run", "no-op"):
        done = subprocess.run([*cmd, "--cores", "1"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert "frozen at exit: True" in done.stdout
        assert (tmp_path / "done.txt").read_text() == "done\n"


def test_freezing_waits_for_the_exit_and_is_registered_once():
    """Nothing is frozen while the process goes on (a program calling Snakemake's API keeps its
    collections until it ends); gc.freeze is registered once, however often it is asked."""
    code = (
        "import atexit, gc\n"
        "from pipeline.workflow import ending\n"
        "ending.freeze_at_exit(); ending.freeze_at_exit()\n"
        "print(gc.get_freeze_count(), atexit._ncallbacks())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    frozen, callbacks = done.stdout.split()
    assert frozen == "0"
    base = subprocess.run([sys.executable, "-c", "import atexit, gc; from pipeline.workflow import ending; print(atexit._ncallbacks())"],
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)  # fmt: skip
    assert int(callbacks) == int(base.stdout) + 1


def test_a_process_ended_now_joins_its_threads_runs_its_exit_functions_and_flushes():
    """A job's process ends with exit_now as the interpreter would end it (its threads joined, its
    exit functions run, its streams flushed, C's too) and with the status given, before the teardown of
    its modules: a module's object whose __del__ the teardown would run is left alone."""
    code = (
        "import atexit, sys, threading, time\n"
        "from pipeline.workflow.ending import exit_now\n"
        "class Noisy:\n"
        "    def __del__(self):\n"
        "        print('torn down', flush=True)\n"
        "kept = Noisy()\n"
        "atexit.register(print, 'exit function ran')\n"
        "threading.Thread(target=lambda: (time.sleep(0.3), print('thread done'))).start()\n"
        "sys.stdout.write('buffered, not flushed; ')\n"
        "import ctypes; ctypes.CDLL(None).printf(b'printed by C; ')\n"
        "exit_now(3)\n"
        "print('after exit_now')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env["PYTHONPATH"] = str(ROOT)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 3, done.stderr
    assert done.stdout.startswith("buffered, not flushed; ")
    assert done.stdout.index("thread done") < done.stdout.index("exit function ran")
    assert "printed by C; " in done.stdout  # C's stdio buffer (a pipe: fully buffered) flushed as well
    assert "after exit_now" not in done.stdout and "torn down" not in done.stdout
