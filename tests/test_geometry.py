"""Specifications of swarm_envs.geometry against independent references.

The references here avoid the module's own formulas: rotations are explicit matrices,
border distances come from bisection, gradients from central differences, intersections
from a densely sampled border, areas from shapely polygons.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from swarm_envs import geometry
from swarm_envs.geometry import Ellipse, Intersection, intersect, intersect_batched

# ---------------------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------------------


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _local(points: np.ndarray, e: np.ndarray) -> np.ndarray:
    return (points - e[:2]) @ _rot(e[2])  # rows of R^T (q - mu)


def _implicit(points: np.ndarray, e: np.ndarray) -> np.ndarray:
    """b's implicit function c(q) = (x/s)^2 + (y/t)^2 - 1 in its local frame."""
    q = _local(points, e)
    return (q[:, 0] / e[3]) ** 2 + (q[:, 1] / e[4]) ** 2 - 1.0


def _phi_bisection(points: np.ndarray, e: np.ndarray) -> np.ndarray:
    """phi = |q| - |border point on the ray through q|, the border found by bisection."""
    q = _local(points, e)
    r = np.linalg.norm(q, axis=1)
    d = q / r[:, None]
    lo, hi = np.zeros(len(q)), np.full(len(q), 2.0 * max(e[3], e[4]))
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        out = (mid * d[:, 0] / e[3]) ** 2 + (mid * d[:, 1] / e[4]) ** 2 > 1.0
        hi, lo = np.where(out, mid, hi), np.where(out, lo, mid)
    return r - 0.5 * (lo + hi)


def _border(e: np.ndarray, tau: np.ndarray) -> np.ndarray:
    local = np.stack([e[3] * np.cos(tau), e[4] * np.sin(tau)], axis=1)
    return local @ _rot(e[2]).T + e[:2]


def _reference_crossings(a: np.ndarray, b: np.ndarray, n: int = 20_000):
    """Crossings of b's border along a densely sampled border of a.

    Returns the crossing points, or None when the pair is near-tangent (an extremum of
    b's implicit function along a's border lies close to zero), where counting sign
    changes of samples is ambiguous.
    """
    tau = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    h = _implicit(_border(a, tau), b)
    prev, nxt = np.roll(h, 1), np.roll(h, -1)
    extremum = ((h - prev) * (nxt - h)) <= 0
    if np.any(extremum & (np.abs(h) < 2e-3)):
        return None
    k = np.flatnonzero(np.sign(h) != np.sign(nxt))
    frac = h[k] / (h[k] - nxt[k])
    return _border(a, tau[k] + frac * (2 * np.pi / n))


def _polygon(e: np.ndarray, n: int = 2000) -> shapely.Polygon:
    return shapely.Polygon(_border(e, np.linspace(0.0, 2 * np.pi, n, endpoint=False)))


def _random_ellipses(rng: np.random.Generator, n: int, spread: float = 1.5) -> np.ndarray:
    return np.column_stack(
        [
            rng.uniform(-spread, spread, (n, 2)),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.3, 2.5, (n, 2)),
        ]
    )


ROTATED = np.array([0.7, -1.2, 0.6, 2.0, 0.8])

# ---------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------


