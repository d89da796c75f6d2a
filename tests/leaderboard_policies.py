"""Well-behaved policies for the leaderboard tests, loaded as ``module:callable`` with
``--module-path tests`` (``leaderboard_policies:make_zero``)."""

from __future__ import annotations

import os

import numpy as np


class _Zero:
    """Batched act() policy: zero actions for the agents of one kind."""

    def __init__(self, dim: int) -> None:
        self.dim = dim

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((len(obs), self.dim), np.float32)


def make_zero(info):
    """Factory: a batched act() policy (robots or groups track)."""
    return _Zero(2)


def make_split(info):
    """Factory for the both track: a dict of per-kind policies (one callable, one act)."""
    def robots(observations):
        return {a: np.full(2, 0.1, np.float32) for a in observations}
    return {"robot": robots, "group": _Zero(2)}


def make_hierarchical(info):
    """The hierarchical baseline, as a submitted policy would build it."""
    from baselines.scripted import HierarchicalPolicy

    return HierarchicalPolicy.for_env(info)


class _Raising:
    def __init__(self) -> None:
        self.t = 0

    def reset(self, seed=None) -> None:
        self.t = 0

    def __call__(self, observations):
        self.t += 1
        if self.t > 3:
            raise RuntimeError("boom at step 4")
        return {a: np.zeros(2, np.float32) for a in observations}


def make_raising(info):
    """Factory: a policy that raises at its fourth step."""
    return _Raising()


def make_flaky(info):
    """Zero actions, or a RuntimeError while the file ``$FLAKY_MARKER`` exists."""
    if os.path.exists(os.environ.get("FLAKY_MARKER", "")):
        raise RuntimeError("flaky: the marker file exists")
    return _Zero(2)


not_a_factory = 42
