"""skrl IPPO on a swarm task through skrl's PettingZoo wrapper (``wrap_env``), one
policy and one value network shared by the group agents (``control="groups"``).

    python examples/integrations/skrl_ippo.py --timesteps 400

Each timestep is one step of the world; prints the timesteps trained and the wall time.
"""

from __future__ import annotations

import argparse
import time

import torch
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.multi_agents.torch.ippo import IPPO, IPPO_CFG
from skrl.trainers.torch import SequentialTrainer
from skrl.utils.model_instantiators.torch import deterministic_model, gaussian_model

import swarm_envs

NET = [{"name": "net", "input": "OBSERVATIONS", "layers": [64, 64], "activations": "tanh"}]


def main(timesteps: int = 400, rollouts: int = 100, seed: int = 0) -> dict[str, float]:
    torch.manual_seed(seed)
    env = wrap_env(swarm_envs.parallel_env("headon", "groups", n_robots=10, max_cycles=100),
                   wrapper="pettingzoo")
    agent0 = env.possible_agents[0]
    spaces = {"observation_space": env.observation_spaces[agent0],
              "action_space": env.action_spaces[agent0], "device": env.device}
    # the same two networks for every agent: parameter sharing
    policy = gaussian_model(**spaces, clip_actions=True, network=NET, output="ACTIONS")
    value = deterministic_model(**spaces, network=NET, output="ONE")
    models = {uid: {"policy": policy, "value": value} for uid in env.possible_agents}
    memories = {uid: RandomMemory(memory_size=rollouts, device=env.device)
                for uid in env.possible_agents}
    # skrl 2.1.1 reads an empty dict as a per-agent table missing every agent: the
    # *_kwargs fields (default {}) are given one empty dict per agent
    per_agent = {f"{k}_kwargs": {uid: {} for uid in env.possible_agents} for k in
                 ("learning_rate_scheduler", "observation_preprocessor",
                  "state_preprocessor", "value_preprocessor")}
    cfg = IPPO_CFG(rollouts=rollouts, learning_epochs=2, mini_batches=2,
                   time_limit_bootstrap=True, **per_agent)
    agent = IPPO(possible_agents=env.possible_agents, models=models, memories=memories,
                 observation_spaces=env.observation_spaces, state_spaces=env.state_spaces,
                 action_spaces=env.action_spaces,
                 device=env.device, cfg=cfg)
    trainer = SequentialTrainer(env=env, agents=agent,
                                cfg={"timesteps": timesteps, "headless": True,
                                     "disable_progressbar": True})
    start = time.perf_counter()
    trainer.train()
    seconds = time.perf_counter() - start
    env.close()
    return {"timesteps": float(timesteps), "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=400)
    print(main(parser.parse_args().timesteps))
