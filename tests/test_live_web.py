"""The live view in the browser (`demo --serve`): the page in a real headless browser (Debian's
chromium and its driver, through Selenium), the stream, the figures, pause and stop, the token
off loopback, and a slow client that must not slow the loop."""

from __future__ import annotations

import json
import re
import socket
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from browser import NEEDS_BROWSER, headless_chromium

from neuroflow_hil.live.runner import RunConfig, run_configured
from neuroflow_hil.live.web import LiveView, is_loopback, parse_bind


class Run:
    """A real-time demo run on a thread of its own, with its live view's URL."""

    def __init__(self, tmp: Path, frames: int, fps: float = 20.0, serve: str = "127.0.0.1:0",
                 engine: str = "dis-ultrafast") -> None:
        self.url: str | None = None
        self.report = None
        self._seen = threading.Event()
        cfg = RunConfig(source="synthetic:vehicle", out_dir=tmp / "out", progress=False,
                        engine=engine, task="all", frames=frames, realtime=True, fps=fps,
                        score=True, serve=serve)

        def say(msg: str) -> None:
            if msg.startswith("live view: "):
                self.url = msg.split(": ", 1)[1]
                self._seen.set()

        def run() -> None:
            self.report = run_configured(cfg, say=say)

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()
        assert self._seen.wait(60), "the live view did not start"

    def get(self, path: str, token: str | None = None) -> dict:
        base = self.url.split("?")[0]
        query = f"?token={token}" if token else ""
        with urllib.request.urlopen(f"{base}{path}{query}", timeout=10) as r:
            return json.loads(r.read())

    def post(self, action: str) -> dict:
        req = urllib.request.Request(self.url.split("?")[0] + "control",
                                     data=json.dumps({"action": action}).encode(),
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.loads(r.read())

    def join(self, timeout: float = 60) -> dict:
        self._thread.join(timeout)
        assert self.report is not None, "the run did not end"
        return self.report.summary


def test_bind_parsing_and_loopback():
    assert parse_bind("8080") == ("127.0.0.1", 8080)
    assert parse_bind("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_bind("[::1]:81") == ("::1", 81)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and not is_loopback("0.0.0.0")
    assert LiveView("127.0.0.1", 0).token is None and LiveView("0.0.0.0", 0).token


def test_off_loopback_every_request_needs_the_token(tmp_path):
    run = Run(tmp_path, frames=400, serve="0.0.0.0:0")
    token = run.url.split("token=")[1]
    assert re.fullmatch(r"http://0\.0\.0\.0:\d+/\?token=.+", run.url)
    with pytest.raises(urllib.error.HTTPError) as no:
        run.get("stats")
    assert no.value.code == 403
    assert run.get("stats", token)["chip"] == "sim://"
    req = urllib.request.Request(run.url.split("?")[0] + f"control?token={token}",
                                 data=b'{"action": "stop"}',
                                 headers={"Content-Type": "application/json"})
    urllib.request.urlopen(req, timeout=10).read()
    s = run.join()
    assert s["stop_reason"] == "stopped" and s["chip_state"] == "safe"


def test_a_client_reading_one_frame_a_second_does_not_slow_the_loop(tmp_path):
    run = Run(tmp_path, frames=80, fps=20.0)
    host, port = re.match(r"http://([\d.]+):(\d+)/", run.url).groups()
    sock = socket.create_connection((host, int(port)))
    # a tiny receive buffer, so the server's writes to it block soon
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
    got = 0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        got += len(sock.recv(4096))
        time.sleep(1.0)  # one small read a second: far below one frame a second
    s = run.join()
    sock.close()
    assert got > 0  # the stream was flowing to it
    # the loop kept the source's pace: nothing dropped, the rate held
    assert s["drops"] == 0 and s["frames"] == 80 and s["fps"] > 18.5
    assert s["chip_state"] == "safe"


@NEEDS_BROWSER
def test_the_page_in_a_headless_browser(tmp_path):
    from selenium.webdriver.common.by import By

    run = Run(tmp_path, frames=1200, fps=20.0)
    with headless_chromium(tmp_path / "profile", (1400, 1000)) as driver:
        driver.set_page_load_timeout(30)
        driver.get(run.url)
        assert driver.title == "neuroflow-hil live view"

        def frame_no() -> int:
            text = driver.find_element(By.ID, "frame").text
            return int(text) if text.isdigit() else -1

        deadline = time.monotonic() + 20
        while frame_no() < 5 and time.monotonic() < deadline:
            time.sleep(0.2)
        stream = driver.find_element(By.ID, "stream")
        assert driver.execute_script("return arguments[0].naturalWidth", stream) == 800
        first = stream.screenshot_as_png
        n1 = frame_no()
        time.sleep(1.0)
        second = stream.screenshot_as_png
        n2 = frame_no()
        assert first != second  # the stream moves
        assert n2 > n1 > 0  # the figures update
        assert driver.find_element(By.ID, "chip").text == "sim://"
        assert float(driver.find_element(By.ID, "fps").text) > 5
        # pause holds the frame counter
        driver.find_element(By.ID, "pause").click()
        time.sleep(0.8)
        held = frame_no()
        time.sleep(1.0)
        assert frame_no() == held and driver.find_element(By.ID, "state").text == "paused"
        assert run.get("stats")["paused"] is True
        driver.find_element(By.ID, "pause").click()  # resume
        deadline = time.monotonic() + 10
        while frame_no() <= held and time.monotonic() < deadline:
            time.sleep(0.2)
        assert frame_no() > held
        logs = driver.get_log("browser")
        assert not [e for e in logs if e["level"] == "SEVERE"], logs
        # stop from the page ends the run, with the chip safe
        driver.find_element(By.ID, "stop").click()
        s = run.join()
    assert s["stop_reason"] == "stopped" and s["chip_state"] == "safe"
    assert s["frames"] < 1200
