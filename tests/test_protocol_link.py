"""Frame layer over real ptys and sockets: resynchronisation after garbage, lost delimiters,
hang-ups, and the fault injector's statistics."""

from __future__ import annotations

import contextlib
import os
import socket
import threading

import numpy as np
import pytest
import serial

from neuroflow_hil.driver.errors import ChipConnectionError
from neuroflow_hil.protocol.faults import FaultRates, FaultyPort
from neuroflow_hil.protocol.framing import FrameChannel, encode_frame
from neuroflow_hil.protocol.link import (
    FdLink,
    PortLink,
    SocketLink,
    open_serial_link,
    raw_stream,
)


@pytest.fixture()
def pty_pair():
    """A real pty: the test plays the board on the master side, the link opens the slave."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    link = open_serial_link(path)
    yield master, link
    link.close()
    os.close(slave)
    with contextlib.suppress(OSError):
        os.close(master)


def test_serial_path_uses_descriptor_fast_path(pty_pair):
    _, link = pty_pair
    assert isinstance(link, FdLink)


def test_frames_survive_garbage_between_them(pty_pair):
    master, link = pty_pair
    ch = FrameChannel(link)
    bodies = [bytes([1, 0, 2]), bytes(range(256)) * 2, b"\xff" * 300, b"x"]
    # garbage: a non-COBS run ending in a delimiter, then a frame with a broken COBS code
    os.write(master, b"\x05\x01\x00" + b"\x09\x01\x02\x00")
    for b in bodies:
        os.write(master, encode_frame(b))
    got = [ch.recv(1.0) for _ in range(len(bodies) + 2)]
    assert got == [b"", b""] + bodies  # each damaged frame is reported, then skipped
    assert ch.bad_frames == 2
    assert ch.recv(0.01) is None


def test_lost_delimiter_costs_one_frame_not_the_stream(pty_pair):
    master, link = pty_pair
    ch = FrameChannel(link, gap_s=0.01)
    broken = encode_frame(b"first")[:-1]  # its delimiter is lost
    os.write(master, broken)
    assert ch.recv(1.0) == b""  # the silence inside the frame gives it up
    os.write(master, encode_frame(b"second"))
    assert ch.recv(1.0) == b"second"


def test_endless_garbage_does_not_grow_buffer(pty_pair):
    master, link = pty_pair
    ch = FrameChannel(link, max_encoded=512, gap_s=0.05)
    os.write(master, b"\x07" * 3000)
    results = []
    while (got := ch.recv(0.3)) is not None:  # until the garbage has all been thrown away
        results.append(got)
        assert len(ch._buf) <= 512 + 4096
    assert results and all(r == b"" for r in results)
    assert ch.bad_frames == len(results)
    os.write(master, encode_frame(b"ok"))
    assert ch.recv(1.0) == b"ok"


def test_hangup_is_a_connection_error(pty_pair):
    master, link = pty_pair
    os.close(master)
    with pytest.raises(ChipConnectionError):
        FrameChannel(link).recv(1.0)


def test_socket_url_sets_nodelay_and_reads_whole_chunks():
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    accepted: list[socket.socket] = []
    t = threading.Thread(target=lambda: accepted.append(srv.accept()[0]))
    t.start()
    link = open_serial_link(f"socket://127.0.0.1:{port}")
    t.join(5)
    peer = accepted[0]
    try:
        assert isinstance(link, SocketLink)
        sock = link.port._socket
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
        ch = FrameChannel(link)
        peer.sendall(encode_frame(b"a" * 100) + encode_frame(b"b"))
        assert ch.recv(1.0) == b"a" * 100
        assert ch.recv(1.0) == b"b"
        ch.send(b"\x00\x01hello")
        data = peer.recv(100)
        assert data == encode_frame(b"\x00\x01hello")
        peer.close()
        with pytest.raises(ChipConnectionError):
            ch.recv(1.0)
    finally:
        link.close()
        srv.close()


def test_faulty_port_rates_are_seeded_and_measured():
    """The injector over pyserial's loop:// port, whose bytes come straight back."""
    rates = FaultRates(corrupt=0.01, drop=0.005, duplicate=0.005)
    outs = []
    for _ in range(2):
        port = FaultyPort(serial.serial_for_url("loop://", timeout=0.01), rates, seed=3,
                          directions="tx")
        data = bytes(range(1, 256)) * 400
        link = PortLink(port)
        got = b""
        for i in range(0, len(data), 1020):  # loop:// holds only a few KiB at once
            port.write(data[i : i + 1020])
            while True:
                more = link.read_some(0.0)
                if not more:
                    break
                got += more
        outs.append(got)
        c = port.counts
        n = len(data)
        assert 0.007 * n < c.corrupted < 0.013 * n
        assert 0.003 * n < c.dropped < 0.007 * n
        assert 0.003 * n < c.duplicated < 0.007 * n
        assert len(got) == n - c.dropped + c.duplicated
    assert outs[0] == outs[1]  # same seed, same faults


def test_faulty_port_corrupts_reads_too():
    port = FaultyPort(serial.serial_for_url("loop://", timeout=0.01), FaultRates(corrupt=1.0),
                      seed=1, directions="rx")
    port.write(b"\x00" * 64)
    got = port.read(64)
    assert len(got) == 64 and all(b != 0 for b in got)
    assert port.counts.by_direction == {"tx": 0, "rx": 64}


def test_fault_rates_are_checked():
    with pytest.raises(ValueError, match="corrupt"):
        FaultRates(corrupt=1.5)
    assert np.isclose(FaultRates(delay=0.5).delay, 0.5)


def test_only_raw_byte_streams_take_the_descriptor_fast_path(pty_pair):
    _, link = pty_pair
    assert raw_stream(link.port)
    for url in ("rfc2217://127.0.0.1:1", "loop://", "socket://127.0.0.1:1"):
        port = serial.serial_for_url(url, do_not_open=True)
        assert not raw_stream(port)  # socket:// only once open (it has no socket before)
    port = FaultyPort(serial.serial_for_url("loop://"), FaultRates())
    assert not raw_stream(port)
