"""``out_of_group_fraction`` and ``out_of_group_longest``: robots outside their own
group's ellipse, per step and over an episode (hand-checked cases), and the catch-up
that lets them back in (``GroupGains.catch_up``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_envs import SwarmSim, control, geometry
from swarm_envs.control import GroupGains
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


# --------------------------------------------------------------------------- catch-up
def test_catch_up_factor_slows_exactly_the_groups_with_a_robot_outside() -> None:
    outside = np.array([False, True, False, False, False, True])
    group_of = np.array([0, 0, 1, 1, 2, 3])
    got = control.catch_up_factor(outside, group_of, 5, 0.8)
    # group 4 has no robots: it keeps its cap
    np.testing.assert_array_equal(got, [0.8, 1.0, 1.0, 0.8, 1.0])
    np.testing.assert_array_equal(control.catch_up_factor(~outside, group_of, 5, 1.0),
                                  np.ones(5))


def test_catch_up_must_be_a_fraction() -> None:
    for bad in (0.0, -0.5, 1.5, float("nan")):
        with pytest.raises(ValueError, match="catch_up"):
            GroupGains(catch_up=bad)
    assert GroupGains().catch_up == 1.0
    # the scenarios' groups wait under sliding contacts, not under stall (docs/design.md
    # section 4.5)
    assert SwarmSim("crossing", n_robots=8, n_groups=4).group_gains.catch_up == 0.8
    assert SwarmSim("crossing", n_robots=8, n_groups=4,
                    contact="stall").group_gains.catch_up == 1.0


def _group_speeds_with_group_0_ahead(catch_up: float, steps: int
                                     ) -> tuple[np.ndarray, np.ndarray, float]:
    """Group speeds over ``steps`` of crossing after group 0's ellipse is moved 3 m ahead
    of its robots, towards the arena's centre, and driven on there at full acceleration
    (the others held); and per step whether a robot of each group was outside before."""
    sim = SwarmSim("crossing", n_robots=8, n_groups=4, group={"catch_up": catch_up})
    sim.reset(0)
    e = sim.ellipses.copy()
    ahead = -e[0, :2] / np.linalg.norm(e[0, :2])
    e[0, :2] += 3.0 * ahead
    sim.ellipses = e
    actions = np.zeros((sim.n_groups, 2))
    actions[0] = sim.group_gains.max_accel * ahead
    speeds, waiting = [], []
    for _ in range(steps):
        phi = geometry.radial_distance(sim.positions, sim.ellipses[sim.group_of])
        out = np.zeros(sim.n_groups, dtype=bool)
        np.logical_or.at(out, sim.group_of, phi > 0.0)
        waiting.append(out)
        sim.step(group_actions=actions)
        speeds.append(np.linalg.norm(sim.group_velocities, axis=1))
    return np.array(speeds), np.array(waiting), sim.group_max_speed


def test_a_group_moves_at_the_slowed_cap_while_one_of_its_robots_is_outside() -> None:
    speeds, waiting, cap = _group_speeds_with_group_0_ahead(0.8, 30)
    assert waiting[:, 0].all()
    assert np.all(speeds <= np.where(waiting, 0.8, 1.0) * cap + 1e-12)
    assert speeds[-1, 0] == pytest.approx(0.8 * cap)
    free, _, _ = _group_speeds_with_group_0_ahead(1.0, 30)
    assert free[-1, 0] == pytest.approx(cap)


def test_catch_up_changes_nothing_while_every_robot_is_inside() -> None:
    def run(catch_up: float) -> tuple[np.ndarray, float]:
        sim = SwarmSim("headon", n_robots=20, group={"catch_up": catch_up})
        sim.reset(3)
        for _ in range(300):
            sim.step()
        return sim.positions.copy(), sim.summary()["out_of_group_fraction"]

    slowed, outside = run(0.8)
    assert outside == 0.0
    np.testing.assert_array_equal(slowed, run(1.0)[0])
