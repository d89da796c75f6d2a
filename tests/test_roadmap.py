"""The groups' roadmap (docs/design.md section 5.8): visibility against a densely sampled
clearance test, shortest paths against hand-computed ones, the virtual goals."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import control
from swarm_envs.obstacles import StaticScene
from swarm_envs.roadmap import Roadmap, leads

BOX = np.array([[-1.0, -3.0], [1.0, -3.0], [1.0, 3.0], [-1.0, 3.0]])
TRIANGLE = np.array([[4.0, -1.0], [7.0, -1.0], [5.0, 2.0]])
SCENE = StaticScene.build((-10.0, -6.0, 10.0, 6.0), [BOX, TRIANGLE])


def test_sees_matches_the_clearance_of_densely_sampled_segments() -> None:
    roadmap = Roadmap.build(SCENE, 0.5, 1.0)
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-9, 9, (400, 2)), rng.uniform(-9, 9, (400, 2))
    sees = roadmap.sees(a, b)
    t = np.linspace(0.0, 1.0, 2001)
    points = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 2)
    clear, _ = control.obstacle_clearances(points, SCENE)
    nearest = clear.min(axis=1).reshape(len(a), -1).min(axis=1)
    # a segment that keeps the clearance everywhere is seen; one that comes nearer than
    # the clearance is not, but for the corners: the grown polygon (edges moved out) is
    # larger there than the disc of the clearance, by 1 / sin(alpha / 2) at an interior
    # angle alpha (sqrt(2) at a right angle)
    worst = 0.0
    for poly in SCENE.polygons:
        u, w = np.roll(poly, 1, axis=0) - poly, np.roll(poly, -1, axis=0) - poly
        alpha = np.arccos(np.sum(u * w, axis=1) / np.hypot(*u.T) / np.hypot(*w.T))
        worst = max(worst, float((1.0 / np.sin(alpha / 2)).max()))
    assert sees[nearest > 0.5 * worst + 1e-3].all()
    assert not sees[nearest < 0.5 - 1e-3].any()
    assert sees.any() and not sees.all()


def test_the_path_round_a_box_goes_by_its_grown_corners() -> None:
    scene = StaticScene.build((-10.0, -6.0, 10.0, 6.0), [BOX])
    roadmap = Roadmap.build(scene, 0.25, 1.0)
    # the grown box's corners: (+-2, +-4)
    np.testing.assert_allclose(np.sort(roadmap.nodes, axis=0),
                               [[-2.0, -4.0], [-2.0, -4.0], [2.0, 4.0], [2.0, 4.0]])
    start, goal = np.array([[-5.0, -1.0]]), np.array([[5.0, -1.0]])
    waypoint, length = roadmap.paths(start, goal)
    np.testing.assert_allclose(waypoint, [[-2.0, -4.0]])
    expected = 2 * np.hypot(3.0, 3.0) + 4.0
    np.testing.assert_allclose(length, [expected])
    # a virtual goal on the way to the waypoint, as far as the path is long
    virtual = start + leads(start, *roadmap.paths(start, goal))
    lead = virtual[0] - start[0]
    np.testing.assert_allclose(np.hypot(*lead), expected)
    np.testing.assert_allclose(lead / np.hypot(*lead), [np.sqrt(0.5), -np.sqrt(0.5)])


def test_a_point_that_sees_its_goal_keeps_it_and_a_scene_without_obstacles_too() -> None:
    roadmap = Roadmap.build(SCENE, 0.25, 1.0)
    start, goal = np.array([[-5.0, 5.0], [2.0, -5.0]]), np.array([[5.0, 5.0], [8.0, -5.0]])
    np.testing.assert_array_equal(start + leads(start, *roadmap.paths(start, goal)), goal)
    empty = Roadmap.build(StaticScene.build((-5.0, -5.0, 5.0, 5.0)), 0.25, 1.0)
    assert empty.nodes.shape == (0, 2)
    np.testing.assert_array_equal(start + leads(start, *empty.paths(start, goal)), goal)
    with pytest.raises(ValueError, match="clearance"):
        Roadmap.build(SCENE, 1.0, 0.5)


def test_paths_are_no_longer_than_a_grid_search_finds() -> None:
    # an independent reference: Dijkstra on an 8-connected grid of the free cells (its
    # paths are at most 8 % longer than the true shortest ones, never shorter)
    from heapq import heappop, heappush

    roadmap = Roadmap.build(SCENE, 0.25, 0.25 + 1e-6)
    h = 0.1
    xs, ys = np.arange(-9.5, 9.5 + h / 2, h), np.arange(-5.5, 5.5 + h / 2, h)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
    clear, _ = control.obstacle_clearances(grid.reshape(-1, 2), SCENE)
    free = (clear.min(axis=1) > 0.25 * np.sqrt(2.0)).reshape(len(xs), len(ys))
    start, goal = np.array([-6.0, 0.0]), np.array([8.0, 0.5])
    si, sj = np.round((start - [-9.5, -5.5]) / h).astype(int)
    gi, gj = np.round((goal - [-9.5, -5.5]) / h).astype(int)
    dist = {(si, sj): 0.0}
    heap = [(0.0, si, sj)]
    while heap:
        d, i, j = heappop(heap)
        if (i, j) == (gi, gj):
            break
        if d > dist[(i, j)]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                ni, nj = i + di, j + dj
                if (di or dj) and 0 <= ni < len(xs) and 0 <= nj < len(ys) and free[ni, nj]:
                    nd = d + h * np.hypot(di, dj)
                    if nd < dist.get((ni, nj), np.inf):
                        dist[(ni, nj)] = nd
                        heappush(heap, (nd, ni, nj))
    _, length = roadmap.paths(start[None], goal[None])
    assert length[0] <= dist[(gi, gj)] + 1e-6
    assert length[0] >= dist[(gi, gj)] / 1.09
