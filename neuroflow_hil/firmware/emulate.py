"""Run the board firmware without a board: under QEMU or as the host port, with the analog bridge.

    from neuroflow_hil.firmware.emulate import emulated_board

    with emulated_board(kind="qemu", seed=1) as url:      # "socket://127.0.0.1:PORT"
        with open_chip(url) as chip: ...
    with emulated_board(kind="host", seed=1) as url:      # "/dev/pts/N": open as serial://PATH
        ...

On entry it builds the firmware if needed (`make -C firmware/ports/<port>`), starts the analog
bridge (the simulated chip, same seed and calibration as `sim://`), starts the firmware, waits
until the firmware answers a protocol HELLO, and yields the URL to connect to. On exit, and
also when the calling process is killed outright (SIGKILL), the firmware process group is
killed: a small guard process holds a pipe from the caller and kills the group when the pipe
breaks.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tty
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neuroflow_hil.driver.boards import find_board_file, load_board
from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError
from neuroflow_hil.firmware import boardgen
from neuroflow_hil.firmware.bridge import BridgeServer
from neuroflow_hil.firmware.bridge_pipe import PipeConnection, serve_pipes

PACKAGE = Path(__file__).resolve().parent.parent
REPO = PACKAGE.parent
FIRMWARE = REPO / "firmware"
INSTALLED_FIRMWARE = PACKAGE / "_firmware"
KINDS = ("qemu", "host")
LINKS = ("uart", "eth", "eth-tcp")
CPUS = {"cortex-m3": "mps2-an385", "cortex-m4": "mps2-an386"}

# The protocol's HELLO request (seq 0) on the wire, with a leading delimiter that flushes
# whatever the firmware's receiver holds; see firmware/vectors/frames.json "hello_request".
HELLO_WIRE = bytes.fromhex("00" "03010101010105b65bfe4700")
HELLO_REPLY_TYPE = 0x81

# Guard process: waits for its stdin to close; unless told "done" first, kills the group.
_GUARD = (
    "import os,shutil,signal,sys\n"
    "line=sys.stdin.readline()\n"
    "if line.strip()!='done':\n"
    "    try: os.killpg(int(sys.argv[1]),signal.SIGKILL)\n"
    "    except OSError: pass\n"
    "    for d in sys.argv[2:]: shutil.rmtree(d, ignore_errors=True)\n"
)


def firmware_dir() -> Path:
    """The firmware sources: the installed package's copy (a wheel's `_firmware/`), else the
    source checkout's `firmware/`."""
    for candidate in (INSTALLED_FIRMWARE, FIRMWARE):
        if (candidate / "core").is_dir():
            return candidate
    raise ConfigError(f"firmware sources not found (looked in {INSTALLED_FIRMWARE} and "
                      f"{FIRMWARE}); reinstall the package")


def build_root(fw: Path | None = None) -> Path:
    """Where firmware builds go: `NEUROFLOW_HIL_FIRMWARE_BUILD` if set, a checkout's
    `firmware/build/`, or for an installed package (whose folder may be read-only) the user
    cache, one folder per content of the installed sources (their files keep the wheel's fixed
    timestamps, so make alone could not tell an upgrade)."""
    fw = firmware_dir() if fw is None else fw
    chosen = os.environ.get("NEUROFLOW_HIL_FIRMWARE_BUILD")
    if chosen:
        return Path(chosen).expanduser().resolve()
    if fw == FIRMWARE:
        return fw / "build"
    digest = hashlib.sha256()
    for path in sorted(p for p in fw.rglob("*") if p.is_file()):
        digest.update(path.relative_to(fw).as_posix().encode() + b"\0" + path.read_bytes())
    xdg = os.environ.get("XDG_CACHE_HOME")
    cache = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return cache / "neuroflow-hil" / f"firmware-{digest.hexdigest()[:12]}"


def make_variables(board_file: Path, build_dir: Path) -> list[str]:
    """The make variables every firmware build is given, so the Makefiles need not know where
    the package, its board files and its Python are."""
    return [f"BUILD={build_dir}", f"BOARD_FILE={board_file.resolve()}",
            f"BOARDGEN={Path(boardgen.__file__).resolve()}", f"PYTHON={sys.executable}"]


