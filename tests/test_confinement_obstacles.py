"""The groups track's ellipses stay off the obstacles inside the arena (docs/design.md
section 5.5): ``geometry.flatten_ellipses`` against support functions taken from dense
borders, ``control.obstacle_clearances`` against densely sampled polygon boundaries, and
the sim under group actions that push into the walls."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import SwarmSim, control, geometry
from swarm_envs.obstacles import StaticScene

TRIANGLE = np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 2.0]])
HEXAGON = np.column_stack([8.0 + 2.0 * np.cos(np.arange(6) * np.pi / 3),
                           2.0 * np.sin(np.arange(6) * np.pi / 3)])
BOX = np.array([[-6.0, -1.0], [-4.0, -1.0], [-4.0, 3.0], [-6.0, 3.0]])
SCENE = StaticScene.build((-12.0, -8.0, 12.0, 8.0), [TRIANGLE, HEXAGON, BOX])


def _border(ellipse: np.ndarray, n: int = 4000) -> np.ndarray:
    return geometry.Ellipse.from_array(ellipse).boundary(n)


def _dense_support(ellipse: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The support function along each of ``directions`` (..., 2) from many border
    points."""
    return ((_border(ellipse, 20000) - ellipse[:2]) @ directions.T).max(axis=0)


def _dense_clearance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distances of points to a polygon's boundary from 1,000 samples per edge, negative
    inside (an independent reference for ``obstacle_clearances``)."""
    nxt = np.roll(polygon, -1, axis=0)
    t = np.linspace(0.0, 1.0, 1001)
    boundary = (polygon[:, None] + t[None, :, None] * (nxt - polygon)[:, None]).reshape(-1, 2)
    d = np.hypot(*(points[:, None] - boundary[None]).transpose(2, 0, 1)).min(axis=1)
    edge = nxt - polygon
    normal = np.column_stack([edge[:, 1], -edge[:, 0]])
    inside = (((points[:, None] - polygon[None]) * normal[None]).sum(axis=2) < 0).all(axis=1)
    return np.where(inside, -d, d)


def test_flattening_sets_the_support_along_the_normal_and_shrinks_every_other() -> None:
    rng = np.random.default_rng(0)
    angles = np.linspace(0.0, 2.0 * np.pi, 90, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    for _ in range(40):
        e = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-4, 4), *rng.uniform(0.3, 5, 2)])
        a = rng.uniform(0, 2 * np.pi)
        n = np.array([np.cos(a), np.sin(a)])
        h = float(_dense_support(e, n))
        room = rng.uniform(0.05, 0.95) * h
        out = geometry.flatten_ellipses(e[None], n[None, None], np.array([[room]]))[0]
        assert float(_dense_support(out, n)) == pytest.approx(room, abs=1e-5 * h)
        assert (_dense_support(out, directions) <= _dense_support(e, directions) + 1e-6).all()
        # inside the ellipse, with the area scaled by room / h
        assert (geometry.radial_distance(_border(out, 400), e) <= 1e-9).all()
        assert out[3] * out[4] == pytest.approx(e[3] * e[4] * room / h, rel=1e-5)
        np.testing.assert_array_equal(out[:2], e[:2])


def test_flattening_against_several_walls_meets_each() -> None:
    # an ellipse wedged between three walls: each support is at most its room afterwards
    e = np.array([[0.0, 0.0, 0.6, 4.0, 2.0]])
    angles = np.array([0.2, 1.9, 3.7])
    normals = np.column_stack([np.cos(angles), np.sin(angles)])[None]
    room = np.array([[1.5, 2.0, 1.0]])
    out = geometry.flatten_ellipses(e, normals, room)[0]
    assert (_dense_support(out, normals[0]) <= room[0] + 1e-5).all()


def test_an_ellipse_no_wall_reaches_comes_back_bit_for_bit() -> None:
    e = np.array([[1.0, 2.0, 0.4, 3.0, 1.0], [0.0, 0.0, 0.0, 1.0, 1.0]])
    normals = np.tile([1.0, 0.0], (2, 1, 1))
    room = np.array([[np.inf], [0.5]])
    out = geometry.flatten_ellipses(e, normals, room)
    np.testing.assert_array_equal(out[0], e[0])
    np.testing.assert_allclose(out[1], [0.0, 0.0, 0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="normals"):
        geometry.flatten_ellipses(e, normals[:, :, :1], room)


def test_clearances_match_a_dense_boundary() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-11, 11, (800, 2))
    d, unit = control.obstacle_clearances(points, SCENE)
    for j, polygon in enumerate(SCENE.polygons):
        ref = _dense_clearance(points, polygon)
        np.testing.assert_allclose(d[:, j], ref, atol=3e-3)
        # the unit vector leads from the nearest point out to the point (outside) and
        # out of the polygon (inside: to the nearest edge)
        np.testing.assert_allclose(np.hypot(*unit[:, j].T), 1.0)
        outside = d[:, j] > 0.05
        nearest = points[outside] - d[outside, j, None] * unit[outside, j]
        np.testing.assert_allclose(_dense_clearance(nearest, polygon), 0.0, atol=3e-3)
        inside = d[:, j] < -0.05
        out = points[inside] - d[inside, j, None] * unit[inside, j]
        np.testing.assert_allclose(_dense_clearance(out, polygon), 0.0, atol=3e-3)


def test_a_centre_inside_an_obstacle_is_pushed_out_to_the_floor_and_loses_its_inward_velocity(
) -> None:
    # inside BOX, 0.3 m from its right face, a circle of radius 1 far from any other
    # solid: pushed out along +x to the arena's floor, r + m h = 0.25 + 0.5 = 0.75 m,
    # and flattened along x to the 0.5 m left between the margin and the face
    margin = 0.25
    e = np.array([[-4.3, 1.0, 0.0, 1.0, 1.0]])
    v = np.array([[-0.5, 0.4]])
    out_e, out_v = control.confine_groups(e, v, SCENE.arena, margin, scene=SCENE)
    np.testing.assert_allclose(out_e[0], [-3.25, 1.0, 0.0, 0.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(out_v, [[0.0, 0.4]])


def test_between_two_obstacles_the_centre_is_held_two_radii_off_without_the_floor() -> None:
    # a passage 1.5 m wide, narrower than twice the floor (2 x 0.75 m): the centre, 0.2 m
    # from the left block, is held at 2 r = 0.5 m and the ellipse flattened to the
    # 0.25 m between the margin and that block
    left = np.array([[-4.0, -3.0], [-1.0, -3.0], [-1.0, 3.0], [-4.0, 3.0]])
    right = np.array([[0.5, -3.0], [4.0, -3.0], [4.0, 3.0], [0.5, 3.0]])
    scene = StaticScene.build((-10.0, -6.0, 10.0, 6.0), [left, right])
    e = np.array([[-0.8, 0.0, 0.0, 1.0, 1.0]])
    out_e, _ = control.confine_groups(e, np.zeros((1, 2)), scene.arena, 0.25, scene=scene)
    np.testing.assert_allclose(out_e[0], [-0.5, 0.0, 0.0, 0.25, 1.0], atol=1e-12)


def test_groups_away_from_the_obstacles_are_returned_as_they_were() -> None:
    e = np.array([[0.0, -5.0, 0.3, 2.0, 1.0], [-9.0, 5.0, 0.0, 1.0, 1.5]])
    v = np.array([[1.0, 0.0], [0.0, -1.0]])
    out_e, out_v = control.confine_groups(e, v, SCENE.arena, 0.25, scene=SCENE)
    assert out_e is e and out_v is v
    # with one group at an obstacle, the other keeps its exact values
    e2 = np.concatenate([e, [[1.0, 3.0, 0.0, 1.5, 1.0]]])
    out_e2, _ = control.confine_groups(e2, np.zeros((3, 2)), SCENE.arena, 0.25,
                                       scene=SCENE)
    np.testing.assert_array_equal(out_e2[:2], e)
    assert not np.array_equal(out_e2[2], e2[2])


def _push_into_the_walls(sim: SwarmSim, rng: np.random.Generator, step: int) -> np.ndarray:
    """Group accelerations beyond the cap: uniform directions that change every 40 steps,
    and every other 40 steps towards the nearest obstacle."""
    g = len(sim.ellipses)
    if (step // 40) % 2:
        d, unit = control.obstacle_clearances(sim.ellipses[:, :2], sim.world.scene)
        return -100.0 * unit[np.arange(g), d.argmin(axis=1)]
    a = np.random.default_rng(step // 40).uniform(0, 2 * np.pi, g) + rng.normal(0, 0.1, g)
    return 100.0 * np.column_stack([np.cos(a), np.sin(a)])


@pytest.mark.parametrize("name, kwargs", [
    ("bottleneck", {"n_robots": 12, "door_width": 3.0}),
    ("corridor", {"n_robots": 12}),
    ("cross_corridors", {"n_robots": 12, "n_groups": 4}),
])
def test_groups_pushed_into_the_walls_stay_off_the_obstacles(name: str, kwargs: dict) -> None:
    sim = SwarmSim(name, n_worlds=2, **kwargs)
    sim.reset(5)
    scene, r = sim.world.scene, sim.radius
    lo, hi = np.array(sim.scenario.arena[:2]), np.array(sim.scenario.arena[2:])
    rng = np.random.default_rng(0)
    flattened = np.zeros(len(sim.ellipses), dtype=bool)
    for step in range(240):
        sim.step(group_actions=_push_into_the_walls(sim, rng, step),
                 shape_actions=rng.uniform(-1, 1, (len(sim.ellipses), 3)))
        e = sim.ellipses
        centre_clear, _ = control.obstacle_clearances(e[:, :2], scene)
        assert (centre_clear >= 2 * r - 1e-9).all(), f"step {step}: a centre is too near"
        assert ((e[:, :2] >= lo) & (e[:, :2] <= hi)).all(), f"step {step}: outside"
        border = np.concatenate([_border(x, 256) for x in e])
        clear, _ = control.obstacle_clearances(border, scene)
        assert clear.min() >= r - 1e-6, f"step {step}: an ellipse reaches an obstacle"
        flattened |= ~np.isclose(e[:, 3:], sim.free_ellipses[:, 3:]).all(axis=1)
    assert flattened.any()


def test_confine_obstacles_off_is_the_arena_alone_and_must_be_a_flag() -> None:
    runs = {}
    for flag in (True, False):
        sim = SwarmSim("cross_corridors", n_robots=12, n_groups=4,
                       group={"confine_obstacles": flag})
        sim.reset(2)
        rng = np.random.default_rng(0)
        for step in range(120):
            sim.step(group_actions=_push_into_the_walls(sim, rng, step))
        runs[flag] = sim
    clear, _ = control.obstacle_clearances(runs[False].ellipses[:, :2], runs[False].world.scene)
    assert clear.min() < 0.0  # unheld, some centre went into a block
    held, _ = control.obstacle_clearances(runs[True].ellipses[:, :2], runs[True].world.scene)
    assert held.min() >= 2 * runs[True].radius - 1e-9
    with pytest.raises(TypeError, match="GroupGains.confine_obstacles"):
        SwarmSim("corridor", n_robots=12, group={"confine_obstacles": "yes"})


def test_solid_gaps_are_the_distances_between_the_solids() -> None:
    gaps = SCENE.solid_gaps
    # TRIANGLE to HEXAGON: vertex (3, 0) to the hexagon's vertex (6, 0); TRIANGLE to BOX:
    # the box's right face x = -4 to the vertex (0, 0); to the walls: the nearest vertex
    assert gaps[0, 1] == pytest.approx(3.0)
    assert gaps[0, 2] == pytest.approx(4.0)
    np.testing.assert_allclose(gaps[2, 3:], [7.0, 16.0, 5.0, 6.0])
    np.testing.assert_array_equal(np.diag(gaps[:, :3]), 0.0)
    np.testing.assert_allclose(gaps[:, :3], gaps[:, :3].T)
    touching = StaticScene.build((-6.0, -1.0, 6.0, 8.0), [BOX])
    assert touching.solid_gaps[0, 1 + 0] == 0.0  # BOX stands on the bottom wall


def test_the_support_function_matches_a_dense_border() -> None:
    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-3, 3, (20, 2)), rng.uniform(-4, 4, 20),
                         rng.uniform(0.2, 4, (20, 2))])
    a = rng.uniform(0, 2 * np.pi, 20)
    m = np.column_stack([np.cos(a), np.sin(a)])
    dense = np.array([float(_dense_support(x, d)) for x, d in zip(e, m, strict=True)])
    np.testing.assert_allclose(geometry.ellipse_support(e, m), dense, rtol=1e-6)
