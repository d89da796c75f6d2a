"""Reward terms from the congestion metrics (docs/design.md section 12), per robot and
per group.

A reward is a weighted sum of terms, ``r = sum_k w_k * term_k``; every term is reported
separately (the env puts them in ``infos[agent]["reward_terms"]``). Terms are plain
quantities with a physical unit; the sign of the contribution comes from the weight.

Robot terms (arrays (N,))
-------------------------
===========  ============================================================  ==============
term         quantity                                                      default weight
===========  ============================================================  ==============
progress     distance to its own goal before the step minus after (m)      +1.0
contact      robot-robot contacts that began this step involving it        -0.5
stall        1 if slower than 10 % of top speed and not at its goal        -0.01
arrival      1 the first step it is at its goal this episode               +2.0
time         1 every step it is not at its goal (with a negative weight, a     0.0
             penalty on its time to goal)
===========  ============================================================  ==============

Group terms (arrays (G,))
-------------------------
==============  =========================================================  ==============
term            quantity                                                   default weight
==============  =========================================================  ==============
group_progress  distance of its centre to its goal before minus after (m)  +1.0
overlap         area of intersection with the other groups' ellipses,      -0.05
                times dt (m^2 s; summed over pairs, the metric's
                ``overlap_integral`` per step)
robot_mean      mean reward of its robots (the weighted robot terms)       +1.0
group_time      1 every step one of its robots is not at its goal (its     0.0
                share of the makespan; a time penalty with a negative
                weight)
==============  =========================================================  ==============

The robots' "own goal" is the flat baseline's (``SwarmSim.robot_goals``: the start offset
carried to the group goal); "at goal", "slow" and "contact" are the metrics' definitions
(``MetricsTracker``), so the terms add up to the episode statistics.

Progress telescopes (an episode's sum is the distance covered, the same for every policy
that brings its robots home), so the default reward does not pay for being fast; the
``time`` and ``group_time`` terms do, with a negative weight (default 0: the default
reward leaves them out).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm_envs import validation
from swarm_envs.metrics import RobotEvents

if TYPE_CHECKING:
    from swarm_envs.sim import SimStep, SwarmSim

__all__ = [
    "DEFAULT_WEIGHTS",
    "GROUP_TERMS",
    "ROBOT_TERMS",
    "Rewards",
    "StepRewards",
    "group_terms",
    "resolve_weights",
    "robot_terms",
]

#: Names of the per-robot terms, in the column order of ``robot_terms``.
ROBOT_TERMS: tuple[str, ...] = ("progress", "contact", "stall", "arrival", "time")
#: Names of the per-group terms, in the column order of ``group_terms``.
GROUP_TERMS: tuple[str, ...] = ("group_progress", "overlap", "robot_mean", "group_time")

#: Default weights of every term.
DEFAULT_WEIGHTS: dict[str, float] = {
    "progress": 1.0,
    "contact": -0.5,
    "stall": -0.01,
    "arrival": 2.0,
    "time": 0.0,
    "group_progress": 1.0,
    "overlap": -0.05,
    "robot_mean": 1.0,
    "group_time": 0.0,
}


def resolve_weights(weights: Mapping[str, float] | None = None) -> dict[str, float]:
    """The default weights updated with ``weights``; unknown names, values that are not
    real numbers (a bool or a string is not) or non-finite values raise ValueError naming
    them (``validation.real``)."""
    out = dict(DEFAULT_WEIGHTS)
    if weights is None:
        return out
    if not isinstance(weights, Mapping):
        raise ValueError(f"reward_weights must be a dict of term names to numbers, "
                         f"got {type(weights).__name__}")
    for name, value in weights.items():
        if name not in DEFAULT_WEIGHTS:
            raise ValueError(f"reward_weights: unknown term {name!r}; valid: "
                             f"{', '.join(DEFAULT_WEIGHTS)}")
        out[name] = validation.real(f"reward_weights[{name!r}]", value)
    return out


def robot_terms(distance_before: np.ndarray, distance_after: np.ndarray,
                events: RobotEvents) -> np.ndarray:
    """Per-robot terms, (N, 5) float64 in ``ROBOT_TERMS`` order.

    Parameters
    ----------
    distance_before, distance_after : (N,) distance to the own goal before and after the
        step (m).
    events : what the step's metrics found per robot (``SimStep.events``): contacts
        begun, slow and not at goal, first arrival, at goal.
    """
    out = np.empty((len(distance_after), len(ROBOT_TERMS)))
    np.subtract(distance_before, distance_after, out=out[:, 0])
    out[:, 1] = events.contacts_begun
    out[:, 2] = events.slow
    out[:, 3] = events.arrived
    np.logical_not(events.at_goal, out=out[:, 4], casting="unsafe")
    return out


def group_terms(
    distance_before: np.ndarray,
    distance_after: np.ndarray,
    overlap_areas: np.ndarray,
    dt: float,
    robot_rewards: np.ndarray,
    group_of: np.ndarray,
    robots_at_goal: np.ndarray,
) -> np.ndarray:
    """Per-group terms, (G, 4) float64 in ``GROUP_TERMS`` order.

    Parameters
    ----------
    distance_before, distance_after : (G,) distance of the centre to the goal before and
        after the step (m).
    overlap_areas : (G,) intersection area with the other groups (``SimStep.group_overlap``).
    dt : step length (s).
    robot_rewards : (N,) the robots' weighted rewards this step.
    group_of : (N,) group of each robot.
    robots_at_goal : (N,) bool, each robot at its goal now (``RobotEvents.at_goal``).
    """
    g = len(distance_before)
    sizes = np.bincount(group_of, minlength=g)
    out = np.empty((g, len(GROUP_TERMS)))
    out[:, 0] = distance_before - distance_after
    out[:, 1] = overlap_areas * dt
    out[:, 2] = np.bincount(group_of, weights=robot_rewards, minlength=g) / np.maximum(sizes, 1)
    away = np.bincount(group_of, weights=~np.asarray(robots_at_goal, bool), minlength=g)
    out[:, 3] = away > 0
    return out


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row norms of ``a - b`` (``np.linalg.norm(a - b, axis=1)``, the same sums)."""
    d = a - b
    d *= d
    return np.sqrt(np.add(d[:, 0], d[:, 1], out=d[:, 0]))


