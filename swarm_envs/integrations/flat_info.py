"""Flat, fixed-key numeric infos for libraries that turn infos into tensors.

``SwarmEnv``'s infos nest dicts (``reward_terms``, ``metrics``, and at the end of an
episode ``episode_metrics``). TorchRL's ``PettingZooWrapper`` builds one tensor spec per
info key from the reset infos (``torch.as_tensor(value)``: a dict raises "Could not infer
dtype of dict") and writes each step's values into that spec, so every key must hold a
number and be present from the reset on. ``FlatInfoWrapper`` gives exactly that:

- ``reward_terms/<term>`` and ``metrics/<key>`` as floats, at reset and every step;
- ``episode_metrics/<key>`` (``SwarmSim.summary()``; list entries as ``<key>/<i>``) at
  every step, NaN until the episode's final step, where they hold the episode's values
  (undefined ones, None in ``SwarmEnv``'s infos, stay NaN; booleans are 0.0 / 1.0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_envs.env import SwarmEnv, parallel_env

__all__ = ["FlatInfoWrapper", "flat_parallel_env"]

SEP = "/"
EPISODE = "episode_metrics"


def _number(value: object) -> float:
    return math.nan if value is None else float(value)


def flatten(prefix: str, values: Mapping[str, Any]) -> dict[str, float]:
    """``values`` as ``{prefix/key: float}``, list entries as ``prefix/key/i`` (no
    ``prefix/`` when ``prefix`` is empty)."""
    head = f"{prefix}{SEP}" if prefix else ""
    out: dict[str, float] = {}
    for key, value in values.items():
        if isinstance(value, list | tuple):
            for i, v in enumerate(value):
                out[f"{head}{key}{SEP}{i}"] = _number(v)
        else:
            out[f"{head}{key}"] = _number(value)
    return out


class FlatInfoWrapper(BaseParallelWrapper):
    """A ``SwarmEnv`` whose infos are flat ``{str: float}`` dicts with fixed keys.

    Observations, rewards, dones, spaces, ``state()`` and ``render()`` pass through
    unchanged; ``render(mode)`` is accepted like ``SwarmEnv.render``.
    """

    def __init__(self, env: SwarmEnv) -> None:
        if not isinstance(env.unwrapped, SwarmEnv):
            raise TypeError(f"FlatInfoWrapper wraps a swarm_envs SwarmEnv, got "
                            f"{type(env.unwrapped).__name__}")
        super().__init__(env)
        self._nan_episode: dict[str, float] = {}

    @property
    def observation_spaces(self) -> dict:
        return self.env.observation_spaces

    @property
    def action_spaces(self) -> dict:
        return self.env.action_spaces

    def _flat(self, info: Mapping[str, Any]) -> dict[str, float]:
        out = flatten("reward_terms", info["reward_terms"])
        out.update(flatten("metrics", info["metrics"]))
        episode = info.get(EPISODE)
        out.update(self._nan_episode if episode is None else flatten(EPISODE, episode))
        return out

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, float]]]:
        obs, infos = self.env.reset(seed=seed, options=options)
        # the summary's keys (values of an episode not yet run) fix the episode_metrics keys
        summary = self.env.unwrapped.sim.summary()
        self._nan_episode = dict.fromkeys(flatten(EPISODE, summary), math.nan)
        return obs, {agent: self._flat(info) for agent, info in infos.items()}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return obs, rewards, terms, truncs, {a: self._flat(i) for a, i in infos.items()}

    def render(self, mode: str | None = None) -> np.ndarray | None:
        return self.env.render(mode)

    def __str__(self) -> str:
        return f"FlatInfoWrapper<{self.env}>"


def flat_parallel_env(scenario: str = "headon", control: str = "robots",
                      **kwargs: Any) -> FlatInfoWrapper:
    """``FlatInfoWrapper(parallel_env(scenario, control, **kwargs))``."""
    return FlatInfoWrapper(parallel_env(scenario, control, **kwargs))
