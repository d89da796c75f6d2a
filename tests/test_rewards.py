"""Specification of swarm_envs/rewards.py: each term and the weighting on hand-checked
cases, and the terms of a batched sim world by world against independent computations
(docs/design.md section 12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_envs import rewards as rw
from swarm_envs.metrics import RobotEvents
from swarm_envs.sim import SwarmSim


def _events(contacts, slow, arrived, at_goal=None):
    at_goal = arrived if at_goal is None else at_goal
    return RobotEvents(np.array(contacts, float), np.array(slow), np.array(arrived),
                       np.array(at_goal))


# ----------------------------------------------------------------------------- the terms
def test_robot_terms_by_hand():
    """progress = before - after (m); contact, stall and arrival are the step's events;
    time is 1 while not at the goal (the third robot arrived, the fourth arrived earlier)."""
    terms = rw.robot_terms(np.array([3.0, 2.0, 1.0, 0.0]), np.array([2.5, 2.0, 1.5, 0.0]),
                           _events([1, 0, 2, 0], [False, True, False, False],
                                   [False, False, True, False], [False, False, True, True]))
    assert rw.ROBOT_TERMS == ("progress", "contact", "stall", "arrival", "time")
    np.testing.assert_array_equal(terms, [[0.5, 1, 0, 0, 1], [0.0, 0, 1, 0, 1],
                                          [-0.5, 2, 0, 1, 0], [0.0, 0, 0, 0, 0]])


def test_group_terms_by_hand():
    """group_progress = before - after, overlap = area * dt, robot_mean = the mean of the
    group's robots' rewards (0 for a group without robots), group_time = 1 while one of
    its robots is not at its goal (group 0: one of two is; group 1: both are there; group
    2 has no robot)."""
    terms = rw.group_terms(np.array([4.0, 1.0, 2.0]), np.array([3.0, 1.5, 2.0]),
                           np.array([0.5, 0.5, 0.0]), 0.1, np.array([1.0, 2.0, 3.0, 5.0]),
                           np.array([0, 0, 1, 1]), np.array([True, False, True, True]))
    assert rw.GROUP_TERMS == ("group_progress", "overlap", "robot_mean", "group_time")
    np.testing.assert_allclose(terms, [[1.0, 0.05, 1.5, 1.0], [-0.5, 0.05, 4.0, 0.0],
                                       [0.0, 0.0, 0.0, 0.0]], rtol=0, atol=1e-15)


def test_weights_default_override_and_refusals():
    assert rw.resolve_weights() == rw.DEFAULT_WEIGHTS
    # the time terms are off by default: the default reward is the one without them
    assert rw.DEFAULT_WEIGHTS == {"progress": 1.0, "contact": -0.5, "stall": -0.01,
                                  "arrival": 2.0, "time": 0.0, "group_progress": 1.0,
                                  "overlap": -0.05, "robot_mean": 1.0, "group_time": 0.0}
    w = rw.resolve_weights({"stall": -1, "overlap": 0.0})
    assert w == {**rw.DEFAULT_WEIGHTS, "stall": -1.0, "overlap": 0.0}
    assert isinstance(w["stall"], float)
    for bad, match in [({"speed": 1.0}, "unknown term 'speed'"),
                       ({"progress": True}, r"reward_weights\['progress'\] must be a real"),
                       ({"progress": "1"}, r"reward_weights\['progress'\] must be a real"),
                       ({"arrival": math.inf}, r"reward_weights\['arrival'\] must be finite"),
                       ([("progress", 1.0)], "must be a dict")]:
        with pytest.raises(ValueError, match=match):
            rw.resolve_weights(bad)
    assert rw.DEFAULT_WEIGHTS["progress"] == 1.0  # the defaults are never changed


# ---------------------------------------------------------------- a sim, world by world
def _lens(r: float, d: float) -> float:
    """Intersection area of two disks of radius r whose centres are d apart."""
    return 2 * r * r * math.acos(d / (2 * r)) - d / 2 * math.sqrt(4 * r * r - d * d)


WEIGHTS = {"progress": 1.5, "contact": -0.5, "stall": -0.25, "arrival": 3.0, "time": -0.02,
           "group_progress": 2.0, "overlap": -0.1, "robot_mean": 0.5, "group_time": -0.03}


def test_the_terms_of_a_batched_sim_world_by_world():
    """Two worlds of the head-on scenario: progress from the distances to the own goals
    before and after the step, the events of the step's record, each reward the weighted
    sum of its terms; the groups' overlap only in the world whose groups overlap (two
    circles 1 m apart: the lens area), robot_mean per group of that world; resetting one
    world restarts its distances only."""
    sim = SwarmSim("headon", n_worlds=2, n_robots=6)
    sim.reset(0)
    rewards = rw.Rewards(sim, rw.resolve_weights(WEIGHTS), groups=True)
    # world 1's groups: two still circles of radius 2 m, centres 1 m apart
    e = sim.ellipses.copy()
    e[2:4] = [[0.0, 0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 0.0, 2.0, 2.0]]
    sim.ellipses = e
    gvel = sim.group_velocities.copy()
    gvel[2:4] = 0.0
    sim.group_velocities = gvel
    rewards.reset()

    def norms(a, b):
        return np.array([math.hypot(*(p - q)) for p, q in zip(a, b, strict=True)])

    robots_before = norms(sim.robot_goals, sim.positions)
    groups_before = norms(sim.group_goals, sim.ellipses[:, :2])
    actions = np.zeros((4, 2))
    actions[:2] = sim.scripted_group_actions()[:2]
    out = sim.step(group_actions=actions)
    step = rewards.step(out)

    progress = robots_before - norms(sim.robot_goals, sim.positions)
    assert np.abs(progress).max() > 0
    np.testing.assert_allclose(step.robot_terms[:, 0], progress, rtol=0, atol=1e-12)
    ev = out.events
    np.testing.assert_array_equal(step.robot_terms[:, 1:],
                                  np.stack([ev.contacts_begun, ev.slow, ev.arrived,
                                            ~ev.at_goal], 1))
    for i in range(12):
        want = sum(WEIGHTS[t] * step.robot_terms[i, k] for k, t in enumerate(rw.ROBOT_TERMS))
        assert step.robot_rewards[i] == pytest.approx(want, abs=1e-12)

    g = step.group_terms
    np.testing.assert_allclose(g[:, 0], groups_before - norms(sim.group_goals,
                                                              sim.ellipses[:, :2]),
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(g[2:4, 0], 0.0)  # world 1's groups did not move
    np.testing.assert_array_equal(g[:2, 1], 0.0)  # world 0's groups are apart
    # the metric's area samples 1024 points: within 2 % of an overlap this large
    np.testing.assert_allclose(g[2:4, 1], _lens(2.0, 1.0) * sim.dt, rtol=0.02)
    for j in range(4):
        mine = step.robot_rewards[sim.group_of == j]
        assert len(mine) == 3 and g[j, 2] == pytest.approx(mine.mean(), abs=1e-12)
        assert g[j, 3] == float(not ev.at_goal[sim.group_of == j].all())
    for j in range(4):
        want = sum(WEIGHTS[t] * g[j, k] for k, t in enumerate(rw.GROUP_TERMS))
        assert step.group_rewards[j] == pytest.approx(want, abs=1e-12)

    # world 1 starts again; world 0 carries on from the step's distances
    world0_before = norms(sim.robot_goals, sim.positions)[:6]
    sim.reset(7, worlds=[1])
    rewards.reset(np.array([False, True]))
    world1_before = norms(sim.robot_goals, sim.positions)[6:]
    step = rewards.step(sim.step())
    after = norms(sim.robot_goals, sim.positions)
    np.testing.assert_allclose(step.robot_terms[:6, 0], world0_before - after[:6], atol=1e-12)
    np.testing.assert_allclose(step.robot_terms[6:, 0], world1_before - after[6:], atol=1e-12)


def test_without_group_rewards_there_are_no_group_terms():
    sim = SwarmSim("headon", n_robots=6)
    sim.reset(0)
    rewards = rw.Rewards(sim, rw.resolve_weights(), groups=False)
    rewards.reset()
    step = rewards.step(sim.step())
    assert step.group_rewards is None and step.group_terms is None
    assert step.robot_terms.shape == (6, 5) and step.robot_rewards.shape == (6,)
