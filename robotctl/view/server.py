"""The web server behind ``robotctl view`` (aiohttp; imported only by ``robotctl view``).

Routes (all under one origin, so the page's Content-Security-Policy can be ``'self'`` only)::

    GET  /                     the page (static/index.html)
    GET  /view.js, /view.css   its script and style
    GET  /api/snapshot         {"link": "connected", "daemon": <the daemon's snapshot answer>}
                               or {"link": "unreachable", "error": "..."}
    GET  /api/episodes?since=K the daemon's episodes answer (rows from index K)
    POST /api/control/C        C in pause, resume, stop, reset-done: forwarded to the control
                               socket; the answer is the daemon's (502 when unreachable)

The server asks the daemon for a snapshot at most once per :data:`SNAPSHOT_PERIOD_S` however
many pages poll it, over one control-socket connection it reopens when it breaks: a daemon that
goes away shows as "unreachable" on the page and the server keeps trying.

Security:

* bound to loopback by default. Then requests must name a loopback host (``Host:``), which
  defeats DNS rebinding; no token is needed.
* any other ``--bind`` needs a token (:func:`secrets.token_urlsafe`), printed once in the URL:
  every request, page, assets and API alike, presents it, as the ``?token=`` of the first load
  (answered with an HttpOnly SameSite=Strict cookie and a redirect that drops it from the URL),
  the cookie, or an ``X-Robotctl-Token`` header; anything else is 401. Compared with
  :func:`hmac.compare_digest`.
* control actions are POSTs that also need the ``X-Robotctl-View: 1`` header (a cross-site
  page cannot send it without a CORS preflight, which is never granted) and, when the browser
  sends an ``Origin``, one equal to the server's own.
* every answer carries a Content-Security-Policy that allows nothing but this origin
  (no inline script or style, no framing), ``X-Content-Type-Options: nosniff`` and
  ``Referrer-Policy: no-referrer``.
* the view reaches the robot only through the control socket's pause, resume, stop and
  reset-done; the socket keeps its 0660 mode, and the view opens no other way in.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import math
import secrets
import socket
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from aiohttp import web

from robotctl.daemon.control import check_socket, encode_request
from robotctl.errors import ConfigError, ControlError

log = logging.getLogger(__name__)

ACTIONS = ("pause", "resume", "stop", "reset-done")
SNAPSHOT_PERIOD_S = 0.05  # pages polling together share one request; the daemon bounds the rate
TIMEOUT_S = 5.0
MAX_ANSWER = 16 * 1024 * 1024  # bytes of one answer line from the daemon
COOKIE = "robotctl_view"
TOKEN_HEADER = "X-Robotctl-Token"
CSRF_HEADER = "X-Robotctl-View"
CSP = ("default-src 'self'; img-src 'self' data: blob:; script-src 'self'; style-src 'self'; "
       "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")
STATIC = {"/": ("index.html", "text/html"), "/view.js": ("view.js", "text/javascript"),
          "/view.css": ("view.css", "text/css")}
LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}


def is_loopback(address: str) -> bool:
    """Whether ``address`` (an IP address or "localhost") is a loopback address."""
    if address == "localhost":
        return True
    return ipaddress.ip_address(address).is_loopback


def check_bind(address: str) -> str:
    """``address`` if it is an IP address or "localhost", else ConfigError."""
    if address == "localhost":
        return address
    try:
        ipaddress.ip_address(address)
    except ValueError:
        raise ConfigError(f"--bind {address!r}: expected an IP address such as 127.0.0.1, "
                          "0.0.0.0 or 192.168.1.20 (or localhost)") from None
    return address


class DaemonLink:
    """The view's side of the control socket: one connection, reopened when it breaks."""

    def __init__(self, path: Path, *, timeout_s: float = TIMEOUT_S) -> None:
        self.path, self.timeout_s = Path(path), timeout_s
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._reused = False
        self._lock = asyncio.Lock()

    async def ask(self, command: str, **fields: Any) -> dict[str, Any]:
        """The daemon's answer to ``command``; ControlError when it cannot be had.

        A connection that broke since the last request (the daemon restarted) is reopened
        once before giving up.
        """
        return json.loads(await self.ask_raw(command, **fields))

    async def ask_raw(self, command: str, **fields: Any) -> bytes:
        """:meth:`ask`, the answer as the JSON line the daemon sent (checked to be JSON)."""
        line = encode_request(command, **fields)
        async with self._lock:
            try:
                return await self._ask(command, line)
            except ControlError:
                if not self._reused:
                    raise
            return await self._ask(command, line)

    async def _ask(self, command: str, line: bytes) -> bytes:
        try:
            self._reused = self._writer is not None
            if self._writer is None:
                check_socket(self.path)
                self._reader, self._writer = await asyncio.wait_for(
                    asyncio.open_unix_connection(str(self.path), limit=MAX_ANSWER),
                    self.timeout_s)
            self._writer.write(line)
            await self._writer.drain()
            data = await asyncio.wait_for(self._reader.readline(), self.timeout_s)
            if not data.endswith(b"\n"):
                raise ControlError(f"{self.path}: the daemon closed the connection")
            if not data.startswith(b"{"):
                raise ValueError(f"answer is not a JSON object: {data[:80]!r}")
            return data.rstrip(b"\n")
        except ControlError:
            await self.close()
            raise
        except TimeoutError:
            await self.close()
            raise ControlError(f"{self.path}: no answer to {command!r} within "
                               f"{self.timeout_s:g} s") from None
        except (OSError, ValueError) as e:  # refused, reset, too long, not JSON
            await self.close()
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise ControlError(f"{self.path}: {why}") from e

    async def close(self) -> None:
        writer, self._reader, self._writer = self._writer, None, None
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()


