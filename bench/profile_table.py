"""``robotctl profile`` on the simulator and through the Thymio link, as BENCHMARKS.md tables.

Runs ``robotctl profile`` (a child process each) on the simulator with wire fitting and, with
``--thymio``, through a private aseba stack (dbus-daemon, headless asebaplayground, asebamedulla;
tests/aseba_stack.py) with replayed camera frames of the simulator's red patch and a classifier
fitted to them, then prints one Markdown table per profile. ``--from FILE...`` only tabulates
JSON files ``robotctl profile`` wrote.

Run from the repository root: ``.venv/bin/python -m bench.profile_table [--seconds 60]
[--blocks 1] [--thymio] [--out DIR]``. Figures are whole-machine wall times: noisy on a shared
machine, for sizing, not for thresholds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROWS = ("policy", "act", "capture", "classify", "read", "observe", "offer")


def _f(v: float | None) -> str:
    return "-" if v is None else (f"{v:.3f}" if v < 100 else f"{v:.1f}")


def markdown(data: dict) -> str:
    """One profile's figures as a Markdown table (ms; swap in us)."""
    def row(label: str, fig: dict, unit: str = "ms", bold: bool = False) -> str:
        cells = [_f(fig[p].get(f"p{q}_{unit}")) for p in ("idle", "busy")
                 for q in ("50", "99", "99.9")]
        if bold:
            cells[1], cells[4] = f"**{cells[1]}**", f"**{cells[4]}**"
        return f"| {label} ({unit}) | " + " | ".join(cells) + " |"

    lines = ["| stage | idle p50 | idle p99 | idle p99.9 | busy p50 | busy p99 | busy p99.9 |",
             "|---|---|---|---|---|---|---|"]
    lines += [row(name, data["stages"][name]) for name in ROWS if name in data["stages"]]
    lines.append(row("**loop - action**", data["loop"], bold=True))
    lines.append(row("sensing age", data["sensing_age"]))
    lines.append(row("**swap**", data["swap"], "us", bold=True))
    for name in ("learn", "publish"):
        f = data["learner_update"][name]
        lines.append(f"| learner {name} (ms) | | | | {_f(f['p50_ms'])} | {_f(f['p99_ms'])} | "
                     f"{_f(f['p99.9_ms'])} |")
    idle, busy, a = data["phases"]["idle"], data["phases"]["busy"], data["acceptance"]
    blocks = data.get("blocks", 1)
    lines.append("")
    lines.append(
        f"{data['driver'].split('?')[0]}, {data['learner']}, action "
        f"{1e3 * data['action_time_s']:g} ms, 2 x {data['phase_s']:g} s"
        f"{f' in {blocks} blocks each' if blocks > 1 else ''}: "
        f"idle {idle['steps']} steps, busy {busy['steps']} steps, {busy['learned']} learned, "
        f"{busy['dropped']} dropped; loop p99 busy/idle **{a['loop_p99_ratio']}** (<= "
        f"{a['loop_p99_ratio_max']}), swap p99 **{_f(a['swap_p99_us'])} us** (<= "
        f"{a['swap_p99_us_max']:g}): {'met' if a['met'] else 'NOT met'}.")
    return "\n".join(lines)


def run_profile(args: list[str]) -> dict:
    """``robotctl profile ARGS --json <tmp>``; returns its JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "profile.json"
        subprocess.run([sys.executable, "-m", "robotctl.cli", "profile", *args, "--json",
                        str(out)], cwd=REPO, check=True, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())


def replay_config(folder: Path, action_s: float) -> Path:
    """Replayed frames of the red patch, a classifier file and a config naming them."""
    from drivers import open_driver
    from robotctl.vision import ColourClassifier

    frames = folder / "frames"
    frames.mkdir()
    with open_driver("sim://centre?seed=5") as sim:
        for i in range(10):
            pose = (2.0 + 0.03 * i, 1.8 + 0.02 * i, 0.4 * i)
            (frames / f"{i:03d}.i420").write_bytes(sim.camera.renderer.render(pose).tobytes())
        ColourClassifier.fit(sim.calibration_samples(["red"])).save(folder / "red.npz")
    config = folder / "robot.toml"
    config.write_text(f'[run]\ncamera = "replay:{frames}"\nclassifier = "{folder / "red.npz"}"\n'
                      f"[loop]\naction_time_s = {action_s}\n")
    return config


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--blocks", type=int, default=1)
    p.add_argument("--action-time", type=float, default=0.02)
    p.add_argument("--thymio", action="store_true", help="also through the Thymio stack")
    p.add_argument("--out", type=Path, default=None, help="keep the JSON files here")
    p.add_argument("--from", dest="files", type=Path, nargs="+", default=None,
                   help="only tabulate these robotctl profile JSON files")
    args = p.parse_args()
    if args.files:
        for file in args.files:
            print(markdown(json.loads(file.read_text())), end="\n\n")
        return 0
    common = ["--seconds", str(args.seconds), "--blocks", str(args.blocks), "--action-time",
              str(args.action_time)]
    results = {"sim": run_profile(["--driver", "sim://centre?seed=0", "--learner", "wirefit",
                                   *common])}
    if args.thymio:
        from tests.aseba_stack import INSTALL, AsebaStack, missing_components

        missing = missing_components()
        if missing:
            print(f"missing {', '.join(missing)}; install with: {INSTALL}", file=sys.stderr)
            return 1
        with tempfile.TemporaryDirectory() as tmp:
            stack = AsebaStack(Path(tmp) / "aseba")
            try:
                stack.start()
                config = replay_config(Path(tmp), args.action_time)
                results["thymio"] = run_profile(["--driver", stack.url(), "--config",
                                                 str(config), "--learner", "wirefit", *common])
            finally:
                stack.close()
    for name, data in results.items():
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / f"profile-{name}.json").write_text(json.dumps(data, indent=2) + "\n")
        print(markdown(data), end="\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