def test_frames_round_trip_and_rotation_matrix():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-np.pi, np.pi, 50)
    v = rng.normal(size=(50, 2))
    rot = geometry.rotation_matrix(theta)
    assert rot.shape == (50, 2, 2)
    np.testing.assert_allclose(rot[7], _rot(theta[7]))
    world = geometry.to_world_vectors(v, theta)
    np.testing.assert_allclose(world, np.einsum("nij,nj->ni", rot, v))
    center = rng.normal(size=(50, 2))
    np.testing.assert_allclose(geometry.to_local(world + center, center, theta), v, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Radial distance
# ---------------------------------------------------------------------------------------


def test_radial_distance_sign_and_border():
    e = Ellipse(*ROTATED)
    border = e.boundary(500)
    np.testing.assert_allclose(e.radial_distance(border), 0.0, atol=1e-12)
    phi = e.radial_distance(np.array([e.center, e.center + [0.1, 0.05], [20.0, 20.0]]))
    assert phi[0] == pytest.approx(-0.8)  # documented value at the centre: -min(s, t)
    assert phi[1] < 0 < phi[2]
    outward = e.center + 1.01 * (border - e.center)
    inward = e.center + 0.99 * (border - e.center)
    assert (e.radial_distance(outward) > 0).all() and (e.radial_distance(inward) < 0).all()
    assert (e.contains(inward)).all() and not e.contains(outward).any()


def test_radial_distance_matches_bisection_reference():
    rng = np.random.default_rng(1)
    for e in _random_ellipses(rng, 5):
        pts = e[:2] + rng.uniform(-6, 6, (400, 2))
        np.testing.assert_allclose(
            geometry.radial_distance(pts, e), _phi_bisection(pts, e), atol=1e-10
        )


def test_radial_distance_of_circle_is_r_minus_radius():
    pts = np.random.default_rng(2).uniform(-5, 5, (300, 2))
    circle = np.array([1.0, -2.0, 0.4, 1.5, 1.5])
    expected = np.linalg.norm(pts - circle[:2], axis=1) - 1.5
    np.testing.assert_allclose(geometry.radial_distance(pts, circle), expected, atol=1e-12)


def test_world_functions_broadcast_robots_against_groups():
    rng = np.random.default_rng(3)
    ellipses = _random_ellipses(rng, 4)
    pts = rng.uniform(-3, 3, (30, 2))
    phi = geometry.radial_distance(pts[:, None, :], ellipses[None, :, :])
    grad = geometry.radial_distance_gradient(pts[:, None, :], ellipses[None, :, :])
    pot = geometry.potential_gradient(pts[:, None, :], ellipses[None, :, :], np.full(4, 0.5))
    assert phi.shape == (30, 4) and grad.shape == pot.shape == (30, 4, 2)
    for j, e in enumerate(ellipses):
        np.testing.assert_allclose(phi[:, j], Ellipse(*e).radial_distance(pts))
        np.testing.assert_allclose(grad[:, j], Ellipse(*e).radial_distance_gradient(pts))
        np.testing.assert_allclose(pot[:, j], Ellipse(*e).potential_gradient(pts, 0.5))
    # one ellipse per point
    per_point = geometry.radial_distance(pts[:4], ellipses)
    np.testing.assert_allclose(per_point, phi[np.arange(4), np.arange(4)])


# ---------------------------------------------------------------------------------------
# Gradients (eq. (2) and phi) against central differences
# ---------------------------------------------------------------------------------------


def _central_difference(fun, pts: np.ndarray, h: float = 1e-6) -> np.ndarray:
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    return np.stack(
        [(fun(pts + ex) - fun(pts - ex)) / (2 * h), (fun(pts + ey) - fun(pts - ey)) / (2 * h)],
        axis=1,
    )


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_gradients_match_central_differences(seed):
    rng = np.random.default_rng(seed)
    e = Ellipse(*_random_ellipses(rng, 1)[0])
    pts = e.center + rng.uniform(-3, 3, (2000, 2)) * max(e.s, e.t)
    pts = pts[np.linalg.norm(pts - e.center, axis=1) > 0.05 * min(e.s, e.t)]
    np.testing.assert_allclose(
        e.radial_distance_gradient(pts), _central_difference(e.radial_distance, pts),
        rtol=1e-5, atol=1e-6,
    )
    gamma = 1.3
    np.testing.assert_allclose(
        e.potential_gradient(pts, gamma),
        _central_difference(lambda p: e.potential(p, gamma), pts),
        rtol=1e-5, atol=1e-7,
    )


def test_gradient_is_zero_at_centre_and_radial_part_is_one():
    e = Ellipse(*ROTATED)
    assert np.all(e.radial_distance_gradient(e.center[None]) == 0.0)
    assert np.all(e.potential_gradient(e.center[None], 1.0) == 0.0)
    pts = e.center + np.random.default_rng(7).normal(size=(100, 2))
    radial = (pts - e.center) / np.linalg.norm(pts - e.center, axis=1, keepdims=True)
    along = np.sum(e.radial_distance_gradient(pts) * radial, axis=1)
    np.testing.assert_allclose(along, 1.0, rtol=1e-9)  # phi is linear along rays


def test_potential_is_the_paper_fig1_bowl():
    e = Ellipse(0.0, 0.0, 0.0, 5.0, 8.0)
    np.testing.assert_allclose(e.potential(e.boundary(200), 1.0), 1.0, atol=1e-12)
    grid = np.stack(np.meshgrid(np.linspace(-15, 15, 121), np.linspace(-15, 15, 121)), -1)
    assert e.potential(grid.reshape(-1, 2), 1.0).max() <= 1.0
    centre, far = e.potential(np.array([[0.0, 0.0], [40.0, 40.0]]), 1.0)
    assert centre < 1.0 and far < 1e-12
    # along every ray: rising up to the rim, falling beyond it
    for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        d = np.array([math.cos(ang), math.sin(ang)])
        rim = 1.0 / math.hypot(d[0] / 5.0, d[1] / 8.0)
        lam = np.linspace(1e-3, 2.5 * rim, 400)  # the centre itself is a cone point
        f = e.potential(lam[:, None] * d, 1.0)
        k = np.searchsorted(lam, rim)
        assert np.all(np.diff(f[:k]) >= 0) and np.all(np.diff(f[k:]) <= 0)


# ---------------------------------------------------------------------------------------
# Ellipse dataclass
# ---------------------------------------------------------------------------------------


def test_ellipse_basics():
    e = Ellipse(1, 2, 0.5, 3, 1)
    assert isinstance(e.x, float) and e.s == 3.0
    np.testing.assert_array_equal(e.center, [1.0, 2.0])
    assert e.area == pytest.approx(3 * math.pi)
    assert e.bounding_radius == 3.0
    assert Ellipse.from_array(e.as_array()) == e
    moved = e.translated(1.0, -1.0)
    assert (moved.x, moved.y, moved.theta, moved.s, moved.t) == (2.0, 1.0, 0.5, 3.0, 1.0)
    np.testing.assert_allclose(e.to_local(e.center + _rot(0.5) @ [1.0, 0.0]), [1.0, 0.0])
    with pytest.raises(AttributeError):
        e.x = 3.0  # frozen


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"x": math.nan}, "x"),
        ({"y": math.inf}, "y"),
        ({"theta": -math.inf}, "theta"),
        ({"s": 0.0}, "s"),
        ({"t": -1.0}, "t"),
        ({"s": "wide"}, "s"),
    ],
)
def test_ellipse_validation_names_the_field(kwargs, field):
    args = {"x": 0.0, "y": 0.0, "theta": 0.0, "s": 1.0, "t": 1.0, **kwargs}
    with pytest.raises(ValueError, match=rf"^{field} "):
        Ellipse(**args)


