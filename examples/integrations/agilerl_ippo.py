"""AgileRL IPPO on a swarm task through AgileRL's ``AsyncPettingZooVecEnv`` and its
multi-agent on-policy training loop (a population of one, no evolution).

    python examples/integrations/agilerl_ippo.py --steps 800

AgileRL shares one network between agents whose ids share a prefix (``group_0``,
``group_1``); ``--steps`` counts env steps summed over the vector env's worlds.
"""

from __future__ import annotations

import argparse
import time

import torch
from agilerl.algorithms import IPPO
from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

import swarm_envs


def make_env() -> swarm_envs.SwarmEnv:
    return swarm_envs.parallel_env("headon", "groups", n_robots=10, max_cycles=100)


def main(steps: int = 800, learn_step: int = 200, seed: int = 0) -> dict[str, float]:
    torch.manual_seed(seed)
    env = AsyncPettingZooVecEnv([make_env, make_env])
    env.reset(seed=seed)
    agents = env.possible_agents
    agent = IPPO(observation_spaces=[env.single_observation_space(a) for a in agents],
                 action_spaces=[env.single_action_space(a) for a in agents],
                 agent_ids=agents, batch_size=100, learn_step=learn_step, update_epochs=2,
                 net_config={"encoder_config": {"hidden_size": [64, 64]}})
    start = time.perf_counter()
    pop, _ = train_multi_agent_on_policy(
        env, "swarm_envs/headon-v1", "IPPO", [agent], max_steps=steps, evo_steps=steps,
        eval_loop=1, verbose=False)
    seconds = time.perf_counter() - start
    env.close()
    return {"env_steps": float(pop[0].steps), "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=800)
    print(main(parser.parse_args().steps))
