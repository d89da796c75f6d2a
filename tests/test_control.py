"""The paper's controllers as pure array functions, on small hand-checked cases.

Ellipses are (G, 5) arrays [x, y, theta, s, t]. Every expected value below is computed
by hand from the formulas of eq. (2)-(7) (docs/design.md sections 3-5), not by calling
the code under test.
"""

import math

import numpy as np
import pytest

from swarm_envs import control, geometry
from swarm_envs.control import (
    FlatGains,
    GroupGains,
    HierarchicalGains,
    RepulsionGains,
    deviation_forces,
    flat_robot_control,
    group_control,
    grouping_force,
    hierarchical_robot_control,
    integrate_groups,
    local_repulsion,
    replace_gains,
    resolve_gains,
)

R = 0.25
REP = RepulsionGains(k_r=0.05, delta=0.6, cap=4.0)
NO_PAIRS = np.empty((0, 2), dtype=np.intp)


def circle(x, y, radius):
    return [x, y, 0.0, radius, radius]


def rot(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def khatib(gap, gains=REP):
    """F_r magnitude of docs/design.md section 4.3, by hand, before the cap."""
    return gains.k_r * (1.0 / gap - 1.0 / gains.delta) / gap**2


def bowl_ratio(phi, gamma):
    """|grad f| / steepest slope of eq. (2) for |grad phi| = 1 (a circle)."""
    return 2 * gamma * abs(phi) * math.exp(-gamma * phi**2) / (
        math.sqrt(2 * gamma) * math.exp(-0.5))


def numeric_grad_phi(point, ellipse, h=1e-6):
    """Central finite difference of the radial distance, an oracle independent of
    ``radial_distance_gradient``."""
    e = np.asarray(ellipse, float)
    out = np.empty(2)
    for d in range(2):
        step = np.zeros(2)
        step[d] = h
        out[d] = (geometry.radial_distance(point + step, e)
                  - geometry.radial_distance(point - step, e)) / (2 * h)
    return out


def jittered_grid(n, spacing, seed):
    side = int(math.ceil(math.sqrt(n)))
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    rng = np.random.default_rng(seed)
    return ij * spacing + rng.uniform(-0.1, 0.1, size=(n, 2)) * spacing


# ----------------------------------------------------------------------- local repulsion
def test_repulsion_between_two_robots_matches_khatib_by_hand():
    """Gap 0.3 m, delta 0.6 m, k_r 0.05: |F| = 0.05 (1/0.3 - 1/0.6) / 0.09 = 0.9259...
    along the line between them, robot i pushed away from k."""
    pos = np.array([[1.0, 2.0], [1.0 + 0.8 * 0.6, 2.0 + 0.8 * 0.8]])  # centre distance 0.8
    f = local_repulsion(pos, np.array([[0, 1]]), R, REP)
    expected = 0.05 * (1 / 0.3 - 1 / 0.6) / 0.3**2
    assert expected == pytest.approx(0.925925925925926)
    np.testing.assert_allclose(f[0], -expected * np.array([0.6, 0.8]), rtol=1e-12)
    np.testing.assert_allclose(f[1], expected * np.array([0.6, 0.8]), rtol=1e-12)


@pytest.mark.parametrize("gap", [0.6, 0.6 + 1e-9, 0.7, 5.0])
def test_repulsion_is_zero_at_and_beyond_delta(gap):
    """F_r = 0 for a surface gap d >= delta."""
    pos = np.array([[0.0, 0.0], [2 * R + gap, 0.0]])
    assert np.array_equal(local_repulsion(pos, np.array([[0, 1]]), R, REP), np.zeros((2, 2)))


def test_repulsion_just_inside_delta_is_small_and_positive():
    """Just inside delta the Khatib force is positive and continuous (tends to 0)."""
    pos = np.array([[0.0, 0.0], [2 * R + 0.59, 0.0]])
    f = local_repulsion(pos, np.array([[0, 1]]), R, REP)
    assert f[1, 0] == pytest.approx(khatib(0.59), rel=1e-12)
    assert 0 < f[1, 0] < 0.01


@pytest.mark.parametrize("gap", [0.05, 1e-3, 0.0, -0.1])
def test_repulsion_is_capped(gap):
    """Close or overlapping pairs get exactly the cap, along the centre line."""
    pos = np.array([[0.0, 0.0], [0.0, 2 * R + gap]])
    f = local_repulsion(pos, np.array([[0, 1]]), R, REP)
    assert khatib(max(gap, 1e-3 * R)) > REP.cap
    np.testing.assert_allclose(f, [[0.0, -REP.cap], [0.0, REP.cap]], rtol=1e-12)


def test_repulsion_per_robot_total_is_capped():
    """A robot squeezed by several neighbours gets at most ``cap`` in total."""
    pos = np.array([[0.0, 0.0], [0.55, 0.0], [0.0, 0.55], [0.5, 0.5]])
    pairs = np.array([[0, 1], [0, 2], [0, 3]])
    gains = RepulsionGains(k_r=0.05, delta=0.6, cap=3.0)
    f = local_repulsion(pos, pairs, R, gains)
    # each pair alone gives 3 (gap 0.05 -> 333 capped at 3) to robot 0, all pointing to -x/-y
    assert np.linalg.norm(f[0]) == pytest.approx(3.0, rel=1e-12)
    assert f[0, 0] < 0 and f[0, 1] < 0


def test_repulsion_coincident_centres_is_finite_and_deterministic():
    """Two robots at the same point get the cap along a fixed direction."""
    pos = np.array([[1.0, 1.0], [1.0, 1.0]])
    f = local_repulsion(pos, np.array([[0, 1]]), R, REP)
    assert np.all(np.isfinite(f))
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), REP.cap)
    np.testing.assert_allclose(f[0], -f[1])
    assert np.array_equal(f, local_repulsion(pos, np.array([[0, 1]]), R, REP))


