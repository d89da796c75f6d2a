"""The pymunk world: slide and stall contacts, obstacles, batch I/O, determinism, errors."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymunk
import pymunk.batch as pbatch
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from swarm_envs import world as world_module
from swarm_envs.robots import Holonomic, Unicycle
from swarm_envs.world import CONTACT_MODELS, World, WorldStep

R = 0.2
DT = 0.05
ARENA = (-5.0, -5.0, 5.0, 5.0)
BOX = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
REPO = Path(__file__).resolve().parents[1]


def make(positions, contact="slide", arena=ARENA, obstacles=(), headings=None, **kw):
    world = World(R, arena, obstacles, contact=contact, dt=DT, **kw)
    world.reset(np.asarray(positions, float), headings)
    return world


def min_gap(pos):
    return pdist(pos).min() - 2 * R if len(pos) > 1 else np.inf


def jittered_grid(n, spacing, seed, half=None):
    """n robots on a jittered grid centred on the origin (no two closer than 2 R)."""
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    rng = np.random.default_rng(seed)
    slack = (spacing - 2 * R) / 2
    pos = (ij - (side - 1) / 2) * spacing + rng.uniform(-0.9, 0.9, (n, 2)) * slack
    return pos


def random_velocities(rng, n, top):
    angle = rng.uniform(-np.pi, np.pi, n)
    speed = top * np.sqrt(rng.uniform(0, 1, n))
    return speed[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)


# ----------------------------------------------------------------------------- slide
def test_free_robot_moves_exactly_v_dt_per_step():
    world = make([[0.0, 0.0], [3.0, 3.0]])
    vel = np.array([[0.2, -0.1], [-0.15, 0.05]])          # slow enough for one substep
    expected = world.positions.copy()
    for _ in range(40):
        result = world.step(vel, np.zeros(2))
        expected = expected + vel * DT
        assert result.substeps == 1
        assert np.array_equal(world.positions, expected)
        assert np.array_equal(world.velocities, vel)
        assert result.contact_pairs.shape == (0, 2)
        assert not result.stalled.any()


def test_fast_free_robot_takes_substeps_and_still_moves_v_dt():
    world = make([[0.0, 0.0]])
    vel = np.array([[1.0, 0.0]])
    for k in range(1, 21):
        result = world.step(vel, np.array([0.5]))
        assert result.substeps == 4                          # 0.05 m a step, r / 16 a substep
        np.testing.assert_allclose(world.positions, [[k * 0.05, 0.0]], atol=1e-12)
        np.testing.assert_allclose(world.headings, [k * 0.5 * DT], atol=1e-12)
        np.testing.assert_allclose(world.angular_velocities, [0.5])


def test_head_on_robots_collide_without_passing_through():
    world = make([[-1.03, 0.0], [1.0, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    touched = False
    for k in range(80):
        result = world.step(vel, np.zeros(2))
        pos = world.positions
        assert pos[0, 0] < pos[1, 0]
        # The impact at full speed overlaps by at most about r / 8 for a moment; driven
        # into each other every step after that, they stay at pymunk's slop.
        assert min_gap(pos) > (-0.15 * R if k < 40 else -2e-3 * R)
        touched |= bool((result.contact_pairs == [0, 1]).all(axis=1).any())
    assert touched
    np.testing.assert_allclose(world.positions[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(world.positions.mean(axis=0), [-0.015, 0.0], atol=1e-9)


def test_head_on_robots_under_a_controller_barely_overlap():
    # A double integrator pushing with its full acceleration adds a dt of speed per step.
    world = make([[-1.03, 0.0], [1.0, 0.0]])
    model = Holonomic()
    u = np.array([[4.0, 0.0], [-4.0, 0.0]])
    for k in range(150):
        v, w = model.command(u, world.velocities, world.headings, world.angular_velocities, DT)
        world.step(v, w)
        assert min_gap(world.positions) > (-0.1 * R if k < 100 else -2e-3 * R)
    assert min_gap(world.positions) < world.contact_tolerance


def test_offset_robots_slide_past_each_other():
    world = make([[-1.5, 0.05], [1.5, -0.05]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    for _ in range(80):
        world.step(vel, np.zeros(2))
        assert min_gap(world.positions) > -0.2 * R
    pos = world.positions
    assert pos[0, 0] > pos[1, 0] + 1.0                      # they got past each other
    assert pos[0, 1] > 0.05 and pos[1, 1] < -0.05            # each swerved to its own side


def test_robots_never_leave_the_arena():
    arena = (-3.0, -3.0, 3.0, 3.0)
    world = make(jittered_grid(50, 0.7, seed=0), arena=arena)
    rng = np.random.default_rng(1)
    vel = random_velocities(rng, 50, 2.0)
    for k in range(2000):
        if k % 20 == 0:
            vel = random_velocities(rng, 50, 2.0)
        world.step(vel, rng.normal(0, 1, 50))
        assert np.isfinite(world.positions).all()
        # Discs stay within the walls up to the short overlap of an impact.
        assert world.inside_arena(margin=0.15 * R).all()


def test_absurd_speed_cannot_tunnel_through_a_wall():
    world = make([[0.0, 0.0]])
    for _ in range(5):
        world.step(np.array([[1e5, 3e4]]), np.zeros(1))
        assert world.inside_arena(margin=R).all()
        assert np.isfinite(world.positions).all()


def test_batch_buffers_are_in_robot_index_order():
    pos = jittered_grid(30, 0.6, seed=3)
    world = make(pos, headings=np.linspace(0, 1, 30))
    buf = pbatch.Buffer()
    fields = pbatch.BodyFields
    pbatch.get_space_bodies(world.space, fields.BODY_ID | fields.POSITION, buf)
    ids = list(memoryview(buf.int_buf()).cast("P"))
    assert ids[:30] == [b.id for b in world.bodies]
    assert ids[30:] == [world.space.static_body.id]          # the one static body comes last
    xy = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 2)
    assert np.array_equal(xy[:30], pos)
    rng = np.random.default_rng(0)
    for _ in range(20):
        world.step(random_velocities(rng, 30, 1.0), rng.normal(0, 1, 30))
    body_state = np.array([[*b.position, b.angle, *b.velocity] for b in world.bodies])
    np.testing.assert_array_equal(body_state[:, :2], world.positions)
    np.testing.assert_array_equal(body_state[:, 2], world.headings)
    np.testing.assert_array_equal(body_state[:, 3:], world.velocities)
    static = world.space.static_body
    assert tuple(static.position) == (0.0, 0.0) and tuple(static.velocity) == (0.0, 0.0)


def test_slide_contact_pairs_use_the_tolerance():
    gap_in, gap_out = 0.5 * 1e-2 * R, 2e-2 * R
    world = make([[0.0, 0.0], [2 * R + gap_in, 0.0], [0.0, 2 * R + gap_out], [3.0, 3.0]])
    result = world.step(np.zeros((4, 2)), np.zeros(4))
    assert result.contact_pairs.tolist() == [[0, 1]]
    assert world.contact_tolerance == pytest.approx(1e-2 * R)


# ----------------------------------------------------------------------------- stall
def test_stall_robot_driven_into_a_wall_stops_before_it():
    world = make([[0.0, 0.0]], contact="stall", arena=(-2.0, -2.0, 2.0, 2.0))
    vel = np.array([[1.0, 0.0]])
    stalled_at = None
    for k in range(60):
        result = world.step(vel, np.zeros(1))
        x = world.positions[0, 0]
        assert x + R <= 2.0                                   # never into the wall
        if result.stalled[0]:
            stalled_at = k if stalled_at is None else stalled_at
            assert np.array_equal(world.velocities, [[0.0, 0.0]])
            assert x + R + 1.0 * DT > 2.0                     # the next move would overlap
        else:
            assert np.array_equal(world.velocities, vel)
    assert stalled_at is not None
    assert world.static_clearances()[0] >= 0.0


def test_stall_head_on_robots_stop_before_touching():
    world = make([[-1.03, 0.0], [1.0, 0.0]], contact="stall")
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    blocked = False
    for _ in range(40):
        result = world.step(vel, np.zeros(2))
        assert min_gap(world.positions) >= 0.0
        if result.stalled.any():
            blocked = True
            assert [0, 1] in result.contact_pairs.tolist()
    assert blocked and world.step(vel, np.zeros(2)).stalled.all()
    assert np.array_equal(world.velocities, np.zeros((2, 2)))
    assert min_gap(world.positions) < 2 * 1.0 * DT           # they got as close as they could


@pytest.mark.parametrize("leader_index", [0, 1])
def test_stall_follower_moves_into_vacated_space(leader_index):
    # The follower is 0.01 m behind: against the leader's current pose its 0.05 m move would
    # overlap, against its next pose it does not. Either index order must let it move.
    leader, follower = [0.0, 0.0], [-(2 * R + 0.01), 0.0]
    pos = [leader, follower] if leader_index == 0 else [follower, leader]
    world = make(pos, contact="stall")
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    start = world.positions.copy()
    for k in range(1, 31):
        result = world.step(vel, np.zeros(2))
        assert not result.stalled.any()
        np.testing.assert_allclose(world.positions, start + [k * DT, 0.0], atol=1e-12)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_stall_row_moving_together_keeps_moving(direction):
    n = 10
    pos = np.stack([np.arange(n) * (2 * R + 0.02) - 2.0, np.zeros(n)], axis=1)
    world = make(pos, contact="stall", arena=(-10.0, -2.0, 10.0, 2.0))
    vel = np.tile([direction * 1.0, 0.0], (n, 1))
    for _ in range(40):
        assert not world.step(vel, np.zeros(n)).stalled.any()
    np.testing.assert_allclose(world.positions, pos + [direction * 40 * DT, 0.0], atol=1e-9)


def test_stall_lower_index_wins_a_contested_spot():
    world = make([[-0.5, 0.0], [0.0, -0.5]], contact="stall")
    result = world.step(np.array([[8.0, 0.0], [0.0, 8.0]]), np.zeros(2))
    assert result.stalled.tolist() == [False, True]
    np.testing.assert_allclose(world.positions, [[-0.1, 0.0], [0.0, -0.5]], atol=1e-12)
    assert result.contact_pairs.tolist() == [[0, 1]]


def test_stall_does_not_propagate_further_than_needed():
    # Robot 1 yields to 0; robot 2 only conflicted with 1's proposed position, which 1 no
    # longer takes, so 2 moves (stalling all robots in any overlap would stop it too).
    pos = [[0.0, 0.0], [1.0, 0.0], [0.65, 0.45]]
    world = make(pos, contact="stall")
    result = world.step(np.array([[6.0, 0.0], [-7.0, 0.0], [0.0, -3.0]]), np.zeros(3))
    assert result.stalled.tolist() == [False, True, False]
    np.testing.assert_allclose(world.positions, [[0.3, 0.0], [1.0, 0.0], [0.65, 0.3]],
                               atol=1e-12)
    assert min_gap(world.positions) >= 0.0


def test_stalled_unicycle_still_turns():
    # Facing the wall and touching it: any forward motion is blocked, turning is not.
    world = make([[2.0 - R, 0.0]], contact="stall", arena=(-2.0, -2.0, 2.0, 2.0))
    model = Unicycle()
    u = np.array([[4.0, 4.0]])                               # forward and to the left
    headings = [world.headings[0]]
    for _ in range(10):
        v, w = model.command(u, world.velocities, world.headings, world.angular_velocities, DT)
        assert v[0, 0] > 0 and w[0] > 0
        result = world.step(v, w)
        assert result.stalled[0]
        assert np.array_equal(world.positions, [[2.0 - R, 0.0]])
        np.testing.assert_allclose(world.headings, [headings[-1] + w[0] * DT], rtol=1e-14)
        headings.append(world.headings[0])
    assert headings[-1] > 0.2


def test_stall_dense_random_scene_never_overlaps():
    n = 200
    pos = jittered_grid(n, 0.45, seed=4)
    arena = (-3.8, -3.8, 3.8, 3.8)
    world = make(pos, contact="stall", arena=arena)
    rng = np.random.default_rng(5)
    moved_fraction = []
    for _ in range(500):
        vel = random_velocities(rng, n, 1.5)
        before = world.positions
        result = world.step(vel, rng.normal(0, 1, n))
        after = world.positions
        assert min_gap(after) >= -1e-9
        assert (world.static_clearances() >= -1e-9).all()
        stalled = result.stalled
        assert np.array_equal(after[stalled], before[stalled])
        assert np.array_equal(after[~stalled], before[~stalled] + vel[~stalled] * DT)
        assert np.array_equal(world.velocities[stalled], np.zeros((stalled.sum(), 2)))
        moved_fraction.append(1 - stalled.mean())
    # Crowded, but the rule is not "stop everyone near anyone".
    assert np.mean(moved_fraction) > 0.5


def test_stall_mirrors_state_into_pymunk():
    world = make(jittered_grid(40, 0.5, seed=6), contact="stall", arena=(-2, -2, 2, 2))
    rng = np.random.default_rng(7)
    for _ in range(30):
        world.step(random_velocities(rng, 40, 1.0), rng.normal(0, 1, 40))
    body_state = np.array([[*b.position, b.angle, *b.velocity, b.angular_velocity]
                           for b in world.bodies])
    np.testing.assert_array_equal(body_state[:, :2], world.positions)
    np.testing.assert_array_equal(body_state[:, 2], world.headings)
    np.testing.assert_array_equal(body_state[:, 3:5], world.velocities)
    np.testing.assert_array_equal(body_state[:, 5], world.angular_velocities)
    # The spatial index is current: a point query finds the robot under it.
    hit = world.space.point_query_nearest(tuple(world.positions[7]), 0.0, pymunk.ShapeFilter())
    assert hit is not None and hit.shape.body is world.bodies[7]


# ----------------------------------------------------------------------------- obstacles
@pytest.mark.parametrize("contact", CONTACT_MODELS)
@pytest.mark.parametrize("offset", [0.0, 0.3])
def test_robots_cannot_pass_through_a_box(contact, offset):
    world = make([[-2.0, offset], [2.0, -offset]], contact=contact, obstacles=[BOX])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    tol = 0.0 if contact == "stall" else 0.2 * R
    for _ in range(100):
        world.step(vel, np.zeros(2))
        assert (world.static_clearances() >= -tol).all()
    x = world.positions[:, 0]
    if offset == 0.0:
        assert x[0] < -0.5 and x[1] > 0.5                   # held in front of the box
    assert np.isfinite(world.positions).all()


def test_box_obstacle_clearance_is_signed():
    world = make([[-2.0, 0.0], [0.0, 1.0], [1.5, 1.5]], obstacles=[BOX[::-1]])
    np.testing.assert_allclose(world.static_clearances(),
                               [1.5 - R, 0.5 - R, np.hypot(1.0, 1.0) - R], rtol=1e-12)
    # Stored counter-clockwise whatever the input orientation.
    assert np.array_equal(world.obstacles[0], BOX)


# ----------------------------------------------------------------------------- queries
def test_neighbor_pairs_hand_checked():
    pos = [[0.0, 0.0], [0.5, 0.0], [0.0, 1.0], [2.0, 2.0], [2.0, 2.55]]
    world = make(pos)
    assert world.neighbor_pairs(0.6).tolist() == [[0, 1], [3, 4]]
    assert world.neighbor_pairs(1.2).tolist() == [[0, 1], [0, 2], [1, 2], [3, 4]]
    assert world.neighbor_pairs(0.5).tolist() == []          # 0.5 itself is not below 0.5
    assert world.neighbor_pairs(0.5 + 1e-9).tolist() == [[0, 1]]
    pairs = world.neighbor_pairs(0.4)
    assert pairs.shape == (0, 2) and pairs.dtype.kind == "i"
    np.testing.assert_allclose(world.clearances(), [0.1, 0.1, 1 - 0.4, 0.15, 0.15], atol=1e-12)
    assert world.min_clearance() == pytest.approx(0.1)
    with pytest.raises(ValueError, match="max_distance"):
        world.neighbor_pairs(-1.0)


def test_neighbor_pairs_are_sorted_and_complete():
    pos = jittered_grid(300, 0.5, seed=8)
    world = make(pos, arena=(-6, -6, 6, 6))
    pairs = world.neighbor_pairs(1.0)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    i, k = np.nonzero(np.triu(d < 1.0, k=1))
    assert np.array_equal(pairs, np.stack([i, k], axis=1))


def fresh_pairs(pos, max_distance):
    """The straightforward neighbour query World used before its cache: a new KD-tree, the
    strict distance test, np.unique of the pair codes."""
    pos = np.asarray(pos)
    if len(pos) < 2:
        return np.empty((0, 2), dtype=np.intp)
    pairs = cKDTree(pos).query_pairs(max_distance, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        pairs = pairs[d < max_distance]
    n = len(pos)
    lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    code = np.unique(lo * n + hi)
    return np.stack([code // n, code % n], axis=1).astype(np.intp)


def assert_same_pairs(got, want):
    assert got.dtype == np.intp and got.shape == want.shape
    assert np.array_equal(got, want)


RADII = (0.3, 2 * R + 0.002, 0.9, 1.3, 1.29, 0.9, 0.41, 2.0, 1.99, 1.3)


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_cached_neighbor_pairs_equal_a_fresh_query(contact):
    # Radii below, at and above the cached one, in changing order, at the reset positions,
    # between steps, and again after a second reset.
    rng = np.random.default_rng(4)
    world = make(jittered_grid(150, 0.45, seed=4), contact=contact,
                 obstacles=[0.3 * BOX + [4.2, 0.0]])
    reach = 2 * R + world.contact_tolerance
    for episode in range(2):
        for t in range(40):
            for radius in RADII[t % 3:] if t % 2 else RADII[::-1]:
                assert_same_pairs(world.neighbor_pairs(radius),
                                  fresh_pairs(world.positions, radius))
            result = world.step(random_velocities(rng, 150, 1.5), rng.normal(0, 1, 150))
            contacts = fresh_pairs(world.positions, reach)
            if contact == "stall":
                # Blocked pairs join the contacts; every contact pair is among them.
                code = result.contact_pairs @ [150, 1]
                assert np.isin(contacts @ [150, 1], code).all()
                assert np.array_equal(np.unique(code), code)
            else:
                assert_same_pairs(result.contact_pairs, contacts)
            assert not result.contact_pairs.flags.writeable
        world.reset(jittered_grid(150, 0.5, seed=5 + episode))
        assert_same_pairs(world.neighbor_pairs(0.9), fresh_pairs(world.positions, 0.9))


def test_neighbor_pairs_without_a_request_before_the_step():
    # A step with no neighbour request before it queries at the contact reach only; a
    # later, larger request must then run its own query.
    rng = np.random.default_rng(2)
    world = make(jittered_grid(80, 0.45, seed=2))
    world.neighbor_pairs(1.5)
    for radius in (None, 0.5, None, 1.1, 2.5, 0.7):
        world.step(random_velocities(rng, 80, 1.0), np.zeros(80))
        if radius is not None:
            assert_same_pairs(world.neighbor_pairs(radius),
                              fresh_pairs(world.positions, radius))
            assert_same_pairs(world.neighbor_pairs(3.0), fresh_pairs(world.positions, 3.0))


def test_neighbor_pairs_are_fresh_arrays():
    world = make(jittered_grid(30, 0.45, seed=1))
    first = world.neighbor_pairs(1.0)
    want = first.copy()
    first[:] = -1                                           # the caller owns its array
    assert np.array_equal(world.neighbor_pairs(1.0), want)
    assert np.array_equal(world.neighbor_pairs(0.6), fresh_pairs(world.positions, 0.6))
    again = world.neighbor_pairs(1.0)
    assert again is not world.neighbor_pairs(1.0) and np.array_equal(again, want)


def test_neighbor_pairs_edge_cases():
    one = make([[0.0, 0.0]])
    for _ in range(3):
        assert one.neighbor_pairs(5.0).shape == (0, 2)
        assert one.step(np.array([[0.5, 0.0]]), np.zeros(1)).contact_pairs.shape == (0, 2)
    apart = make([[-3.0, 0.0], [3.0, 0.0]])                # no pair at any radius asked
    assert apart.neighbor_pairs(1.0).shape == (0, 2)
    assert apart.step(np.zeros((2, 2)), np.zeros(2)).contact_pairs.shape == (0, 2)
    assert apart.neighbor_pairs(6.0).shape == (0, 2)        # exactly 6 apart: strict
    assert apart.neighbor_pairs(6.0 + 1e-9).tolist() == [[0, 1]]
    touching = make([[0.0, 0.0], [2 * R, 0.0], [4 * R, 0.0]])
    assert touching.step(np.zeros((3, 2)), np.zeros(3)).contact_pairs.tolist() == [[0, 1],
                                                                                    [1, 2]]


def test_pair_helpers_match_the_straightforward_ones():
    rng = np.random.default_rng(0)
    for n in (2, 7, 300):
        pos = rng.uniform(-2, 2, (n, 2))
        pos[n // 2] = pos[0]                                # a coincident pair
        found = cKDTree(pos).query_pairs(1.0, output_type="ndarray")
        want = fresh_pairs(pos, 2.0 * 4)                    # all pairs: d < 8 always
        assert np.array_equal(world_module._sort_unique_pairs(found, n),
                              world_module._sorted_pairs(found, n))
        assert np.array_equal(world_module._pair_distances(pos, want),
                              np.linalg.norm(pos[want[:, 0]] - pos[want[:, 1]], axis=1))
        # Repeated and reversed rows (stall mode's blocked pairs) still need unique.
        messy = np.vstack([want[::-1, ::-1], want[: n // 2]])
        assert np.array_equal(world_module._sorted_pairs(messy, n), want)
    empty = np.empty((0, 2), dtype=np.intp)
    assert world_module._sort_unique_pairs(empty, 5).shape == (0, 2)
    assert world_module._sorted_pairs(empty, 5).shape == (0, 2)
    assert world_module._pair_distances(np.zeros((3, 2)), empty).shape == (0,)



# ----------------------------------------------------------------------------- neighbour list
def crowding_velocities(rng, pos, top):
    """Random velocities with a pull towards the origin: robots pile up in the middle."""
    pull = -pos / np.maximum(np.linalg.norm(pos, axis=1, keepdims=True), 1e-9)
    return 0.6 * top * pull + random_velocities(rng, len(pos), 0.6 * top)


def stall_reference(world, vel, omega):
    """Stall mode's candidates as they were before the neighbour list: a KD-tree over the
    current and proposed positions, pairs within 2 r in some mix."""
    r, pos = world.radius, world.positions
    proposed = pos + vel * world.dt
    movers = np.flatnonzero((vel != 0.0).any(axis=1))
    points = np.vstack([pos, proposed[movers]])
    owner = np.concatenate([np.arange(len(pos)), movers])
    found = cKDTree(points).query_pairs(2 * r, output_type="ndarray")
    a, b = owner[found[:, 0]], owner[found[:, 1]]
    return world_module._sorted_pairs(np.stack([a, b], axis=1)[a != b], len(pos))


LIST_RADII = (0.3, 2 * R + 0.002, 0.9, 1.3, 0.41, 1.29, 2.0, 0.7)


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_neighbour_list_equals_a_fresh_query_over_long_crowded_runs(contact):
    # Hundreds of steps of robots crowding into the middle (slide pushes, stall blocks),
    # neighbour requests at changing radii (some beyond the list's reach, forcing a
    # rebuild), steps without a request, and resets, one to a different robot count.
    rng = np.random.default_rng(11)
    n = 120
    world = make(jittered_grid(n, 0.5, seed=11), contact=contact,
                 obstacles=[0.3 * BOX + [3.8, 0.0]])
    reach = 2 * R + world.contact_tolerance
    steps = builds = 0
    for episode, top in enumerate((1.0, 2.0, 0.5)):
        for t in range(160):
            if t % 7 != 3:                                  # some steps without a request
                radii = LIST_RADII[t % 5:] + LIST_RADII[:t % 5]
                for radius in radii[: 1 + t % 4]:
                    assert_same_pairs(world.neighbor_pairs(radius),
                                      fresh_pairs(world.positions, radius))
            if t == 80:                                     # beyond the list's reach
                assert_same_pairs(world.neighbor_pairs(3.5), fresh_pairs(world.positions, 3.5))
            vel = crowding_velocities(rng, world.positions, top)
            if contact == "stall":
                # The list's candidates hold every pair the KD-tree over both positions finds.
                want = stall_reference(world, vel, None) @ [n, 1]
                travel = np.linalg.norm(vel * DT, axis=1).max()
                got = world._pairs_below(2 * R + 2 * travel + 1e-9)[0] @ [n, 1]
                assert np.isin(want, got).all()
            result = world.step(vel, rng.normal(0, 1, n))
            steps += 1
            contacts = fresh_pairs(world.positions, reach)
            if contact == "stall":
                code = result.contact_pairs @ [n, 1]
                assert np.isin(contacts @ [n, 1], code).all()
                assert np.array_equal(np.unique(code), code)
            else:
                assert_same_pairs(result.contact_pairs, contacts)
        builds += world._list_builds
        # Fewer queries than steps, more than one: the list is kept and refreshed.
        assert 1 < world._list_builds < 160 // 2
        if contact == "slide":
            assert world.min_clearance() < 0.05             # the crowd is packed
        n = 120 if episode else 100
        world = make(jittered_grid(n, 0.5, seed=20 + episode), contact=contact,
                     obstacles=[0.3 * BOX + [3.8, 0.0]])
        world.reset(jittered_grid(n, 0.45, seed=30 + episode))
        assert_same_pairs(world.neighbor_pairs(0.9), fresh_pairs(world.positions, 0.9))
    assert builds < steps


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_neighbour_list_survives_resets_and_radius_increases(contact):
    world = make(jittered_grid(90, 0.5, seed=3), contact=contact)
    rng = np.random.default_rng(3)
    for k, n in enumerate((90, 90, 40, 1, 2, 90)):
        if k:
            world.reset(jittered_grid(n, 0.46, seed=40 + k))
        for radius in (0.6, 1.0, 1.8, 3.0, 0.5, 4.5):       # increasing, then back down
            assert_same_pairs(world.neighbor_pairs(radius),
                              fresh_pairs(world.positions, radius))
            world.step(random_velocities(rng, n, 1.0), np.zeros(n))
            assert_same_pairs(world.neighbor_pairs(radius),
                              fresh_pairs(world.positions, radius))
        np.testing.assert_allclose(world.clearances(),
                                   cKDTree(world.positions).query(world.positions, k=2)[0][:, 1]
                                   - 2 * R if n > 1 else [np.inf])


def test_a_move_just_over_half_the_skin_rebuilds_the_list():
    # Robots 0 and 1 start just outside radius + skin of each other and close in, each by
    # just under half the skin (no rebuild, still apart), then a little further: just over
    # half the skin, the list is rebuilt and the pair, now within the radius, is found.
    world = make([[-2.0, 0.0], [2.0, 0.0], [0.0, 4.0]], contact="stall")
    radius, half = 2.0, world._skin / 2
    d0 = radius + world._skin + 1e-7
    world.reset(np.array([[-d0 / 2, 0.0], [d0 / 2, 0.0], [0.0, 4.0]]))
    assert world.neighbor_pairs(radius).shape == (0, 2)
    built = world._list_builds
    toward = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]]) / DT
    world.step(toward * (half - 1e-6), np.zeros(3))
    assert world.neighbor_pairs(radius).shape == (0, 2)
    assert world._list_builds == built
    world.step(toward * 2e-6, np.zeros(3))                  # now half + 1e-6 from the anchor
    assert np.linalg.norm(world.positions[0] - world.positions[1]) < radius
    assert world.neighbor_pairs(radius).tolist() == [[0, 1]]
    assert world._list_builds == built + 1
    # One robot alone just over half the skin also rebuilds.
    world.step(np.array([[0.0, 0.0], [0.0, 0.0], [0.0, half + 1e-6]]) / DT, np.zeros(3))
    world.neighbor_pairs(radius)
    assert world._list_builds == built + 2


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_steps_with_the_list_equal_steps_with_a_fresh_query_each_step(contact):
    # A zero skin rebuilds the list at every step (a fresh KD-tree query each step) and
    # sends every stall step through the KD-tree over current and proposed positions: the
    # steps before the neighbour list. Fast robots send some steps of the default world
    # there too.
    n = 150
    rng = np.random.default_rng(7)
    worlds = [make(jittered_grid(n, 0.45, seed=7), contact=contact,
                   obstacles=[0.3 * BOX + [4.2, 0.0]]) for _ in range(2)]
    worlds[1]._skin = 0.0
    for t in range(250):
        top = 40.0 if t % 50 == 49 else 1.5
        vel = crowding_velocities(rng, worlds[0].positions, top)
        omega = rng.normal(0, 1, n)
        radius = LIST_RADII[t % len(LIST_RADII)]
        out = []
        for world in worlds:
            pairs = world.neighbor_pairs(radius)
            result = world.step(vel, omega)
            out.append((pairs, world.positions, world.velocities, world.headings,
                        result.stalled, result.contact_pairs,
                        np.array([result.substeps, result.stall_rounds])))
        for a, b in zip(*out, strict=True):
            assert np.array_equal(a, b)
    assert worlds[1]._list_builds >= 250 > 3 * worlds[0]._list_builds


def test_state_arrays_are_read_only_snapshots():
    world = make([[0.0, 0.0]])
    pos = world.positions
    with pytest.raises(ValueError):
        pos[0, 0] = 1.0
    world.step(np.array([[0.1, 0.0]]), np.zeros(1))
    assert np.array_equal(pos, [[0.0, 0.0]])                # an earlier snapshot is unchanged
    for arr in (world.positions, world.velocities, world.headings, world.angular_velocities):
        assert arr.dtype == np.float64 and not arr.flags.writeable


# ----------------------------------------------------------------------------- determinism
def run_trajectory(contact, steps=300, n=60, seed=9):
    world = make(jittered_grid(n, 0.5, seed=seed), contact=contact,
                 arena=(-3.5, -3.5, 3.5, 3.5), obstacles=[0.4 * BOX + [3.0, 0.0]])
    rng = np.random.default_rng(seed)
    model = Holonomic()
    digest = hashlib.sha256()
    for _ in range(steps):
        v, w = model.command(rng.normal(0, 4, (n, 2)), world.velocities, world.headings,
                             world.angular_velocities, DT)
        result = world.step(v, rng.normal(0, 1, n) if contact == "stall" else w)
        for arr in (world.positions, world.velocities, world.headings, result.stalled,
                    result.contact_pairs):
            digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_same_inputs_give_identical_trajectories(contact):
    assert run_trajectory(contact) == run_trajectory(contact)


def test_trajectories_are_identical_across_processes():
    code = ("import sys; sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[2]);"
            "from test_world import run_trajectory;"
            "print(run_trajectory('slide', 100), run_trajectory('stall', 100))")
    env = dict(os.environ, PYTHONHASHSEED="123")
    out = subprocess.run([sys.executable, "-c", code, str(REPO), str(REPO / "tests")],
                         capture_output=True, text=True, env=env, check=True, timeout=120)
    assert out.stdout.split() == [run_trajectory("slide", 100), run_trajectory("stall", 100)]


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_bad_step_input_is_rejected_and_changes_nothing(contact):
    world = make([[0.0, 0.0], [1.0, 0.0]], contact=contact)
    world.step(np.array([[0.1, 0.0], [0.0, 0.1]]), np.array([0.0, 1.0]))
    state = [a.copy() for a in (world.positions, world.velocities, world.headings,
                                world.angular_velocities)]
    bodies = [(tuple(b.position), tuple(b.velocity)) for b in world.bodies]
    cases = [
        ((np.zeros((2, 3)), np.zeros(2)), ValueError, "vel_cmd must have shape"),
        ((np.zeros((3, 2)), np.zeros(2)), ValueError, "vel_cmd must have shape"),
        ((np.zeros((2, 2)), np.zeros(3)), ValueError, "omega_cmd must have shape"),
        ((np.array([[0.0, 0.0], [np.nan, 0.0]]), np.zeros(2)), ValueError,
         r"vel_cmd must be finite \(robot 1"),
        ((np.zeros((2, 2)), np.array([np.inf, 0.0])), ValueError, "omega_cmd must be finite"),
        ((np.array([["a", "b"], ["c", "d"]]), np.zeros(2)), TypeError, "vel_cmd"),
        ((np.zeros((2, 2), dtype=bool), np.zeros(2)), TypeError, "vel_cmd"),
    ]
    for args, exc, match in cases:
        with pytest.raises(exc, match=match):
            world.step(*args)
    for before, after in zip(state, (world.positions, world.velocities, world.headings,
                                     world.angular_velocities), strict=True):
        assert np.array_equal(before, after)
    assert bodies == [(tuple(b.position), tuple(b.velocity)) for b in world.bodies]


def test_bad_reset_is_rejected_and_changes_nothing():
    world = make([[0.0, 0.0], [1.0, 0.0]], obstacles=[BOX + [3.0, 0.0]])
    space, pos = world.space, world.positions
    cases = [
        ([[0.0, 0.0], [0.3, 0.0], [1.0, 1.0]], "robot 0 .* overlaps robot 1"),
        ([[0.0, 0.0], [1.0, 1.0], [1.3, 1.0]], "robot 1 .* overlaps robot 2"),
        ([[0.0, 0.0], [4.9, 0.0]], "robot 1 .* not inside the arena"),
        ([[0.0, 0.0], [6.0, 0.0]], "robot 1 .* not inside the arena"),
        ([[0.0, 0.0], [2.4, 0.0]], "robot 1 .* overlaps obstacle 0"),
        ([[0.0, np.nan]], r"positions must be finite \(robot 0"),
        ([[0.0, 0.0, 0.0]], "positions must have shape"),
        (np.zeros((0, 2)), "at least one robot"),
    ]
    for positions, match in cases:
        with pytest.raises(ValueError, match=match):
            world.reset(np.asarray(positions, float))
    with pytest.raises(ValueError, match="headings must have shape"):
        world.reset(np.zeros((1, 2)), np.zeros(2))
    assert world.space is space and world.positions is pos and world.n_robots == 2


def test_touching_start_positions_are_accepted():
    world = make([[0.0, 0.0], [2 * R, 0.0], [4 * R - 0.5 * 1e-3 * R, 0.0]], contact="stall")
    assert world.n_robots == 3
    # Already slightly overlapping robots may separate but not get closer.
    result = world.step(np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]), np.zeros(3))
    assert not result.stalled.any()


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"contact": "bounce"}, ValueError, "'bounce'.*'slide', 'stall'"),
    ({"contact": 1}, TypeError, "contact"),
    ({"radius": 0.0}, ValueError, "radius"),
    ({"radius": "0.2"}, TypeError, "radius"),
    ({"arena": (0, 0, 0.3, 5)}, ValueError, "arena"),
    ({"arena": (0, 0, 5)}, ValueError, "arena"),
    ({"arena": (0, 0, 5, np.nan)}, ValueError, r"arena\[3\]"),
    ({"dt": -0.1}, ValueError, "dt"),
    ({"friction": -1.0}, ValueError, "friction"),
    ({"obstacles": [np.array([[0, 0], [1, 0]])]}, ValueError, r"obstacles\[0\]"),
    ({"obstacles": [BOX, np.array([[0, 0], [2, 0], [1, 0.2], [1, 2]])]}, ValueError,
     r"obstacles\[1\] must be a convex polygon"),
    ({"obstacles": [np.array([[0, 0], [1, 0], [2, 0]])]}, ValueError, "zero area"),
    ({"obstacles": BOX}, TypeError, "obstacles"),
])
def test_bad_world_parameters_are_named(kwargs, exc, match):
    args = {"radius": R, "arena": ARENA} | kwargs
    with pytest.raises(exc, match=match):
        World(**args)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        World(R, ARENA).step(np.zeros((0, 2)), np.zeros(0))


def test_world_step_is_a_frozen_dataclass():
    world = make([[0.0, 0.0]])
    result = world.step(np.zeros((1, 2)), np.zeros(1))
    assert isinstance(result, WorldStep)
    with pytest.raises(AttributeError):
        result.stalled = None


# ------------------------------------------------------------ direct chipmunk steps
def _crowd_run(contact, handler, steps=25):
    """Positions, velocities and headings of a crowd driven at random, with or without a
    (pass-through) user collision handler on the robots."""
    n = 30
    world = make(jittered_grid(n, 2.2 * R, 3), contact=contact)
    calls = []
    if handler:
        def pre_solve(arbiter, space, data):
            calls.append(1)
        world.space.on_collision(world_module.ROBOT_COLLISION_TYPE,
                                 world_module.ROBOT_COLLISION_TYPE, pre_solve=pre_solve)
    rng = np.random.default_rng(11)
    out = []
    for _ in range(steps):
        world.step(random_velocities(rng, n, 12 * R / DT), rng.uniform(-1, 1, n))
        out.append(np.concatenate([world.positions, world.velocities,
                                   world.headings[:, None]], axis=1))
    return np.array(out), len(calls)


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_direct_steps_equal_space_step_with_a_handler(contact):
    # A handler sends every step through pymunk's Space.step; without one the world calls
    # cpSpaceStep directly. Same calls, same state, bit for bit.
    direct, _ = _crowd_run(contact, handler=False)
    wrapped, calls = _crowd_run(contact, handler=True)
    assert calls > 0 or contact == "stall"  # stall never lets pymunk see an overlap
    np.testing.assert_array_equal(direct, wrapped)


def test_space_steps_match_repeated_space_step():
    def space_with_bodies():
        space = pymunk.Space()
        for i in range(4):
            body = pymunk.Body(1.0, 1.0)
            body.position = (0.3 * i, 0.05 * i)
            body.velocity = (1.0 - i, 0.5)
            space.add(body, pymunk.Circle(body, 0.2))
        return space

    def state(space):
        return [(tuple(b.position), tuple(b.velocity), b.angle) for b in space.bodies]

    a, b = space_with_bodies(), space_with_bodies()
    world_module._space_steps(a, 0.01, 7)
    for _ in range(7):
        b.step(0.01)
    assert state(a) == state(b)
    assert not a._locked
    # the fallback, and zero steps
    a.add_post_step_callback(lambda space, key: None, "key")
    world_module._space_steps(a, 0.01, 0)
    world_module._space_steps(a, 0.01, 2)
    for _ in range(2):
        b.step(0.01)
    assert state(a) == state(b)


def test_space_steps_fall_back_when_pymunk_internals_differ(monkeypatch):
    """Another pymunk release without the internals read by the direct path takes
    ``Space.step``: the same trajectory."""
    assert world_module._DIRECT_STEP  # this pymunk has them
    reference = World(0.2, (-5.0, -5.0, 5.0, 5.0), contact="slide")
    fallback = World(0.2, (-5.0, -5.0, 5.0, 5.0), contact="slide")
    start = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.1]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0], [-0.5, 0.2]])
    reference.reset(start)
    fallback.reset(start)
    for _ in range(10):
        reference.step(vel, np.zeros(3))
    monkeypatch.setattr(world_module, "_DIRECT_STEP", False)
    for _ in range(10):
        fallback.step(vel, np.zeros(3))
    np.testing.assert_array_equal(reference.positions, fallback.positions)
    np.testing.assert_array_equal(reference.velocities, fallback.velocities)


# ----------------------------------------------------------------------------- worlds
def _lone_and_batched(contact, starts, commands, **kw):
    """The same starts and commands in lone worlds and in the worlds of one batch."""
    n_worlds, n = len(starts), len(starts[0])
    lone = [make(start, contact, **kw) for start in starts]
    batch = World(R, ARENA, contact=contact, dt=DT, n_worlds=n_worlds, **kw)
    batch.reset(np.concatenate(starts))
    lone_pairs, batch_pairs = [], []
    for cmd in commands:
        outs = [world.step(c, np.zeros(n)) for world, c in zip(lone, cmd, strict=True)]
        out = batch.step(np.concatenate(cmd), np.zeros(n * n_worlds))
        lone_pairs.append(sum(len(o.contact_pairs) for o in outs))
        batch_pairs.append(len(out.contact_pairs))
        # no contact pair ever joins robots of two worlds
        assert np.array_equal(out.contact_pairs[:, 0] // n, out.contact_pairs[:, 1] // n)
    return lone, batch, lone_pairs, batch_pairs


def _crowds(n_worlds=3, steps=60, seed=0):
    """16 robots per world pushed into a jam at the arena's centre."""
    rng = np.random.default_rng(seed)
    starts = [jittered_grid(16, 2.05 * R, seed + w) for w in range(n_worlds)]
    inward = [-0.8 * s / np.maximum(np.linalg.norm(s, axis=1, keepdims=True), 1e-9)
              for s in starts]
    return starts, [[v + random_velocities(rng, 16, 0.3) for v in inward]
                    for _ in range(steps)]


