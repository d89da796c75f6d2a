"""The fast controllers of ``control`` against the straightforward implementations they
replaced (kept below verbatim as references), on random and edge cases.

The references are dense over (robot, group) and (pair, 2) arrays, built from
``geometry.radial_distance`` and ``radial_distance_gradient``; the fast versions fuse the
local-frame work and evaluate only the (robot, other group) pairs within reach. The two
must agree up to rounding. Random points stay away from the borders and the three-wall
cut-off, where the one-sided corrections of eq. (4) jump and rounding could pick a side.
"""

import math

import numpy as np
import pytest

from swarm_envs import control, geometry
from swarm_envs.control import FlatGains, GroupGains, HierarchicalGains, RepulsionGains

_EPS = 1e-9
RTOL, ATOL = 1e-9, 1e-10


# ------------------------------------------------------------------ the references
def ref_clip_norm(v, cap):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, cap / np.maximum(norm, _EPS))


def ref_scatter_add(index, values, n):
    out = np.empty((n, 2))
    out[:, 0] = np.bincount(index, weights=values[:, 0], minlength=n)
    out[:, 1] = np.bincount(index, weights=values[:, 1], minlength=n)
    return out


def ref_local_repulsion(positions, pairs, radius, gains):
    n = len(positions)
    if len(pairs) == 0 or gains.k_r == 0:
        return np.zeros((n, 2))
    i, k = pairs[:, 0], pairs[:, 1]
    diff = positions[i] - positions[k]
    dist = np.linalg.norm(diff, axis=1)
    gap = np.maximum(dist - 2.0 * radius, 1e-3 * radius)
    magnitude = np.where(
        gap < gains.delta,
        np.minimum(gains.k_r * (1.0 / gap - 1.0 / gains.delta) / gap**2, gains.cap),
        0.0,
    )
    unit = np.where(dist[:, None] > _EPS, diff / np.maximum(dist, _EPS)[:, None], [1.0, 0.0])
    force = magnitude[:, None] * unit
    total = ref_scatter_add(i, force, n) - ref_scatter_add(k, force, n)
    return ref_clip_norm(total, gains.cap)


def ref_grouping_force(points, own_group, ellipses, gamma, k1):
    n, g = len(points), len(ellipses)
    e = ellipses[None, :, :]
    q = points[:, None, :]
    phi = geometry.radial_distance(q, e)
    grad_phi = geometry.radial_distance_gradient(q, e)
    gam = gamma[None, :]
    f = np.exp(-gam * phi**2)
    steepest = np.sqrt(2.0 * gam) * np.exp(-0.5)
    bowl = (2.0 * gam * phi * f / steepest)[..., None] * grad_phi
    unit = grad_phi / np.maximum(np.linalg.norm(grad_phi, axis=-1, keepdims=True), _EPS)
    own = own_group[:, None] == np.arange(g)[None, :]
    inward, outward = -unit, unit
    force = np.where(
        own[..., None],
        np.where((phi > 0)[..., None], inward, bowl),
        np.where((phi < 0)[..., None], outward, bowl),
    )
    near = own | (phi < 3.0 / np.sqrt(gam))
    force = ref_clip_norm(np.where(near[..., None], force, 0.0), 1.0)
    return k1 * force.sum(axis=1).reshape(n, 2)


def ref_grouping_force_local(ellipses, own, valid, gamma, k1):
    """``baselines.scripted.grouping_force_local`` before ``control.grouping_force_slots``
    (robots at the origin of their frames), verbatim."""
    origin = np.zeros(ellipses.shape[:-1] + (2,))
    phi = geometry.radial_distance(origin, ellipses)  # (N, S)
    grad_phi = geometry.radial_distance_gradient(origin, ellipses)  # (N, S, 2)
    f = np.exp(-gamma * phi**2)
    steepest = np.sqrt(2.0 * gamma) * np.exp(-0.5)
    bowl = (2.0 * gamma * phi * f / steepest)[..., None] * grad_phi
    unit = grad_phi / np.maximum(np.linalg.norm(grad_phi, axis=-1, keepdims=True), _EPS)
    force = np.where(
        own[..., None],
        np.where((phi > 0)[..., None], -unit, bowl),
        np.where((phi < 0)[..., None], unit, bowl),
    )
    near = valid & (own | (phi < 3.0 / np.sqrt(gamma)))
    force = ref_clip_norm(np.where(near[..., None], force, 0.0), 1.0)
    return k1 * force.sum(axis=1)


