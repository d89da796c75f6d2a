"""Observations: layouts, shapes and bounds, masks, hand-checked vectors, invariance."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from swarm_envs import geometry
from swarm_envs import observations as obs_mod
from swarm_envs.env import SwarmEnv, parallel_env
from swarm_envs.observations import (
    GROUP_COLUMNS,
    NEIGHBOR_COLUMNS,
    group_layout,
    group_observations,
    robot_layout,
    robot_observations,
)
from swarm_envs.scenarios import make_scenario

# A tiny hand-made scene: 4 robots in 2 groups, ellipses axis-aligned / rotated.
POINTS = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [10.0, 0.0]])
VELS = np.array([[0.1, 0.0], [0.0, 0.2], [-0.1, 0.1], [0.0, -0.3]])
HEADINGS = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
GROUP_OF = np.array([0, 0, 0, 1])
ELLIPSES = np.array([[0.5, 0.5, 0.0, 2.0, 1.5], [10.0, 1.0, np.pi / 4, 1.0, 0.5]])
GROUP_VELS = np.array([[0.3, 0.0], [-0.3, 0.1]])
ROBOT_GOALS = np.array([[5.0, 0.0], [6.0, 0.0], [5.0, 2.0], [0.0, 0.0]])
GROUP_GOALS = np.array([[5.5, 0.5], [0.0, 1.0]])


def _robots(points=POINTS, ellipses=ELLIPSES, robot_goals=ROBOT_GOALS,
            group_goals=GROUP_GOALS, **kw):
    kw.setdefault("n_neighbors", 4)
    kw.setdefault("n_nearby_groups", 2)
    return robot_observations(points, VELS, HEADINGS, GROUP_OF, ellipses, GROUP_VELS,
                              robot_goals, group_goals, **kw)


def _groups(points=POINTS, ellipses=ELLIPSES, group_goals=GROUP_GOALS, **kw):
    kw.setdefault("n_nearby_groups", 2)
    at_goal = np.array([False, True, False, False])
    return group_observations(ellipses, GROUP_VELS, group_goals, GROUP_OF, points, at_goal,
                              **kw)


# ------------------------------------------------------------------------------- layouts
def test_layout_sizes_and_names() -> None:
    lay = robot_layout(8, 3)
    assert lay.size == 16 + 6 * 8 + 9 * 3 == 91
    assert lay.names == ["velocity", "pos_in_group", "group_shape", "group_velocity", "goal",
                         "group_goal", "heading", "neighbors", "nearby_groups"]
    assert lay["neighbors"].shape == (8, 6) and lay["neighbors"].columns == NEIGHBOR_COLUMNS
    assert lay["nearby_groups"].columns == GROUP_COLUMNS
    # fields tile the vector without gaps
    stops = [f.start for f in lay.fields[1:]]
    assert stops == [f.stop for f in lay.fields[:-1]] and lay.fields[-1].stop == lay.size
    glay = group_layout(3)
    assert glay.size == 11 + 27 == 38
    assert glay.names == ["goal", "velocity", "shape", "nearby_groups", "robots"]
    assert dict(glay.slices())["robots"] == slice(35, 38)
    with pytest.raises(KeyError, match="nope"):
        lay["nope"]
    with pytest.raises(KeyError, match="nope"):
        lay.column(np.zeros(91), "neighbors", "nope")


@pytest.mark.parametrize("layout", [robot_layout(8, 3), group_layout(3)])
def test_docstring_tables_match_layouts(layout) -> None:
    """The tables in the module and env docstrings list the layout's fields and shapes."""
    symbolic = {"neighbors": "(K, 6)", "nearby_groups": "(M, 9)"}
    for doc in (obs_mod.__doc__, SwarmEnv.__doc__):
        for f in layout.fields:
            shape = re.escape(symbolic.get(f.name, str(f.shape)))
            assert re.search(rf"^\s*{f.name}\s+{shape}\s", doc, re.MULTILINE), (f.name, shape)


def test_get_and_column_read_fields_by_name() -> None:
    lay = robot_layout(4, 2)
    obs = _robots()
    assert lay.get(obs, "neighbors").shape == (4, 4, 6)
    assert lay.get(obs[0], "velocity").shape == (2,)
    np.testing.assert_array_equal(lay.column(obs, "neighbors", "mask"),
                                  lay.get(obs, "neighbors")[..., 5])


