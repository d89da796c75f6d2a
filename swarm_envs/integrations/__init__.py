"""Adapters for the RL libraries that drive ``swarm_envs`` (recipes in docs/integrations.md).

``FlatInfoWrapper`` (numpy only) gives every agent's infos as one flat ``{str: float}`` dict
with the same keys at reset and at every step: what TorchRL's ``PettingZooWrapper`` (and
so BenchMARL) needs to build its info spec. The torch-dependent modules are imported only
when named: ``swarm_envs.integrations.benchmarl`` (a BenchMARL ``TaskClass``) and
``swarm_envs.integrations.torchrl`` (``SwarmTorchRLEnv``, many worlds as one TorchRL env).
"""

from __future__ import annotations

from swarm_envs.integrations.flat_info import FlatInfoWrapper, flat_parallel_env

__all__ = ["FlatInfoWrapper", "flat_parallel_env"]