@pytest.mark.parametrize("seed", range(5))
def test_repulsion_obeys_newtons_third_law(seed):
    """Forces sum to zero over a crowded random scene (cap too high to bind)."""
    pos = jittered_grid(60, 0.7, seed)
    i, k = np.triu_indices(len(pos), 1)
    pairs = np.stack([i, k], 1)
    gains = RepulsionGains(k_r=0.05, delta=0.6, cap=1e6)
    f = local_repulsion(pos, pairs, R, gains)
    active = np.linalg.norm(pos[i] - pos[k], axis=1) - 2 * R < gains.delta
    assert active.sum() > 60  # many interacting pairs
    assert np.abs(f).max() > 0.1
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-9 * np.abs(f).max())


@pytest.mark.parametrize("seed", range(3))
def test_repulsion_is_symmetric_under_swapping_pair_order(seed):
    """Listing a pair as (k, i) instead of (i, k), or in another order, changes nothing."""
    pos = jittered_grid(30, 0.7, seed)
    i, k = np.triu_indices(len(pos), 1)
    pairs = np.stack([i, k], 1)
    swapped = pairs[np.random.default_rng(seed).permutation(len(pairs))][:, ::-1]
    np.testing.assert_allclose(local_repulsion(pos, pairs, R, REP),
                               local_repulsion(pos, swapped, R, REP), atol=1e-12)


def test_repulsion_without_pairs_or_gain_is_zero():
    """No pairs or k_r = 0: zero force of the right shape."""
    pos = np.array([[0.0, 0.0], [0.6, 0.0]])
    assert np.array_equal(local_repulsion(pos, NO_PAIRS, R, REP), np.zeros((2, 2)))
    zero = RepulsionGains(k_r=0.0)
    assert np.array_equal(local_repulsion(pos, np.array([[0, 1]]), R, zero), np.zeros((2, 2)))


# ----------------------------------------------------------------------- grouping force
GAMMA = 4.0  # wall thickness 0.5 m
K1 = 12.0


def test_group_gamma_from_wall_ratio():
    """gamma = 1 / (wall_ratio * min(s, t))^2 unless fixed."""
    e = np.array([[0, 0, 0.3, 2.0, 4.0], [1, 1, 0.0, 8.0, 5.0]])
    np.testing.assert_allclose(control.group_gamma(e, HierarchicalGains(wall_ratio=0.25)),
                               [1 / 0.5**2, 1 / 1.25**2])
    np.testing.assert_allclose(control.group_gamma(e, HierarchicalGains(gamma=0.7)), [0.7, 0.7])


@pytest.mark.parametrize("depth", [0.05, 0.2, 1 / math.sqrt(2 * GAMMA), 0.6])
def test_own_group_inside_near_border_pushes_inward(depth):
    """Inside the own circle at phi = -depth: inward, |F| = k1 * bowl slope ratio (k1 at
    the steepest point phi = -1/sqrt(2 gamma))."""
    e = np.array([circle(1.0, -1.0, 2.0)])
    direction = np.array([0.6, -0.8])
    q = e[0, :2] + (2.0 - depth) * direction
    f = grouping_force(q[None], np.array([0]), e, np.array([GAMMA]), K1)[0]
    np.testing.assert_allclose(f, -K1 * bowl_ratio(depth, GAMMA) * direction, rtol=1e-9)
    if depth == 1 / math.sqrt(2 * GAMMA):
        assert np.linalg.norm(f) == pytest.approx(K1, rel=1e-12)


def test_own_group_centre_feels_nothing():
    """At the centre of the own ellipse (rotated, non-circular) the force is ~0."""
    e = np.array([[3.0, -2.0, 0.7, 2.5, 1.5]])
    gamma = control.group_gamma(e, HierarchicalGains())
    f = grouping_force(e[:, :2], np.array([0]), e, gamma, K1)
    np.testing.assert_allclose(f, 0.0, atol=1e-9)


@pytest.mark.parametrize("offset", [1e-3, 0.1, 0.5, 3.0, 40.0])
def test_own_group_outside_gets_constant_inward_pull(offset):
    """Outside the own border (any distance): exactly k1 along -grad phi (one-sided
    wall, docs/design.md section 13.5), not the bowl's outward slope."""
    e = np.array([[0.5, 0.5, 0.4, 3.0, 1.5]])
    ang = 1.1
    border = e[0, :2] + rot(0.4) @ np.array([3.0 * math.cos(ang), 1.5 * math.sin(ang)])
    ray = (border - e[0, :2]) / np.linalg.norm(border - e[0, :2])
    q = border + offset * ray
    f = grouping_force(q[None], np.array([0]), e, np.array([GAMMA]), K1)[0]
    grad = numeric_grad_phi(q, e[0])
    assert np.linalg.norm(f) == pytest.approx(K1, rel=1e-9)
    np.testing.assert_allclose(f / K1, -grad / np.linalg.norm(grad), atol=1e-6)
    assert np.dot(f, ray) < 0  # toward the ellipse


