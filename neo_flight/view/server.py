"""The ground-view web server: aiohttp on its own thread and event loop, beside the mission loop.

Routes (a contract):

- ``GET /``: the page (plain HTML/CSS/JS from ``static/``; no CDN, no external fonts).
- ``GET /api/state[?t=]``: the newest snapshot as JSON (replay: the snapshot at time t).
- ``GET /api/stream[?fps=&width=&quality=&t=]``: the annotated camera as multipart MJPEG.
- ``GET /api/frame.jpg[?t=&width=&quality=]``: one annotated JPEG (the replay page's camera).
- ``POST /api/stop``: STOP, with the session token in ``X-Stop-Token`` or ``?token=``; refused
  with 403 without it or from another origin; 409 in replay.

Every read comes from the feed's newest snapshot and every JPEG is drawn here, in the server's
thread, once per picture however many browsers watch; a browser that cannot keep up gets fewer
frames (and is dropped after `write_timeout_s` without progress), the mission never waits.
"""
from __future__ import annotations

import asyncio
import hmac
import json
import logging
import secrets
import socket
import threading
from pathlib import Path
from typing import Any, Callable

from neo_flight.recorder import to_jsonable
from neo_flight.view.frames import CameraView, JpegCache, render_jpeg
from neo_flight.view.options import ViewError, ViewOptions, is_loopback, page_urls

__all__ = ["ViewServer", "STATIC_DIR"]

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).with_name("static")
_BOUNDARY = "neoflightframe"
_SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Frame-Options": "DENY",  # nobody can frame the page and trick a click on STOP
    "Referrer-Policy": "no-referrer",  # the token in the URL never leaves in a Referer
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
}


def _aiohttp() -> Any:
    try:
        from aiohttp import web
    except ImportError as exc:
        raise ViewError("the ground view needs aiohttp: pip install 'neo-flight[view]'") from exc
    return web