def build(
    port: str = "qemu-mps2", cpu: str = "cortex-m3", quiet: bool = True,
    realtime_timer: bool = False, board: str | Path | None = None,
    bridge_semihosting: bool = False,
) -> Path:
    """Build a port's firmware image with make (a no-op when up to date); returns its path.

    `board` (name or TOML file) is the board whose generated header the image is built with
    (default: the port's own board); other boards build in their own folder.
    `realtime_timer` builds the qemu-mps2 image whose pulse timer is the CMSDK TIMER0 in real
    (emulated) time instead of virtual time; `bridge_semihosting` the qemu-mps2 image that
    reaches the analog bridge through semihosting pipes instead of UART1."""
    fw = firmware_dir()
    root = build_root(fw)
    default_board = {"qemu-mps2": "qemu-mps2", "stm32g4": "neuroflow-r1", "host": "qemu-mps2"}
    board_file = find_board_file(board if board is not None else default_board.get(port, ""))
    if load_board(board_file).hardware is None:
        raise ConfigError(f"board {board_file.stem!r} has no hardware tables ([mcu], [dac], ...) "
                          "to build firmware for")
    custom = board is not None and board_file.resolve() != find_board_file(
        default_board.get(port, "")).resolve()
    tag = ""
    if custom:
        # keyed by content: the same board file reuses its build, a changed one rebuilds
        digest = hashlib.sha1(board_file.read_bytes()).hexdigest()[:8]
        tag = f"-{board_file.stem}-{digest}"
    if port == "host":
        build_dir = root / f"host{tag}" if custom else root
        out = build_dir / "host" / "nf_host"
        args = ["make", "-C", str(fw), "host", *make_variables(board_file, build_dir)]
    else:
        name = (f"qemu-mps2-{cpu}" if port == "qemu-mps2" else port) + tag
        name += "-rt" if realtime_timer else ""
        name += "-sh" if bridge_semihosting else ""
        out = root / name / "firmware.elf"
        args = ["make", "-C", str(fw / "ports" / port), *make_variables(board_file, out.parent)]
        if port == "qemu-mps2":
            args.append(f"CPU={cpu}")
            defines = ["-DNF_QEMU_REALTIME_TIMER"] * realtime_timer
            defines += ["-DNF_BRIDGE_SEMIHOSTING"] * bridge_semihosting
            if defines:
                args.append("EXTRA_CFLAGS=" + " ".join(defines))
    res = subprocess.run(args, capture_output=quiet, text=True)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout or "").strip().splitlines()[-5:] if quiet else []
        raise ChipConnectionError(f"firmware build failed ({' '.join(args)}): " + " | ".join(tail))
    if not out.is_file():
        raise ChipConnectionError(f"firmware build did not produce {out}")
    return out