# ------------------------------------------------------------------------ by hand
def test_robot_fields_by_hand() -> None:
    lay = robot_layout(4, 2)
    obs = _robots(sensing_radius=3.0)
    assert obs.dtype == np.float32 and obs.shape == (4, lay.size)
    o = obs[0]
    np.testing.assert_allclose(lay.get(o, "velocity"), [0.1, 0.0])
    np.testing.assert_allclose(lay.get(o, "pos_in_group"), [-0.5, -0.5])
    np.testing.assert_allclose(lay.get(o, "group_shape"), [1.0, 0.0, 2.0, 1.5])
    np.testing.assert_allclose(lay.get(o, "group_velocity"), [0.3, 0.0])
    np.testing.assert_allclose(lay.get(o, "goal"), [5.0, 0.0])
    np.testing.assert_allclose(lay.get(o, "group_goal"), [5.5, 0.5])
    np.testing.assert_allclose(lay.get(obs[1], "heading"), [0.0, 1.0], atol=1e-7)
    nb = lay.get(o, "neighbors")
    # nearest first: robot 1 at (1, 0), then robot 2 at (0, 2); robot 3 is beyond 3 m
    np.testing.assert_allclose(nb[0], [1.0, 0.0, -0.1, 0.2, 1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(nb[1], [0.0, 2.0, -0.2, 0.1, 1.0, 1.0], atol=1e-7)
    np.testing.assert_array_equal(nb[2:], 0.0)
    # robot 3 (group 1) sees nobody within 3 m; its nearby group is group 0
    assert lay.column(obs[3], "neighbors", "mask").sum() == 0
    g = lay.get(obs[3], "nearby_groups")
    np.testing.assert_allclose(g[0], [0.5 - 10.0, 0.5, 1.0, 0.0, 2.0, 1.5, 0.3, 0.0, 1.0],
                               atol=1e-6)
    np.testing.assert_array_equal(g[1], 0.0)  # only one other group: padding
    # robot 0's nearby group is group 1, relative centre and rotated shape
    g0 = lay.get(o, "nearby_groups")[0]
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(g0, [10.0, 1.0, c, c, 1.0, 0.5, -0.3, 0.1, 1.0], atol=1e-6)
    # the same_group flag: robot 1's neighbours are in group 0; with an unlimited range
    # robot 0 sees robot 3 (group 1) last
    far = _robots(sensing_radius=np.inf)
    nb_far = lay.get(far[0], "neighbors")
    np.testing.assert_allclose(nb_far[2], [10.0, 0.0, -0.1, -0.3, 0.0, 1.0], atol=1e-6)


def test_group_fields_by_hand() -> None:
    lay = group_layout(2)
    obs = _groups()
    assert obs.dtype == np.float32 and obs.shape == (2, lay.size)
    np.testing.assert_allclose(lay.get(obs[0], "goal"), [5.0, 0.0])
    np.testing.assert_allclose(lay.get(obs[1], "velocity"), [-0.3, 0.1], atol=1e-7)
    np.testing.assert_allclose(lay.get(obs[0], "shape"), [1.0, 0.0, 2.0, 1.5])
    other = lay.get(obs[0], "nearby_groups")
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(other[0], [9.5, 0.5, c, c, 1.0, 0.5, -0.3, 0.1, 1.0],
                               atol=1e-6)
    np.testing.assert_array_equal(other[1], 0.0)
    phi = geometry.radial_distance(POINTS, ELLIPSES[GROUP_OF])
    inside0 = np.mean(phi[:3] < 0)
    np.testing.assert_allclose(lay.get(obs[0], "robots"), [inside0, phi[:3].mean(), 1 / 3],
                               rtol=1e-6)
    np.testing.assert_allclose(lay.get(obs[1], "robots"), [float(phi[3] < 0), phi[3], 0.0],
                               rtol=1e-6)


def test_neighbors_sorted_and_self_excluded_with_coincident_points() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-3, 3, (30, 2))
    pts[5] = pts[7]  # two robots at one point: self need not come first in the query
    group_of = np.zeros(30, dtype=int)
    ell = np.array([[0.0, 0.0, 0.0, 5.0, 5.0]])
    obs = robot_observations(pts, np.zeros((30, 2)), np.zeros(30), group_of, ell,
                             np.zeros((1, 2)), pts, np.zeros((1, 2)), n_neighbors=6,
                             n_nearby_groups=1)
    lay = robot_layout(6, 1)
    nb = lay.get(obs, "neighbors")
    d = np.hypot(nb[..., 0], nb[..., 1])
    assert np.all(np.diff(d, axis=1) >= -1e-6)
    # robot 5's nearest neighbour is robot 7 at distance 0, and robot 5 is not its own
    assert nb[5, 0, 5] == 1 and d[5, 0] == 0
    full = np.sort(np.hypot(*(pts[None] - pts[:, None]).transpose(2, 0, 1)), axis=1)
    np.testing.assert_allclose(d[5], full[5, 1:7], atol=1e-6)
    np.testing.assert_allclose(d[0], full[0, 1:7], atol=1e-6)


# ------------------------------------------------------------------------ invariance
def test_translation_invariance_of_the_array_functions() -> None:
    shift = np.array([123.25, -47.5])
    e2 = ELLIPSES.copy()
    e2[:, :2] += shift
    a = _robots(sensing_radius=3.0)
    b = _robots(points=POINTS + shift, ellipses=e2, robot_goals=ROBOT_GOALS + shift,
                group_goals=GROUP_GOALS + shift, sensing_radius=3.0)
    np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_allclose(_groups(), _groups(points=POINTS + shift, ellipses=e2,
                                                  group_goals=GROUP_GOALS + shift), atol=1e-5)


def test_translation_invariance_through_the_env() -> None:
    """A whole scenario shifted by a constant gives the same observations."""
    base = make_scenario("headon", n_robots=10, max_cycles=50)
    c = np.array([40.0, -24.0])
    xmin, ymin, xmax, ymax = base.arena
    shifted = dataclasses.replace(base, starts=base.starts + c, goals=base.goals + c,
                                  arena=(xmin + c[0], ymin + c[1], xmax + c[0], ymax + c[1]))
    envs = [parallel_env(sc, "both") for sc in (base, shifted)]
    o = [e.reset(seed=4)[0] for e in envs]
    for agent in o[0]:
        np.testing.assert_allclose(o[0][agent], o[1][agent], atol=1e-4, err_msg=agent)
    act = {a: np.full(envs[0].action_space(a).shape, 0.3, np.float32) for a in envs[0].agents}
    for _ in range(5):
        o = [e.step(act)[0] for e in envs]
    for agent in o[0]:
        np.testing.assert_allclose(o[0][agent], o[1][agent], atol=1e-3, err_msg=agent)


# ------------------------------------------------------------- spaces, masks, bounds
@pytest.mark.parametrize("control", ["robots", "groups", "both"])
def test_observations_match_spaces(control: str) -> None:
    env = parallel_env("crossing", control, n_robots=12, n_groups=4, max_cycles=20)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        for agent, o in obs.items():
            space = env.observation_space(agent)
            assert o.dtype == np.float32 and o.shape == space.shape
            assert space.contains(o), agent
        obs = env.step({a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                        for a in env.agents})[0]


def test_padding_masks_with_few_robots() -> None:
    """4 robots in 2 groups, K = 8: 3 real neighbours at most (all with an unlimited
    range), 5 or more masked; M = 3 with 2 groups: 1 real group, 2 masked."""
    env = parallel_env("headon", "both", n_robots=4, sensing_radius=np.inf)
    obs, _ = env.reset(seed=0)
    lay, glay = env.robot_layout, env.group_layout
    for i in range(4):
        o = obs[f"robot_{i}"]
        mask = lay.column(o, "neighbors", "mask")
        np.testing.assert_array_equal(mask, [1, 1, 1, 0, 0, 0, 0, 0])
        np.testing.assert_array_equal(lay.get(o, "neighbors")[3:], 0.0)
        # one teammate (same_group 1) and two of the other group
        assert lay.column(o, "neighbors", "same_group").sum() == 1
        np.testing.assert_array_equal(lay.column(o, "nearby_groups", "mask"), [1, 0, 0])
        np.testing.assert_array_equal(lay.get(o, "nearby_groups")[1:], 0.0)
    for j in range(2):
        np.testing.assert_array_equal(glay.column(obs[f"group_{j}"], "nearby_groups", "mask"),
                                      [1, 0, 0])
    # the default sensing radius (the repulsion range) masks the far group's robots
    near = parallel_env("headon", "robots", n_robots=4)
    o = near.reset(seed=0)[0]["robot_0"]
    assert near.observer.sensing_radius == pytest.approx(0.6 + 2 * 0.25)
    assert lay.column(o, "neighbors", "mask").sum() <= 1
    d = np.hypot(lay.column(o, "neighbors", "dx"), lay.column(o, "neighbors", "dy"))
    assert np.all(d[lay.column(o, "neighbors", "mask") == 1] <= 1.1)


def test_observations_are_clipped_into_bounds() -> None:
    env = parallel_env("headon", "both", n_robots=6)
    env.reset(seed=0)
    far = env.sim.ellipses.copy()
    far[1, :2] = [1e6, -1e6]
    env.sim.ellipses = far
    obs = {**dict(zip(env.robot_agents, env.robot_observations(), strict=True)),
           **dict(zip(env.group_agents, env.group_observations(), strict=True))}
    for agent, o in obs.items():
        assert env.observation_space(agent).contains(o), agent
    lay = env.robot_layout
    o = env.robot_observations()[0]
    assert lay.get(o, "nearby_groups")[0, 0] == pytest.approx(env.observer.length_bound)


def test_builder_rejects_bad_settings() -> None:
    env = parallel_env("headon", n_robots=4)
    for kwargs, name in (({"n_neighbors": -1}, "n_neighbors"),
                         ({"n_nearby_groups": 1.5}, "n_nearby_groups"),
                         ({"sensing_radius": 0.0}, "sensing_radius"),
                         ({"sensing_radius": float("nan")}, "sensing_radius")):
        with pytest.raises(ValueError, match=name):
            obs_mod.ObservationBuilder(env.sim, **kwargs)


def test_zero_slots_are_allowed() -> None:
    env = parallel_env("headon", "both", n_robots=4, n_neighbors=0, n_nearby_groups=0)
    obs, _ = env.reset(seed=0)
    assert obs["robot_0"].shape == (16,) and obs["group_0"].shape == (11,)


def test_flat_controller_from_observations_alone() -> None:
    """The observation holds what the paper's flat baseline needs: its controller computed
    from observation fields alone matches the sim's own (float32 precision)."""
    env = parallel_env("headon", "robots", n_robots=30, robot_controller="flat")
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(40):
        obs = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})[0]
    gains = env.sim.flat_gains
    rep = gains.repulsion
    lay = env.robot_layout
    o = np.stack([obs[a] for a in env.agents]).astype(np.float64)
    goal = lay.get(o, "goal")
    dist = np.linalg.norm(goal, axis=1, keepdims=True)
    u = gains.k_goal * goal * np.minimum(1.0, gains.goal_saturation / dist)
    u -= gains.k2 * lay.get(o, "velocity")
    nb = lay.get(o, "neighbors")
    d = np.hypot(nb[..., 0], nb[..., 1])
    gap = np.maximum(d - 2 * env.sim.radius, 1e-3 * env.sim.radius)
    mag = np.where((gap < rep.delta) & (nb[..., 5] == 1),
                   np.minimum(rep.k_r * (1 / gap - 1 / rep.delta) / gap**2, rep.cap), 0.0)
    push = -(mag / np.maximum(d, 1e-12))[..., None] * nb[..., 0:2]  # away from neighbours
    force = push.sum(axis=1)
    norm = np.linalg.norm(force, axis=1, keepdims=True)
    u += force * np.minimum(1.0, rep.cap / np.maximum(norm, 1e-9))
    expected = env.sim.scripted_robot_actions(controller="flat")
    np.testing.assert_allclose(u, expected, atol=2e-3)
    assert np.abs(force).max() > 0  # the scene has neighbours within range


