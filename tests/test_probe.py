"""``bench.probe``: its verdicts on hand-written outcomes, and real cases run through it.

The real cases run robotctl in forks and (``--spawn``) fresh interpreters, as the probe does:
a refused NaN is clean, a run that never ends is killed at the limit and counted as a hang.
"""

from __future__ import annotations

import json
import re
import time

from bench.probe import Probe, _error_line, _store_loss, _tree, judge, main
from bench.probe_cases import Case, all_cases, toml

REFUSED = ("robotctl sim: error: c.toml: line 2: loop.action_time_s: expected a duration > 0 s, "
           "got nan\n")
USAGE = ("usage: robotctl sim [-h] [--task {centre}]\n                    [--episodes EPISODES]\n"
         "robotctl sim: error: argument --episodes: invalid int value: 'x'\n")


# a daemon that waits for ever for a person to put the robot back: next to no CPU, as a blocked
# command uses
FOREVER = ["run", "--config", "c.toml", "--confirm-resets"]
DAEMON = {"c.toml": toml({"run": {"episodes": 1, "eval_episodes": 0},
                          "daemon": {"run_dir": "run", "socket": "ctl.sock"}})}


def case(**kw) -> Case:
    return Case(**{"group": "sim", "name": "n", "argv": ["sim"], "names": ("action_time_s",),
                   **kw})


def test_the_verdicts():
    assert judge(case(), 1, 0.1, REFUSED, [], []) == []
    assert _error_line(USAGE) == (["robotctl sim: error: argument --episodes: invalid int "
                                   "value: 'x'"], True)
    assert judge(case(names=("--episodes",)), 2, 0.1, USAGE, [], []) == []
    assert judge(case(), 0, 0.1, "", [], []) == ["accepted (exit 0)"]
    assert judge(case(), None, 10.0, "", [], []) == ["hang (killed after 10 s)"]
    assert judge(case(), None, 10.0, "", [], [], 9.5) == [
        "hang (killed after 10 s, 9.5 s of CPU)"]
    tb = "Traceback (most recent call last):\n  File x\nOverflowError: no\n"
    assert judge(case(), 1, 0.1, tb, [], [])[:2] == ["traceback", "lines (3 stderr lines)"]
    assert "unnamed" in judge(case(names=("settle_time_s",)), 1, 0.1, REFUSED, [], [])
    assert judge(case(), 1, 0.1, REFUSED, ["out", "out/run.db"], []) == ["wrote out, out/run.db"]
    assert judge(case(), 1, 0.1, "INFO x: y\n" + REFUSED, [], []) == ["lines (2 stderr lines)"]
    assert judge(case(), -9, 0.1, REFUSED, [], []) == ["signal 9"]
    # a control must succeed; a keep-case is judged by what it kept
    assert judge(case(control=True), 0, 1.0, "progress\n", ["out"], []) == []
    assert judge(case(control=True), 1, 1.0, REFUSED, [], []) == ["base failed (exit 1)"]
    assert judge(case(keeps=("victim",)), 0, 1.0, "", [], ["victim changed"]) == [
        "lost victim changed"]


def test_every_subcommand_and_every_config_table_has_cases():
    groups = {c.group for c in all_cases()}
    from robotctl.cli import COMMANDS
    for command in COMMANDS:
        assert any(g == command or g.startswith(command + " ") for g in groups), command
    from robotctl.runs.config import RunConfig
    for table in RunConfig.__dataclass_fields__:
        assert f"config [{table}]" in groups, table


def _run(tmp_path, cases, **kw) -> dict:
    probe = Probe(tmp_path / "probe", jobs=2, timeout_s=kw.pop("timeout_s", 30.0),
                  memory_gib=2.0, spawn=kw.pop("spawn", False))
    probe.root.mkdir()
    out = {}
    probe.run(cases, lambda c, o: out.__setitem__(c.name, o))
    return out


def _tiny(extra: str) -> dict:
    return {"c.toml": toml({"run": {"episodes": 1, "eval_episodes": 0},
                            "centre": {"steps_per_episode": 3}}) + extra}


def test_real_cases_in_forks(tmp_path):
    nan = case(name="nan", argv=["sim", "--config", "c.toml", "--out", "out"],
               files=_tiny("[loop]\naction_time_s = nan\n"))
    forever = case(name="forever", argv=FOREVER, names=("--config",), files=DAEMON)
    base = case(name="base", argv=["sim", "--config", "c.toml", "--out", "out"],
                files=_tiny(""), control=True, timeout_s=120.0)  # its own, longer limit
    t0 = time.monotonic()
    out = _run(tmp_path, [nan, forever, base], timeout_s=4.0)
    assert out["nan"].reasons == [] and out["nan"].rc == 1, out["nan"]
    # a command that waits for ever is killed at the limit; if it used under a quarter of the
    # limit in CPU (a starved machine, perhaps) it is tried again at twice the limit, so it is
    # killed after 8 s, or after 4 s having used at least 1 s of CPU (an emulated interpreter's
    # start can, and then the retry rule must not fire)
    (why,) = out["forever"].reasons
    m = re.fullmatch(r"hang \(killed after (\d+) s, ([\d.]+) s of CPU\)", why)
    assert m is not None, why
    killed_after, cpu = int(m[1]), float(m[2])
    assert killed_after == 8 or (killed_after == 4 and cpu >= 1.0), why
    assert out["forever"].rc is None
    assert out["base"].reasons == [] and out["base"].rc == 0, out["base"]
    assert killed_after + (4 if killed_after == 8 else 0) <= time.monotonic() - t0 < 90


def test_fresh_interpreters_give_the_same_verdicts(tmp_path):
    nan = case(name="nan", argv=["sim", "--config", "c.toml", "--out", "out"],
               files=_tiny("[loop]\naction_time_s = nan\n"))
    forever = case(name="forever", argv=FOREVER, names=("--config",), files=DAEMON)
    out = _run(tmp_path, [nan, forever], timeout_s=6.0, spawn=True)
    assert out["nan"].reasons == [] and out["nan"].rc == 1, out["nan"]
    # at 6 s, or at 12 s if its imports took less than a quarter of the first 6 s
    assert out["forever"].reasons[0].startswith("hang (killed after "), out["forever"]
    assert out["forever"].rc is None


def test_what_a_case_wrote_and_what_it_lost(tmp_path):
    (tmp_path / "kept").write_text("x")
    before = _tree(tmp_path)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "run.db").write_text("")
    assert sorted(set(_tree(tmp_path)) - set(before)) == ["out", "out/run.db"]
    old = {"episodes": ["(0, 'a')", "(1, 'b')"], "experiences": ["e0", "e1"]}
    assert _store_loss(old, {"episodes": [*old["episodes"], "(2, 'c')"],
                             "experiences": ["e0", "e1", "e2"]}) == ""
    assert _store_loss(old, {"episodes": ["(0, 'a')"], "experiences": ["e1"]}) == (
        "1 of 2 episodes gone or rewritten, 1 of 2 experiences gone or rewritten")


def test_the_command_line(tmp_path, capsys):
    assert main(["--only", "plot errors", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "plot errors" in listed and listed.strip().endswith("cases")
    report = tmp_path / "probe.json"
    assert main(["--only", "view", "--json", str(report), "--timeout", "20"]) == 0
    printed = capsys.readouterr().out
    data = json.loads(report.read_text())
    assert data["counts"]["view"]["clean"] + data["counts"]["view"].get("failed", 0) == len(
        data["cases"])
    assert "view" in printed and all(c["group"] == "view" for c in data["cases"])