def _other_force(q, other, gamma_other=GAMMA):
    """The other group's contribution to a group-0 robot: the scene with the other group
    minus the scene without it (the own group is far away)."""
    own = circle(-100.0, 0.0, 2.0)
    both = np.array([own, other])
    alone = np.array([own])
    f_both = grouping_force(q[None], np.array([0]), both, np.array([GAMMA, gamma_other]), K1)
    f_alone = grouping_force(q[None], np.array([0]), alone, np.array([GAMMA]), K1)
    return (f_both - f_alone)[0]


@pytest.mark.parametrize("phi", [0.05, 1 / math.sqrt(2 * GAMMA), 0.5, 1.2])
def test_robot_just_outside_another_circle_is_pushed_away(phi):
    """Outside another group's circle at distance phi: outward radial, magnitude
    k1 * bowl slope ratio (exactly k1 at the steepest point)."""
    other = circle(3.0, 4.0, 2.0)
    direction = np.array([-0.8, 0.6])
    q = np.array([3.0, 4.0]) + (2.0 + phi) * direction
    f = _other_force(q, other)
    np.testing.assert_allclose(f, K1 * bowl_ratio(phi, GAMMA) * direction, rtol=1e-9)


def test_robot_just_outside_another_ellipse_is_pushed_along_its_outward_normal():
    """Rotated ellipse: the push is along +grad phi (finite differences), |F| =
    k1 * bowl slope ratio * |grad phi|, bounded by k1 (the wall's peak force)."""
    other = [2.0, -1.0, -0.6, 3.0, 1.2]
    ang = 2.2
    border = np.array(other[:2]) + rot(-0.6) @ np.array([3.0 * math.cos(ang),
                                                         1.2 * math.sin(ang)])
    ray = (border - other[:2]) / np.linalg.norm(border - other[:2])
    q = border + 0.2 * ray
    phi = float(geometry.radial_distance(q, np.array(other)))
    grad = numeric_grad_phi(q, other)
    f = _other_force(q, other)
    expected = K1 * min(1.0, bowl_ratio(phi, GAMMA) * np.linalg.norm(grad))
    np.testing.assert_allclose(f, expected * grad / np.linalg.norm(grad), rtol=1e-5)
    # farther out, on the bowl's gentle outer slope, the bound is not active
    q_far = border + 0.6 * ray
    phi_far = float(geometry.radial_distance(q_far, np.array(other)))
    grad_far = numeric_grad_phi(q_far, other)
    assert bowl_ratio(phi_far, GAMMA) * np.linalg.norm(grad_far) < 1
    np.testing.assert_allclose(_other_force(q_far, other),
                               K1 * bowl_ratio(phi_far, GAMMA) * grad_far, rtol=1e-5)


@pytest.mark.parametrize("depth", [0.01, 0.3, 1.5])
def test_robot_inside_another_ellipse_is_pushed_out_with_k1(depth):
    """Inside another group's ellipse: constant k1 outwards (along +grad phi)."""
    other = [2.0, -1.0, 0.9, 3.0, 2.0]
    ang = -0.7
    border = np.array(other[:2]) + rot(0.9) @ np.array([3.0 * math.cos(ang),
                                                        2.0 * math.sin(ang)])
    ray = (border - other[:2]) / np.linalg.norm(border - other[:2])
    q = border - depth * ray
    f = _other_force(q, other)
    grad = numeric_grad_phi(q, other)
    assert np.linalg.norm(f) == pytest.approx(K1, rel=1e-9)
    np.testing.assert_allclose(f / K1, grad / np.linalg.norm(grad), atol=1e-5)
    assert np.dot(f, ray) > 0


@pytest.mark.parametrize("phi", [3 / math.sqrt(GAMMA) + 1e-6, 2.0, 50.0])
def test_robot_beyond_three_wall_thicknesses_of_another_group_feels_nothing(phi):
    """Another group whose wall is more than 3 / sqrt(gamma) away contributes exactly 0."""
    other = circle(0.0, 0.0, 2.0)
    q = np.array([2.0 + phi, 0.0])
    assert np.array_equal(_other_force(q, other), np.zeros(2))
    # and just inside that range it does contribute
    q_near = np.array([2.0 + 3 / math.sqrt(GAMMA) - 0.3, 0.0])
    assert _other_force(q_near, other)[0] > 0


