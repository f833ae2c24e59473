"""Simulator steps per second: robotctl's pymunk world beside Enki (Aseba playground's simulator).

Both simulate one Thymio II in a walled 4 m x 4 m arena (robotctl's ``centre`` scenario; Enki's
``World(400, 400)``, cm) at a 10 ms time step, driven from Python one step at a time by the same
wheel schedule (20 s straight ahead, a turn on the spot, again, a turn the other way, ...; at most
16 cm/s, so Enki's Thymio speed cap never clips it; every straight run ends against a wall), and
reads its sensors every step.
Rows, each the median of ``--repeats`` runs of ``--steps`` steps:

- robotctl ``World.step(1)`` alone (pymunk: the robot body pulled by a velocity motor, the walls),
- robotctl ``SimDriver`` through ``drivers.open_driver("sim://centre?seed=0")``: ``set_wheels``
  when the schedule changes, ``simulation.clock.sleep(0.01)`` and ``read()`` every step (what a
  controller calls),
- the same plus ``camera.capture()`` every step (the centre task's sense: a rendered QVGA I420
  ceiling frame) and ``ColourClassifier.centroids`` of it, on fewer steps (``--camera-steps``),
- Enki ``World.step(0.01)`` alone and with ``proximitySensorValues`` (7 IR) and
  ``groundSensorValues`` (2) read every step, run by Debian's ``/usr/bin/python3`` in a subprocess
  (``pyenki`` from ``python3-enki2`` is not in the venv's Python).

What differs: robotctl's simulator has no IR model (``read()`` gives wheel speeds and odometry;
its sense is the camera), Enki computes 9 IR sensors (ray casts) inside every step but has no
ceiling camera for the Thymio; pymunk solves joint constraints for the motors, Enki moves the
robot kinematically and resolves collisions. Where Enki is absent the bench says so and prints
robotctl's rows alone (exit 0).

Examples (from the repository root)::

    .venv/bin/python -m bench.sim --quick      # 20,000 steps x 3: about half a minute
    .venv/bin/python -m bench.sim              # the documented run: 200,000 steps x 5
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import time

from bench.machine import deb_version, describe, load
from drivers import open_driver
from sim_backend.scenarios import SCENARIOS
from sim_backend.world import World

DT_S = 0.01  # robotctl's physics step; Enki is stepped with the same dt
# ((left, right) normalised, steps): x 0.2 m/s = at most 16 cm/s, under Enki's 16.6 cm/s Thymio
# cap; 20 s straight crosses the 4 m arena, so the robot spends part of each run at a wall
SCHEDULE = (((0.8, 0.8), 2000), ((-0.4, 0.4), 170), ((0.8, 0.8), 2000), ((0.4, -0.4), 230))
CHANGES = {}  # step within a cycle -> wheels
_t = 0
for _wheels, _n in SCHEDULE:
    CHANGES[_t] = _wheels
    _t += _n
CYCLE_STEPS = _t
MAX_SPEED_CM_S = 20.0  # robotctl's Thymio: 0.2 m/s for a command of 1.0
ENKI_PYTHON = "/usr/bin/python3"
ENKI_SCRIPT = r"""
import json, sys, time
import pyenki
steps, repeats, dt, cycle, scale = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), \
    int(sys.argv[4]), float(sys.argv[5])
changes = {int(k): v for k, v in json.loads(sys.argv[6]).items()}
def run(read):
    world = pyenki.World(400, 400)
    robot = pyenki.Thymio2()
    robot.pos = (200, 150)
    robot.angle = 0.0
    world.addObject(robot)
    t0 = time.perf_counter()
    for i in range(steps):
        wheels = changes.get(i % cycle)
        if wheels is not None:
            robot.leftSpeed, robot.rightSpeed = wheels[0] * scale, wheels[1] * scale
        world.step(dt)
        if read:
            prox = robot.proximitySensorValues
            ground = robot.groundSensorValues
    return steps / (time.perf_counter() - t0), list(robot.pos)
out = {"step": [], "read": []}
for _ in range(repeats):
    for key, read in (("step", False), ("read", True)):
        sps, pos = run(read)
        out[key].append(sps)