def _pairs_colliding(n_worlds=3, steps=60, seed=0):
    """Robots in pairs driven into each other head-on, the pairs far apart: every contact
    involves two robots only."""
    rng = np.random.default_rng(seed)
    starts, commands = [], []
    for _ in range(n_worlds):
        centres = np.array([[x, y] for x in (-3.0, 0.0, 3.0) for y in (-3.0, 0.0, 3.0)])
        centres += rng.uniform(-0.3, 0.3, centres.shape)
        starts.append(np.concatenate([centres - [2.5 * R, 0.0], centres + [2.5 * R, 0.0]]))
    base = np.concatenate([np.tile([0.6, 0.0], (9, 1)), np.tile([-0.6, 0.0], (9, 1))])
    commands = [[base + random_velocities(rng, 18, 0.1) for _ in range(n_worlds)]
                for _ in range(steps)]
    return starts, commands


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_worlds_of_a_batch_move_as_lone_worlds(contact):
    # pairwise contacts: the same in a batch as alone (pymunk's solver order cannot
    # matter for a contact that shares no body with another)
    starts, commands = _pairs_colliding()
    lone, batch, lone_pairs, batch_pairs = _lone_and_batched(contact, starts, commands)
    assert max(batch_pairs) >= 9  # the pairs did collide
    assert lone_pairs == batch_pairs
    pos = batch.positions.reshape(3, 18, 2)
    for w, world in enumerate(lone):
        if contact == "stall" or w == 0:
            # stall moves are numpy's own; world 0 lies where a lone world does
            assert np.array_equal(pos[w], world.positions)
        else:
            np.testing.assert_allclose(pos[w], world.positions, rtol=0, atol=1e-12)