# ------------------------------------------------------ the definition, robot by robot
#
# The references below compute each observation from the field definitions of the module
# docstring with a plain Python loop over robots and groups (scalar maths, no spatial
# index, no shared code with ``observations``): slow and obvious.


def _phi(px, py, ellipse):
    """The signed radial distance of eq. (2): ``r (1 - 1/rho)`` in the ellipse's frame,
    ``-min(s, t)`` at its centre."""
    cx, cy, theta, s, t = (float(v) for v in ellipse)
    c, sn = math.cos(theta), math.sin(theta)
    x = c * (px - cx) + sn * (py - cy)
    y = -sn * (px - cx) + c * (py - cy)
    r = math.sqrt(x * x + y * y)
    rho = math.sqrt((x / s) ** 2 + (y / t) ** 2)
    return -min(s, t) if rho == 0.0 else r - r / rho


def _group_entry(ellipses, group_velocities, j, ox, oy):
    """One other-group entry (GROUP_COLUMNS) seen from ``(ox, oy)``."""
    cx, cy, theta, s, t = (float(v) for v in ellipses[j])
    vx, vy = (float(v) for v in group_velocities[j])
    return [cx - ox, cy - oy, math.cos(theta), math.sin(theta), s, t, vx, vy, 1.0]


def _loop_robot_observations(points, velocities, headings, group_of, ellipses,
                             group_velocities, robot_goals, group_goals, *, n_neighbors=8,
                             n_nearby_groups=3, sensing_radius=np.inf, low=None, high=None):
    n, g = len(points), len(ellipses)
    k, m = n_neighbors, n_nearby_groups
    rows = []
    for i in range(n):
        px, py = (float(v) for v in points[i])
        vx, vy = (float(v) for v in velocities[i])
        j = int(group_of[i])
        cx, cy, theta, s, t = (float(v) for v in ellipses[j])
        row = [vx, vy, px - cx, py - cy, math.cos(theta), math.sin(theta), s, t,
               float(group_velocities[j][0]), float(group_velocities[j][1]),
               float(robot_goals[i][0]) - px, float(robot_goals[i][1]) - py,
               float(group_goals[j][0]) - px, float(group_goals[j][1]) - py,
               math.cos(float(headings[i])), math.sin(float(headings[i]))]
        # the K nearest other robots closer than the sensing radius, nearest first
        near = []
        for q in range(n):
            dx, dy = float(points[q][0]) - px, float(points[q][1]) - py
            d = math.sqrt(dx * dx + dy * dy)
            if q != i and d < sensing_radius:
                near.append((d, q))
        near.sort()
        for _, q in near[:k]:
            row += [float(points[q][0]) - px, float(points[q][1]) - py,
                    float(velocities[q][0]) - vx, float(velocities[q][1]) - vy,
                    float(group_of[q] == group_of[i]), 1.0]
        row += [0.0] * 6 * (k - min(k, len(near)))
        # the M other groups with the nearest borders (smallest phi), nearest first
        others = sorted((_phi(px, py, ellipses[h]), h) for h in range(g) if h != j)
        for _, h in others[:m]:
            row += _group_entry(ellipses, group_velocities, h, px, py)
        row += [0.0] * 9 * (m - min(m, len(others)))
        rows.append(row)
    out = np.array(rows, dtype=np.float32).reshape(n, 16 + 6 * k + 9 * m)
    if low is not None and high is not None:
        out = np.minimum(np.maximum(out, low), high)
    return out


