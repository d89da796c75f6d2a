"""Residual policies: a scripted controller's action plus a learned correction.

A residual policy acts with ``a = clip(a_base(o) + scale * a_net(o), -1, 1)``, where
``a_base`` is a scripted controller of ``baselines.scripted`` evaluated on the agent's
observation ``o`` alone (``HierarchicalPolicy.act_groups``: the paper's eq. (5)-(7) for
groups; ``act_robots``: eq. (4) for robots) and ``a_net`` is the network's action in
[-1, 1]. With ``a_net = 0`` the policy is exactly the scripted controller; PPO's initial
action mean is near zero (SB3 initialises the action layer with gain 0.01), so training
starts from the paper's controller and learns a correction to it. A residual policy is
not plain PPO: results report the two side by side, labelled.

- ``ResidualVecEnv``: the training face, a VecEnv wrapper over ``SwarmVecEnv`` whose
  actions are the network's ``a_net``; it adds the base action computed from the raw
  (unnormalised) observations of the same step before the worlds step.
- ``ResidualSpec``: the base and scale, stored in a checkpoint's meta so that
  ``baselines.sb3.SB3Policy`` composes the same action in evaluation and on the
  leaderboard, which see observations only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from baselines import scripted
from swarm_envs.env import parallel_env
from swarm_envs.vector import SwarmVecEnv

__all__ = ["RESIDUAL_BASES", "ResidualSpec", "ResidualVecEnv", "base_policy", "compose"]

#: Scripted controllers a residual policy can build on.
RESIDUAL_BASES: dict[str, type] = {"hierarchical": scripted.HierarchicalPolicy}


@dataclass(frozen=True)
class ResidualSpec:
    """What a residual policy adds its network's action to.

    Parameters
    ----------
    base : name in ``RESIDUAL_BASES``.
    scale : factor of the network's action (> 0): the largest correction per component.
    """

    base: str = "hierarchical"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.base not in RESIDUAL_BASES:
            raise ValueError(f"residual base must be one of {', '.join(RESIDUAL_BASES)}, "
                             f"got {self.base!r}")
        scale = self.scale
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) \
                or not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"residual scale must be a finite number > 0, got {scale!r}")
        object.__setattr__(self, "scale", float(scale))

    def to_dict(self) -> dict[str, Any]:
        """The spec as checkpoint metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ResidualSpec:
        """The spec from checkpoint metadata."""
        return cls(base=d["base"], scale=d["scale"])


def base_policy(spec: ResidualSpec, scenario: Any, control: str,
                env_kwargs: Mapping[str, Any]) -> Any:
    """The scripted base controller bound to the env ``parallel_env(scenario, control,
    **env_kwargs)`` (its gains, action scales and observation layouts), the same for
    training and evaluation."""
    env = parallel_env(scenario, control, **dict(env_kwargs))
    try:
        return RESIDUAL_BASES[spec.base].for_env(env)
    finally:
        env.close()


def base_actions(policy: Any, control: str, obs: np.ndarray) -> np.ndarray:
    """The base controller's actions for a batch of observations of ``control``'s kind."""
    if control == "groups":
        return policy.act_groups(obs)
    return policy.act_robots(obs)


def compose(base: np.ndarray, net: np.ndarray, scale: float) -> np.ndarray:
    """``clip(base + scale * clip(net, -1, 1), -1, 1)`` as float32 (the network's action
    is clipped to its action space first, as SB3 does before stepping an env)."""
    net = np.clip(np.asarray(net, np.float64), -1.0, 1.0)
    return np.clip(np.asarray(base, np.float64) + scale * net, -1.0, 1.0).astype(np.float32)


class ResidualVecEnv(VecEnvWrapper):
    """A ``SwarmVecEnv`` whose actions are corrections to a scripted controller.

    Parameters
    ----------
    venv : the worlds (a ``SwarmVecEnv``, unwrapped: the base needs raw observations).
    spec : the base controller and the scale of the correction.
    scenario, env_kwargs : the worlds' configuration (as given to ``SwarmVecEnv``), which
        binds the base controller (``base_policy``).

    Notes
    -----
    ``step_async(a_net)`` steps the worlds with ``compose(a_base(o), a_net, scale)``, ``o``
    the observations last returned (after an auto-reset, the new episode's first ones).
    """

    def __init__(self, venv: SwarmVecEnv, spec: ResidualSpec, scenario: Any,
                 env_kwargs: Mapping[str, Any]) -> None:
        if not isinstance(venv, SwarmVecEnv):
            raise TypeError(f"ResidualVecEnv wraps a SwarmVecEnv (raw observations), got "
                            f"{type(venv).__name__}")
        super().__init__(venv)
        self.residual = spec
        self.control = venv.control
        self.base = base_policy(spec, scenario, venv.control, env_kwargs)
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        """Reset the worlds; keep their observations for the first base actions."""
        self._obs = self.venv.reset()
        return self._obs

    def base_actions(self, obs: np.ndarray) -> np.ndarray:
        """The base controller's (num_envs, d) actions for raw observations."""
        return base_actions(self.base, self.control, obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Step with the base action of the last observations plus ``actions``."""
        if self._obs is None:
            raise RuntimeError("ResidualVecEnv: call reset() before step()")
        net = np.asarray(actions)
        expected = (self.num_envs, self.action_space.shape[0])
        if net.shape != expected:
            raise ValueError(f"residual actions must have shape {expected} (one row per "
                             f"slot), got {net.shape}")
        self.venv.step_async(compose(self.base_actions(self._obs), net, self.residual.scale))

    def step_wait(self) -> VecEnvStepReturn:
        """The worlds' step; keeps the observations for the next base actions."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos
