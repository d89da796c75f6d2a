"""Robots pinned against a wall (docs/design.md section 10.2): hand-built cases of
``MetricsTracker.pinned``, the episode statistics ``pinned_fraction`` and
``pinned_longest``, and the sim's robots pulled towards an ellipse beyond a wall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_envs import SwarmSim
from swarm_envs.metrics import MetricsTracker

NO_PAIRS = np.empty((0, 2), dtype=np.int64)
R = 0.2
# one wall: the segment x = 0 from y = -5 to y = 5, free space on either side
WALL = np.array([[[0.0, -5.0], [0.0, 5.0]]])


def _tracker(n: int, n_worlds: int | None = None, **kw) -> MetricsTracker:
    # dt 0.5, top speed 1: the slow speed is 0.1 m/s; with the averages' time constant
    # equal to dt, the mean velocities are those of the step
    kw = {"pin_gap": R, "pin_smoothing": 0.5, **kw}
    return MetricsTracker(np.zeros(n, dtype=np.int64), 1, 0.5, 1.0, R, n_worlds=n_worlds,
                          segments=WALL, **kw)


def _update(tr: MetricsTracker, positions, velocities, commanded, at_goal=None) -> dict:
    rows = len(positions)
    b = tr.n_worlds
    return tr.update(
        positions=np.asarray(positions, float), velocities=np.asarray(velocities, float),
        commanded=np.asarray(commanded, float), passed=np.zeros(rows, bool),
        at_goal=np.zeros(rows, bool) if at_goal is None else np.asarray(at_goal, bool),
        inside_own=np.ones(rows, bool), contact_pairs=NO_PAIRS, stalled=np.zeros(rows, bool),
        overlap_area=np.zeros(b) if tr.batched else 0.0,
        clearance=np.full(b, math.inf) if tr.batched else math.inf)


# (position, velocity, commanded velocity, at goal, pinned): the body touches the wall
# at x = R
CASES = {
    "pressed into the wall at rest": ((R, 0.0), (0.0, 0.0), (-1.0, 0.0), False, True),
    "pressed, leaning along it": ((R, 1.0), (0.0, 0.02), (-0.5, 0.5), False, True),
    "within one radius of it": ((1.9 * R, 2.0), (0.0, 0.0), (-0.3, 0.0), False, True),
    "pressed into the wall's end": ((0.1, 5.0 + 0.15), (0.0, 0.0), (-0.3, -0.3), False, True),
    "sliding along it": ((R, -1.0), (0.0, 0.5), (-0.3, 0.5), False, False),
    "slow, asking to slide along it": ((R, -2.0), (0.0, 0.05), (0.0, 0.3), False, False),
    "moving away": ((R, -3.0), (0.05, 0.0), (0.5, 0.0), False, False),
    "leaning in below the slow speed": ((R, -4.0), (0.0, 0.0), (-0.09, 0.0), False, False),
    "far from walls": ((3.0, 0.0), (0.0, 0.0), (-1.0, 0.0), False, False),
    "just beyond one radius": ((2.1 * R, 3.0), (0.0, 0.0), (-1.0, 0.0), False, False),
    "beyond the wall's end": ((-0.1, 5.0 + 2 * R), (0.0, 0.0), (0.0, -1.0), False, False),
    "pressed in at its goal": ((-R, 0.5), (0.0, 0.0), (1.0, 0.0), True, False),
}


def test_hand_built_cases() -> None:
    pos, vel, cmd, goal, want = (np.array(col) for col in zip(*CASES.values(), strict=True))
    tr = _tracker(len(CASES))
    out = _update(tr, pos, vel, cmd, goal)
    got = dict(zip(CASES, tr.pinned(~goal & (np.hypot(*vel.T) < 0.1), pos, cmd),
                   strict=True))
    assert got == dict(zip(CASES, want.tolist(), strict=True))
    assert out["pinned_fraction"] == pytest.approx(want.sum() / len(CASES))


def test_either_side_of_a_wall_and_a_polygon_corner() -> None:
    # a unit square obstacle: a robot at its corner pushing diagonally in, one at its
    # left face pushing right, one at the face pushing along it
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    segments = np.stack([square, np.roll(square, -1, axis=0)], axis=1)
    tr = MetricsTracker(np.zeros(3, dtype=np.int64), 1, 0.5, 1.0, R, segments=segments,
                        pin_gap=R)
    d = R / math.sqrt(2.0)
    pos = np.array([[1.0 + d, 1.0 + d], [-R, 0.5], [-R, 0.2]])
    cmd = np.array([[-0.2, -0.2], [0.5, 0.0], [0.0, 0.5]])
    got = tr.pinned(np.ones(3, bool), pos, cmd)
    np.testing.assert_array_equal(got, [True, True, False])


def test_without_segments_or_commands_nothing_is_pinned() -> None:
    pos, vel, cmd = [[R, 0.0]], [[0.0, 0.0]], [[-1.0, 0.0]]
    bare = MetricsTracker(np.zeros(1, dtype=np.int64), 1, 0.5, 1.0, R)
    assert _update(bare, pos, vel, cmd)["pinned_fraction"] == 0.0
    tr = _tracker(1)
    assert not tr.pinned(np.ones(1, bool), np.array(pos, float), None).any()
    assert _update(tr, pos, vel, cmd)["pinned_fraction"] == 1.0


def test_longest_stretch_and_fraction_over_an_episode() -> None:
    tr = _tracker(2)
    pressed, free = ((R, 0.0), (0.0, 0.0), (-1.0, 0.0)), ((3.0, 0.0), (0.0, 0.0), (-1.0, 0.0))
    # robot 0 pinned in steps 1-3 and 5; robot 1 in steps 2-3
    plan = [(pressed, free), (pressed, pressed), (pressed, pressed), (free, free),
            (pressed, free)]
    for a, b in plan:
        _update(tr, *(np.array([x, y]) for x, y in zip(a, b, strict=True)))
    s = tr.summary()
    assert s["pinned_longest"] == 3
    assert s["pinned_fraction"] == pytest.approx(6 / 10)
    tr.reset()
    assert tr.summary()["pinned_longest"] == 0
    assert math.isnan(tr.summary()["pinned_fraction"])


def test_worlds_count_apart_and_reset_apart() -> None:
    tr = _tracker(1, n_worlds=2)
    pos, vel = np.array([[R, 0.0], [R, 0.0]]), np.zeros((2, 2))
    for _ in range(2):
        out = _update(tr, pos, vel, [[-1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(out["pinned_fraction"], [1.0, 0.0])
    _update(tr, pos, vel, [[-1.0, 0.0], [-1.0, 0.0]])
    assert [w["pinned_longest"] for w in tr.summary()] == [3, 1]
    tr.reset(worlds=[0])
    _update(tr, pos, vel, [[-1.0, 0.0], [-1.0, 0.0]])
    assert [w["pinned_longest"] for w in tr.summary()] == [1, 2]


def test_a_robot_jittering_against_the_wall_is_held_one_sliding_along_it_is_not() -> None:
    # dt 0.05, averages over 0.5 s: robot 0 bounces off the wall and back (+-0.3 m/s in
    # turn, asking for 0.5 m/s into it on the way in and 0.1 m/s out of it on the way
    # out), robot 1 slides along it at 0.3 m/s, pushing into it
    tr = MetricsTracker(np.zeros(2, dtype=np.int64), 1, 0.05, 1.0, R, segments=WALL)
    assert tr.pin_gap == pytest.approx(R + 0.05)
    pos = np.array([[R, 0.0], [R, 2.0]])
    for k in range(60):
        sign = 1.0 if k % 2 else -1.0
        vel = np.array([[0.3 * sign, 0.0], [0.0, 0.3]])
        cmd = np.array([[-0.5 if sign < 0 else 0.1, 0.0], [-0.5, 0.3]])
        out = _update(tr, pos, vel, cmd)
    assert tr.summary()["pinned_longest"] >= 40
    assert out["pinned_fraction"] == 0.5
    # robot 0's last command points out of the wall: the step alone would not count it
    assert tr.pinned(np.ones(2, bool), pos, cmd).tolist() == [False, True]


@pytest.mark.parametrize("kwargs, match", [
    ({"segments": np.zeros((2, 2))}, "segments"),
    ({"segments": np.full((1, 2, 2), np.nan)}, "segments"),
    ({"pin_gap": 0.0}, "pin_gap"),
    ({"pin_smoothing": -1.0}, "pin_smoothing"),
])
def test_bad_constructor_arguments_name_the_culprit(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MetricsTracker(np.zeros(1, dtype=np.int64), 1, 0.5, 1.0, R, **kwargs)


def test_bad_commanded_is_rejected_before_anything_changes() -> None:
    tr = _tracker(1)
    with pytest.raises(ValueError, match="commanded"):
        _update(tr, [[R, 0.0]], [[0.0, 0.0]], [[np.nan, 0.0]])
    assert tr.steps == 0


def test_robots_pulled_towards_an_ellipse_beyond_the_arena_wall_are_pinned() -> None:
    # the groups track without the confinement: group 0 driven out through the left
    # wall, its robots pile against it
    sim = SwarmSim("headon", n_robots=20, group={"confine": "never"})
    sim.reset(0)
    push = np.zeros((2, 2))
    push[0] = [-2.0, 0.0]
    for _ in range(500):
        out = sim.step(group_actions=push)
    s = sim.summary()
    assert s["pinned_longest"] >= 100
    assert out.metrics["pinned_fraction"] > 0.0
    xmin = sim.scenario.arena[0]
    pinned = sim.tracker._pinned_run > 0
    assert pinned.any()
    assert (sim.positions[pinned, 0] < xmin + 2.0 * sim.radius + 0.05).all()


def test_the_walls_share_of_f_r_does_not_hide_a_pinned_robot() -> None:
    # with the robots' wall terms on, the part of the command into a wall is removed;
    # what the robot level asked for (the pull into an ellipse beyond the wall) still
    # counts: group 0's ellipse parked behind the upper stub of bottleneck's wall
    sim = SwarmSim("bottleneck", n_robots=20, wall_repulsion=True, group={"confine": "never"})
    sim.reset(0)
    e = sim.ellipses.copy()
    e[0, :2] = [4.0, 5.0]
    sim.ellipses = e
    for _ in range(500):
        sim.step(group_actions=np.zeros((2, 2)))
    assert sim.summary()["pinned_longest"] >= 100