def _loop_group_observations(ellipses, group_velocities, group_goals, group_of,
                             robot_positions, at_goal, *, n_nearby_groups=3):
    g, m = len(ellipses), n_nearby_groups
    rows = []
    for j in range(g):
        cx, cy, theta, s, t = (float(v) for v in ellipses[j])
        row = [float(group_goals[j][0]) - cx, float(group_goals[j][1]) - cy,
               float(group_velocities[j][0]), float(group_velocities[j][1]),
               math.cos(theta), math.sin(theta), s, t]
        # the M other groups with the nearest centres, nearest first
        others = sorted((math.hypot(float(ellipses[h][0]) - cx, float(ellipses[h][1]) - cy), h)
                        for h in range(g) if h != j)
        for _, h in others[:m]:
            row += _group_entry(ellipses, group_velocities, h, cx, cy)
        row += [0.0] * 9 * (m - min(m, len(others)))
        mine = [i for i in range(len(group_of)) if group_of[i] == j]
        phis = [_phi(float(robot_positions[i][0]), float(robot_positions[i][1]), ellipses[j])
                for i in mine]
        row += [sum(p < 0 for p in phis) / len(mine), sum(phis) / len(mine),
                sum(bool(at_goal[i]) for i in mine) / len(mine)]
        rows.append(row)
    return np.array(rows, dtype=np.float32)


