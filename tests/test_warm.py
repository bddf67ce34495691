"""The warm start (pipeline/workflow/warm.py): a job run in a child of the server ends as it
would in its own process (status, streams, outputs), sees its own folder, environment and
code, and dies with its process; jobs the server cannot run as themselves run on their own."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from pipeline.workflow import warm
from tests.conftest import ROOT

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="warm starts are for Linux")

#: a stage module for these tests: what the job's process sees, a failure, a signal, a long run
PROBE = '''
import json, os, sys, time
from types import SimpleNamespace

from pipeline.errors import InputFileError

STAGES = tuple(SimpleNamespace(name=n, config={}, run=f"probe_stage:{n}") for n in ("probe", "fails", "killed", "slow", "nap", "threaded"))


def probe(job):
    import pipeline

    job.outputs.out.write_text(json.dumps({
        "pid": os.getpid(), "ppid": os.getppid(), "cwd": os.getcwd(), "marker": os.environ.get("PROBE_MARKER"),
        "umask": os.umask(0o022), "pipeline": pipeline.__file__, "argv0": sys.argv[0],
    }))
    print("probe says hello", file=sys.stderr)


def fails(job):
    job.outputs.out.write_text("partial")
    raise InputFileError(f"{job.inputs.src}: not a probe file")


def killed(job):
    os.kill(os.getpid(), 9)


def slow(job):
    job.outputs.out.write_text(str(os.getpid()))
    time.sleep(60)


def nap(job):
    job.outputs.out.write_text(str(os.getpid()))
    time.sleep(2)
    job.outputs.out.with_suffix(".done").write_text("done")


def threaded(job):
    import threading

    def late():
        time.sleep(0.5)
        job.outputs.out.write_text("written by a thread")

    threading.Thread(target=late).start()
'''


def job(stage: str, out: Path, src: Path | None = None) -> str:
    return json.dumps(
        {"stage": stage, "module": "probe_stage", "scene": "t", "config": {}, "scene_fields": {}, "params": {},
         "inputs": {"src": None if src is None else str(src)}, "outputs": {"out": str(out)}}  # fmt: skip
    )


@pytest.fixture
def probe_path(tmp_path):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "probe_stage.py").write_text(textwrap.dedent(PROBE))
    return mods


@pytest.fixture
def server(tmp_path, monkeypatch):
    """A warm-start server for ROOT's package, ready; its process, socket and log."""
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log))
    path = os.environ[warm.SOCKET_VARIABLE]
    deadline = time.time() + 120
    while not os.path.exists(path) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert os.path.exists(path), f"the server never became ready: {log.read_text()}"
    yield proc, path, log
    warm.stop_server(proc)
    assert not os.path.exists(path)


def client_env(probe_path: Path, socket_path: str | None, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != warm.SOCKET_VARIABLE}
    env.update({name: "1" for name in warm.THREAD_VARIABLES}, PYTHONPATH=f"{ROOT}{os.pathsep}{probe_path}", CI="1")
    if socket_path is not None:
        env[warm.SOCKET_VARIABLE] = socket_path
    env.update(extra)
    return env


def run_job(text: str, cwd: Path, env: dict, **kw) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pipeline.workflow.run", text]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120, **kw)


def test_a_job_runs_in_a_child_of_the_server_as_in_its_own_process(server, probe_path, tmp_path):
    proc, path, log = server
    work = tmp_path / "work"
    work.mkdir()
    seen = {}
    for how, sock in (("warm", path), ("cold", None)):
        out = work / f"{how}.json"
        done = run_job(job("probe", out), work, client_env(probe_path, sock, PROBE_MARKER=how), preexec_fn=lambda: os.umask(0o027))
        assert done.returncode == 0, done.stderr
        assert "probe says hello" in done.stderr  # the child writes to the job's own streams
        assert "start (scene t)" in done.stderr and "done in" in done.stderr
        seen[how] = json.loads(out.read_text())
    warm_, cold = seen["warm"], seen["cold"]
    assert warm_["ppid"] == proc.pid  # run by the server
    assert cold["ppid"] != proc.pid
    for key in ("cwd", "umask", "pipeline", "argv0"):
        assert warm_[key] == cold[key], key
    assert (warm_["marker"], cold["marker"]) == ("warm", "cold")  # the job's own environment
    assert warm_["cwd"] == str(work) and warm_["umask"] == 0o027
    assert warm_["pipeline"] == str(ROOT / "pipeline" / "__init__.py")
    # the server imported every package and filled the caches of a first model and figure
    assert "not imported" not in log.read_text() and "caches filled" in log.read_text().splitlines()[0]


