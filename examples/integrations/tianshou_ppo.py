"""Tianshou PPO on a swarm task through Tianshou's ``PettingZooEnv`` (an AEC env: one agent
acts per step), one PPO algorithm shared by the group agents (``control="groups"``).

    python examples/integrations/tianshou_ppo.py --steps 800

``--steps`` counts agent steps (Tianshou's env steps of the AEC env); prints them and the
wall time. With ``control="both"`` the spaces differ by kind: Tianshou's wrapper asserts
that they are identical, so pad them first (``supersuit.pad_observations_v0``, see
docs/integrations.md). Tianshou stores the infos in its replay buffer and stops on any NaN
there: the episode-end ``episode_metrics`` hold NaN-valued (None) entries for undefined
metrics, so ``WithoutEpisodeMetrics`` leaves them out of the infos Tianshou sees.
"""

from __future__ import annotations

import argparse
import time

import torch
from pettingzoo.utils.wrappers import BaseWrapper
from tianshou.algorithm import PPO
from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv, PettingZooEnv
from tianshou.trainer import OnPolicyTrainerParams
from tianshou.utils.net.common import Net
from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

import swarm_envs


class WithoutEpisodeMetrics(BaseWrapper):
    """The AEC env with ``episode_metrics`` left out of the infos ``last()`` returns."""

    def last(self, observe: bool = True) -> tuple:
        obs, reward, terminated, truncated, info = self.env.last(observe)
        info = {k: v for k, v in info.items() if k != "episode_metrics"}
        return obs, reward, terminated, truncated, info


def make_env() -> PettingZooEnv:
    return PettingZooEnv(WithoutEpisodeMetrics(
        swarm_envs.env("headon", "groups", n_robots=10, max_cycles=100)))


def make_ppo(env: PettingZooEnv) -> PPO:
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_dim, hidden_sizes=[64, 64], activation=torch.nn.Tanh),
        action_shape=act_dim, unbounded=True)
    critic = ContinuousCritic(
        preprocess_net=Net(state_shape=obs_dim, hidden_sizes=[64, 64], activation=torch.nn.Tanh))
    policy = ProbabilisticActorPolicy(
        actor=actor, dist_fn=lambda loc_scale: torch.distributions.Independent(
            torch.distributions.Normal(*loc_scale), 1),
        action_space=env.action_space, observation_space=env.observation_space)
    return PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4))


def main(steps: int = 800, seed: int = 0) -> dict[str, float]:
    torch.manual_seed(seed)
    env = make_env()
    ppo = make_ppo(env)
    # the same algorithm for every agent: parameter sharing
    algorithm = MultiAgentOnPolicyAlgorithm(algorithms=[ppo] * len(env.agents), env=env)
    train_envs = DummyVectorEnv([make_env, make_env])
    train_envs.seed(seed)
    collector = Collector(algorithm, train_envs, VectorReplayBuffer(steps, len(train_envs)))
    start = time.perf_counter()
    result = algorithm.run_training(OnPolicyTrainerParams(
        training_collector=collector, max_epochs=1, epoch_num_steps=steps,
        collection_step_num_env_steps=steps // 2, batch_size=100,
        update_step_num_repetitions=2, test_in_training=False, show_progress=False,
        verbose=False))
    seconds = time.perf_counter() - start
    train_envs.close()
    return {"agent_steps": float(result.train_step), "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=800)
    print(main(parser.parse_args().steps))
