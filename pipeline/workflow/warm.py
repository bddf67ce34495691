"""A warm start for the jobs of a local run: one process imports the packages the stages use,
once, and forks a child for each job.

Every job is its own process (``python -m pipeline.workflow.run JOB``), and before it computes
anything it imports NumPy, OpenCV, rerun-sdk, SciPy, matplotlib, pydantic or python-control:
0.3-3 s of CPU per job, paid again by every job of a run. So for a local run the Snakefile starts
:func:`serve` when the first job is about to run (not for a dry run or a run with nothing to do).
It imports those of :data:`PACKAGES` that the run's stages import (``Plan.imported_packages``),
fills the caches a job's first config model and first figure would fill (:func:`_fill_caches`),
and then listens on a Unix socket, named to the jobs by
``$FLOORE_WARM_SOCKET``. :func:`run_warm` sends the server the job's command line, working
folder, environment, import path and standard streams; the server forks, and the child runs the
job just as its own process would have:

- Output goes to the job's own log (the child writes to the job's streams).
- The job ends as its process would: exit status, one ``ERROR`` line, no outputs left behind.
- The ``pipeline`` package is imported afresh from the job's import path, so the code that runs
  is the code the rule lists as its inputs. The server imports only third-party packages, and
  the child forgets this module before it runs the job.

The job's own process waits for the child and exits with its status. If the job's process is
killed (Snakemake cancelling the run), the server kills the child.

A job that finds the server still importing waits for it (at most :data:`WAIT_S`): the
server holds a lock on the file beside its socket until it is ready, which the kernel releases
at once if the server dies. The first jobs of a run would otherwise import the same packages
beside it, on the same cores: a folder scene took a quarter more CPU that way. The exception is
a core the import leaves idle: while the server imports, on one core, up to ``own_slots`` jobs
(:func:`start_server`; the Snakefile gives the run's cores less one) run in their own processes
at once instead of waiting, each holding the lock of one of the slot files beside the socket
until it ends. On 2 cores the first job then runs beside the import, not after it: the default
config's clean build ended 1.3 s sooner (a render runs there), the own-photo scene 0.1-0.2 s
(its calibration pays 1 s of imports of its own; benchmarks/README.md).

A job runs in its own process, as before, whenever there is no server to ask:

- the server is not running, or it did not become ready within :data:`WAIT_S`;
- the job runs elsewhere (a cluster job) or by hand;
- ``FLOORE_WARM=0`` is set;
- the platform is not Linux;
- the server refuses it: the job's interpreter, a package the server imported (where the job
  would find it), or a variable read when the packages are imported or the interpreter starts
  (:data:`IMPORT_VARIABLE_PREFIXES`: ``OMP_NUM_THREADS`` and the other thread counts,
  ``MPLBACKEND``, ``PYTHON...``, ``LD_...``, the locale, ``HOME``) differs from the server's.

What a child shares with the server and a process of its own would not: the hash seed of
Python's ``str`` and ``bytes`` (the stages' outputs do not depend on it: they are the same bytes
on every run), and what rerun-sdk set up on import (its runtime's threads and descriptors;
rerun-sdk cleans up after a fork in the child, ``rerun.cleanup_if_forked_child``), and the
pydantic plugins found when the server declared its first model (the installed ones, from the
server's import path; the job's other packages are compared). Each child draws NumPy's global
random state afresh, as a new process does.

The server stops when Snakemake's run ends, or when the process that started it is gone,
after its running children finish. Its log is ``logs/warm_start.log``. Its socket is in a
folder of its own in the temporary folder, which it removes when it stops; where a run was
killed with SIGKILL and the folder stayed, the next run's :func:`start_server` removes it
(:func:`remove_abandoned_folders`).
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import socket
import struct
import sys
import time

from pipeline.workflow.ending import exit_now

__all__ = [
    "PACKAGES", "THREAD_VARIABLES", "WAIT_S", "idle_cores", "remove_abandoned_folders", "run_warm", "serve", "start_server", "stop_server",
]  # fmt: skip

#: what the server imports: the third-party packages (and the modules of them) that the stages
#: import. One left out costs only its import in the jobs that need it.
PACKAGES = (
    "numpy",
    "cv2",
    "pydantic",
    "yaml",
    "rerun",
    "rerun.blueprint",
    "scipy.io",
    "scipy.optimize",
    "scipy.sparse",
    "scipy.spatial",
    "scipy.spatial.transform",
    "skimage.measure",
    "skimage.morphology",
    "matplotlib.figure",
    "matplotlib.patches",
    "matplotlib.backends.backend_agg",
    "matplotlib.backends.backend_pdf",
    "control",
)

#: the thread counts the numerical libraries read when they are imported; Snakemake sets them for
#: each job from the rule's ``threads``, and the server serves only jobs whose values are its own
THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "GOTO_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)

#: the environment the packages (and the interpreter) may read when they start: a job whose
#: variables of these prefixes differ from the server's is refused
IMPORT_VARIABLE_PREFIXES = (
    "OMP_", "GOTO_", "OPENBLAS_", "MKL_", "VECLIB_", "NUMEXPR_", "NPY_", "SCIPY_", "MPL", "MATPLOTLIB", "OPENCV_",
    "RERUN_", "PYDANTIC_", "PYTHON", "LD_", "LANG", "LC_", "XDG_", "HOME",
)  # fmt: skip

SOCKET_VARIABLE = "FLOORE_WARM_SOCKET"
#: how long a job waits for a server that is still importing before it runs in its own process
#: (on 2 cores the server was ready 1.5-6 s after it started)
WAIT_S = 30.0
STARTING_SUFFIX = ".starting"  # beside the socket: locked by the server until it is ready
ALIVE_SUFFIX = ".alive"  # beside the socket: share-locked by the server (and its children) while they live
#: beside the socket, numbered from 0: each locked by the job that runs in its own process while
#: the server starts, for as long as it runs
OWN_SLOT_SUFFIX = ".own"
FOLDER_PREFIX = "floore-warm-"  # start_server's folder for the socket
#: a folder of start_server's is left alone for this long after it was made (its maker locks it
#: just after)
ABANDONED_AFTER_S = 60.0
_HEADER = struct.Struct("!Q")  # the request's length, sent with the job's three standard streams


def _enabled() -> bool:
    """Warm starts are on: Linux, and ``FLOORE_WARM`` is not ``0``."""
    return os.environ.get("FLOORE_WARM") != "0" and sys.platform.startswith("linux")


def _log(msg: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} warm start: {msg}", file=sys.stderr, flush=True)


# -- the job's side -------------------------------------------------------------------------


def run_warm(argv: list[str]) -> int | None:
    """Run the job ``argv`` (``pipeline.workflow.run``'s arguments) in a child of the server; its
    exit status, or ``None`` where there is no server to run it (the caller runs the job itself).
    Nothing of the job has run when this returns ``None``."""
    path = os.environ.get(SOCKET_VARIABLE)
    if not path or not _enabled():
        return None
    sock = _connect(path)
    if sock is None:
        return None
    with sock:
        request = json.dumps(
            {
                "argv": list(argv),
                "cwd": os.getcwd(),
                "env": dict(os.environ),
                "path": list(sys.path),
                "executable": sys.executable,
                "packages": _package_files(path),
                "umask": _umask(),
            }
        ).encode()
        try:
            socket.send_fds(sock, [_HEADER.pack(len(request))], [0, 1, 2])
            sock.sendall(request)
        except OSError:
            return None  # the server went away before it read the job: nothing has run
        replies = sock.makefile("r", encoding="utf-8")
        try:
            first = replies.readline().split()
        except OSError:  # the server stopped before it took the job
            return None
        if len(first) != 2 or first[0] != "started":
            return None  # refused (another interpreter or settings), or gone: nothing has run
        # the child runs the job; from here on the job cannot be run again
        child = int(first[1])
        try:
            last = replies.readline().split()
        except OSError:
            last = []
    if len(last) == 2 and last[0] == "exit":
        return int(last[1])
    if len(last) == 2 and last[0] == "signal":
        name = signal.Signals(int(last[1])).name
        print(f"ERROR: the job's process (in the warm-start server) was killed by {name}", file=sys.stderr)
        return 128 + int(last[1])
    _wait_for(child)  # not to end while the job still writes
    print("ERROR: the warm-start server stopped while it ran this job; its outcome is unknown", file=sys.stderr)
    return 1


def _connect(path: str) -> socket.socket | None:
    """A connection to the server at ``path``; while the server is still importing, wait for it
    (at most :data:`WAIT_S`) unless one of its slots for a job in its own process is free
    (:func:`_take_own_slot`); ``None`` where there is no server, it did not become ready, or
    this job took a slot."""
    deadline = time.monotonic() + WAIT_S
    while True:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.connect(path)
            return sock
        except OSError:  # not ready yet, stopped, or never started
            sock.close()
        if time.monotonic() > deadline or not _starting(path):
            return None
        if _take_own_slot(path):
            if _starting(path):
                return None  # a core the server's import leaves idle: run the job there, now
            _release_own_slot()  # the server became ready meanwhile: ask it
            continue
        time.sleep(0.02)


def _own_slots(path: str) -> list[str]:
    """The slot files beside the socket ``path`` (:data:`OWN_SLOT_SUFFIX`), in their order."""
    folder, name = os.path.split(path)
    try:
        return [os.path.join(folder, n) for n in sorted(os.listdir(folder)) if n.startswith(name + OWN_SLOT_SUFFIX)]
    except OSError:
        return []


_OWN_SLOT: list[int] = []  # the slot this process took: its descriptor, held until it ends


def _take_own_slot(path: str) -> bool:
    """Take one of the slots beside the socket ``path`` for running this job in its own
    process while the server starts (:func:`start_server`'s ``own_slots``); ``False`` where
    there are none, or every one is held by another job."""
    import fcntl

    for slot in _own_slots(path):
        try:
            fd = os.open(slot, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _OWN_SLOT.append(fd)  # released by the kernel when this process ends
        return True
    return False


def _release_own_slot() -> None:
    """Give back the slot :func:`_take_own_slot` took (this job will run in the server)."""
    while _OWN_SLOT:
        os.close(_OWN_SLOT.pop())


def _starting(path: str) -> bool:
    """The server of ``path`` is alive and still importing: it holds the lock beside the socket
    (taken before it was started, released once it listens or when it dies)."""
    import fcntl

    try:
        fd = os.open(path + STARTING_SUFFIX, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # also drops the shared lock where it was taken
    return False


def _wait_for(pid: int) -> None:
    """Wait until process ``pid`` (not a child of this one) has ended."""
    import select

    try:
        fd = os.pidfd_open(pid)
    except OSError:  # already gone
        return
    try:
        select.select([fd], [], [])
    finally:
        os.close(fd)


def _imported_packages() -> list[str]:
    """The top-level packages this process imported that are neither the standard library's nor
    ``pipeline``: what a warm child uses from the server, wherever the job would find them."""
    names = {m.split(".")[0] for m in list(sys.modules)}
    return sorted(n for n in names if n not in sys.stdlib_module_names and n != "pipeline" and not n.startswith("_") and n != "__main__")


def _package_files(path: str) -> dict[str, str | None]:
    """Where this process would import each package the server at ``path`` imported from
    (without importing it); the server lists them beside its socket."""
    from importlib.util import find_spec

    try:
        with open(f"{path}.packages", encoding="utf-8") as f:
            names = json.load(f)
    except (OSError, ValueError):
        names = sorted({p.split(".")[0] for p in PACKAGES})
    files = {}
    for name in names:
        try:
            spec = find_spec(name)
        except (ImportError, ValueError):
            spec = None
        files[name] = None if spec is None else spec.origin
    return files


def _import_variables(env) -> dict[str, str]:
    # PYTHONPATH is the job's own: its packages are compared by where they are found
    return {k: v for k, v in env.items() if k.startswith(IMPORT_VARIABLE_PREFIXES) and k != "PYTHONPATH"}


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# -- the server's side ----------------------------------------------------------------------


def _compatible(req: dict, started_env: dict) -> str | None:
    """Why the server cannot run this request as the job's own process would (``None``: it
    can); ``started_env`` is the server's environment before it imported anything (OpenCV,
    for one, changes ``LD_LIBRARY_PATH`` on import)."""
    if req.get("executable") != sys.executable:
        return f"the job's interpreter {req.get('executable')} is not the server's {sys.executable}"
    theirs, ours = _import_variables(req["env"]), _import_variables(started_env)
    for name in sorted(set(theirs) | set(ours)):
        if theirs.get(name) != ours.get(name):
            return f"the job's {name}={theirs.get(name)} is not the server's {ours.get(name)}"
    for name, origin in req.get("packages", {}).items():
        module = sys.modules.get(name)
        if origin != getattr(module, "__file__", None):
            return f"the job would import {name} from {origin}, the server has {getattr(module, '__file__', None)}"
    return None


def _read_request(conn: socket.socket) -> tuple[dict, list[int]]:
    conn.settimeout(10.0)
    header, fds, _, _ = socket.recv_fds(conn, _HEADER.size, 3)
    if len(header) != _HEADER.size or len(fds) != 3:
        for fd in fds:
            os.close(fd)
        raise OSError("incomplete request")
    (size,) = _HEADER.unpack(header)
    data = bytearray()
    while len(data) < size:
        chunk = conn.recv(min(1 << 20, size - len(data)))
        if not chunk:
            for fd in fds:
                os.close(fd)
            raise OSError("incomplete request")
        data += chunk
    conn.settimeout(None)
    return json.loads(data), fds


def _child(req: dict, fds: list[int], conn: socket.socket, server_fds: list[int]) -> None:
    """In the forked child: tell the job's process that its job runs here (so that it will not
    run it itself), become the job's process, run the job, exit with its status."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        conn.sendall(f"started {os.getpid()}\n".encode())
        for fd in server_fds:
            os.close(fd)
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        os.umask(req["umask"])
        import tempfile

        tempfile.tempdir = None  # found again from the job's environment
        if "numpy" in sys.modules:  # a fresh global random state, as a new process has
            sys.modules["numpy"].random.seed()
        sys.path[:] = req["path"]
        for name in [m for m in sys.modules if m == "pipeline" or m.startswith("pipeline.")]:
            del sys.modules[name]
        from pipeline.workflow import job, run

        sys.argv = [run.__file__, *req["argv"]]
        job.run_here(req["argv"])
        code = 0
    except SystemExit as err:
        if err.code is None or isinstance(err.code, int):
            code = err.code or 0
        else:
            print(err.code, file=sys.stderr)
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        # what the interpreter does when a process ends, then end without unwinding into the
        # server's code
        exit_now(code)