@pytest.mark.parametrize("seed", range(3))
def test_grouping_force_is_rotation_and_translation_covariant(seed):
    """Rotating and translating the whole scene rotates the force."""
    rng = np.random.default_rng(seed)
    e = np.array([[0.0, 0.0, 0.3, 3.0, 1.5], [4.0, 1.0, -0.8, 2.0, 1.2],
                  [-1.0, 3.5, 1.4, 2.5, 2.0]])
    pts = rng.uniform(-4, 7, size=(200, 2))
    own = rng.integers(0, 3, size=200)
    gamma = np.array([2.0, 3.0, 1.5])
    f = grouping_force(pts, own, e, gamma, K1)
    assert np.abs(f).max() > 1.0
    angle, shift = rng.uniform(-np.pi, np.pi), rng.uniform(-10, 10, size=2)
    rm = rot(angle)
    e2 = e.copy()
    e2[:, :2] = e[:, :2] @ rm.T + shift
    e2[:, 2] += angle
    f2 = grouping_force(pts @ rm.T + shift, own, e2, gamma, K1)
    np.testing.assert_allclose(f2, f @ rm.T, atol=1e-8 * np.abs(f).max())


def _own_force_norms(ellipse, gamma, points):
    e = np.array([ellipse])
    g = control.group_gamma(e, HierarchicalGains(gamma=gamma))
    pts = points[geometry.radial_distance(points, e[0]) < 0]
    return np.linalg.norm(grouping_force(pts, np.zeros(len(pts), int), e, g, K1), axis=1)


def test_own_group_force_near_the_centre_is_bounded_with_fixed_gamma():
    """Near the centre of an elongated own ellipse the force stays below k1 (the wall's
    peak force), also with a fixed small gamma (0.5, docs/design.md section 4.1), where
    grad phi's angular part grows like 1/r."""
    ang = np.linspace(0, 2 * np.pi, 73)
    ring = np.vstack([r * np.stack([np.cos(ang), np.sin(ang)], 1)
                      for r in (1e-1, 1e-2, 1e-3, 1e-6)])
    norms = _own_force_norms([0.0, 0.0, 0.0, 5.0, 3.0], 0.5, ring)
    assert norms.max() <= K1 * (1 + 1e-9)
    assert norms.max() > 1.0  # the bound is active: the raw bowl term is far larger


def test_own_group_force_is_bounded_by_k1_in_an_elongated_ellipse():
    """k1 is the wall's peak force: inside an elongated own ellipse |F| <= k1 everywhere
    (|grad phi| exceeds 1 off the axes, up to ~1.76 in a 3 x 1 ellipse)."""
    pts = np.random.default_rng(0).uniform(-1, 1, size=(20000, 2)) * [3.0, 1.0]
    norms = _own_force_norms([0.0, 0.0, 0.0, 3.0, 1.0], None, pts)
    assert norms.max() <= K1 * (1 + 1e-9)
    assert norms.max() > 0.99 * K1


def test_own_group_force_is_bounded_by_k1_in_a_circle():
    """For a circle (|grad phi| = 1) the bowl's peak is exactly k1."""
    pts = np.random.default_rng(0).uniform(-2, 2, size=(20000, 2))
    norms = _own_force_norms(circle(0.0, 0.0, 2.0), None, pts)
    assert norms.max() <= K1 * (1 + 1e-9)
    assert norms.max() > 0.99 * K1


# ------------------------------------------------------------ hierarchical robot control
ELL = np.array([[2.0, 1.0, 0.5, 3.0, 2.0], [20.0, 1.0, 0.0, 3.0, 2.0]])
GVEL = np.array([[0.4, -0.3], [-0.5, 0.0]])


def test_robot_moving_with_its_group_at_the_centre_feels_nothing():
    """Relative damping: at the centre, moving with the group's velocity, u ~ 0."""
    u = hierarchical_robot_control(ELL[:1, :2], GVEL[:1], np.array([0]), ELL, GVEL,
                                   NO_PAIRS, R, HierarchicalGains())
    np.testing.assert_allclose(u, 0.0, atol=1e-9)


def test_relative_damping_is_minus_k2_times_velocity_relative_to_group():
    """At the centre: u = -k2 (qdot - gdot) with relative damping."""
    qdot = np.array([[1.0, 0.5]])
    u = hierarchical_robot_control(ELL[:1, :2], qdot, np.array([0]), ELL, GVEL, NO_PAIRS, R,
                                   HierarchicalGains(k2=3.0))
    np.testing.assert_allclose(u, -3.0 * (qdot - GVEL[:1]), atol=1e-9)


def test_literal_damping_is_minus_k2_qdot():
    """relative_damping=False gives eq. (4)'s literal -k2 qdot (group velocity ignored)."""
    qdot = np.array([[0.4, -0.3]])  # equal to the group's velocity
    u = hierarchical_robot_control(ELL[:1, :2], qdot, np.array([0]), ELL, GVEL, NO_PAIRS, R,
                                   HierarchicalGains(k2=3.0, relative_damping=False))
    np.testing.assert_allclose(u, -3.0 * qdot, atol=1e-9)


def test_kinematic_robot_control_feeds_the_group_velocity_forward():
    """damping=False (qdot = u): no damping term, the own group's velocity is added."""
    qdot = np.array([[5.0, 5.0]])
    u = hierarchical_robot_control(ELL[:1, :2], qdot, np.array([0]), ELL, GVEL, NO_PAIRS, R,
                                   HierarchicalGains(), damping=False)
    np.testing.assert_allclose(u, GVEL[:1], atol=1e-9)