def test_jammed_worlds_stay_apart_and_stall_ones_move_as_lone_worlds():
    # in a jam pymunk's sequential contact solver depends on the order in which it visits
    # the contacts, which in one space depends on every world's shapes: slide worlds then
    # move as a lone world does up to the solver's tolerance, stall worlds exactly
    starts, commands = _crowds()
    for contact in CONTACT_MODELS:
        lone, batch, lone_pairs, batch_pairs = _lone_and_batched(contact, starts, commands)
        assert min(batch_pairs[10:]) > 30  # jammed
        pos = batch.positions.reshape(3, 16, 2)
        for w, world in enumerate(lone):
            if contact == "stall":
                assert np.array_equal(pos[w], world.positions)
            assert np.abs(pos[w] - world.positions).max() < 0.1
            assert (batch.inside_arena()).all()


def test_a_world_of_frozen_robots_stays_frozen_while_others_crowd():
    world = World(R, ARENA, dt=DT, n_worlds=2)
    start = jittered_grid(16, 2.05 * R, 3)
    world.reset(np.concatenate([start, start]))
    rng = np.random.default_rng(1)
    for _ in range(40):
        vel = np.zeros((32, 2))
        vel[16:] = -start / np.linalg.norm(start, axis=1, keepdims=True) + \
            random_velocities(rng, 16, 0.5)
        world.step(vel, np.zeros(32))
    assert np.array_equal(world.positions[:16], start)
    assert np.array_equal(world.velocities[:16], np.zeros((16, 2)))
    assert not np.array_equal(world.positions[16:], start)


