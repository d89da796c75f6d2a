"""Reproduce the paper's Fig. 5 experiment and its reported gains.

Santos & Chaimowicz (IROS 2011) report the iterations until the last robot passes a fixed
point on its way ("paper_time"), for two groups moving head-on with N = 20 ... 100 robots,
10 runs each, for the hierarchical method and for local repulsion only; and the gains
(baseline - hierarchical) / baseline: 67 % at 100 robots in 2 groups, 51 % and 30 % at 40
robots in 4 and 8 groups (crossing, circular groups as in Fig. 6).

Defaults follow the paper's simulated setup: differential-drive P2DX-like robots
(``--robot-model unicycle``) and the contact rule of its simulator, Player/Stage
(``--contact stall``: a robot whose next pose would collide does not move). Both methods
get the scenario's default gains, tuned with the same effort (docs/design.md
section 9.3).

    python examples/reproduce_paper.py --out results/paper           # the fair comparison
    python examples/reproduce_paper.py --quick --out results/quick   # 94 s on 1 busy core
    python examples/reproduce_paper.py --sensitivity --out results/paper
    python examples/reproduce_paper.py --sensitivity --sensitivity-size 300 \
        --cells headon:300:2 --out results/sensitivity300   # the sweep at 300 robots
    python examples/reproduce_paper.py --contact slide --out results/slide
    python examples/reproduce_paper.py --robot-model holonomic --contact slide --out ...
    python examples/reproduce_paper.py --scale --out results/scale   # N = 200 ... 500
    python examples/reproduce_paper.py --eq5 paper --cells headon:100:2,crossing:40:4 \
        --out results/eq5_paper      # the literal eq. (5) (docs/design.md section 13.1)

Every episode runs to its end (all robots at their goals, or the horizon), 20 seeds per
cell by default. The tables give, per method, paper_time and the makespan as restricted
means up to the horizon (the area under the Kaplan-Meier curve, censored runs as
right-censored survival data), their censored counts, the sum of costs, the success
rate, arrivals per second over the makespan; per cell, the gain with a 95 % bootstrap
interval over seeds (the methods paired on the same seeds) and the ratio of the standard
deviations with Levene's p-value. The horizon is ``--max-cycles`` or, for long ways,
3 times the iterations a robot at top speed needs (``horizon``).

Writes ``paper.json``, ``table.md`` and, with two head-on sizes or more, ``fig5.png`` (and
``sensitivity.png``) to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy
from swarm_envs.control import ABSTRACTION_POINTS, EQ5_FORMS, replace_gains
from swarm_envs.robots import ROBOT_MODELS

PAPER_GAINS = {"headon_100": 0.67, "crossing4_40": 0.51, "crossing8_40": 0.30}
POLICIES = {"hierarchical": HierarchicalPolicy, "local_repulsion": LocalRepulsionPolicy}
KEPT = ("paper_time", "censored", "n_not_passed", "makespan", "makespan_censored",
        "n_arrived", "sum_of_costs", "success_rate", "throughput", "throughput_makespan",
        "stall_fraction", "blocked_fraction", "blocked_moves", "collisions",
        "contacts_begun", "intergroup_collisions", "min_clearance", "cohesion",
        "overlap_integral", "steps")
#: Resamples of the seeds for the gain's bootstrap interval.
BOOTSTRAP = 10_000


#: The group gains a run may change (``--eq5``, ``--abstraction-points``,
#: ``--border-slowdown``, ``--catch-up``) with the scenarios' values (None: the
#: scenario's, which depends on the contact model): only changed ones are passed and
#: recorded.
GROUP_OPTIONS = {"eq5": "reinterpreted", "abstraction_points": "centres",
                 "border_slowdown": 0.0, "catch_up": None}


def run_one(job: dict) -> dict:
    """One episode: scenario, size, policy, seed (and an optional baseline repulsion cap,
    group gains of ``GROUP_OPTIONS``, a unicycle offset in metres)."""
    overrides = {}
    group = {k: job[k] for k, v in GROUP_OPTIONS.items() if job.get(k, v) != v}
    if group:
        overrides["group"] = group
    scenario, kwargs = job["scenario"], job["kwargs"]
    if job.get("repulsion_cap") is not None or job.get("offset") is not None:
        from dataclasses import replace

        from swarm_envs.scenarios import make_scenario

        sc = make_scenario(job["scenario"], **job["kwargs"])
        if job.get("repulsion_cap") is not None:
            overrides["flat"] = replace_gains(
                sc.flat, repulsion=replace_gains(sc.flat.repulsion, cap=job["repulsion_cap"]))
        if job.get("offset") is not None:
            if "offset" not in sc.model_params:
                raise ValueError(f"--offset: robot model {sc.robot_model!r} has no offset")
            scenario = replace(sc, model_params={**sc.model_params, "offset": job["offset"]})
            kwargs = {}
    policy = POLICIES[job["policy"]](**overrides)
    start = time.perf_counter()
    # to the end of the episode (every robot at its goal, or the horizon), so that the
    # makespan and the sum of costs are measured too; paper_time is latched on the way
    summary = policy.run(scenario, seed=job["seed"], until="end", **kwargs)
    record = {k: job[k] for k in ("scenario", "n_robots", "n_groups", "policy", "seed")}
    record.update({k: summary[k] for k in KEPT})
    record["max_cycles"] = job["kwargs"]["max_cycles"]
    if job.get("repulsion_cap") is not None:
        record["repulsion_cap"] = job["repulsion_cap"]
    record.update(group)
    if job.get("offset") is not None:
        record["offset"] = job["offset"]
    record["wall_time"] = round(time.perf_counter() - start, 3)
    return record


def horizon(scenario: str, n_robots: int, n_groups: int, model: str, contact: str,
            max_cycles: int, **extra: object) -> int:
    """The iteration cap of a cell: ``max_cycles``, or 3 times the iterations a robot at
    top speed needs for its group's way where that is longer (large head-on groups,
    whose way grows with N)."""
    from swarm_envs.scenarios import make_scenario

    sc = make_scenario(scenario, n_robots=n_robots, n_groups=n_groups, robot_model=model,
                       contact=contact, **extra)
    way = float(np.linalg.norm(sc.goals - sc.starts, axis=1).max())
    return max(max_cycles, int(np.ceil(3 * way / (sc.max_speed * sc.dt))))


def jobs_for(scenario: str, n_robots: int, n_groups: int, seeds: list[int], model: str,
             contact: str, max_cycles: int, policies=tuple(POLICIES), cap=None,
             distance: float | None = None, variant: dict | None = None) -> list[dict]:
    """The runs of one cell; ``variant`` holds the ``GROUP_OPTIONS`` and ``offset`` of
    the runs (defaults where absent)."""
    extra = {"distance": distance} if distance is not None and scenario == "headon" else {}
    kwargs = {"n_robots": n_robots, "n_groups": n_groups, "robot_model": model,
              "contact": contact, **extra,
              "max_cycles": horizon(scenario, n_robots, n_groups, model, contact, max_cycles,
                                    **extra)}
    return [{"scenario": scenario, "n_robots": n_robots, "n_groups": n_groups, "policy": p,
             "seed": s, "kwargs": kwargs, "repulsion_cap": cap, **(variant or {})}
            for p in policies for s in seeds]


def select(runs: list[dict], **where) -> list[dict]:
    """The runs matching ``where``, in seed order (methods pair up seed by seed)."""
    return sorted((r for r in runs if all(r.get(k) == v for k, v in where.items())),
                  key=lambda r: r["seed"])


def restricted_mean(times: np.ndarray, censored: np.ndarray, tau: float) -> float:
    """Restricted mean survival time up to ``tau``: the area under the Kaplan-Meier
    survival curve of the times (``scipy.stats.ecdf`` on ``CensoredData``, censored runs
    right-censored at their time) from 0 to ``tau``. With every censored run cut at the
    horizon ``tau`` it equals the mean of ``min(t, tau)``; it does not assume a censored
    run would have ended at the horizon, only that it lasted that long."""
    from scipy import stats as st

    times = np.asarray(times, float)
    censored = np.asarray(censored, bool)
    if censored.all():
        return float(tau)
    data = st.CensoredData(uncensored=times[~censored], right=times[censored])
    sf = st.ecdf(data).sf
    steps = np.unique(np.concatenate([[0.0], sf.quantiles[sf.quantiles < tau], [tau]]))
    # a right-continuous step function: its value on [t_k, t_k+1) is sf(t_k)
    return float(np.sum(sf.evaluate(steps[:-1]) * np.diff(steps)))


def cell(runs: list[dict], key: str = "paper_time", **where) -> dict:
    """One method in one cell: the restricted mean of ``key`` (``paper_time`` or
    ``makespan``) up to the cell's horizon, its standard deviation, the censored count,
    and the seeds."""
    sel = select(runs, **where)
    flag = "censored" if key == "paper_time" else "makespan_censored"
    t = np.array([r[key] for r in sel], float)
    c = np.array([r[flag] for r in sel], bool)
    tau = float(max(r["steps"] for r in sel)) if c.any() else float(t.max())
    return {"mean": restricted_mean(t, c, tau), "std": float(t.std(ddof=1)) if len(t) > 1
            else 0.0, "censored": int(c.sum()), "times": t, "flags": c, "tau": tau,
            "seeds": [r["seed"] for r in sel]}


def gain_interval(base: dict, hier: dict, seed: int = 0) -> tuple[float, float, float]:
    """The gain (baseline - hierarchical) / baseline of the restricted means and its 95 %
    bootstrap interval: seeds resampled with replacement, the same seeds for both methods
    (they share their start positions), ``BOOTSTRAP`` resamples, percentile interval."""
    if base["seeds"] != hier["seeds"]:
        raise ValueError("the two methods must be run on the same seeds")
    rng = np.random.default_rng(seed)
    n = len(base["seeds"])
    point = 1.0 - hier["mean"] / base["mean"]
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))

    def means(c: dict) -> np.ndarray:
        if np.all(c["times"][c["flags"]] >= c["tau"]):
            # censored only at the horizon: the restricted mean is the mean of min(t, tau)
            return np.minimum(c["times"], c["tau"])[idx].mean(axis=1)
        return np.array([restricted_mean(c["times"][i], c["flags"][i], c["tau"]) for i in idx])

    gains = 1.0 - means(hier) / means(base)
    lo, hi = np.percentile(gains, [2.5, 97.5])
    return float(point), float(lo), float(hi)


def levene_p(base: dict, hier: dict) -> float:
    """Levene's test (median-centred, Brown-Forsythe) that the two methods' paper_time
    spreads are equal over the same seeds; NaN with fewer than 3 seeds (two values are
    equally far from their median) or no spread."""
    from scipy import stats as st

    if len(base["times"]) < 3 or (np.ptp(base["times"]) == 0 and np.ptp(hier["times"]) == 0):
        return float("nan")
    return float(st.levene(hier["times"], base["times"], center="median").pvalue)


def gain(runs: list[dict], **where) -> float:
    """The gain of the restricted mean paper_times (a lower bound where the baseline is
    censored)."""
    base = cell(runs, policy="local_repulsion", **where)
    hier = cell(runs, policy="hierarchical", **where)
    return 1.0 - hier["mean"] / base["mean"]


def stats(runs: list[dict], **where) -> tuple[float, float, int]:
    """Restricted mean and standard deviation of paper_time over matching runs, and the
    censored count."""
    c = cell(runs, **where)
    return c["mean"], c["std"], c["censored"]


def mean_of(runs: list[dict], key: str, **where) -> float:
    return float(np.mean([r[key] for r in select(runs, **where)]))


def cases_for(sizes: list[int], crossing: bool = True) -> list[tuple[str, int, int]]:
    cases = [("headon", n, 2) for n in sizes]
    return cases + ([("crossing", 40, 4), ("crossing", 40, 8)] if crossing else [])


def parse_cells(text: str) -> list[tuple[str, int, int]]:
    """``--cells``: comma-separated ``scenario:n_robots:n_groups`` (headon, crossing or
    epuck)."""
    cells = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if (len(parts) != 3 or parts[0] not in ("headon", "crossing", "epuck")
                or not all(x.isdigit() for x in parts[1:])):
            raise ValueError(f"--cells: {item!r} is not scenario:n_robots:n_groups with "
                             "scenario headon, crossing or epuck")
        cells.append((parts[0], int(parts[1]), int(parts[2])))
    return cells


def table(runs: list[dict], sizes: list[int], model: str, contact: str,
          crossing: bool = True, distance: float | None = None,
          cases: list[tuple[str, int, int]] | None = None) -> str:
    """Two tables: the time measure with the gain's interval and the spread test, and the
    end of the episode (makespan, sum of costs, success, contacts)."""
    seeds = sorted({r["seed"] for r in runs})
    lines = [f"robot model `{model}`, contact `{contact}`, seeds {seeds[0]}-{seeds[-1]} "
             f"({len(seeds)}); paper_time in iterations: restricted mean up to the horizon "
             "(Kaplan-Meier) ± std over seeds, (k c) = k runs censored at the horizon; gain "
             "with its 95 % bootstrap interval over seeds (a lower bound where the baseline "
             "is censored); std ratio LR / H with Levene's p (same seeds)", "",
             "| scenario | N | groups | distance (m) | horizon | hierarchical | "
             "local repulsion | gain [95 % CI] | std LR / H (Levene p) |",
             "|---|---|---|---|---|---|---|---|---|"]
    ends = ["makespan (iterations, restricted mean, (k c) censored), sum of costs "
            "(robot-iterations, robots still out counted at the horizon), success rate at "
            "the end, arrivals per second over the makespan, inter-group contacts begun; "
            "each H / LR", "",
            "| scenario | N | groups | makespan | sum of costs | success | arrivals/s | "
            "inter-group contacts |", "|---|---|---|---|---|---|---|---|"]
    from swarm_envs.scenarios import make_scenario

    for sc, n, g in cases or cases_for(sizes, crossing):
        where = {"scenario": sc, "n_robots": n, "n_groups": g}
        if not select(runs, **where):
            continue
        hier = cell(runs, policy="hierarchical", **where)
        base = cell(runs, policy="local_repulsion", **where)
        point, lo, hi = gain_interval(base, hier)
        p = levene_p(base, hier)
        ratio = base["std"] / hier["std"] if hier["std"] else float("inf")

        def fmt(c: dict) -> str:
            return f"{c['mean']:.0f} ± {c['std']:.0f}" + (f" ({c['censored']}c)"
                                                          if c["censored"] else "")

        extra = {"distance": distance} if distance is not None and sc == "headon" else {}
        scen = make_scenario(sc, n_robots=n, n_groups=g, robot_model=model, contact=contact,
                             **extra)
        way = float(np.linalg.norm(scen.goals - scen.starts, axis=1).max())
        cap = select(runs, **where)[0].get("max_cycles", "")
        lines.append(f"| {sc} | {n} | {g} | {way:.1f} | {cap} | {fmt(hier)} | {fmt(base)} | "
                     f"{100 * point:+.1f} % [{100 * lo:+.1f}, {100 * hi:+.1f}] | "
                     f"{ratio:.2f} (p = {p:.3f}) |")
        mh = cell(runs, "makespan", policy="hierarchical", **where)
        mb = cell(runs, "makespan", policy="local_repulsion", **where)
        pair = [(fmt(mh), fmt(mb))]
        for key, f in (("sum_of_costs", ".0f"), ("success_rate", ".3f"),
                       ("throughput_makespan", ".2f"), ("intergroup_collisions", ".1f")):
            pair.append(tuple(f"{mean_of(runs, key, policy=q, **where):{f}}"
                              for q in ("hierarchical", "local_repulsion")))
        ends.append(f"| {sc} | {n} | {g} | " + " | ".join(" / ".join(x) for x in pair) + " |")
    return "\n".join(lines) + "\n\n" + "\n".join(ends) + "\n"


def plot_fig5(runs: list[dict], sizes: list[int], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for policy, style, label in (("local_repulsion", "-o", "local repulsion only"),
                                 ("hierarchical", "--s", "hierarchical (paper)")):
        m = [stats(runs, policy=policy, scenario="headon", n_robots=n)[0] for n in sizes]
        s = [stats(runs, policy=policy, scenario="headon", n_robots=n)[1] for n in sizes]
        ax.errorbar(sizes, m, yerr=s, fmt=style, capsize=4, label=label)
    ax.set_xlabel("number of robots")
    ax.set_ylabel("iterations (last robot past its checkpoint)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_sensitivity(points: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    r = [p["repulsion_cap_ratio"] for p in points]
    ax.plot(r, [100 * p["gain"] for p in points], "-o", label="measured gain")
    cut = [p for p in points if p["censored"]]
    if cut:
        ax.plot([p["repulsion_cap_ratio"] for p in cut], [100 * p["gain"] for p in cut], "^",
                ms=11, mfc="none", color="C3",
                label="baseline censored at the cap: a lower bound")
    ax.axhline(67, color="k", ls=":", label="paper: 67 %")
    ax.set_xlabel("baseline repulsion cap / goal attraction")
    ax.set_ylabel("gain of the hierarchical method at 100 robots (%)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_jobs(jobs: list[dict], workers: int) -> list[dict]:
    if workers <= 1:
        return [run_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_one, jobs, chunksize=1))


def sensitivity_sweep(runs: list[dict], n_robots: int, seeds: list[int], model: str,
                      contact: str, max_cycles: int, distance: float | None,
                      ratios: list[float], workers: int) -> tuple[list[dict], list[dict]]:
    """The baseline's repulsion cap swept at head-on ``n_robots`` / 2 groups, each cap a
    ratio of its goal attraction, against the hierarchical method's runs of that cell in
    ``runs``: the sweep's points and its runs."""
    from swarm_envs.scenarios import make_scenario

    flat = make_scenario("headon", n_robots=n_robots, robot_model=model, contact=contact).flat
    attraction = flat.k_goal * flat.goal_saturation
    hier, _, _ = stats(runs, policy="hierarchical", scenario="headon", n_robots=n_robots)
    sweep, all_runs = [], []
    for ratio in ratios:
        sjobs = jobs_for("headon", n_robots, 2, seeds, model, contact, max_cycles,
                         policies=("local_repulsion",), cap=ratio * attraction,
                         distance=distance)
        sruns = run_jobs(sjobs, workers)
        base, _, cens = stats(sruns)
        sweep.append({"repulsion_cap_ratio": ratio, "repulsion_cap": ratio * attraction,
                      "gain": (base - hier) / base, "censored": cens,
                      "baseline_paper_time": base})
        all_runs.extend(sruns)
    return sweep, all_runs


