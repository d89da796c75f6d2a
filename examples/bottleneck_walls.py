"""bottleneck under the paper's setup, with and without the robots' wall repulsion.

Two groups of 20 unicycles (the paper's P2DX-like robots, ``stall`` contacts) swap sides
through the 6 m doorway of ``bottleneck``. Methods, on the same seeds:

- ``hierarchical``: the paper's method with the scenario's gains (no wall terms);
- ``hierarchical+walls``: the same with ``RepulsionGains.walls`` (F_r from each wall and
  obstacle, docs/design.md section 5.7);
- ``local_repulsion`` and ``local_repulsion+walls``: the paper's baseline, likewise (the
  two methods share F_r, so the wall term is given to both);
- ``hierarchical+walls+group``: also the group level's wall term (``GroupGains.k_obstacle``);
- ``orca``: ORCA (``baselines/orca.py``) on the env's robots track, ignoring the walls
  its observations hold (``walls=False``);
- ``orca+walls``: the same avoiding the observed wall points (each the half-plane of an
  RVO2 obstacle line, ``ORCAPolicy``'s default).

Every episode runs to its end (every robot at its goal) or the horizon of 3,000
iterations. The episodes already in ``--out``'s ``bottleneck.json`` (or in the
``runs.jsonl`` of an interrupted run) are skipped, so a method can be added later
(``--methods``, ``--seeds``). The table gives per method the restricted means of
paper_time and makespan up to the horizon (``examples/reproduce_paper.py``'s
Kaplan-Meier area), their standard deviations and censored counts, and the mean success
rate.

    python examples/bottleneck_walls.py --workers 2 --out docs/results/bottleneck \
        --methods hierarchical,hierarchical+walls,local_repulsion,local_repulsion+walls,orca
    python examples/bottleneck_walls.py --workers 2 --out docs/results/bottleneck \
        --methods hierarchical+walls+group --seeds 3
    python examples/bottleneck_walls.py --workers 1 --out docs/results/bottleneck \
        --methods orca+walls

With ``--v1`` it runs instead ``orca`` and ``orca+walls`` on the leaderboard suite v1's
other walled entries (``V1_WALLED``: v0's doorway, a 3 m door, a corridor, a +
junction; holonomic robots, ``slide``) with their frozen arguments, into
``v1_orca.json`` and ``v1_orca.md``:

    python examples/bottleneck_walls.py --workers 1 --out docs/results/bottleneck \
        --v1 --seeds 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduce_paper import cell  # noqa: E402

#: the walls' F_r is off in the scenario and given per method (``WALLS``)
SCENARIO = {"n_robots": 40, "n_groups": 2, "robot_model": "unicycle", "contact": "stall",
            "max_cycles": 3000, "wall_repulsion": False}
WALLS = {"repulsion": {"walls": True}}
METHODS: dict[str, dict] = {
    "hierarchical": {"policy": "hierarchical"},
    "hierarchical+walls": {"policy": "hierarchical", "hierarchical": WALLS},
    "hierarchical+walls+group": {"policy": "hierarchical", "hierarchical": WALLS,
                                 "group": {"k_obstacle": 2.0}},
    "local_repulsion": {"policy": "local_repulsion"},
    "local_repulsion+walls": {"policy": "local_repulsion", "flat": WALLS},
    "orca": {"policy": "orca", "orca": {"walls": False}},
    "orca+walls": {"policy": "orca", "orca": {"walls": True}},
}
#: The v1 suite's walled entries ``--v1`` runs (bottleneck-40x2-stall is the main table).
V1_WALLED = ("bottleneck-40x2", "bottleneck-40x2-door3", "corridor-40x2",
             "cross_corridors-4x10")
KEPT = ("paper_time", "censored", "n_not_passed", "makespan", "makespan_censored",
        "success_rate", "stall_fraction", "collisions", "steps")


def _orca(seed: int, kwargs: dict, params: dict, scenario: str = "bottleneck") -> dict:
    from baselines.orca import ORCAPolicy
    from swarm_envs.env import parallel_env

    env = parallel_env(scenario, control="robots", **kwargs)
    policy = ORCAPolicy.for_env(env, **params)
    obs, _ = env.reset(seed=seed)
    infos: dict = {}
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
    return dict(next(iter(infos.values()))["episode_metrics"])


def run_one(job: dict) -> dict:
    from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy

    spec = METHODS[job["method"]]
    start = time.perf_counter()
    if spec["policy"] == "orca":
        summary = _orca(job["seed"], job["kwargs"], spec["orca"],
                        job.get("scenario", "bottleneck"))
    else:
        cls = HierarchicalPolicy if spec["policy"] == "hierarchical" else LocalRepulsionPolicy
        policy = cls(**{k: v for k, v in spec.items() if k != "policy"})
        summary = policy.run("bottleneck", seed=job["seed"], until="end", **job["kwargs"])
    record = {"method": job["method"], "seed": job["seed"]}
    if "config" in job:
        record["config"] = job["config"]
    record.update({k: summary[k] for k in KEPT})
    record["wall_time"] = round(time.perf_counter() - start, 3)
    return record


def table(runs: list[dict], methods: list[str]) -> str:
    lines = ["| method | paper_time | censored | makespan | censored | success | "
             "stall fraction |", "|---|---|---|---|---|---|---|"]
    for m in methods:
        pt = cell(runs, "paper_time", method=m)
        ms = cell(runs, "makespan", method=m)
        sel = [r for r in runs if r["method"] == m]
        success = float(np.mean([r["success_rate"] for r in sel]))
        stall = float(np.mean([r["stall_fraction"] for r in sel]))
        lines.append(f"| {m} ({len(sel)} seeds) | {pt['mean']:.1f} ± {pt['std']:.1f} | "
                     f"{pt['censored']} | {ms['mean']:.1f} ± {ms['std']:.1f} | {ms['censored']} | "
                     f"{success:.3f} | {stall:.3f} |")
    return "\n".join(lines)


def run_v1(seeds: int, workers: int, out: Path) -> None:
    """``orca`` and ``orca+walls`` on ``V1_WALLED``, seeds ``0 .. seeds - 1``."""
    from swarm_envs.leaderboard.suites import V1

    configs = {c.id: c for c in V1.configs}
    methods = ["orca", "orca+walls"]
    jobs = [{"method": m, "seed": s, "config": cid, "scenario": configs[cid].scenario,
             "kwargs": configs[cid].env_arguments()}
            for cid in V1_WALLED for m in methods for s in range(seeds)]
    with ProcessPoolExecutor(workers) as pool:
        runs = list(pool.map(run_one, jobs))
    (out / "v1_orca.json").write_text(json.dumps(
        {"suite": "v1", "configs": {cid: configs[cid].to_dict() for cid in V1_WALLED},
         "methods": {m: METHODS[m] for m in methods}, "runs": runs},
        indent=1, default=float))
    parts = []
    for cid in V1_WALLED:
        sel = [r for r in runs if r["config"] == cid]
        parts.append(f"{cid}\n\n{table(sel, methods)}")
    text = "\n\n".join(parts)
    (out / "v1_orca.md").write_text(text + "\n")
    print(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--v1", action="store_true",
                        help="ORCA with and without walls on the v1 suite's walled entries")
    args = parser.parse_args()
    methods = args.methods.split(",")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.v1:
        run_v1(args.seeds, args.workers, args.out)
        return
    result = args.out / "bottleneck.json"
    log = args.out / "runs.jsonl"  # the episodes of an unfinished run
    runs = json.loads(result.read_text())["runs"] if result.exists() else []
    if log.exists():
        runs += [json.loads(line) for line in log.read_text().splitlines()]
    done = {(r["method"], r["seed"]) for r in runs}
    jobs = [{"method": m, "seed": s, "kwargs": SCENARIO} for m in methods
            for s in range(args.seeds) if (m, s) not in done]
    with ProcessPoolExecutor(args.workers) as pool, log.open("a") as out:
        for record in pool.map(run_one, jobs):
            out.write(json.dumps(record, default=float) + "\n")
            out.flush()
            runs.append(record)
    shown = [m for m in METHODS if any(r["method"] == m for r in runs)]
    result.write_text(json.dumps(
        {"scenario": "bottleneck", "kwargs": SCENARIO, "methods": METHODS,
         "runs": sorted(runs, key=lambda r: (shown.index(r["method"]), r["seed"]))},
        indent=1, default=float))
    log.unlink(missing_ok=True)
    text = table(runs, shown)
    (args.out / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