def _fill_caches() -> None:
    """Do once what every job's first figure and first config model would do on their own: load
    the modules pydantic imports when a model is first declared, and the font and the Agg and
    PDF machinery matplotlib loads when a figure's text is first drawn (0.1-0.4 s a job). Caches
    only: what a job computes does not change (the same bytes warm and cold,
    ``tests/test_faults.py``). A failure here is logged, and the jobs load these themselves."""
    try:
        import io

        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

        class Probe(BaseModel):
            model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
            value: float = Field(1.0, gt=0.0)

            @field_validator("value")
            @classmethod
            def _same(cls, v):
                return v

            @model_validator(mode="after")
            def _whole(self):
                return self

        create_model("ProbeOf", probe=(Probe, Probe())).model_validate({"probe": {"value": 2.0}})
        fig = Figure(figsize=(2, 2), dpi=50)
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.plot([0, 1], [0, 1], label="a")
        ax.set_title("probe 0.5")
        ax.set_xlabel("x (px)")
        ax.legend()
        fig.tight_layout()
        fig.canvas.draw()
        fig.savefig(io.BytesIO(), format="pdf")
    except Exception as err:  # noqa: BLE001 - only time is lost
        _log(f"caches not filled: {type(err).__name__}: {err}")
        return
    _log("caches filled")