@dataclass(frozen=True)
class StepRewards:
    """The rewards of one step: weighted sums and their unweighted terms."""

    robot_rewards: np.ndarray  # (B n,)
    robot_terms: np.ndarray  # (B n, 5)
    group_rewards: np.ndarray | None  # (B g,), or None where groups are not rewarded
    group_terms: np.ndarray | None  # (B g, 4)


class Rewards:
    """The reward terms of a ``SwarmSim``'s robots and groups, step by step.

    Keeps what the terms compare against (each robot's and group's distance to its goal
    at the previous step) for every world; ``reset`` it with the worlds the sim reset.

    Parameters
    ----------
    sim : the simulation.
    weights : term weights (``resolve_weights``).
    groups : whether to compute the group terms (they need the groups' distances).
    """

    def __init__(self, sim: SwarmSim, weights: Mapping[str, float], groups: bool) -> None:
        self.sim = sim
        self.weights = dict(weights)
        self.groups = bool(groups)
        self._robot_w = np.array([self.weights[t] for t in ROBOT_TERMS])
        self._group_w = np.array([self.weights[t] for t in GROUP_TERMS])

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """Start the episodes of ``worlds`` (a (B,) mask; default all) from the sim's
        current state."""
        sim = self.sim
        robot = _distances(sim.robot_goals, sim.positions)
        group = _distances(sim.group_goals, sim.ellipses[:, :2])
        if worlds is None or worlds.all():
            self._robot_distance, self._group_distance = robot, group
            return
        rows = np.repeat(worlds, sim.n_robots)
        self._robot_distance[rows] = robot[rows]
        groups = np.repeat(worlds, sim.n_groups)
        self._group_distance[groups] = group[groups]

    def step(self, out: SimStep) -> StepRewards:
        """The rewards of the step the sim just took (``out`` is what it returned)."""
        sim = self.sim
        distance = _distances(sim.robot_goals, sim.positions)
        r_terms = robot_terms(self._robot_distance, distance, out.events)
        r_rewards = r_terms @ self._robot_w
        self._robot_distance = distance
        g_terms = g_rewards = None
        if self.groups:
            g_distance = _distances(sim.group_goals, sim.ellipses[:, :2])
            g_terms = group_terms(self._group_distance, g_distance, out.group_overlap,
                                  sim.dt, r_rewards, sim.group_of, out.events.at_goal)
            g_rewards = g_terms @ self._group_w
            self._group_distance = g_distance
        return StepRewards(r_rewards, r_terms, g_rewards, g_terms)
