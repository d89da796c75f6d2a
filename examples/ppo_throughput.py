"""PPO training throughput under several settings, side by side in one process.

Each setting trains ``baselines.sb3.train_ppo`` (headon, 20 robots by default) for the
same number of agent-steps and reports agent-steps per second of wall time and per
CPU-second of this process, the split between collecting rollouts (simulation and policy
forward) and learning (PPO's epochs), and the load average around the run: the machine
may be shared, and the CPU-second figure is what the run would reach alone on one core.

    python examples/ppo_throughput.py --control groups --timesteps 131072
    python examples/ppo_throughput.py --control groups --settings default,w256

Settings (``SETTINGS``; ``default`` is ``PPO_DEFAULTS``): ``small_batch`` (8 worlds,
256-sample minibatches and 10 epochs), ``w128`` / ``w256`` (more worlds, shorter
rollouts of the same size), ``threads2`` (the default with two torch threads), ``procs2``
(the default with its worlds split over two worker processes, ``n_processes=2``: the
rollouts use two cores, the CPU figures count the workers' CPU too).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from baselines.sb3 import PPO_DEFAULTS, train_ppo, worker_cpu_seconds

#: Named settings: (n_worlds or None for the default, ppo_kwargs, torch threads, worker
#: processes of the worlds), per control; the rollout size of the ``w*`` settings equals
#: the default's.
SETTINGS: dict[str, dict[str, tuple[int | None, dict[str, Any], int, int]]] = {
    "groups": {
        "small_batch": (8, {"n_steps": 256, "batch_size": 256, "n_epochs": 10}, 1, 1),
        "default": (None, {}, 1, 1),
        "w128": (128, {"n_steps": 64}, 1, 1),
        "w256": (256, {"n_steps": 32}, 1, 1),
        "threads2": (None, {}, 2, 1),
        "procs2": (None, {}, 1, 2),
    },
    "robots": {
        "small_batch": (2, {"n_steps": 128, "batch_size": 512, "n_epochs": 5}, 1, 1),
        "default": (None, {}, 1, 1),
        "w64": (64, {"n_steps": 32}, 1, 1),
        "threads2": (None, {}, 2, 1),
        "procs2": (None, {}, 1, 2),
    },
}


class PhaseTimer(BaseCallback):
    """Wall and CPU seconds spent collecting rollouts and learning."""

    def __init__(self) -> None:
        super().__init__()
        self.rollout = [0.0, 0.0]
        self.learn = [0.0, 0.0]
        self._mark: tuple[float, float] | None = None

    def _since_mark(self, into: list[float]) -> None:
        if self._mark is not None:
            into[0] += time.perf_counter() - self._mark[0]
            into[1] += time.process_time() - self._mark[1]
        self._mark = (time.perf_counter(), time.process_time())

    def _on_rollout_start(self) -> None:
        self._since_mark(self.learn)

    def _on_rollout_end(self) -> None:
        self._since_mark(self.rollout)

    def _on_training_end(self) -> None:
        self._since_mark(self.learn)

    def _on_step(self) -> bool:
        return True


def measure(control: str, name: str, timesteps: int, scenario: str = "headon",
            seed: int = 0, **env_kwargs: Any) -> dict[str, Any]:
    """Train one setting of ``SETTINGS[control]``; its throughput figures."""
    n_worlds, ppo_kwargs, threads, processes = SETTINGS[control][name]
    timer = PhaseTimer()
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    model = train_ppo(scenario, control, total_timesteps=timesteps, seed=seed,
                      n_worlds=n_worlds, ppo_kwargs=ppo_kwargs, callback=timer,
                      torch_threads=threads, n_processes=processes, **env_kwargs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # the workers were forked for this run: their CPU time is all this run's
    workers = worker_cpu_seconds(model)
    cpu += workers
    model.get_env().close()
    steps = int(model.num_timesteps)
    settings = {**PPO_DEFAULTS[control], **ppo_kwargs,
                "n_worlds": n_worlds or PPO_DEFAULTS[control]["n_worlds"]}
    return {"setting": name, "n_worlds": settings["n_worlds"], "n_steps": settings["n_steps"],
            "batch_size": settings["batch_size"], "n_epochs": settings["n_epochs"],
            "threads": threads, "processes": processes, "agent_steps": steps,
            "wall": wall, "cpu": cpu, "worker_cpu": workers,
            "per_s": steps / wall, "per_cpu_s": steps / cpu,
            "rollout_cpu": timer.rollout[1] + workers, "learn_cpu": timer.learn[1],
            "load": (load0, os.getloadavg()[0])}


def row(r: dict[str, Any]) -> str:
    """One markdown row of a measurement."""
    return (f"| {r['setting']} | {r['n_worlds']} | {r['n_steps']} | {r['batch_size']} | "
            f"{r['n_epochs']} | {r['threads']} | {r['processes']} | {r['wall']:.1f} | "
            f"{r['per_s']:,.0f} | "
            f"{r['per_cpu_s']:,.0f} | {r['rollout_cpu']:.1f} / {r['learn_cpu']:.1f} | "
            f"{r['load'][0]:.1f}-{r['load'][1]:.1f} |")


HEADER = ("| setting | worlds | n_steps | batch | epochs | threads | processes | wall s | "
          "agent-steps/s | per CPU-s | CPU s rollout / learn | load |\n" + "|---" * 12 + "|")


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Measure the settings named on the command line one after another."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--control", default="groups", choices=tuple(SETTINGS))
    p.add_argument("--settings", default=None,
                   help="comma-separated names of SETTINGS[control] (default: all)")
    p.add_argument("--timesteps", type=int, default=131_072)
    p.add_argument("--n-robots", type=int, default=20)
    args = p.parse_args(argv)
    names = args.settings.split(",") if args.settings else list(SETTINGS[args.control])
    unknown = [n for n in names if n not in SETTINGS[args.control]]
    if unknown:
        p.error(f"unknown settings {unknown}; valid: {', '.join(SETTINGS[args.control])}")
    print(f"PPO throughput, headon {args.control}, {args.n_robots} robots, "
          f"{args.timesteps} agent-steps per setting, {os.cpu_count()} CPUs\n\n{HEADER}")
    results = []
    for name in names:
        results.append(measure(args.control, name, args.timesteps, n_robots=args.n_robots))
        print(row(results[-1]), flush=True)
    return results


if __name__ == "__main__":
    main()