def serve(path: str, starting_fd: int | None = None, packages: tuple[str, ...] = PACKAGES) -> None:
    """Import ``packages`` (by default :data:`PACKAGES`), then listen on the Unix socket ``path``
    and run each job sent to it in a forked child, until SIGTERM or until the process that
    started this one is gone; then finish the running children and remove the socket.
    ``starting_fd``: the locked file beside the socket that tells jobs the server is starting
    (:func:`start_server`), closed, and so unlocked, once the socket listens."""
    t0 = time.perf_counter()
    parent = os.getppid()
    started_env = dict(os.environ)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the jobs; Snakemake stops this
    os.close(os.pidfd_open(os.getpid()))  # the kernel must tell the server when a child ends (Linux 5.3)
    import importlib

    for name in packages:  # a SIGTERM now ends the server at once: it has no children yet
        try:
            importlib.import_module(name)
        except ImportError as err:  # the job that needs it will say so
            _log(f"{name} not imported: {err}")
    _fill_caches()
    stopping: list[bool] = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    wake_r, wake_w = os.pipe()  # a signal wakes the loop at once
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    with open(f"{path}.packages", "w", encoding="utf-8") as f:
        json.dump(_imported_packages(), f)
    tmp = f"{path}.{os.getpid()}"
    listener.bind(tmp)
    listener.listen(64)
    os.rename(tmp, path)  # the socket appears only when the server is ready
    if starting_fd is not None:
        os.close(starting_fd)  # the jobs waiting for the server connect now
    _log(f"ready in {time.perf_counter() - t0:.2f} s (process {os.getpid()})")
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ, ("accept", None))
    sel.register(wake_r, selectors.EVENT_READ, ("wake", None))
    children: dict[int, tuple[socket.socket, int, str, float]] = {}  # pid -> (connection, pidfd, job, start)
    served = 0
    try:
        while True:
            if listener.fileno() >= 0 and (stopping or os.getppid() != parent):
                sel.unregister(listener)
                listener.close()
                os.unlink(path)
            if listener.fileno() < 0 and not children:
                break  # not one more wait in select: the run waits for this process to end
            for key, _ in sel.select(timeout=0.5):
                try:
                    what, pid = key.data
                    if what == "wake":
                        os.read(wake_r, 512)
                    elif what == "accept":
                        conn, _ = listener.accept()
                        own = [listener.fileno(), sel.fileno(), wake_r, wake_w, conn.fileno()]
                        own += [fd for c, p, _, _ in children.values() for fd in (c.fileno(), p)]
                        started = _start(conn, own, started_env)
                        if started is None:
                            conn.close()
                            continue
                        pid, what = started
                        served += 1
                        pidfd = os.pidfd_open(pid)
                        children[pid] = (conn, pidfd, what, time.perf_counter())
                        sel.register(pidfd, selectors.EVENT_READ, ("ended", pid))
                        sel.register(conn, selectors.EVENT_READ, ("gone", pid))
                    elif what == "gone":  # the job's process closed its end: it was killed, so is its child
                        if pid in children and key.fileobj.fileno() >= 0:
                            sel.unregister(key.fileobj)
                            os.kill(pid, signal.SIGTERM)
                    else:  # "ended"
                        conn, pidfd, what, t_start = children.pop(pid)
                        _, status = os.waitpid(pid, 0)
                        sel.unregister(pidfd)
                        os.close(pidfd)
                        if conn in sel.get_map():  # not after its "gone" event
                            sel.unregister(conn)
                        code = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.waitstatus_to_exitcode(status)}"
                        _log(f"{what} (process {pid}): {code} after {time.perf_counter() - t_start:.2f} s")
                        try:
                            conn.sendall(f"{code}\n".encode())
                        except OSError:
                            pass
                        conn.close()
                except Exception as err:  # one event gone wrong must not end the server and its children
                    _log(f"{key.data[0]} event failed: {err!r}")
    finally:
        if listener.fileno() >= 0:
            listener.close()
            if os.path.exists(path):
                os.unlink(path)
        for extra in (f"{path}.packages", path + STARTING_SUFFIX, path + ALIVE_SUFFIX, *_own_slots(path)):
            if os.path.exists(extra):
                os.unlink(extra)
        folder = os.path.dirname(path)
        if os.path.basename(folder).startswith(FOLDER_PREFIX):  # start_server's, now empty
            try:
                os.rmdir(folder)
            except OSError:
                pass
        _log(f"stopped after {served} jobs")