def test_robot_control_is_grouping_plus_damping_plus_repulsion():
    """The three terms of eq. (4) add up (off-centre robots, neighbours in range)."""
    pts = np.array([[3.5, 1.0], [3.5, 1.8], [0.0, 2.5]])
    vel = np.array([[0.1, 0.0], [0.0, -0.2], [0.3, 0.3]])
    own = np.array([0, 0, 0])
    pairs = np.array([[0, 1]])
    gains = HierarchicalGains(repulsion=REP)
    u = hierarchical_robot_control(pts, vel, own, ELL, GVEL, pairs, R, gains)
    gamma = control.group_gamma(ELL, gains)
    expected = (grouping_force(pts, own, ELL, gamma, gains.k1) - gains.k2 * (vel - GVEL[own])
                + local_repulsion(pts, pairs, R, REP))
    np.testing.assert_allclose(u, expected, rtol=1e-12)
    assert np.linalg.norm(local_repulsion(pts, pairs, R, REP)[0]) > 0.1


# -------------------------------------------------------------------- flat robot control
FLAT = FlatGains(k_goal=4.0, goal_saturation=1.0, k2=2.0, repulsion=REP)


def test_flat_goal_attraction_saturates():
    """Far from the goal |u| = k_goal * goal_saturation toward the goal; near it,
    k_goal * (goal - q)."""
    pts = np.array([[0.0, 0.0], [5.0, 5.0]])
    goals = np.array([[30.0, 40.0], [5.3, 4.6]])
    u = flat_robot_control(pts, np.zeros((2, 2)), goals, NO_PAIRS, R, FLAT)
    np.testing.assert_allclose(u[0], 4.0 * np.array([0.6, 0.8]), rtol=1e-12)
    np.testing.assert_allclose(u[1], 4.0 * np.array([0.3, -0.4]), rtol=1e-12)


def test_flat_damping_is_minus_k2_v():
    """u(v) - u(0) = -k2 v; with damping=False the velocity does not matter."""
    pts = np.array([[0.0, 0.0]])
    goals = np.array([[10.0, 0.0]])
    v = np.array([[0.7, -0.2]])
    u0 = flat_robot_control(pts, np.zeros((1, 2)), goals, NO_PAIRS, R, FLAT)
    u1 = flat_robot_control(pts, v, goals, NO_PAIRS, R, FLAT)
    np.testing.assert_allclose(u1 - u0, -2.0 * v, rtol=1e-12)
    u2 = flat_robot_control(pts, v, goals, NO_PAIRS, R, FLAT, damping=False)
    np.testing.assert_allclose(u2, u0, rtol=1e-12)


def test_flat_at_goal_and_at_rest_feels_only_repulsion():
    """At the goal, at rest: u is the local repulsion alone."""
    pts = np.array([[0.0, 0.0], [0.7, 0.0]])
    u = flat_robot_control(pts, np.zeros((2, 2)), pts.copy(), np.array([[0, 1]]), R, FLAT)
    np.testing.assert_allclose(u, local_repulsion(pts, np.array([[0, 1]]), R, REP))
    assert u[0, 0] < 0 < u[1, 0]


# ---------------------------------------------------------- deviation forces (eq. 5, 6)
HEADON = np.array([circle(-1.0, 0.0, 1.5), circle(1.0, 0.0, 1.5)])
HEADON_GOALS = np.array([[1.0, 0.0], [-1.0, 0.0]])


def test_headon_deviation_by_hand():
    """Circles at (-1, 0) and (1, 0), radius 1.5: crossings (0, +-1.118), centroid p = 0,
    depth |phi(p)| = 0.5; F_g points from p back to each group's centre."""
    fg, rg = deviation_forces(HEADON, HEADON_GOALS)
    np.testing.assert_allclose(fg, [[-0.5, 0.0], [0.5, 0.0]], atol=1e-9)
    # R_g = (-F_y, F_x)
    np.testing.assert_allclose(rg, [[0.0, -0.5], [0.0, 0.5]], atol=1e-9)


def test_headon_groups_swerve_to_their_own_right():
    """R_g is to the right of each group's heading, so the two go opposite ways laterally,
    and R_g is orthogonal to F_g with the same norm."""
    e = HEADON.copy()
    e[:, 1] += 0.3  # off the x axis, and rotated scene
    angle = 0.7
    e[:, :2] = e[:, :2] @ rot(angle).T
    goals = HEADON_GOALS @ rot(angle).T
    fg, rg = deviation_forces(e, goals)
    heading = goals - e[:, :2]
    right = np.stack([heading[:, 1], -heading[:, 0]], 1)
    assert np.all(np.einsum("ij,ij->i", rg, right) > 0)
    assert np.dot(rg[0], rg[1]) < 0
    np.testing.assert_allclose(np.einsum("ij,ij->i", fg, rg), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rg, axis=1), np.linalg.norm(fg, axis=1))
    # and F_g points from the intersection centroid back to the own centre
    assert np.all(np.einsum("ij,ij->i", fg, heading) < 0)


