"""Hand-checked small cases for swarm_envs.metrics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarm_envs.metrics import STEP_KEYS, SUMMARY_KEYS, MetricsTracker, checkpoint_passed

NO_PAIRS = np.empty((0, 2), dtype=np.int64)


def make_tracker(group_of=(0, 0, 1), dt=0.5, max_speed=1.0, radius=0.2, **kw) -> MetricsTracker:
    return MetricsTracker(np.array(group_of), int(max(group_of)) + 1, dt, max_speed, radius, **kw)


def step(tracker: MetricsTracker, **kw) -> dict[str, float]:
    """Update with neutral defaults (robots moving at full speed, nothing happening)."""
    n = tracker.n_robots
    args = {
        "positions": np.zeros((n, 2)),
        "velocities": np.tile([1.0, 0.0], (n, 1)),
        "passed": np.zeros(n, bool),
        "at_goal": np.zeros(n, bool),
        "inside_own": np.ones(n, bool),
        "contact_pairs": NO_PAIRS,
        "stalled": np.zeros(n, bool),
        "overlap_area": 0.0,
        "clearance": math.inf,
    }
    for key, value in kw.items():
        args[key] = np.asarray(value) if isinstance(value, (list, tuple)) else value
    return tracker.update(**args)


def same_summary(a: dict, b: dict) -> bool:
    """Dict equality where NaN equals NaN (unset averages are NaN)."""

    def norm(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v

    return {k: norm(v) for k, v in a.items()} == {k: norm(v) for k, v in b.items()}


def bools(*flags: int) -> np.ndarray:
    return np.array(flags, dtype=bool)


# ------------------------------------------------------------------------- checkpoint


def test_checkpoint_sign_convention():
    # Group starts at (1, 1) heading +x, checkpoint 2 m along: the line x = 3.
    pos = np.array([[2.9, 5.0], [3.0, -7.0], [3.1, 1.0], [-10.0, 1.0]])
    got = checkpoint_passed(
        pos, np.tile([1.0, 1.0], (4, 1)), np.tile([1.0, 0.0], (4, 1)), np.full(4, 2.0)
    )
    # Only the along-direction coordinate matters; exactly on the line counts as passed.
    assert got.tolist() == [False, True, True, False]
    assert got.dtype == np.bool_


def test_checkpoint_per_robot_directions_and_broadcast():
    # Two robots of opposite groups heading -x and +y, each from its own origin.
    pos = np.array([[-4.0, 0.0], [0.0, 1.0]])
    origin = np.array([[0.0, 0.0], [0.0, 0.0]])
    direction = np.array([[-1.0, 0.0], [0.0, 1.0]])
    assert checkpoint_passed(pos, origin, direction, np.array([3.0, 3.0])).tolist() == [
        True,
        False,
    ]
    # A shared origin / direction / distance broadcasts to every robot.
    assert checkpoint_passed(pos, [0.0, 0.0], [0.0, 1.0], 1.0).tolist() == [False, True]


def test_checkpoint_bad_input():
    pos = np.zeros((3, 2))
    ok_o, ok_d, ok_s = np.zeros((3, 2)), np.tile([1.0, 0.0], (3, 1)), np.ones(3)
    with pytest.raises(ValueError, match="positions"):
        checkpoint_passed(np.zeros((3, 3)), ok_o, ok_d, ok_s)
    with pytest.raises(ValueError, match="origin"):
        checkpoint_passed(pos, np.zeros((2, 2)), ok_d, ok_s)
    with pytest.raises(ValueError, match="direction"):
        checkpoint_passed(pos, ok_o, np.tile([2.0, 0.0], (3, 1)), ok_s)
    with pytest.raises(ValueError, match="distance"):
        checkpoint_passed(pos, ok_o, ok_d, np.ones(4))
    with pytest.raises(ValueError, match="positions"):
        checkpoint_passed(np.full((3, 2), np.nan), ok_o, ok_d, ok_s)


# ------------------------------------------------------------------------- paper time


def test_paper_time_scripted_with_latch():
    tr = make_tracker()
    # Robots pass at iterations 2, 5, 3. Robot 0 drops back behind the line at
    # iterations 4-5 (a jostle) but stays passed.
    script = {
        1: (0, 0, 0),
        2: (1, 0, 0),
        3: (1, 0, 1),
        4: (0, 0, 1),
        5: (0, 1, 1),
        6: (0, 1, 1),
    }
    fractions = []
    for k in range(1, 7):
        out = step(tr, passed=bools(*script[k]))
        fractions.append(out["passed_fraction"])
        s = tr.summary()
        if k < 5:
            assert s["censored"] is True
            assert s["paper_time"] == k
        else:
            assert s["censored"] is False
            assert s["paper_time"] == 5
    assert fractions == [0.0, 1 / 3, 2 / 3, 2 / 3, 1.0, 1.0]
    s = tr.summary()
    assert s["n_not_passed"] == 0
    assert tr.pass_iteration.tolist() == [2, 5, 3]
    # Group 0 = robots 0, 1 (last at 5); group 1 = robot 2 (at 3).
    assert s["paper_time_per_group"] == [5, 3]
    assert s["n_not_passed_per_group"] == [0, 0]


def test_paper_time_censored_and_not_passed():
    tr = make_tracker()
    for _ in range(4):
        step(tr, passed=bools(0, 0, 1))
    s = tr.summary()
    assert s["paper_time"] == 4
    assert s["censored"] is True
    assert s["n_not_passed"] == 2
    assert s["paper_time_per_group"] == [4, 1]
    assert s["n_not_passed_per_group"] == [2, 0]


# ------------------------------------------------------------------------- contacts


def test_contact_begins_count_once_per_touch():
    tr = make_tracker(group_of=(0, 0, 0, 0))
    seq = [
        ([[0, 1]], 1, 1),  # touch
        ([[1, 0], [0, 1]], 0, 1),  # still touching (order and duplicates don't matter)
        ([[0, 1], [2, 3]], 1, 2),  # a second pair starts
        (NO_PAIRS, 0, 0),  # everyone apart
        ([[0, 1]], 1, 1),  # touch again: a new begin
        ([], 0, 0),  # an empty list is accepted
    ]
    for pairs, begun, now in seq:
        out = step(tr, contact_pairs=np.asarray(pairs))
        assert out["contacts_begun"] == begun
        assert out["contacts"] == now
        assert out["intergroup_contacts_begun"] == 0
    s = tr.summary()
    assert s["collisions"] == 3
    assert s["intergroup_collisions"] == 0
    # 3 begins / (4 robots * 6 steps * 0.5 s / 60) = 3 / 0.2 = 15 per robot-minute.
    assert s["collisions_per_robot_minute"] == pytest.approx(15.0)


def test_intergroup_filter():
    tr = make_tracker(group_of=(0, 0, 1, 1))
    out = step(tr, contact_pairs=[[0, 1], [1, 2], [3, 0], [2, 3]])
    assert out["contacts_begun"] == 4
    assert out["intergroup_contacts_begun"] == 2  # (1, 2) and (0, 3)
    out = step(tr, contact_pairs=[[1, 2], [1, 3]])
    assert out["contacts_begun"] == 1
    assert out["intergroup_contacts_begun"] == 1  # (1, 3) is new; (1, 2) continues
    s = tr.summary()
    assert (s["collisions"], s["intergroup_collisions"]) == (5, 3)


# ------------------------------------------------------------------------- stall, accel


def test_stall_fraction_excludes_robots_at_goal():
    tr = make_tracker(group_of=(0, 0, 0, 1), max_speed=2.0)  # slow means speed < 0.2
    vel = np.array([[0.0, 0.0], [0.1, 0.1], [0.0, 0.3], [0.0, 0.0]])  # slow, slow, fast, slow
    out = step(tr, velocities=vel, at_goal=bools(0, 0, 0, 1))
    assert out["stall_fraction"] == 0.5  # robots 0 and 1; robot 3 is slow but at goal
    out = step(tr, velocities=vel, at_goal=bools(1, 0, 0, 1))
    assert out["stall_fraction"] == 0.25
    # Speed exactly at the threshold is not slow.
    out = step(tr, velocities=np.tile([0.2, 0.0], (4, 1)), at_goal=bools(0, 0, 0, 0))
    assert out["stall_fraction"] == 0.0
    assert tr.summary()["stall_fraction"] == pytest.approx(3 / 12)


def test_blocked_fraction_reports_stall_flag():
    tr = make_tracker(group_of=(0, 0, 1, 1))
    assert step(tr, stalled=bools(1, 0, 0, 1))["blocked_fraction"] == 0.5
    assert step(tr, stalled=bools(0, 0, 0, 0))["blocked_fraction"] == 0.0
    assert tr.summary()["blocked_fraction"] == 0.25


def test_mean_accel_from_velocity_sequence():
    tr = make_tracker(group_of=(0, 1), dt=0.5)
    v1 = np.array([[3.0, 4.0], [0.0, 0.0]])  # from rest: |dv| = 5, 0 -> mean 2.5 / 0.5 = 5
    v2 = np.array([[3.0, 4.0], [0.0, 1.0]])  # |dv| = 0, 1 -> 0.5 / 0.5 = 1
    v3 = np.array([[0.0, 0.0], [0.0, 1.0]])  # |dv| = 5, 0 -> 5
    got = [step(tr, velocities=v)["mean_accel"] for v in (v1, v2, v3)]
    assert got == pytest.approx([5.0, 1.0, 5.0])
    assert tr.summary()["smoothness"] == pytest.approx(11.0 / 3)
    # reset with the robots' initial velocities: the first step measures from them.
    tr.reset(velocities=v1)
    assert step(tr, velocities=v2)["mean_accel"] == pytest.approx(1.0)


# ------------------------------------------------------------------------- arrivals


def test_arrivals_makespan_success_and_throughput():
    tr = make_tracker(group_of=(0, 0, 1, 1), dt=0.5)
    # First arrivals at iterations 2, 4, 4, never; robot 0 leaves its goal afterwards.
    script = [(0, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0), (0, 1, 1, 0), (0, 1, 1, 0)]
    arrivals = [step(tr, at_goal=bools(*f))["arrivals"] for f in script]
    assert arrivals == [0, 1, 0, 2, 0]
    s = tr.summary()
    assert tr.arrival_iteration.tolist() == [2, 4, 4, 0]
    assert (s["makespan"], s["makespan_censored"]) == (5, True)
    assert s["n_arrived"] == 3
    assert s["mean_arrival_time"] == pytest.approx(10 / 3)
    assert s["success_rate"] == 0.5
    # k = 3 arrivals from t = 1.0 s to t = 2.0 s: (3 - 1) / 1.0 = 2 per second.
    assert s["throughput"] == pytest.approx(2.0)
    step(tr, at_goal=bools(0, 0, 0, 1))  # last robot arrives at iteration 6
    s = tr.summary()
    assert (s["makespan"], s["makespan_censored"]) == (6, False)
    assert s["success_rate"] == 0.25
    # k = 4 from 1.0 s to 3.0 s: 3 / 2 = 1.5.
    assert s["throughput"] == pytest.approx(1.5)


def test_sum_of_costs_and_throughput_over_the_makespan():
    """Arrivals at iterations 2, 4, 4 and never, then the last at 6: the sum of costs
    counts a robot still out at the steps run (a lower bound); arrivals per second over
    the makespan beside the span-based throughput."""
    tr = make_tracker(group_of=(0, 0, 1, 1), dt=0.5)
    for f in [(0, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0), (0, 1, 1, 0), (0, 1, 1, 0)]:
        step(tr, at_goal=bools(*f))
    s = tr.summary()
    assert s["sum_of_costs"] == 2 + 4 + 4 + 5
    # 3 arrivals over 5 steps of 0.5 s (censored: over the steps run)
    assert s["throughput_makespan"] == pytest.approx(3 / 2.5)
    step(tr, at_goal=bools(0, 0, 0, 1))
    s = tr.summary()
    assert s["sum_of_costs"] == 2 + 4 + 4 + 6
    # 4 arrivals over a makespan of 6 iterations = 3 s; the span-based one is 3 / 2 s
    assert s["throughput_makespan"] == pytest.approx(4 / 3.0)
    assert s["throughput"] == pytest.approx(1.5)


def test_arriving_together_late_beats_early_on_span_throughput_only():
    """Two robots arriving together at iteration 10 against two at 2 and 4: the span
    throughput favours the late pair, arrivals over the makespan the early one."""
    late, early = make_tracker(group_of=(0, 1), dt=1.0), make_tracker(group_of=(0, 1), dt=1.0)
    for k in range(1, 11):
        step(late, at_goal=bools(k >= 10, k >= 10))
        step(early, at_goal=bools(k >= 2, k >= 4))
    a, b = late.summary(), early.summary()
    assert a["throughput"] == pytest.approx(1.0) and b["throughput"] == pytest.approx(0.5)
    assert a["throughput_makespan"] == pytest.approx(0.2)
    assert b["throughput_makespan"] == pytest.approx(0.5)


def test_contacts_begun_counts_touches_and_blocked_moves_the_stall_flags():
    """Under stall the world's contact pairs hold touching pairs and blocked pairs:
    ``collisions`` counts both, ``contacts_begun`` only the pairs whose surface gap is
    below the tolerance (from the positions), ``blocked_moves`` the stall flags."""
    r = 0.2
    tr = make_tracker(group_of=(0, 0, 1), radius=r)  # tolerance 0.002
    apart = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]])  # gap 0.1 between 0 and 1
    touch = np.array([[0.0, 0.0], [0.401, 0.0], [5.0, 0.0]])  # gap 0.001
    # step 1: 1 blocked by 0 while 0.1 apart; step 2: they touch (the pair continues in
    # the world's list, so no new collision, but a touch begins); step 3: apart, 2 blocked
    # by a wall (no pair)
    step(tr, positions=apart, contact_pairs=[[0, 1]], stalled=bools(0, 1, 0))
    step(tr, positions=touch, contact_pairs=[[0, 1]])
    step(tr, positions=apart, stalled=bools(0, 0, 1))
    s = tr.summary()
    assert (s["collisions"], s["contacts_begun"], s["blocked_moves"]) == (1, 1, 2)
    # without positions every contact pair counts as touching
    tr = make_tracker(group_of=(0, 0, 1), radius=r)
    args = {"velocities": np.zeros((3, 2)), "passed": bools(0, 0, 0),
            "at_goal": bools(0, 0, 0), "inside_own": bools(1, 1, 1),
            "stalled": bools(0, 1, 0), "overlap_area": 0.0, "clearance": 0.1}
    tr.update(contact_pairs=np.array([[0, 1]]), **args)
    assert (tr.summary()["contacts_begun"], tr.summary()["collisions"]) == (1, 1)


def test_contacts_begun_per_world_and_reset_of_one_world():
    """Two worlds: a touch begun in each is counted in its own world; resetting world 0
    forgets its touching pairs only (a pair still touching in world 1 does not count
    again)."""
    tr = MetricsTracker(np.array([0, 1]), 2, 0.5, 1.0, 0.2, n_worlds=2)
    pos = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, 0.0], [0.4, 0.0]])
    args = {"velocities": np.zeros((4, 2)), "passed": np.zeros(4, bool),
            "at_goal": np.zeros(4, bool), "inside_own": np.ones(4, bool),
            "stalled": np.zeros(4, bool), "overlap_area": np.zeros(2),
            "clearance": np.zeros(2), "positions": pos}
    pairs = np.array([[0, 1], [2, 3]])
    tr.update(contact_pairs=pairs, **args)
    assert [s["contacts_begun"] for s in tr.summary()] == [1, 1]
    tr.reset(worlds=[0])
    tr.update(contact_pairs=pairs, **args)
    assert [s["contacts_begun"] for s in tr.summary()] == [1, 1]


def test_throughput_edge_cases():
    tr = make_tracker(group_of=(0, 0, 1), dt=0.25)
    step(tr, at_goal=bools(1, 0, 0))
    assert math.isnan(tr.summary()["throughput"])  # one arrival: no rate
    tr.reset()
    step(tr, at_goal=bools(1, 1, 1))
    # All three in one step: span floored at dt, (3 - 1) / 0.25 = 8.
    assert tr.summary()["throughput"] == pytest.approx(8.0)


# ------------------------------------------------------------------------- other terms


def test_cohesion_overlap_and_clearance():
    tr = make_tracker(group_of=(0, 0, 1, 1), dt=0.5)
    out = step(tr, inside_own=bools(1, 1, 1, 0), overlap_area=2.0, clearance=0.3)
    assert (out["cohesion"], out["overlap_area"], out["min_clearance"]) == (0.75, 2.0, 0.3)
    step(tr, inside_own=bools(1, 0, 1, 0), overlap_area=1.0, clearance=math.inf)
    step(tr, inside_own=bools(1, 1, 1, 1), overlap_area=0.0, clearance=-0.01)
    s = tr.summary()
    assert s["cohesion"] == pytest.approx((0.75 + 0.5 + 1.0) / 3)
    assert s["overlap_integral"] == pytest.approx(1.5)  # (2 + 1 + 0) * 0.5
    assert s["min_clearance"] == -0.01


def test_step_dict_keys_and_types():
    tr = make_tracker()
    out = step(tr)
    assert tuple(out) == STEP_KEYS
    assert all(type(v) is float for v in out.values())
    s = tr.summary()
    assert tuple(s) == SUMMARY_KEYS
    json.dumps(s)  # plain Python values only


def test_summary_without_updates_is_well_defined():
    s = make_tracker().summary()
    assert tuple(s) == SUMMARY_KEYS
    assert s["steps"] == 0
    assert (s["paper_time"], s["censored"], s["n_not_passed"]) == (0, True, 3)
    assert (s["makespan"], s["makespan_censored"], s["n_arrived"]) == (0, True, 0)
    assert (s["collisions"], s["intergroup_collisions"]) == (0, 0)
    assert (s["contacts_begun"], s["blocked_moves"], s["sum_of_costs"]) == (0, 0, 0)
    assert (s["success_rate"], s["overlap_integral"], s["min_clearance"]) == (0.0, 0.0, math.inf)
    assert s["paper_time_per_group"] == [0, 0]
    for key in (
        "mean_arrival_time",
        "throughput",
        "throughput_makespan",
        "collisions_per_robot_minute",
        "cohesion",
        "stall_fraction",
        "blocked_fraction",
        "smoothness",
    ):
        assert math.isnan(s[key]), key


def test_reset_clears_episode():
    tr = make_tracker()
    step(tr, passed=bools(1, 1, 1), at_goal=bools(1, 1, 1), contact_pairs=[[0, 1]])
    tr.reset()
    assert tr.steps == 0
    assert tr.summary()["collisions"] == 0
    # The pair touching before the reset is a new begin in the new episode.
    assert step(tr, contact_pairs=[[0, 1]])["contacts_begun"] == 1
    assert tr.summary()["paper_time"] == 1 and tr.summary()["censored"] is True


# ------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("positions", np.zeros((3, 3))),
        ("velocities", np.zeros((2, 2))),
        ("velocities", np.full((3, 2), np.inf)),
        ("passed", np.zeros(4, bool)),
        ("passed", np.zeros(3)),  # not boolean
        ("at_goal", np.zeros((3, 1), bool)),
        ("inside_own", np.zeros(2, bool)),
        ("stalled", np.zeros(5, bool)),
        ("contact_pairs", np.array([[0, 1, 2]])),
        ("contact_pairs", np.array([[0, 3]])),  # index out of range
        ("contact_pairs", np.array([[1, 1]])),  # self-pair
        ("contact_pairs", np.array([[0.0, 1.0]])),  # not integer
        ("overlap_area", -1.0),
        ("overlap_area", math.nan),
        ("clearance", math.nan),
    ],
)
def test_update_bad_input_names_argument_and_keeps_state(name, value):
    tr = make_tracker()
    step(tr, contact_pairs=[[0, 1]])
    before = tr.summary()
    with pytest.raises(ValueError, match=name):
        step(tr, **{name: value})
    assert same_summary(tr.summary(), before)
    # The pair still touching is not a new begin: the rejected call changed nothing.
    assert step(tr, contact_pairs=[[0, 1]])["contacts_begun"] == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"group_of": np.zeros((3, 1), int)}, "group_of"),
        ({"group_of": np.zeros(3)}, "group_of"),  # not integer
        ({"group_of": np.array([0, 2, 2])}, "group_of"),  # group 1 empty
        ({"group_of": np.array([0, 5])}, "group_of"),  # out of range
        ({"n_groups": 0}, "n_groups"),
        ({"n_groups": 1.5}, "n_groups"),
        ({"dt": 0.0}, "dt"),
        ({"dt": math.inf}, "dt"),
        ({"max_speed": -1.0}, "max_speed"),
        ({"radius": 0.0}, "radius"),
        ({"slow_fraction": 1.5}, "slow_fraction"),
        ({"contact_tolerance": 0.0}, "contact_tolerance"),
    ],
)
def test_constructor_bad_input(kwargs, name):
    args = {
        "group_of": np.array([0, 0, 1]),
        "n_groups": 2,
        "dt": 0.1,
        "max_speed": 1.0,
        "radius": 0.2,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        MetricsTracker(**args)


def test_reset_bad_velocities():
    tr = make_tracker()
    with pytest.raises(ValueError, match="velocities"):
        tr.reset(velocities=np.zeros((2, 2)))


# ------------------------------------------------------------------ fast paths vs reference


def _reference_keys(pairs, n):
    """The validated path's normalisation: order within a pair, duplicates merged."""
    pairs = np.asarray(pairs)
    if pairs.size == 0:
        return np.empty(0, dtype=np.int64)
    lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    return np.unique(lo * n + hi)


