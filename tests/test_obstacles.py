"""The static scene as data (``swarm_envs.obstacles``) and the controllers' wall terms:
the robots' wall repulsion (``control.wall_repulsion``) and the group level's
``control.obstacle_forces``, against hand-checked cases, dense sampling and finite
differences."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import control, geometry
from swarm_envs.control import GroupGains, RepulsionGains
from swarm_envs.obstacles import ARENA_WALL, StaticScene
from swarm_envs.scenarios import make_scenario
from swarm_envs.sim import SwarmSim
from swarm_envs.world import World

BOX = np.array([[1.0, -1.0], [2.0, -1.0], [2.0, 1.0], [1.0, 1.0]])


def _inside_polygon(p: np.ndarray, verts: np.ndarray) -> bool:
    edge = np.roll(verts, -1, axis=0) - verts
    rel = p - verts
    return bool((edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0] > 0).all())


def test_scene_holds_every_edge_and_wall_with_normals_into_the_free_space() -> None:
    tri = np.array([[-3.0, 2.0], [-2.0, 2.0], [-2.5, 3.0]])[::-1]  # clockwise on input
    scene = StaticScene.build((-5.0, -4.0, 5.0, 4.0), [BOX, tri])
    assert scene.segments.shape == (4 + 3 + 4, 2, 2)
    assert scene.owner.tolist() == [0] * 4 + [1] * 3 + [ARENA_WALL] * 4
    assert scene.solid_starts.tolist() == [0, 4, 7, 8, 9, 10]
    # consecutive edges of a polygon chain, and each polygon closes
    for j, poly in enumerate(scene.polygons):
        edges = scene.segments[scene.owner == j]
        np.testing.assert_array_equal(edges[:, 0], poly)
        np.testing.assert_array_equal(edges[:, 1], np.roll(poly, -1, axis=0))
    mid = scene.segments.mean(axis=1)
    np.testing.assert_allclose(np.hypot(*scene.normals.T), 1.0)
    for k, (m, nrm) in enumerate(zip(mid, scene.normals, strict=True)):
        ahead, behind = m + 1e-3 * nrm, m - 1e-3 * nrm
        if scene.owner[k] == ARENA_WALL:
            xmin, ymin, xmax, ymax = scene.arena
            assert xmin < ahead[0] < xmax and ymin < ahead[1] < ymax
            assert not (xmin < behind[0] < xmax and ymin < behind[1] < ymax)
        else:
            poly = scene.polygons[scene.owner[k]]
            assert not _inside_polygon(ahead, poly) and _inside_polygon(behind, poly)
    assert not scene.segments.flags.writeable and not scene.normals.flags.writeable


@pytest.mark.parametrize("arena, polygons, error, match", [
    ((0.0, 0.0, 1.0), (), ValueError, "got 3 values"),
    ((1.0, 0.0, 0.0, 1.0), (), ValueError, "xmin < xmax"),
    ((0.0, 0.0, 1.0, 1.0), BOX, TypeError, "not a single array"),
    ((0.0, 0.0, 1.0, 1.0), [BOX[:2]], ValueError, r"obstacles\[0\]"),
    ((0.0, 0.0, 1.0, 1.0), [BOX, BOX[[0, 2, 1, 3]]], ValueError, r"obstacles\[1\]"),
])
def test_a_bad_scene_is_an_error_naming_the_culprit(arena, polygons, error, match) -> None:
    with pytest.raises(error, match=match):
        StaticScene.build(arena, polygons)


def test_the_world_builds_its_static_shapes_from_the_scene() -> None:
    sc = make_scenario("bottleneck", n_robots=6)
    world = World(sc.robot_radius, sc.arena, sc.obstacles, n_worlds=2)
    world.reset(np.repeat(sc.starts[:1], 2, axis=0))
    assert len(world.scene.polygons) == len(sc.obstacles) == 2
    for a, b in zip(world.scene.polygons, StaticScene.from_scenario(sc).polygons, strict=True):
        np.testing.assert_array_equal(a, b)
    statics = [s for s in world.space.shapes if s.body is world.space.static_body]
    assert len(statics) == 2 * (4 + len(sc.obstacles))


def test_point_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-4, 4, (25, 2))
    seg = rng.uniform(-4, 4, (7, 2, 2))
    dist, away = geometry.point_segment_distance(pts, seg)
    tau = np.linspace(0.0, 1.0, 20001)
    for k in range(len(seg)):
        dense = seg[k, 0] + tau[:, None] * (seg[k, 1] - seg[k, 0])
        want = np.min(np.hypot(*(pts[:, None, :] - dense[None]).transpose(2, 0, 1)), axis=1)
        np.testing.assert_allclose(dist[:, k], want, atol=1e-3)
    # away is the vector from the nearest point, of length dist
    np.testing.assert_allclose(np.hypot(away[..., 0], away[..., 1]), dist, atol=1e-12)


def _khatib(gap: float, g: RepulsionGains) -> float:
    return min(max(g.k_r * (1.0 / gap - 1.0 / g.delta) / gap**2, 0.0), g.cap)


def test_wall_repulsion_is_f_r_on_the_gap_to_the_nearest_point_of_each_solid() -> None:
    g = RepulsionGains(k_r=1.0, delta=2.0, cap=16.0, walls=True)
    r = 0.25
    scene = StaticScene.build((-10.0, -10.0, 10.0, 10.0), [BOX])
    # in front of the box's left face, level with its corner at (1, 1): the face and the
    # top edge share the nearest point; one push, normal to the face
    points = np.array([[0.0, 1.0], [0.0, 0.0], [-5.0, 0.0], [0.0, 9.5]])
    f = control.wall_repulsion(points, scene, r, g)
    np.testing.assert_allclose(f[0], [-_khatib(1.0 - r, g), 0.0])
    np.testing.assert_allclose(f[1], [-_khatib(1.0 - r, g), 0.0])
    np.testing.assert_allclose(f[2], 0.0)  # beyond delta of everything
    # near the top arena wall: pushed down into the arena, capped
    np.testing.assert_allclose(f[3], [0.0, -_khatib(0.5 - r, g)])
    # the cap holds for the sum
    corner = control.wall_repulsion(np.array([[9.7, 9.7]]), scene, r, g)
    assert np.hypot(*corner[0]) == pytest.approx(g.cap)


def test_a_command_loses_what_pushes_into_a_wall_it_touches_and_gains_the_walls_f_r() -> None:
    g = RepulsionGains(k_r=1.0, delta=2.0, cap=16.0, walls=True)
    r = 0.25
    scene = StaticScene.build((-10.0, -10.0, 10.0, 10.0), [BOX])
    # touching the box's left face (x = 1), within r of it, and 2 r away
    points = np.array([[0.75, 0.0], [0.6, 0.0], [0.5, 0.0], [0.0, 5.0]])
    u = np.array([[3.0, -2.0], [3.0, -2.0], [3.0, -2.0], [3.0, -2.0]])
    out = control.wall_command(points, u, scene, r, g)
    f = control.wall_repulsion(points, scene, r, g)
    np.testing.assert_allclose(out[:2], np.array([[0.0, -2.0], [0.0, -2.0]]) + f[:2])
    np.testing.assert_allclose(out[2:], u[2:] + f[2:])  # beyond r: only F_r is added
    # what points away from the wall, or along it, is kept
    away = np.array([[-3.0, 1.0]])
    np.testing.assert_allclose(control.wall_command(points[:1], away, scene, r, g),
                               away + f[:1])
    # in a corner of the arena both walls take their share
    corner = control.wall_command(np.array([[9.7, 9.7]]), np.array([[1.0, 2.0]]), scene, r, g)
    np.testing.assert_allclose(corner, control.wall_repulsion(np.array([[9.7, 9.7]]), scene,
                                                              r, g))
    with pytest.raises(ValueError, match="RepulsionGains.walls"):
        RepulsionGains(walls=2)


def _fd_direction(e: np.ndarray, seg: np.ndarray, h: float = 1e-6) -> np.ndarray:
    grad = np.zeros(2)
    for a in range(2):
        step = np.zeros(5)
        step[a] = h
        hi, _ = geometry.segment_radial_distance(e + step, seg)
        lo, _ = geometry.segment_radial_distance(e - step, seg)
        grad[a] = (hi[0] - lo[0]) / (2 * h)
    return grad / np.hypot(*grad)


@pytest.mark.parametrize("ellipse", [
    [0.0, 0.3, 0.4, 2.0, 1.0],    # the segment's nearest point inside it: normal push
    [0.4, 0.0, -0.3, 1.5, 1.2],   # nearest at an end point (a door's edge)
    [0.0, 1.5, 1.0, 2.5, 0.8],
])
def test_obstacle_force_is_the_depth_along_the_distances_gradient(ellipse) -> None:
    e = np.array([ellipse])
    seg = np.array([[[1.0, -1.0], [1.0, 3.0]]])
    normals = np.array([[-1.0, 0.0]])
    c = 0.25
    d, _ = geometry.segment_radial_distance(e, seg)
    assert c - d[0] > 0
    f = control.obstacle_forces(e, seg, normals, c)
    assert np.hypot(*f[0]) == pytest.approx(c - d[0], rel=1e-9)
    np.testing.assert_allclose(f[0] / np.hypot(*f[0]), _fd_direction(e, seg), atol=1e-5)


def test_obstacle_force_cases() -> None:
    seg = np.array([[[1.0, -5.0], [1.0, 5.0]]])
    normals = np.array([[-1.0, 0.0]])
    # a circle of radius 1 centred 0.5 from the wall: normal push of depth 0.5 + c
    f = control.obstacle_forces(np.array([[0.5, 0.0, 0.0, 1.0, 1.0]]), seg, normals, 0.25)
    np.testing.assert_allclose(f, [[-0.75, 0.0]], atol=1e-6)
    # apart by more than the clearance: nothing
    f = control.obstacle_forces(np.array([[-0.5, 0.0, 0.0, 1.0, 1.0]]), seg, normals, 0.25)
    np.testing.assert_array_equal(f, 0.0)
    # the wall through the centre: no gradient, the free-side normal
    f = control.obstacle_forces(np.array([[1.0, 0.0, 0.0, 1.0, 1.0]]), seg, normals, 0.0)
    assert f[0, 0] < 0 and f[0, 1] == 0.0
    # a symmetric doorway: the two edges' lateral pushes cancel, the backward ones add
    door = np.array([[[1.0, 0.8], [1.0, 5.0]], [[1.0, -5.0], [1.0, -0.8]]])
    f = control.obstacle_forces(np.array([[0.5, 0.0, 0.0, 1.0, 1.0]]), door,
                                np.array([[-1.0, 0.0], [-1.0, 0.0]]), 0.0)
    assert f[0, 0] < 0 and abs(f[0, 1]) < 1e-6


def test_the_group_term_is_added_only_with_its_gain() -> None:
    sc = make_scenario("bottleneck", n_robots=6)
    scene = StaticScene.from_scenario(sc)
    e = np.array([[-0.5, 0.0, 0.0, 4.0, 4.0], [8.0, 0.0, 0.0, 1.0, 1.0]])
    v, goals = np.zeros((2, 2)), sc.goals
    base = control.group_control(e, v, goals, GroupGains(), scene=scene, clearance=0.25)
    np.testing.assert_array_equal(base, control.group_control(e, v, goals, GroupGains()))
    on = control.group_control(e, v, goals, GroupGains(k_obstacle=2.0), scene=scene,
                               clearance=0.25)
    want = 2.0 * control.obstacle_forces(e, scene.segments, scene.normals, 0.25)
    np.testing.assert_allclose(on - base, want)
    assert np.abs(want[0]).max() > 0 and np.abs(want[1]).max() == 0
    with pytest.raises(ValueError, match="k_obstacle"):
        GroupGains(k_obstacle=-1.0)


def test_the_sim_passes_its_scene_to_both_levels() -> None:
    walls = {"repulsion": {"walls": True}}
    sim = SwarmSim("bottleneck", n_robots=6, hierarchical=walls, flat=walls,
                   group={"k_obstacle": 2.0})
    sim.reset(0)
    plain = SwarmSim("bottleneck", n_robots=6, wall_repulsion=False)
    plain.reset(0)
    assert len(sim.world.scene.segments) == 12
    points, _ = sim.control_points()
    for name in ("hierarchical", "flat"):
        want = control.wall_command(points, plain.scripted_robot_actions(controller=name),
                                    sim.world.scene, sim.radius,
                                    sim.hierarchical_gains.repulsion)
        np.testing.assert_allclose(sim.scripted_robot_actions(controller=name), want)
    np.testing.assert_allclose(
        sim.scripted_group_actions() - plain.scripted_group_actions(),
        2.0 * control.obstacle_forces(sim.ellipses, sim.world.scene.segments,
                                      sim.world.scene.normals, sim.radius))


def test_the_walls_share_of_f_r_takes_a_stalled_group_through_a_door_narrower_than_it():
    """10 unicycles under stall, a 2 m door (seed 0): without the wall terms 7 robots
    are still short of their checkpoints at 1,500 iterations, pinned at the wall; with
    them (the scene's default) every robot reaches its goal."""
    from baselines.scripted import HierarchicalPolicy

    kwargs = dict(n_robots=10, door_width=2.0, contact="stall", robot_model="unicycle",
                  max_cycles=1500)
    plain = HierarchicalPolicy().run("bottleneck", seed=0, until="end", wall_repulsion=False,
                                     **kwargs)
    walls = HierarchicalPolicy().run("bottleneck", seed=0, until="end", **kwargs)
    assert plain["censored"] and plain["n_not_passed"] == 7
    assert not walls["censored"] and walls["success_rate"] == 1.0
    assert walls["makespan"] < kwargs["max_cycles"]