def free_port() -> int:
    """A TCP port that was free a moment ago (the caller retries if it is taken by then)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _decode_cobs(data: bytes) -> bytes:
    from cobs import cobs

    return cobs.decode(data)


def _is_hello_reply(frame: bytes) -> bool:
    try:
        body = _decode_cobs(frame)
    except Exception:
        return False
    if len(body) < 10 or body[1] != HELLO_REPLY_TYPE:
        return False
    return zlib.crc32(body[:-4]) == int.from_bytes(body[-4:], "little")


def _hello_over(read_some, write, deadline: float) -> bool:
    """Send HELLO until a HELLO reply comes back or the deadline passes."""
    buf = b""
    next_send = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_send:
            write(HELLO_WIRE)
            next_send = time.monotonic() + 0.5
        buf += read_some(0.05)
        while b"\x00" in buf:
            frame, buf = buf.split(b"\x00", 1)
            if frame and _is_hello_reply(frame):
                return True
    return False


class _Guard:
    """Kills a process group (and removes `folders`) if this process dies before `release()`."""

    def __init__(self, pgid: int, folders: tuple[str, ...] = ()) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _GUARD, str(pgid), *folders], stdin=subprocess.PIPE,
            text=True, start_new_session=True,
        )

    def release(self) -> None:
        if self.proc.stdin:
            with contextlib.suppress(OSError):
                self.proc.stdin.write("done\n")
                self.proc.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=3)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)


def _start(
    cmd: list[str], folders: tuple[str, ...] = (), **kw
) -> tuple[subprocess.Popen, _Guard]:
    proc = subprocess.Popen(cmd, start_new_session=True, **kw)
    return proc, _Guard(proc.pid, folders)


def _stderr_tail(proc: subprocess.Popen) -> str:
    if proc.stderr is None or proc.poll() is None:
        return ""
    return " | ".join(proc.stderr.read().decode(errors="replace").strip().splitlines()[-3:])


def _qemu_cmd(elf: Path, machine: str, port: int, bridge_port: int) -> list[str]:
    return [
        "qemu-system-arm", "-M", machine, "-display", "none", "-monitor", "none",
        "-kernel", str(elf),
        "-serial", f"tcp:127.0.0.1:{port},server=on,wait=off,nodelay=on",
        "-serial", f"tcp:127.0.0.1:{bridge_port},nodelay=on",
    ]


def _qemu_eth_cmd(
    elf: Path, machine: str, where: Path | int, pipes: tuple[int, int]
) -> list[str]:
    """The host link on the LAN9118, the bridge on two inherited pipes. `where`: a Unix socket
    path (unlike QEMU's TCP backends it has no Nagle wait for pipelined replies) or a TCP
    port on 127.0.0.1."""
    to_bridge, from_bridge = pipes
    nic = (
        ["-netdev", f"stream,id=host0,server=on,addr.type=unix,addr.path={where}",
         "-net", "nic,netdev=host0,model=lan9118"]
        if isinstance(where, Path) else ["-nic", f"socket,listen=127.0.0.1:{where},model=lan9118"]
    )
    return [
        "qemu-system-arm", "-M", machine, "-display", "none", "-monitor", "none",
        "-kernel", str(elf),
        "-semihosting-config",
        f"enable=on,target=native,arg=nf,arg=/proc/self/fd/{to_bridge},"
        f"arg=/proc/self/fd/{from_bridge}",
        "-serial", "null",
        *nic,
    ]


@contextlib.contextmanager
def _qemu(
    bridge: BridgeServer | _BridgeProcess, cpu: str, timeout_s: float, realtime_timer: bool,
    board: str | Path,
) -> Iterator[tuple[str, int]]:
    if cpu not in CPUS:
        raise ConfigError(f"unknown CPU {cpu!r}; choose one of {', '.join(CPUS)}")
    elf = build("qemu-mps2", cpu, realtime_timer=realtime_timer, board=board)
    for _attempt in range(5):
        port = free_port()
        proc, guard = _start(_qemu_cmd(elf, CPUS[cpu], port, bridge.port),
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
        try:
            if _wait_tcp_hello(proc, port, timeout_s):
                yield f"socket://127.0.0.1:{port}", proc.pid
                return
            err = _stderr_tail(proc)
            if "in use" not in err:
                err = "; ".join(filter(None, [err, *bridge.errors[-2:]]))
                raise ChipConnectionError(
                    f"firmware under QEMU did not answer HELLO within {timeout_s:g} s"
                    + (f": {err}" if err else "")
                )
        finally:
            _kill_group(proc)
            guard.release()
    raise ChipConnectionError("could not find a free TCP port for QEMU's UART")


@contextlib.contextmanager
def _qemu_eth(
    bridge: BridgeServer | _BridgeProcess, pipes: tuple[int, int], cpu: str, timeout_s: float,
    realtime_timer: bool, board: str | Path, tcp: bool = False,
) -> Iterator[tuple[str, int]]:
    if cpu not in CPUS:
        raise ConfigError(f"unknown CPU {cpu!r}; choose one of {', '.join(CPUS)}")
    elf = build("qemu-mps2", cpu, realtime_timer=realtime_timer, board=board,
                bridge_semihosting=True)
    folder = tempfile.TemporaryDirectory(prefix="nf-eth-")
    sock = Path(folder.name) / "eth.sock"
    where: Path | int = free_port() if tcp else sock
    address: str | tuple[str, int] = ("127.0.0.1", where) if tcp else str(sock)  # type: ignore[assignment]
    url = f"qemu-eth://127.0.0.1:{where}" if tcp else f"qemu-eth://{sock}"
    proc, guard = _start(_qemu_eth_cmd(elf, CPUS[cpu], where, pipes), (folder.name,),
                         pass_fds=pipes,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    for fd in pipes:  # QEMU holds them now; the bridge sees end of file when QEMU is gone
        os.close(fd)
    try:
        if not _wait_eth_hello(proc, address, timeout_s):
            err = "; ".join(filter(None, [_stderr_tail(proc), *bridge.errors[-2:]]))
            raise ChipConnectionError(
                f"firmware under QEMU did not answer HELLO on its Ethernet link within "
                f"{timeout_s:g} s" + (f": {err}" if err else "")
            )
        yield url, proc.pid
    finally:
        _kill_group(proc)
        guard.release()
        folder.cleanup()


def _wait_hello(proc: subprocess.Popen, connect: Callable[[], Any], timeout_s: float) -> bool:
    """Connect (retrying while the emulator starts listening) and say HELLO until it answers.
    `connect()` returns a link (`read_some`, `write`, `close`) or raises OSError /
    ChipConnectionError while there is nothing to connect to yet."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        try:
            link = connect()
        except (OSError, ChipConnectionError):
            time.sleep(0.02)
            continue
        try:
            return _hello_over(link.read_some, link.write, deadline)
        finally:
            link.close()
    return False


def _wait_eth_hello(
    proc: subprocess.Popen, address: str | tuple[str, int], timeout_s: float
) -> bool:
    from neuroflow_hil.protocol.eth_link import QemuEthLink

    return _wait_hello(proc, lambda: QemuEthLink(address, connect_timeout_s=0.5), timeout_s)


class _TcpProbe:
    """The bare socket the launcher says HELLO on before handing the URL out."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=0.5)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def read_some(self, t: float) -> bytes:
        r, _, _ = select.select([self.sock], [], [], t)
        return self.sock.recv(4096) if r else b""

    def write(self, data: bytes) -> None:
        self.sock.sendall(data)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()


def _wait_tcp_hello(proc: subprocess.Popen, port: int, timeout_s: float) -> bool:
    return _wait_hello(proc, lambda: _TcpProbe(port), timeout_s)


@contextlib.contextmanager
def _host(
    bridge: BridgeServer | _BridgeProcess, timeout_s: float, board: str | Path,
    bridge_fd: int | None = None,
) -> Iterator[tuple[str, int]]:
    exe = build("host", board=board)
    where = ["--bridge-fd", str(bridge_fd)] if bridge_fd is not None else ["--bridge",
                                                                            str(bridge.port)]
    with _on_pty([str(exe), *where], timeout_s, "host-port firmware", lambda: bridge.errors,
                 (bridge_fd,) if bridge_fd is not None else ()) as found:
        yield found


@contextlib.contextmanager
def _host_inproc(
    seed: int, calibration: str | Path | None, board: str | Path, timeout_s: float
) -> Iterator[tuple[str, int]]:
    exe = build("host", board=board)
    library = exe.with_name("libnf_host.so")
    if not library.is_file():
        raise ChipConnectionError(f"firmware build did not produce {library}")
    cmd = [sys.executable, "-m", "neuroflow_hil.firmware.host_inproc", "--board", str(board),
           "--seed", str(seed), "--library", str(library)]
    if calibration:
        cmd += ["--calibration", str(calibration)]
    with _on_pty([*cmd, "--", "--stdio"], timeout_s, "host-port firmware (bridge in process)",
                 list) as found:
        yield found


@contextlib.contextmanager
def _on_pty(
    cmd: list[str], timeout_s: float, what: str, errors: Callable[[], list[str]],
    pass_fds: tuple[int, ...] = (),
) -> Iterator[tuple[str, int]]:
    """Start a firmware process speaking on a new pty (its master as stdin/stdout), wait for
    its HELLO, yield (pty path, pid); `pass_fds` are handed over and closed here."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    proc, guard = _start(cmd, stdin=master, stdout=master, stderr=subprocess.PIPE,
                         pass_fds=pass_fds)
    os.close(master)
    for fd in pass_fds:
        os.close(fd)  # the firmware's end; the bridge sees end of file when it exits
    try:
        def read_some(t: float) -> bytes:
            r, _, _ = select.select([slave], [], [], t)
            return os.read(slave, 4096) if r else b""

        if not _hello_over(read_some, lambda b: os.write(slave, b), time.monotonic() + timeout_s):
            raise ChipConnectionError(
                f"{what} did not answer HELLO within {timeout_s:g} s"
                + "".join(f": {e}" for e in [_stderr_tail(proc), *errors()[-2:]] if e)
            )
        # the slave stays open here so the pty never hangs up between users
        yield path, proc.pid
    finally:
        _kill_group(proc)
        guard.release()
        os.close(slave)


