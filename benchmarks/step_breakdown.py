"""Where one step of B batched worlds goes: pymunk, control, observations, metrics, ...

Steps ``BatchedSwarmEnv`` (``headon``, slide contacts, holonomic robots, auto-reset, random
actions drawn afresh each step, as ``benchmarks/speed.py``'s worlds axis does) with the
simulation's stages wrapped in timers, and prints the exclusive time of each stage per
step (a stage's CPU time without the stages it calls), with its share of the step's CPU
time::

    python benchmarks/step_breakdown.py --worlds 64 --control robots,groups

Stages: ``pymunk`` (chipmunk's space steps: a contact pass and the substeps), ``world``
(the rest of ``World.step``: the batched copies of positions and velocities into and out
of pymunk, the arena checks), ``neighbour list``, ``control`` (the scripted level's
actions, the groups' integration, the robot model's command), ``overlap`` (the ellipse
intersections of the group pairs), ``metrics`` (the step's congestion metrics),
``observations``, ``rewards``, ``episode ends`` (the auto-resets of the worlds that end
and their summaries), ``env`` (the rest of ``BatchedSwarmEnv.step``: actions' checks,
the info dict) and ``sim`` (the rest of ``SwarmSim.step``). Every wrapped call costs a
timer pair (about 0.2 us), a few dozen per step.

``--plain`` runs the same steps without timers or output, for an instruction count that
no load on the machine changes: the difference between ``--steps 0`` and ``--steps K``
runs under ``valgrind --tool=callgrind`` is K steps (``callgrind_annotate --inclusive=yes``
shows chipmunk's ``cpSpaceStep`` among them).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from typing import Any

import numpy as np

from swarm_envs import control as control_module
from swarm_envs import world as world_module
from swarm_envs.batched import BatchedSwarmEnv
from swarm_envs.metrics import MetricsTracker
from swarm_envs.observations import ObservationBuilder
from swarm_envs.rewards import Rewards
from swarm_envs.sim import SwarmSim
from swarm_envs.world import World

STAGES: tuple[str, ...] = ("pymunk", "world", "neighbour list", "control", "overlap",
                           "metrics", "observations", "rewards", "episode ends", "env",
                           "sim")


class StageTimer:
    """Exclusive CPU time (this thread's) per stage of wrapped calls, nested calls
    subtracted: on a busy machine the wall time of a stage holds whatever else ran while
    it waited, its CPU time far less."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self._inner: list[float] = []
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, attr: str, stage: str) -> None:
        """Time ``owner.attr`` (a module's function, or a class's method: on the class
        of its MRO that defines it) as ``stage``."""
        if isinstance(owner, type):
            owner = next(k for k in owner.__mro__ if attr in k.__dict__)
        original = owner.__dict__[attr]
        inner, total, perf = self._inner, self.total, time.thread_time

        def timed(*args: Any, **kwargs: Any) -> Any:
            inner.append(0.0)
            start = perf()
            try:
                return original(*args, **kwargs)
            finally:
                elapsed = perf() - start
                total[stage] += elapsed - inner.pop()
                if inner:
                    inner[-1] += elapsed

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, original))

    def restore(self) -> None:
        for owner, attr, original in reversed(self._undo):
            setattr(owner, attr, original)
        self._undo.clear()


def instrument(timer: StageTimer, env: BatchedSwarmEnv) -> None:
    """Wrap the stages of ``env``'s step (classes and modules: undone by ``restore``)."""
    wraps: list[tuple[Any, str, str]] = [
        (world_module, "_space_steps", "pymunk"),
        (World, "step", "world"),
        (SwarmSim, "neighbor_pairs", "neighbour list"),
        (SwarmSim, "scripted_group_actions", "control"),
        (SwarmSim, "scripted_robot_actions", "control"),
        (control_module, "integrate_groups", "control"),
        (control_module, "shape_step", "control"),
        (type(env.sim.model), "command", "control"),
        (SwarmSim, "_overlap", "overlap"),
        (SwarmSim, "_measure", "metrics"),
        (MetricsTracker, "update", "metrics"),
        (ObservationBuilder, "robots", "observations"),
        (ObservationBuilder, "groups", "observations"),
        (Rewards, "step", "rewards"),
        (BatchedSwarmEnv, "_reset_worlds", "episode ends"),
        (SwarmSim, "summary", "episode ends"),
        (BatchedSwarmEnv, "step", "env"),
        (SwarmSim, "step", "sim"),
    ]
    for owner, attr, stage in wraps:
        timer.wrap(owner, attr, stage)


