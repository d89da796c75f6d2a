"""Frames per second of TorchRL rollouts: ``SwarmTorchRLEnv`` (B worlds in one batched
step) next to TorchRL's ``PettingZooWrapper`` on one world and TorchRL's ``VmasEnv`` (the
VMAS recipe TorchRL and BenchMARL ship) with the same number of worlds.

    python examples/integrations/torchrl_batched_fps.py --worlds 32 --steps 100

A frame is one step of one world; random actions (``env.rand_step``), no learning.
Prints one line per env: frames, seconds, frames per second.
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from swarm_envs.integrations import flat_parallel_env
from swarm_envs.integrations.torchrl import SwarmTorchRLEnv


def frames_per_second(env: EnvBase, steps: int) -> tuple[float, float]:
    env.rollout(2, break_when_any_done=False)  # warm-up
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    seconds = time.perf_counter() - start
    frames = steps * (env.batch_size.numel() or 1)
    return frames, seconds


def main(worlds: int = 32, steps: int = 100, n_robots: int = 20, vmas: bool = True
         ) -> dict[str, float]:
    torch.set_num_threads(1)
    envs: dict[str, EnvBase] = {
        f"SwarmTorchRLEnv B={worlds}": SwarmTorchRLEnv(
            "headon", "groups", n_worlds=worlds, seed=0, n_robots=n_robots),
        "PettingZooWrapper B=1": PettingZooWrapper(
            flat_parallel_env("headon", "groups", n_robots=n_robots), use_mask=False,
            categorical_actions=False, seed=0),
    }
    if vmas:
        from torchrl.envs.libs.vmas import VmasEnv
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            envs[f"VmasEnv navigation B={worlds}"] = VmasEnv(
                "navigation", num_envs=worlds, n_agents=4, continuous_actions=True, seed=0)
    out = {}
    for name, env in envs.items():
        frames, seconds = frames_per_second(env, steps)
        out[name] = frames / seconds
        print(f"{name:32s} {frames:7d} frames {seconds:7.2f} s {frames / seconds:9.0f} fps")
        env.close()
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=32)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--n-robots", type=int, default=20)
    args = parser.parse_args()
    main(args.worlds, args.steps, args.n_robots)
