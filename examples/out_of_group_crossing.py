"""Robots outside their own group's ellipse on ``crossing`` (60 robots, 6 groups): the
hierarchical method's ``out_of_group_fraction`` under the mechanisms that bring robots
back, side by side with the paper's time measure, the makespan and the collisions.

Every variant is the scripted hierarchical method (``SwarmSim``, the scenario's gains)
with the gains it names changed; every episode runs to its end (every robot at its goal,
or the scenario's 1,500 iterations). Per variant, the mean over the seeds (and the standard
deviation) of ``out_of_group_fraction``, ``captured_fraction`` (outside the own ellipse
and inside another group's), ``out_of_group_longest``, ``paper_time``, ``makespan``,
``collisions``, and the mean success rate. ``--analyse`` also says, of the robot-steps
outside the own ellipse, how far outside they were, how many were behind their group
(the angle between the robot's offset from the centre and the group's velocity over
90 degrees) and how fast their group was moving then. ``--config`` runs another scene:
an entry of a leaderboard suite. Each variant is also compared, paired over the seeds,
with ``--paired-against`` (by default the paper's group, which does not wait for its
robots).

    python examples/out_of_group_crossing.py --seeds 20
    python examples/out_of_group_crossing.py --seeds 5 --variants "default,release" --analyse
    python examples/out_of_group_crossing.py --config quick:headon-20-stall --seeds 10 \
        --variants "default,catch_up 0.8" --paired-against default
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarm_envs import SwarmSim, geometry
from swarm_envs.leaderboard.errors import LeaderboardError
from swarm_envs.leaderboard.suites import get_suite

SCENARIO = ("crossing", {"n_robots": 60, "n_groups": 6})
TERMS = "release, speed_ratio X, catch_up X, border_slowdown X, abstraction xS"
#: what the variants list by default: the scenario's gains; the paper's group, which
#: does not wait for its robots (``catch_up`` 1.0); the other catch-up factors; and the
#: other mechanisms that bring robots back, alone and with it
DEFAULT_VARIANTS = (
    "default", "catch_up 1.0", "catch_up 0.9", "catch_up 0.7", "release",
    "release + catch_up 1.0", "speed_ratio 0.95 + catch_up 1.0",
    "speed_ratio 0.9 + catch_up 1.0", "border_slowdown 1 + catch_up 1.0",
    "release + catch_up 1.0 + abstraction x1.15",
)


def parse_variant(variant: str) -> tuple[dict, dict, float]:
    """``"release + speed_ratio 0.9"`` -> (hierarchical gains, group gains, semi-axis factor
    of the abstraction at reset); ``"default"`` is the scenario's gains unchanged."""
    hier: dict = {}
    group: dict = {}
    scale = 1.0
    if variant.strip() == "default":
        return hier, group, scale
    for term in variant.split("+"):
        name, _, value = term.strip().partition(" ")
        try:
            if name == "release" and not value:
                hier["release"] = True
            elif name in ("speed_ratio", "border_slowdown", "catch_up"):
                group[name] = float(value)
            elif name == "abstraction" and value.startswith("x"):
                scale = float(value[1:])
            else:
                raise ValueError
        except ValueError:
            raise SystemExit(f"variant {variant!r}: cannot read {term.strip()!r} "
                             f"(terms: {TERMS})") from None
    return hier, group, scale


KEYS = ("out_of_group_fraction", "captured_fraction", "out_of_group_longest", "paper_time",
        "makespan", "collisions", "success_rate")


def scenario_of(config: str) -> tuple[str, dict]:
    """``"quick:headon-20-stall"`` -> the scenario and keyword arguments of that entry of
    a leaderboard suite; ``""`` -> crossing with 60 robots in 6 groups."""
    if not config:
        return SCENARIO
    suite, _, entry = config.partition(":")
    try:
        cfg = next(c for c in get_suite(suite).configs if c.id == entry)
    except (LeaderboardError, StopIteration):
        raise SystemExit(f"--config {config!r}: not SUITE:ENTRY of a leaderboard suite "
                         "(swarm-leaderboard --list)") from None
    return cfg.scenario, dict(cfg.kwargs)


def episode(variant: str, seed: int, analyse: bool, scenario: tuple[str, dict] = SCENARIO
            ) -> tuple[dict, np.ndarray]:
    hier, group, scale = parse_variant(variant)
    name, kwargs = scenario
    sim = SwarmSim(name, hierarchical=hier or None, group=group or None, **kwargs)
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
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                        help=f"comma-separated; each 'default' or terms joined by ' + ': "
                             f"{TERMS}")
    parser.add_argument("--paired-against", default="catch_up 1.0",
                        help="also print each variant's difference from this one, paired "
                             "over the seeds (mean ± standard error); '' for none")
    parser.add_argument("--analyse", action="store_true")
    parser.add_argument("--config", default="", metavar="SUITE:ENTRY",
                        help="another scene: an entry of a leaderboard suite, with its "
                             "frozen arguments (e.g. quick:headon-20-stall)")
    args = parser.parse_args()
    scenario = scenario_of(args.config)
    variants = args.variants.split(",")
    for variant in variants:
        parse_variant(variant)
    summaries: dict[str, list[dict]] = {}
    start = time.time()
    print("| variant | seeds | " + " | ".join(KEYS) + " |")
    print("|---|---|" + "---|" * len(KEYS))
    for variant in variants:
        runs, outside = [], []
        for seed in range(args.seeds):
            summary, rows = episode(variant, seed, args.analyse, scenario)
            runs.append(summary)
            outside.append(rows)
        summaries[variant] = runs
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
    base = summaries.get(args.paired_against)
    if base is not None and len(base) > 1:
        paired = ("out_of_group_fraction", "paper_time", "makespan", "collisions")
        print(f"\npaired against {args.paired_against!r} (difference of the means ± its "
              "standard error)\n")
        print("| variant | " + " | ".join(paired) + " |")
        print("|---|" + "---|" * len(paired))
        for variant, runs in summaries.items():
            if variant == args.paired_against:
                continue
            cells = []
            for key in paired:
                d = np.array([r[key] - b[key] for r, b in zip(runs, base, strict=True)],
                             dtype=float)
                digits = 4 if "fraction" in key else 1
                cells.append(f"{d.mean():+.{digits}f} ± "
                             f"{d.std(ddof=1) / np.sqrt(len(d)):.{digits}f}")
            print(f"| {variant} | " + " | ".join(cells) + " |")
    print(f"\n{time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
