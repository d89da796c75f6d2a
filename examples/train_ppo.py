"""Train PPO on a swarm task and compare it with the scripted baselines on the same seeds.

One policy is shared by every group (``--control groups``: the groups are the agents,
the robots follow their ellipses with the paper's eq. (4)) or by every robot
(``--control robots``: the groups follow the paper's eq. (5)-(7)), over several worlds
(``swarm_envs.vector.SwarmVecEnv``). After training, the checkpoint is saved and played
through the PettingZoo env on held-out evaluation seeds, next to the scripted baselines
of ``baselines.scripted`` on the same seeds and env settings:

- groups: ``HierarchicalPolicy`` (the paper's group level, eq. (5)-(7)) and
  ``StraightGroupPolicy`` (groups straight to their goals), both acting from the group
  observations; plus, for reference, the simulation's own scripted group level
  (``SwarmSim`` run with ``"avoidance"`` / ``"straight"``, no rewards);
- robots: ``HierarchicalPolicy`` (eq. (4)) and ``LocalRepulsionPolicy`` (the paper's
  comparison), acting from the robot observations.

    python examples/train_ppo.py --control groups --timesteps 100000 --n-robots 20
    python examples/train_ppo.py --control robots --timesteps 100000 --n-robots 20 \\
        --out runs/ppo

Prints training throughput (agent-steps per second) and a table of the episode metrics
(mean over seeds): the paper's time measure (iterations until every robot passed its
checkpoint; censored episodes count at the horizon), success rate, collisions, ellipse
overlap and the mean per-agent episode reward. Writes the checkpoint and a JSON file of
every episode record to ``--out``.

One training seed is one draw from a wide distribution, and PPO's floating-point
arithmetic differs across machines: ``examples/train_sweep.py`` trains several seeds and
reports intervals over them; ``examples/ppo_throughput.py`` compares the speed of
settings side by side.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import scripted
from baselines.residual import ResidualSpec
from baselines.sb3 import (
    PPO_DEFAULTS,
    SB3Policy,
    evaluate,
    save,
    train_ppo,
    worker_cpu_seconds,
)

#: Columns of the comparison table: (record key, header, format).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("paper_time", "paper_time", "{:.1f}"),
    ("censored", "censored", "{:.2f}"),
    ("success_rate", "success", "{:.2f}"),
    ("collisions", "collisions", "{:.1f}"),
    ("intergroup_collisions", "inter-group", "{:.1f}"),
    ("overlap_integral", "overlap m2s", "{:.2f}"),
    ("steps", "steps", "{:.0f}"),
    ("reward_per_agent", "reward/agent", "{:.2f}"),
)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--control", default="groups", choices=("groups", "robots"),
                   help="which agents the policy drives")
    p.add_argument("--scenario", default="headon", help="registered scenario name")
    p.add_argument("--timesteps", type=int, default=100_000,
                   help="training agent-steps (one world step of A agents counts A)")
    p.add_argument("--seed", type=int, default=0, help="training seed (PPO and worlds)")
    p.add_argument("--n-robots", type=int, default=20, help="robots per world")
    p.add_argument("--n-groups", type=int, default=None, help="groups (scenario default)")
    p.add_argument("--max-cycles", type=int, default=None,
                   help="episode step limit (scenario default)")
    p.add_argument("--n-worlds", type=int, default=None,
                   help="worlds side by side (default: PPO_DEFAULTS of the control)")
    p.add_argument("--n-processes", type=int, default=1,
                   help="worker processes the worlds are split over (cores for rollouts)")
    p.add_argument("--residual", action="store_true",
                   help="residual PPO: the network's action is added to HierarchicalPolicy's "
                        "(baselines.residual)")
    p.add_argument("--residual-scale", type=float, default=0.25,
                   help="factor of the network's action in a residual policy")
    p.add_argument("--eval-seeds", type=int, default=10, help="evaluation episodes")
    p.add_argument("--eval-seed-start", type=int, default=10_000,
                   help="first evaluation seed (held out from training)")
    p.add_argument("--out", type=Path, default=Path("runs/ppo"),
                   help="output directory (checkpoint and episode records)")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (0, 1)")
    args = p.parse_args(argv)
    for name in ("timesteps", "n_robots", "eval_seeds"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not (math.isfinite(args.residual_scale) and args.residual_scale > 0):
        p.error(f"--residual-scale must be > 0, got {args.residual_scale}")
    return args


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = {"n_robots": args.n_robots}
    if args.n_groups is not None:
        kw["n_groups"] = args.n_groups
    if args.max_cycles is not None:
        kw["max_cycles"] = args.max_cycles
    return kw


def _sim_records(policy: Any, scenario: str, seeds: list[int],
                 kwargs: dict[str, Any]) -> list[dict[str, Any]]:
    """Episodes of the simulation's own scripted levels (no env, no rewards)."""
    out = []
    for s in seeds:
        rec = policy.run(scenario, seed=s, until="end", **kwargs)
        out.append({"seed": s, **rec, "reward_per_agent": math.nan})
    return out