def test_deviation_of_general_ellipses_uses_centroid_and_depth():
    """Rotated ellipses: F_g(m) = |phi_m(p)| (mu_m - p) / |mu_m - p| with p the centroid
    of the border crossings."""
    a = np.array([0.0, 0.0, 0.3, 3.0, 1.5])
    b = np.array([3.0, 1.0, -0.5, 2.0, 1.0])
    inter = geometry.intersect(geometry.Ellipse(*a), geometry.Ellipse(*b))
    assert inter.count == 2
    p = inter.points.mean(axis=0)
    goals = np.array([[10.0, 0.0], [-10.0, 0.0]])
    fg, _ = deviation_forces(np.stack([a, b]), goals)
    for m, e in enumerate((a, b)):
        away = e[:2] - p
        depth = abs(float(geometry.radial_distance(p, e)))
        np.testing.assert_allclose(fg[m], depth * away / np.linalg.norm(away), rtol=1e-6)


def test_tangent_ellipses_give_zero_force():
    """Tangency: depth 0, no force."""
    e = np.array([circle(-1.0, 0.0, 1.0), circle(1.0, 0.0, 1.0)])
    fg, rg = deviation_forces(e, HEADON_GOALS)
    np.testing.assert_allclose(fg, 0.0, atol=1e-6)
    np.testing.assert_allclose(rg, 0.0, atol=1e-6)


def test_coincident_ellipses_give_a_finite_deterministic_force():
    """Coincident borders: min(s, t) to the right of each group's goal direction."""
    e = np.array([[1.0, 2.0, 0.3, 2.0, 1.0], [1.0, 2.0, 0.3, 2.0, 1.0]])
    goals = np.array([[1.0, 12.0], [11.0, 2.0]])  # up, and to the right
    fg, rg = deviation_forces(e, goals)
    assert np.all(np.isfinite(fg)) and np.all(np.isfinite(rg))
    np.testing.assert_allclose(fg, [[1.0, 0.0], [0.0, -1.0]], atol=1e-9)
    f2, r2 = deviation_forces(e.copy(), goals.copy())
    assert np.array_equal(fg, f2) and np.array_equal(rg, r2)


def test_nested_ellipses_are_pushed_apart_along_the_centre_line():
    """One circle inside the other without crossing: apart along the centre line, with the
    smaller ellipse's smaller semi-axis as depth."""
    e = np.array([circle(0.0, 0.0, 3.0), circle(0.5, 0.5, 1.0)])
    fg, _ = deviation_forces(e, np.array([[5.0, 0.0], [-5.0, 0.0]]))
    d = np.array([1.0, 1.0]) / math.sqrt(2)
    np.testing.assert_allclose(fg, [-d, d], atol=1e-9)


def test_concentric_nested_ellipses_get_a_finite_deterministic_push():
    """Nested with the same centre: the symmetry break (right of the goal direction)."""
    e = np.array([circle(0.0, 0.0, 3.0), circle(0.0, 0.0, 1.0)])
    goals = np.array([[5.0, 0.0], [-5.0, 0.0]])
    fg, _ = deviation_forces(e, goals)
    assert np.all(np.isfinite(fg))
    np.testing.assert_allclose(fg, [[0.0, -1.0], [0.0, 1.0]], atol=1e-9)


def test_far_apart_groups_have_zero_deviation():
    """Groups that do not touch: exactly zero."""
    e = np.array([circle(-5.0, 0.0, 1.5), circle(5.0, 0.0, 1.5), circle(0.0, 8.0, 2.0)])
    fg, rg = deviation_forces(e, np.zeros((3, 2)))
    assert np.array_equal(fg, np.zeros((3, 2))) and np.array_equal(rg, np.zeros((3, 2)))
    fg1, rg1 = deviation_forces(e[:1], np.zeros((1, 2)))
    assert fg1.shape == (1, 2) and not fg1.any() and not rg1.any()


def test_deviation_sums_over_neighbouring_groups():
    """sum_n F_g(m, n): a group between two others gets both pair forces."""
    e = np.array([circle(0.0, 0.0, 1.5), circle(2.0, 0.0, 1.5), circle(-2.0, 0.0, 1.5)])
    goals = np.array([[0.0, 10.0], [2.0, 10.0], [-2.0, 10.0]])
    fg, _ = deviation_forces(e, goals)
    pair01, _ = deviation_forces(e[:2], goals[:2])
    pair02, _ = deviation_forces(e[[0, 2]], goals[[0, 2]])
    np.testing.assert_allclose(fg[0], pair01[0] + pair02[0], atol=1e-12)
    np.testing.assert_allclose(fg[0], 0.0, atol=1e-9)  # symmetric: the two cancel
    np.testing.assert_allclose(fg[1], pair01[1], atol=1e-12)


# ----------------------------------------------------------------- group control (eq. 7)
def test_group_control_terms_by_hand():
    """u = k3 (F_g + R_g) - k4 gdot + k_goal sat(goal - mu)."""
    gains = GroupGains(k3=2.0, k4=0.5, k_goal=1.5, goal_saturation=1.0, r_goal=0.0)
    vel = np.array([[0.2, 0.0], [-0.1, 0.3]])
    goals = np.array([[21.0, 0.0], [-1.0, 0.0]])  # group 1 is 2 m from its goal
    u = group_control(HEADON, vel, goals, gains)
    fg, rg = deviation_forces(HEADON, goals)
    np.testing.assert_allclose(u[0], 2.0 * (fg[0] + rg[0]) - 0.5 * vel[0] + [1.5, 0.0])
    np.testing.assert_allclose(u[1], 2.0 * (fg[1] + rg[1]) - 0.5 * vel[1] + [-1.5, 0.0])


