"""docs/view.md's screenshot of ``robotctl view``, from a real run: the README's two commands.

Runs ``robotctl sim --task centre --learner wirefit --episodes 300 --seed 0 --view`` (lockstep,
so it learns in fast forward) and ``robotctl view`` against its socket, opens the page in
Debian's headless chromium (tests/browser.py), waits until ``--episodes`` episodes are done,
saves the page as PNG and stops the run through the page's own Stop button (two clicks).

    python -m bench.view_screenshot --out docs/view.png [--episodes 40]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from robotctl.daemon.control import request
from tests.browser import Chromium, ViewProcess

REPO = Path(__file__).resolve().parents[1]


async def shoot(url: str, sock: Path, root: Path, episodes: int, out: Path) -> None:
    async with Chromium(root / "chromium", width=1500, height=975) as page:
        await page.navigate(url)
        deadline = time.monotonic() + 600
        while request(sock, "status").get("episodes_done", 0) < episodes:
            if time.monotonic() > deadline:
                raise SystemExit(f"fewer than {episodes} episodes in 10 minutes")
            await asyncio.sleep(0.5)
        await page.wait_js(f"window.robotctlView.episodes.length >= {episodes}",
                           what="the learning curve", timeout_s=10)
        await asyncio.sleep(1.0)
        out.write_bytes(await page.screenshot())
        await page.click("#btn-stop")
        await page.click("#btn-stop")
        await page.wait_js("(a => a && a.command === 'stop')(window.robotctlView.lastAnswer)",
                           what="stop's answer")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--episodes", type=int, default=40, help="episodes before the shot")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="view-shot-") as tmp:
        root = Path(tmp)
        sock = root / "watch" / "robotctl.sock"
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        log = (root / "sim.log").open("wb")
        sim = subprocess.Popen(
            [sys.executable, "-m", "robotctl.cli", "sim", "--task", "centre", "--learner",
             "wirefit", "--episodes", "300", "--seed", "0", "--view", "--out",
             str(root / "watch")], stdout=subprocess.DEVNULL, stderr=log, env=env)
        try:
            deadline = time.monotonic() + 60
            while not sock.exists():
                if sim.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit((root / "sim.log").read_text())
                time.sleep(0.1)
            with ViewProcess(sock, log=root / "view.log") as view:
                asyncio.run(shoot(view.url, sock, root, args.episodes, args.out))
            print(f"sim exited {sim.wait(30)}; wrote {args.out}")
        finally:
            if sim.poll() is None:
                sim.kill()
                sim.wait(10)


if __name__ == "__main__":
    main()
