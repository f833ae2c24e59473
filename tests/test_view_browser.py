"""``robotctl view`` in a real headless chromium, against a real daemon on the simulator.

The daemon runs with ``--confirm-resets`` so that the simulator asks for ``reset-done`` before
every episode, as a real robot does: the page must show the prompt and its button answer it.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from robotctl.cli import main
from robotctl.daemon.control import request
from tests.browser import Chromium, ViewProcess, require_browser
from tests.daemon_harness import Daemon

pytestmark = pytest.mark.browser

CONFIG = """
[run]
episodes = 100000
clock = "realtime"
[loop]
action_time_s = 0.5
[centre]
steps_per_episode = 400
"""
MARK_BGR = (255, 229, 0)  # the page's centroid marker, #00e5ff
LAPTOP = (1280, 800)  # CSS pixels: the page must fit it with Pause and Stop in sight
PHONE = (390, 844)  # a phone held upright
LAYOUT = """(() => {
  const box = (e) => {
    const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
  const shown = (id) => {
    const e = document.getElementById(id); return e.offsetParent ? box(e) : null; };
  return {scroll: document.documentElement.scrollWidth, width: innerWidth, height: innerHeight,
          buttons: {pause: shown('btn-pause'), resume: shown('btn-resume'), stop: shown('btn-stop'),
                    reset: shown('btn-reset')},
          panels: [...document.querySelectorAll('header, .banner, .panel, canvas')]
            .filter(e => e.offsetParent || e.tagName === 'HEADER')
            .map(e => [e.id || e.tagName, box(e)])};
})()"""


def ctl_status(d: Daemon, capsys) -> dict:
    """``robotctl ctl status --json``, as a person would run it."""
    capsys.readouterr()
    assert main(["ctl", "status", "--json", "--socket", str(d.socket)]) == 0
    return json.loads(capsys.readouterr().out)


def steady_snapshot(d: Daemon) -> dict:
    """The paused daemon's view, once its feed has encoded the last decision."""
    deadline = time.monotonic() + 10
    last = request(d.socket, "snapshot")["view"]
    while True:
        time.sleep(0.5)
        now = request(d.socket, "snapshot")["view"]
        if now is not None and last is not None and (now["seq"], now["frame_seq"]) == (
                last["seq"], last["frame_seq"]):
            return now
        assert time.monotonic() < deadline, "the view kept changing while paused"
        last = now


def test_the_page_shows_the_robot_and_its_buttons_act_through_the_daemon(tmp_path, capsys):
    require_browser()
    t0 = time.monotonic()
    with Daemon(tmp_path, CONFIG, args=("--confirm-resets",)) as d:
        d.wait_ready()
        d.wait_for("the first reset prompt", lambda: d.status().get("waiting_reset"), 30)
        with ViewProcess(d.socket, log=tmp_path / "view.log") as view:
            assert view.url.startswith("http://127.0.0.1:")
            fps = asyncio.run(_drive(d, view, tmp_path, capsys))
        d.terminate()
        assert d.proc.returncode == 0, d.stderr()
    with capsys.disabled():
        print(f"\nbrowser test: page drew {fps:.1f} frames/s; {time.monotonic() - t0:.1f} s; "
              f"screenshot {tmp_path / 'view.png'}")


async def check_layout(page: Chromium, size: tuple[int, int], shot: Path, *,
                       buttons_in_sight: bool) -> dict:
    """Lay the page out at ``size``; no sideways scroll, every panel and canvas inside the
    width, and (``buttons_in_sight``) every shown button inside the viewport without scrolling.
    Saves a screenshot to ``shot``."""
    await page.set_viewport(*size, mobile=size == PHONE)
    assert await page.js("scrollY") == 0
    layout = await page.js(LAYOUT)
    shot.write_bytes(await page.screenshot())
    w, h = layout["width"], layout["height"]
    assert (w, h) == size, layout
    assert layout["scroll"] <= w, f"{size}: the page is {layout['scroll']} px wide: it scrolls"
    for name, (left, _, right, _) in layout["panels"]:
        assert left >= 0 and right <= w, f"{size}: {name} spans {left:.0f}..{right:.0f} px"
    if buttons_in_sight:
        for name, b in layout["buttons"].items():
            if name != "reset" or b is not None:
                assert b is not None, f"{size}: no {name} button shown"
                assert b[0] >= 0 and b[1] >= 0 and b[2] <= w and b[3] <= h, (
                    f"{size}: {name} at {[round(v) for v in b]}, outside the {w} x {h} screen")
    return layout


async def _drive(d: Daemon, view: ViewProcess, tmp_path, capsys) -> float:
    async with Chromium(tmp_path / "chromium") as page:
        wide = (page.width, page.height)  # the camera canvas at its own size: 1 px per pixel
        await page.navigate(view.url)
        # -- the reset prompt appears, and its button answers it ----------------------------
        prompt = await page.wait_js("!document.getElementById('reset').hidden && "
                                    "document.getElementById('reset-prompt').textContent",
                                    what="the reset prompt on the page")
        assert prompt == d.status()["waiting_reset"]
        assert prompt.startswith("episode 1: put the robot")
        # -- laid out for a laptop (Pause, Stop and Reset done in sight) and for a phone ------
        layout = await check_layout(page, LAPTOP, tmp_path / "reset-prompt.png",
                                    buttons_in_sight=True)
        assert layout["buttons"]["reset"] is not None
        await check_layout(page, PHONE, tmp_path / "reset-prompt-phone.png",
                           buttons_in_sight=False)
        await page.set_viewport(*wide)
        await page.click("#btn-reset")
        answer = await page.wait_js("window.robotctlView.lastAnswer", what="an answer")
        assert answer["ok"] is True and answer["command"] == "reset-done", answer
        shown = await page.js("document.getElementById('answer').textContent")
        assert shown.startswith("reset-done: done")
        d.wait_for("the episode to start", lambda: not d.status().get("waiting_reset"), 10)
        await page.wait_js("document.getElementById('reset').hidden", what="prompt gone")

        # -- the camera image changes over two seconds --------------------------------------
        digest = ("(() => { const c = document.getElementById('camera'); const p = "
                  "c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let h = 0; "
                  "for (let i = 0; i < p.length; i += 7) h = (h * 31 + p[i]) >>> 0; "
                  "return [h, window.robotctlView.framesDrawn]; })()")
        await page.wait_js("window.robotctlView.framesDrawn > 0", what="a camera frame")
        first, drawn0 = await page.js(digest)
        await asyncio.sleep(2.0)
        second, drawn1 = await page.js(digest)
        assert first != second, "the camera image did not change in 2 s"
        fps = (drawn1 - drawn0) / 2.0  # at 0.5 s actions: live frames between the steps
        assert fps >= 5, f"only {fps:.1f} frames per second drawn"

        # -- pause: robotctl ctl status says paused -----------------------------------------
        await page.click("#btn-pause")
        answer = await page.wait_js("(a => a && a.command === 'pause' && a)"
                                    "(window.robotctlView.lastAnswer)", what="pause's answer")
        assert answer["ok"] is True and answer["paused"] is True
        d.wait_for("paused", lambda: d.status()["state"] == "paused", 10)
        status = ctl_status(d, capsys)
        assert status["state"] == "paused" and status["paused"] is True

        # -- the overlay marks the patch where the daemon says it is, for the same frame ------
        snap = steady_snapshot(d)
        drawn = await page.wait_js(
            f"(v => v && v.frameSeq === {snap['frame_seq']} && v)(window.robotctlView.lastDrawn)",
            what=f"frame {snap['frame_seq']} drawn")
        (x, y), (px, py) = snap["centroids"]["red"], drawn["centroids"]["red"]
        assert abs(x - px) <= 2 and abs(y - py) <= 2, (snap["centroids"], drawn["centroids"])
        # ... and in the pixels: the marker's colour at the centroid, in a screenshot
        box = await page.js("(() => { const r = document.getElementById('camera')"
                            ".getBoundingClientRect(); return [r.left, r.top, r.width, "
                            "r.height]; })()")
        shot = await page.screenshot()
        (tmp_path / "view.png").write_bytes(shot)
        image = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_COLOR)
        cw, ch = drawn["canvas"]
        mx, my = drawn["marks"]["red"]
        sx = box[0] + mx * box[2] / cw
        sy = box[1] + my * box[3] / ch
        # the marker is centred on the daemon's centroid, mapped to the screen
        w, h = drawn["source"]
        assert abs(sx - (box[0] + (x + 0.5) * box[2] / w)) <= 2
        assert abs(sy - (box[1] + (y + 0.5) * box[3] / h)) <= 2
        patch = image[round(sy) - 1:round(sy) + 2, round(sx) - 1:round(sx) + 2].reshape(-1, 3)
        nearest = np.abs(patch.astype(int) - MARK_BGR).sum(axis=1).min()
        assert nearest <= 60, f"no marker colour at ({sx:.0f}, {sy:.0f}): {patch.tolist()}"
        offered = d.status()["learner"]["offered"]

        # -- resume undoes it ---------------------------------------------------------------
        await page.click("#btn-resume")
        answer = await page.wait_js("(a => a && a.command === 'resume' && a)"
                                    "(window.robotctlView.lastAnswer)", what="resume's answer")
        assert answer["ok"] is True and answer["paused"] is False
        d.wait_for("steps after resume", lambda: d.status()["learner"]["offered"] > offered, 10)
        status = ctl_status(d, capsys)
        assert status["state"] == "running" and status["paused"] is False

        # -- the value surface and the numbers are drawn --------------------------------------
        state = await page.js("document.getElementById('n-state').textContent")
        explore = await page.js("document.getElementById('n-explore').textContent")
        assert state.startswith("(") and explore.split()[0] in ("random", "greedy")
        assert await page.js("document.getElementById('daemon-link').textContent") == (
            "daemon: connected")
        # -- running, without the prompt, at both sizes again -------------------------------
        await check_layout(page, LAPTOP, tmp_path / "view-1280x800.png", buttons_in_sight=True)
        await check_layout(page, PHONE, tmp_path / "view-390x844.png", buttons_in_sight=False)
        errors = [c for c in page.console if "Error" in c or "error" in c]
        assert not errors, errors
    return fps