def breakdown(control: str, worlds: int, n_robots: int, steps: int, warmup: int,
              max_cycles: int, seed: int, timed: bool = True) -> dict[str, Any]:
    """Stage times (ms per step) of ``steps`` steps after ``warmup``, and the step time
    measured around them (``timed=False``: no stage timers, only the steps)."""
    env = BatchedSwarmEnv("headon", control, n_worlds=worlds, auto_reset=True,
                          n_robots=n_robots, contact="slide", robot_model="holonomic",
                          max_cycles=max_cycles)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    shape = (worlds, env.agents_per_world[control], env.action_dims[control])

    def draw() -> np.ndarray:
        return rng.uniform(-1.0, 1.0, shape).astype(np.float32)

    for _ in range(warmup):
        env.step(draw())
    timer = StageTimer()
    if timed:
        instrument(timer, env)
    try:
        start, cpu = time.perf_counter(), time.thread_time()
        for _ in range(steps):
            env.step(draw())
        wall, cpu = time.perf_counter() - start, time.thread_time() - cpu
    finally:
        timer.restore()
    per_step = 1e3 / max(steps, 1)
    stages = {s: timer.total.get(s, 0.0) * per_step for s in STAGES}
    return {"control": control, "worlds": worlds, "step_ms": cpu * per_step,
            "wall_step_ms": wall * per_step, "stages_ms": stages}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--n-robots", type=int, default=20)
    p.add_argument("--control", default="robots,groups",
                   help="comma-separated: robots, groups")
    p.add_argument("--steps", type=int, default=300, help="timed steps (300)")
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--max-cycles", type=int, default=100,
                   help="episode length (100: three auto-resets in 300 steps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plain", action="store_true",
                   help="no stage timers and no table: the steps alone, for a profiler "
                        "that counts instructions (valgrind --tool=callgrind)")
    args = p.parse_args(argv)
    controls = [c.strip() for c in args.control.split(",") if c.strip()]
    if not controls or any(c not in ("robots", "groups") for c in controls):
        p.error(f"--control takes robots and/or groups, got {args.control!r}")
    if min(args.worlds, args.n_robots - 1, args.max_cycles) < 1 or args.steps < 0:
        p.error("--worlds, --max-cycles must be >= 1, --n-robots >= 2, --steps >= 0")
    results = [breakdown(c, args.worlds, args.n_robots, args.steps, args.warmup,
                         args.max_cycles, args.seed, timed=not args.plain)
               for c in controls]
    if args.plain:
        return 0
    print(f"headon, {args.worlds} worlds of {args.n_robots} robots, episodes of "
          f"{args.max_cycles} steps, {args.steps} steps after {args.warmup}; CPU ms per "
          "step (share of the step's CPU time)")
    print("| stage | " + " | ".join(f"{r['control']} track" for r in results) + " |")
    print("|---|" + "---:|" * len(results))
    for stage in STAGES:
        cells = [f"{r['stages_ms'][stage]:.3f} ({r['stages_ms'][stage] / r['step_ms']:.0%})"
                 for r in results]
        print(f"| {stage} | " + " | ".join(cells) + " |")
    rest = [r["step_ms"] - sum(r["stages_ms"].values()) for r in results]
    print("| actions' draw, timers | " + " | ".join(
        f"{x:.3f} ({x / r['step_ms']:.0%})" for x, r in zip(rest, results, strict=True))
        + " |")
    print("| **step (CPU)** | " + " | ".join(f"**{r['step_ms']:.3f}**" for r in results)
          + " |")
    print("| step (wall) | " + " | ".join(f"{r['wall_step_ms']:.3f}" for r in results) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
