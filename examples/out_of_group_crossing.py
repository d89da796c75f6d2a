"""Robots outside their own group's ellipse on ``crossing`` (60 robots, 6 groups): the
hierarchical method's ``out_of_group_fraction`` under the mechanisms that bring robots
back, side by side with the paper's time measure, the makespan and the collisions.

Every variant is the scripted hierarchical method (``SwarmSim``, the scenario's gains)
with some gains changed; every episode runs to its end (every robot at its goal, or the
scenario's 1,500 iterations). Per variant, the mean over the seeds (and the standard
deviation) of ``out_of_group_fraction``, ``captured_fraction`` (outside the own ellipse
and inside another group's), ``out_of_group_longest``, ``paper_time``, ``makespan``,
``collisions``, and the mean success rate. ``--analyse`` also says, of the robot-steps
outside the own ellipse, how far outside they were, how many were behind their group
(the angle between the robot's offset from the centre and the group's velocity over
90 degrees) and how fast their group was moving then.

    python examples/out_of_group_crossing.py --seeds 20
    python examples/out_of_group_crossing.py --seeds 5 --variants release --analyse
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarm_envs import SwarmSim, geometry

SCENARIO = {"n_robots": 60, "n_groups": 6}
RELEASE = {"release": True}
#: name -> (hierarchical gains, group gains, semi-axis factor of the abstraction at reset)
VARIANTS: dict[str, tuple[dict, dict, float]] = {
    "default": ({}, {}, 1.0),
    "release": (RELEASE, {}, 1.0),
    "speed_ratio 0.95": ({}, {"speed_ratio": 0.95}, 1.0),
    "speed_ratio 0.9": ({}, {"speed_ratio": 0.9}, 1.0),
    "border_slowdown 1": ({}, {"border_slowdown": 1.0}, 1.0),
    "release + speed_ratio 0.95": (RELEASE, {"speed_ratio": 0.95}, 1.0),
    "release + speed_ratio 0.9": (RELEASE, {"speed_ratio": 0.9}, 1.0),
    "release + speed_ratio 0.8": (RELEASE, {"speed_ratio": 0.8}, 1.0),
    "release + border_slowdown 1": (RELEASE, {"border_slowdown": 1.0}, 1.0),
    "release + border_slowdown 0.5": (RELEASE, {"border_slowdown": 0.5}, 1.0),
    "release + abstraction x1.15": (RELEASE, {}, 1.15),
}
KEYS = ("out_of_group_fraction", "captured_fraction", "out_of_group_longest", "paper_time",
        "makespan", "collisions", "success_rate")


def episode(variant: str, seed: int, analyse: bool) -> tuple[dict, np.ndarray]:
    hier, group, scale = VARIANTS[variant]
    sim = SwarmSim("crossing", hierarchical=hier or None, group=group or None, **SCENARIO)
    sim.reset(seed)
    if scale != 1.0:
        e = sim.ellipses.copy()
        e[:, 3:5] *= scale
        sim.ellipses = e
    rows = []
    while True:
        out = sim.step()
        if analyse:
            pos = sim.positions
            own = sim.ellipses[sim.group_of]
            phi = geometry.radial_distance(pos, own)
            out_rows = np.flatnonzero(phi > 0.0)
            if out_rows.size:
                gv = sim.group_velocities[sim.group_of[out_rows]]
                off = pos[out_rows] - own[out_rows, :2]
                speed = np.hypot(gv[:, 0], gv[:, 1])
                behind = np.einsum("ij,ij->i", off, gv) < 0.0
                rows.append(np.column_stack([phi[out_rows], behind, speed]))
        if out.terminated or out.truncated:
            return sim.summary(), (np.concatenate(rows) if rows else np.empty((0, 3)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--analyse", action="store_true")
    args = parser.parse_args()
    start = time.time()
    print("| variant | seeds | " + " | ".join(KEYS) + " |")
    print("|---|---|" + "---|" * len(KEYS))
    for variant in args.variants.split(","):
        runs, outside = [], []
        for seed in range(args.seeds):
            summary, rows = episode(variant, seed, args.analyse)
            runs.append(summary)
            outside.append(rows)
        cells = []
        for key in KEYS:
            v = np.array([r[key] for r in runs], dtype=float)
            fmt = ".4f" if "fraction" in key else (".3f" if key == "success_rate" else ".1f")
            cells.append(f"{v.mean():{fmt}} ± {v.std(ddof=1):{fmt}}" if len(v) > 1
                         else f"{v.mean():{fmt}}")
        print(f"| {variant} | {args.seeds} | " + " | ".join(cells) + " |", flush=True)
        if args.analyse:
            rows = np.concatenate(outside)
            r = 0.25
            phi, behind, speed = rows.T
            print(f"    robot-steps outside: {len(rows)}; phi <= r/4: "
                  f"{np.mean(phi <= r / 4):.2f}, <= r: {np.mean(phi <= r):.2f}, > 2 r: "
                  f"{np.mean(phi > 2 * r):.2f}; behind the group: {np.mean(behind):.2f}; "
                  f"group speed >= 0.9 v_max: {np.mean(speed >= 0.9):.2f}, "
                  f"< 0.1: {np.mean(speed < 0.1):.2f}", flush=True)
    print(f"\n{time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