class ViewServer:
    """Serves one feed (`LiveFeed` or `ReplayFeed`); `on_stop(source)` is the flight's stop input."""

    def __init__(self, feed: Any, host: str = "127.0.0.1", port: int = 8765, *, token: str | None = None,
                 on_stop: Callable[[str], Any] | None = None, options: ViewOptions | None = None) -> None:
        self.web = _aiohttp()
        self.feed = feed
        self.host, self.port = host, int(port)
        self.token = token or secrets.token_urlsafe(16)
        self.on_stop = on_stop
        self.options = options or ViewOptions()
        self.cache = JpegCache()
        self.frames_sent = 0
        self.stream_clients = 0
        self.stop_requests = 0
        self.refused = 0
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closing: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._sock: socket.socket | None = None

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "ViewServer":
        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        try:
            self._sock = socket.create_server((self.host, self.port), family=fam)
        except OSError as exc:
            raise ViewError(f"cannot serve the ground view on {self.host}:{self.port}: {exc.strerror}; "
                            "pick another with --view HOST:PORT") from exc
        self.port = self._sock.getsockname()[1]
        if not is_loopback(self.host):
            log.warning("ground view open to the network on %s:%d (STOP needs the token)", self.host, self.port)
        self._thread = threading.Thread(target=self._run, name="neoflight-view", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise ViewError(f"the ground view server failed to start: {self._error}") from self._error
        return self

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        runner = None
        try:
            self._closing = asyncio.Event()
            runner = self.web.AppRunner(self._app(), access_log=None, handle_signals=False, shutdown_timeout=1.0)
            loop.run_until_complete(runner.setup())
            loop.run_until_complete(self.web.SockSite(runner, self._sock).start())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            loop.run_until_complete(self._closing.wait())
            loop.run_until_complete(runner.cleanup())
        finally:
            loop.close()

    def close(self) -> None:
        if self._loop is not None and self._closing is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._closing.set)
            except RuntimeError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._sock is not None:
            self._sock.close()

    def __enter__(self) -> "ViewServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def url(self) -> str:
        return self.urls()[0]

    def urls(self) -> list[str]:
        """The page URLs with the stop token, one per address a browser can use."""
        return page_urls(self.host, self.port, self.token)

    # ------------------------------------------------------------------ the app
    def _app(self) -> Any:
        web = self.web
        app = web.Application(client_max_size=4096)
        app.router.add_get("/", self._index)
        app.router.add_get("/api/state", self._state)
        app.router.add_get("/api/stream", self._stream)
        app.router.add_get("/api/frame.jpg", self._frame)
        app.router.add_post("/api/stop", self._stop)
        app.router.add_static("/static/", STATIC_DIR, show_index=False)
        app.on_response_prepare.append(self._headers)
        return app

    async def _headers(self, request: Any, response: Any) -> None:
        for k, v in _SECURITY_HEADERS.items():
            response.headers.setdefault(k, v)

    async def _index(self, request: Any) -> Any:
        return self.web.FileResponse(STATIC_DIR / "index.html")

    def _json(self, doc: Any, status: int = 200) -> Any:
        body = json.dumps(to_jsonable(doc), separators=(",", ":"), allow_nan=False)
        return self.web.Response(text=body, status=status, content_type="application/json")

    async def _state(self, request: Any) -> Any:
        t = _query_float(request, "t")
        doc = self.feed.state(t)
        doc["view"] = {"clients": self.stream_clients, "frames_sent": self.frames_sent,
                       "jpeg_encoded": self.cache.encoded}
        return self._json(doc)

    def _picture(self, view: CameraView | None, width: int, quality: int) -> tuple[Any, bytes]:
        if view is None:
            view = CameraView("waiting", None, (self.feed.config.camera.width, self.feed.config.camera.height),
                              note="waiting for the first camera frame")
            return view.key, render_jpeg(view, width, quality)
        return view.key, self.cache.get(view, width, quality)

    def _stream_params(self, request: Any) -> tuple[float, int, int]:
        o = self.options
        fps = _query_float(request, "fps", o.stream_fps)
        width = int(_query_float(request, "width", o.stream_width))
        quality = int(_query_float(request, "quality", o.jpeg_quality))
        return min(max(fps, 0.2), o.max_fps), min(max(width, 120), 3840), min(max(quality, 20), 95)

    async def _frame(self, request: Any) -> Any:
        _, width, quality = self._stream_params(request)
        _, data = self._picture(self.feed.camera(_query_float(request, "t")), width, quality)
        return self.web.Response(body=data, content_type="image/jpeg")

    async def _stream(self, request: Any) -> Any:
        web = self.web
        fps, width, quality = self._stream_params(request)
        t_start = _query_float(request, "t")
        resp = web.StreamResponse(headers={"Content-Type": f"multipart/x-mixed-replace; boundary={_BOUNDARY}"})
        await resp.prepare(request)
        loop = asyncio.get_running_loop()
        began, last_key = loop.time(), None
        self.stream_clients += 1
        self.feed.clients = self.stream_clients
        try:
            while self._closing is not None and not self._closing.is_set():
                due = loop.time() + 1.0 / fps
                t = None if t_start is None else t_start + (loop.time() - began)
                key, data = self._picture(self.feed.camera(t), width, quality)
                if key != last_key:  # nothing new: send nothing (the browser keeps the last picture)
                    part = (f"--{_BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                            .encode("ascii") + data + b"\r\n")
                    await asyncio.wait_for(resp.write(part), timeout=self.options.write_timeout_s)
                    last_key = key
                    self.frames_sent += 1
                await asyncio.sleep(max(0.0, due - loop.time()))
        except (ConnectionError, asyncio.TimeoutError) as exc:
            log.info("camera stream to %s ended: %s", request.remote, exc.__class__.__name__)
        finally:
            self.stream_clients -= 1
            self.feed.clients = self.stream_clients
        return resp

    # ------------------------------------------------------------------ STOP
    @staticmethod
    def _same_origin(request: Any) -> bool:
        site = request.headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            return False
        origin = request.headers.get("Origin")
        if origin is None:
            return True  # not a browser (curl, a script): the token alone decides
        return origin == f"{request.scheme}://{request.host}"

    async def _stop(self, request: Any) -> Any:
        if not self._same_origin(request):
            self.refused += 1
            log.warning("STOP refused: cross-origin request from %s (Origin %s)", request.remote,
                        request.headers.get("Origin"))
            return self._json({"ok": False, "error": "cross-origin request refused"}, 403)
        token = request.headers.get("X-Stop-Token") or request.query.get("token") or ""
        if not hmac.compare_digest(token.encode(), self.token.encode()):
            self.refused += 1
            log.warning("STOP refused: missing or wrong token from %s", request.remote)
            return self._json({"ok": False, "error": "STOP needs the session token: open the page with the "
                                                     "URL printed on the terminal (it ends in ?token=...)"}, 403)
        if not getattr(self.feed, "stop_enabled", False) or self.on_stop is None:
            return self._json({"ok": False, "error": "STOP is disabled: this is a replay"}, 409)
        source = f"web {request.remote}"
        self.on_stop(source)
        self.stop_requests += 1
        note = getattr(self.feed, "note_stop", None)
        if note is not None:
            note(source)
        log.warning("STOP from the ground view (%s): landing", source)
        return self._json({"ok": True, "stop": "requested",
                           "note": "landing; confirmed once telemetry shows LAND or the drone on the ground"})


def _query_float(request: Any, key: str, default: float | None = None) -> Any:
    raw = request.query.get(key)
    if raw is None or raw == "":
        return default
    try:
        v = float(raw)
    except ValueError:
        return default
    return v if v == v and abs(v) != float("inf") else default