def test_a_failing_job_ends_as_in_its_own_process(server, probe_path, tmp_path):
    _, path, _ = server
    ends = {}
    for how, sock in (("warm", path), ("cold", None)):
        out = tmp_path / f"{how}.txt"
        done = run_job(job("fails", out, src=tmp_path / "x.csv"), tmp_path, client_env(probe_path, sock))
        assert not out.exists()  # no partial output
        ends[how] = (done.returncode, done.stderr.strip().splitlines()[-1])
    assert ends["warm"] == ends["cold"] == (1, f"ERROR fails: {tmp_path / 'x.csv'}: not a probe file")


def test_a_child_killed_by_a_signal_fails_its_job(server, probe_path, tmp_path):
    _, path, _ = server
    done = run_job(job("killed", tmp_path / "o"), tmp_path, client_env(probe_path, path))
    assert done.returncode == 128 + signal.SIGKILL
    assert "killed by SIGKILL" in done.stderr


def test_killing_the_jobs_process_kills_its_child(server, probe_path, tmp_path):
    _, path, _ = server
    out = tmp_path / "pid.txt"
    cmd = [sys.executable, "-m", "pipeline.workflow.run", job("slow", out)]
    client = subprocess.Popen(cmd, cwd=tmp_path, env=client_env(probe_path, path), stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while not (out.exists() and out.read_text()) and time.time() < deadline:
        time.sleep(0.05)
    child = int(out.read_text())
    assert child != client.pid
    client.send_signal(signal.SIGTERM)
    client.wait(timeout=10)
    deadline = time.time() + 10
    while Path(f"/proc/{child}").exists() and time.time() < deadline:
        time.sleep(0.05)
    assert not Path(f"/proc/{child}").exists(), "the job's child outlived its process"


@pytest.mark.parametrize("setting", [{"OMP_NUM_THREADS": "2"}, {"OPENBLAS_NUM_THREADS": "4"}])
def test_a_job_with_other_thread_settings_runs_in_its_own_process(server, probe_path, tmp_path, setting):
    proc, path, log = server
    out = tmp_path / "o.json"
    done = run_job(job("probe", out), tmp_path, client_env(probe_path, path, **setting))
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["ppid"] != proc.pid
    name = next(iter(setting))
    assert f"refused probe of scene t: the job's {name}={setting[name]} is not the server's 1" in log.read_text()


def test_warm_starts_turned_off_run_the_job_in_its_own_process(server, probe_path, tmp_path):
    proc, path, _ = server
    out = tmp_path / "o.json"
    done = run_job(job("probe", out), tmp_path, client_env(probe_path, path, FLOORE_WARM="0"))
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["ppid"] != proc.pid


def test_the_server_stops_when_the_run_that_started_it_is_gone(tmp_path):
    log = tmp_path / "warm.log"
    starter = textwrap.dedent(f"""
        import os, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from pipeline.workflow import warm
        proc = warm.start_server({str(ROOT)!r}, {str(log)!r})
        path = os.environ[warm.SOCKET_VARIABLE]
        while not os.path.exists(path):
            time.sleep(0.05)
        print(path, flush=True)
        os._exit(0)  # gone without stopping it
    """)
    done = subprocess.run([sys.executable, "-c", starter], capture_output=True, text=True, timeout=120)
    path = done.stdout.strip()
    assert path, done.stderr
    deadline = time.time() + 10
    while "stopped after 0 jobs" not in log.read_text() and time.time() < deadline:
        time.sleep(0.1)
    assert "stopped after 0 jobs" in log.read_text()
    assert not os.path.exists(path)


def test_a_stopped_server_without_jobs_ends_without_waiting_again(tmp_path):
    # the run waits for the server to end: once SIGTERM has come and no child runs, the server
    # must not enter its event wait again (each wait lasts up to half a second)
    log = tmp_path / "warm.log"
    sock = tmp_path / "socket"
    script = textwrap.dedent(f"""
        import selectors, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        stopped, waits_after = [], []
        _signal = signal.signal
        def signal_(num, handler):  # the server's SIGTERM handler, seen to have run
            if num == signal.SIGTERM and callable(handler):
                inner = handler
                def handler(*a):
                    stopped.append(True)
                    inner(*a)
            return _signal(num, handler)
        signal.signal = signal_
        class Selector(selectors.DefaultSelector):
            def select(self, timeout=None):
                if stopped:
                    waits_after.append(timeout)
                return super().select(timeout)
        selectors.DefaultSelector = Selector
        from pipeline.workflow import warm
        warm.serve({str(sock)!r}, None, ("numpy",))
        print("waits after the stop:", len(waits_after), flush=True)
    """)
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=err, text=True)
        deadline = time.time() + 120
        while not sock.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        assert sock.exists(), log.read_text()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    assert "stopped after 0 jobs" in log.read_text()
    assert out.strip() == "waits after the stop: 0"
    assert not sock.exists()


