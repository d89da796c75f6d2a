"""Do the worlds of a batch play the episodes lone worlds play? Episode by episode.

For each configuration of the leaderboard's ``quick`` suite and both scripted methods
(the paper's hierarchical controller and local repulsion), every seed ``s`` is played
once in a lone ``SwarmSim`` reset with ``s`` and once as world ``s`` of one batch of all
the seeds reset with 0 (world ``w`` gets seed ``w``), each until its episode ends; the
table compares the episodes' paper_time and collisions seed by seed.

Under ``stall`` contacts the episodes are the same (the moves are numpy's own); under
``slide`` a few differ by an iteration or two: pymunk's sequential contact solver visits
the contacts of all worlds in one order, which is not a lone world's, and offsets cost
rounding, so a crowded episode drifts as any reordering of its floating-point sums does.

    python benchmarks/batch_equivalence.py [--seeds 20] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from swarm_envs.leaderboard import get_suite
from swarm_envs.sim import SwarmSim

METHODS = {"hierarchical": {"robot_controller": "hierarchical", "group_controller": "avoidance"},
           "local_repulsion": {"robot_controller": "flat", "group_controller": "straight"}}


def lone_episodes(scenario: str, kwargs: dict, method: dict, seeds: int) -> list[dict]:
    out = []
    for s in range(seeds):
        sim = SwarmSim(scenario, **method, **kwargs)
        sim.reset(s)
        while True:
            step = sim.step()
            if step.terminated or step.truncated:
                break
        out.append(sim.summary())
    return out


def batch_episodes(scenario: str, kwargs: dict, method: dict, seeds: int) -> list[dict]:
    sim = SwarmSim(scenario, n_worlds=seeds, **method, **kwargs)
    sim.reset(0)
    got: list[dict | None] = [None] * seeds
    while any(g is None for g in got):
        step = sim.step()
        for w in np.flatnonzero(step.terminated | step.truncated).tolist():
            if got[w] is None:
                got[w] = sim.summary(w)
    return got  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--json", help="write every episode's figures to this file")
    args = parser.parse_args()
    rows, record = [], []
    start = time.perf_counter()
    for config in get_suite("quick").configs:
        for name, method in METHODS.items():
            lone = lone_episodes(config.scenario, dict(config.kwargs), method, args.seeds)
            batch = batch_episodes(config.scenario, dict(config.kwargs), method, args.seeds)
            pairs = list(zip(lone, batch, strict=True))
            pt = np.array([[a["paper_time"], b["paper_time"]] for a, b in pairs])
            col = np.array([[a["collisions"], b["collisions"]] for a, b in pairs])
            rows.append(f"| {config.id} | {name} | {int((pt[:, 0] == pt[:, 1]).sum())}/"
                        f"{args.seeds} | {int(np.abs(pt[:, 0] - pt[:, 1]).max())} | "
                        f"{pt[:, 0].mean():.1f} / {pt[:, 1].mean():.1f} | "
                        f"{int((col[:, 0] == col[:, 1]).sum())}/{args.seeds} | "
                        f"{col[:, 0].mean():.1f} / {col[:, 1].mean():.1f} |")
            record.append({"config": config.id, "method": name, "lone": lone, "batch": batch})
            print(rows[-1], flush=True)
    print()
    print("| config | method | paper_time equal | max diff (it) | mean lone / batch "
          "| collisions equal | mean lone / batch |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"\n{time.perf_counter() - start:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(record, f, indent=1)


if __name__ == "__main__":
    main()
