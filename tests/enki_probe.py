"""Enki's Thymio2 IR readings at known distances (run with Debian's python3-enki2)."""
import json
import math

import pyenki

FRONT_CM, BACK_CM = 8.0, 3.0  # Enki's Thymio2 hull: front arc radius 8 cm, flat back 3 cm behind
STEPS = 20  # readings averaged (the robot stands still): Enki's Gaussian noise averages out

CASES = (
    [("wall", d, a) for a in (0, 45) for d in (0.5, 1, 2, 4, 6, 8, 10, 12)]
    + [("back", d, 0) for d in (0.5, 1, 2, 4, 8)]
    + [("cylinder", d, 0) for d in (1, 2, 4, 8)]
)


def reading(kind, d_cm, angle_deg):
    world = pyenki.World(200, 200)
    world.setRandomSeed(1)
    robot = pyenki.Thymio2()
    if kind == "wall":  # the wall x = 200 cm, d_cm ahead of the front arc
        robot.pos, robot.angle = (200 - FRONT_CM - d_cm, 100), math.radians(angle_deg)
    elif kind == "back":  # the wall x = 0, d_cm behind the flat back
        robot.pos, robot.angle = (BACK_CM + d_cm, 100), 0.0
    else:  # a 3 cm-radius cylinder d_cm ahead of the front
        post = pyenki.CircularObject(3.0, 10.0, -1, pyenki.Color(0.5, 0.5, 0.5))
        post.pos = (100 + FRONT_CM + d_cm + 3.0, 100)
        world.addObject(post)
        robot.pos, robot.angle = (100, 100), 0.0
    world.addObject(robot)
    total = [0.0] * 7
    for _ in range(STEPS):
        world.step(0.1)
        total = [t + v for t, v in zip(total, robot.proximitySensorValues, strict=True)]
    return [round(t / STEPS) for t in total]


if __name__ == "__main__":
    print(json.dumps([[k, d, a, reading(k, d, a)] for k, d, a in CASES]))
