"""The live view's cost: the daemon's control-step p99 with the page open against without.

Starts ``robotctl run`` on the simulator (realtime clock, ``--action-time-s`` actions) and
``robotctl view`` beside it, then alternates blocks of ``--block-s`` seconds without a page and
with the page open in Debian's headless chromium (tests/browser.py: DevTools protocol, no
browser download), so that both meet the same background load on a shared machine. At the end
of each block it reads the daemon's own figure, the loop latency p99 over its last 1000 steps
(``robotctl ctl status``'s ``loop_p99_ms``; a block is longer than 1000 steps, so the window
lies inside it), and, with the page open, the frames the page drew per second. The peer: the
same daemon without a page. Chromium runs on the same two cores as the daemon here, which a
robot's viewer on a laptop would not.

    python -m bench.view_cost [--quick] [--screenshot docs/view.png] [--json FILE]

``--daemon-side`` measures the daemon's own share of the cost more finely: the same run in this
process (``build``, the daemon's :class:`~robotctl.daemon.live.LiveRun` and control server), a
client in another process asking for a snapshot 10 times a second during every other block of
``--block-s`` (6 s by default here), and every control step's loop latency kept with its block
(but for the first 0.3 s of a block, and the feed's ``WATCH_S`` after the client stops asking),
so that short blocks alternate with the machine's background load.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from robotctl.daemon.control import request
from tests.browser import Chromium, ViewProcess, chromium_path

REPO = Path(__file__).resolve().parents[1]
CONFIG = """
[run]
episodes = 100000
clock = "realtime"
[loop]
action_time_s = {action}
[centre]
steps_per_episode = 100
"""


def start_daemon(root: Path, action_s: float) -> tuple[subprocess.Popen, Path]:
    (root / "state").mkdir(parents=True)
    (root / "runtime").mkdir(mode=0o750)
    config = root / "robotctl.toml"
    config.write_text(CONFIG.format(action=action_s))
    env = {**os.environ, "PYTHONPATH": str(REPO), "STATE_DIRECTORY": str(root / "state"),
           "RUNTIME_DIRECTORY": str(root / "runtime")}
    for name in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
        env.pop(name, None)
    log = (root / "daemon.log").open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "robotctl.cli", "run", "--config",
                             str(config)], stdout=subprocess.DEVNULL, stderr=log, env=env)
    sock = root / "runtime" / "robotctl.sock"
    deadline = time.monotonic() + 60
    while True:
        try:
            if request(sock, "status").get("state") == "running":
                return proc, sock
        except Exception:  # noqa: BLE001 - not up yet
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"the daemon did not start: {(root / 'daemon.log').read_text()}")
        time.sleep(0.2)


async def with_page(url: str, sock: Path, root: Path, seconds: float, shot: Path | None,
                    nice: int = 0) -> tuple[float, dict]:
    """Keep the page open for ``seconds``; the frames it drew per second over them, and the
    daemon's status at the end, read while the page is still open (chromium's start, a burst
    of a few seconds, lies more than 1000 steps back by then; its exit comes after)."""
    async with Chromium(root / "chromium", nice=nice) as page:
        await page.navigate(url)
        await page.wait_js("window.robotctlView.framesDrawn > 0", what="a frame", timeout_s=30)
        t0, n0 = time.monotonic(), await page.js("window.robotctlView.framesDrawn")
        await asyncio.sleep(seconds)
        n1 = await page.js("window.robotctlView.framesDrawn")
        fps = (n1 - n0) / (time.monotonic() - t0)
        status = request(sock, "status")
        if shot is not None:
            shot.write_bytes(await page.screenshot())
        return fps, status


async def with_poller(url: str, seconds: float) -> float:
    """Poll the view server's snapshot like the page does (every 0.1 s), without a browser on
    this machine; the new frames per second it got."""
    import aiohttp

    seqs = set()
    end = time.monotonic() + seconds
    async with aiohttp.ClientSession() as session:
        while (now := time.monotonic()) < end:
            async with session.get(url + "api/snapshot") as r:
                data = await r.json()
            view = (data.get("daemon") or {}).get("view")
            if view:
                seqs.add(view["frame_seq"])
            await asyncio.sleep(max(0.0, 0.1 - (time.monotonic() - now)))
    return len(seqs) / seconds


CLIENT = """
import os, sys, time
from robotctl.daemon.control import request
sock, flag = sys.argv[1], sys.argv[2]
while os.path.exists(sock):
    t = time.monotonic()
    if os.path.exists(flag):
        try:
            request(sock, "snapshot")
        except Exception:
            pass
    time.sleep(max(0.0, 0.1 - (time.monotonic() - t)))