class _BridgeProcess:
    """The bridge in a Python process of its own, so its CPU time and GIL are not the
    caller's (for benchmarks); no `board_model` to inspect."""

    board_model = None

    def __init__(
        self, board: str, seed: int, calibration: str | Path | None,
        pipes: tuple[int, int] | None = None,
    ) -> None:
        module = "bridge_pipe" if pipes else "bridge"
        args = [sys.executable, "-m", f"neuroflow_hil.firmware.{module}", "--board", str(board),
                "--seed", str(seed)]
        if calibration:
            args += ["--calibration", str(calibration)]
        if pipes:
            args += ["--fds", f"{pipes[0]},{pipes[1]}"]
        self._log = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - closed in stop()
        self.proc, self._guard = _start(args, stdout=subprocess.PIPE, stderr=self._log,
                                        text=True, pass_fds=pipes or ())
        line = self.proc.stdout.readline().strip() if self.proc.stdout else ""
        ready = "bridge serving pipes" if pipes else "bridge listening on "
        if not line.startswith(ready):
            self.stop()
            raise ChipConnectionError(f"analog bridge did not start: {self._tail() or line}")
        self.port = 0 if pipes else int(line.rsplit(":", 1)[1])

    def _tail(self) -> str:
        self._log.seek(0)
        return " | ".join(self._log.read().strip().splitlines()[-2:])

    @property
    def errors(self) -> list[str]:
        tail = self._tail()
        return [tail] if tail else []

    def stop(self) -> None:
        _kill_group(self.proc)
        self._guard.release()
        self._log.close()

    def __enter__(self) -> _BridgeProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass(frozen=True)
