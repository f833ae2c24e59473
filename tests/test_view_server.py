"""``robotctl view``'s server over real HTTP, against a stand-in daemon (the real control server
with a recording handler): the token, loopback, CSRF and CSP rules, forwarding, and a daemon that
goes away; and its one-line errors."""

from __future__ import annotations

import http.client
import json
import socket
import sys
import time
from pathlib import Path

import pytest

from robotctl.cli import main
from robotctl.daemon.control import ControlServer
from tests.browser import ViewProcess, require_aiohttp

PAGES = ("/", "/view.js", "/view.css", "/api/snapshot", "/api/episodes?since=0", "/nothing")
ACTIONS = ("pause", "resume", "stop", "reset-done")


class FakeDaemon:
    """The control socket with a handler that records every command it is asked."""

    def __init__(self, path: Path) -> None:
        self.path, self.asked = path, []
        self.server = ControlServer(path, mode=0o660, handle=self.handle)

    def handle(self, command: str, request: dict) -> dict:
        self.asked.append(command)
        if command == "episodes":
            return {"total": 1, "episodes": [{"index": 0, "final_distance": 0.2}]}
        return {"state": "running", "link": "connected", "paused": command == "pause",
                "said": f"the daemon's own answer to {command}", "view": None}

    def close(self) -> None:
        self.server.close()


@pytest.fixture
def daemon(tmp_path):
    require_aiohttp()
    d = FakeDaemon(tmp_path / "ctl.sock")
    yield d
    d.close()


def fetch(port: int, method: str, path: str, headers: dict | None = None,
         host: str = "127.0.0.1") -> http.client.HTTPResponse:
    conn = http.client.HTTPConnection(host, port, timeout=10)
    conn.request(method, path, headers=headers or {})
    response = conn.getresponse()
    response.body = response.read()
    conn.close()
    return response


def test_bind_all_without_the_token_is_401_for_every_page_and_action(daemon, tmp_path):
    with ViewProcess(daemon.path, "--bind", "0.0.0.0", log=tmp_path / "view.log") as view:
        assert "every request needs this token" in view.line
        token = view.url.split("?token=")[1]
        port = view.port
        daemon.asked.clear()
        post = {"X-Robotctl-View": "1"}
        for path in PAGES:
            for bad in ({}, {"X-Robotctl-Token": "wrong"}, {"Cookie": "robotctl_view=wrong"}):
                r = fetch(port, "GET", path, bad)
                assert r.status == 401, (path, bad, r.status)
                assert r.getheader("Content-Security-Policy", "").startswith("default-src 'self'")
            query = path + ("&" if "?" in path else "?") + "token=x"
            assert fetch(port, "GET", query).status == 401
        for action in ACTIONS:
            assert fetch(port, "POST", f"/api/control/{action}", post).status == 401
            assert fetch(port, "POST", f"/api/control/{action}?token=wrong", post).status == 401
        assert daemon.asked == []  # nothing reached the daemon

        # with the token: the first load sets the cookie and drops the token from the address
        r = fetch(port, "GET", f"/?token={token}")
        assert r.status == 303 and r.getheader("Location") == "/"
        cookie = r.getheader("Set-Cookie")
        assert f"robotctl_view={token}" in cookie and "HttpOnly" in cookie
        assert "SameSite=Strict" in cookie
        jar = {"Cookie": f"robotctl_view={token}"}
        page = fetch(port, "GET", "/", jar)
        assert page.status == 200 and b"view.js" in page.body
        csp = page.getheader("Content-Security-Policy")
        assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp
        assert "unsafe-inline" not in csp
        assert fetch(port, "GET", "/view.js", jar).status == 200
        snap = json.loads(fetch(port, "GET", "/api/snapshot", jar).body)
        assert snap["link"] == "connected" and snap["daemon"]["command"] == "snapshot"
        # an action needs the token and the page's header (no cross-site form can send it)
        assert fetch(port, "POST", "/api/control/pause", jar).status == 403
        r = fetch(port, "POST", "/api/control/pause", {"X-Robotctl-Token": token, **post})
        assert r.status == 200
        assert json.loads(r.body)["said"] == "the daemon's own answer to pause"
        assert daemon.asked[-1] == "pause"