def _random_scene(rng, n, g, coincident=False):
    group_of = np.sort(rng.integers(0, g, n))
    group_of[:g] = np.arange(g) if n >= g else group_of[:g]
    ellipses = np.column_stack([rng.uniform(-6, 6, (g, 2)), rng.uniform(-4, 4, g),
                                rng.uniform(0.3, 2.5, (g, 2))])
    points = rng.uniform(-7, 7, (n, 2))
    if coincident and n > 3:
        points[1] = points[0]
        points[3] = points[2]
    return (points, rng.normal(0, 0.3, (n, 2)), rng.uniform(-4, 4, n), group_of, ellipses,
            rng.normal(0, 0.3, (g, 2)), rng.uniform(-7, 7, (n, 2)), rng.uniform(-7, 7, (g, 2)))


def _pairs_within(points, radius):
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return np.argwhere(np.triu(d < radius, k=1))


def _assert_same_neighbors(got, want, k):
    """Equal up to the choice among neighbours at exactly equal distances (coincident
    robots): the KD-tree and the pair list break such ties differently, as any two
    spatial indices may; the relative positions and masks still agree."""
    np.testing.assert_allclose(got[:, :16], want[:, :16], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[:, 16 + 6 * k:], want[:, 16 + 6 * k:], rtol=0, atol=1e-6)
    gn = got[:, 16:16 + 6 * k].reshape(len(got), k, 6)
    wn = want[:, 16:16 + 6 * k].reshape(len(want), k, 6)
    dist = np.hypot(wn[..., 0], wn[..., 1])
    for r in range(len(got)):
        if np.array_equal(gn[r], wn[r]):
            continue
        np.testing.assert_allclose(np.hypot(gn[r, :, 0], gn[r, :, 1]), dist[r], atol=1e-6)
        place = lambda a: sorted(map(tuple, np.round(a[:, [0, 1, 5]], 5)))  # noqa: E731
        assert place(gn[r]) == place(wn[r])


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize(("n", "g", "k", "m"), [
    (1, 1, 4, 2), (2, 1, 4, 3), (5, 2, 8, 3), (30, 3, 4, 2), (30, 1, 3, 0), (40, 5, 0, 3),
    (60, 8, 8, 3), (12, 2, 20, 5),
])
def test_robot_observations_match_the_reference(seed, n, g, k, m) -> None:
    rng = np.random.default_rng(seed)
    scene = _random_scene(rng, n, g, coincident=seed % 2 == 1)
    points = scene[0]
    for radius in (1.5, 4.0, np.inf):
        want = _loop_robot_observations(*scene, n_neighbors=k, n_nearby_groups=m,
                                       sensing_radius=radius)
        got = robot_observations(*scene, n_neighbors=k, n_nearby_groups=m,
                                 sensing_radius=radius)
        _assert_same_neighbors(got, want, k)
        if np.isfinite(radius):
            # the neighbours from a pair list (the sim's neighbour pairs) instead of a query
            pairs = _pairs_within(points, radius * 1.3)
            got = obs_mod._robot_observations(*scene, k, m, radius, None, None, None, pairs)
            _assert_same_neighbors(got, want, k)