def test_rotational_force_vanishes_within_r_goal():
    """Within r_goal of the goal R_g is dropped, F_g kept; outside it R_g acts."""
    vel = np.zeros((2, 2))
    near = group_control(HEADON, vel, HEADON_GOALS, GroupGains(k3=1.0, r_goal=5.0))
    far = group_control(HEADON, vel, HEADON_GOALS, GroupGains(k3=1.0, r_goal=0.0))
    _, rg = deviation_forces(HEADON, HEADON_GOALS)
    np.testing.assert_allclose(far - near, rg, atol=1e-12)
    assert np.abs(rg).max() > 0.1
    np.testing.assert_allclose(near[:, 1], 0.0, atol=1e-9)  # no lateral push near the goal


def test_avoidance_false_gives_goal_attraction_and_damping_only():
    """avoidance=False: u = k_goal sat(goal - mu) - k4 gdot even while overlapping."""
    gains = GroupGains(k3=5.0, k4=0.7, k_goal=2.0, goal_saturation=0.5, avoidance=False)
    vel = np.array([[0.3, 0.1], [0.0, -0.4]])
    goals = np.array([[-1.0, 10.0], [1.0, 0.2]])  # 10 m and 0.2 m straight up
    u = group_control(HEADON, vel, goals, gains)
    np.testing.assert_allclose(u[0], 2.0 * 0.5 * np.array([0.0, 1.0]) - 0.7 * vel[0],
                               atol=1e-12)
    np.testing.assert_allclose(u[1], 2.0 * np.array([0.0, 0.2]) - 0.7 * vel[1], atol=1e-12)


def _run_groups(gains, steps=1000):
    e = np.array([circle(-10.0, 0.0, 1.5), circle(10.0, 0.0, 1.5)])
    vel = np.zeros((2, 2))
    goals = np.array([[10.0, 0.0], [-10.0, 0.0]])
    trace = []
    for _ in range(steps):
        u = group_control(e, vel, goals, gains)
        e, vel = integrate_groups(e, vel, u, 0.9, 0.05)
        trace.append(e.copy())
    return np.array(trace), goals


def test_headon_groups_pass_each_other_and_reach_their_goals():
    """eq. (7) from (-10, 0) and (10, 0) with swapped goals: each swerves to its own right
    (group 0, heading +x, goes to -y; group 1 to +y), the centres stay apart, and both
    end at their goals without overlap within 1000 steps (50 s)."""
    trace, goals = _run_groups(GroupGains(k3=1.0, r_goal=3.0))
    centre_gap = np.linalg.norm(trace[:, 0, :2] - trace[:, 1, :2], axis=1)
    assert centre_gap.min() > 0.5
    assert trace[:, 0, 1].min() < -0.5 and trace[:, 1, 1].max() > 0.5
    assert trace[:, 0, 1].max() < 0.2 and trace[:, 1, 1].min() > -0.2
    np.testing.assert_allclose(trace[-1, :, :2], goals, atol=0.1)
    assert float(geometry.overlap_area_batched(trace[-1, :1], trace[-1, 1:])[0]) == 0.0
    # shape and orientation are untouched by the group dynamics
    np.testing.assert_array_equal(trace[-1, :, 2:], [[0, 1.5, 1.5], [0, 1.5, 1.5]])


def test_headon_groups_without_avoidance_go_through_each_other():
    """The contrast: straight groups meet centre to centre."""
    trace, _ = _run_groups(GroupGains(avoidance=False))
    centre_gap = np.linalg.norm(trace[:, 0, :2] - trace[:, 1, :2], axis=1)
    assert centre_gap.min() < 0.1
    assert np.abs(trace[:, :, 1]).max() == 0.0


# ------------------------------------------------------------------- integrate groups
def test_integrate_groups_caps_speed_and_moves_by_v_dt():
    """|gdot| <= max_speed after any acceleration; mu advances by the new gdot * dt."""
    e = np.array([[0.0, 0.0, 0.4, 2.0, 1.0], [5.0, 5.0, -1.0, 1.0, 1.0],
                  [1.0, -1.0, 0.0, 1.0, 3.0]])
    vel = np.array([[0.5, 0.0], [0.0, 0.0], [0.1, 0.1]])
    acc = np.array([[300.0, 400.0], [0.0, 0.0], [1.0, -1.0]])
    new, v = integrate_groups(e, vel, acc, max_speed=0.9, dt=0.1)
    assert np.all(np.linalg.norm(v, axis=1) <= 0.9 + 1e-12)
    assert np.linalg.norm(v[0]) == pytest.approx(0.9)
    np.testing.assert_allclose(v[1:], [[0.0, 0.0], [0.2, 0.0]], atol=1e-12)
    np.testing.assert_allclose(new[:, :2], e[:, :2] + v * 0.1, atol=1e-12)
    np.testing.assert_array_equal(new[:, 2:], e[:, 2:])
    assert not np.shares_memory(new, e)