def test_a_job_that_would_import_another_copy_of_a_package_runs_in_its_own_process(server, probe_path, tmp_path):
    proc, path, log = server
    other = tmp_path / "other"
    (other / "skimage").mkdir(parents=True)
    (other / "skimage" / "__init__.py").write_text("")
    out = tmp_path / "o.json"
    env = client_env(probe_path, path)
    env["PYTHONPATH"] = f"{other}{os.pathsep}{env['PYTHONPATH']}"
    done = run_job(job("probe", out), tmp_path, env)
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["ppid"] != proc.pid
    assert f"the job would import skimage from {other / 'skimage' / '__init__.py'}" in log.read_text()


def test_a_server_stopped_before_it_is_ready_ends_at_once(tmp_path, monkeypatch):
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log))
    path = os.environ[warm.SOCKET_VARIABLE]
    warm.stop_server(proc)
    assert proc.returncode == -signal.SIGTERM  # killed while importing, not after serving
    assert "ready" not in log.read_text()
    assert not os.path.exists(path)


def _napping_job(path: str, probe_path: Path, tmp_path: Path, stage: str = "nap"):
    """A job's process started for the server at ``path``, once its child has started napping
    (it wrote its pid; ``nap``: for 2 s, ``slow``: 60 s): the process and the file the child
    writes."""
    out = tmp_path / "pid.txt"
    cmd = [sys.executable, "-m", "pipeline.workflow.run", job(stage, out)]
    client = subprocess.Popen(cmd, cwd=tmp_path, env=client_env(probe_path, path), stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out.exists() and out.read_text()) and time.time() < deadline:
        time.sleep(0.02)
    return client, out


def test_a_job_whose_server_is_lost_fails_only_after_its_child_ends(server, probe_path, tmp_path):
    proc, path, _ = server
    client, out = _napping_job(path, probe_path, tmp_path)
    proc.kill()  # the server is lost while the child runs
    _, err = client.communicate(timeout=60)
    assert client.returncode == 1
    assert "outcome is unknown" in err
    assert out.with_suffix(".done").exists()  # the job's process ended only after its child


def test_jobs_waiting_for_a_server_that_stops_run_in_their_own_process(server, probe_path, tmp_path):
    proc, path, _ = server
    os.kill(proc.pid, signal.SIGSTOP)  # the jobs connect while the server cannot take them
    outs = [tmp_path / f"o{k}.json" for k in range(3)]
    cmd = [sys.executable, "-m", "pipeline.workflow.run"]
    clients = [subprocess.Popen([*cmd, job("probe", o)], cwd=tmp_path, env=client_env(probe_path, path), stderr=subprocess.PIPE, text=True) for o in outs]
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGTERM)
    os.kill(proc.pid, signal.SIGCONT)
    for c, o in zip(clients, outs):
        _, err = c.communicate(timeout=120)
        assert c.returncode == 0, err
        assert json.loads(o.read_text())["cwd"] == str(tmp_path)  # each ran once, warm or on its own


def test_the_threads_a_job_starts_finish_before_its_child_ends(server, probe_path, tmp_path):
    proc, path, _ = server
    out = tmp_path / "o.txt"
    done = run_job(job("threaded", out), tmp_path, client_env(probe_path, path))
    assert done.returncode == 0, done.stderr
    assert out.read_text() == "written by a thread"


def test_a_job_started_before_the_server_is_ready_waits_for_it(tmp_path, probe_path, monkeypatch):
    """The first jobs of a run find the server still importing: they wait for it and run in its
    children, instead of importing the same packages beside it."""
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log))
    path = os.environ[warm.SOCKET_VARIABLE]
    try:
        assert not os.path.exists(path) and warm._starting(path)  # importing: seconds, not ready
        out = tmp_path / "o.json"
        done = run_job(job("probe", out), tmp_path, client_env(probe_path, path))
        assert done.returncode == 0, done.stderr
        assert json.loads(out.read_text())["ppid"] == proc.pid  # run by the server's child
        assert not warm._starting(path)  # ready: the lock is released
    finally:
        warm.stop_server(proc)


