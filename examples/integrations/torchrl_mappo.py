"""TorchRL multi-agent PPO (TorchRL's MAPPO tutorial, shortened) on a swarm task through
TorchRL's ``PettingZooWrapper``, with ``FlatInfoWrapper`` making the infos tensors.

    python examples/integrations/torchrl_mappo.py --frames 1200

One shared policy and a centralised critic over the ``group`` agents (``control="groups"``);
prints the frames (world steps) trained and the mean reward of the last batch.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from swarm_envs.integrations import flat_parallel_env

GROUP = "group"  # TorchRL groups agents by name prefix: group_0, group_1 -> "group"


def make_env(seed: int) -> PettingZooWrapper:
    return PettingZooWrapper(flat_parallel_env("headon", "groups", n_robots=10, max_cycles=100),
                             use_mask=False, categorical_actions=False, seed=seed)


def make_modules(env: PettingZooWrapper) -> tuple[ProbabilisticActor, TensorDictModule]:
    n_agents = len(env.group_map[GROUP])
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    action_spec = env.full_action_spec[GROUP, "action"]
    mlp = dict(n_agents=n_agents, share_params=True, depth=2, num_cells=64,
               activation_class=nn.Tanh)
    actor_net = nn.Sequential(
        MultiAgentMLP(obs_dim, 2 * action_spec.shape[-1], centralised=False, **mlp),
        NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")],
                         out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        spec=action_spec, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)
    critic = TensorDictModule(MultiAgentMLP(obs_dim, 1, centralised=True, **mlp),
                              in_keys=[(GROUP, "observation")],
                              out_keys=[(GROUP, "state_value")])
    return actor, critic


def main(frames: int = 1200, frames_per_batch: int = 400, seed: int = 0) -> dict[str, float]:
    torch.manual_seed(seed)
    env = make_env(seed)
    actor, critic = make_modules(env)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, entropy_coeff=1e-3)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"),
                  terminated=(GROUP, "terminated"), sample_log_prob=(GROUP, "action_log_prob"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=frames)
    start, reward = time.perf_counter(), float("nan")
    for batch in collector:
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        for _ in range(2):  # epochs over the whole batch
            parts = loss(batch)
            total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
            optim.zero_grad()
            total.backward()
            optim.step()
        collector.update_policy_weights_()
        reward = batch["next", GROUP, "reward"].mean().item()
    collector.shutdown()
    return {"frames": float(frames), "seconds": time.perf_counter() - start,
            "last_mean_reward": reward}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1200)
    print(main(parser.parse_args().frames))