def test_queries_never_cross_worlds():
    world = World(R, ARENA, dt=DT, n_worlds=4)
    start = jittered_grid(9, 1.0, 2)
    world.reset(np.concatenate([start] * 4))
    for radius in (1.5, 50.0, 1e6, np.inf):
        if np.isinf(radius):
            continue
        pairs = world.neighbor_pairs(radius)
        assert np.array_equal(pairs // 9, np.repeat((pairs // 9)[:, :1], 2, axis=1))
        # every pair of one world once the radius covers the arena
        if radius > 20:
            assert len(pairs) == 4 * 9 * 8 // 2
    near = world.nearest(12)
    world_of = np.arange(36) // 9
    real = near < 36
    assert real.sum(axis=1).tolist() == [8] * 36
    assert np.array_equal(world_of[near[real]], np.repeat(world_of, 8))
    np.testing.assert_allclose(world.clearances(), np.tile(pdist_min(start), 4))


def pdist_min(pos):
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1) - 2 * R


def test_arenas_are_tiled_apart():
    world = World(R, ARENA, obstacles=[BOX], dt=DT, n_worlds=5)
    assert world.offsets.shape == (5, 2) and world.offsets[0].tolist() == [0.0, 0.0]
    width = ARENA[2] - ARENA[0]
    centres = world.offsets
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    np.fill_diagonal(d, np.inf)
    # neighbouring arenas are a diagonal and two walls apart
    assert d.min() == pytest.approx(width + world.reach_limit)
    world.reset(np.concatenate([[[1.5, 1.5]], [[-1.5, -1.5]]] * 5))
    statics = [s for s in world.space.shapes if s.body is world.space.static_body]
    assert len(statics) == 5 * (4 + 1)
    boxes = sorted((s.bb.left, s.bb.bottom) for s in statics if isinstance(s, pymunk.Poly))
    assert boxes == sorted((ox - 0.5, oy - 0.5) for ox, oy in centres.tolist())


