"""A live view of the loop in the browser, for benches without a display (`demo --serve`).

One page (`/`) shows the annotated stream (MJPEG, `/stream.mjpg`), the live figures (`/stats`,
polled by the page: fps, latency, drops, ROI share, chip backend and state, the array's
temporal image as a heat map) and pause / resume / stop buttons (`POST /control`) that act on
the loop. The server is aiohttp on its own thread and event loop.

The loop is never slowed by its viewers:
- the output thread hands each annotated frame over by reference (`publish`), and a frame is
  JPEG-encoded only while a client is watching, at most `STREAM_FPS` times a second;
- each client is sent the newest frame when it is ready for one, so a slow or stalled client
  misses frames, the loop none.

It binds to 127.0.0.1 by default. Bound anywhere else, every request must carry the token
printed at start (`?token=...`, which the page passes on, or an `X-Token` header).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from aiohttp import web
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError

#: Frames per second sent to the page at most, and their JPEG quality.
STREAM_FPS = 15.0
JPEG_QUALITY = 80
BOUNDARY = "neuroflow-frame"


def parse_bind(text: str) -> tuple[str, int]:
    """`PORT` or `HOST:PORT` (IPv6 as `[::1]:PORT`) -> (host, port); a one-line error else."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        raise ConfigError(f"--serve takes PORT or HOST:PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise ConfigError(f"--serve port must be 0..65535, got {number}")
    return host, number


def is_loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class Control:
    """What the page asks of the loop: pause (held frame counter) and stop."""

    paused: threading.Event = field(default_factory=threading.Event)
    stop: threading.Event = field(default_factory=threading.Event)