@pytest.mark.parametrize("seed", range(6))
def test_group_observations_match_the_reference(seed) -> None:
    rng = np.random.default_rng(seed)
    g = int(rng.integers(1, 7))
    scene = _random_scene(rng, 50, g)
    points, _, _, group_of, ellipses, gvel, _, ggoals = scene
    at_goal = rng.random(50) < 0.3
    for m in (0, 2, 3, 8):
        want = _loop_group_observations(ellipses, gvel, ggoals, group_of, points, at_goal,
                                       n_nearby_groups=m)
        got = group_observations(ellipses, gvel, ggoals, group_of, points, at_goal,
                                 n_nearby_groups=m)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("model", ["holonomic", "unicycle", "kinematic"])
def test_builder_matches_the_reference_on_a_running_sim(model) -> None:
    e = parallel_env("scale", n_robots=80, n_groups=4, robot_model=model)
    e.reset(seed=2)
    rng = np.random.default_rng(0)
    ob = e.observer
    for _ in range(15):
        e.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in e.agents})
        points, velocities = e.sim.control_points()
        s = e.sim
        want = _loop_robot_observations(
            points, velocities, s.headings, s.group_of, s.ellipses, s.group_velocities,
            s.robot_goals, s.group_goals, n_neighbors=ob.n_neighbors,
            n_nearby_groups=ob.n_nearby_groups, sensing_radius=ob.sensing_radius,
            low=ob.robot_low, high=ob.robot_high)
        got = e.robot_observations()
        _assert_same_neighbors(got, want, ob.n_neighbors)
        # fresh arrays every call, not views of a reused buffer
        assert not np.shares_memory(got, e.robot_observations())


