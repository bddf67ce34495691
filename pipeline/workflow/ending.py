"""The end of a run: Snakemake's process exits as soon as its last job has ended.

Snakemake's job scheduler starts a ``threading.Timer`` after each of its passes over the jobs,
which wakes it again after the timespan of ``--max-jobs-per-timespan`` (1 s by default) to see
whether the rate limit lets more jobs start. These timers are not daemon threads, so Python
waits for the last of them before the process exits: up to a second after the last job, on
every run. :func:`cancel_schedule_timers`, called once the run is over (``onsuccess``,
``onerror``), cancels them; no pass of the scheduler is left to wake.

Then the interpreter's own end: before it exits, Python runs its garbage collector over every
object still alive, and Snakemake's (the DAG, its jobs, their files) are many: 0.15-0.2 s of
every run, a no-op rerun's included. :func:`freeze_at_exit`, called when the Snakefile is read,
has the process freeze them when it exits (:func:`gc.freeze` as an exit function, which runs
before those collections), so that the collections pass them over; the memory goes back to the
system with the process. What the collector would still have finalised (an object in a
reference cycle with a ``__del__``) is not: Snakemake closes its log and its files itself, and
its log ended complete, as without, in the run compared.

A job's process ends the same way, sooner still (:func:`exit_now`): once its job is done it
exits without tearing down the packages it imported, which took a job that had imported OpenCV,
matplotlib, SciPy and rerun-sdk 0.2-0.25 s; a warm-start child ends so too.
"""

from __future__ import annotations

import atexit
import gc
import os
import sys
import threading

__all__ = ["cancel_schedule_timers", "exit_now", "freeze_at_exit"]

# the qualified name of the function Snakemake 9's timers call (JobScheduler._schedule_reevalutation,
# spelled so); a Snakemake that names it otherwise has its timers left alone, and only waits
_SCHEDULER_TIMER = "JobScheduler._schedule_reevalutation.<locals>."


def cancel_schedule_timers() -> int:
    """Cancel the pending timers of Snakemake's job scheduler in this process, and no other
    thread; the number cancelled."""
    cancelled = 0
    for thread in threading.enumerate():
        function = getattr(thread, "function", None) if isinstance(thread, threading.Timer) else None
        if getattr(function, "__qualname__", "").startswith(_SCHEDULER_TIMER):
            thread.cancel()
            cancelled += 1
    return cancelled


_FREEZING: list[bool] = []  # whether freeze_at_exit has registered gc.freeze in this process


def freeze_at_exit() -> None:
    """Have this process freeze the objects alive when it exits, before the interpreter's last
    garbage collections (an exit function; registered once however often this is called)."""
    if not _FREEZING:
        atexit.register(gc.freeze)
        _FREEZING.append(True)


def exit_now(code: int) -> None:
    """End this process with status ``code`` as the interpreter ends one (join the threads it
    started, run its exit functions, flush the standard streams, Python's and the C library's),
    but without tearing down the modules it imported or a last garbage collection: what is left
    of them goes back to the system with the process. A file object left open and unflushed
    loses what it holds (the stages write their files in ``with`` blocks). It does not
    return."""
    try:
        threading._shutdown()
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 - a closed or broken stream: nothing more to write
                pass
        try:
            import ctypes

            ctypes.CDLL(None).fflush(None)  # what an extension printed through C's stdio
        except Exception:  # noqa: BLE001 - no C library to ask (not POSIX)
            pass
    finally:
        os._exit(code)
