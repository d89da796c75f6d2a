"""The arena's confinement rules side by side: squashing the ellipse at a wall against
holding its centre (docs/design.md section 5.5).

- ``groups``: the groups track (``parallel_env(..., control="groups")``) on the v1
  suite's entries with walls, driven by the scripted eq. (5)-(7) group policy
  (``baselines.scripted.HierarchicalPolicy``, the leaderboard's ``hierarchical``), under
  four rules: ``never`` (unconfined), ``hold`` (``confine_squash=1``: the centre is
  held so that the unsquashed ellipse stays inside the arena), ``squash``
  (``confine_squash=0.5``, the arena alone: ``confine_obstacles=False``) and
  ``squash+obstacles`` (the default: the arena's squash, the ellipses flattened
  against the obstacles inside it, and the scripted group level navigating round them,
  docs/design.md section 5.8) and ``squash+obstacles-no-roadmap`` (the same without the
  navigation: ``navigate="never"``).
- ``scripted``: the scripted hierarchical method in ``SwarmSim`` (scenario defaults),
  unconfined (its default) and confined by each rule (``confine="always"``), on the
  two default scenarios whose ellipses reach the walls (``bottleneck``, ``epuck`` with 2
  groups).

Per row, over the seeds: success rate, paper time and makespan (mean ± standard
deviation), episodes censored at the horizon, the longest stretch a robot stayed pinned
(``pinned_longest``, the largest over the seeds), and ``out_of_group_fraction``.

    python examples/confinement_rules.py --seeds 10
    python examples/confinement_rules.py --part scripted --seeds 10
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.scripted import HierarchicalPolicy
from swarm_envs import SwarmSim
from swarm_envs.env import parallel_env
from swarm_envs.leaderboard import SUITES

WALLED = ("bottleneck-40x2", "bottleneck-40x2-stall", "bottleneck-40x2-door3",
          "corridor-40x2", "cross_corridors-4x10")
ARENA_ONLY = {"confine_obstacles": False}
RULES = {"never": {"confine": "never"}, "hold": {"confine_squash": 1.0, **ARENA_ONLY},
         "squash": ARENA_ONLY, "squash+obstacles": {},
         "squash+obstacles-no-roadmap": {"navigate": "never"}}
SCRIPTED = {"never": {}, "hold": {"confine": "always", "confine_squash": 1.0, **ARENA_ONLY},
            "squash": {"confine": "always", **ARENA_ONLY},
            "squash+obstacles": {"confine": "always"},
            "squash+obstacles-no-roadmap": {"confine": "always", "navigate": "never"}}
SCENES = (("bottleneck", {}), ("epuck", {"n_groups": 2}))


def groups_episode(config_id: str, rule: dict, seed: int) -> dict:
    cfg = SUITES["v1"].config(config_id)
    kwargs = cfg.env_arguments()
    kwargs["group"] = {**kwargs.get("group", {}), **rule}
    env = parallel_env(cfg.scenario, control="groups", **kwargs)
    policy = HierarchicalPolicy.for_env(env)
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
    return next(iter(infos.values()))["episode_metrics"]


def scripted_episode(name: str, kwargs: dict, rule: dict, seed: int) -> dict:
    sim = SwarmSim(name, group=rule, **kwargs)
    sim.reset(seed)
    while True:
        out = sim.step()
        if out.terminated or out.truncated:
            return sim.summary()


def row(label: str, runs: list[dict]) -> str:
    def stat(key: str) -> str:
        v = np.array([r[key] for r in runs], dtype=float)
        return f"{v.mean():.1f} ± {v.std():.1f}"

    success = np.mean([r["success_rate"] for r in runs])
    censored = sum(bool(r["censored"]) for r in runs)
    pinned = max(int(r["pinned_longest"]) for r in runs)
    oog = np.mean([r["out_of_group_fraction"] for r in runs])
    return (f"| {label} | {len(runs)} | {success:.3f} | {stat('paper_time')} | "
            f"{stat('makespan')} | {censored} | {pinned} | {oog:.4f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 to N-1")
    parser.add_argument("--part", choices=("all", "groups", "scripted"), default="all")
    parser.add_argument("--configs", default=",".join(WALLED),
                        help="v1 entries of the groups part, comma-separated")
    parser.add_argument("--rules", default=",".join(RULES),
                        help="rules to run, comma-separated")
    args = parser.parse_args()
    unknown = sorted(set(args.rules.split(",")) - set(RULES))
    if unknown:
        parser.error(f"unknown rules {unknown}; choose from {list(RULES)}")
    seeds = range(args.seeds)
    start = time.time()
    print("| run | seeds | success | paper_time | makespan | censored | longest pinned | "
          "out of group |")
    print("|---|---|---|---|---|---|---|---|")
    if args.part in ("all", "groups"):
        for config_id in args.configs.split(","):
            for name in args.rules.split(","):
                rule = RULES[name]
                runs = [groups_episode(config_id, rule, s) for s in seeds]
                print(row(f"groups track, {config_id}, {name}", runs), flush=True)
    if args.part in ("all", "scripted"):
        for scene, kwargs in SCENES:
            for name in args.rules.split(","):
                rule = SCRIPTED[name]
                runs = [scripted_episode(scene, kwargs, rule, s) for s in seeds]
                label = f"scripted, {scene}{' 2 groups' if kwargs else ''}, {name}"
                print(row(label, runs), flush=True)
    print(f"\n{time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