# ----------------------------------------------------------- neighbours from pair lists
def _loop_block_from_pairs(pairs, points, velocities, group_of, k, sensing_radius):
    """The neighbour entries of a pair list by definition, robot by robot: every pair
    ``(i, j)`` closer than the radius (``(x_i - x_j)^2 + (y_i - y_j)^2 < R^2``) is an entry
    of both rows; a row's entries are ordered by squared distance, then the pairs where
    the row is ``i`` before those where it is ``j``, then list order, and the first ``k``
    fill its slots (dx, dy, dvx, dvy, same_group, mask), the rest zero."""
    n = len(points)
    entries = [[] for _ in range(n)]
    for at, (i, j) in enumerate(pairs.tolist()):
        dx = float(points[i][0]) - float(points[j][0])
        dy = float(points[i][1]) - float(points[j][1])
        d2 = dx * dx + dy * dy
        if d2 < sensing_radius * sensing_radius:
            entries[i].append((d2, 0, at, j))
            entries[j].append((d2, 1, at, i))
    out = np.zeros((n, k, 6), dtype=np.float32)
    for r in range(n):
        for slot, (_, _, _, q) in enumerate(sorted(entries[r])[:k]):
            out[r, slot] = [float(points[q][0]) - float(points[r][0]),
                            float(points[q][1]) - float(points[r][1]),
                            float(velocities[q][0]) - float(velocities[r][0]),
                            float(velocities[q][1]) - float(velocities[r][1]),
                            float(group_of[q] == group_of[r]), 1.0]
    return out


