"""``robotctl teleop`` in a real terminal (a pty): the arrow keys drive the simulated robot,
the recorded table drives it to the goal alone, a hung-up terminal ends it."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import sys
import threading
import time
from pathlib import Path

from robotctl.experiments.corridor import corridor_config, run_trial
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.runs.store import RunStore
from robotctl.supervised.supervisor import SupervisorTable
from robotctl.tasks.corridor import CorridorTask
from sim_backend.corridor import CORRIDOR_ROUTE

ROOT = Path(__file__).resolve().parents[1]
ARROWS = {"forward": b"\x1bOA", "right": b"\x1bOC", "left": b"\x1bOD"}  # xterm, keypad mode


class Terminal:
    """``robotctl teleop`` on a pty: keys in, the screen's bytes out."""

    def __init__(self, record: Path, *more: str) -> None:
        argv = [sys.executable, "-m", "robotctl.cli", "teleop", "--driver",
                "sim://corridor?seed=0", "--record", str(record), *more]
        env = {**os.environ, "TERM": "xterm", "ESCDELAY": "25", "PYTHONPATH": str(ROOT)}
        self.pid, self.fd = pty.fork()
        if self.pid == 0:  # the child: the pty is its controlling terminal
            os.chdir(ROOT)
            os.execve(sys.executable, argv, env)
        self.output = b""
        self._closing = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._closing.is_set():  # polled: a read blocked in close() holds the pty
            if not select.select([self.fd], [], [], 0.05)[0]:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:
                return
            if not data:
                return
            self.output += data

    def hang_up(self) -> None:
        """Close the terminal's master side, as a dropped ssh connection does."""
        self._closing.set()
        self._reader.join(timeout=5)
        os.close(self.fd)

    def wait_for(self, pattern: bytes, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not re.search(pattern, self.output):
            if time.monotonic() > deadline:
                raise AssertionError(f"no {pattern!r} on the screen: {self.output[-400:]!r}")
            time.sleep(0.02)

    def send(self, keys: bytes) -> None:
        os.write(self.fd, keys)

    def exit_status(self, timeout_s: float = 20.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                return os.waitstatus_to_exitcode(status)
            time.sleep(0.02)
        os.kill(self.pid, 9)
        raise AssertionError("teleop did not exit")


def test_teleop_records_a_route_that_drives_the_robot_to_the_goal(tmp_path):
    record = tmp_path / "route.json"
    term = Terminal(record)
    term.wait_for(rb"allowed: stop, forward")
    term.send(ARROWS["right"])  # masked at the start: refused, not driven nor recorded
    term.wait_for(rb"right is masked here")
    for n, move in enumerate(CORRIDOR_ROUTE, start=1):
        term.send(ARROWS[move])
        term.wait_for(rb"moves recorded: %d " % n)
    term.wait_for(rb"left: goal")
    term.send(b"q")
    assert term.exit_status() == 0
    term.wait_for(rb"recorded 20 moves into .*route.json; motors stopped")
    config = RunConfig(run=RunSpec(task="corridor", learner="tabular"))
    deds = CorridorTask(config.corridor).deds
    table = SupervisorTable.load(record, deds)
    assert [a for _, a in table.pairs] == [("stop", "forward", "right", "left").index(m)
                                           for m in CORRIDOR_ROUTE]
    alone = run_trial(corridor_config(config, alpha=0.5, obstacles=False, p_supervisor=1.0,
                                      supervisor=record, episodes=1, seed=4))
    assert alone["episodes"][0]["outcome"] == "goal"


def test_a_hung_up_terminal_ends_teleop_and_keeps_the_record(tmp_path):
    record = tmp_path / "route.json"
    term = Terminal(record)
    term.wait_for(rb"allowed: stop, forward")
    term.send(ARROWS["forward"])
    term.wait_for(rb"moves recorded: 1 ")
    term.hang_up()
    assert term.exit_status() == 143
    config = RunConfig(run=RunSpec(task="corridor", learner="tabular"))
    table = SupervisorTable.load(record, CorridorTask(config.corridor).deds)
    assert [a for _, a in table.pairs] == [1]


def test_ctrl_c_ends_teleop_and_keeps_the_record(tmp_path):
    record = tmp_path / "route.json"
    term = Terminal(record)
    term.wait_for(rb"allowed: stop, forward")
    term.send(ARROWS["forward"])
    term.wait_for(rb"moves recorded: 1 ")
    term.send(b"\x03")
    assert term.exit_status() == 130
    term.wait_for(rb"interrupted; motors stopped")
    term.hang_up()
    assert len(json.loads(record.read_text())["pairs"]) == 1


def test_supervised_learning_records_vetoes_rewards_and_the_supervisors_choices(tmp_path):
    record, out = tmp_path / "route.json", tmp_path / "run"
    term = Terminal(record, "--learn", str(out))
    term.wait_for(rb"step 1\b")
    term.send(b"\r")  # accept
    term.wait_for(rb"step 2\b")
    term.send(b"v")  # veto: the robot stops instead
    term.wait_for(rb"step 3\b")
    term.send(b"+")
    term.wait_for(rb"added reward: \+100")
    term.send(b"\r")
    term.wait_for(rb"step 4\b")
    term.send(ARROWS["forward"])  # the person's own move
    term.wait_for(rb"step 5\b")
    term.send(b"q")
    assert term.exit_status() == 0
    term.wait_for(rb"learning released; .*run.db holds it; motors stopped")
    with RunStore.open(out / "run.db") as store:
        exp = store.experiences()
        acts = store.interventions()
    assert list(exp["step"]) == [0, 1, 2, 3]
    kinds = {(a["step"], a["kind"]) for a in acts}
    assert {(1, "veto"), (1, "person"), (2, "reward"), (3, "person")} <= kinds
    assert exp["action"][1, 0] == -0.75  # Stop was carried out, not the vetoed move
    (reward,) = [a for a in acts if a["kind"] == "reward"]
    assert reward["value"] == 100.0
    assert exp["reward"][2] == 100.0 - 3 * 1.75  # the step's own reward plus the person's
    supervisor = {a["step"] for a in acts if a["kind"] == "supervisor"}
    assert supervisor <= {0, 2} and 1 not in supervisor
    assert [a for _, a in SupervisorTable.load(record, CorridorTask(
        RunConfig().corridor).deds).pairs] == [1]
