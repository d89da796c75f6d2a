"""Train PPO over several training seeds and report the results as distributions.

For each training seed, ``baselines.sb3.train_ppo`` trains one policy shared by every
group (``--control groups``) or robot (``--control robots``) of ``--n-worlds`` worlds;
the learning curve is read from the training episodes (the stochastic policy on the
training worlds), and the final checkpoint is evaluated, deterministically, on the same
held-out seeds (10000-10009 by default) as the scripted controllers:

- groups: ``HierarchicalPolicy`` (the paper's group level, eq. (5)-(7)) and
  ``StraightGroupPolicy``;
- robots: ``HierarchicalPolicy`` (eq. (4)), ``LocalRepulsionPolicy`` and, with the
  ``orca`` extra installed, ``ORCAPolicy``.

A PPO metric is summarised over training seeds: each seed's mean over the held-out
episodes, then the interquartile mean (IQM) of those per-seed values and its 95 %
percentile-bootstrap interval (``swarm_envs.leaderboard.statistics``, resampling the
training seeds). A scripted controller has one value per held-out episode; its mean is
reported with a bootstrap interval over the episodes. ``verdict`` says whether PPO's IQM
interval lies above, below or across the scripted controller's mean on the same seeds.

    python examples/train_sweep.py --control groups --seeds 0-4 --timesteps 5000000 \
        --eval-at 1000000,2000000
    python examples/train_sweep.py --control groups --seeds 0-4 --timesteps 2000000 \
        --residual

``--eval-at`` also evaluates each seed's policy on the held-out seeds when its training
passes those agent-step counts (the table then has a row block per budget from one run).
An evaluation during training leaves training as it was: it runs between two rollouts
(at the first rollout start at or past each budget, so the policy evaluated at ``b``
agent-steps is the final policy of a run of ``--timesteps b``) in an env of its own,
with every random generator it could draw on (Python's, numpy's global one, torch's,
the model's action and observation spaces') saved before and restored after
(``rng_preserved``): a run with ``--eval-at`` ends with the final model of the same run
without it.

``--reward-weight TERM=W`` (repeatable) changes a reward weight
(``swarm_envs.rewards.DEFAULT_WEIGHTS``) for training and for every evaluation, PPO's and
the scripted controllers' alike; ``--tag`` adds a suffix to the file names.

``--residual`` trains residual PPO (``baselines.residual``: the network's action is
added to ``HierarchicalPolicy``'s, eq. (5)-(7) for groups, eq. (4) for robots, computed
from the observation); its files are named ``..._residual``.

Writes ``sweep_<scenario>_<control>[_residual].json`` (arguments, machine and versions, every run:
throughput, learning curve, held-out episode records; the scripted episodes; the
summary) and ``curves_<scenario>_<control>[_residual].png`` (reward per agent, paper_time and
inter-group contacts against agent-steps: mean over seeds with a 95 % bootstrap band,
the scripted controllers' held-out means as lines) to ``--out``; checkpoints go to
``--checkpoints``.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import platform
import random
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from baselines import scripted
from baselines.residual import ResidualSpec
from baselines.sb3 import (
    PPO_DEFAULTS,
    RESIDUAL_POLICY_KWARGS,
    SB3Policy,
    evaluate,
    save,
    train_ppo,
    worker_cpu_seconds,
)
from swarm_envs.control import GroupGains
from swarm_envs.env import parallel_env
from swarm_envs.leaderboard.canonical import json_safe
from swarm_envs.leaderboard.statistics import bootstrap_ci, iqm
from swarm_envs.rewards import resolve_weights

#: Metrics summarised over training seeds: (episode record key, label, higher is better).
METRICS: tuple[tuple[str, str, bool], ...] = (
    ("reward_per_agent", "reward / agent", True),
    ("paper_time", "paper_time", False),
    ("success_rate", "success", True),
    ("collisions", "collisions", False),
    ("intergroup_collisions", "inter-group contacts", False),
    ("overlap_integral", "overlap (m^2 s)", False),
)

#: Learning-curve quantities (training episodes), in the plot's panel order.
CURVE_KEYS: tuple[tuple[str, str], ...] = (
    ("reward_per_agent", "episode reward / agent"),
    ("paper_time", "paper_time (iterations)"),
    ("intergroup_collisions", "inter-group contacts"),
)


def parse_group_gains(items: Sequence[str]) -> dict[str, Any] | None:
    """``["speed_ratio=1.0"]`` -> ``{"speed_ratio": 1.0}``: ``GroupGains`` overrides (the
    group level of the env and of the scripted baselines), each value a Python literal;
    checked by building the gains. None when empty (the scenario's gains)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            raise ValueError(f"{item!r} is not KEY=VALUE with a literal value") from None
        if not sep:
            raise ValueError(f"{item!r} is not KEY=VALUE")
    try:
        GroupGains(**out)
    except (TypeError, ValueError) as e:
        raise ValueError(str(e)) from None
    return out or None


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7"`` -> [0, 3, 7]; ranges and lists mix."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            chunk = list(range(int(lo), int(hi) + 1)) if sep else [int(part)]
        except ValueError:
            raise ValueError(f"--seeds: {part!r} is not an integer or a range a-b") from None
        if not chunk or min(chunk) < 0:
            raise ValueError(f"--seeds: {part!r} names no non-negative seed")
        seeds.extend(chunk)
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds: {text!r} names a seed twice")
    return seeds


def parse_weights(items: Sequence[str]) -> dict[str, float] | None:
    """``["group_time=-0.02", ...]`` -> ``{"group_time": -0.02}``, checked by
    ``rewards.resolve_weights``; None when empty (the default reward)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"{item!r} is not TERM=NUMBER") from None
        if not sep:
            raise ValueError(f"{item!r} is not TERM=NUMBER")
    resolve_weights(out)
    return out or None


@contextmanager
def rng_preserved(model: Any) -> Iterator[None]:
    """Run the body and restore every random generator it could advance: Python's,
    numpy's global one, torch's (CPU) and those of the model's action and observation
    spaces (SB3 seeds them; PPO's own sampling draws on torch's)."""
    import torch

    # numpy's legacy global generator is the one SB3's set_random_seed seeds
    np_state = np.random.get_state()  # noqa: NPY002
    py, th_state = random.getstate(), torch.get_rng_state()
    spaces = [(sp.np_random, sp.np_random.bit_generator.state)
              for sp in (model.action_space, model.observation_space)]
    try:
        yield
    finally:
        random.setstate(py)
        np.random.set_state(np_state)  # noqa: NPY002
        torch.set_rng_state(th_state)
        for gen, state in spaces:
            gen.bit_generator.state = state


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--control", default="groups", choices=("groups", "robots"))
    p.add_argument("--scenario", default="headon", help="registered scenario name")
    p.add_argument("--seeds", default="0-4", help="training seeds: a-b ranges and lists")
    p.add_argument("--timesteps", type=int, default=500_000, help="agent-steps per seed")
    p.add_argument("--n-robots", type=int, default=20, help="robots per world")
    p.add_argument("--n-groups", type=int, default=None, help="groups (scenario default)")
    p.add_argument("--max-cycles", type=int, default=None,
                   help="episode step limit (scenario default)")
    p.add_argument("--n-worlds", type=int, default=None,
                   help="worlds side by side (default: PPO_DEFAULTS of the control)")
    p.add_argument("--n-processes", type=int, default=1,
                   help="worker processes the worlds are split over (cores for rollouts)")
    for name in ("n_steps", "batch_size", "n_epochs"):
        p.add_argument(f"--{name.replace('_', '-')}", type=int, default=None,
                       help=f"PPO {name} (default: PPO_DEFAULTS of the control)")
    p.add_argument("--gamma", type=float, default=None,
                   help="PPO's discount (default: PPO_DEFAULTS of the control)")
    p.add_argument("--residual", action="store_true",
                   help="residual PPO on HierarchicalPolicy's actions (baselines.residual)")
    p.add_argument("--residual-scale", type=float, default=1.0,
                   help="factor of the network's action in a residual policy")
    p.add_argument("--log-std-init", type=float, default=None,
                   help="initial log std of the Gaussian policy (default: SB3's 0.0; "
                        "residual: RESIDUAL_POLICY_KWARGS)")
    p.add_argument("--eval-at", default="",
                   help="agent-step budgets (comma list) at which each seed's policy is "
                        "also evaluated on the held-out seeds")
    p.add_argument("--reward-weight", action="append", default=[], metavar="TERM=W",
                   help="a reward weight (swarm_envs.rewards.DEFAULT_WEIGHTS), for training "
                        "and every evaluation; repeatable")
    p.add_argument("--group", action="append", default=[], metavar="KEY=VALUE",
                   help="a group-level gain (swarm_envs.control.GroupGains, e.g. "
                        "speed_ratio=1.0), for training and every evaluation; repeatable")
    p.add_argument("--tag", default="", help="suffix of the file names (e.g. 'time')")
    p.add_argument("--eval-seeds", type=int, default=10, help="held-out episodes")
    p.add_argument("--eval-seed-start", type=int, default=10_000,
                   help="first held-out seed")
    p.add_argument("--curve-points", type=int, default=10,
                   help="learning-curve bins over the training budget")
    p.add_argument("--no-orca", action="store_true", help="skip ORCA on the robots track")
    p.add_argument("--out", type=Path, default=Path("docs/results/training"),
                   help="directory of the JSON and the plot")
    p.add_argument("--checkpoints", type=Path, default=Path("runs/sweep"),
                   help="directory of the checkpoints")
    p.add_argument("--replot", type=Path, default=None, metavar="JSON",
                   help="only redraw the plot of a sweep's JSON (beside it)")
    p.add_argument("--compare", type=Path, nargs="+", default=None, metavar="JSON",
                   help="only print one table of these sweeps' JSON files (same task), "
                        "every evaluated budget side by side")
    args = p.parse_args(argv)
    _check(p, args)
    return args


def _parse_repeated(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The repeatable KEY=VALUE flags: the reward weights and the group gains."""
    for flag, attr, parse in (("reward-weight", "reward_weights", parse_weights),
                              ("group", "group_gains", parse_group_gains)):
        try:
            setattr(args, attr, parse(getattr(args, flag.replace("-", "_"))))
        except ValueError as e:
            p.error(f"--{flag}: {e}")


def _check(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse out-of-range arguments (``p.error``); parse the seeds, budgets, weights."""
    for name in ("timesteps", "n_robots", "eval_seeds", "curve_points", "n_worlds",
                 "n_processes", "n_steps", "batch_size", "n_epochs"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    try:
        args.seed_list = parse_seeds(args.seeds)
    except ValueError as e:
        p.error(str(e))
    try:
        budgets = sorted({int(b) for b in args.eval_at.split(",") if b.strip()})
    except ValueError:
        p.error(f"--eval-at: {args.eval_at!r} is not a comma list of integers")
    if any(b < 1 or b >= args.timesteps for b in budgets):
        p.error(f"--eval-at budgets must lie in [1, --timesteps), got {budgets}")
    args.budgets = budgets
    _parse_repeated(p, args)
    if args.tag and not args.tag.replace("-", "").replace("_", "").isalnum():
        p.error(f"--tag must be letters, digits, '-' or '_', got {args.tag!r}")
    if args.gamma is not None and not (0.0 < args.gamma <= 1.0):
        p.error(f"--gamma must lie in (0, 1], got {args.gamma}")
    if not (math.isfinite(args.residual_scale) and args.residual_scale > 0):
        p.error(f"--residual-scale must be > 0, got {args.residual_scale}")


class EpisodeLog(BaseCallback):
    """Records every training episode as it ends: the agent-step count, the mean return
    of the world's slots (VecMonitor's, before reward normalisation) and the world's
    episode metrics; and, at the first rollout start at or past each of ``budgets``
    agent-steps (or at the end of training), the current policy's held-out episodes
    (``evaluate_now(model)``, inside ``rng_preserved``).

    At a rollout start the policy has had every update of the agent-steps counted so
    far, so the policy evaluated at ``b`` is the final policy of a run of ``b``
    agent-steps (SB3 trains after each rollout until ``total_timesteps`` is reached; the
    PPO settings here have no schedule that depends on the total)."""

    def __init__(self, budgets: Sequence[int] = (),
                 evaluate_now: Callable[[Any], list[dict[str, Any]]] | None = None) -> None:
        super().__init__()
        self.episodes: list[dict[str, float]] = []
        self._per_world = 1
        self._budgets = sorted(budgets)
        self._evaluate_now = evaluate_now
        self.evals: dict[int, list[dict[str, Any]]] = {}

    def _on_training_start(self) -> None:
        env = self.training_env
        while hasattr(env, "venv"):
            env = env.venv
        self._per_world = int(env.agents_per_world)

    def _evaluate_due(self, final: bool) -> None:
        while self._budgets and (final or self.num_timesteps >= self._budgets[0]):
            with rng_preserved(self.model):
                self.evals[self._budgets.pop(0)] = self._evaluate_now(self.model)

    def _on_rollout_start(self) -> None:
        self._evaluate_due(final=False)

    def _on_training_end(self) -> None:
        self._evaluate_due(final=True)

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        if not dones.any():
            return True
        infos = self.locals["infos"]
        a = self._per_world
        for w in np.unique(np.flatnonzero(dones) // a).tolist():
            slots = infos[w * a:(w + 1) * a]
            metrics = slots[0]["episode_metrics"]
            self.episodes.append({
                "t": int(self.num_timesteps),
                "reward_per_agent": float(np.mean([s["episode"]["r"] for s in slots])),
                **{k: _num(metrics.get(k)) for k, _ in CURVE_KEYS[1:]},
            })
        return True


def _num(value: Any) -> float:
    return math.nan if value is None else float(value)


def curve(episodes: list[dict[str, float]], total: int, points: int) -> dict[str, Any]:
    """Means of the training episodes in ``points`` equal bins of agent-steps.

    Returns ``{"t": bin centres, key: per-bin means}`` (NaN in a bin without episodes).
    """
    edges = np.linspace(0, total, points + 1)
    t = np.array([e["t"] for e in episodes], dtype=np.float64)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, points - 1)
    out: dict[str, Any] = {"t": ((edges[:-1] + edges[1:]) / 2).tolist()}
    for key, _ in CURVE_KEYS:
        v = np.array([e[key] for e in episodes], dtype=np.float64)
        out[key] = [float(np.nanmean(v[idx == b])) if np.isfinite(v[idx == b]).any()
                    else math.nan for b in range(points)]
    return out


def episode_mean(records: list[dict[str, Any]], key: str) -> float:
    """Mean of ``key`` over episode records, ignoring undefined (None or NaN) values."""
    v = [float(r[key]) for r in records if r.get(key) is not None]
    v = [x for x in v if math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


def over_seeds(values: Sequence[float]) -> dict[str, Any]:
    """IQM, its 95 % bootstrap interval, mean, min and max of per-seed values."""
    x = [v for v in values if math.isfinite(v)]
    if not x:
        return {"n": 0, "iqm": math.nan, "iqm_ci": [math.nan, math.nan], "mean": math.nan,
                "min": math.nan, "max": math.nan}
    return {"n": len(x), "iqm": iqm(x), "iqm_ci": list(bootstrap_ci(x, "iqm")),
            "mean": float(np.mean(x)), "min": min(x), "max": max(x)}


def over_episodes(records: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Mean and its 95 % bootstrap interval over episodes."""
    x = [float(r[key]) for r in records if r.get(key) is not None]
    x = [v for v in x if math.isfinite(v)]
    if not x:
        return {"n": 0, "mean": math.nan, "mean_ci": [math.nan, math.nan]}
    return {"n": len(x), "mean": float(np.mean(x)), "mean_ci": list(bootstrap_ci(x, "mean"))}


def verdict(interval: Sequence[float], value: float, higher_is_better: bool) -> str:
    """``"better"`` / ``"worse"`` when the whole interval lies on one side of ``value``,
    else ``"not resolved"``."""
    lo, hi = interval
    if not (math.isfinite(lo) and math.isfinite(hi) and math.isfinite(value)):
        return "not resolved"
    if lo > value:
        return "better" if higher_is_better else "worse"
    if hi < value:
        return "worse" if higher_is_better else "better"
    return "not resolved"


def curve_band(runs: list[dict[str, Any]], key: str) -> dict[str, list[float]]:
    """Per bin over seeds: the mean and the 95 % bootstrap interval of the mean."""
    rows = np.array([r["curve"][key] for r in runs], dtype=np.float64)
    mean, lo, hi = [], [], []
    for col in rows.T:
        x = col[np.isfinite(col)]
        mean.append(float(x.mean()) if x.size else math.nan)
        a, b = bootstrap_ci(x, "mean") if x.size >= 2 else (math.nan, math.nan)
        lo.append(a)
        hi.append(b)
    return {"mean": mean, "lo": lo, "hi": hi}


def scripted_policies(control: str, scenario: str, env_kwargs: dict[str, Any],
                      orca: bool) -> list[tuple[str, Any]]:
    """The scripted controllers evaluated next to PPO (bound to the scenario; the reward
    weights are the env's, not theirs)."""
    world = {k: v for k, v in env_kwargs.items() if k != "reward_weights"}
    if control == "groups":
        return [("hierarchical (eq. 5-7)", scripted.HierarchicalPolicy(scenario, **world)),
                ("straight groups", scripted.StraightGroupPolicy(scenario, **world))]
    out: list[tuple[str, Any]] = [
        ("hierarchical (eq. 4)", scripted.HierarchicalPolicy(scenario, **world)),
        ("local repulsion", scripted.LocalRepulsionPolicy(scenario, **world))]
    if orca:
        try:
            from baselines.orca import ORCAPolicy
            out.append(("ORCA", ORCAPolicy.for_env(parallel_env(scenario, control,
                                                                **env_kwargs))))
        except ImportError as e:
            print(f"ORCA skipped: {e}")
    return out


def machine() -> dict[str, Any]:
    """The machine, the versions and the commit the sweep ran on."""
    import pymunk
    import scipy
    import stable_baselines3
    import torch

    import swarm_envs

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f
                       if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return {"platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0], "numpy": np.__version__,
            "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "stable_baselines3": stable_baselines3.__version__, "pymunk": pymunk.version,
            "scipy": scipy.__version__, "swarm_envs": swarm_envs.__version__,
            "commit": commit}


def ppo_overrides(args: argparse.Namespace) -> dict[str, float]:
    """The PPO settings given on the command line."""
    return {k: getattr(args, k) for k in ("n_steps", "batch_size", "n_epochs", "gamma")
            if getattr(args, k, None) is not None}


def residual_spec(args: argparse.Namespace) -> ResidualSpec | None:
    """The residual policy of the command line, or None for plain PPO."""
    return ResidualSpec(scale=args.residual_scale) if args.residual else None


def policy_kwargs(args: argparse.Namespace) -> dict[str, Any] | None:
    """SB3 ``policy_kwargs`` of the command line (None: ``train_ppo``'s defaults)."""
    if args.log_std_init is None:
        return None
    return {"net_arch": [64, 64], "log_std_init": args.log_std_init}


def stem(args: argparse.Namespace) -> str:
    """``<scenario>_<control>[_residual]``: the name of the sweep's files."""
    return (f"{args.scenario}_{args.control}" + ("_residual" if args.residual else "")
            + (f"_{args.tag}" if args.tag else ""))


def train_one(args: argparse.Namespace, seed: int, env_kwargs: dict[str, Any],
              eval_seeds: list[int]) -> dict[str, Any]:
    """Train one seed, save its checkpoint, evaluate it on the held-out seeds."""
    def evaluate_now(model: Any) -> list[dict[str, Any]]:
        return evaluate(SB3Policy(model), args.scenario, args.control, eval_seeds,
                        **env_kwargs)

    log = EpisodeLog(args.budgets, evaluate_now)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    model = train_ppo(args.scenario, args.control, total_timesteps=args.timesteps, seed=seed,
                      n_worlds=args.n_worlds, ppo_kwargs=ppo_overrides(args), callback=log,
                      n_processes=args.n_processes, residual=residual_spec(args),
                      policy_kwargs=policy_kwargs(args), **env_kwargs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    cpu += worker_cpu_seconds(model)
    steps = int(model.num_timesteps)
    path = save(model, args.checkpoints / f"ppo_{stem(args)}_n{args.n_robots}_s{seed}.zip")
    t1 = time.perf_counter()
    records = evaluate(SB3Policy(model), args.scenario, args.control, eval_seeds, **env_kwargs)
    run = {"seed": seed, "agent_steps": steps, "train_seconds": wall, "train_cpu_seconds": cpu,
           "agent_steps_per_second": steps / wall, "agent_steps_per_cpu_second": steps / cpu,
           "load_before": load0, "load_after": os.getloadavg()[0],
           "eval_seconds": time.perf_counter() - t1, "checkpoint": str(path),
           "n_training_episodes": len(log.episodes),
           "curve": curve(log.episodes, args.timesteps, args.curve_points),
           "budget_episodes": {str(b): recs for b, recs in log.evals.items()},
           "episodes": records}
    print(f"seed {seed}: {steps} agent-steps in {wall:.0f} s ({steps / wall:.0f}/s wall, "
          f"{steps / cpu:.0f}/CPU-s, load {load0:.1f}-{run['load_after']:.1f}); held-out "
          + ", ".join(f"{k} {episode_mean(records, k):.2f}" for k, _, _ in METRICS[:2]))
    return run


def summarise(runs: list[dict[str, Any]],
              baselines: dict[str, list[dict[str, Any]]],
              budget: int | None = None) -> dict[str, Any]:
    """Per metric: PPO over training seeds, each scripted controller over episodes, and
    the verdict of PPO's IQM interval against each scripted mean; PPO's final policies,
    or those evaluated at ``budget`` agent-steps (``--eval-at``)."""
    out: dict[str, Any] = {}
    records = [r["episodes"] if budget is None else r["budget_episodes"][str(budget)]
               for r in runs]
    for key, _, higher in METRICS:
        ppo = over_seeds([episode_mean(recs, key) for recs in records])
        scripted_stats = {name: over_episodes(recs, key) for name, recs in baselines.items()}
        out[key] = {"ppo": ppo, "scripted": scripted_stats,
                    "verdict": {name: verdict(ppo["iqm_ci"], s["mean"], higher)
                                for name, s in scripted_stats.items()}}
    return out


def table(summary: dict[str, Any]) -> str:
    """A markdown table: PPO's IQM [95 % CI] over seeds, the scripted means [95 % CI]."""
    names = list(next(iter(summary.values()))["scripted"])
    lines = ["| metric | PPO IQM [95 % CI] | " + " | ".join(names) + " |",
             "|---" * (len(names) + 2) + "|"]
    for key, label, _ in METRICS:
        s = summary[key]
        p = s["ppo"]
        cells = [f"{p['iqm']:.2f} [{p['iqm_ci'][0]:.2f}, {p['iqm_ci'][1]:.2f}]"]
        for name in names:
            b = s["scripted"][name]
            cells.append(f"{b['mean']:.2f} [{b['mean_ci'][0]:.2f}, {b['mean_ci'][1]:.2f}] "
                         f"({s['verdict'][name]})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _label(result: dict[str, Any]) -> str:
    return "residual PPO" if result["args"].get("residual") else "PPO"


def _budget(b: int) -> str:
    return f"{b / 1e6:g}M" if b >= 1_000_000 else f"{b / 1e3:g}k"


def _cell(stats: dict[str, Any], centre: str, ci: str) -> str:
    lo, hi = stats[ci]
    return f"{stats[centre]:.2f} [{lo:.2f}, {hi:.2f}]"


def compare_table(results: Sequence[dict[str, Any]]) -> str:
    """A markdown table of several sweeps of one task on the same held-out seeds: a row
    per (sweep, evaluated budget) with PPO's IQM [95 % CI] over training seeds, marked
    ▲ / ▼ when the whole interval lies above / below the first scripted controller's
    mean; then a row per scripted controller, its mean [95 % CI] over the episodes."""
    seeds = {tuple(r["eval_seeds"]) for r in results}
    if len(seeds) != 1:
        raise ValueError(f"the sweeps were evaluated on different held-out seeds: {seeds}")
    tasks = {(r["args"]["scenario"], r["args"]["control"], r["args"]["n_robots"],
              r["args"].get("n_groups"), json.dumps(r["args"].get("reward_weights"),
                                                    sort_keys=True)) for r in results}
    if len(tasks) != 1:
        raise ValueError(f"the sweeps are of different tasks: {sorted(tasks, key=str)}")
    lines = ["| policy | agent-steps | seeds | " + " | ".join(m[1] for m in METRICS) + " |",
             "|---" * (len(METRICS) + 3) + "|"]
    first = results[0]["summary"]
    names = list(first[METRICS[0][0]]["scripted"])
    mark = {"better": " ▲", "worse": " ▼", "not resolved": ""}
    for r in results:
        budgets = {int(b): s for b, s in r.get("budget_summaries", {}).items()}
        budgets[int(r["args"]["timesteps"])] = r["summary"]
        for b in sorted(budgets):
            cells = []
            for key, _, _ in METRICS:
                p = budgets[b][key]["ppo"]
                v = verdict(p["iqm_ci"], first[key]["scripted"][names[0]]["mean"], True)
                cells.append(_cell(p, "iqm", "iqm_ci") + mark[v])
            lines.append(f"| {_label(r)} | {_budget(b)} | {len(r['runs'])} | "
                         + " | ".join(cells) + " |")
    for name in names:
        cells = [_cell(first[key]["scripted"][name], "mean", "mean_ci") for key, _, _ in METRICS]
        lines.append(f"| {name} | | | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: Path) -> Path:
    """Learning curves (mean and 95 % band over seeds) with the scripted means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    runs = result["runs"]
    t = np.asarray(runs[0]["curve"]["t"])
    fig, axes = plt.subplots(1, len(CURVE_KEYS), figsize=(4.2 * len(CURVE_KEYS), 3.4))
    for ax, (key, label) in zip(axes, CURVE_KEYS, strict=True):
        band = {k: np.asarray(v, dtype=np.float64) for k, v in result["curves"][key].items()}
        # markers: a bin between empty ones (no episode ended there) has no line
        ax.plot(t, band["mean"], color="C0", marker="o", ms=3,
                label=f"{_label(result)} (mean of {len(runs)} seeds)")
        ax.fill_between(t, band["lo"], band["hi"], color="C0", alpha=0.25,
                        label="95 % bootstrap band")
        for i, (name, recs) in enumerate(result["scripted"].items(), start=1):
            v = episode_mean(recs, key)
            if math.isfinite(v):
                ax.axhline(v, color=f"C{i}", ls="--", lw=1, label=f"{name} (held-out)")
        ax.set_xlabel("agent-steps")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e3:g}k"))
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    a = result["args"]
    weights = a.get("reward_weights")
    reward = ("" if not weights else
              "; reward weights " + ", ".join(f"{k} {v:g}" for k, v in weights.items()))
    fig.suptitle(f"{_label(result)} on {a['scenario']}, {a['control']} track, "
                 f"{a['n_robots']} robots: training episodes{reward}", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train every seed, evaluate, summarise, write the JSON and the plot."""
    args = parse_args(argv)
    if args.compare is not None:
        results = [json.loads(path.read_text()) for path in args.compare]
        print(compare_table(results))
        return {"compare": [str(p) for p in args.compare]}
    if args.replot is not None:
        result = json.loads(args.replot.read_text())
        a = result["args"]
        name = (f"{a['scenario']}_{a['control']}" + ("_residual" if a.get("residual") else "")
                + (f"_{a['tag']}" if a.get("tag") else ""))
        png = plot(result, args.replot.parent / f"curves_{name}.png")
        print(f"curves: {png}")
        return result
    env_kwargs: dict[str, Any] = {"n_robots": args.n_robots}
    if args.n_groups is not None:
        env_kwargs["n_groups"] = args.n_groups
    if args.max_cycles is not None:
        env_kwargs["max_cycles"] = args.max_cycles
    if args.reward_weights is not None:
        env_kwargs["reward_weights"] = args.reward_weights
    if args.group_gains is not None:
        env_kwargs["group"] = args.group_gains
    args.n_worlds = args.n_worlds or PPO_DEFAULTS[args.control]["n_worlds"]
    eval_seeds = list(range(args.eval_seed_start, args.eval_seed_start + args.eval_seeds))
    print(f"{'residual ' if args.residual else ''}PPO sweep on {args.scenario} "
          f"({args.control}, {env_kwargs}): seeds "
          f"{args.seed_list}, {args.timesteps} agent-steps each, {args.n_worlds} worlds; "
          f"held-out seeds {eval_seeds[0]}..{eval_seeds[-1]}")
    t0 = time.perf_counter()
    baselines = {name: evaluate(policy, args.scenario, args.control, eval_seeds, **env_kwargs)
                 for name, policy in scripted_policies(args.control, args.scenario,
                                                       env_kwargs, not args.no_orca)}
    print(f"scripted controllers evaluated in {time.perf_counter() - t0:.0f} s")
    runs = [train_one(args, seed, env_kwargs, eval_seeds) for seed in args.seed_list]
    result = {
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "ppo_settings": {**PPO_DEFAULTS[args.control], **ppo_overrides(args),
                         "n_worlds": args.n_worlds, "n_processes": args.n_processes,
                         "policy_kwargs": policy_kwargs(args) or (
                             RESIDUAL_POLICY_KWARGS if args.residual
                             else {"net_arch": [64, 64]}),
                         "residual": None if not args.residual
                         else residual_spec(args).to_dict()},
        "machine": machine(), "eval_seeds": eval_seeds, "runs": runs, "scripted": baselines,
        "curves": {key: curve_band(runs, key) for key, _ in CURVE_KEYS},
        "summary": summarise(runs, baselines),
        "budget_summaries": {str(b): summarise(runs, baselines, b) for b in args.budgets},
    }
    for b in args.budgets:
        print(f"\nafter {b} agent-steps:\n" + table(result["budget_summaries"][str(b)]))
    print(f"\nafter {args.timesteps} agent-steps:\n" + table(result["summary"]))
    name = stem(args)
    args.out.mkdir(parents=True, exist_ok=True)
    json_path = args.out / f"sweep_{name}.json"
    json_path.write_text(json.dumps(json_safe(result), indent=1) + "\n")
    png = plot(result, args.out / f"curves_{name}.png")
    print(f"\nruns: {json_path}\ncurves: {png}")
    return result


if __name__ == "__main__":
    main()
