"""Frames per second of BenchMARL MAPPO runs: the swarm task batched (one
``SwarmTorchRLEnv`` of ``num_envs`` worlds), the same task with one PettingZoo env per
world (BenchMARL's ``SerialEnv`` of ``num_envs`` of them), and BenchMARL's VMAS
``navigation`` task (its yaml defaults: 3 agents, 100 steps), at the same ``num_envs``.

    python examples/integrations/benchmarl_fps.py --n-envs 32 --iterations 3

Each run collects ``--iterations`` batches of ``n_envs x 100`` frames (one frame is one
step of one world; every episode lasts 100 steps) and trains MAPPO on each (2 minibatch
iterations of 400 frames); evaluation and loggers off, CPU, one torch thread. Prints, per
task, the frames and the frames per second of the whole run by wall time and by CPU time
(the steadier figure on a shared machine), and of its collection alone by wall time
(BenchMARL's ``timers/collection_time``, policy forward passes included).
"""

from __future__ import annotations

import argparse
import warnings

import torch
from benchmarl.environments import VmasTask
from benchmarl_mappo import make_experiment, run

from swarm_envs.integrations.benchmarl import swarm_task


def main(n_envs: int = 32, iterations: int = 3, n_robots: int = 20,
         tasks: tuple[str, ...] = ("batched", "pettingzoo", "vmas")) -> dict[str, dict]:
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    builders = {
        "batched": lambda: swarm_task("headon", "groups", n_robots=n_robots, max_cycles=100),
        "pettingzoo": lambda: swarm_task("headon", "groups", batched=False,
                                         n_robots=n_robots, max_cycles=100),
        "vmas": VmasTask.NAVIGATION.get_from_yaml,
    }
    batch = n_envs * 100
    out = {}
    for name in tasks:
        result = run(make_experiment(builders[name](), batch * iterations, batch, n_envs))
        out[name] = result
        frames = result["frames"]
        print(f"{name:10s} n_envs={n_envs:3d} {frames:7.0f} frames "
              f"{frames / result['seconds']:7.0f} fps (run, wall) "
              f"{frames / result['cpu_seconds']:7.0f} fps (run, CPU) "
              f"{frames / result['collection_seconds']:7.0f} fps (collection, wall)",
              flush=True)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--n-robots", type=int, default=20)
    parser.add_argument("--tasks", nargs="+", default=["batched", "pettingzoo", "vmas"])
    args = parser.parse_args()
    main(args.n_envs, args.iterations, args.n_robots, tuple(args.tasks))