def ref_hierarchical_robot_control(points, velocities, own_group, ellipses, group_velocities,
                                   pairs, radius, gains, damping=True):
    gamma = control.group_gamma(ellipses, gains)
    u = ref_grouping_force(points, own_group, ellipses, gamma, gains.k1)
    own_velocity = group_velocities[own_group]
    if damping:
        reference = own_velocity if gains.relative_damping else 0.0
        u = u - gains.k2 * (velocities - reference)
    else:
        u = u + own_velocity
    return u + ref_local_repulsion(points, pairs, radius, gains.repulsion)


def ref_flat_robot_control(points, velocities, goals, pairs, radius, gains, damping=True):
    u = gains.k_goal * ref_clip_norm(goals - points, gains.goal_saturation)
    if damping:
        u = u - gains.k2 * velocities
    return u + ref_local_repulsion(points, pairs, radius, gains.repulsion)


def _perpendicular_right(v):
    return np.stack([v[..., 1], -v[..., 0]], axis=-1)


def _numpy_intersect(a, b):
    """``geometry.intersect_batched`` through its numpy batch (the implementation before
    the float path for a few pairs): padded with far-apart pairs beyond that path's size."""
    pad = geometry._FLOAT_PAIRS + 1
    far = np.tile([[1e6, 0.0, 0.0, 1.0, 1.0]], (pad, 1))
    points, valid, coincident = geometry.intersect_batched(np.vstack([a, far]),
                                                           np.vstack([b, -far]))
    return points[:len(a)], valid[:len(a)], coincident[:len(a)]


def ref_deviation_forces(ellipses, goals):
    g = len(ellipses)
    fg = np.zeros((g, 2))
    if g < 2:
        return fg, fg.copy()
    i, j = np.triu_indices(g, k=1)
    close = geometry.bounding_circles_overlap(ellipses[i], ellipses[j])
    i, j = i[close], j[close]
    if len(i) == 0:
        return fg, fg.copy()
    points, valid, coincident = _numpy_intersect(ellipses[i], ellipses[j])
    count = valid.sum(axis=1)
    centroid = (points * valid[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    m_idx, n_idx = np.concatenate([i, j]), np.concatenate([j, i])
    count, coincident = np.tile(count, 2), np.tile(coincident, 2)
    centroid = np.tile(centroid, (2, 1))
    a, b = ellipses[m_idx], ellipses[n_idx]
    mu_m, mu_n = a[:, :2], b[:, :2]

    to_goal = goals[m_idx] - mu_m
    to_goal_unit = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), _EPS)
    to_goal_unit = np.where(np.linalg.norm(to_goal, axis=1, keepdims=True) > _EPS,
                            to_goal_unit, [1.0, 0.0])
    fallback_dir = _perpendicular_right(to_goal_unit)
    small_axis = np.minimum(a[:, 3], a[:, 4])

    away = mu_m - centroid
    away_norm = np.linalg.norm(away, axis=1)
    depth = np.abs(geometry.radial_distance(centroid, a))
    direction = np.where((away_norm > 1e-6 * small_axis)[:, None],
                         away / np.maximum(away_norm, _EPS)[:, None], fallback_dir)
    force = np.where((count > 0)[:, None], depth[:, None] * direction, 0.0)

    nested = (count == 0) & ~coincident & (
        (geometry.radial_distance(mu_m, b) < 0) | (geometry.radial_distance(mu_n, a) < 0)
    )
    apart = mu_m - mu_n
    apart_norm = np.linalg.norm(apart, axis=1)
    apart_dir = np.where((apart_norm > 1e-6 * small_axis)[:, None],
                         apart / np.maximum(apart_norm, _EPS)[:, None], fallback_dir)
    nested_depth = np.minimum(small_axis, np.minimum(b[:, 3], b[:, 4]))
    force = np.where(nested[:, None], nested_depth[:, None] * apart_dir, force)
    force = np.where(coincident[:, None], small_axis[:, None] * fallback_dir, force)

    fg = ref_scatter_add(m_idx, force, g)
    rg = ref_scatter_add(m_idx, np.stack([-force[:, 1], force[:, 0]], axis=1), g)
    return fg, rg