def test_integrate_groups_caps_acceleration():
    """The acceleration's norm is capped at max_accel before integration."""
    e = np.array([circle(0.0, 0.0, 1.0)])
    _, v = integrate_groups(e, np.zeros((1, 2)), np.array([[30.0, 40.0]]), max_speed=100.0,
                            dt=0.1, max_accel=2.0)
    np.testing.assert_allclose(v, [[0.12, 0.16]], rtol=1e-12)


# ------------------------------------------------------------------------ gain handling
@pytest.mark.parametrize("gains", [HierarchicalGains(), GroupGains(), FlatGains(),
                                   RepulsionGains()])
def test_replace_gains_names_unknown_field(gains):
    """An unknown field is a ValueError naming it (and listing valid ones)."""
    with pytest.raises(ValueError, match="no_such_gain"):
        replace_gains(gains, no_such_gain=1.0)
    with pytest.raises(ValueError, match="no_such_gain"):
        resolve_gains(gains, {"no_such_gain": 1.0})


def test_resolve_gains_none_instance_and_dict():
    """None keeps the default, an instance replaces it, a dict changes only its fields."""
    default = HierarchicalGains(k1=7.0)
    assert resolve_gains(default, None) is default
    other = HierarchicalGains(k1=3.0)
    assert resolve_gains(default, other) is other
    changed = resolve_gains(default, {"k2": 0.5})
    assert changed.k2 == 0.5 and changed.k1 == 7.0 and changed.repulsion == default.repulsion


@pytest.mark.parametrize("value", [3.0, "k1=2", [("k1", 2.0)], FlatGains()])
def test_resolve_gains_wrong_type_is_type_error(value):
    """Neither None, nor an instance of the default's class, nor a dict: TypeError naming
    the parameter."""
    with pytest.raises(TypeError, match="hierarchical"):
        resolve_gains(HierarchicalGains(), value, "hierarchical")


@pytest.mark.parametrize("field,value", [("k1", -1.0), ("k1", 0.0), ("k1", math.nan),
                                         ("wall_ratio", math.inf), ("gamma", 0.0)])
def test_invalid_gain_values_are_value_errors_naming_the_field(field, value):
    """Non-positive or non-finite gains are rejected, naming the field."""
    with pytest.raises(ValueError, match=field):
        resolve_gains(HierarchicalGains(), {field: value})


@pytest.mark.parametrize("cls,field,value", [
    (HierarchicalGains, "k1", "12"), (HierarchicalGains, "k2", None),
    (HierarchicalGains, "k1", True), (HierarchicalGains, "relative_damping", "no"),
    (HierarchicalGains, "relative_damping", 1), (GroupGains, "avoidance", "yes"),
    (GroupGains, "confine", 1),
    (GroupGains, "k3", [2.0]), (RepulsionGains, "cap", "16"), (FlatGains, "k_goal", "4"),
])
def test_gains_of_the_wrong_type_are_type_errors_naming_the_field(cls, field, value):
    """A string, a list, None or a bool where a number belongs (or a non-bool flag) is a
    TypeError that names the field, not a numpy error or a silently truthy flag."""
    with pytest.raises(TypeError, match=field):
        cls(**{field: value})


def test_numpy_scalars_and_ints_are_accepted_as_gains():
    assert HierarchicalGains(k1=np.float64(12.0), k2=2).k1 == 12.0
    assert GroupGains(k3=np.int64(2), avoidance=np.bool_(False)).k3 == 2


def test_zero_is_allowed_where_documented():
    """k2, k3, k4, r_goal and k_r may be 0 (switching a term off)."""
    assert HierarchicalGains(k2=0.0).k2 == 0.0
    assert GroupGains(k3=0.0, k4=0.0, r_goal=0.0).k3 == 0.0
    assert RepulsionGains(k_r=0.0).k_r == 0.0
    with pytest.raises(ValueError, match="speed_ratio"):
        GroupGains(speed_ratio=0.0)


def test_nested_repulsion_dict_changes_only_its_fields():
    """A dict for the nested repulsion gains changes those fields and keeps the rest."""
    default = FlatGains(repulsion=RepulsionGains(k_r=0.3, delta=0.9, cap=5.0))
    gains = resolve_gains(default, {"repulsion": {"k_r": 1.0}})
    assert gains.repulsion == RepulsionGains(k_r=1.0, delta=0.9, cap=5.0)
    assert gains.k_goal == default.k_goal
    with pytest.raises(ValueError, match="no_such_gain"):
        resolve_gains(default, {"repulsion": {"no_such_gain": 1.0}})
    with pytest.raises(ValueError, match="delta"):
        resolve_gains(default, {"repulsion": {"delta": -1.0}})


@pytest.mark.parametrize("cls", [HierarchicalGains, FlatGains])
@pytest.mark.parametrize("value", [{"k_r": 1.0}, 0.5, None])
def test_repulsion_of_the_wrong_type_is_type_error(cls, value):
    """Constructing gains with a non-RepulsionGains repulsion is a TypeError naming it."""
    with pytest.raises(TypeError, match="repulsion"):
        cls(repulsion=value)