def test_from_array_rejects_wrong_shape():
    with pytest.raises(ValueError, match="shape"):
        Ellipse.from_array([0.0, 0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------
# Abstraction from points (Belta-Kumar)
# ---------------------------------------------------------------------------------------


def test_coverage_constant():
    assert geometry.coverage_constant(0.99) == pytest.approx(9.21, abs=5e-3)
    assert geometry.coverage_constant(1 - math.exp(-0.5)) == pytest.approx(1.0)


def _gaussian(n: int, theta: float, sx: float, sy: float, seed: int) -> np.ndarray:
    z = np.random.default_rng(seed).normal(size=(n, 2)) * [sx, sy]
    return z @ _rot(theta).T + [3.0, -1.0]


def _axis_angle_error(a: float, b: float) -> float:
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def test_from_points_matches_sample_spread():
    theta0 = 0.4
    pts = _gaussian(40_000, theta0, 3.0, 1.0, seed=8)
    # inside the true 0.9 * 9.21 Mahalanobis contour, so that no enlargement is needed
    maha = np.sum((_local(pts, np.array([3.0, -1.0, theta0])) / [3.0, 1.0]) ** 2, axis=1)
    pts = pts[maha < 0.9 * 9.21]
    e = Ellipse.from_points(pts)
    along = _local(pts, np.array([*pts.mean(axis=0), theta0]))
    std_major, std_minor = along.std(axis=0)
    assert e.s == pytest.approx(std_major * math.sqrt(9.2103), rel=0.02)
    assert e.t == pytest.approx(std_minor * math.sqrt(9.2103), rel=0.02)
    assert _axis_angle_error(e.theta, theta0) < 0.01
    assert -math.pi / 2 < e.theta <= math.pi / 2
    np.testing.assert_allclose(e.center, pts.mean(axis=0))


@pytest.mark.parametrize("margin", [0.0, 0.3])
def test_from_points_contains_every_point_with_margin(margin):
    pts = _gaussian(5000, -1.3, 2.0, 0.7, seed=9)  # untruncated: outliers force enlargement
    e = Ellipse.from_points(pts, margin=margin)
    assert np.all(e.radial_distance(pts) < -margin)
    assert e.s >= e.t
    assert e.s >= 2.0 * math.sqrt(9.21) * 0.95


@pytest.mark.parametrize(
    "pts",
    [
        np.array([[1.0, 2.0]]),
        np.array([[0.0, 0.0], [1.0, 1.0]]),
        np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0], [-3.0, -6.0]]),
        np.full((5, 2), 7.0),
    ],
    ids=["one", "two", "collinear", "coincident"],
)
@pytest.mark.parametrize("margin", [0.0, 0.25])
def test_from_points_degenerate_inputs(pts, margin):
    e = Ellipse.from_points(pts, margin=margin)
    assert e.s > 0 and e.t > 0 and min(e.s, e.t) >= max(margin, 1e-3)
    assert np.all(e.radial_distance(pts) < -margin)
    assert np.all(e.contains(pts))


def test_from_points_collinear_orientation_and_min_semi_axis():
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    e = Ellipse.from_points(pts, min_semi_axis=0.05)
    assert _axis_angle_error(e.theta, math.pi / 4) < 1e-9
    assert e.t == pytest.approx(0.05, rel=1e-6)


def test_exact_margin_counts_as_inside():
    # one point at the centre of a min-size circle is inside by exactly the margin
    e = Ellipse.from_points([[0.0, 0.0]], margin=0.5)
    assert e.s == pytest.approx(0.5, rel=1e-8) and e.t == pytest.approx(0.5, rel=1e-8)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"points": np.zeros((0, 2))}, "points"),
        ({"points": np.zeros(2)}, "points"),
        ({"points": np.zeros((3, 3))}, "points"),
        ({"points": [[0.0, math.nan]]}, "points"),
        ({"coverage": 0.0}, "coverage"),
        ({"coverage": 1.0}, "coverage"),
        ({"coverage": math.nan}, "coverage"),
        ({"margin": -0.1}, "margin"),
        ({"margin": math.inf}, "margin"),
        ({"min_semi_axis": 0.0}, "min_semi_axis"),
    ],
)
def test_from_points_bad_arguments(kwargs, name):
    args = {"points": np.zeros((3, 2)), **kwargs}
    with pytest.raises(ValueError, match=name):
        Ellipse.from_points(**args)


def test_abstraction_from_points_per_group():
    rng = np.random.default_rng(10)
    pts = rng.normal(size=(60, 2)) + np.repeat([[0, 0], [10, 0], [0, 10]], 20, axis=0)
    labels = np.repeat([2, 0, 1], 20)
    out = geometry.abstraction_from_points(pts, labels, 3, margin=0.2)
    assert out.shape == (3, 5)
    for j in range(3):
        expected = Ellipse.from_points(pts[labels == j], margin=0.2).as_array()
        np.testing.assert_allclose(out[j], expected)
    with pytest.raises(ValueError, match="labels"):
        geometry.abstraction_from_points(pts, labels, 4)  # group 3 is empty
    with pytest.raises(ValueError, match="labels"):
        geometry.abstraction_from_points(pts, labels[:-1], 3)
    with pytest.raises(ValueError, match="n_groups"):
        geometry.abstraction_from_points(pts, labels, 0)


# ---------------------------------------------------------------------------------------
# Intersection of borders
# ---------------------------------------------------------------------------------------


def _assert_same_points(got: np.ndarray, expected: np.ndarray, atol: float):
    assert len(got) == len(expected), (got, expected)
    if len(expected):
        dist = np.linalg.norm(got[:, None, :] - expected[None, :, :], axis=-1)
        assert dist.min(axis=1).max() < atol and dist.min(axis=0).max() < atol, (got, expected)


def test_intersect_matches_dense_sampling_reference():
    rng = np.random.default_rng(11)
    pairs = _random_ellipses(rng, 700), _random_ellipses(rng, 700)
    points, valid, coincident = intersect_batched(*pairs)  # the numpy batch
    assert not coincident.any()
    checked, counts = 0, set()
    for a, b, pts, ok in zip(*pairs, points, valid, strict=True):
        expected = _reference_crossings(a, b)
        if expected is None:
            continue
        checked += 1
        counts.add(len(expected))
        one = intersect(Ellipse(*a), Ellipse(*b)).points  # the one-pair float path
        for got in (pts[ok], one):
            _assert_same_points(got, expected, atol=1e-5)
            # found points lie on both borders
            assert np.abs(_implicit(got, a)).max(initial=0) < 1e-9
            assert np.abs(_implicit(got, b)).max(initial=0) < 1e-9
    assert checked >= 500
    assert counts == {0, 2, 4}


