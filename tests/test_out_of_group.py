"""``out_of_group_fraction`` and ``out_of_group_longest``: robots outside their own
group's ellipse, per step and over an episode (hand-checked cases)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_envs import SwarmSim
from swarm_envs.metrics import MetricsTracker

NO_PAIRS = np.empty((0, 2), dtype=np.int64)


def _update(tracker: MetricsTracker, inside: list[int]) -> dict:
    n = len(inside)
    batched = tracker.batched
    return tracker.update(
        velocities=np.ones((n, 2)), passed=np.zeros(n, bool), at_goal=np.zeros(n, bool),
        inside_own=np.array(inside, dtype=bool), contact_pairs=NO_PAIRS,
        stalled=np.zeros(n, bool),
        overlap_area=np.zeros(tracker.n_worlds) if batched else 0.0,
        clearance=np.full(tracker.n_worlds, math.inf) if batched else math.inf)


def test_fraction_per_step_and_the_longest_stretch() -> None:
    tr = MetricsTracker(np.array([0, 0, 1, 1]), 2, 0.1, 1.0, 0.2)
    steps = [[1, 1, 1, 0], [1, 0, 1, 0], [1, 1, 1, 1], [1, 0, 1, 1]]
    fractions = [_update(tr, s)["out_of_group_fraction"] for s in steps]
    assert fractions == [0.25, 0.5, 0.0, 0.25]
    s = tr.summary()
    assert s["out_of_group_fraction"] == pytest.approx(0.25)
    # robot 3 was out in steps 1-2; robot 1 in steps 2 and 4, one step each time
    assert s["out_of_group_longest"] == 2


def test_a_stretch_still_running_counts() -> None:
    tr = MetricsTracker(np.array([0, 0]), 1, 0.1, 1.0, 0.2)
    for inside in ([0, 1], [1, 1], [1, 0], [1, 0], [1, 0]):
        _update(tr, inside)
    assert tr.summary()["out_of_group_longest"] == 3
    assert tr.summary()["out_of_group_fraction"] == pytest.approx(4 / 10)


def test_before_any_update() -> None:
    s = MetricsTracker(np.array([0, 1]), 2, 0.1, 1.0, 0.2).summary()
    assert math.isnan(s["out_of_group_fraction"])
    assert s["out_of_group_longest"] == 0


def test_worlds_count_apart_and_reset_apart() -> None:
    tr = MetricsTracker(np.array([0, 1]), 2, 0.1, 1.0, 0.2, n_worlds=2)
    # world 0 robot 0 out for 2 steps; world 1 robot 3 out for 3 steps
    for inside in ([0, 1, 1, 0], [0, 1, 1, 0], [1, 1, 1, 0]):
        out = _update(tr, inside)
    np.testing.assert_array_equal(out["out_of_group_fraction"], [0.0, 0.5])
    assert [w["out_of_group_longest"] for w in tr.summary()] == [2, 3]
    tr.reset(worlds=[1])
    assert tr.summary(1)["out_of_group_longest"] == 0
    assert tr.summary(0)["out_of_group_longest"] == 2
    # world 0's run goes on where it was; world 1's starts anew
    _update(tr, [1, 0, 1, 0])
    _update(tr, [1, 0, 1, 0])
    _update(tr, [1, 0, 1, 1])
    assert [w["out_of_group_longest"] for w in tr.summary()] == [3, 2]


def test_the_sim_reports_the_robots_outside_their_ellipse() -> None:
    sim = SwarmSim("crossing", n_robots=8, n_groups=4)
    sim.reset(0)
    assert sim.reset_metrics()["out_of_group_fraction"] == 0.0
    out = None
    for _ in range(5):
        out = sim.step()
    assert out.metrics["out_of_group_fraction"] == pytest.approx(1.0 - out.metrics["cohesion"])
    # move group 0's ellipse to the far side of the arena: its two robots are outside
    ellipses = sim.ellipses.copy()
    ellipses[0, :2] *= -1.0
    sim.ellipses = ellipses
    out = sim.step()
    assert out.metrics["out_of_group_fraction"] == pytest.approx(2 / 8)
    assert sim.summary()["out_of_group_longest"] >= 1


def test_captured_is_outside_the_own_ellipse_and_inside_another() -> None:
    tr = MetricsTracker(np.array([0, 0, 1]), 2, 0.1, 1.0, 0.2)
    n = 3

    def update(inside: list[int], other: list[int]) -> dict:
        return tr.update(
            velocities=np.ones((n, 2)), passed=np.zeros(n, bool), at_goal=np.zeros(n, bool),
            inside_own=np.array(inside, bool), inside_other=np.array(other, bool),
            contact_pairs=NO_PAIRS, stalled=np.zeros(n, bool), overlap_area=0.0,
            clearance=math.inf)

    # robot 0: outside and in the other group (captured) twice, then outside alone;
    # robot 1: in both ellipses (not captured); robot 2: outside, in no other
    steps = [([0, 1, 0], [1, 1, 0]), ([0, 1, 0], [1, 1, 0]), ([0, 1, 0], [0, 1, 0])]
    got = [update(*s)["captured_fraction"] for s in steps]
    assert got == [pytest.approx(1 / 3), pytest.approx(1 / 3), 0.0]
    s = tr.summary()
    assert s["captured_fraction"] == pytest.approx(2 / 9)
    assert s["captured_longest"] == 2
    assert s["out_of_group_longest"] == 3


def test_the_sim_reports_robots_captured_by_another_group() -> None:
    sim = SwarmSim("crossing", n_robots=8, n_groups=4)
    sim.reset(0)
    assert sim.reset_metrics()["captured_fraction"] == 0.0
    # group 1's ellipse over group 0's robots, group 0's far away: group 0's two robots
    # are captured, group 1's (outside their moved ellipse, in no other) are not
    ellipses = sim.ellipses.copy()
    ellipses[1] = ellipses[0]
    ellipses[0, :2] = [0.0, 0.0]
    sim.ellipses = ellipses
    assert sim.reset_metrics()["captured_fraction"] == pytest.approx(2 / 8)
    out = sim.step()
    assert out.metrics["captured_fraction"] == pytest.approx(2 / 8)
    assert out.metrics["out_of_group_fraction"] == pytest.approx(4 / 8)
