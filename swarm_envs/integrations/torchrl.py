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

Infos (float64, in the observation spec, so collectors and replay buffers keep them; the
names of ``FlatInfoWrapper`` under ``PettingZooWrapper``):

- ``(kind, "info", "reward_terms/<term>")`` (B, A): each agent's unweighted reward terms
  (``rewards.ROBOT_TERMS`` / ``rewards.GROUP_TERMS``), zeros at reset;
- ``("info", "metrics/<key>")`` (B,): the step's congestion metrics of each world
  (``metrics.STEP_KEYS``; at reset, the start state's);
- ``("episode_metrics", "<key>")`` (B,): the ``SwarmSim.summary()`` of each world whose
  episode ended in this step (``paper_time``, ``success_rate``, ``collisions``,
  ``intergroup_collisions``, ...; list entries as ``<key>/<i>``, booleans 0 / 1), NaN in
  the other worlds and for undefined values. Read them where ``("next", "done")`` is set.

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

from swarm_envs import rewards as rw
from swarm_envs.batched import BatchedSwarmEnv
from swarm_envs.integrations.flat_info import flatten
from swarm_envs.metrics import STEP_KEYS

__all__ = ["SwarmTorchRLEnv"]

GROUP_NAMES = {"robots": "robot", "groups": "group"}
TERMS = {"robots": rw.ROBOT_TERMS, "groups": rw.GROUP_TERMS}
INFO = torch.float64
_CPU = torch.device("cpu")


def _td(source: dict[str, Any], batch: tuple[int, ...]) -> TensorDict:
    # the tensors are built here with the specs' shapes, on the CPU: skip TensorDict's
    # per-key validation, as TorchRL's own gym and brax wrappers do
    return TensorDict._new_unsafe(source, batch_size=torch.Size(batch),  # noqa: SLF001
                                  device=_CPU)


class SwarmTorchRLEnv(EnvBase):
    """B ``swarm_envs`` worlds as one TorchRL env with ``batch_size=[B]``.

    ``group_map`` names the agents of each kind as the PettingZoo env does (``robot_0``,
    ..., ``group_0``, ...); ``episode_keys`` are the keys of ``"episode_metrics"``; ``core``
    is the ``BatchedSwarmEnv`` stepped.
    """

    def __init__(self, scenario: Any = "headon", control: str = "groups", n_worlds: int = 8,
                 *, seed: int | None = None, device: Any = "cpu", **env_kwargs: Any) -> None:
        self.core = BatchedSwarmEnv(scenario, control, n_worlds, seed=seed, **env_kwargs)
        super().__init__(batch_size=torch.Size([self.core.n_worlds]), device=device)
        self._seed = seed
        self._started = False
        # the summary's keys before any episode fix the episode_metrics keys
        self.episode_keys = tuple(flatten("", self.core.sim.summary(0)))
        self.group_map = {GROUP_NAMES[k]: [f"{GROUP_NAMES[k]}_{i}" for i in
                                           range(self.core.agents_per_world[k])]
                          for k in self.core.kinds}
        self._make_specs()

    def _make_specs(self) -> None:
        core, b = self.core, self.core.n_worlds
        observations, actions, rewards = {}, {}, {}
        for kind in core.kinds:
            name, n = GROUP_NAMES[kind], core.agents_per_world[kind]
            space, d = core.observation_spaces[kind], core.action_dims[kind]
            low = torch.as_tensor(np.broadcast_to(space.low, (b, n, space.shape[0])).copy())
            high = torch.as_tensor(np.broadcast_to(space.high, (b, n, space.shape[0])).copy())
            info = Composite({f"reward_terms/{t}": Unbounded((b, n), dtype=INFO)
                              for t in TERMS[kind]}, shape=(b, n))
            observations[name] = Composite(
                observation=Bounded(low, high, (b, n, space.shape[0]), dtype=torch.float32),
                info=info, shape=(b, n))
            actions[name] = Composite(
                action=Bounded(-1.0, 1.0, (b, n, d), dtype=torch.float32), shape=(b, n))
            rewards[name] = Composite(reward=Unbounded((b, n, 1)), shape=(b, n))
        observations["info"] = Composite(
            {f"metrics/{k}": Unbounded((b,), dtype=INFO) for k in STEP_KEYS}, shape=(b,))
        observations["episode_metrics"] = Composite(
            {k: Unbounded((b,), dtype=INFO) for k in self.episode_keys}, shape=(b,))
        self.observation_spec = Composite(observations, shape=(b,))
        self.action_spec = Composite(actions, shape=(b,))
        self.reward_spec = Composite(rewards, shape=(b,))
        flag = Categorical(2, (b, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                   shape=(b,))

    def _per_kind(self, value: Any) -> dict[str, Any]:
        return value if isinstance(value, dict) else {self.core.kinds[0]: value}

    def _kind_tds(self, obs: Any, terms: Any) -> dict[str, TensorDict]:
        # one sub-tensordict per kind with batch (B, A), the shape of its specs
        out = {}
        for kind, o in self._per_kind(obs).items():
            batch = o.shape[:2]
            if terms is None:
                info = {f"reward_terms/{t}": torch.zeros(batch, dtype=INFO)
                        for t in TERMS[kind]}
            else:
                # (T, B, A) copies: one contiguous tensor per term
                cols = np.moveaxis(self._per_kind(terms)[kind], -1, 0).astype(np.float64)
                info = {f"reward_terms/{t}": torch.from_numpy(c)
                        for t, c in zip(TERMS[kind], cols, strict=True)}
            out[GROUP_NAMES[kind]] = _td({"observation": torch.from_numpy(o),
                                          "info": _td(info, batch)}, batch)
        return out

    def _world_infos(self, metrics: dict[str, np.ndarray],
                     summaries: list[dict | None] | None) -> dict[str, TensorDict]:
        b = self.core.n_worlds
        # one (K, B) copy (the sim may reuse its metric buffers), one row per key
        rows = torch.from_numpy(np.array([metrics[k] for k in STEP_KEYS], dtype=np.float64)
                                .reshape(len(STEP_KEYS), b))
        info = {f"metrics/{k}": row for k, row in zip(STEP_KEYS, rows, strict=True)}
        episode = np.full((len(self.episode_keys), b), np.nan)
        for w, summary in enumerate(summaries or ()):
            if summary is not None:
                flat = flatten("", summary)
                episode[:, w] = [flat[k] for k in self.episode_keys]
        return {"info": _td(info, (b,)),
                "episode_metrics": _td(dict(zip(self.episode_keys, torch.from_numpy(episode),
                                                strict=True)), (b,))}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        worlds = None
        if self._started and tensordict is not None and "_reset" in tensordict.keys():
            worlds = tensordict["_reset"].reshape(-1).cpu().numpy()
        seed, self._seed = (self._seed, None) if worlds is None else (None, self._seed)
        obs, info = self.core.reset(seed=seed, worlds=worlds)
        self._started = True
        out = self._kind_tds(obs, None)
        out.update(self._world_infos(info["metrics"], None))
        false = torch.zeros((self.core.n_worlds, 1), dtype=torch.bool)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return self._on_device(_td(out, (self.core.n_worlds,)))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = {k: tensordict[GROUP_NAMES[k], "action"].detach().cpu().numpy()
                   for k in self.core.kinds}
        obs, rewards, terminated, truncated, info = self.core.step(
            actions if len(actions) > 1 else actions[self.core.kinds[0]])
        out = self._kind_tds(obs, info["reward_terms"])
        for kind, r in self._per_kind(rewards).items():
            out[GROUP_NAMES[kind]]["reward"] = torch.from_numpy(r).unsqueeze(-1)
        out.update(self._world_infos(info["metrics"], info["episode_metrics"]))
        term = torch.from_numpy(terminated).unsqueeze(-1)
        trunc = torch.from_numpy(truncated).unsqueeze(-1)
        out.update(done=term | trunc, terminated=term, truncated=trunc)
        return self._on_device(_td(out, (self.core.n_worlds,)))

    def _on_device(self, td: TensorDict) -> TensorDictBase:
        return td if self.device == _CPU else td.to(self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed
        self._started = False  # the next reset starts every world from the new seed

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.core.close()
        super().close(raise_if_closed=raise_if_closed)
