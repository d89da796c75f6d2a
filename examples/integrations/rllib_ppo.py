"""RLlib PPO (new API stack) on a swarm task with both agent kinds acting: one policy for
the robots and one for the groups (their observation sizes differ, 91 and 38 floats),
through RLlib's ``ParallelPettingZooEnv``.

    python examples/integrations/rllib_ppo.py --iterations 2

Each iteration samples ``train_batch_size_per_learner`` env steps in this process
(``num_env_runners=0``) and runs two epochs of PPO; prints the env steps sampled.
"""

from __future__ import annotations

import argparse
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import swarm_envs


def policy_of(agent_id: str, *args: object, **kwargs: object) -> str:
    return "robot" if agent_id.startswith("robot_") else "group"


def make_env(config: dict) -> ParallelPettingZooEnv:
    return ParallelPettingZooEnv(swarm_envs.parallel_env(
        "headon", "both", n_robots=config.get("n_robots", 10), max_cycles=100))


def main(iterations: int = 2, batch: int = 400, n_robots: int = 10, seed: int = 0
         ) -> dict[str, float]:
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False,
             ignore_reinit_error=True)
    register_env("swarm_headon_both", make_env)
    config = (
        PPOConfig()
        .environment("swarm_headon_both", env_config={"n_robots": n_robots})
        .env_runners(num_env_runners=0)
        .multi_agent(policies={"robot", "group"}, policy_mapping_fn=policy_of)
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={"robot": RLModuleSpec(), "group": RLModuleSpec()}))
        .training(train_batch_size_per_learner=batch, minibatch_size=batch // 4,
                  num_epochs=2)
        .debugging(seed=seed)
    )
    algo = config.build_algo()
    start = time.perf_counter()
    for _ in range(iterations):
        result = algo.train()
    seconds = time.perf_counter() - start
    steps = float(result["env_runners"]["num_env_steps_sampled_lifetime"])
    algo.stop()
    ray.shutdown()
    return {"env_steps": steps, "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=2)
    print(main(parser.parse_args().iterations))