def test_while_the_server_starts_a_job_takes_a_free_slot_and_the_others_wait(tmp_path, probe_path, monkeypatch):
    """With one slot (a run on 2 cores: the server's import takes the other), a job started
    while the server imports runs in its own process at once; the next one, the slot taken,
    waits for the server and runs in its child. The slot is free again once the first job's
    process has ended."""
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log), own_slots=1)
    path = os.environ[warm.SOCKET_VARIABLE]
    os.kill(proc.pid, signal.SIGSTOP)  # still importing, whatever this machine's speed
    try:
        assert warm._starting(path)
        first, pid_file = _napping_job(path, probe_path, tmp_path, "slow")  # holds the slot for 60 s
        assert int(pid_file.read_text()) == first.pid  # in its own process
        os.kill(proc.pid, signal.SIGCONT)
        out = tmp_path / "o.json"
        done = run_job(job("probe", out), tmp_path, client_env(probe_path, path))
        assert done.returncode == 0, done.stderr
        assert json.loads(out.read_text())["ppid"] == proc.pid  # waited, then ran in the server's child
        assert not warm._take_own_slot(path)  # still held by the first job
        first.kill()
        first.communicate(timeout=60)
        assert warm._take_own_slot(path)  # released with its process
        assert not warm._take_own_slot(path)  # the only slot, now held by this process
    finally:
        warm._release_own_slot()
        os.kill(proc.pid, signal.SIGCONT)
        warm.stop_server(proc)


@pytest.mark.parametrize(("cores", "usable", "idle"), [(2, 2, 1), (8, 2, 1), (2, 8, 1), (6, 8, 5), (1, 8, 0), (None, 8, 0), (4, 1, 0)])
def test_the_slots_are_the_run_cores_the_import_leaves_idle(monkeypatch, cores, usable, idle):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(usable)), raising=False)
    assert warm.idle_cores(cores) == idle


def test_a_job_whose_server_dies_while_starting_runs_in_its_own_process(tmp_path, probe_path, monkeypatch):
    """A server that dies before it is ready releases its lock with it: a job waiting for it, or
    starting after, runs in its own process at once rather than after the wait's limit."""
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log))
    path = os.environ[warm.SOCKET_VARIABLE]
    try:
        out = tmp_path / "o.json"
        cmd = [sys.executable, "-m", "pipeline.workflow.run", job("probe", out)]
        client = subprocess.Popen(cmd, cwd=tmp_path, env=client_env(probe_path, path), stderr=subprocess.PIPE, text=True)
        time.sleep(0.3)
        proc.kill()
        proc.wait()
        t0 = time.monotonic()
        _, err = client.communicate(timeout=60)
        assert client.returncode == 0, err
        assert time.monotonic() - t0 < warm.WAIT_S / 2
        assert json.loads(out.read_text())["pid"] == client.pid  # the job's own process ran it
        assert not warm._starting(path)
        again = run_job(job("probe", tmp_path / "o2.json"), tmp_path, client_env(probe_path, path))
        assert again.returncode == 0 and json.loads((tmp_path / "o2.json").read_text())["ppid"] != proc.pid
    finally:
        warm.stop_server(proc)


def test_a_server_imports_only_the_packages_of_its_run(tmp_path, probe_path, monkeypatch):
    """A server started for a run whose jobs import only NumPy and pydantic imports those of its
    list and not the others (python-control, OpenCV), and still runs a job as its own process
    would."""
    log = tmp_path / "warm.log"
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    proc = warm.start_server(str(ROOT), str(log), {"numpy", "pydantic"})
    path = os.environ[warm.SOCKET_VARIABLE]
    try:
        deadline = time.time() + 120
        while not os.path.exists(path) and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        imported = set(json.loads(Path(f"{path}.packages").read_text()))
        assert {"numpy", "pydantic"} <= imported and not {"control", "cv2", "skimage"} & imported
        out = tmp_path / "o.json"
        done = run_job(job("probe", out), tmp_path, client_env(probe_path, path))
        assert done.returncode == 0, done.stderr
        assert json.loads(out.read_text())["ppid"] == proc.pid
    finally:
        warm.stop_server(proc)


