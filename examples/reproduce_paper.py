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
    python examples/reproduce_paper.py --quick --out results/quick   # about 6 s
    python examples/reproduce_paper.py --sensitivity --out results/paper
    python examples/reproduce_paper.py --contact slide --out results/slide
    python examples/reproduce_paper.py --robot-model holonomic --contact slide --out ...

Writes ``paper.json``, ``table.md`` and ``fig5.png`` (and ``sensitivity.png``) to --out.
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
from swarm_envs.control import replace_gains
from swarm_envs.robots import ROBOT_MODELS

PAPER_GAINS = {"headon_100": 0.67, "crossing4_40": 0.51, "crossing8_40": 0.30}
POLICIES = {"hierarchical": HierarchicalPolicy, "local_repulsion": LocalRepulsionPolicy}
KEPT = ("paper_time", "censored", "n_not_passed", "stall_fraction", "blocked_fraction",
        "collisions", "intergroup_collisions", "min_clearance", "cohesion", "overlap_integral",
        "steps")


def run_one(job: dict) -> dict:
    """One episode: scenario, size, policy, seed (and an optional baseline repulsion cap)."""
    overrides = {}
    if job.get("repulsion_cap") is not None:
        from swarm_envs.scenarios import make_scenario

        sc = make_scenario(job["scenario"], **job["kwargs"])
        overrides["flat"] = replace_gains(
            sc.flat, repulsion=replace_gains(sc.flat.repulsion, cap=job["repulsion_cap"]))
    policy = POLICIES[job["policy"]](**overrides)
    start = time.perf_counter()
    summary = policy.run(job["scenario"], seed=job["seed"], **job["kwargs"])
    record = {k: job[k] for k in ("scenario", "n_robots", "n_groups", "policy", "seed")}
    record.update({k: summary[k] for k in KEPT})
    if job.get("repulsion_cap") is not None:
        record["repulsion_cap"] = job["repulsion_cap"]
    record["wall_time"] = round(time.perf_counter() - start, 3)
    return record


def jobs_for(scenario: str, n_robots: int, n_groups: int, seeds: list[int], model: str,
             contact: str, max_cycles: int, policies=tuple(POLICIES), cap=None) -> list[dict]:
    kwargs = {"n_robots": n_robots, "n_groups": n_groups, "robot_model": model,
              "contact": contact, "max_cycles": max_cycles}
    return [{"scenario": scenario, "n_robots": n_robots, "n_groups": n_groups, "policy": p,
             "seed": s, "kwargs": kwargs, "repulsion_cap": cap}
            for p in policies for s in seeds]


def stats(runs: list[dict], **where) -> tuple[float, float, int]:
    """Mean and standard deviation of paper_time over matching runs, and censored count."""
    sel = [r for r in runs if all(r.get(k) == v for k, v in where.items())]
    t = np.array([r["paper_time"] for r in sel], float)
    return float(t.mean()), float(t.std(ddof=1)) if len(t) > 1 else 0.0, sum(
        r["censored"] for r in sel)


def gain(runs: list[dict], **where) -> float:
    base, _, _ = stats(runs, policy="local_repulsion", **where)
    hier, _, _ = stats(runs, policy="hierarchical", **where)
    return (base - hier) / base


def mean_of(runs: list[dict], key: str, **where) -> float:
    return float(np.mean([r[key] for r in runs if all(r.get(k) == v for k, v in where.items())]))