def ref_group_control(ellipses, velocities, goals, gains):
    to_goal = goals - ellipses[:, :2]
    u = gains.k_goal * ref_clip_norm(to_goal, gains.goal_saturation) - gains.k4 * velocities
    if gains.avoidance and len(ellipses) > 1:
        fg, rg = ref_deviation_forces(ellipses, goals)
        near_goal = np.linalg.norm(to_goal, axis=1) < gains.r_goal
        rg = np.where(near_goal[:, None], 0.0, rg)
        u = u + gains.k3 * (fg + rg)
    return u


def ref_integrate_groups(ellipses, velocities, accelerations, max_speed, dt, max_accel=np.inf):
    accelerations = ref_clip_norm(accelerations, max_accel)
    new_velocities = ref_clip_norm(velocities + accelerations * dt, max_speed)
    new = ellipses.copy()
    new[:, :2] += new_velocities * dt
    return new, new_velocities


# ------------------------------------------------------------------ random scenes
def random_ellipses(rng, g, spread=6.0):
    """Groups close enough to overlap: circles and ellipses up to 5:1."""
    s = rng.uniform(0.8, 3.0, g)
    t = s / rng.choice([1.0, 1.0, 1.5, 3.0, 5.0], g)
    if rng.random() < 0.5:
        s, t = t, s
    theta = rng.uniform(-np.pi, np.pi, g)
    theta[rng.random(g) < 0.2] = 0.0
    centre = rng.uniform(-spread, spread, (g, 2))
    return np.column_stack([centre, theta, s, t])


def away_from_jumps(points, own, ellipses, gamma, margin=1e-6):
    """Drop the points within ``margin`` of a border or of another group's cut-off, where
    the controller is discontinuous by design."""
    phi = geometry.radial_distance(points[:, None], ellipses[None])
    cut = np.abs(phi - 3.0 / np.sqrt(gamma)[None]) < margin
    other = own[:, None] != np.arange(len(ellipses))[None]
    keep = ~np.any((np.abs(phi) < margin) | (cut & other), axis=1)
    return points[keep], own[keep]