def test_intersect_counts_match_shapely_rings():
    rng = np.random.default_rng(12)
    for a, b in zip(_random_ellipses(rng, 60), _random_ellipses(rng, 60), strict=True):
        if _reference_crossings(a, b) is None:
            continue
        ring_a, ring_b = _polygon(a, 4000).exterior, _polygon(b, 4000).exterior
        expected = shapely.get_coordinates(ring_a.intersection(ring_b))
        got = intersect(Ellipse(*a), Ellipse(*b)).points
        _assert_same_points(got, expected, atol=1e-4)


def test_tangent_circles_give_one_point():
    r = intersect(Ellipse(0, 0, 0, 1, 1), Ellipse(2, 0, 0, 1, 1))
    assert not r.coincident and r.count == 1
    np.testing.assert_allclose(r.points, [[1.0, 0.0]], atol=1e-9)
    # rotated and shifted: external tangency along an arbitrary direction
    d = np.array([math.cos(0.9), math.sin(0.9)])
    r = intersect(Ellipse(1, 1, 0.3, 0.5, 0.5), Ellipse(*(np.array([1, 1]) + 1.5 * d), 2.0, 1, 1))
    assert r.count == 1
    np.testing.assert_allclose(r.points[0], np.array([1, 1]) + 0.5 * d, atol=1e-8)


@pytest.mark.parametrize(
    "circle, touch",
    [((0.0, 0.5, 0.5), (0.0, 1.0)), ((1.75, 0.0, 0.25), (2.0, 0.0))],
    ids=["minor-axis end", "major-axis end"],
)
def test_internal_tangency_at_axis_end_gives_one_point(circle, touch):
    cx, cy, r = circle
    big, small = Ellipse(0, 0, 0, 2, 1), Ellipse(cx, cy, 0, r, r)
    for a, b in ((big, small), (small, big)):
        result = intersect(a, b)
        assert result.count == 1
        np.testing.assert_allclose(result.points[0], touch, atol=1e-8)


@pytest.mark.parametrize(
    "other",
    [
        Ellipse(0.5, -1.0, 0.4, 2.0, 1.0),
        Ellipse(0.5, -1.0, 0.4 + math.pi / 2, 1.0, 2.0),
        Ellipse(0.5, -1.0, 0.4 + math.pi, 2.0, 1.0),
        Ellipse(0.5, -1.0, 0.4 - math.pi / 2, 1.0, 2.0),
    ],
    ids=["same", "swapped", "theta+pi", "swapped-minus"],
)
def test_coincident_borders(other):
    r = intersect(Ellipse(0.5, -1.0, 0.4, 2.0, 1.0), other)
    assert r.coincident and r.points.shape == (0, 2) and r.z == math.inf
    assert intersect(Ellipse(0, 0, 0.0, 1.3, 1.3), Ellipse(0, 0, 2.0, 1.3, 1.3)).coincident


def test_concentric_crossing_gives_four_symmetric_points():
    # x^2/4 + y^2 = 1 and x^2 + y^2/4 = 1 meet where x^2 = y^2 = 4/5
    r = intersect(Ellipse(0, 0, 0, 2, 1), Ellipse(0, 0, 0, 1, 2))
    v = math.sqrt(4 / 5)
    expected = np.array([[v, v], [-v, v], [-v, -v], [v, -v]])
    _assert_same_points(r.points, expected, atol=1e-12)
    assert r.z == 4


def test_disjoint_and_nested_give_no_points():
    assert intersect(Ellipse(0, 0, 0, 1, 2), Ellipse(5, 0, 0.3, 1, 2)).count == 0
    assert intersect(Ellipse(0, 0, 0, 1, 2), Ellipse(2.5, 0, 0.3, 1, 2)).count == 0
    nested = intersect(Ellipse(0, 0, 0.2, 3, 2), Ellipse(0.3, 0.1, 1.0, 1, 0.5))
    assert nested.count == 0 and not nested.coincident
    assert intersect(Ellipse(0, 0, 0, 1, 1), Ellipse(0, 0, 0, 2, 2)).count == 0


@pytest.mark.parametrize("r1, r2, d", [(1.0, 1.0, 1.0), (2.0, 1.0, 2.5), (1.0, 3.0, 2.5)])
def test_two_circles_match_closed_form(r1, r2, d):
    # rotate the configuration so that the line of centres is not an axis
    ang, c0 = 0.7, np.array([-1.0, 2.0])
    u, n = np.array([math.cos(ang), math.sin(ang)]), np.array([-math.sin(ang), math.cos(ang)])
    x = (d * d + r1 * r1 - r2 * r2) / (2 * d)
    y = math.sqrt(r1 * r1 - x * x)
    expected = np.array([c0 + x * u + y * n, c0 + x * u - y * n])
    r = intersect(Ellipse(*c0, 0.3, r1, r1), Ellipse(*(c0 + d * u), -1.1, r2, r2))
    _assert_same_points(r.points, expected, atol=1e-10)


