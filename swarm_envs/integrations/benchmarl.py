"""A BenchMARL task for every ``swarm_envs`` scenario: ``swarm_task(...)`` is the one line a
BenchMARL user writes (recipe in docs/integrations.md).

    from swarm_envs.integrations.benchmarl import swarm_task
    task = swarm_task("headon", control="groups", n_robots=10, max_cycles=100)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), ...).run()

The task builds ``FlatInfoWrapper(parallel_env(...))`` under TorchRL's ``PettingZooWrapper``
(continuous actions, global ``state()`` for centralised critics, infos flattened to the
fixed numeric keys TorchRL needs); groups are TorchRL's default for a parallel env, one
per agent kind (``robot``, ``group``). Importing this module imports BenchMARL (and torch).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from benchmarl.environments.pettingzoo.common import PettingZooClass
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from swarm_envs.env import parallel_env
from swarm_envs.integrations.flat_info import FlatInfoWrapper

__all__ = ["SwarmTaskClass", "swarm_task"]


class SwarmTaskClass(PettingZooClass):
    """BenchMARL's ``TaskClass`` for a ``swarm_envs`` scenario; ``config`` holds the keyword
    arguments of ``swarm_envs.parallel_env`` (``scenario``, ``control``, ``max_cycles``,
    scenario keywords such as ``n_robots``). The spec methods are BenchMARL's PettingZoo
    ones (observation, info, state and action specs read off TorchRL's wrapper)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("swarm_envs tasks have continuous (Box) actions only; use an "
                             "algorithm with continuous actions (MAPPO, IPPO, MASAC, ...)")
        config = copy.deepcopy(self.config)
        return lambda: PettingZooWrapper(
            FlatInfoWrapper(parallel_env(**config)), use_mask=False, return_state=True,
            categorical_actions=False, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        # frames need pygame-ce and render_mode="rgb_array"; the task builds envs without
        return False

    def max_steps(self, env: EnvBase) -> int:
        if self.config.get("max_cycles") is not None:
            return int(self.config["max_cycles"])
        return parallel_env(**self.config).max_cycles

    @staticmethod
    def env_name() -> str:
        return "swarm_envs"


def swarm_task(scenario: str = "headon", control: str = "groups", **env_kwargs: Any
               ) -> SwarmTaskClass:
    """The BenchMARL task of ``swarm_envs.parallel_env(scenario, control, **env_kwargs)``;
    bad arguments raise here (an env is built once to check them), not inside a run."""
    config = {"scenario": scenario, "control": control, **env_kwargs}
    env = parallel_env(**config)
    config.setdefault("max_cycles", env.max_cycles)
    env.close()
    return SwarmTaskClass(name=f"{scenario}_{control}".upper(), config=config)