def random_scene(rng, n, g, gamma=None):
    """Robots around their own group, near and inside other groups, some at centres."""
    ellipses = random_ellipses(rng, g)
    own = rng.integers(0, g, n)
    e = ellipses[own]
    # polar samples in each group's frame, from the centre to twice the border
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = rng.uniform(0.0, 2.0, n) ** 1.5
    local = np.column_stack([e[:, 3] * rad * np.cos(ang), e[:, 4] * rad * np.sin(ang)])
    points = e[:, :2] + geometry.to_world_vectors(local, e[:, 2])
    # some robots in the middle of another group, some exactly at a centre
    k = max(1, n // 10)
    other = rng.integers(0, g, k)
    points[:k] = ellipses[other, :2] + rng.normal(0.0, 0.5, (k, 2))
    points[k:2 * k] = ellipses[rng.integers(0, g, k), :2]
    if gamma is None:
        gamma = control.group_gamma(ellipses, HierarchicalGains(
            wall_ratio=float(rng.choice([0.1, 0.25, 0.5]))))
    else:
        gamma = np.full(g, float(gamma))
    points, own = away_from_jumps(points, own, ellipses, gamma)
    return points, own, ellipses, gamma


def all_pairs_within(points, reach):
    i, k = np.triu_indices(len(points), 1)
    d = np.linalg.norm(points[i] - points[k], axis=1)
    close = d < reach
    return np.stack([i[close], k[close]], axis=1)


# ------------------------------------------------------------------ grouping force
@pytest.fixture(params=["batched", "within_reach"])
def grouping_path(request, monkeypatch):
    """Both evaluations of the grouping sum: every (robot, group) pair in one batch, and
    only the pairs within reach."""
    monkeypatch.setattr(control, "_DENSE_MAX", 10**9 if request.param == "batched" else 0)
    return request.param


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("n,g", [(1, 1), (1, 3), (40, 1), (200, 2), (500, 5), (800, 8)])
def test_grouping_force_matches_reference(seed, n, g, grouping_path):
    rng = np.random.default_rng(1000 * seed + 7 * n + g)
    points, own, ellipses, gamma = random_scene(rng, n, g)
    want = ref_grouping_force(points, own, ellipses, gamma, 12.0)
    got = control.grouping_force(points, own, ellipses, gamma, 12.0)
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("seed", range(6))
def test_grouping_force_with_fixed_gamma_matches_reference(seed, grouping_path):
    """Thin and thick walls (gamma fixed for every group)."""
    rng = np.random.default_rng(seed)
    for gam in (0.5, 4.0, 50.0):
        points, own, ellipses, gamma = random_scene(rng, 300, 4, gamma=gam)
        np.testing.assert_allclose(control.grouping_force(points, own, ellipses, gamma, 3.0),
                                   ref_grouping_force(points, own, ellipses, gamma, 3.0),
                                   rtol=RTOL, atol=ATOL)


def test_grouping_force_reaches_a_group_that_its_own_centre_is_far_from(grouping_path):
    """The candidate bound is on the robots, not the group centres: a stray robot far
    outside its own group, next to another group, feels that group."""
    ellipses = np.array([[0.0, 0.0, 0.0, 1.0, 1.0], [20.0, 0.0, 0.4, 3.0, 1.0],
                         [-20.0, 5.0, 0.0, 1.0, 1.0]])
    gamma = control.group_gamma(ellipses, HierarchicalGains())
    points = np.array([[0.3, 0.1], [17.2, 0.3], [20.0, 0.5], [-0.2, 0.0], [20.0, 0.0]])
    own = np.array([0, 0, 0, 1, 0])
    got = control.grouping_force(points, own, ellipses, gamma, 12.0)
    np.testing.assert_allclose(got, ref_grouping_force(points, own, ellipses, gamma, 12.0),
                               rtol=RTOL, atol=ATOL)
    assert np.linalg.norm(got[1]) > 1.0  # the stray robot is pushed by group 1's wall


def test_grouping_force_at_the_centres(grouping_path):
    """Robots exactly at their own and at other groups' centres (no gradient there)."""
    ellipses = np.array([[0.0, 0.0, 0.3, 2.0, 1.0], [1.5, 0.0, 0.0, 1.0, 1.0],
                         [0.5, 0.5, 1.0, 3.0, 0.5]])
    gamma = control.group_gamma(ellipses, HierarchicalGains())
    points = np.concatenate([ellipses[:, :2], ellipses[:, :2], ellipses[:, :2] + 1e-12])
    own = np.array([0, 1, 2, 1, 2, 0, 0, 1, 2])
    got = control.grouping_force(points, own, ellipses, gamma, 12.0)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref_grouping_force(points, own, ellipses, gamma, 12.0),
                               rtol=RTOL, atol=ATOL)