class LiveView:
    """The browser view's state and server. `start()` it, `publish` frames and figures from
    the loop's output thread, `close()` at the end."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 jpeg_scale: float = 1.0) -> None:
        self.host, self.port = host, port
        self.token = token
        if self.token is None and not is_loopback(host):  # elsewhere a token is always needed
            self.token = secrets.token_urlsafe(16)
        self.jpeg_scale = jpeg_scale
        self.control = Control()
        self._lock = threading.Lock()
        self._stats: dict[str, Any] = {"frame": 0, "state": "starting"}
        self._jpeg: bytes | None = None
        self._jpeg_seq = 0  # the encoded frames' count; the stream waits for it to change
        self._last_encode = 0.0
        self._clients = 0
        self.frames_sent = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._new_frame: asyncio.Condition | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._closing = False

    # ----- the loop's side ------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        query = f"?token={self.token}" if self.token else ""
        return f"http://{host}:{self.port}/{query}"

    @property
    def watched(self) -> bool:
        return self._clients > 0

    def publish(self, frame_bgr: NDArray[np.uint8] | None, stats: dict[str, Any]) -> None:
        """The newest figures, and the newest annotated frame (by reference: it is encoded
        here, at once, only while a client watches and at most STREAM_FPS a second)."""
        with self._lock:
            self._stats.update(stats)
        if frame_bgr is None or not self._clients or self._loop is None:
            return
        now = time.monotonic()
        if now - self._last_encode < 1.0 / STREAM_FPS:
            return
        self._last_encode = now
        img = frame_bgr
        if self.jpeg_scale < 1.0:
            img = cv2.resize(img, None, fx=self.jpeg_scale, fy=self.jpeg_scale,
                             interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            return
        with self._lock:
            self._jpeg = buf.tobytes()
            self._jpeg_seq += 1
        self._loop.call_soon_threadsafe(self._notify)

    def set_state(self, state: str) -> None:
        with self._lock:
            self._stats["state"] = state

    # ----- the server -----------------------------------------------------------------------
    def start(self) -> str:
        """Serve on a thread of its own; returns the page's URL (with the port taken)."""
        self._thread = threading.Thread(target=self._serve, name="live-view", daemon=True)
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise ConfigError(f"cannot serve the live view on {self.host}:{self.port}: "
                              f"{self._error}") from None
        return self.url

    def close(self) -> None:
        """End the streams and the server (never raises: the run's own ending comes first)."""
        loop = self._loop
        self._closing = True
        if loop is not None and self._runner is not None:
            loop.call_soon_threadsafe(self._notify)  # streams see `_closing` and end
            with contextlib.suppress(RuntimeError, TimeoutError, OSError):
                asyncio.run_coroutine_threadsafe(self._runner.cleanup(), loop).result(5)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(5)

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._loop = loop
        try:
            loop.run_until_complete(self._start_site())
        except OSError as exc:
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            loop.close()

    async def _start_site(self) -> None:
        self._new_frame = asyncio.Condition()
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._page)
        app.router.add_get("/stream.mjpg", self._stream)
        app.router.add_get("/stats", self._stats_json)
        app.router.add_post("/control", self._control)
        self._runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server = site._server  # the bound socket: the port when 0 was asked for
        if server is not None and server.sockets:
            self.port = int(server.sockets[0].getsockname()[1])

    def _notify(self) -> None:
        async def wake() -> None:
            assert self._new_frame is not None
            async with self._new_frame:
                self._new_frame.notify_all()
        asyncio.ensure_future(wake())

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        if self.token is not None:
            given = request.query.get("token") or request.headers.get("X-Token", "")
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return web.Response(status=403, text="a token is needed: see the URL printed "
                                                     "when the demo started\n")
        return await handler(request)

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(text=PAGE, content_type="text/html")

    async def _stats_json(self, request: web.Request) -> web.Response:
        with self._lock:
            stats = dict(self._stats)
        stats["paused"] = self.control.paused.is_set()
        stats["clients"] = self._clients
        return web.Response(text=json.dumps(stats), content_type="application/json",
                            headers={"Cache-Control": "no-store"})

    async def _control(self, request: web.Request) -> web.Response:
        try:
            action = (await request.json()).get("action")
        except (ValueError, AttributeError):
            action = None
        if action == "pause":
            self.control.paused.set()
        elif action == "resume":
            self.control.paused.clear()
        elif action == "stop":
            self.control.stop.set()
            self.control.paused.clear()
        else:
            return web.json_response({"error": "action must be pause, resume or stop"},
                                     status=400)
        return web.json_response({"ok": True, "action": action})

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={BOUNDARY}",
            "Cache-Control": "no-store"})
        await resp.prepare(request)
        assert self._new_frame is not None
        self._clients += 1
        sent = -1
        try:
            while not self._closing:
                async with self._new_frame:
                    await self._new_frame.wait_for(
                        lambda seen=sent: self._jpeg_seq != seen or self._closing)
                if self._closing:
                    break
                with self._lock:
                    jpeg, sent = self._jpeg, self._jpeg_seq
                if jpeg is None:  # nothing encoded yet: wait for the first frame
                    continue
                # a client that reads slowly makes this write wait: it misses the frames
                # published meanwhile, the loop none
                await resp.write(b"--" + BOUNDARY.encode() + b"\r\nContent-Type: image/jpeg\r\n"
                                 + f"Content-Length: {len(jpeg)}\r\n\r\n".encode() + jpeg
                                 + b"\r\n")
                self.frames_sent += 1
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            self._clients -= 1
        return resp


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>neuroflow-hil live view</title>
<link rel="icon" href="data:,">
<style>
 body { font-family: sans-serif; background: #111; color: #eee; margin: 1em; }
 #stream { max-width: 70vw; border: 1px solid #444; display: block; }
 .row { display: flex; gap: 1.5em; align-items: flex-start; }
 table { border-collapse: collapse; } td { padding: 2px 10px; }
 button { font-size: 1em; margin-right: .5em; padding: .3em 1em; }
 canvas { image-rendering: pixelated; border: 1px solid #444; }
</style></head>
<body>
<h1>neuroflow-hil live view</h1>
<div class="row">
 <img id="stream" alt="annotated stream">
 <div>
  <table id="stats">
   <tr><td>frame</td><td id="frame">-</td></tr>
   <tr><td>fps</td><td id="fps">-</td></tr>
   <tr><td>latency</td><td id="latency">-</td></tr>
   <tr><td>drops</td><td id="drops">-</td></tr>
   <tr><td>ROI share</td><td id="roi">-</td></tr>
   <tr><td>chip</td><td id="chip">-</td></tr>
   <tr><td>state</td><td id="state">-</td></tr>
  </table>
  <p>array (temporal image)</p>
  <canvas id="array" width="160" height="160"></canvas>
  <p><button id="pause">pause</button><button id="stop">stop</button></p>
 </div>
</div>
<script>
const q = window.location.search;
document.getElementById("stream").src = "stream.mjpg" + q;
const fmt = (v, d) => (v === null || v === undefined) ? "-" : Number(v).toFixed(d);
function heat(cells) {
  const c = document.getElementById("array"), g = c.getContext("2d");
  if (!cells || !cells.length) return;
  const r = cells.length, k = cells[0].length, w = c.width / k, h = c.height / r;
  for (let i = 0; i < r; i++) for (let j = 0; j < k; j++) {
    const v = Math.max(0, Math.min(255, cells[i][j]));
    g.fillStyle = `rgb(${v}, ${Math.round(v * 0.45)}, ${255 - v})`;
    g.fillRect(j * w, i * h, w, h);
  }
}
async function poll() {
  try {
    const s = await (await fetch("stats" + q, {cache: "no-store"})).json();
    document.getElementById("frame").textContent = s.frame;
    document.getElementById("fps").textContent = fmt(s.fps, 1);
    document.getElementById("latency").textContent = fmt(s.latency_ms, 1) + " ms";
    document.getElementById("drops").textContent = s.drops ?? "-";
    document.getElementById("roi").textContent = fmt(100 * (s.roi_fraction ?? NaN), 1) + " %";
    document.getElementById("chip").textContent = s.chip ?? "-";
    document.getElementById("state").textContent = s.paused ? "paused" : s.state;
    document.getElementById("pause").textContent = s.paused ? "resume" : "pause";
    heat(s.array);
  } catch (e) { document.getElementById("state").textContent = "disconnected"; }
}
async function act(action) {
  await fetch("control" + q, {method: "POST", headers: {"Content-Type": "application/json"},
                              body: JSON.stringify({action})});
  poll();
}
document.getElementById("pause").onclick = () =>
  act(document.getElementById("pause").textContent === "pause" ? "pause" : "resume");
document.getElementById("stop").onclick = () => act("stop");
setInterval(poll, 250); poll();
</script></body></html>
"""