class Emulation:
    """A running emulated board: the chip URL, its analog bridge and the firmware's pid.

    `bridge` is the in-process `BridgeServer` (its `board_model` holds the pulse history and
    the largest gate voltage seen), or None when the bridge runs in its own process. The
    bridge hears the firmware on a second stream, so its state is certain to include a
    request's gate activity once the firmware has read something back after it (any READ,
    PULSE_READ or SWEEP reply)."""

    url: str
    bridge: BridgeServer | None
    pid: int
    kind: str
    bridge_pid: int | None = None


@contextlib.contextmanager
def emulation(
    kind: str = "qemu",
    seed: int = 0,
    calibration: str | Path | None = None,
    board: str | Path = "qemu-mps2",
    cpu: str = "cortex-m3",
    timeout_s: float = 30.0,
    bridge_process: bool = False,
    realtime_timer: bool = False,
    link: str = "uart",
    bridge_inproc: bool = False,
) -> Iterator[Emulation]:
    """Like `emulated_board`, but yields the `Emulation` (URL, bridge, firmware pid).

    `bridge_process=True` runs the analog bridge in its own process (benchmarks: the caller's
    CPU time then counts only the caller). `bridge_inproc=True` (host only) runs it inside the
    firmware's process (`host_inproc`: the host port as a library, the bridge a function
    call; the firmware pid's CPU then includes the bridge). `realtime_timer=True` (QEMU only)
    times pulses with the CMSDK TIMER0 in emulated real time instead of virtual time: widths
    then carry the emulator's latency."""
    if bridge_inproc:
        if kind != "host":
            raise ConfigError("the in-process bridge is for the host port only (kind host)")
        load_board(board)
        with _host_inproc(seed, calibration, board, timeout_s) as (url, pid):
            yield Emulation(url, None, pid, kind)
        return
    if kind not in KINDS:
        raise ConfigError(f"unknown emulated board kind {kind!r}; choose one of {', '.join(KINDS)}")
    if link not in LINKS or (link != "uart" and kind != "qemu"):
        raise ConfigError(
            f"unknown link {link!r} for kind {kind!r}; choose uart, or eth / eth-tcp (qemu)"
        )
    fw_pipes: tuple[int, int] | None = None
    bridge_pipes: tuple[int, int] | None = None
    host_end: int | None = None
    if link != "uart":
        to_bridge, from_fw = os.pipe()[::-1]
        from_bridge, to_fw = os.pipe()
        fw_pipes, bridge_pipes = (to_bridge, from_bridge), (from_fw, to_fw)
    elif kind == "host":
        # A connected Unix socket pair between the host-port firmware and the bridge: each
        # frame's bridge round trip skips the TCP stack (~25% of a frame's time here).
        fw_end, bridge_end = socket.socketpair()
        host_end, bridge_fd = fw_end.detach(), bridge_end.detach()
        bridge_pipes = (bridge_fd, bridge_fd)
    if bridge_process:
        load_board(board)  # a bad board name is the caller's one-line error, not the child's
        bridge_cm = _BridgeProcess(board, seed, calibration, bridge_pipes)
        for fd in set(bridge_pipes or ()):
            os.close(fd)
    else:
        bridge_cm = BridgeServer(load_board(board), seed=seed, calibration_path=calibration)
    with bridge_cm as bridge:
        if bridge_pipes and isinstance(bridge, BridgeServer):
            serve_pipes(bridge, PipeConnection(*bridge_pipes))
        if fw_pipes:
            runner = _qemu_eth(bridge, fw_pipes, cpu, timeout_s, realtime_timer, board,
                               tcp=link == "eth-tcp")
        elif kind == "qemu":
            runner = _qemu(bridge, cpu, timeout_s, realtime_timer, board)
        else:
            runner = _host(bridge, timeout_s, board, host_end)
        with runner as (url, pid):
            if isinstance(bridge, _BridgeProcess):
                yield Emulation(url, None, pid, kind, bridge.proc.pid)
            else:
                yield Emulation(url, bridge, pid, kind)


