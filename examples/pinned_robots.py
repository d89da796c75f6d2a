"""How long robots stay pinned against a wall: the groups track under random and outward
group actions, and the scripted methods in the scenes with walls.

A robot is pinned (docs/design.md section 10.2) while it is held in place near a wall or
an obstacle and its robot level asks it to move into it. Per row, over the seeds: the
longest stretch any robot stayed pinned (``pinned_longest``: the largest and the median
over the seeds, and how many seeds exceed 100 steps), the mean fraction of robot-steps
pinned, the mean ``out_of_group_fraction``, and the steps in which some abstraction
centre was outside the arena.

- Groups track (``parallel_env(scenario, control="groups")``, env defaults): ``random``
  draws each group's action uniformly from its action space every step; ``outward``
  pushes every group away from the arena's centre at full scale, towards its nearest
  corner every other 50 steps (as ``tests/test_confinement.py`` does). Every episode
  runs to its end (the scenario's ``max_cycles``, or every robot at its goal).
  ``--part walls`` runs the same two on the groups track of scenes with walls inside
  the arena (``corridor`` and ``bottleneck``, with its 6 m door and with a 3 m one, 40
  robots in 2 groups, and ``cross_corridors``, 40 robots in 4 groups).
- Scripted (``SwarmSim``, scenario defaults, ``wall_repulsion=True``): the hierarchical
  method and local repulsion (``robot_controller="flat"``), to the end of the episode.

    python examples/pinned_robots.py --seeds 20
    python examples/pinned_robots.py --seeds 20 --part groups --hierarchical release=False
    python examples/pinned_robots.py --seeds 5 --part walls

``--group`` / ``--hierarchical`` change gains (``KEY=VALUE``, values parsed as Python
literals) in every row, for measuring a change side by side.
"""

from __future__ import annotations

import argparse
import ast
import time

import numpy as np

from swarm_envs import SwarmSim
from swarm_envs.env import parallel_env

GROUPS_TRACK = (("headon", {"n_robots": 20, "n_groups": 2}),
                ("crossing", {"n_robots": 20, "n_groups": 4}))
GROUPS_TRACK_WALLS = (("corridor", {"n_robots": 40, "n_groups": 2}),
                      ("bottleneck", {"n_robots": 40, "n_groups": 2}),
                      ("bottleneck", {"n_robots": 40, "n_groups": 2, "door_width": 3.0}),
                      ("cross_corridors", {"n_robots": 40, "n_groups": 4}))
SCRIPTED = (("bottleneck", {"wall_repulsion": True}), ("corridor", {"wall_repulsion": True}),
            ("cross_corridors", {"wall_repulsion": True}))
LIMIT = 100


def outward(ellipses: np.ndarray, arena: tuple[float, ...], step: int) -> np.ndarray:
    """(G, 2) env actions that push each group away from the arena's centre, towards its
    nearest corner every other 50 steps."""
    xmin, ymin, xmax, ymax = arena
    d = ellipses[:, :2] - np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    if (step // 50) % 2:
        d = np.sign(d) + (d == 0)
    return d / np.maximum(np.abs(d).max(axis=1, keepdims=True), 1e-9)


def groups_episode(name: str, kwargs: dict, actions: str, seed: int, gains: dict
                   ) -> dict:
    env = parallel_env(name, control="groups", **kwargs, **gains)
    env.reset(seed=seed)
    sim = env.sim
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = sim.scenario.arena
    outside, step = 0, 0
    while True:
        if actions == "random":
            act = rng.uniform(-1.0, 1.0, (env.n_groups, 2))
        else:
            act = outward(sim.ellipses, sim.scenario.arena, step)
        out = env.step_arrays(group_actions=act)
        c = sim.ellipses[:, :2]
        outside += bool(((c[:, 0] < xmin) | (c[:, 0] > xmax) | (c[:, 1] < ymin)
                         | (c[:, 1] > ymax)).any())
        step += 1
        if out.ended:
            return {**out.summary, "centre_outside_steps": outside}


def scripted_episode(name: str, kwargs: dict, controller: str, seed: int, gains: dict
                     ) -> dict:
    sim = SwarmSim(name, robot_controller=controller, **kwargs, **gains)
    sim.reset(seed)
    while True:
        out = sim.step()
        if out.terminated or out.truncated:
            return {**sim.summary(), "centre_outside_steps": float("nan")}


def row(label: str, runs: list[dict]) -> str:
    longest = np.array([r["pinned_longest"] for r in runs])
    frac = np.array([r["pinned_fraction"] for r in runs])
    oog = np.array([r["out_of_group_fraction"] for r in runs])
    outside = np.array([r["centre_outside_steps"] for r in runs], dtype=float)
    out_txt = "-" if np.isnan(outside).all() else f"{int(outside.sum())}"
    return (f"| {label} | {len(runs)} | {int(longest.max())} | {np.median(longest):.0f} | "
            f"{int((longest > LIMIT).sum())} | {100 * frac.mean():.3f} | "
            f"{100 * oog.mean():.2f} | {out_txt} |")


def parse_gains(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--part", choices=("all", "groups", "walls", "scripted"),
                        default="all", help="'all' is groups and scripted")
    parser.add_argument("--group", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--hierarchical", nargs="*", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    gains = {k: parse_gains(v) for k, v in (("group", args.group),
                                             ("hierarchical", args.hierarchical)) if v}
    seeds = range(args.seeds)
    start = time.time()
    print("| run | seeds | longest pinned (max) | (median) | seeds > 100 | pinned % of "
          "robot-steps | out of group % | steps with a centre outside |")
    print("|---|---|---|---|---|---|---|---|")
    scenes = {"all": GROUPS_TRACK, "groups": GROUPS_TRACK,
              "walls": GROUPS_TRACK_WALLS}.get(args.part, ())
    if scenes:
        for name, kwargs in scenes:
            for actions in ("random", "outward"):
                runs = [groups_episode(name, kwargs, actions, s, gains) for s in seeds]
                door = f", {kwargs['door_width']:g} m door" if "door_width" in kwargs else ""
                label = (f"groups track, {name} {kwargs['n_robots']}/{kwargs['n_groups']}"
                         f"{door}, {actions}")
                print(row(label, runs), flush=True)
    if args.part in ("all", "scripted"):
        for name, kwargs in SCRIPTED:
            for controller, label in (("hierarchical", "hierarchical"),
                                      ("flat", "local repulsion")):
                runs = [scripted_episode(name, kwargs, controller, s, gains) for s in seeds]
                print(row(f"scripted {label}, {name}", runs), flush=True)
    print(f"\n{time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