def test_batched_equals_scalar_and_broadcasts():
    rng = np.random.default_rng(13)
    a, b = _random_ellipses(rng, 200), _random_ellipses(rng, 200)
    points, valid, coincident = intersect_batched(a, b)
    assert points.shape == (200, 4, 2) and valid.shape == (200, 4) and coincident.shape == (200,)
    assert np.all(points[~valid] == 0.0)
    for i in range(200):
        r = intersect(Ellipse(*a[i]), Ellipse(*b[i]))
        assert isinstance(r, Intersection) and r.coincident == coincident[i]
        # one pair takes the float path, 200 the numpy batch: the same to rounding
        assert r.count == valid[i].sum()
        np.testing.assert_allclose(r.points, points[i][valid[i]], rtol=0, atol=1e-12)
        assert np.all(valid[i][: r.count]) and not np.any(valid[i][r.count:])
    groups = a[:6]
    p2, v2, c2 = intersect_batched(groups[:, None, :], groups[None, :, :])
    assert p2.shape == (6, 6, 4, 2) and c2.shape == (6, 6)
    assert np.all(np.diag(c2)) and not c2[~np.eye(6, dtype=bool)].any()
    p1, v1, _ = intersect_batched(groups[1], groups[4])
    np.testing.assert_allclose(p1, p2[1, 4], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(v1, v2[1, 4])


def test_bounding_circles_overlap():
    a = np.array([[0, 0, 0, 1, 2], [0, 0, 0, 1, 2]], dtype=float)
    b = np.array([[3.0, 0, 1.0, 1, 0.5], [3.01, 0, 1.0, 1, 0.5]])
    np.testing.assert_array_equal(geometry.bounding_circles_overlap(a, b), [True, False])


# ---------------------------------------------------------------------------------------
# Overlap area
# ---------------------------------------------------------------------------------------


def test_overlap_area_matches_shapely():
    rng = np.random.default_rng(14)
    a, b = _random_ellipses(rng, 150), _random_ellipses(rng, 150)
    area = geometry.overlap_area_batched(a, b)
    substantial = 0
    for i in range(150):
        expected = _polygon(a[i]).intersection(_polygon(b[i])).area
        smaller = math.pi * min(a[i, 3] * a[i, 4], b[i, 3] * b[i, 4])
        # the lattice's error is a fixed share of the sampled (smaller) ellipse's area
        assert abs(area[i] - expected) < 0.01 * smaller
        if expected > 0.25 * smaller:
            substantial += 1
            assert area[i] == pytest.approx(expected, rel=0.02)
    assert substantial > 50


def test_overlap_area_disjoint_and_nested():
    big, small = Ellipse(0, 0, 0.3, 3, 2), Ellipse(0.5, 0.2, 1.0, 1, 0.4)
    assert big.overlap_area(small) == pytest.approx(small.area, rel=1e-12)
    assert small.overlap_area(big) == pytest.approx(small.area, rel=1e-12)
    assert big.overlap_area(Ellipse(10, 0, 0, 1, 1)) == 0.0
    assert big.overlap_area(Ellipse(0, 6.5, 0, 1, 1)) == 0.0  # near but disjoint
    assert big.overlap_area(big) == pytest.approx(big.area, rel=1e-12)
    pair = np.stack([big.as_array(), small.as_array()])
    assert geometry.overlap_area_batched(pair[:, None], pair[None, :]).shape == (2, 2)


# ---------------------------------------------------------------------------------------
# Fast paths against the previous straightforward implementation
# ---------------------------------------------------------------------------------------
#
# ``intersect_batched`` builds its terms from one Gram matrix, evaluates g, g', g'' as one
# matrix product, stops Newton early and skips the merge when no two roots are close. The
# reference below is the implementation before those changes: every step spelled out,
# every Newton round taken, every candidate pair tested for merging.


def _previous_intersect(a: np.ndarray, b: np.ndarray, tol: float = 1e-9):
    def g_of(terms, tau):
        z1 = (terms[:, 1] - 1j * terms[:, 2])[:, None] * np.exp(1j * tau)
        z2 = (terms[:, 3] - 1j * terms[:, 4])[:, None] * np.exp(2j * tau)
        return (terms[:, 0, None] + z1.real + z2.real, -z1.imag - 2 * z2.imag,
                -z1.real - 4 * z2.real)

    d = a[:, :2] - b[:, :2]
    cb, sb = np.cos(b[:, 2]), np.sin(b[:, 2])
    cx, cy = (cb * d[:, 0] + sb * d[:, 1]) / b[:, 3], (cb * d[:, 1] - sb * d[:, 0]) / b[:, 4]
    cd, sd = np.cos(a[:, 2] - b[:, 2]), np.sin(a[:, 2] - b[:, 2])
    ux, uy = a[:, 3] * cd / b[:, 3], a[:, 3] * sd / b[:, 4]
    vx, vy = -a[:, 4] * sd / b[:, 3], a[:, 4] * cd / b[:, 4]
    uu, vv, uv, cc = ux * ux + uy * uy, vx * vx + vy * vy, ux * vx + uy * vy, cx * cx + cy * cy
    terms = np.stack([cc - 1 + 0.5 * (uu + vv), 2 * (cx * ux + cy * uy),
                      2 * (cx * vx + cy * vy), 0.5 * (uu - vv), uv], axis=-1)
    scale = 1 + cc + 0.5 * (uu + vv)
    coincident = np.abs(terms).max(axis=1) <= tol * scale
    c4, c3 = 0.5 * (terms[:, 3] - 1j * terms[:, 4]), 0.5 * (terms[:, 1] - 1j * terms[:, 2])
    big = np.maximum.reduce([np.abs(c4), np.abs(c3), np.abs(terms[:, 0])])
    quartic = np.abs(c4) > 1e-12 * big
    quadratic = ~quartic & (np.abs(c3) > 1e-12 * big)
    mono = np.zeros((len(a), 4), dtype=complex)
    lead = np.where(quartic, c4, np.where(quadratic, c3, 1.0))[:, None]
    mono[quartic] = np.stack([np.conj(c4), np.conj(c3), terms[:, 0], c3], -1)[quartic]
    mono[quadratic, 2:] = np.stack([np.conj(c3), terms[:, 0]], -1)[quadratic]
    companion = np.zeros((len(a), 4, 4), dtype=complex)
    companion[:, 1:, :-1] = np.eye(3)
    companion[:, :, -1] = -mono / lead
    roots = np.linalg.eigvals(companion)
    candidate = (np.abs(np.abs(roots) - 1) < 1e-3) & ~coincident[:, None]
    tau = np.angle(roots)
    noise = 16 * np.finfo(float).eps * scale[:, None]
    g, dg, d2g = g_of(terms, tau)
    for k in range(6):
        num, den = (g, dg) if k < 4 else (dg, d2g)
        ok = np.abs(den) > 1e-300
        step = np.clip(np.where(ok, num / np.where(ok, den, 1.0), 0.0), -0.5, 0.5)
        g2, dg2, d2g2 = g_of(terms, tau - step)
        better = np.abs(g2) < (np.abs(g) if k < 4 else np.maximum(np.abs(g), noise))
        tau = np.where(better, tau - step, tau)
        g, dg, d2g = np.where(better, g2, g), np.where(better, dg2, dg), np.where(better, d2g2, d2g)
    tau = np.mod(tau, 2 * np.pi)
    valid = candidate & (np.abs(g) <= tol * scale[:, None])
    w = np.exp(1j * tau)
    chord = np.abs(w[:, :, None] - w[:, None, :])
    mid = np.angle(w[:, :, None] + w[:, None, :]).reshape(len(a), 16)
    flat = (np.abs(g_of(terms, mid)[0]) <= tol * scale[:, None]).reshape(len(a), 4, 4)
    same = ((chord < 1e-6) | ((chord < 1e-2) & flat)) & valid[:, :, None] & valid[:, None, :]
    earlier = np.tril(np.ones((4, 4), dtype=bool), k=-1)
    keep = valid & ~(same & earlier).any(axis=-1)
    tau = np.where(keep, np.mod(np.angle(np.einsum("pji,pj->pi", same & ~earlier, w)),
                                2 * np.pi), tau)
    local = np.stack([a[:, 3, None] * np.cos(tau), a[:, 4, None] * np.sin(tau)], axis=-1)
    c, s = np.cos(a[:, 2, None]), np.sin(a[:, 2, None])
    pts = np.stack([c * local[..., 0] - s * local[..., 1],
                    s * local[..., 0] + c * local[..., 1]], axis=-1) + a[:, None, :2]
    return [p[k] for p, k in zip(pts, keep, strict=True)], coincident


def _edge_pairs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Tangent (external and internal, at axis ends), near-tangent, nested, coincident and
    disjoint pairs, shuffled."""
    big = np.array([[0.0, 0.0, 0.0, 2.0, 1.0]] * 8)
    small = np.array([
        [3.0, 0.0, 0.3, 1.0, 1.0],  # external tangency at the major-axis end
        [0.0, 0.5, 0.0, 0.5, 0.5],  # internal tangency at the minor-axis end
        [1.75, 0.0, 1.0, 0.25, 0.25],  # internal tangency at the major-axis end
        [3.0 - 1e-7, 0.0, 0.3, 1.0, 1.0],  # near-tangent crossing: two close points
        [0.1, 0.05, 0.4, 0.5, 0.3],  # nested
        [0.0, 0.0, np.pi, 2.0, 1.0],  # coincident
        [5.0, 0.0, 0.0, 1.0, 1.0],  # disjoint, bounding circles apart
        [0.0, 2.4, 0.0, 1.0, 1.0],  # disjoint within the bounding circles
    ])
    a = np.vstack([big, _random_ellipses(rng, 24)])
    b = np.vstack([small, _random_ellipses(rng, 24)])
    order = rng.permutation(len(a))
    return a[order], b[order]


def test_intersect_matches_previous_implementation():
    rng = np.random.default_rng(20)
    edge_a, edge_b = _edge_pairs(rng)
    a = np.vstack([_random_ellipses(rng, 3000), edge_a])
    b = np.vstack([_random_ellipses(rng, 3000), edge_b])
    points, valid, coincident = intersect_batched(a, b)
    expected, expected_coincident = _previous_intersect(a, b)
    np.testing.assert_array_equal(coincident, expected_coincident)
    for pts, ok, ref in zip(points, valid, expected, strict=True):
        # well-conditioned crossings agree to rounding; tangent points to about sqrt(eps)
        _assert_same_points(pts[ok], ref, atol=1e-7)


def test_batch_of_one_equals_batched_on_edge_cases():
    a, b = _edge_pairs(np.random.default_rng(21))
    points, valid, coincident = intersect_batched(a, b)
    for i in range(len(a)):
        # a batch of one is solved in floats, the 32 pairs in numpy: the same counts, the
        # same points to rounding (tangent points to the Newton polish's accuracy)
        p1, v1, c1 = intersect_batched(a[i:i + 1], b[i:i + 1])
        np.testing.assert_array_equal(v1[0], valid[i])
        np.testing.assert_allclose(p1[0], points[i], rtol=0, atol=1e-9)
        assert c1[0] == coincident[i]
    counts = dict(zip(map(tuple, np.round(b, 9)), valid.sum(axis=1), strict=True))
    assert counts[(3.0, 0.0, 0.3, 1.0, 1.0)] == 1
    assert counts[(0.0, 0.5, 0.0, 0.5, 0.5)] == 1
    assert counts[(1.75, 0.0, 1.0, 0.25, 0.25)] == 1
    assert counts[(3.0 - 1e-7, 0.0, 0.3, 1.0, 1.0)] == 2
    assert counts[(0.1, 0.05, 0.4, 0.5, 0.3)] == 0
    assert counts[(5.0, 0.0, 0.0, 1.0, 1.0)] == 0 and counts[(0.0, 2.4, 0.0, 1.0, 1.0)] == 0
    assert coincident.sum() == 1


def test_intersect_all_near_and_mixed_batches_agree():
    # the all-near path (what the controller passes) and the masked path give the same rows
    rng = np.random.default_rng(22)
    a, b = _random_ellipses(rng, 200), _random_ellipses(rng, 200)
    near = geometry.bounding_circles_overlap(a, b)
    assert 0 < near.sum() < 200
    p_all, v_all, c_all = intersect_batched(a, b)
    p_near, v_near, c_near = intersect_batched(a[near], b[near])
    np.testing.assert_array_equal(p_all[near], p_near)
    np.testing.assert_array_equal(v_all[near], v_near)
    np.testing.assert_array_equal(c_all[near], c_near)
    assert not v_all[~near].any() and np.all(p_all[~near] == 0.0)
    empty = intersect_batched(np.zeros((0, 5)), np.zeros((0, 5)))
    assert [x.shape for x in empty] == [(0, 4, 2), (0, 4), (0,)]


def test_two_circles_near_tangent_crossing():
    # chord between the two points below the merge test's 1e-2: kept apart, not merged
    r1, r2, d = 1.0, 1.0, 2.0 - 1e-5
    x = (d * d + r1 * r1 - r2 * r2) / (2 * d)
    y = math.sqrt(r1 * r1 - x * x)
    r = intersect(Ellipse(0.0, 0.0, 0.2, r1, r1), Ellipse(d, 0.0, -0.4, r2, r2))
    _assert_same_points(r.points, np.array([[x, y], [x, -y]]), atol=1e-9)
    # the same through an ellipse with a tangent-parallel circle of curvature
    r = intersect(Ellipse(0.0, 0.0, 0.0, 2.0, 1.0), Ellipse(3.0 - 1e-7, 0.0, 0.0, 1.0, 1.0))
    assert r.count == 2 and np.abs(r.points[:, 0] - 2.0).max() < 1e-6


def test_point_functions_with_points_at_centres():
    # a point exactly at its ellipse's centre takes the masked path: the other points must
    # get what they get without it
    rng = np.random.default_rng(23)
    ellipses = _random_ellipses(rng, 50)
    pts = ellipses[:, :2] + rng.normal(size=(50, 2))
    pts[[3, 17]] = ellipses[[3, 17], :2]
    others = np.setdiff1d(np.arange(50), [3, 17])
    phi = geometry.radial_distance(pts, ellipses)
    np.testing.assert_array_equal(phi[others],
                                  geometry.radial_distance(pts[others], ellipses[others]))
    centred = ellipses[[3, 17]]
    np.testing.assert_allclose(phi[[3, 17]], -np.minimum(centred[:, 3], centred[:, 4]))
    for fun in (geometry.radial_distance_gradient,
                lambda p, e: geometry.potential_gradient(p, e, 0.8)):
        grad = fun(pts, ellipses)
        assert np.all(grad[[3, 17]] == 0.0)
        np.testing.assert_array_equal(grad[others], fun(pts[others], ellipses[others]))
    # the local faces agree with the world faces
    q = geometry.to_local(pts, ellipses[:, :2], ellipses[:, 2])
    np.testing.assert_array_equal(geometry.radial_distance_local(q, ellipses[:, 3], ellipses[:, 4]),
                                  phi)
    np.testing.assert_allclose(
        geometry.to_world_vectors(
            geometry.radial_distance_gradient_local(q, ellipses[:, 3], ellipses[:, 4]),
            ellipses[:, 2]),
        geometry.radial_distance_gradient(pts, ellipses), atol=1e-12)


# ---------------------------------------------------------------------------------------
# The one-pair float path against the numpy batch
# ---------------------------------------------------------------------------------------
#
# Up to ``_FLOAT_PAIRS`` pairs are solved one by one in floats (``_intersect_pair``:
# Ferrari's roots, the companion eigenvalues where they fail their check, shortcuts for
# pairs that provably have no crossing). The numpy batch, the implementation before, is
# the reference: a batch padded with far-apart pairs beyond ``_FLOAT_PAIRS`` takes it.


def _numpy_intersect(a: np.ndarray, b: np.ndarray):
    """``intersect_batched`` through the numpy batch whatever the number of pairs."""
    pad = geometry._FLOAT_PAIRS + 1
    far = np.tile([[1e6, 0.0, 0.0, 1.0, 1.0]], (pad, 1))
    points, valid, coincident = intersect_batched(np.vstack([a, far]), np.vstack([b, -far]))
    return points[:len(a)], valid[:len(a)], coincident[:len(a)]


def _float_families(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Random, elongated, multi-scale, near-circular, circular and nested pairs, pairs
    near tangency, and the edge pairs."""
    def draw(k, spread=1.5, lo=0.3, hi=2.5):
        return np.column_stack([rng.uniform(-spread, spread, (k, 2)),
                                rng.uniform(-np.pi, np.pi, k), rng.uniform(lo, hi, (k, 2))])
    a = [draw(n), draw(n, lo=0.05, hi=5.0), draw(n, spread=30, lo=0.01, hi=30)]
    b = [draw(n), draw(n, lo=0.05, hi=5.0), draw(n, spread=30, lo=0.01, hi=30)]
    # near-circles (tiny leading coefficient: Ferrari's check fails, eigenvalues) and
    # exact circles (the quadratic)
    for rel in (1e-8, 1e-5, 0.0):
        x, y = draw(n), draw(n)
        x[:, 4] = x[:, 3] * (1 + rel)
        y[:, 4] = y[:, 3] * (1 - rel)
        a.append(x)
        b.append(y)
    # nested both ways, and a small ellipse just inside or outside the other's border
    big = draw(n, spread=0.2, lo=3.0, hi=4.0)
    small = draw(n, spread=0.2, lo=0.2, hi=0.8)
    a += [big, small]
    b += [small, big]
    ang = rng.uniform(-np.pi, np.pi, n)
    gap = rng.choice([-1e-3, -1e-7, 1e-7, 1e-3], n)
    ring = draw(n, lo=1.0, hi=2.0)
    ring[:, 4] = ring[:, 3]
    dot = np.column_stack([ring[:, :2] + (ring[:, 3] + gap + 0.3)[:, None]
                           * np.column_stack([np.cos(ang), np.sin(ang)]),
                           ang, np.full(n, 0.3), np.full(n, 0.3)])
    a.append(ring)
    b.append(dot)
    edge_a, edge_b = _edge_pairs(rng)
    return np.vstack([*a, edge_a]), np.vstack([*b, edge_b])


def test_float_path_matches_numpy_batch_and_previous_implementation(monkeypatch):
    rng = np.random.default_rng(30)
    a, b = _float_families(rng, 250)
    calls = {"ferrari": 0, "rejected": 0, "apart": 0}
    ferrari, apart = geometry._ferrari, geometry._apart

    def counted_ferrari(*args):
        roots = ferrari(*args)
        calls["ferrari"] += 1
        calls["rejected"] += roots is None
        return roots

    def counted_apart(*args):
        out = apart(*args)
        calls["apart"] += out
        return out

    monkeypatch.setattr(geometry, "_ferrari", counted_ferrari)
    monkeypatch.setattr(geometry, "_apart", counted_apart)
    want_points, want_valid, want_coincident = _numpy_intersect(a, b)
    previous, previous_coincident = _previous_intersect(a, b)
    for x, y, pts, ok, co, prev in zip(a, b, want_points, want_valid, want_coincident,
                                       previous, strict=True):
        got, coincident = geometry._intersect_pair(x.tolist(), y.tolist())
        got = np.array(got).reshape(-1, 2)
        assert coincident == co
        # the same count, the same points in the same order (tangent points, where the
        # two root finders hand the polish different starts, to about sqrt(eps))
        assert len(got) == ok.sum()
        np.testing.assert_allclose(got, pts[ok], rtol=0, atol=1e-7 * max(1.0, *x[3:], *y[3:]))
        _assert_same_points(got, prev, atol=1e-7 * max(1.0, *x[3:], *y[3:]))
    assert previous_coincident.sum() == want_coincident.sum() == 1
    # every path was taken
    assert calls["ferrari"] > 500 and 50 < calls["rejected"] < calls["ferrari"] // 4
    assert calls["apart"] > 300


def test_float_path_points_agree_to_rounding_away_from_tangency():
    rng = np.random.default_rng(31)
    a, b = _random_ellipses(rng, 2000), _random_ellipses(rng, 2000)
    want_points, want_valid, _ = _numpy_intersect(a, b)
    got_points, got_valid, _ = intersect_batched(a[:, None], b[:, None])  # pairs of one
    np.testing.assert_array_equal(got_valid[:, 0], want_valid)
    for x, y, got, want, ok in zip(a, b, got_points[:, 0], want_points, want_valid,
                                   strict=True):
        if _reference_crossings(x, y, n=2000) is None:
            continue  # near tangency
        np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=1e-9)