def _baselines(control: str) -> list[tuple[str, type]]:
    if control == "groups":
        return [("scripted hierarchical (eq. 5-7)", scripted.HierarchicalPolicy),
                ("scripted straight groups", scripted.StraightGroupPolicy)]
    return [("scripted hierarchical (eq. 4)", scripted.HierarchicalPolicy),
            ("scripted local repulsion", scripted.LocalRepulsionPolicy)]


def _mean(records: list[dict[str, Any]], key: str) -> float:
    # undefined metrics are None in env infos and NaN in sim summaries
    values = [float(r[key]) for r in records if r.get(key) is not None]
    values = [v for v in values if not math.isnan(v)]
    return float(np.mean(values)) if values else math.nan


def table(results: dict[str, list[dict[str, Any]]]) -> str:
    """A markdown table of the mean of each column over each policy's episodes."""
    header = "| policy | " + " | ".join(h for _, h, _ in COLUMNS) + " |"
    lines = [header, "|---" * (len(COLUMNS) + 1) + "|"]
    for name, records in results.items():
        cells = []
        for key, _, fmt in COLUMNS:
            v = _mean(records, key)
            cells.append("n/a" if math.isnan(v) else fmt.format(v))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Train, save, evaluate against the baselines; returns the episode records."""
    args = parse_args(argv)
    kwargs = _env_kwargs(args)
    n_worlds = args.n_worlds or PPO_DEFAULTS[args.control]["n_worlds"]
    print(f"training {'residual ' if args.residual else ''}PPO on {args.scenario} "
          f"({args.control}, {kwargs}) for "
          f"{args.timesteps} agent-steps, seed {args.seed}, {n_worlds} worlds")
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    model = train_ppo(args.scenario, args.control, total_timesteps=args.timesteps,
                      seed=args.seed, n_worlds=n_worlds, verbose=args.verbose,
                      n_processes=args.n_processes,
                      residual=ResidualSpec(scale=args.residual_scale) if args.residual else None,
                      **kwargs)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    cpu += worker_cpu_seconds(model)
    # the machine may be shared: the CPU-second rate is what one free core would give
    print(f"trained {model.num_timesteps} agent-steps in {elapsed:.1f} s: "
          f"{model.num_timesteps / elapsed:.0f} agent-steps/s "
          f"({model.num_timesteps / cpu:.0f} per CPU-second; load average "
          f"{load:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")

    args.out.mkdir(parents=True, exist_ok=True)
    kind = "_residual" if args.residual else ""
    stem = f"ppo_{args.scenario}_{args.control}{kind}_n{args.n_robots}_s{args.seed}"
    path = save(model, args.out / f"{stem}.zip")
    print(f"checkpoint: {path}")

    seeds = list(range(args.eval_seed_start, args.eval_seed_start + args.eval_seeds))
    results: dict[str, list[dict[str, Any]]] = {}
    t0 = time.perf_counter()
    label = "residual PPO (this run)" if args.residual else "PPO (this run)"
    results[label] = evaluate(SB3Policy(path), args.scenario, args.control, seeds, **kwargs)
    for name, cls in _baselines(args.control):
        results[name] = evaluate(cls(args.scenario, **kwargs), args.scenario, args.control,
                                 seeds, **kwargs)
    if args.control == "groups":
        results["sim: avoidance group level"] = _sim_records(
            scripted.HierarchicalPolicy(), args.scenario, seeds, kwargs)
        results["sim: straight group level"] = _sim_records(
            scripted.StraightGroupPolicy(), args.scenario, seeds, kwargs)
    print(f"evaluated {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}) in "
          f"{time.perf_counter() - t0:.1f} s\n")
    print(table(results))

    record_path = args.out / f"{stem}_eval.json"
    record_path.write_text(json.dumps({
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "train_seconds": elapsed, "train_cpu_seconds": cpu,
        "agent_steps_per_second": model.num_timesteps / elapsed,
        "episodes": results}, indent=1, default=float))
    print(f"\nepisode records: {record_path}")
    return results


if __name__ == "__main__":
    main()