@pytest.mark.parametrize("contact", CONTACT_MODELS)
def test_resetting_some_worlds_leaves_the_others_bit_identical(contact):
    world = World(R, ARENA, contact=contact, dt=DT, n_worlds=3)
    starts = [jittered_grid(16, 2.05 * R, s) for s in range(3)]
    world.reset(np.concatenate(starts))
    rng = np.random.default_rng(4)
    for _ in range(30):
        world.step(random_velocities(rng, 48, 1.0), np.zeros(48))
    before = [a.copy() for a in (world.positions, world.velocities, world.headings,
                                 world.angular_velocities)]
    bodies = [(tuple(b.position), tuple(b.velocity), b.angle) for b in world.bodies]
    fresh = jittered_grid(16, 2.05 * R, 9)
    world.reset(fresh, np.full(16, 0.5), worlds=[1])
    rows = np.r_[0:16, 32:48]
    for a, b in zip(before, (world.positions, world.velocities, world.headings,
                             world.angular_velocities), strict=True):
        assert np.array_equal(a[rows], b[rows])
    after = [(tuple(b.position), tuple(b.velocity), b.angle) for b in world.bodies]
    assert [after[i] for i in rows] == [bodies[i] for i in rows]
    assert np.array_equal(world.positions[16:32], fresh)
    assert np.array_equal(world.velocities[16:32], np.zeros((16, 2)))
    assert np.array_equal(world.headings[16:32], np.full(16, 0.5))
    np.testing.assert_allclose([tuple(b.position) for b in world.bodies[16:32]],
                               fresh + world.offsets[1], rtol=0, atol=1e-12)