def table(runs: list[dict], sizes: list[int], model: str, contact: str) -> str:
    lines = [f"robot model `{model}`, contact `{contact}`; paper_time in iterations "
             "(mean ± std over seeds; c = censored runs)", "",
             "| scenario | N | groups | hierarchical | local repulsion | gain | "
             "stall frac. (H / LR) | inter-group contacts (H / LR) |",
             "|---|---|---|---|---|---|---|---|"]
    cases = [("headon", n, 2) for n in sizes] + [("crossing", 40, 4), ("crossing", 40, 8)]
    for sc, n, g in cases:
        where = {"scenario": sc, "n_robots": n, "n_groups": g}
        hm, hs, hc = stats(runs, policy="hierarchical", **where)
        bm, bs, bc = stats(runs, policy="local_repulsion", **where)
        cells = [f"{hm:.0f} ± {hs:.0f}" + (f" ({hc}c)" if hc else ""),
                 f"{bm:.0f} ± {bs:.0f}" + (f" ({bc}c)" if bc else "")]
        stall, inter = (" / ".join(f"{mean_of(runs, key, policy=p, **where):{fmt}}"
                                   for p in ("hierarchical", "local_repulsion"))
                        for key, fmt in (("stall_fraction", ".3f"),
                                         ("intergroup_collisions", ".1f")))
        lines.append(f"| {sc} | {n} | {g} | {cells[0]} | {cells[1]} | "
                     f"{100 * gain(runs, **where):+.1f} % | {stall} | {inter} |")
    return "\n".join(lines) + "\n"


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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot-model", default="unicycle",
                        choices=sorted(ROBOT_MODELS))
    parser.add_argument("--contact", default="stall", choices=("stall", "slide"))
    parser.add_argument("--sizes", default="20,40,60,80,100",
                        help="comma-separated total robot counts for headon")
    parser.add_argument("--seeds", type=int, default=10, help="runs per size (paper: 10)")
    parser.add_argument("--max-cycles", type=int, default=3000,
                        help="iteration cap; a run that hits it is censored")
    parser.add_argument("--quick", action="store_true",
                        help="sizes 20,100, 2 seeds, no sensitivity: seconds")
    parser.add_argument("--sensitivity", action="store_true",
                        help="sweep the baseline's repulsion cap at 100 robots / 2 groups")
    parser.add_argument("--ratios", default="0.5,1,1.25,1.5,2,3,4,5,6",
                        help="repulsion cap / goal attraction ratios for --sensitivity")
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

    cases = sorted({*sizes, 100})
    jobs = [j for n in cases for j in jobs_for("headon", n, 2, seeds, m, c, cap)]
    jobs += jobs_for("crossing", 40, 4, seeds, m, c, cap)
    jobs += jobs_for("crossing", 40, 8, seeds, m, c, cap)
    start = time.perf_counter()
    runs = run_jobs(jobs, args.workers)
    gains = {"headon_100": gain(runs, scenario="headon", n_robots=100),
             "crossing4_40": gain(runs, scenario="crossing", n_groups=4),
             "crossing8_40": gain(runs, scenario="crossing", n_groups=8)}
    result = {"robot_model": m, "contact": c, "seeds": seeds, "sizes": sizes,
              "max_cycles": cap, "gains": gains, "paper_gains": PAPER_GAINS, "runs": runs}

    if args.sensitivity:
        from swarm_envs.scenarios import make_scenario

        flat = make_scenario("headon", n_robots=100, robot_model=m, contact=c).flat
        attraction = flat.k_goal * flat.goal_saturation
        sweep = []
        for ratio in (float(r) for r in args.ratios.split(",")):
            sjobs = jobs_for("headon", 100, 2, seeds, m, c, cap, policies=("local_repulsion",),
                             cap=ratio * attraction)
            sruns = run_jobs(sjobs, args.workers)
            base, _, cens = stats(sruns)
            hier, _, _ = stats(runs, policy="hierarchical", scenario="headon", n_robots=100)
            sweep.append({"repulsion_cap_ratio": ratio, "repulsion_cap": ratio * attraction,
                          "gain": (base - hier) / base, "censored": cens,
                          "baseline_paper_time": base})
            result.setdefault("sensitivity_runs", []).extend(sruns)
        result["sensitivity"] = sweep

    result["wall_time"] = round(time.perf_counter() - start, 1)
    md = write_report(result, out)
    print(md)
    print(f"wrote {out}/paper.json, table.md, fig5.png in {result['wall_time']} s")
    return result


def write_report(result: dict, out: Path) -> str:
    """Write ``table.md``, ``paper.json``, ``fig5.png`` (and ``sensitivity.png``) for a
    result; returns the markdown."""
    runs, sizes, m, c = result["runs"], result["sizes"], result["robot_model"], result["contact"]
    md = table(runs, sizes, m, c)
    md += "\n" + "\n".join(f"- gain {k}: {100 * v:+.1f} % (paper {100 * PAPER_GAINS[k]:.0f} %)"
                           for k, v in result["gains"].items()) + "\n"
    if "sensitivity" in result:
        md += "\nsensitivity (gain at 100 / 2 vs baseline repulsion cap ratio):\n\n"
        md += "| cap ratio | baseline paper_time | gain | censored |\n|---|---|---|---|\n"
        md += "".join(f"| {p['repulsion_cap_ratio']:g} | {p['baseline_paper_time']:.0f} | "
                      f"{100 * p['gain']:+.1f} % | {p['censored']} |\n"
                      for p in result["sensitivity"])
        plot_sensitivity(result["sensitivity"], out / "sensitivity.png",
                         f"{m}, {c}: gain at 100 robots vs the baseline's repulsion cap")
    (out / "table.md").write_text(md)
    (out / "paper.json").write_text(json.dumps(result, indent=1))
    plot_fig5(runs, sizes, out / "fig5.png", f"headon, {m} robots, {c} contacts, "
              f"{len(result['seeds'])} seeds")
    return md


if __name__ == "__main__":
    main()