@contextlib.contextmanager
def emulated_board(
    kind: str = "qemu",
    seed: int = 0,
    calibration: str | Path | None = None,
    board: str | Path = "qemu-mps2",
    cpu: str = "cortex-m3",
    timeout_s: float = 30.0,
    bridge_process: bool = False,
    link: str = "uart",
) -> Iterator[str]:
    """Start the firmware (`kind` "qemu" or "host") with its analog bridge; yield its chip URL.

    `seed` and `calibration` choose the simulated chip exactly as in `sim://`; `board` (name or
    TOML file) is the board the firmware's header is generated from and whose analog parts
    the bridge emulates; `cpu` picks the QEMU machine
    (cortex-m3 = mps2-an385, cortex-m4 = mps2-an386). Everything started is stopped on exit.
    Use `emulation()` to also get the bridge (pulse history, maximum |V_gate|);
    `bridge_process=True` runs the bridge in its own process. `link="eth"` (QEMU only) puts
    the host link on the emulated Ethernet controller (URL `qemu-eth:///tmp/.../eth.sock`) and
    the analog bridge on semihosting pipes: per packet instead of per byte, ~10x faster.
    `link="eth-tcp"` is the same on QEMU's TCP backend (`qemu-eth://127.0.0.1:PORT`; frames
    go one at a time there, see `backends/qemu_eth.py`).
    """
    with emulation(kind, seed, calibration, board, cpu, timeout_s, bridge_process,
                   link=link) as em:
        yield em.url
