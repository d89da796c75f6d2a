"""A TorchRL ``EnvBase`` over ``swarm_envs.batched.BatchedSwarmEnv``: B worlds in one step.

``SwarmTorchRLEnv(scenario, control, n_worlds=B, **env_kwargs)`` has ``batch_size=[B]``,
like TorchRL's ``VmasEnv``: a collector steps every world with one call of the batched
simulation instead of one process (or one wrapper call) per world. Keys, per agent kind
(``robot`` for ``control="robots"``, ``group`` for ``"groups"``, both for ``"both"``; the
group names of TorchRL's ``PettingZooWrapper``):

- ``(kind, "observation")`` (B, A, D) float32, ``(kind, "action")`` (B, A, d) in [-1, 1],
  ``(kind, "reward")`` (B, A, 1);
- ``done`` / ``terminated`` / ``truncated`` (B, 1), one per world (its agents end together,
  as in ``VmasEnv``: expand them over the agents where a loss wants one per agent).

Reset follows TorchRL's partial resets: ``"_reset"`` (B, 1) names the worlds to start
again, the others continue unchanged (``BatchedSwarmEnv.reset(worlds=...)``). ``set_seed(s)``
seeds world ``w`` with ``s + w`` at the next reset of every world, then each world follows
its chain of episode seeds (``batched.episode_seed``). Importing this module imports torch
and TorchRL.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_envs.batched import BatchedSwarmEnv

__all__ = ["SwarmTorchRLEnv"]

GROUP_NAMES = {"robots": "robot", "groups": "group"}


class SwarmTorchRLEnv(EnvBase):
    """B ``swarm_envs`` worlds as one TorchRL env with ``batch_size=[B]``."""

    def __init__(self, scenario: Any = "headon", control: str = "groups", n_worlds: int = 8,
                 *, seed: int | None = None, device: Any = "cpu", **env_kwargs: Any) -> None:
        self.core = BatchedSwarmEnv(scenario, control, n_worlds, seed=seed, **env_kwargs)
        super().__init__(batch_size=torch.Size([self.core.n_worlds]), device=device)
        self._seed = seed
        self._started = False
        self._make_specs()

    def _make_specs(self) -> None:
        core, b = self.core, self.core.n_worlds
        observations, actions, rewards = {}, {}, {}
        for kind in core.kinds:
            name, n = GROUP_NAMES[kind], core.agents_per_world[kind]
            space, d = core.observation_spaces[kind], core.action_dims[kind]
            low = torch.as_tensor(np.broadcast_to(space.low, (b, n, space.shape[0])).copy())
            high = torch.as_tensor(np.broadcast_to(space.high, (b, n, space.shape[0])).copy())
            observations[name] = Composite(
                observation=Bounded(low, high, (b, n, space.shape[0]), dtype=torch.float32),
                shape=(b, n))
            actions[name] = Composite(
                action=Bounded(-1.0, 1.0, (b, n, d), dtype=torch.float32), shape=(b, n))
            rewards[name] = Composite(reward=Unbounded((b, n, 1)), shape=(b, n))
        self.observation_spec = Composite(observations, shape=(b,))
        self.action_spec = Composite(actions, shape=(b,))
        self.reward_spec = Composite(rewards, shape=(b,))
        flag = Categorical(2, (b, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                   shape=(b,))

    def _observation_td(self, obs: Any) -> dict[str, Any]:
        # one sub-tensordict per kind with batch (B, A), the shape of its specs
        per_kind = obs if isinstance(obs, dict) else {self.core.kinds[0]: obs}
        return {GROUP_NAMES[k]: TensorDict({"observation": torch.from_numpy(v)},
                                           batch_size=v.shape[:2], device=self.device)
                for k, v in per_kind.items()}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        worlds = None
        if self._started and tensordict is not None and "_reset" in tensordict.keys():
            worlds = tensordict["_reset"].reshape(-1).cpu().numpy()
        seed, self._seed = (self._seed, None) if worlds is None else (None, self._seed)
        obs, _ = self.core.reset(seed=seed, worlds=worlds)
        self._started = True
        out = self._observation_td(obs)
        false = torch.zeros((self.core.n_worlds, 1), dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = {k: tensordict[GROUP_NAMES[k], "action"].detach().cpu().numpy()
                   for k in self.core.kinds}
        obs, rewards, terminated, truncated, _ = self.core.step(
            actions if len(actions) > 1 else actions[self.core.kinds[0]])
        out = self._observation_td(obs)
        per_kind = rewards if isinstance(rewards, dict) else {self.core.kinds[0]: rewards}
        for kind, r in per_kind.items():
            out[GROUP_NAMES[kind]]["reward"] = torch.from_numpy(r).unsqueeze(-1)
        term = torch.from_numpy(terminated).unsqueeze(-1)
        trunc = torch.from_numpy(truncated).unsqueeze(-1)
        out.update(done=term | trunc, terminated=term, truncated=trunc)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed
        self._started = False  # the next reset starts every world from the new seed

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.core.close()
        super().close(raise_if_closed=raise_if_closed)
