"""Wall entries of the observations (swarm_envs/observations.py, docs/design.md section
11) and ORCA's use of them (baselines/orca.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import swarm_envs
from baselines import orca
from baselines.orca import ORCAPolicy
from swarm_envs import geometry
from swarm_envs.batched import BatchedSwarmEnv
from swarm_envs.observations import (
    AUTO_WALL_POINTS,
    group_layout,
    group_wall_points,
    robot_layout,
    robot_wall_points,
)
from swarm_envs.obstacles import StaticScene

needs_pyrvo = pytest.mark.skipif(not orca.orca_available(),
                                 reason="pyrvo is not installed (the orca extra)")


def _scene() -> StaticScene:
    """An arena with three convex obstacles: a square, a triangle, a thin wall stub."""
    return StaticScene.build((-6.0, -4.0, 6.0, 4.0), [
        [(-3.0, -1.0), (-1.0, -1.0), (-1.0, 1.0), (-3.0, 1.0)],
        [(1.0, 0.5), (3.0, 0.0), (2.0, 2.5)],
        [(-0.2, -4.0), (0.2, -4.0), (0.2, -2.5), (-0.2, -2.5)],
    ])


def _solids(scene: StaticScene) -> list[list[tuple[tuple[float, float], tuple[float, float]]]]:
    """The segments of each solid as Python floats."""
    bounds = [*scene.solid_starts.tolist(), len(scene.segments)]
    return [[tuple(map(tuple, seg)) for seg in scene.segments[lo:hi].tolist()]
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]


def _nearest_on_segment(q, seg):
    (x0, y0), (x1, y1) = seg
    ex, ey = x1 - x0, y1 - y0
    t = ((q[0] - x0) * ex + (q[1] - y0) * ey) / (ex * ex + ey * ey)
    t = min(1.0, max(0.0, t))
    return x0 + t * ex, y0 + t * ey


def _brute_robot_walls(points, scene, w, sensing):
    """A dense loop: every robot, every solid, every segment, Python floats."""
    out = np.zeros((len(points), w, 3))
    for i, q in enumerate(points.tolist()):
        found = []
        for solid in _solids(scene):
            best = min((_nearest_on_segment(q, seg) for seg in solid),
                       key=lambda p: math.dist(p, q))
            found.append((math.dist(best, q), best))
        found.sort(key=lambda item: item[0])
        slot = 0
        for dist, p in found:
            if dist < sensing and slot < w:
                out[i, slot] = (p[0] - q[0], p[1] - q[1], 1.0)
                slot += 1
    return out


def test_robot_wall_points_equal_a_dense_loop_over_robots_and_segments():
    scene = _scene()
    rng = np.random.default_rng(3)
    points = rng.uniform((-6, -4), (6, 4), (300, 2))
    for w, sensing in ((3, 1.5), (AUTO_WALL_POINTS, 2.5), (10, math.inf)):
        got = robot_wall_points(points, scene, w, sensing)
        np.testing.assert_allclose(got, _brute_robot_walls(points, scene, w, sensing),
                                   atol=1e-12)
        real = got[..., 2] > 0
        # the masks: a prefix of each row, and nothing beyond the 7 solids
        assert not (real[:, 1:] & ~real[:, :-1]).any()
        assert real[:, 7:].sum() == 0
        assert real.any(axis=1).mean() > 0.3  # most robots see some wall


def test_robot_wall_padding_and_ranges():
    scene = _scene()
    # in the open middle of the square's right side, 0.5 m off it: one solid in range
    points = np.array([[-0.5, 0.0], [4.5, -2.0], [-5.9, 3.8]])
    got = robot_wall_points(points, scene, 4, 0.6)
    np.testing.assert_allclose(got[0], [[-0.5, 0.0, 1.0], [0, 0, 0], [0, 0, 0], [0, 0, 0]],
                               atol=1e-12)
    assert not got[1].any()  # nothing within 0.6 m: all padding, mask 0
    # the corner: two arena walls (each its own solid), nearest first
    np.testing.assert_allclose(got[2, :2], [[-0.1, 0.0, 1.0], [0.0, 0.2, 1.0]], atol=1e-12)
    assert not got[2, 2:].any()
    # exactly at the range: padding (strictly within)
    assert not robot_wall_points(np.array([[-0.5, 0.0]]), scene, 2, 0.5).any()
    assert robot_wall_points(points, scene, 0, 1.0).shape == (3, 0, 3)
    # a NaN point sees nothing rather than NaN
    assert not robot_wall_points(np.array([[np.nan, 0.0]]), scene, 2, 9.0).any()


def test_group_wall_points_against_dense_segments():
    scene = _scene()
    rng = np.random.default_rng(5)
    g = 12
    ellipses = np.column_stack([rng.uniform(-5, 5, g), rng.uniform(-3, 3, g),
                                rng.uniform(-np.pi, np.pi, g), rng.uniform(0.5, 2.5, g),
                                rng.uniform(0.5, 2.5, g)])
    w = 9  # more slots than the 7 solids: two padding rows
    got = group_wall_points(ellipses, scene, w)
    tau = np.linspace(0.0, 1.0, 4001)
    for j, e in enumerate(ellipses):
        best = []
        for solid in _solids(scene):
            pts = np.concatenate([np.asarray(p0) + tau[:, None] * (np.subtract(p1, p0))
                                  for p0, p1 in solid])
            best.append(float(geometry.radial_distance(pts, e).min()))
        # the dense minimum is an upper bound within the sampling's reach of the true one
        np.testing.assert_allclose(got[j, :7, 2], np.sort(best), atol=2e-3)
        assert (got[j, :7, 2] <= np.sort(best) + 1e-6).all()
        assert np.all(np.diff(got[j, :7, 2]) >= 0)
        np.testing.assert_array_equal(got[j, :7, 3], 1.0)
        assert not got[j, 7:].any()
        # each entry's point is on its solid and has the entry's radial distance
        point = got[j, :7, 0:2] + e[0:2]
        np.testing.assert_allclose(geometry.radial_distance(point, e), got[j, :7, 2],
                                   atol=1e-9)
        # ... on the solid whose dense minimum it matches, one entry per solid
        owners = []
        for slot in range(7):
            gaps = [min(math.dist(_nearest_on_segment(point[slot], seg), point[slot])
                        for seg in solid) for solid in _solids(scene)]
            # (the stub stands on the arena's wall: a point can lie on two solids)
            on = [k for k in range(7) if gaps[k] < 1e-9 and k not in owners]
            assert on
            owner = min(on, key=lambda k: abs(got[j, slot, 2] - best[k]))
            assert abs(got[j, slot, 2] - best[owner]) < 2e-3
            owners.append(owner)
        assert sorted(owners) == list(range(7))
    assert not group_wall_points(np.full((1, 5), np.nan), scene, 3).any()


def test_auto_keeps_the_spaces_of_scenes_without_obstacles():
    for name in ("headon", "crossing", "epuck", "shared_goal"):
        env = swarm_envs.parallel_env(name, "both")
        assert env.observer.n_wall_points == 0
        assert env.observation_space("robot_0").shape == (91,)
        assert env.observation_space("group_0").shape == (38,)
        assert env.robot_layout.names == robot_layout(8, 3).names
        assert env.group_layout.names == group_layout(3).names
    env = swarm_envs.parallel_env("headon", "both", n_wall_points=2)  # the arena's walls
    assert env.observation_space("robot_0").shape == (97,)
    assert env.observation_space("group_0").shape == (46,)


@pytest.mark.parametrize("name", ["bottleneck", "corridor", "cross_corridors"])
def test_auto_gives_walled_scenes_wall_entries(name):
    env = swarm_envs.parallel_env(name, "both")
    assert env.observer.n_wall_points == AUTO_WALL_POINTS
    assert env.observation_space("robot_0").shape == (91 + 3 * AUTO_WALL_POINTS,)
    assert env.observation_space("group_0").shape == (38 + 4 * AUTO_WALL_POINTS,)
    assert env.robot_layout["walls"].shape == (AUTO_WALL_POINTS, 3)
    plain = swarm_envs.parallel_env(name, "both", n_wall_points=0)
    assert plain.observation_space("robot_0").shape == (91,)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "many", None])
def test_bad_n_wall_points_is_named(bad):
    with pytest.raises(ValueError, match="n_wall_points"):
        swarm_envs.parallel_env("bottleneck", n_wall_points=bad)
    with pytest.raises(ValueError, match="n_wall_points"):
        BatchedSwarmEnv("bottleneck", "robots", 2, n_wall_points=bad)


def test_env_wall_entries_are_the_array_functions_of_the_state():
    env = swarm_envs.parallel_env("bottleneck", "both", n_robots=16, robot_model="unicycle")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step({a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                  for a in env.agents})
    sim = env.sim
    # half of the robots next to the wall stubs (walls in range), half in the open
    x = np.array([-0.9, -0.3, 0.3, 0.9])
    pos = np.concatenate([np.column_stack([x, np.full(4, 2.5)]),
                          np.column_stack([x, np.full(4, -2.5)]),
                          np.column_stack([np.linspace(-8, -4, 8), np.zeros(8)])])
    sim.world.reset(pos, sim.headings)
    r = env.robot_observations()
    g = env.group_observations()
    points, _ = sim.control_points()
    scene = sim.world.scene
    want = _brute_robot_walls(points, scene, 4, env.observer.sensing_radius)
    np.testing.assert_allclose(env.robot_layout.get(r, "walls"), want, atol=1e-5)
    seen = int((want[..., 2] > 0).sum())
    assert seen >= 8
    np.testing.assert_allclose(env.group_layout.get(g, "walls"),
                               group_wall_points(sim.ellipses, scene, 4), atol=1e-4)
    for row in r:
        assert env.observation_space("robot_0").contains(row)


def test_batched_worlds_see_their_own_walls():
    kwargs = {"n_robots": 10, "robot_model": "holonomic"}
    batch = BatchedSwarmEnv("corridor", "both", 3, **kwargs)
    obs, _ = batch.reset(seed=4)
    assert obs["robots"].shape == (3, 10, 91 + 3 * AUTO_WALL_POINTS)
    assert obs["groups"].shape == (3, 2, 38 + 4 * AUTO_WALL_POINTS)
    single = swarm_envs.parallel_env("corridor", "both", **kwargs)
    first, _ = single.reset(seed=6)  # world 2 of the batch
    np.testing.assert_array_equal(obs["robots"][2],
                                  np.stack([first[a] for a in single.robot_agents]))
    np.testing.assert_array_equal(obs["groups"][2],
                                  np.stack([first[a] for a in single.group_agents]))


def test_parallel_api_on_a_walled_scene():
    parallel_api_test(swarm_envs.parallel_env("bottleneck", "both", n_robots=6,
                                              max_cycles=30), num_cycles=25)


# --------------------------------------------------------------------------- ORCA
def _orca(velocity_input: bool = True, **params) -> tuple[ORCAPolicy, object]:
    layout = robot_layout(8, 3, 4)
    policy = ORCAPolicy(layout, radius=0.25, max_speed=0.7, dt=0.05,
                        velocity_input=velocity_input, action_scale=0.7 if velocity_input
                        else 1.4, neighbor_dist=1.1, **params)
    return policy, layout


def _obs(layout, rows: list[dict]) -> np.ndarray:
    obs = np.zeros((len(rows), layout.size))
    for i, row in enumerate(rows):
        for name, value in row.items():
            field = layout.get(obs, name)
            field[i] = value
    return obs.astype(np.float32)


@needs_pyrvo
def test_orca_stops_at_a_wall_ahead_and_keeps_the_slide_along_it():
    """A wall 'd' ahead along +x: the new velocity's component into it is at most
    (d - r_orca) / time_horizon_obst (RVO2's obstacle line seen face on), exactly that
    when the preferred velocity points into it, and the component along it is kept."""
    policy, layout = _orca()
    r_orca = 0.25 * 1.1
    for d in (1.0, 0.6, 0.4, 0.3, 0.26, 0.2):
        rows = [{"velocity": v, "goal": goal, "walls": [(d, 0.0, 1.0)] + [(0, 0, 0)] * 3}
                for v in ((0.7, 0.0), (0.0, 0.0), (0.4, -0.5))
                for goal in ((10.0, 0.0), (10.0, 2.0))]
        v = policy.velocities(_obs(layout, rows))
        bound = max(d - r_orca, 0.0)
        assert (v[:, 0] <= bound + 1e-6).all()
        pref = policy.preferred_velocities(_obs(layout, rows))
        # the closest velocity to the preferred one within the half-plane
        np.testing.assert_allclose(v[:, 0], np.minimum(pref[:, 0], bound), atol=1e-5)
        np.testing.assert_allclose(v[:, 1], pref[:, 1], atol=1e-5)
    # the same robots without walls go at top speed into it
    blind, layout = _orca(walls=False)
    v = blind.velocities(_obs(layout, [{"goal": (10.0, 0.0),
                                        "walls": [(0.3, 0.0, 1.0)] + [(0, 0, 0)] * 3}]))
    np.testing.assert_allclose(v, [[0.7, 0.0]], atol=1e-5)


@needs_pyrvo
def test_orca_in_a_corner_and_pressed_by_a_neighbour():
    policy, layout = _orca()
    corner = [(0.3, 0.0, 1.0), (0.0, 0.4, 1.0), (0, 0, 0), (0, 0, 0)]
    v = policy.velocities(_obs(layout, [{"goal": (5.0, 5.0), "walls": corner}]))
    assert v[0, 0] <= 0.3 - 0.275 + 1e-6 and v[0, 1] <= 0.4 - 0.275 + 1e-6
    # touching the wall ahead while a neighbour overlaps from behind, coming on fast:
    # the neighbour's line asks for +x, the wall forbids it; the wall wins
    nb = [(-0.45, 0.0, 0.7, 0.0, 1.0, 1.0)] + [(0.0,) * 6] * 7
    v = policy.velocities(_obs(layout, [{"goal": (5.0, 0.0), "neighbors": nb,
                                         "walls": [(0.26, 0.0, 1.0)] + [(0, 0, 0)] * 3}]))
    assert v[0, 0] <= 1e-6
    # acceleration models: too fast for the wall's half-plane (0.5 m/s against 0.225),
    # the command brakes as hard as the model allows, straight away from the wall
    accel, layout = _orca(velocity_input=False)
    rows = [{"velocity": (0.5, 0.0), "goal": (5.0, 0.0),
             "walls": [(0.5, 0.0, 1.0)] + [(0, 0, 0)] * 3}]
    np.testing.assert_allclose(accel.act_robots(_obs(layout, rows)), [[-1.0, 0.0]],
                               atol=1e-6)


@needs_pyrvo
def test_orca_never_commands_into_an_observed_wall_over_an_episode():
    env = swarm_envs.parallel_env("bottleneck", "robots", n_robots=12, robot_model="kinematic",
                                  distance=8.0, door_width=2.0, max_cycles=150)
    policy = ORCAPolicy.for_env(env)
    assert policy.n_walls == AUTO_WALL_POINTS
    obs, _ = env.reset(seed=2)
    constrained = 0
    while env.agents:
        o = np.stack([obs[a] for a in env.robot_agents])
        normal, offset, real = policy.wall_constraints(o)
        v = policy.act_robots(o) * env.robot_action_scale
        assert (np.einsum("nwk,nk->nw", normal, v) >= offset - 1e-6).all()
        constrained += int(real.sum())
        obs = env.step(policy(obs))[0]
    assert constrained > 50  # the robots did meet walls


def test_group_wall_distances_agree_with_geometry():
    """The nested grids find geometry.segment_radial_distance's minimum (the golden-
    section search) on random pairs: to 1e-4 m on nearly all, never far off."""

    scene = _scene()
    rng = np.random.default_rng(11)
    g = 300
    e = np.column_stack([rng.uniform(-6, 6, g), rng.uniform(-4, 4, g),
                         rng.uniform(-4, 4, g), rng.uniform(0.2, 5, g), rng.uniform(0.2, 5, g)])
    segs = scene.segments
    s = len(segs)
    d, p = geometry.segment_radial_distances(e, segs)
    want, _ = geometry.segment_radial_distance(np.repeat(e, s, axis=0), np.tile(segs, (g, 1, 1)))
    diff = np.abs(d.ravel() - want)
    assert np.mean(diff < 1e-4) > 0.999 and diff.max() < 0.02
    # the points are on their segments and have the distances
    gaps, _ = geometry.point_segment_distance(p.reshape(-1, 2), segs)
    assert np.take_along_axis(gaps, np.tile(np.arange(s), g)[:, None], axis=1).max() < 1e-9
    np.testing.assert_allclose(geometry.radial_distance(p, e[:, None, :]), d, atol=1e-9)