@pytest.fixture
def short_tmp(tmp_path, monkeypatch):
    """A temporary folder of a short path (a Unix socket's path has at most 107 bytes), where
    start_server makes its folders (made after tmp_path, which stays where pytest keeps it)."""
    parent = tempfile.mkdtemp(prefix="fw")
    monkeypatch.setattr(tempfile, "tempdir", parent)
    yield parent
    shutil.rmtree(parent, ignore_errors=True)


def _ready(proc, path: str, log: Path) -> None:
    deadline = time.time() + 120
    while not os.path.exists(path) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert os.path.exists(path), f"the server never became ready: {log.read_text()}"


def _age(parent: str) -> None:
    """Every folder under ``parent`` made older than ABANDONED_AFTER_S (as a killed run's is by
    the time another run starts)."""
    past = time.time() - warm.ABANDONED_AFTER_S - 5
    for name in os.listdir(parent):
        os.utime(os.path.join(parent, name), (past, past))


def test_the_folder_of_a_killed_server_is_removed_by_the_next_start(short_tmp, tmp_path, probe_path, monkeypatch):
    """A server killed with SIGKILL (a killed run) leaves its socket's folder; the next
    start_server removes it, and not the folder of a server that lives, ready or starting, or
    of a child that still runs a job after its server was killed."""
    monkeypatch.delenv("FLOORE_WARM", raising=False)
    killed = warm.start_server(str(ROOT), str(tmp_path / "killed.log"))
    _ready(killed, os.environ[warm.SOCKET_VARIABLE], tmp_path / "killed.log")
    killed.kill()
    killed.wait()
    lost = warm.start_server(str(ROOT), str(tmp_path / "lost.log"))  # killed while its child runs a job
    lost_path = os.environ[warm.SOCKET_VARIABLE]
    _ready(lost, lost_path, tmp_path / "lost.log")
    client, pid_file = _napping_job(lost_path, probe_path, tmp_path, "slow")  # outlives the next starts
    lost.kill()
    lost.wait()
    ready = warm.start_server(str(ROOT), str(tmp_path / "ready.log"))
    _ready(ready, os.environ[warm.SOCKET_VARIABLE], tmp_path / "ready.log")
    assert os.path.isdir(killed.socket_folder)  # too young to tell from one whose maker is locking it
    _age(short_tmp)
    starting = warm.start_server(str(ROOT), str(tmp_path / "starting.log"))  # removes the killed one's folder
    try:
        assert not os.path.exists(killed.socket_folder)
        for proc in (lost, ready, starting):
            assert os.path.isdir(proc.socket_folder)
        os.kill(int(pid_file.read_text()), signal.SIGKILL)
        client.communicate(timeout=60)  # the lost server's child has ended: its folder is abandoned now
        _age(short_tmp)
        assert warm.remove_abandoned_folders(short_tmp) == [lost.socket_folder]
        assert os.path.isdir(ready.socket_folder) and os.path.isdir(starting.socket_folder)
    finally:
        for proc in (ready, starting):
            warm.stop_server(proc)
    assert os.listdir(short_tmp) == []


def test_only_an_old_folder_with_a_lock_no_process_holds_is_removed(short_tmp):
    """A young folder (its maker may be about to lock it) is left, however its lock stands; a
    folder without the lock file (another version's server) is never removed, nor another
    user's, nor a file of the right name; an old one whose lock nobody holds is."""
    def made(name: str, lock: bool) -> Path:
        folder = Path(short_tmp, warm.FOLDER_PREFIX + name)
        folder.mkdir()
        if lock:
            (folder / ("socket" + warm.ALIVE_SUFFIX)).write_text("")
        return folder

    young, unlocked, theirs = made("young", True), made("unlocked", False), made("theirs", True)
    (Path(short_tmp) / (warm.FOLDER_PREFIX + "file")).write_text("not a folder")
    try:
        os.chown(theirs, os.getuid() + 1, -1)  # only where this user may (as root)
    except PermissionError:
        shutil.rmtree(theirs)
    assert warm.remove_abandoned_folders(short_tmp) == []
    _age(short_tmp)
    old = made("old", True)
    past = time.time() - warm.ABANDONED_AFTER_S - 5
    os.utime(old, (past, past))
    os.utime(young, None)  # young again
    assert warm.remove_abandoned_folders(short_tmp) == [str(old)]
    expected = {young.name, unlocked.name, warm.FOLDER_PREFIX + "file"} | ({theirs.name} if theirs.exists() else set())
    assert set(os.listdir(short_tmp)) == expected