out["final_pos_cm"] = pos
print(json.dumps(out))
"""


def robotctl_world(steps: int) -> float:
    """Steps per second of the bare pymunk world (no driver, no sensor read)."""
    scene = SCENARIOS["centre"]
    world = World(scene.robot, width_m=scene.width_m, height_m=scene.height_m, physics_dt_s=DT_S)
    world.place((2.0, 1.5, 0.0))
    t0 = time.perf_counter()
    for i in range(steps):
        wheels = CHANGES.get(i % CYCLE_STEPS)
        if wheels is not None:
            world.wheels = wheels
        world.step(1)
    return steps / (time.perf_counter() - t0)


def robotctl_driver(steps: int, camera: bool = False) -> float:
    """Steps per second through the SimDriver: set_wheels on change, sleep one step, read();
    with ``camera`` also capture a frame and locate the patch in it every step."""
    with open_driver("sim://centre?seed=0") as drv:
        sim = drv.simulation
        if sim.world.physics_dt_s != DT_S:
            raise SystemExit(f"the simulator's physics step is {sim.world.physics_dt_s} s, "
                             f"this bench assumes {DT_S} s")
        clf = None
        if camera:
            from robotctl.vision import ColourClassifier
            clf = ColourClassifier.fit(sim.calibration_samples(("red",)))
        clock, cam = sim.clock, sim.camera
        t0 = time.perf_counter()
        for i in range(steps):
            wheels = CHANGES.get(i % CYCLE_STEPS)
            if wheels is not None:
                drv.set_wheels(*wheels)
            clock.sleep(DT_S)
            drv.read()
            if clf is not None:
                clf.centroids(cam.capture())
        return steps / (time.perf_counter() - t0)


def enki(steps: int, repeats: int) -> dict | str:
    """Enki's figures from Debian's python3, or why there are none."""
    if shutil.which(ENKI_PYTHON) is None:
        return f"no {ENKI_PYTHON}"
    probe = subprocess.run([ENKI_PYTHON, "-c", "import pyenki"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"pyenki not importable by {ENKI_PYTHON} (apt-get install -y python3-enki2)"
    done = subprocess.run(
        [ENKI_PYTHON, "-c", ENKI_SCRIPT, str(steps), str(repeats), str(DT_S),
         str(CYCLE_STEPS), str(MAX_SPEED_CM_S), json.dumps(CHANGES)],
        capture_output=True, text=True, timeout=600,
    )
    if done.returncode != 0:
        return f"the Enki run failed: {done.stderr.strip().splitlines()[-1:]}"
    return json.loads(done.stdout)



def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000, help="steps per run (200,000)")
    parser.add_argument("--camera-steps", type=int, default=5_000,
                        help="steps per run with the camera (5,000)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per row (5)")
    parser.add_argument("--quick", action="store_true", help="20,000 steps (1,000 with the "
                        "camera) x 3 runs")
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.camera_steps, args.repeats = 20_000, 1_000, 3
    import pymunk
    print(describe(f"pymunk {pymunk.version}",
                   f"Enki (python3-enki2) {deb_version('python3-enki2')}"))
    print(f"one Thymio II, walled 4 m x 4 m arena, {DT_S * 1000:.0f} ms steps, same wheel "
          f"schedule; {args.steps} steps ({args.camera_steps} with the camera) x {args.repeats} "
          "runs, median steps/s (wall time)")
    rows: list[tuple[str, list[float]]] = []
    rows.append(("robotctl World.step(1) (pymunk), no read",
                 [robotctl_world(args.steps) for _ in range(args.repeats)]))
    rows.append(("robotctl SimDriver: clock.sleep(0.01) + read()",
                 [robotctl_driver(args.steps) for _ in range(args.repeats)]))
    rows.append(("robotctl SimDriver + capture() + centroids()",
                 [robotctl_driver(args.camera_steps, camera=True) for _ in range(args.repeats)]))
    peer = enki(args.steps, args.repeats)
    if isinstance(peer, dict):
        rows.append(("Enki World.step(0.01), no read", peer["step"]))
        rows.append(("Enki World.step(0.01) + 7 prox + 2 ground IR", peer["read"]))
    best = {label: statistics.median(sps) for label, sps in rows}
    enki_read = best.get("Enki World.step(0.01) + 7 prox + 2 ground IR")
    print(f"{'simulator, per step':<48} {'steps/s':>10} {'min':>10} {'max':>10} "
          f"{'x real time':>11} {'/ Enki+IR':>9}")
    for label, sps in rows:
        ratio = f"{best[label] / enki_read:9.3g}" if enki_read else f"{'-':>9}"
        print(f"{label:<48} {best[label]:10,.0f} {min(sps):10,.0f} {max(sps):10,.0f} "
              f"{best[label] * DT_S:11,.0f} {ratio}")
    if not isinstance(peer, dict):
        print(f"Enki: skipped, {peer}")
    print(f"after the run: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