def test_loopback_needs_no_token_but_refuses_other_hosts_and_cross_site_posts(daemon, tmp_path):
    with ViewProcess(daemon.path, log=tmp_path / "view.log") as view:
        assert view.url == f"http://127.0.0.1:{view.port}/"
        port, post = view.port, {"X-Robotctl-View": "1"}
        page = fetch(port, "GET", "/")
        assert page.status == 200
        assert page.getheader("Content-Security-Policy").startswith("default-src 'self'")
        assert page.getheader("X-Content-Type-Options") == "nosniff"
        # DNS rebinding: a page of evil.example that resolved to 127.0.0.1 names its own host
        assert fetch(port, "GET", "/api/snapshot", {"Host": "evil.example"}).status == 403
        daemon.asked.clear()
        assert fetch(port, "POST", "/api/control/stop").status == 403  # no page header
        r = fetch(port, "POST", "/api/control/stop", {**post, "Origin": "http://evil.example"})
        assert r.status == 403
        assert fetch(port, "GET", "/api/control/stop").status == 405  # actions are POSTs
        assert "stop" not in daemon.asked
        for action in ACTIONS:
            r = fetch(port, "POST", f"/api/control/{action}",
                     {**post, "Origin": f"http://127.0.0.1:{port}"})
            assert r.status == 200
            assert json.loads(r.body)["said"] == f"the daemon's own answer to {action}"
        assert [c for c in daemon.asked if c in ACTIONS] == list(ACTIONS)
        assert fetch(port, "POST", "/api/control/drive", post).status == 404
        episodes = json.loads(fetch(port, "GET", "/api/episodes?since=0").body)
        assert episodes["total"] == 1


def test_a_daemon_that_goes_away_shows_unreachable_and_the_view_keeps_serving(daemon, tmp_path):
    with ViewProcess(daemon.path, log=tmp_path / "view.log") as view:
        port = view.port
        assert json.loads(fetch(port, "GET", "/api/snapshot").body)["link"] == "connected"
        daemon.close()
        time.sleep(0.1)
        gone = json.loads(fetch(port, "GET", "/api/snapshot").body)
        assert gone["link"] == "unreachable" and "no control socket" in gone["error"]
        r = fetch(port, "POST", "/api/control/pause", {"X-Robotctl-View": "1"})
        assert r.status == 502 and "daemon unreachable" in json.loads(r.body)["error"]
        assert fetch(port, "GET", "/").status == 200
        back = FakeDaemon(daemon.path)  # the daemon restarts: the view reconnects by itself
        try:
            time.sleep(0.1)
            assert json.loads(fetch(port, "GET", "/api/snapshot").body)["link"] == "connected"
        finally:
            back.close()
        assert view.proc.poll() is None


def test_view_errors_are_one_line(tmp_path, capsys, monkeypatch, daemon):
    missing = tmp_path / "none.sock"
    assert main(["view", "--socket", str(missing), "--port", "0"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"robotctl view: error: {missing}: no control socket (is robotctl run running?)"

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert main(["view", "--socket", str(daemon.path), "--port", str(port)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"robotctl view: error: cannot listen on 127.0.0.1:{port}: ")
    assert "another robotctl view" in err

    assert main(["view", "--socket", str(daemon.path), "--bind", "my-laptop"]) == 1
    assert "--bind 'my-laptop': expected an IP address" in capsys.readouterr().err

    monkeypatch.setitem(sys.modules, "aiohttp", None)  # the view extra not installed
    assert main(["view", "--socket", str(daemon.path)]) == 2
    assert capsys.readouterr().err.strip() == (
        "robotctl view: error: needs the view extra (aiohttp): pip install -e '.[view]'")
