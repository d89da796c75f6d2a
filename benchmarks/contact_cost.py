"""Where a ``sim_groups`` step goes as the episode crowds: pymunk's share.

Runs the ``sim_groups`` case of ``benchmarks/speed.py`` (the ``scale`` scenario, slide
contacts, holonomic robots, random group actions drawn afresh each step) and reports, per
window of steps, the step time, the time inside pymunk's ``Space.step`` and the robot pairs
in contact::

    python benchmarks/contact_cost.py --n-robots 1000 --windows 0,200,400,600,800,1000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pymunk

from swarm_envs import world as world_module
from swarm_envs.sim import SwarmSim


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-robots", type=int, default=1000)
    p.add_argument("--n-groups", type=int, default=8)
    p.add_argument("--windows", default="0,200,400,600,800,1000",
                   help="first step of each timed window (comma-separated, increasing)")
    p.add_argument("--steps", type=int, default=100, help="steps per window")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    starts = [int(v) for v in args.windows.split(",")]
    if starts != sorted(starts) or starts[0] < 0:
        p.error("--windows must be increasing and >= 0")

    inside = [0.0]
    space_step = pymunk.Space.step

    def timed_step(space: pymunk.Space, dt: float) -> None:
        t = time.perf_counter()
        space_step(space, dt)
        inside[0] += time.perf_counter() - t

    # every pymunk step goes through Space.step (not the direct chipmunk call), timed;
    # both are put back afterwards
    direct = world_module._DIRECT_STEP
    world_module._DIRECT_STEP = False
    pymunk.Space.step = timed_step  # type: ignore[method-assign]
    try:
        _run(args, starts, inside)
    finally:
        pymunk.Space.step = space_step  # type: ignore[method-assign]
        world_module._DIRECT_STEP = direct
    return 0


def _run(args: argparse.Namespace, starts: list[int], inside: list[float]) -> None:
    sim = SwarmSim("scale", n_robots=args.n_robots, n_groups=args.n_groups, contact="slide",
                   robot_model="holonomic", max_cycles=10**7)
    sim.reset(args.seed)
    rng = np.random.default_rng(args.seed)
    scale, shape = sim.group_gains.max_accel, (sim.n_groups, 2)
    print(f"scale, {args.n_robots} robots in {args.n_groups} groups, random group actions")
    print("| steps | step ms | pymunk ms | pymunk share | pairs in contact |")
    print("|---|---:|---:|---:|---:|")
    t_step = 0
    for start in starts:
        while t_step < start:
            sim.step(group_actions=rng.uniform(-1.0, 1.0, shape) * scale)
            t_step += 1
        inside[0] = 0.0
        t0 = time.perf_counter()
        for _ in range(args.steps):
            sim.step(group_actions=rng.uniform(-1.0, 1.0, shape) * scale)
            t_step += 1
        total = time.perf_counter() - t0
        contacts = len(sim.last_world_step.contact_pairs)
        print(f"| {start}-{start + args.steps} | {total / args.steps * 1e3:.2f} | "
              f"{inside[0] / args.steps * 1e3:.2f} | {inside[0] / total:.0%} | {contacts:,} |")


if __name__ == "__main__":
    raise SystemExit(main())