def test_a_reset_world_starts_with_no_contact_history():
    # two robots pushed into each other: pymunk caches their contact impulse; after the
    # world is reset to a start where they touch again, the first steps must be those of
    # a fresh world (no warm start from the old episode)
    touching = np.array([[0.0, 0.0], [2 * R + 1e-4, 0.0]])
    push = np.array([[0.5, 0.0], [-0.5, 0.0]])
    batch = World(R, ARENA, dt=DT, n_worlds=2)
    batch.reset(np.concatenate([touching, touching]))
    for _ in range(5):
        batch.step(np.concatenate([push, push]), np.zeros(4))
    batch.reset(touching, worlds=[1])
    lone = make(touching)
    for _ in range(5):
        batch.step(np.concatenate([push, push]), np.zeros(4))
        lone.step(push, np.zeros(2))
    np.testing.assert_allclose(batch.positions[2:], lone.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.velocities[2:], lone.velocities, rtol=0, atol=1e-12)


@pytest.mark.parametrize("contact", CONTACT_MODELS)
@pytest.mark.parametrize("n_worlds", [1, 3])
def test_a_reset_gives_a_fresh_worlds_trajectory_whatever_ran_before(contact, n_worlds):
    # a reset of every world reuses the space (its shapes re-inserted with their ids):
    # the steps after it must be a freshly built world's, bit for bit, in a crowd where
    # contacts and their cached impulses decide every step
    n = 16 * n_worlds
    start = np.concatenate([jittered_grid(16, 2.05 * R, s) for s in range(n_worlds)])
    used = World(R, ARENA, contact=contact, dt=DT, n_worlds=n_worlds)
    used.reset(np.concatenate([jittered_grid(16, 2.05 * R, 9 + s) for s in range(n_worlds)]))
    rng = np.random.default_rng(4)
    for _ in range(40):
        used.step(random_velocities(rng, n, 1.0), np.zeros(n))
    space = used.space
    used.reset(start)
    assert used.space is space
    fresh = World(R, ARENA, contact=contact, dt=DT, n_worlds=n_worlds)
    fresh.reset(start)
    rng = np.random.default_rng(5)
    for _ in range(60):
        vel = random_velocities(rng, n, 1.0)
        used.step(vel, np.zeros(n))
        fresh.step(vel, np.zeros(n))
        assert np.array_equal(used.positions, fresh.positions)
        assert np.array_equal(used.velocities, fresh.velocities)