def _start(conn: socket.socket, server_fds: list[int], started_env: dict) -> tuple[int, str] | None:
    """Read a job from ``conn`` and fork its child; the child's pid and what it runs, or ``None``
    where the job was refused or its request was incomplete (it then runs in its own process)."""
    try:
        req, fds = _read_request(conn)
    except (OSError, ValueError) as err:
        _log(f"dropped a request: {err}")
        return None
    why = _compatible(req, started_env)
    if why is not None:
        for fd in fds:
            os.close(fd)
        _log(f"refused {_what(req)}: {why}")
        try:
            conn.sendall(f"refused {why}\n".encode())
        except OSError:
            pass
        return None
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(req, fds, conn, server_fds)
    for fd in fds:
        os.close(fd)
    return pid, _what(req)


def _what(req: dict) -> str:
    """The job a request runs, for the log: its stage and scene (or its job file)."""
    word = req["argv"][0] if req.get("argv") else ""
    if word.startswith("@"):
        return f"job {word[1:]}"
    try:
        data = json.loads(word)
        return f"{data['stage']} of scene {data['scene']}"
    except (ValueError, KeyError, TypeError):
        return "a job"


# -- the run's side (the Snakefile) ---------------------------------------------------------


def start_server(base: str, log_path: str, packages=None, own_slots: int = 0):
    """Start :func:`serve` for this run's jobs (``base``: the folder holding ``pipeline/``), with
    one thread for each numerical library (the rules' ``threads``); set
    ``$FLOORE_WARM_SOCKET`` for the jobs this process starts. ``packages``: the top-level
    packages the run's jobs import (:meth:`~pipeline.workflow.plan.Plan.imported_packages`);
    the server imports those of :data:`PACKAGES` (``None``: all of them), so that a run
    without the arm's control does not wait for python-control. ``own_slots``: how many jobs
    may run in their own processes, at once, while the server imports (the cores its import
    leaves idle, :func:`idle_cores`); the others wait for it. The server process, or ``None``
    where warm starts are off (``FLOORE_WARM=0``, not Linux)."""
    import subprocess
    import tempfile

    if not _enabled():
        return None
    chosen = [p for p in PACKAGES if packages is None or p.split(".")[0] in packages]
    remove_abandoned_folders(tempfile.gettempdir())
    folder = tempfile.mkdtemp(prefix=FOLDER_PREFIX)
    path = os.path.join(folder, "socket")
    env = dict(os.environ, **{name: "1" for name in THREAD_VARIABLES})
    env["PYTHONPATH"] = base + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    os.makedirs(os.path.dirname(log_path) or ".", exist_ok=True)
    import fcntl

    # the lock that tells jobs the server is starting: taken here, before any job can look, and
    # held by the server alone once this process closes its descriptor; and the one that tells
    # a later run that this folder is in use, held by the server and its children through the
    # descriptor they inherit, until the last of them ends (remove_abandoned_folders)
    starting = os.open(path + STARTING_SUFFIX, os.O_WRONLY | os.O_CREAT, 0o600)
    alive = os.open(path + ALIVE_SUFFIX, os.O_WRONLY | os.O_CREAT, 0o600)
    for k in range(own_slots):
        os.close(os.open(f"{path}{OWN_SLOT_SUFFIX}{k}", os.O_WRONLY | os.O_CREAT, 0o600))
    try:
        fcntl.flock(alive, fcntl.LOCK_SH)
        fcntl.flock(starting, fcntl.LOCK_EX)
        with open(log_path, "w", encoding="utf-8") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "pipeline.workflow.warm", path, str(starting), ",".join(chosen)],
                env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=log, pass_fds=(starting, alive),
            )  # fmt: skip
    finally:
        os.close(starting)
        os.close(alive)
    proc.socket_folder = folder
    os.environ[SOCKET_VARIABLE] = path
    return proc