"""


def daemon_side(seconds: float, block_s: float, action_s: float) -> dict:
    """See the module docstring; the loop latency p50/p99 of the steps without and with."""
    import tomllib

    import numpy as np

    from robotctl.daemon.control import ControlServer
    from robotctl.daemon.live import LiveRun
    from robotctl.daemon.view_feed import WATCH_S
    from robotctl.runs.build import build
    from robotctl.runs.config import RunConfig, from_mapping

    config = from_mapping(RunConfig, tomllib.loads(CONFIG.format(action=action_s)), "bench")
    samples: dict[bool, list[float]] = {False: [], True: []}
    compute: dict[bool, list[float]] = {False: [], True: []}  # the stages but the action
    with tempfile.TemporaryDirectory(prefix="view-cost-") as tmp:
        sock, flag = Path(tmp) / "ctl.sock", Path(tmp) / "watching"
        live = LiveRun(config.loop)
        state = {"on": False, "next": time.monotonic() + 5.0, "skip_until": 0.0,
                 "end": time.monotonic() + 5.0 + seconds}

        def hook(r) -> None:
            now = time.monotonic()
            if now >= state["end"]:
                raise KeyboardInterrupt("done")
            if now >= state["next"]:
                state["on"] = not state["on"]
                if state["on"]:
                    flag.touch()
                else:
                    flag.unlink(missing_ok=True)
                # not counted: the client's first ask, and the feed's WATCH_S after its last
                state["next"] = now + block_s
                state["skip_until"] = now + (0.3 if state["on"] else WATCH_S + 0.3)
            elif now >= state["skip_until"]:
                loop_ms = 1000 * (sum(r.timings.values()) - action_s)
                samples[state["on"]].append(loop_ms)
                compute[state["on"]].append(
                    1000 * sum(t for k, t in r.timings.items() if k != "act"))

        with ControlServer(sock, mode=0o660, handle=live.handle), \
                build(config, source="bench") as run:
            live.attach(run)
            run.controller.hooks.append(hook)
            client = subprocess.Popen([sys.executable, "-c", CLIENT, str(sock), str(flag)],
                                      env={**os.environ, "PYTHONPATH": str(REPO)})
            try:
                run.execute()
            except KeyboardInterrupt:
                pass
            finally:
                live.close()
        client.wait(10)
        encodings = live.feed.encodings
    out = {}
    for on, label in ((False, "without"), (True, "with")):
        x, c = np.array(samples[on]), np.array(compute[on])
        out[label] = {"steps": len(x), "p50_ms": float(np.percentile(x, 50)),
                      "p99_ms": float(np.percentile(x, 99)),
                      "compute_p50_ms": float(np.percentile(c, 50)),
                      "compute_p99_ms": float(np.percentile(c, 99))}
    out["encodings"] = encodings
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="2 blocks of each kind, 30 s each")
    p.add_argument("--blocks", type=int, default=4, help="blocks of each kind (default 4)")
    p.add_argument("--block-s", type=float, default=45.0, help="seconds per block (default 45)")
    p.add_argument("--action-time-s", type=float, default=0.02,
                   help="action time, s (default 0.02: about 40 steps a second)")
    p.add_argument("--screenshot", type=Path, default=None,
                   help="save a screenshot of the page at the end of the last block")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    p.add_argument("--client", choices=("chromium", "http"), default="chromium",
                   help="what watches: the page in headless chromium (default), or a plain "
                   "HTTP client polling like the page (the daemon's side of the cost alone)")
    p.add_argument("--browser-nice", type=int, default=0, metavar="N",
                   help="run chromium at this niceness (default 0; 19: a viewer that yields "
                   "the CPU to the robot, as one on another machine does)")
    p.add_argument("--daemon-side", action="store_true",
                   help="the daemon's share only, in this process, in short blocks (see above)")
    p.add_argument("--seconds", type=float, default=240.0,
                   help="--daemon-side: seconds in all (default 240)")
    args = p.parse_args()
    if args.daemon_side:
        block = args.block_s if "--block-s" in sys.argv else 6.0
        r = daemon_side(args.seconds, block, args.action_time_s)
        a, b = r["without"], r["with"]
        print(f"daemon side, {args.seconds:g} s in blocks of {block:g} s, actions "
              f"{1e3 * args.action_time_s:g} ms, {r['encodings']} encodings:")
        for label, x in (("without a view", a), ("with a view", b)):
            print(f"  {label:<15} loop p99 {x['p99_ms']:6.2f} ms   stages but the action: "
                  f"p50 {x['compute_p50_ms']:.2f} ms, p99 {x['compute_p99_ms']:.2f} ms   "
                  f"({x['steps']} steps)")
        print(f"  with/without: loop p99 {100 * (b['p99_ms'] / a['p99_ms'] - 1):+.1f}%, stages "
              f"p99 {100 * (b['compute_p99_ms'] / a['compute_p99_ms'] - 1):+.1f}%")
        if args.json is not None:
            args.json.write_text(json.dumps(r, indent=2))
        return
    if args.quick:
        args.blocks, args.block_s = 2, 30.0
    if chromium_path() is None:
        raise SystemExit("needs Debian's chromium: apt-get install -y chromium chromium-driver")
    with tempfile.TemporaryDirectory(prefix="view-cost-") as tmp:
        root = Path(tmp)
        proc, sock = start_daemon(root, args.action_time_s)
        try:
            with ViewProcess(sock, log=root / "view.log") as view:
                time.sleep(5.0)  # warm-up: the learner's first updates
                rows = []
                for block in range(2 * args.blocks):
                    page = block % 2 == 1
                    last = block == 2 * args.blocks - 1
                    t0 = time.monotonic()
                    fps = status = None
                    if page and args.client == "http":
                        fps = asyncio.run(with_poller(view.url, args.block_s))
                    elif page:
                        fps, status = asyncio.run(with_page(
                            view.url, sock, root, args.block_s,
                            args.screenshot if last else None, args.browser_nice))
                    else:
                        time.sleep(args.block_s)
                    status = status or request(sock, "status")
                    rows.append({"page": page, "loop_p99_ms": status["loop_p99_ms"],
                                 "fps": fps, "seconds": time.monotonic() - t0,
                                 "drop_rate": status["drop_rate"]})
                    print(f"block {block + 1}: {'page open' if page else 'no page  '}  "
                          f"loop p99 {status['loop_p99_ms']:.2f} ms"
                          + (f"  page {fps:.1f} frames/s" if fps is not None else ""),
                          flush=True)
        finally:
            proc.terminate()
            proc.wait(30)
    without = [r["loop_p99_ms"] for r in rows if not r["page"]]
    with_ = [r["loop_p99_ms"] for r in rows if r["page"]]
    fps = [r["fps"] for r in rows if r["page"]]
    a, b = statistics.median(without), statistics.median(with_)
    print(f"\ncontrol step p99 (daemon's loop latency, last 1000 steps), median of "
          f"{args.blocks} blocks of {args.block_s:g} s, actions {1e3 * args.action_time_s:g} ms:")
    print(f"  {'without the page':<18} {a:7.2f} ms   (blocks: "
          f"{', '.join(f'{x:.2f}' for x in without)})")
    print(f"  {'with the page':<18} {b:7.2f} ms   (blocks: "
          f"{', '.join(f'{x:.2f}' for x in with_)})   {100 * (b / a - 1):+.1f}%")
    print(f"  page frame rate    {statistics.median(fps):7.1f} frames/s drawn (median)")
    if args.json is not None:
        args.json.write_text(json.dumps({"blocks": rows, "without_p99_ms": a, "with_p99_ms": b,
                                         "fps": statistics.median(fps)}, indent=2))
    if args.screenshot is not None:
        print(f"wrote {args.screenshot}")


if __name__ == "__main__":
    main()
