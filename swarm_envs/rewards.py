"""Reward terms from the congestion metrics (DESIGN 5), per robot and per group.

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
==============  =========================================================  ==============

The robots' "own goal" is the flat baseline's (``SwarmSim.robot_goals``: the start offset
carried to the group goal); "at goal", "slow" and "contact" are the metrics' definitions
(``MetricsTracker``), so the terms add up to the episode statistics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from swarm_envs import geometry

__all__ = [
    "DEFAULT_WEIGHTS",
    "GROUP_TERMS",
    "ROBOT_TERMS",
    "begun_contacts_per_robot",
    "group_overlap_areas",
    "group_terms",
    "resolve_weights",
    "robot_terms",
    "weighted_sum",
]

#: Names of the per-robot terms, in the column order of ``robot_terms``.
ROBOT_TERMS: tuple[str, ...] = ("progress", "contact", "stall", "arrival")
#: Names of the per-group terms, in the column order of ``group_terms``.
GROUP_TERMS: tuple[str, ...] = ("group_progress", "overlap", "robot_mean")

#: Default weights of every term.
DEFAULT_WEIGHTS: dict[str, float] = {
    "progress": 1.0,
    "contact": -0.5,
    "stall": -0.01,
    "arrival": 2.0,
    "group_progress": 1.0,
    "overlap": -0.05,
    "robot_mean": 1.0,
}


def resolve_weights(weights: Mapping[str, float] | None = None) -> dict[str, float]:
    """The default weights updated with ``weights``; unknown names or non-finite values
    raise ValueError naming them."""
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
        if isinstance(value, bool):
            raise ValueError(f"reward_weights[{name!r}] must be a number, got {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"reward_weights[{name!r}] must be a number, "
                             f"got {value!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"reward_weights[{name!r}] must be finite, got {value!r}")
        out[name] = v
    return out


def begun_contacts_per_robot(pairs: np.ndarray, previous_keys: np.ndarray, n: int
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Contacts that began this step, counted per robot.

    Parameters
    ----------
    pairs : (M, 2) int robot pairs in contact now (any order within a pair).
    previous_keys : sorted unique int64 keys ``i * n + k`` (i < k) of the pairs in contact
        at the previous step (empty at the start of an episode).
    n : number of robots.

    Returns
    -------
    counts : (N,) float, for each robot the number of its contacts that began this step.
    keys : the sorted unique keys of ``pairs``, to pass as ``previous_keys`` next step.
    """
    if len(pairs) == 0:
        return np.zeros(n), np.empty(0, dtype=np.int64)
    lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    keys = np.unique(lo * n + hi)
    begun = keys[~np.isin(keys, previous_keys, assume_unique=True)]
    return _begun_counts(begun, n), keys


def _begun_counts(begun: np.ndarray, n: int) -> np.ndarray:
    """(N,) float: how many of the begun contacts (keys ``i * n + k``) involve each
    robot."""
    if begun.size == 0:
        return np.zeros(n)
    return (np.bincount(begun // n, minlength=n)
            + np.bincount(begun % n, minlength=n)).astype(float)


def robot_terms(
    distance_before: np.ndarray,
    distance_after: np.ndarray,
    contacts_begun: np.ndarray,
    speeds: np.ndarray,
    at_goal: np.ndarray,
    arrived_before: np.ndarray,
    slow_speed: float,
) -> np.ndarray:
    """Per-robot terms, (N, 4) float64 in ``ROBOT_TERMS`` order.

    Parameters
    ----------
    distance_before, distance_after : (N,) distance to the own goal before and after the
        step (m).
    contacts_begun : (N,) contacts that began this step per robot
        (``begun_contacts_per_robot``).
    speeds : (N,) robot speeds after the step (m/s).
    at_goal : (N,) bool, at the goal after the step.
    arrived_before : (N,) bool, at the goal at some earlier step of the episode.
    slow_speed : speed below which a robot not at its goal counts as stalled (m/s).
    """
    return _robot_terms_from_flags(distance_before, distance_after, contacts_begun,
                                   (speeds < slow_speed) & ~at_goal, at_goal & ~arrived_before)


def _robot_terms_from_flags(distance_before: np.ndarray, distance_after: np.ndarray,
                            contacts_begun: np.ndarray, slow: np.ndarray, arrival: np.ndarray
                            ) -> np.ndarray:
    """``robot_terms`` with the stall and arrival flags already formed (the env takes
    the stall flags the metrics tracker computed this step)."""
    out = np.empty((len(slow), len(ROBOT_TERMS)))
    np.subtract(distance_before, distance_after, out=out[:, 0])
    out[:, 1] = contacts_begun
    out[:, 2] = slow
    out[:, 3] = arrival
    return out


def group_overlap_areas(ellipses: np.ndarray) -> np.ndarray:
    """(G,) for each group the summed area of its intersections with the other groups'
    ellipses (m^2); pairs whose bounding circles are apart are skipped."""
    g = len(ellipses)
    out = np.zeros(g)
    if g < 2:
        return out
    i, k = np.triu_indices(g, k=1)
    close = geometry.bounding_circles_overlap(ellipses[i], ellipses[k])
    if close.any():
        i, k = i[close], k[close]
        return _pair_areas_per_group(g, i, k, geometry.overlap_area_batched(ellipses[i],
                                                                            ellipses[k]))
    return out


def _pair_areas_per_group(g: int, i: np.ndarray, k: np.ndarray, area: np.ndarray
                          ) -> np.ndarray:
    """(G,) per group the summed ``area`` of the pairs ``(i, k)`` it is part of."""
    out = np.zeros(g)
    if len(area):
        out += np.bincount(i, weights=area, minlength=g) + np.bincount(k, weights=area,
                                                                      minlength=g)
    return out


def group_terms(
    distance_before: np.ndarray,
    distance_after: np.ndarray,
    overlap_areas: np.ndarray,
    dt: float,
    robot_rewards: np.ndarray,
    group_of: np.ndarray,
) -> np.ndarray:
    """Per-group terms, (G, 3) float64 in ``GROUP_TERMS`` order.

    Parameters
    ----------
    distance_before, distance_after : (G,) distance of the centre to the goal before and
        after the step (m).
    overlap_areas : (G,) intersection area with the other groups (``group_overlap_areas``).
    dt : step length (s).
    robot_rewards : (N,) the robots' weighted rewards this step.
    group_of : (N,) group of each robot.
    """
    g = len(distance_before)
    sizes = np.bincount(group_of, minlength=g)
    out = np.empty((g, len(GROUP_TERMS)))
    out[:, 0] = distance_before - distance_after
    out[:, 1] = overlap_areas * dt
    out[:, 2] = np.bincount(group_of, weights=robot_rewards, minlength=g) / np.maximum(sizes, 1)
    return out


def weighted_sum(terms: np.ndarray, names: tuple[str, ...], weights: Mapping[str, float]
                 ) -> np.ndarray:
    """``terms @ w``: the rewards (A,) from terms (A, T) named ``names``."""
    return terms @ np.array([weights[name] for name in names])
