"""The end of a run (pipeline/workflow/ending.py): Snakemake's scheduler timers are cancelled,
and no other thread is touched. The timers are made by Snakemake's own scheduler code, so a
Snakemake that changes them fails here rather than in every run's last second."""

from __future__ import annotations

import threading
from types import SimpleNamespace

from snakemake.scheduling.job_scheduler import JobScheduler

from pipeline.workflow.ending import cancel_schedule_timers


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