def test_grouping_force_of_no_robots_and_robots_of_empty_groups(grouping_path):
    ellipses = random_ellipses(np.random.default_rng(3), 4)
    gamma = control.group_gamma(ellipses, HierarchicalGains())
    got = control.grouping_force(np.empty((0, 2)), np.empty(0, dtype=np.intp), ellipses,
                                 gamma, 12.0)
    assert got.shape == (0, 2)
    points = ellipses[[0, 0, 2], :2] + 0.3  # groups 1 and 3 have no robots
    own = np.array([0, 0, 2])
    np.testing.assert_allclose(control.grouping_force(points, own, ellipses, gamma, 12.0),
                               ref_grouping_force(points, own, ellipses, gamma, 12.0),
                               rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------------ local repulsion
@pytest.mark.parametrize("seed", range(10))
def test_local_repulsion_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 400))
    points = rng.uniform(0.0, math.sqrt(n) * 0.6, (n, 2))
    points[: n // 10] = points[n // 10: 2 * (n // 10)]  # coincident robots
    pairs = all_pairs_within(points, 1.5)
    gains = RepulsionGains(k_r=float(rng.uniform(0.01, 0.2)), delta=float(rng.uniform(0.2, 1.0)),
                           cap=float(rng.choice([0.5, 4.0, 1e6])))
    np.testing.assert_allclose(control.local_repulsion(points, pairs, 0.25, gains),
                               ref_local_repulsion(points, pairs, 0.25, gains),
                               rtol=RTOL, atol=ATOL)


def test_local_repulsion_edge_cases_match_reference():
    gains = RepulsionGains()
    one = np.array([[1.0, 2.0]])
    none = np.empty((0, 2), dtype=np.intp)
    assert np.array_equal(control.local_repulsion(one, none, 0.25, gains), np.zeros((1, 2)))
    # coincident, touching, overlapping, at delta, beyond delta
    points = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0], [0.3, 0.2], [0.0, 1.1], [3.0, 3.0]])
    pairs = np.array([[0, 1], [0, 2], [1, 3], [0, 4], [2, 5], [3, 4]])
    np.testing.assert_allclose(control.local_repulsion(points, pairs, 0.25, gains),
                               ref_local_repulsion(points, pairs, 0.25, gains),
                               rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------------ robot controllers
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("damping,relative", [(True, True), (True, False), (False, True)])
def test_hierarchical_robot_control_matches_reference(seed, damping, relative, grouping_path):
    rng = np.random.default_rng(seed)
    points, own, ellipses, _ = random_scene(rng, 300, 4)
    velocities = rng.normal(0.0, 1.0, points.shape)
    group_velocities = rng.normal(0.0, 1.0, (len(ellipses), 2))
    pairs = all_pairs_within(points, 1.1)
    gains = HierarchicalGains(relative_damping=relative, k2=float(rng.uniform(0.0, 3.0)))
    args = (points, velocities, own, ellipses, group_velocities, pairs, 0.25, gains, damping)
    np.testing.assert_allclose(control.hierarchical_robot_control(*args),
                               ref_hierarchical_robot_control(*args), rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("damping", [True, False])
def test_flat_robot_control_matches_reference(seed, damping):
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 10.0, (250, 2))
    goals = points + rng.normal(0.0, 2.0, points.shape)
    goals[:10] = points[:10]  # at the goal
    velocities = rng.normal(0.0, 1.0, points.shape)
    pairs = all_pairs_within(points, 1.1)
    args = (points, velocities, goals, pairs, 0.25, FlatGains(), damping)
    np.testing.assert_allclose(control.flat_robot_control(*args),
                               ref_flat_robot_control(*args), rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------------ per-robot slots
def slot_scene(rng, n, g, n_pad):
    """A random scene as per-robot slot lists: every group in a slot of its own, in a
    random order per robot (the own group somewhere), plus ``n_pad`` padding slots."""
    points, own, ellipses, gamma = random_scene(rng, n, g)
    n = len(points)
    s = g + n_pad
    order = np.argsort(rng.random((n, s)), axis=1)  # slot k holds group order[:, k]
    is_group = order < g
    group_of_slot = np.where(is_group, order, 0)
    slots = np.where(is_group[..., None], ellipses[group_of_slot],
                     np.array([3.0, 0.0, 0.0, 1.0, 1.0]))
    slots[~is_group, :2] += points.repeat(n_pad, axis=0)  # padding off the robot
    slot_gamma = np.where(is_group, gamma[group_of_slot], 1.0)
    own_slot = np.argmax(is_group & (group_of_slot == own[:, None]), axis=1)
    return points, own, ellipses, gamma, slots, own_slot, slot_gamma, is_group


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("n,g,n_pad", [(1, 1, 0), (1, 3, 2), (40, 1, 3), (200, 2, 1),
                                       (300, 4, 0), (100, 5, 3)])
def test_grouping_force_slots_matches_references(seed, n, g, n_pad):
    rng = np.random.default_rng(100 * seed + 7 * n + g + n_pad)
    points, own, ellipses, gamma, slots, own_slot, slot_gamma, valid = slot_scene(
        rng, n, g, n_pad)
    got = control.grouping_force_slots(points, slots, own_slot, slot_gamma, 12.0, valid)
    # the shared-list controller over the same groups
    np.testing.assert_allclose(got, ref_grouping_force(points, own, ellipses, gamma, 12.0),
                               rtol=RTOL, atol=ATOL)
    # the observation policy's former dense adapter, robots at the origin
    local = slots.copy()
    local[..., :2] -= points[:, None, :]
    own_mask = np.arange(slots.shape[1]) == own_slot[:, None]
    want = ref_grouping_force_local(local, own_mask, valid, slot_gamma, 12.0)
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=ATOL)
    at_origin = control.grouping_force_slots(np.zeros_like(points), local, own_slot,
                                             slot_gamma, 12.0, valid)
    np.testing.assert_allclose(at_origin, want, rtol=RTOL, atol=ATOL)


def test_grouping_force_slots_edge_cases():
    e = np.array([[0.0, 0.0, 0.3, 2.0, 1.0], [1.5, 0.0, 0.0, 1.0, 1.0]])
    gamma = control.group_gamma(e, HierarchicalGains())
    # robots at the centres, one slot list shared by all (own slot an int)
    points = np.array([[0.0, 0.0], [1.5, 0.0], [0.7, 0.2]])
    slots = np.broadcast_to(e, (3, 2, 5))
    got = control.grouping_force_slots(points, slots, 0, np.broadcast_to(gamma, (3, 2)), 5.0)
    want = ref_grouping_force(points, np.zeros(3, dtype=np.intp), e, gamma, 5.0)
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=ATOL)
    np.testing.assert_array_equal(
        got, control.grouping_force_slots(points, slots, np.zeros(3, dtype=np.intp),
                                          np.broadcast_to(gamma, (3, 2)), 5.0,
                                          np.ones((3, 2), dtype=bool)))
    # one slot, no robots, no slots
    one = control.grouping_force_slots(points, slots[:, :1], 0, gamma[None, :1], 5.0)
    np.testing.assert_allclose(one, ref_grouping_force(points, np.zeros(3, dtype=np.intp),
                                                       e[:1], gamma[:1], 5.0),
                               rtol=RTOL, atol=ATOL)
    assert control.grouping_force_slots(np.empty((0, 2)), np.empty((0, 3, 5)), 0,
                                        np.empty((0, 3)), 5.0).shape == (0, 2)
    assert np.all(control.grouping_force_slots(points, np.empty((3, 0, 5)), 0,
                                               np.empty((3, 0)), 5.0) == 0.0)