def _block_of_pairs(pairs, points, velocities, group_of, k, radius):
    n = len(points)
    dest = np.full((n, k, 6), np.nan, dtype=np.float32)  # every slot must be written
    obs_mod._neighbor_block_from_pairs(dest, pairs, points, velocities, group_of, k, radius)
    return dest


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("n", "spread", "k"), [
    (2, 1.0, 4), (12, 2.0, 3), (40, 4.0, 8), (60, 3.0, 2), (150, 6.0, 8), (300, 8.0, 5),
])
def test_neighbor_block_matches_the_definition(seed, n, spread, k) -> None:
    """Exactly the entries of the definition, ties included (coincident robots, a
    lattice of equal distances), on both sort paths (few and many pairs)."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-spread, spread, (n, 2))
    if seed % 3 == 1 and n > 3:
        points[1] = points[0]
        points[3] = points[0]
    elif seed % 3 == 2:
        side = int(np.ceil(np.sqrt(n)))
        points = np.stack(np.divmod(np.arange(n), side), axis=1) * 0.5
    velocities = rng.normal(0, 0.3, (n, 2))
    group_of = rng.integers(0, 3, n)
    for radius in (0.8, 1.5, np.inf):
        reach = 3.0 if np.isinf(radius) else radius * 1.3
        pairs = _pairs_within(points, reach)
        got = _block_of_pairs(pairs, points, velocities, group_of, k, radius)
        want = _loop_block_from_pairs(pairs, points, velocities, group_of, k, radius)
        np.testing.assert_array_equal(got, want)


def test_neighbor_block_sort_paths_agree() -> None:
    """The two sorts (few pairs: two stable sorts; many: unique integer keys) order the
    same pairs alike, ties included."""
    rng = np.random.default_rng(7)
    side = 30
    points = np.stack(np.divmod(np.arange(side * side), side), axis=1) * 0.5
    points[:10] = points[0]  # a pile of coincident robots
    velocities = rng.normal(0, 0.3, (len(points), 2))
    group_of = rng.integers(0, 4, len(points))
    pairs = _pairs_within(points, 1.2)
    assert len(pairs) > 320
    want = _loop_block_from_pairs(pairs, points, velocities, group_of, 8, 1.1)
    np.testing.assert_array_equal(
        _block_of_pairs(pairs, points, velocities, group_of, 8, 1.1), want)
    # the same rows from a shorter list (the few-pairs path) of the first robots
    few = pairs[pairs.max(axis=1) < 40]
    assert 45 < len(few) <= 320
    np.testing.assert_array_equal(
        _block_of_pairs(few, points[:40], velocities[:40], group_of[:40], 8, 1.1),
        _loop_block_from_pairs(few, points[:40], velocities[:40], group_of[:40], 8, 1.1))


def test_neighbor_block_edge_cases() -> None:
    points = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 0.0]])
    vel = np.zeros((3, 2))
    groups = np.array([0, 1, 0])
    empty = np.empty((0, 2), dtype=np.intp)
    # no pairs, or every pair beyond the radius: all padding
    assert not _block_of_pairs(empty, points, vel, groups, 4, 1.0).any()
    far = np.array([[0, 1], [1, 2]])
    assert not _block_of_pairs(far, points, vel, groups, 4, 1.0).any()
    # one robot
    assert not _block_of_pairs(empty, points[:1], vel[:1], groups[:1], 2, np.inf).any()
    # coincident robots are each other's neighbours at distance 0, same group, mask 1
    got = _block_of_pairs(np.array([[0, 1], [0, 2], [1, 2]]), points, vel, groups, 1, 1.0)
    np.testing.assert_array_equal(got[0, 0], [0, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(got[2, 0], [0, 0, 0, 0, 1, 1])
    assert not got[1].any()


@pytest.mark.parametrize("seed", range(6))
def test_two_group_shortcut_is_bit_identical_to_ranking(seed, monkeypatch) -> None:
    """With two groups the other one needs no ranking: the same bits (signed zeros of the
    padding included) as the general branch, which the finiteness test falls back to."""
    rng = np.random.default_rng(seed)
    scene = list(_random_scene(rng, 40, 2))
    points, ellipses = scene[0], scene[4]
    points[0] = ellipses[1, :2]                     # at the other group's centre
    points[1] = ellipses[1, :2] + 1e-300            # within rounding of it
    for m in (1, 2, 3, 5):
        fast = robot_observations(*scene, n_neighbors=3, n_nearby_groups=m)
        with monkeypatch.context() as patch:
            patch.setattr(obs_mod, "_radial_distance_is_finite", lambda *a: False)
            slow = robot_observations(*scene, n_neighbors=3, n_nearby_groups=m)
        np.testing.assert_array_equal(fast.view(np.uint32), slow.view(np.uint32))


def test_radial_distance_finiteness_test() -> None:
    rng = np.random.default_rng(0)
    scene = _random_scene(rng, 30, 3)
    points, ellipses, gvel = scene[0], scene[4], scene[5]
    table = obs_mod._group_table(ellipses, gvel)
    assert obs_mod._radial_distance_is_finite(points, table)
    assert obs_mod._radial_distance_is_finite(np.empty((0, 2)), table)
    for bad_points in (points * 1e101, np.where(points > 0, np.nan, points)):
        assert not obs_mod._radial_distance_is_finite(bad_points, table)
    for column, value in ((0, 2e100), (3, np.nan), (4, 1e-101), (5, 0.0), (5, np.inf)):
        bad = table.copy()
        bad[1, column] = value
        assert not obs_mod._radial_distance_is_finite(points, bad)
    # where it holds, phi is finite (extremes of the allowed ranges)
    t = table.copy()
    t[:, 4] = [1e-100, 1e100, 1.0]
    t[:, 5] = [1e100, 1e-100, 1e-100]
    t[0, 0:2] = 9.9e99
    pts = np.vstack([points, [[-9.9e99, 9.9e99], t[1, 0:2], t[1, 0:2] + 1e-300]])
    assert obs_mod._radial_distance_is_finite(pts, t)
    with np.errstate(over="ignore"):  # rho overflows to inf there: phi = r
        phi = obs_mod._radial_distance_parts(pts[:, 0, None], pts[:, 1, None],
                                             tuple(t[:, c] for c in range(6)))
    assert np.isfinite(phi).all()
