"""Debian's ``chromium``, headless, driven over the DevTools protocol; and ``robotctl view`` in a
subprocess.

No browser download and no driver package: the DevTools protocol is JSON over a websocket, and
the ``view`` extra's aiohttp has a websocket client. A missing chromium or aiohttp skips the test
with what to install, or fails it under ``ROBOTCTL_REQUIRE_COMPONENTS=1`` (CI sets it).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import importlib.util
import itertools
import json
import os
import re
import selectors
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tests.components import missing

REPO = Path(__file__).resolve().parents[1]
INSTALL = "apt-get install -y chromium; pip install -e '.[view]'"


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def require_browser() -> None:
    """Skip (or fail under ROBOTCTL_REQUIRE_COMPONENTS=1) without chromium or aiohttp."""
    absent = []
    if chromium_path() is None:
        absent.append("chromium")
    if importlib.util.find_spec("aiohttp") is None:
        absent.append("aiohttp (the view extra)")
    if absent:
        missing(f"missing {', '.join(absent)}; install with: {INSTALL}")


def require_aiohttp() -> None:
    if importlib.util.find_spec("aiohttp") is None:
        missing("missing aiohttp; install with: pip install -e '.[view]'")


class ViewProcess:
    """``robotctl view --socket SOCKET --port 0 [ARGS]``; :attr:`url` from its first line."""

    def __init__(self, socket_path: Path, *args: str, log: Path, timeout_s: float = 30.0) -> None:
        self.log = log
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        with log.open("wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "robotctl.cli", "view", "--socket", str(socket_path),
                 "--port", "0", *args], stdout=subprocess.PIPE, stderr=err, env=env)
        self.line = self._first_line(timeout_s)
        found = re.search(r"http://\S+", self.line)
        if not found:
            raise AssertionError(f"no URL in {self.line!r}:\n{self.stderr()}")
        self.url = found.group(0)
        self.port = int(re.search(r":(\d+)/", self.url).group(1))

    def _first_line(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        data = b""
        while b"\n" not in data:
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(left):
                raise AssertionError(f"robotctl view printed no line:\n{self.stderr()}")
            chunk = os.read(self.proc.stdout.fileno(), 4096)
            if not chunk:
                raise AssertionError(f"robotctl view exited {self.proc.wait(5)}:\n"
                                     f"{self.stderr()}")
            data += chunk
        return data.decode().splitlines()[0]

    def stderr(self) -> str:
        return self.log.read_text()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc.stdout.close()

    def __enter__(self) -> ViewProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Chromium:
    """A headless chromium and one page of it, over the DevTools protocol."""

    def __init__(self, profile: Path, *, width: int = 1500, height: int = 1120,
                 nice: int = 0) -> None:
        self.profile, self.width, self.height, self.nice = profile, width, height, nice
        self.proc: subprocess.Popen | None = None
        self._ids = itertools.count(1)
        self._waiting: dict[int, asyncio.Future] = {}
        self.console: list[str] = []

    async def __aenter__(self) -> Chromium:
        import aiohttp

        self.profile.mkdir(parents=True, exist_ok=True)
        port_file = self.profile / "DevToolsActivePort"
        port_file.unlink(missing_ok=True)
        args = [chromium_path(), "--headless=new", "--remote-debugging-port=0",
                f"--user-data-dir={self.profile}", "--disable-gpu", "--no-first-run",
                "--no-default-browser-check", "--disable-extensions", "--hide-scrollbars",
                "--disable-background-networking", "--disable-component-update",
                f"--window-size={self.width},{self.height}", "about:blank"]
        if os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # chromium refuses to run as root with its sandbox
        if self.nice:
            args = ["nice", "-n", str(self.nice), *args]
        self.log = (self.profile / "chromium.log").open("wb")
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self.log)
        deadline = time.monotonic() + 30
        while not port_file.exists() or len(port_file.read_text().splitlines()) < 2:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("chromium did not open its DevTools port: "
                                     f"{(self.profile / 'chromium.log').read_text()[-2000:]}")
            await asyncio.sleep(0.05)
        port = int(port_file.read_text().splitlines()[0])
        self.session = aiohttp.ClientSession()
        async with self.session.get(f"http://127.0.0.1:{port}/json/list") as r:
            targets = await r.json()
        page = next(t for t in targets if t["type"] == "page")
        self.ws = await self.session.ws_connect(page["webSocketDebuggerUrl"], max_msg_size=0)
        self._reader = asyncio.create_task(self._read())
        await self.call("Page.enable")
        await self.call("Runtime.enable")
        await self.call("Emulation.setDeviceMetricsOverride", width=self.width,
                        height=self.height, deviceScaleFactor=1, mobile=False)
        return self

    async def __aexit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            self._reader.cancel()
            await self.ws.close()
            await self.session.close()
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.log.close()

    async def _read(self) -> None:
        async for msg in self.ws:
            data = json.loads(msg.data)
            if "id" in data:
                future = self._waiting.pop(data["id"], None)
                if future is not None and not future.done():
                    future.set_result(data)
            elif data.get("method") == "Runtime.consoleAPICalled":
                self.console.append(" ".join(str(a.get("value", a.get("description")))
                                             for a in data["params"]["args"]))
            elif data.get("method") == "Runtime.exceptionThrown":
                self.console.append(str(data["params"]["exceptionDetails"]))

    async def call(self, method: str, timeout_s: float = 30.0, **params: Any) -> dict:
        """One DevTools command; its result (AssertionError on a protocol error)."""
        i = next(self._ids)
        future = asyncio.get_running_loop().create_future()
        self._waiting[i] = future
        await self.ws.send_str(json.dumps({"id": i, "method": method, "params": params}))
        answer = await asyncio.wait_for(future, timeout_s)
        if "error" in answer:
            raise AssertionError(f"{method}: {answer['error']}")
        return answer["result"]

    async def js(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = await self.call("Runtime.evaluate", expression=expression,
                                 returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise AssertionError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    async def wait_js(self, expression: str, timeout_s: float = 20.0, what: str = "") -> Any:
        """Poll ``expression`` until it is truthy; its value."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = await self.js(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what or expression} within {timeout_s} s; console: "
                                     f"{self.console[-5:]}")
            await asyncio.sleep(0.05)

    async def navigate(self, url: str) -> None:
        await self.call("Page.navigate", url=url)
        await self.wait_js("document.readyState === 'complete' && location.href !== "
                           "'about:blank'", what="page load")

    async def click(self, selector: str) -> None:
        """A real mouse click (pressed, released) at the centre of ``selector``'s element."""
        box = await self.js(f"(() => {{ const r = document.querySelector({json.dumps(selector)})"
                            ".getBoundingClientRect(); return [r.left + r.width / 2, "
                            "r.top + r.height / 2, r.width]; })()")
        if not box or box[2] == 0:
            raise AssertionError(f"{selector} is not shown")
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            await self.call("Input.dispatchMouseEvent", type=kind, x=box[0], y=box[1],
                            button="left" if kind != "mouseMoved" else "none", clickCount=1)

    async def set_viewport(self, width: int, height: int, *, mobile: bool = False) -> None:
        """Lay the page out for a ``width`` x ``height`` CSS-pixel screen (``mobile``: a phone's
        viewport rules); waits until the page has been laid out and painted at that size."""
        self.width, self.height = width, height
        await self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                        deviceScaleFactor=1, mobile=mobile)
        await self.wait_js(f"innerWidth === {width} && innerHeight === {height} && new Promise("
                           "r => requestAnimationFrame(() => requestAnimationFrame(() => "
                           "r(true))))",
                           what=f"a {width} x {height} layout")

    async def screenshot(self) -> bytes:
        """The page as PNG bytes (viewport size, device pixels = CSS pixels)."""
        result = await self.call("Page.captureScreenshot", format="png")
        return base64.b64decode(result["data"])