def test_few_pairs_take_the_float_path_and_agree_with_the_batch():
    rng = np.random.default_rng(32)
    for p in (0, 1, 2, geometry._FLOAT_PAIRS):
        a, b = _random_ellipses(rng, p), _random_ellipses(rng, p)
        b[: p // 2] = a[: p // 2] + [9.0, 0.0, 0.0, 0.0, 0.0]  # some far apart
        points, valid, coincident = intersect_batched(a, b)
        want_points, want_valid, want_coincident = _numpy_intersect(a, b)
        np.testing.assert_array_equal(valid, want_valid)
        np.testing.assert_array_equal(coincident, want_coincident)
        np.testing.assert_allclose(points, want_points, rtol=0, atol=1e-9)
        assert np.all(points[~valid] == 0.0)


@pytest.mark.parametrize("n_samples", [1, 64, 1024])
def test_overlap_area_float_path_equals_numpy_batch(n_samples):
    # up to _FLOAT_PAIRS pairs in floats, with shortcuts for disjoint and nested pairs:
    # the very same areas as the batch
    rng = np.random.default_rng(33)
    a, b = _float_families(rng, 60)
    e = _random_ellipses(rng, 5)
    a, b = np.vstack([a, e]), np.vstack([b, e])  # coincident pairs
    pad = geometry._FLOAT_PAIRS + 1
    far = np.tile([[1e6, 0.0, 0.0, 1.0, 1.0]], (pad, 1))
    want = geometry.overlap_area_batched(np.vstack([a, far]), np.vstack([b, -far]),
                                         n_samples)[:len(a)]
    got = np.array([geometry.overlap_area_batched(x, y, n_samples) for x, y in
                    zip(a, b, strict=True)])
    np.testing.assert_array_equal(got, want)
    assert 0 < np.count_nonzero(want == 0.0) < len(want)
    few = geometry.overlap_area_batched(a[:pad - 1], b[:pad - 1], n_samples)
    np.testing.assert_array_equal(few, want[:pad - 1])
    assert geometry.overlap_area_batched(np.zeros((0, 5)), np.zeros((0, 5))).shape == (0,)


def test_squared_pair_distances_match_row_norms():
    rng = np.random.default_rng(5)
    points = rng.normal(size=(50, 2)) * 10
    i, k = rng.integers(0, 50, 200), rng.integers(0, 50, 200)
    d2 = geometry.squared_pair_distances(points, i, k)
    np.testing.assert_allclose(d2, np.sum((points[i] - points[k]) ** 2, axis=1), rtol=1e-15)
    assert d2.shape == (200,) and not np.shares_memory(d2, points)
    empty = np.empty(0, dtype=np.intp)
    assert geometry.squared_pair_distances(points, empty, empty).shape == (0,)


def test_local_from_columns_matches_to_local():
    rng = np.random.default_rng(6)
    points = rng.normal(size=(30, 2)) * 5
    ell = rng.normal(size=(4, 5))
    x, y = geometry.local_from_columns(points[:, :1], points[:, 1:], ell[:, 0], ell[:, 1],
                                       np.cos(ell[:, 2]), np.sin(ell[:, 2]))
    ref = geometry.to_local(points[:, None, :], ell[None, :, :2], ell[None, :, 2])
    assert x.shape == y.shape == (30, 4)
    np.testing.assert_allclose(np.stack([x, y], axis=-1), ref, rtol=1e-13, atol=1e-13)


def test_overlap_area_of_a_nan_ellipse_is_zero_on_both_paths():
    """One pair (float path) and a batch (array path) agree: a NaN counts as apart."""
    a = np.array([[0.0, 0.0, 0.0, 1.0, np.nan]])
    b = np.array([[0.5, 0.0, 0.0, 1.0, 1.0]])
    # Python's max(1.0, nan) is 1.0: the float path must not let it hide the NaN
    assert geometry.overlap_area_batched(a, b)[0] == 0.0
    batch = geometry.overlap_area_batched(np.repeat(a, 11, 0), np.repeat(b, 11, 0))
    np.testing.assert_array_equal(batch, 0.0)
    a[0, 3:] = [np.nan, 1.0]
    assert geometry.overlap_area_batched(a, b)[0] == 0.0