# ------------------------------------------------------------------ group level
def random_groups(rng, g):
    """Overlapping, nested, coincident and concentric groups, goals at some centres."""
    ellipses = random_ellipses(rng, g, spread=float(rng.choice([2.0, 4.0, 8.0])))
    kind = rng.integers(0, 4)
    if g >= 2 and kind == 1:  # coincident pair
        ellipses[1] = ellipses[0]
    elif g >= 2 and kind == 2:  # small group well inside a large one
        ellipses[0, 3:] = [6.0, 5.0]
        ellipses[1, :2] = ellipses[0, :2] + rng.uniform(-1.0, 1.0, 2)
        ellipses[1, 3:] = [1.0, 0.7]
    elif g >= 2 and kind == 3:  # concentric nested
        ellipses[1, :3] = ellipses[0, :3]
        ellipses[1, 3:] = ellipses[0, 3:] * 0.5
    goals = rng.uniform(-10.0, 10.0, (g, 2))
    at_centre = rng.random(g) < 0.2
    goals[at_centre] = ellipses[at_centre, :2]
    return ellipses, goals


@pytest.mark.parametrize("seed", range(40))
def test_deviation_forces_match_reference(seed):
    rng = np.random.default_rng(seed)
    g = int(rng.choice([1, 2, 2, 3, 5, 8]))
    ellipses, goals = random_groups(rng, g)
    fg, rg = control.deviation_forces(ellipses, goals)
    want_fg, want_rg = ref_deviation_forces(ellipses, goals)
    np.testing.assert_allclose(fg, want_fg, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(rg, want_rg, rtol=RTOL, atol=ATOL)


def test_deviation_forces_edge_cases_match_reference():
    """Coincident with the goal at the centre, concentric nested, far apart, headon."""
    cases = [
        (np.array([[1.0, 2.0, 0.3, 2.0, 1.0], [1.0, 2.0, 0.3, 2.0, 1.0]]),
         np.array([[1.0, 2.0], [4.0, 2.0]])),
        (np.array([[0.0, 0.0, 0.0, 3.0, 3.0], [0.0, 0.0, 0.0, 1.0, 1.0]]),
         np.array([[5.0, 0.0], [0.0, 0.0]])),
        (np.array([[-9.0, 0.0, 0.0, 1.5, 1.5], [9.0, 0.0, 0.0, 1.5, 1.5]]),
         np.array([[9.0, 0.0], [-9.0, 0.0]])),
        (np.array([[-1.0, 0.0, 0.0, 1.5, 1.5], [1.0, 0.0, 0.0, 1.5, 1.5],
                   [0.0, 1.0, 0.5, 2.0, 0.5]]), np.zeros((3, 2))),
    ]
    for ellipses, goals in cases:
        fg, rg = control.deviation_forces(ellipses, goals)
        want_fg, want_rg = ref_deviation_forces(ellipses, goals)
        np.testing.assert_allclose(fg, want_fg, rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(rg, want_rg, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("seed", range(20))
def test_group_control_and_integration_match_reference(seed):
    rng = np.random.default_rng(seed)
    g = int(rng.choice([1, 2, 3, 8]))
    ellipses, goals = random_groups(rng, g)
    velocities = rng.normal(0.0, 1.0, (g, 2))
    gains = GroupGains(r_goal=float(rng.choice([0.0, 3.0, 8.0])),
                       avoidance=bool(rng.random() < 0.8))
    u = control.group_control(ellipses, velocities, goals, gains)
    np.testing.assert_allclose(u, ref_group_control(ellipses, velocities, goals, gains),
                               rtol=RTOL, atol=ATOL)
    for max_accel in (np.inf, 2.0, 0.1):
        new, vel = control.integrate_groups(ellipses, velocities, u * 3.0, 1.2, 0.05, max_accel)
        want_new, want_vel = ref_integrate_groups(ellipses, velocities, u * 3.0, 1.2, 0.05,
                                                  max_accel)
        np.testing.assert_allclose(new, want_new, rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(vel, want_vel, rtol=RTOL, atol=ATOL)
