"""`neuroflow-hil instrument serve b1500` as a real subprocess, and a characterisation run
through it with the `characterize` and `runs` commands."""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

CLI = [sys.executable, "-m", "neuroflow_hil.cli"]
# PYTHONFAULTHANDLER: a server that does not stop is sent SIGABRT and prints every thread's stack.
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, env=ENV,
                          timeout=300)


@pytest.fixture()
def served(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    # Started as a shell starts a background job (SIGINT ignored on entry), so Ctrl-C and
    # `kill -INT` must still stop it: the server blocks the stop signals and waits for them.
    proc = subprocess.Popen(
        [*CLI, "instrument", "serve", "b1500", "--port", "0", "--chip", "sim://?rows=1&cols=1&seed=4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=ENV,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        assert proc.stdout is not None
        resource = proc.stdout.readline().strip()
        assert resource.startswith("TCPIP0::127.0.0.1::") and resource.endswith("::SOCKET"), (
            resource, proc.stderr.read() if proc.poll() is not None else "")
        yield proc, resource
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


def _stopped(proc: subprocess.Popen[str], what: str) -> tuple[int, str]:
    """The server's exit code and what it printed on stderr once it stops after `what` (with
    the stacks of its threads if it did not stop within 20 s)."""
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=10)
        pytest.fail(f"the server did not stop on {what} within 20 s:\n{err}")
    return proc.returncode, err


def _interrupt(proc: subprocess.Popen[str]) -> tuple[int, str]:
    """Ctrl-C the server (`_stopped`)."""
    proc.send_signal(signal.SIGINT)
    return _stopped(proc, "SIGINT")


def test_serve_prints_resource_and_stops_cleanly(served):
    proc, resource = served
    import pyvisa

    res = pyvisa.ResourceManager("@py").open_resource(
        resource, read_termination="\r\n", write_termination="\r\n", timeout=5000)
    assert "B1500A" in res.query("*IDN?")
    res.close()
    code, err = _interrupt(proc)
    assert code == 0 and "stopped" in err


def _connect_until(port: int, done: threading.Event) -> None:
    while not done.is_set():
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1):
            pass


def test_stops_while_clients_keep_connecting(tmp_path):
    """SIGINT while connections are being accepted (each starts a handler thread) still stops
    the server: a stop that lands inside a thread's start must not be lost."""
    for _ in range(3):
        proc = subprocess.Popen(
            [*CLI, "instrument", "serve", "b1500", "--port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=ENV,
        )
        assert proc.stdout is not None
        port = int(proc.stdout.readline().strip().split("::")[2])
        done = threading.Event()

        clients = [threading.Thread(target=_connect_until, args=(port, done), daemon=True)
                   for _ in range(4)]
        for c in clients:
            c.start()
        time.sleep(0.3)
        try:
            code, err = _interrupt(proc)
        finally:
            done.set()
        assert code == 0 and "stopped" in err and "Traceback" not in err


def test_characterisation_run_through_the_simulated_instrument(served, tmp_path):
    _, resource = served
    url = f"visa://{resource}"
    info = _run("info", "--chip", url, cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert "(visa backend)" in info.stdout and "A.06.01" in info.stdout  # analyzer firmware
    db = str(tmp_path / "runs.db")
    run = _run("characterize", "transfer", "--chip", url, "--db", db, "--no-progress",
               cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    shown = _run("runs", "show", "1", "--db", db, "--json", cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    rec = json.loads(shown.stdout)
    assert rec["status"] == "completed" and rec["chip_info"]["backend"] == "visa"
    assert "B1500A" in rec["instrument"]
    assert rec["figures"]["memory_window_v"] == pytest.approx(11.2, abs=1.0)


def test_user_mistakes_are_one_error_line(tmp_path):
    bad_chip = _run("instrument", "serve", "b1500", "--port", "0", "--chip", "sim://?bogus=1",
                    cwd=tmp_path)
    assert bad_chip.returncode == 2
    assert bad_chip.stderr.startswith("error: ") and "Traceback" not in bad_chip.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        taken = _run("instrument", "serve", "b1500", "--port", str(port), cwd=tmp_path)
    assert taken.returncode == 2 and taken.stderr.startswith("error: cannot listen")
    bad_visa = _run("info", "--chip", "visa://TCPIP0::127.0.0.1::1::SOCKET?timeout=1",
                    cwd=tmp_path)
    assert bad_visa.returncode == 2
    assert bad_visa.stderr.startswith("error: B1500 at TCPIP0::127.0.0.1::1::SOCKET")
    assert bad_visa.stderr.count("\n") == 1


def test_serve_with_matrix_and_variation_run(tmp_path):
    proc = subprocess.Popen(
        [*CLI, "instrument", "serve", "b1500", "--port", "0", "--matrix", "0",
         "--chip", "sim://?seed=4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=ENV,
    )
    try:
        assert proc.stdout is not None and proc.stderr is not None
        analyzer, matrix = proc.stdout.readline().strip(), proc.stdout.readline().strip()
        url = proc.stderr.readline().strip().removeprefix("chip URL: ")
        assert url == f"visa://{analyzer}?matrix={matrix}&rows=4&cols=4"
        db = str(tmp_path / "runs.db")
        run = _run("characterize", "variation", "--chip", url, "--db", db, "--no-progress",
                   cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        rec = json.loads(_run("runs", "show", "1", "--db", db, "--json", cwd=tmp_path).stdout)
        assert rec["figures"]["devices"] == 16
        assert 0.02 < rec["figures"]["spread_cv_mean"] < 0.4  # Fig. 2l: moderate spread
    finally:
        assert _interrupt(proc)[0] == 0


def test_client_killed_mid_run_resumes_on_the_same_instrument(served, tmp_path):
    """SIGKILL the characterisation client mid-endurance: every committed point stays, and
    `--resume` continues against the still-running instrument (whose device kept its state,
    as a real one does)."""
    import time

    from neuroflow_hil.characterization.store import RunStore

    _, resource = served
    db = tmp_path / "runs.db"
    args = ["characterize", "endurance", "--chip", f"visa://{resource}", "--db", str(db),
            "--cycles", "1000", "--read-every", "50", "--no-progress"]
    client = subprocess.Popen([*CLI, *args], cwd=tmp_path, env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while True:
        assert client.poll() is None, client.stderr.read() if client.stderr else ""
        assert time.monotonic() < deadline, "the run made no progress"
        if db.exists():
            with RunStore(db) as store:
                if store.list_runs() and store.last_step(1) >= 5:
                    break
        time.sleep(0.05)
    client.send_signal(signal.SIGKILL)
    client.wait(timeout=30)
    with RunStore(db) as store:
        kept = len(store.points(1))
        assert store.get_run(1).display_status == "interrupted"
        stopped = store.last_step(1)
    done = _run("characterize", "endurance", "--resume", "1", "--db", str(db), "--no-progress",
                cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    with RunStore(db) as store:
        assert store.integrity_check() == "ok"
        rec = store.get_run(1)
        assert rec.status == "completed" and "B1500A" in rec.instrument
        steps = store.points(1).step.tolist()
    assert len(steps) >= kept and max(steps) == 1000 and stopped + 1 in steps


def test_serve_log_shows_commands_and_replies(tmp_path):
    proc = subprocess.Popen(
        [*CLI, "instrument", "serve", "b1500", "--port", "0", "--log"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=ENV,
    )
    try:
        assert proc.stdout is not None
        resource = proc.stdout.readline().strip()
        import pyvisa

        res = pyvisa.ResourceManager("@py").open_resource(
            resource, read_termination="\r\n", write_termination="\r\n", timeout=5000)
        res.write("CN 2")
        assert res.query("ERRX?") == '+0,"No Error."'
        res.close()
    finally:
        err = _interrupt(proc)[1]
    assert "B1500A << CN 2\nB1500A << ERRX?\nB1500A >> +0,\"No Error.\"" in err


_TGKILL = {"x86_64": 234, "aarch64": 131}


@pytest.mark.skipif(platform.system() != "Linux" or platform.machine() not in _TGKILL,
                    reason="tgkill by number: Linux on x86-64 or arm64")
def test_stops_when_the_signal_lands_on_another_thread(tmp_path):
    """The kernel gives a process's SIGINT to any thread that does not block it, such as the
    numerical libraries' workers; the server must still stop. The signal is sent straight to
    one of its threads other than the main one (tgkill), as the kernel may choose to."""
    proc = subprocess.Popen([*CLI, "instrument", "serve", "b1500", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=ENV)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("TCPIP0::")
        others = sorted(int(t) for t in os.listdir(f"/proc/{proc.pid}/task") if int(t) != proc.pid)
        assert others  # at least the serving thread
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.syscall(_TGKILL[platform.machine()], proc.pid, others[-1],
                            signal.SIGINT) == 0, os.strerror(ctypes.get_errno())
        code, err = _stopped(proc, "a thread's SIGINT")
        assert code == 0 and "stopped" in err
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
