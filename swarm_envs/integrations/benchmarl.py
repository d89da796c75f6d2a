"""A BenchMARL task for every ``swarm_envs`` scenario: ``swarm_task(...)`` is the one line a
BenchMARL user writes (recipe in docs/integrations.md).

    from swarm_envs.integrations.benchmarl import swarm_task
    task = swarm_task("headon", control="groups", n_robots=10, max_cycles=100)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), ...).run()

By default the task is batched, like BenchMARL's VMAS tasks: its env is one
``SwarmTorchRLEnv`` holding BenchMARL's ``num_envs`` worlds (``batch_size=[num_envs]``),
stepped by one call of the batched simulation, without a global state (MAPPO's
centralised critic reads the observations of the group's agents, as on VMAS).
``swarm_task(..., batched=False)`` builds one world per env instead,
``FlatInfoWrapper(parallel_env(...))`` under TorchRL's ``PettingZooWrapper`` with the
global ``state()``, which BenchMARL stacks ``num_envs`` times in a ``SerialEnv`` (or a
``ParallelEnv`` of processes with ``parallel_collection``).

Both have continuous actions only, one BenchMARL group per agent kind (``robot``,
``group``), the infos of ``SwarmTorchRLEnv`` / ``FlatInfoWrapper`` (BenchMARL logs their
means as ``collection/<group>/info/...``), and log the episode metrics of the episodes that
ended in a batch, averaged over them, as ``collection/episode_metrics/<key>`` (``log_info``).
Importing this module imports BenchMARL (and torch).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from typing import Any

import torch
from benchmarl.environments.common import TaskClass
from benchmarl.environments.pettingzoo.common import PettingZooClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from swarm_envs.batched import BatchedSwarmEnv
from swarm_envs.env import parallel_env
from swarm_envs.integrations.flat_info import EPISODE, SEP, FlatInfoWrapper
from swarm_envs.integrations.torchrl import SwarmTorchRLEnv

__all__ = ["SwarmPettingZooTaskClass", "SwarmTaskClass", "swarm_task"]

LOG_PREFIX = "collection/episode_metrics/"


def episode_metric_means(values: Mapping[str, torch.Tensor]) -> dict[str, float]:
    """``{LOG_PREFIX + key: mean}`` over the finite entries of each tensor (the episodes
    that ended, NaN elsewhere); keys with none are left out."""
    out = {}
    for key, value in values.items():
        value = value.to(torch.float64)
        ended = value[~value.isnan()]
        if ended.numel():
            out[LOG_PREFIX + key] = ended.mean().item()
    return out


def _continuous_only(continuous_actions: bool) -> None:
    if not continuous_actions:
        raise ValueError("swarm_envs tasks have continuous (Box) actions only; use an "
                         "algorithm with continuous actions (MAPPO, IPPO, MASAC, ...)")


class _SwarmTask:
    """What both task classes share: continuous actions, no frames (they need pygame-ce
    and a render_mode; the tasks build envs without), ``max_cycles`` steps."""

    config: dict[str, Any]

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["max_cycles"])

    @staticmethod
    def env_name() -> str:
        return "swarm_envs"


class SwarmTaskClass(_SwarmTask, TaskClass):
    """BenchMARL's ``TaskClass`` for a ``swarm_envs`` scenario, batched: ``num_envs`` worlds
    in one ``SwarmTorchRLEnv``. ``config`` holds the keyword arguments of
    ``BatchedSwarmEnv`` (``scenario``, ``control``, ``max_cycles``, ``n_robots``, ...)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        _continuous_only(continuous_actions)
        config = copy.deepcopy(self.config)
        return lambda: SwarmTorchRLEnv(n_worlds=num_envs, seed=seed, device=device, **config)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({g: Composite(observation=spec[g, "observation"].clone(),
                                       shape=spec[g].shape) for g in self.group_map(env)})

    def info_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({g: Composite(info=spec[g, "info"].clone(), shape=spec[g].shape)
                          for g in self.group_map(env)})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        return episode_metric_means(dict(batch["next", EPISODE].items()))


class SwarmPettingZooTaskClass(_SwarmTask, PettingZooClass):
    """The one-world-per-env task: ``FlatInfoWrapper(parallel_env(**config))`` under
    TorchRL's ``PettingZooWrapper`` with the global state; the spec methods are BenchMARL's
    PettingZoo ones (observation, info, state and action specs read off the wrapper)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        _continuous_only(continuous_actions)
        config = copy.deepcopy(self.config)
        return lambda: PettingZooWrapper(
            FlatInfoWrapper(parallel_env(**config)), use_mask=False, return_state=True,
            categorical_actions=False, seed=seed, device=device)

    def has_state(self) -> bool:
        return True

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        # every agent carries its world's episode metrics: read them off the first one
        prefix = EPISODE + SEP
        for group in batch["next"].keys():
            if isinstance(group, str) and "info" in batch["next", group].keys():
                info = batch["next", group, "info"]
                return episode_metric_means({k[len(prefix):]: v[..., 0] for k, v in
                                             info.items() if k.startswith(prefix)})
        return {}


def swarm_task(scenario: str = "headon", control: str = "groups", *, batched: bool = True,
               **env_kwargs: Any) -> SwarmTaskClass | SwarmPettingZooTaskClass:
    """The BenchMARL task of ``scenario`` with ``control`` acting and ``env_kwargs`` (the
    keyword arguments of ``swarm_envs.parallel_env``); ``batched=False`` for one
    PettingZoo env per world. Bad arguments raise here (an env is built once to check
    them), not inside a run."""
    if not isinstance(batched, bool):
        raise ValueError(f"batched must be True or False, got {batched!r}")
    config = {"scenario": scenario, "control": control, **env_kwargs}
    if batched:
        config.setdefault("max_cycles", BatchedSwarmEnv(**config).max_cycles)
        return SwarmTaskClass(name=f"{scenario}_{control}".upper(), config=config)
    env = parallel_env(**config)
    config.setdefault("max_cycles", env.max_cycles)
    env.close()
    return SwarmPettingZooTaskClass(name=f"{scenario}_{control}".upper(), config=config)