def idle_cores(cores: int | None) -> int:
    """The cores of a run of ``cores`` (``None``: unknown) that the server's import leaves idle:
    those this process may run on, at most ``cores``, less the one the import takes."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 1
    return max(min(usable, cores or 1) - 1, 0)


def remove_abandoned_folders(parent: str) -> list[str]:
    """Remove the folders :func:`start_server` made under ``parent`` for this user whose server
    and children are all gone: a run killed with SIGKILL (or a server killed so) leaves its
    folder, which its server would have removed. A folder is abandoned when it is older than
    :data:`ABANDONED_AFTER_S` (a younger one's maker may not have locked it yet) and its lock
    of :data:`ALIVE_SUFFIX` is held by no process. A folder without that lock file (a server
    of another version's) is left alone. The folders removed."""
    import fcntl
    import shutil

    removed = []
    try:
        names = sorted(n for n in os.listdir(parent) if n.startswith(FOLDER_PREFIX))
    except OSError:
        return removed
    for name in names:
        folder = os.path.join(parent, name)
        try:
            info = os.lstat(folder)
        except OSError:
            continue
        if not os.path.isdir(folder) or os.path.islink(folder) or info.st_uid != os.getuid():
            continue
        if time.time() - info.st_mtime < ABANDONED_AFTER_S:
            continue
        try:
            fd = os.open(os.path.join(folder, "socket" + ALIVE_SUFFIX), os.O_RDONLY)
        except OSError:
            continue  # no lock to ask
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # held: its server, or a child of it, still lives
        finally:
            os.close(fd)
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def stop_server(proc) -> None:
    """Stop a server :func:`start_server` started (it finishes its running children) and wait
    for it, so that its CPU time counts as this process's children's."""
    if proc is None:
        return
    os.environ.pop(SOCKET_VARIABLE, None)
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.wait()
    import shutil

    shutil.rmtree(proc.socket_folder, ignore_errors=True)


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3, 4):
        raise SystemExit("usage: python -m pipeline.workflow.warm SOCKET_PATH [STARTING_FD [PACKAGE,...]]")
    chosen = tuple(filter(None, sys.argv[3].split(","))) if len(sys.argv) == 4 else PACKAGES
    serve(sys.argv[1], int(sys.argv[2]) if len(sys.argv) >= 3 else None, chosen)
    # the run waits for this process: skip tearing down the packages it imported (0.8 s)
    sys.stderr.flush()
    os._exit(0)