def test_bad_world_reset_is_rejected_and_changes_nothing():
    world = World(R, ARENA, dt=DT, n_worlds=2)
    with pytest.raises(ValueError, match="first reset places every world"):
        world.reset(np.zeros((1, 2)), worlds=[0])
    start = np.array([[0.0, 0.0], [1.0, 0.0]])
    world.reset(np.concatenate([start, start]))
    state = (world.positions, world.velocities, world.space)
    cases = [
        (dict(positions=start, worlds=[2]), "index 2 is not a world"),
        (dict(positions=start, worlds=[-1]), "index -1 is not a world"),
        (dict(positions=np.concatenate([start, start]), worlds=[1, 1]), "must not repeat"),
        (dict(positions=start[:1], worlds=[0]), "2 robots per world"),
        (dict(positions=np.zeros((3, 2)), worlds=None), "same number of robots"),
        (dict(positions=np.array([[0.0, 0.0], [0.1, 0.0]]), worlds=[1]),
         "robot 0 .* overlaps robot 1"),
        (dict(positions=start, worlds=[]), "at least one world"),
        (dict(positions=start, worlds=[0.5]), "world indices"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            world.reset(**kwargs)
    assert (world.positions, world.velocities, world.space) == state


def test_bad_world_count():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n_worlds"):
            World(R, ARENA, n_worlds=bad)


_LEAK_PROBE = """
import os, numpy as np
from swarm_envs.world import World
def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024
rng = np.random.default_rng(0)
side = np.arange(-8.5, 9.0, 1.0)
start = np.stack(np.meshgrid(side, side), -1).reshape(-1, 2)[:300]
world = World(0.2, (-30.0, -30.0, 30.0, 30.0), dt=0.05)
for _ in range(100):  # the allocator settles
    world.reset(start)
before = rss_kb()
for _ in range(100):
    world.reset(start)
print(rss_kb() - before)
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")
def test_resets_do_not_leak_memory():
    # in a fresh interpreter: a long test session's own garbage moves its RSS more
    out = subprocess.run([sys.executable, "-c", _LEAK_PROBE], capture_output=True, text=True,
                         check=True)
    # a new pymunk.batch read buffer per reset kept 49 KB per 1,000 bodies for good:
    # 1.5 MB over these 100 resets of 300 robots
    assert int(out.stdout) < 600