@pytest.mark.parametrize("seed", range(6))
def test_new_keys_and_pair_keys_match_numpy_set_operations(seed):
    from swarm_envs.metrics import _new_keys, _sorted_pair_keys

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    for m in (0, 1, 2, 5, 60):
        raw = rng.integers(0, n, (m, 2))
        raw = raw[raw[:, 0] != raw[:, 1]]
        canonical = np.unique(np.sort(raw, axis=1), axis=0)  # the world's form
        for pairs in (canonical, raw, raw[::-1]):
            np.testing.assert_array_equal(_sorted_pair_keys(pairs, n),
                                          _reference_keys(pairs, n))
        keys = _reference_keys(raw, n)
        for prev in (np.empty(0, np.int64), keys, keys[::2], keys + 1,
                     np.unique(rng.integers(0, n * n, 30))):
            np.testing.assert_array_equal(_new_keys(keys, prev),
                                          np.setdiff1d(keys, prev, assume_unique=True))


def test_update_rejects_non_finite_velocities_before_changing_anything():
    t = make_tracker()
    step(t)
    before = t.summary()
    bad = np.tile([1.0, 0.0], (3, 1))
    bad[1, 0] = np.inf
    with pytest.raises(ValueError, match="velocities"):
        step(t, velocities=bad)
    assert same_summary(before, t.summary())
    # huge but finite velocities are valid (their acceleration overflows to inf)
    with np.errstate(over="ignore"):
        out = step(t, velocities=np.full((3, 2), 1e200))
    assert out["mean_accel"] == math.inf