def _static(name: str) -> bytes:
    return resources.files("robotctl.view").joinpath("static", name).read_bytes()


class ViewServer:
    """The aiohttp application; see the module docstring.

    Args:
        socket_path: the daemon's control socket.
        token: required of every request (None: loopback only, no token).
        allowed_hosts: host names a token-less (loopback) request may name in ``Host:``.
    """

    def __init__(self, socket_path: Path, *, token: str | None,
                 allowed_hosts: set[str] | None = None) -> None:
        self.link = DaemonLink(socket_path)
        self.token = token
        self.allowed_hosts = allowed_hosts if allowed_hosts is not None else LOOPBACK_NAMES
        self.files = {path: (_static(name), kind) for path, (name, kind) in STATIC.items()}
        self._latest: bytes | None = None
        self._fetched_at = -math.inf
        self._fetch = asyncio.Lock()
        self.app = web.Application(middlewares=[self._guard])
        self.app.router.add_get("/api/snapshot", self._snapshot)
        self.app.router.add_get("/api/episodes", self._episodes)
        self.app.router.add_post("/api/control/{command}", self._control)
        for path in self.files:
            self.app.router.add_get(path, self._file)
        self.app.on_cleanup.append(self._cleanup)

    # -- security ---------------------------------------------------------------------------
    def _presented(self, request: web.Request) -> tuple[str | None, bool]:
        """The token the request presents and whether it came in the query string."""
        for given in (request.headers.get(TOKEN_HEADER), request.cookies.get(COOKIE)):
            if given:
                return given, False
        given = request.query.get("token")
        return (given, True) if given else (None, False)

    def _token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    @staticmethod
    def _host_name(request: web.Request) -> str:
        host = request.host or ""
        if host.startswith("["):
            return host[1:host.find("]")] if "]" in host else host
        return host.rsplit(":", 1)[0] if host.count(":") == 1 else host

    @web.middleware
    async def _guard(self, request: web.Request, handler: Callable) -> web.StreamResponse:
        from_query = False
        if self.token is None:
            if self._host_name(request) not in self.allowed_hosts:
                return self._secure(_deny(403, "this view answers requests for 127.0.0.1 or "
                                               "localhost only"))
        else:
            given, from_query = self._presented(request)
            if not self._token_ok(given):
                return self._secure(_deny(401, "this view needs its access token: open the "
                                               "URL robotctl view printed"))
        if request.method not in ("GET", "HEAD"):
            origin = request.headers.get("Origin")
            if request.headers.get(CSRF_HEADER) != "1" or (
                    origin is not None and origin != f"{request.scheme}://{request.host}"):
                return self._secure(_deny(403, "control actions come from the view's own page"))
        if from_query and request.method == "GET" and request.path in self.files:
            # the first load: keep the token in a cookie, drop it from the address bar
            response: web.StreamResponse = web.Response(status=303,
                                                        headers={"Location": request.path})
            response.set_cookie(COOKIE, self.token, httponly=True, samesite="Strict",
                                path="/")
            return self._secure(response)
        try:
            response = await handler(request)
        except web.HTTPException as e:
            response = web.Response(status=e.status, text=e.text or e.reason)
        return self._secure(response)

    @staticmethod
    def _secure(response: web.StreamResponse) -> web.StreamResponse:
        response.headers["Content-Security-Policy"] = CSP
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["Cache-Control"] = "no-store"
        return response

    # -- handlers ---------------------------------------------------------------------------
    async def _file(self, request: web.Request) -> web.Response:
        body, kind = self.files[request.path]
        return web.Response(body=body, content_type=kind, charset="utf-8")

    async def snapshot(self) -> bytes:
        """The daemon's latest snapshot wrapped for the page (JSON bytes), fetched at most every
        SNAPSHOT_PERIOD_S; the daemon's answer is passed on as it came, not parsed again."""
        async with self._fetch:
            if time.monotonic() - self._fetched_at >= SNAPSHOT_PERIOD_S or self._latest is None:
                try:
                    raw = await self.link.ask_raw("snapshot")
                    self._latest = b'{"link": "connected", "daemon": ' + raw + b"}"
                except ControlError as e:
                    self._latest = json.dumps({"link": "unreachable", "error": str(e)}).encode()
                self._fetched_at = time.monotonic()
            return self._latest

    async def _snapshot(self, request: web.Request) -> web.Response:
        return web.Response(body=await self.snapshot(), content_type="application/json")

    async def _episodes(self, request: web.Request) -> web.Response:
        try:
            since = int(request.query.get("since", "0"))
        except ValueError:
            return web.json_response({"ok": False, "error": "since: expected an integer"},
                                     status=400)
        try:
            return web.json_response(await self.link.ask("episodes", since=max(0, since)))
        except ControlError as e:
            return web.json_response({"ok": False, "error": f"daemon unreachable: {e}"},
                                     status=502)

    async def _control(self, request: web.Request) -> web.Response:
        command = request.match_info["command"]
        if command not in ACTIONS:
            return web.json_response({"ok": False, "error": f"unknown action {command!r}, "
                                      f"expected one of {', '.join(ACTIONS)}"}, status=404)
        try:
            answer = await self.link.ask(command)
        except ControlError as e:
            return web.json_response({"ok": False, "command": command,
                                      "error": f"daemon unreachable: {e}"}, status=502)
        log.info("%s from %s: %s", command, request.remote,
                 "ok" if answer.get("ok") else answer.get("error"))
        self._fetched_at = -math.inf  # the next snapshot shows the action's effect
        return web.json_response(answer)

    async def _cleanup(self, app: web.Application) -> None:
        await self.link.close()