def resolve_cells(args: argparse.Namespace, parser: argparse.ArgumentParser,
                  sizes: list[int]) -> tuple[list[int], list[tuple[str, int, int]]]:
    """The head-on sizes and the cells to run: ``--cells``, ``--scale``'s sizes or the
    default table, plus the ``--sensitivity`` cell."""
    if args.cells is not None:
        try:
            cells = parse_cells(args.cells)
        except ValueError as err:
            parser.error(str(err))
        sizes = [n for sc, n, _ in cells if sc == "headon"]
    elif args.scale:
        sizes = [int(s) for s in args.scale_sizes.split(",")]
        cells = [("headon", n, 2) for n in sizes]
    else:
        cells = cases_for(sorted({*sizes, 100}))
    if args.sensitivity:
        if args.sensitivity_size < 2:
            parser.error("--sensitivity-size must be at least 2 (two groups)")
        if ("headon", args.sensitivity_size, 2) not in cells:
            cells.append(("headon", args.sensitivity_size, 2))
    return sizes, cells


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot-model", default="unicycle",
                        choices=sorted(ROBOT_MODELS))
    parser.add_argument("--contact", default="stall", choices=("stall", "slide"))
    parser.add_argument("--sizes", default="20,40,60,80,100",
                        help="comma-separated total robot counts for headon")
    parser.add_argument("--seeds", type=int, default=20,
                        help="runs per cell, seeds 0 ... n-1 (paper: 10)")
    parser.add_argument("--max-cycles", type=int, default=3000,
                        help="iteration cap; a run that hits it is censored")
    parser.add_argument("--distance", type=float, default=None,
                        help="headon start-to-start distance (m); default the scenario's, "
                             "which grows with N (scenarios.headon_distance)")
    parser.add_argument("--quick", action="store_true",
                        help="sizes 20,100, 2 seeds, no sensitivity")
    parser.add_argument("--scale", action="store_true",
                        help="head-on only, at --scale-sizes (Fig. 5 beyond the paper's N)")
    parser.add_argument("--scale-sizes", default="200,300,424,500",
                        help="comma-separated robot counts for --scale")
    parser.add_argument("--sensitivity", action="store_true",
                        help="sweep the baseline's repulsion cap at --sensitivity-size "
                             "robots / 2 groups")
    parser.add_argument("--sensitivity-size", type=int, default=100,
                        help="head-on robots (2 groups) of the --sensitivity sweep; that "
                             "cell is run too")
    parser.add_argument("--ratios", default="0.5,1,1.25,1.5,2,3,4,5,6",
                        help="repulsion cap / goal attraction ratios for --sensitivity")
    parser.add_argument("--eq5", default="reinterpreted", choices=EQ5_FORMS,
                        help="the hierarchical groups' form of eq. (5): the default "
                             "reinterpretation or the paper's literal one")
    parser.add_argument("--abstraction-points", default="centres",
                        choices=ABSTRACTION_POINTS,
                        help="the points the abstraction is computed from at reset: body "
                             "centres or the control points (GroupGains)")
    parser.add_argument("--border-slowdown", type=float, default=0.0,
                        help="groups slow within this many robot radii of a robot at their "
                             "border (GroupGains.border_slowdown; 0: off)")
    parser.add_argument("--catch-up", type=float, default=None,
                        help="a group's speed cap factor while one of its robots is outside "
                             "its ellipse (GroupGains.catch_up; 1: off, the paper's group; "
                             "default the scenario's: 0.8 under slide, 1 under stall)")
    parser.add_argument("--offset", type=float, default=None,
                        help="the unicycle's control point ahead of its axle (m); default "
                             "the scenario's, 0.6 robot radii")
    parser.add_argument("--cells", default=None,
                        help="run only these cells, comma-separated scenario:N:groups "
                             "(e.g. headon:100:2,crossing:40:4)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", default="results/paper", help="output directory")
    args = parser.parse_args(argv)

    sizes = [int(s) for s in args.sizes.split(",")]
    seeds = list(range(args.seeds))
    if args.quick:
        sizes, seeds = [20, 100], [0, 1]
    if any(n < 2 for n in sizes):
        parser.error("--sizes: every size must be at least 2 (two groups)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    m, c, cap = args.robot_model, args.contact, args.max_cycles

    sizes, cells = resolve_cells(args, parser, sizes)
    ns = args.sensitivity_size
    dist = args.distance
    variant = {"eq5": args.eq5, "abstraction_points": args.abstraction_points,
               "border_slowdown": args.border_slowdown, "catch_up": args.catch_up,
               "offset": args.offset}
    if args.border_slowdown < 0 or not np.isfinite(args.border_slowdown):
        parser.error("--border-slowdown must be a finite number >= 0")
    if args.catch_up is not None and not 0.0 < args.catch_up <= 1.0:
        parser.error("--catch-up must lie in (0, 1]")
    if args.offset is not None and not args.offset > 0:
        parser.error("--offset must be > 0")
    jobs = [j for sc, n, g in cells
            for j in jobs_for(sc, n, g, seeds, m, c, cap, variant=variant,
                              distance=dist if sc == "headon" else None)]
    start = time.perf_counter()
    runs = run_jobs(jobs, args.workers)
    named = {"headon_100": ("headon", 100, 2), "crossing4_40": ("crossing", 40, 4),
             "crossing8_40": ("crossing", 40, 8)}
    gains = {k: gain(runs, scenario=sc, n_robots=n, n_groups=g)
             for k, (sc, n, g) in named.items() if (sc, n, g) in cells}
    result = {"robot_model": m, "contact": c, "seeds": seeds, "sizes": sizes,
              "crossing": any(sc == "crossing" for sc, _, _ in cells), "cells": cells,
              **variant, "distance": dist, "max_cycles": cap, "gains": gains,
              "paper_gains": PAPER_GAINS, "runs": runs}

    if args.sensitivity:
        sweep, sruns = sensitivity_sweep(runs, ns, seeds, m, c, cap, dist,
                                         [float(r) for r in args.ratios.split(",")],
                                         args.workers)
        result.update(sensitivity=sweep, sensitivity_runs=sruns, sensitivity_size=ns)

    result["wall_time"] = round(time.perf_counter() - start, 1)
    md = write_report(result, out)
    print(md)
    print(f"wrote {out}/paper.json, table.md (fig5.png) in {result['wall_time']} s")
    return result


def write_report(result: dict, out: Path) -> str:
    """Write ``table.md``, ``paper.json``, ``fig5.png`` (and ``sensitivity.png``) for a
    result; returns the markdown."""
    runs, sizes, m, c = result["runs"], result["sizes"], result["robot_model"], result["contact"]
    cells = result.get("cells")
    md = table(runs, sizes, m, c, crossing=result.get("crossing", True),
               distance=result.get("distance"),
               cases=[tuple(x) for x in cells] if cells is not None else None)
    changed = [f"`{k}={result[k]}`" for k, v in GROUP_OPTIONS.items()
               if result.get(k, v) != v]
    if result.get("offset") is not None:
        changed.append(f"`offset={result['offset']:g}` m")
    if changed:
        md = "group gains and robots changed from the defaults: " + ", ".join(changed) + (
            "\n\n" + md)
    md += "\n" + "\n".join(f"- gain {k}: {100 * v:+.1f} % (paper {100 * PAPER_GAINS[k]:.0f} %)"
                           for k, v in result["gains"].items()) + "\n"
    if "sensitivity" in result:
        ns = result.get("sensitivity_size", 100)
        md += f"\nsensitivity (gain at {ns} / 2 vs baseline repulsion cap ratio):\n\n"
        md += "| cap ratio | baseline paper_time | gain | censored |\n|---|---|---|---|\n"
        md += "".join(f"| {p['repulsion_cap_ratio']:g} | {p['baseline_paper_time']:.0f} | "
                      f"{100 * p['gain']:+.1f} % | {p['censored']} |\n"
                      for p in result["sensitivity"])
        plot_sensitivity(result["sensitivity"], out / "sensitivity.png",
                         f"{m}, {c}: gain at {ns} robots vs the baseline's repulsion cap")
    (out / "table.md").write_text(md)
    (out / "paper.json").write_text(json.dumps(result, indent=1))
    way = (f"distance {result['distance']:g} m" if result.get("distance") is not None
           else "distance 24 m to 48 robots, growing beyond")
    if len(sizes) > 1:  # a curve over N
        plot_fig5(runs, sizes, out / "fig5.png", f"headon, {m} robots, {c} contacts, "
                  f"{len(result['seeds'])} seeds, {way}")
    return md


if __name__ == "__main__":
    main()