def _deny(status: int, text: str) -> web.Response:
    return web.Response(status=status, text=f"robotctl view: {text}\n")


def url_host(bind: str) -> str:
    """The host to print in the URL for a server bound to ``bind``."""
    if bind in ("0.0.0.0", "::"):
        return socket.gethostname()
    return f"[{bind}]" if ":" in bind else bind


async def serve(socket_path: Path, *, bind: str, port: int,
                announce: Callable[[str], None]) -> None:
    """Serve until cancelled; ``announce`` gets the one line saying where (and the token)."""
    loopback = is_loopback(bind)
    token = None if loopback else secrets.token_urlsafe(24)
    link = DaemonLink(socket_path)
    try:
        await link.ask("status")  # a clear error now rather than a page that never loads
    finally:
        await link.close()
    server = ViewServer(socket_path, token=token,
                        allowed_hosts=LOOPBACK_NAMES | {bind} if loopback else None)
    runner = web.AppRunner(server.app, access_log=None, handle_signals=False)
    await runner.setup()
    try:
        site = web.TCPSite(runner, bind, port)
        try:
            await site.start()
        except OSError as e:
            raise ConfigError(f"cannot listen on {bind}:{port}: {e.strerror or e}"
                              + (" (is another robotctl view running? pick another --port)"
                                 if e.errno == 98 else "")) from None
        actual = runner.addresses[0][1]
        if token is None:
            announce(f"robotctl view: http://{url_host(bind)}:{actual}/ shows the robot at "
                     f"{socket_path} (Ctrl-C stops the view, not the robot)")
        else:
            announce(f"robotctl view: listening on {bind}:{actual}; open "
                     f"http://{url_host(bind)}:{actual}/?token={token} (every request needs "
                     "this token; Ctrl-C stops the view, not the robot)")
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()
