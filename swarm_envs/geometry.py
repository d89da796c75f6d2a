"""Ellipse geometry of the group abstractions (Santos & Chaimowicz 2011, DESIGN section 3).

Conventions
-----------
An ellipse has centre ``mu = (x, y)``, orientation ``theta``, semi-axis ``s`` along its local
x axis and ``t`` along its local y axis (the abstraction ``a_j = (g_j, p_j)`` of eq. (1)).
In array form an ellipse is a float64 array of shape ``(..., 5)`` with columns
``[x, y, theta, s, t]``. ``psi(q) = R(theta)^T (q - mu)`` maps world points to the local
frame; a local vector goes back to the world by ``R(theta)`` alone.

Every array function takes points of shape ``(..., 2)`` and broadcasts over the leading
dimensions, so that ``points[:, None, :]`` against ``ellipses[None, :, :]`` evaluates every
robot against every group at once. The ``Ellipse`` dataclass is a thin scalar face over
the same functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ELLIPSE_FIELDS",
    "Ellipse",
    "Intersection",
    "abstraction_from_points",
    "bounding_circles_overlap",
    "coverage_constant",
    "inside",
    "intersect",
    "local_from_columns",
    "intersect_batched",
    "overlap_area_batched",
    "potential",
    "potential_gradient",
    "potential_gradient_local",
    "potential_local",
    "radial_distance",
    "radial_distance_gradient",
    "radial_distance_gradient_local",
    "radial_distance_local",
    "rotation_matrix",
    "squared_pair_distances",
    "to_local",
    "to_world_vectors",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ELLIPSE_FIELDS = ("x", "y", "theta", "s", "t")

# Relative inflation that turns "inside by exactly margin" into "strictly inside".
_STRICT = 1e-9
# A quartic coefficient this small relative to the largest one is treated as zero.
_DEGREE_TOL = 1e-12
# Companion roots this far from the unit circle cannot be real angles. Loose on purpose:
# double roots (tangency) come out about sqrt(machine eps) off the circle, and every
# candidate is verified on the real equation afterwards anyway.
_MODULUS_TOL = 1e-3
_NEWTON_STEPS = 4
# Newton on g stops once no root moves by more than this (radians): the next step would be
# about its square.
_STEP_TOL = 1e-10
# Newton on g' (to a tangent point) only runs where |g'| is below this share of the scale
# of g's terms: further from a tangency its step would leave the residual above rounding.
_FLAT_TOL = 1e-4
_MERGE_TOL = 1e-6
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


# ---------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------
#
# The array functions below run every step on (N,) or (N, G) points, so they work on the
# x and y components separately: no (..., 2) temporaries but the result, and cos/sin of
# each angle taken once even where a function goes to the local frame and back.


def _pack(x: FloatArray, y: FloatArray) -> FloatArray:
    """The (..., 2) array of two broadcastable components (``np.stack`` without its overhead)."""
    shape = x.shape if x.shape == y.shape else np.broadcast_shapes(x.shape, y.shape)
    out = np.empty((*shape, 2))
    out[..., 0] = x
    out[..., 1] = y
    return out


def _local_components(
    points: ArrayLike, cx: FloatArray, cy: FloatArray, theta: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``psi(q)`` as its x and y components, with ``cos theta`` and ``sin theta``."""
    p = np.asarray(points, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    dx = p[..., 0] - cx
    dy = p[..., 1] - cy
    return c * dx + s * dy, c * dy - s * dx, c, s


def _rotate_components(
    vx: FloatArray, vy: FloatArray, c: FloatArray, s: FloatArray
) -> FloatArray:
    """``R(theta) v`` from the components of ``v`` and ``cos theta``, ``sin theta``."""
    return _pack(c * vx - s * vy, s * vx + c * vy)


def rotation_matrix(theta: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(theta)``.

    Parameters
    ----------
    theta : array_like, shape (...)
        Angles in radians.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``[[cos, -sin], [sin, cos]]`` for each angle.
    """
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty((*theta.shape, 2, 2))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


def to_local(points: ArrayLike, center: ArrayLike, theta: ArrayLike) -> FloatArray:
    """World points to an ellipse's local frame, ``psi(q) = R(theta)^T (q - mu)``.

    Parameters
    ----------
    points : array_like, shape (..., 2)
    center : array_like, shape (..., 2)
    theta : array_like, shape (...)
        All three broadcast against each other (``theta`` without the trailing 2).

    Returns
    -------
    ndarray, shape (..., 2)
    """
    mu = np.asarray(center, dtype=float)
    x, y, _, _ = _local_components(points, mu[..., 0], mu[..., 1],
                                   np.asarray(theta, dtype=float))
    return _pack(x, y)


def to_world_vectors(vectors: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Local vectors (gradients, forces) to the world frame, ``R(theta) v``.

    Parameters
    ----------
    vectors : array_like, shape (..., 2)
    theta : array_like, shape (...), broadcastable against ``vectors[..., 0]``.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    v = np.asarray(vectors, dtype=float)
    theta = np.asarray(theta, dtype=float)
    return _rotate_components(v[..., 0], v[..., 1], np.cos(theta), np.sin(theta))


# ---------------------------------------------------------------------------------------
# Radial distance and the potential of eq. (2), local frame
# ---------------------------------------------------------------------------------------


def radial_distance_local(q: ArrayLike, s: ArrayLike, t: ArrayLike) -> FloatArray:
    """Signed radial distance ``phi`` to the border, local frame.

    ``phi = r (1 - 1/rho)`` with ``r = |q|`` and ``rho = sqrt(x^2/s^2 + y^2/t^2)``: the signed
    length along the ray from the centre through ``q``, negative inside, zero on the
    border, positive outside (the ``phi`` of eq. (2)).

    Parameters
    ----------
    q : array_like, shape (..., 2)
        Points in the ellipse's local frame.
    s, t : array_like
        Semi-axes, scalars or arrays broadcastable to ``q[..., 0]``.

    Returns
    -------
    ndarray, shape (...)
        ``phi``. At the centre the ray is undefined; the limit along any ray is minus the
        border distance along that ray, and ``-min(s, t)`` (the deepest of those limits
        that is certainly inside) is returned.
    """
    q = np.asarray(q, dtype=float)
    return _phi(*_radii(q[..., 0], q[..., 1], s, t), s, t)


def _radii(x: FloatArray, y: FloatArray, s: ArrayLike, t: ArrayLike) -> tuple[FloatArray, ...]:
    """``r = |q|`` and ``rho = sqrt(x^2/s^2 + y^2/t^2)`` of local components."""
    return np.hypot(x, y), np.hypot(x / s, y / t)


def _phi(r: FloatArray, rho: FloatArray, s: ArrayLike, t: ArrayLike) -> FloatArray:
    """``phi`` from ``r`` and ``rho``."""
    # phi as r - r/rho stays accurate near the centre, where 1/rho alone blows up
    return r - _border_from_radii(r, rho, s, t)


def _border_from_radii(
    r: FloatArray, rho: FloatArray, s: ArrayLike, t: ArrayLike
) -> FloatArray:
    """Distance from the centre to the border along the ray through the point: ``r / rho``."""
    at_centre = rho == 0.0
    if at_centre.any():  # a point exactly at a centre is rare: pay for np.where only then
        return np.where(at_centre, np.minimum(s, t), r / np.where(at_centre, 1.0, rho))
    return r / rho


def _border_distance(q: FloatArray, s: ArrayLike, t: ArrayLike, r: FloatArray) -> FloatArray:
    """Distance from the centre to the border along the ray through ``q``: ``r / rho``."""
    return _border_from_radii(r, np.hypot(q[..., 0] / s, q[..., 1] / t), s, t)


def _phi_gradient(
    x: FloatArray, y: FloatArray, s: ArrayLike, t: ArrayLike, eps: float,
    r: FloatArray, rho: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Components of the local ``grad phi`` (see ``radial_distance_gradient_local``)."""
    far = r > eps
    everywhere = bool(far.all())
    if everywhere:  # the usual case: no point within eps of a centre, no masking
        r_safe, inv_rho = r, 1.0 / rho
    else:
        r_safe = np.where(far, r, 1.0)
        inv_rho = 1.0 / np.where(far, rho, 1.0)
    radial = (1.0 - inv_rho) / r_safe
    shape = r_safe * inv_rho**3
    gx = x * (radial + shape / np.square(s))
    gy = y * (radial + shape / np.square(t))
    if not everywhere:
        gx, gy = np.where(far, gx, 0.0), np.where(far, gy, 0.0)
    return gx, gy


def radial_distance_gradient_local(
    q: ArrayLike, s: ArrayLike, t: ArrayLike, eps: float = 1e-9
) -> FloatArray:
    """Gradient of ``phi`` with respect to the local point.

    ``grad phi = (q/r)(1 - 1/rho) + (r/rho^3) (x/s^2, y/t^2)``. Its radial component is
    exactly 1; its angular component grows like ``1/r`` near the centre of a non-circular
    ellipse, where ``phi`` has a cone-like singularity.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        Points in the local frame.
    s, t : array_like
        Semi-axes, broadcastable to ``q[..., 0]``.
    eps : float
        Points closer than ``eps`` (absolute length) to the centre get a zero gradient.

    Returns
    -------
    ndarray, shape (..., 2)
        Local-frame gradient.
    """
    q = np.asarray(q, dtype=float)
    x, y = q[..., 0], q[..., 1]
    return _pack(*_phi_gradient(x, y, s, t, eps, *_radii(x, y, s, t)))


def potential_local(q: ArrayLike, s: ArrayLike, t: ArrayLike, gamma: ArrayLike) -> FloatArray:
    """The bowl potential of eq. (2), ``f = exp(-gamma phi^2)``, local frame.

    Parameters
    ----------
    q : array_like, shape (..., 2)
    s, t, gamma : array_like, broadcastable to ``q[..., 0]``.
        ``gamma`` is inversely proportional to the thickness of the bowl's wall.

    Returns
    -------
    ndarray, shape (...)
        Values in (0, 1]; 1 exactly on the border.
    """
    phi = radial_distance_local(q, s, t)
    return np.exp(-np.asarray(gamma, dtype=float) * phi**2)


def _potential_gradient(
    x: FloatArray, y: FloatArray, s: ArrayLike, t: ArrayLike, gamma: ArrayLike, eps: float
) -> tuple[FloatArray, FloatArray]:
    """Components of the local gradient of eq. (2); ``r`` and ``rho`` are shared."""
    gamma = np.asarray(gamma, dtype=float)
    r, rho = _radii(x, y, s, t)
    phi = _phi(r, rho, s, t)
    factor = -2.0 * gamma * phi * np.exp(-gamma * phi**2)
    gx, gy = _phi_gradient(x, y, s, t, eps, r, rho)
    return factor * gx, factor * gy


def potential_gradient_local(
    q: ArrayLike, s: ArrayLike, t: ArrayLike, gamma: ArrayLike, eps: float = 1e-9
) -> FloatArray:
    """Gradient of eq. (2), ``grad f = -2 gamma phi f grad phi``, local frame.

    Parameters
    ----------
    q : array_like, shape (..., 2)
    s, t, gamma : array_like, broadcastable to ``q[..., 0]``.
    eps : float
        See ``radial_distance_gradient_local``.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    q = np.asarray(q, dtype=float)
    return _pack(*_potential_gradient(q[..., 0], q[..., 1], s, t, gamma, eps))


# ---------------------------------------------------------------------------------------
# World-frame faces over ellipse arrays
# ---------------------------------------------------------------------------------------


def _ellipse_array(ellipses: ArrayLike) -> FloatArray:
    e = np.asarray(ellipses, dtype=float)
    if e.shape[-1:] != (5,):
        raise ValueError(
            f"ellipses must have a last dimension of 5 ([x, y, theta, s, t]), got shape {e.shape}"
        )
    return e


def _unpack(ellipses: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    e = _ellipse_array(ellipses)
    return e[..., 0:2], e[..., 2], e[..., 3], e[..., 4]


def _local_of(points: ArrayLike, e: FloatArray) -> tuple[FloatArray, ...]:
    """``_local_components`` of points against a checked ellipse array."""
    return _local_components(points, e[..., 0], e[..., 1], e[..., 2])


def radial_distance(points: ArrayLike, ellipses: ArrayLike) -> FloatArray:
    """``phi(psi(q))`` of world points against ellipses.

    Parameters
    ----------
    points : array_like, shape (..., 2)
    ellipses : array_like, shape (..., 5)
        Broadcast against ``points`` over the leading dimensions, e.g. points (N, 1, 2)
        against ellipses (1, G, 5) gives (N, G).

    Returns
    -------
    ndarray, shape (...)
        See ``radial_distance_local``.
    """
    e = _ellipse_array(ellipses)
    x, y, _, _ = _local_of(points, e)
    s, t = e[..., 3], e[..., 4]
    return _phi(*_radii(x, y, s, t), s, t)


def radial_distance_gradient(
    points: ArrayLike, ellipses: ArrayLike, eps: float = 1e-9
) -> FloatArray:
    """World-frame gradient of ``phi``, ``R(theta) grad phi(psi(q))``.

    Parameters
    ----------
    points : array_like, shape (..., 2)
    ellipses : array_like, shape (..., 5), broadcast as in ``radial_distance``.
    eps : float
        Zero gradient within ``eps`` of the centre.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    e = _ellipse_array(ellipses)
    x, y, c, s_theta = _local_of(points, e)
    s, t = e[..., 3], e[..., 4]
    gx, gy = _phi_gradient(x, y, s, t, eps, *_radii(x, y, s, t))
    return _rotate_components(gx, gy, c, s_theta)


def potential(points: ArrayLike, ellipses: ArrayLike, gamma: ArrayLike) -> FloatArray:
    """Eq. (2), ``f(psi(q)) = exp(-gamma phi^2)``, for world points.

    Parameters
    ----------
    points : array_like, shape (..., 2)
    ellipses : array_like, shape (..., 5)
    gamma : array_like, broadcastable to the result.

    Returns
    -------
    ndarray, shape (...)
    """
    return np.exp(-np.asarray(gamma, dtype=float) * radial_distance(points, ellipses) ** 2)


def potential_gradient(
    points: ArrayLike, ellipses: ArrayLike, gamma: ArrayLike, eps: float = 1e-9
) -> FloatArray:
    """World-frame gradient of eq. (2), ``psi^{-1}(grad f(psi(q)))``: the summand of eq. (4).

    Parameters
    ----------
    points : array_like, shape (..., 2)
    ellipses : array_like, shape (..., 5)
    gamma : array_like, broadcastable to the result without its trailing 2.
    eps : float
        Zero gradient within ``eps`` of the centre.

    Returns
    -------
    ndarray, shape (..., 2)
    """
    e = _ellipse_array(ellipses)
    x, y, c, s_theta = _local_of(points, e)
    gx, gy = _potential_gradient(x, y, e[..., 3], e[..., 4], gamma, eps)
    return _rotate_components(gx, gy, c, s_theta)


def inside(points: ArrayLike, ellipses: ArrayLike) -> BoolArray:
    """Whether points lie strictly inside ellipses (``phi < 0``, i.e. ``c_j(q) < 0``).

    Parameters
    ----------
    points : array_like, shape (..., 2)
    ellipses : array_like, shape (..., 5)

    Returns
    -------
    ndarray of bool, shape (...)
    """
    e = _ellipse_array(ellipses)
    x, y, _, _ = _local_of(points, e)
    # rho < 1 is the same test as phi < 0 without the square roots.
    return np.square(x / e[..., 3]) + np.square(y / e[..., 4]) < 1.0


def local_from_columns(px: ArrayLike, py: ArrayLike, cx: ArrayLike, cy: ArrayLike,
                       c: ArrayLike, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Local-frame coordinates ``psi(q) = R(theta)^T (q - mu)`` (``to_local``) of points
    with coordinates ``px, py`` against frames given as columns ``cx, cy`` (centre) and
    ``c, s`` (cos and sin of theta), all broadcast against each other: two new arrays,
    computed in place (the column tables of the metrics and observations reuse their trig
    across steps, and this avoids the (..., 2) stacks of ``to_local``)."""
    dx = np.subtract(px, cx)
    dy = np.subtract(py, cy)
    x = c * dx
    y = c * dy
    dy *= s
    dx *= s
    x += dy
    y -= dx
    return x, y


def squared_pair_distances(points: FloatArray, i: NDArray[np.intp],
                           k: NDArray[np.intp]) -> FloatArray:
    """``|points[i] - points[k]|^2`` for index arrays ``i, k`` (M,): a new (M,) array.

    From 1-D gathers of the x and y columns and in-place products: several times cheaper
    than gathering (M, 2) rows and a norm, and exact to the last bit of each product.
    """
    x, y = points[:, 0], points[:, 1]
    d2 = x[i] - x[k]
    dy = y[i] - y[k]
    d2 *= d2
    dy *= dy
    d2 += dy
    return d2


def bounding_circles_overlap(a: ArrayLike, b: ArrayLike) -> BoolArray:
    """Cheap pre-test: do the circles of radius ``max(s, t)`` around each centre meet?

    Parameters
    ----------
    a, b : array_like, shape (..., 5)
        Broadcast against each other.

    Returns
    -------
    ndarray of bool, shape (...)
        False only where the two ellipses certainly do not touch (a relative slack of 1e-9
        keeps pairs that are tangent within ``intersect_batched``'s default tolerance).
    """
    a, b = _ellipse_array(a), _ellipse_array(b)
    dx, dy = a[..., 0] - b[..., 0], a[..., 1] - b[..., 1]
    reach = np.maximum(a[..., 3], a[..., 4]) + np.maximum(b[..., 3], b[..., 4])
    # the slack keeps pairs that ``intersect_batched`` would still call tangent
    return np.sqrt(dx * dx + dy * dy) <= reach * (1.0 + 1e-9)


# ---------------------------------------------------------------------------------------
# Abstraction from robot positions (Belta & Kumar 2004, the paper's [1])
# ---------------------------------------------------------------------------------------


def coverage_constant(coverage: float) -> float:
    """``c = -2 ln(1 - P)``: the squared Mahalanobis radius enclosing a fraction ``P`` of a
    2D Gaussian (0.99 gives 9.21).

    Parameters
    ----------
    coverage : float
        ``P`` in (0, 1).

    Returns
    -------
    float
    """
    coverage = _real("coverage", coverage)
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must be in (0, 1), got {coverage!r}")
    return -2.0 * math.log1p(-coverage)


def _real(name: str, value: object) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _check_points(points: ArrayLike) -> FloatArray:
    try:
        p = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"points must be a real (N, 2) array, got {points!r}") from exc
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"points must have shape (N, 2) with N >= 1, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("points must be finite")
    return p


def _abstraction(
    points: FloatArray, c: float, margin: float, min_semi_axis: float, circular: bool = False
) -> FloatArray:
    """One group's [x, y, theta, s, t] from already-validated arguments."""
    mu = points.mean(axis=0)
    d = points - mu
    # Belta-Kumar second moment (1/N), which is defined for a single robot too.
    cov = d.T @ d / len(points)
    lam, vec = np.linalg.eigh(cov)
    lam = np.maximum(lam, 0.0)
    major = vec[:, 1]
    if circular:
        lam = np.full(2, lam.mean())
    if lam[1] - lam[0] <= 1e-12 * lam[1]:
        theta = 0.0  # isotropic: any orientation is right, pick a deterministic one
    else:
        theta = math.atan2(major[1], major[0])
        # an axis is a line, not a direction: fold into (-pi/2, pi/2]
        if theta > math.pi / 2:
            theta -= math.pi
        elif theta <= -math.pi / 2:
            theta += math.pi
    s = max(math.sqrt(c * lam[1]), min_semi_axis)
    t = max(math.sqrt(c * lam[0]), min_semi_axis)

    q = to_local(points, mu, theta)
    r = np.hypot(q[:, 0], q[:, 1])
    border = _border_distance(q, s, t, r)
    # scaling both axes by k scales every border distance by k, so the factor that puts a
    # point at phi = -margin exactly is (r + margin) / border
    k = max(1.0, float(((r + margin) / border).max()) * (1.0 + _STRICT))
    return np.array([mu[0], mu[1], theta, k * s, k * t])


def _abstraction_args(
    coverage: float, margin: float, min_semi_axis: float | None
) -> tuple[float, float, float]:
    c = coverage_constant(coverage)
    margin = _real("margin", margin)
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin!r}")
    if min_semi_axis is None:
        min_semi_axis = max(margin, 1e-3)
    min_semi_axis = _real("min_semi_axis", min_semi_axis)
    if min_semi_axis <= 0:
        raise ValueError(f"min_semi_axis must be > 0, got {min_semi_axis!r}")
    return c, margin, min_semi_axis


def abstraction_from_points(
    points: ArrayLike,
    labels: ArrayLike,
    n_groups: int,
    coverage: float = 0.99,
    margin: float = 0.0,
    min_semi_axis: float | None = None,
    circular: bool = False,
) -> FloatArray:
    """Ellipse abstraction of every group at once; see ``Ellipse.from_points``.

    With ``circular`` the two variances are replaced by their mean: every group becomes a
    circle (the paper's best case with more than two groups, its Fig. 6).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Robot positions.
    labels : array_like of int, shape (N,)
        Group index of each robot, in ``[0, n_groups)``; every group must be non-empty.
    n_groups : int
        Number of groups G >= 1.
    coverage, margin, min_semi_axis
        As in ``Ellipse.from_points``.

    Returns
    -------
    ndarray, shape (G, 5)
    """
    p = _check_points(points)
    c, margin, min_semi_axis = _abstraction_args(coverage, margin, min_semi_axis)
    if isinstance(n_groups, bool) or not isinstance(n_groups, (int, np.integer)) or n_groups < 1:
        raise ValueError(f"n_groups must be an int >= 1, got {n_groups!r}")
    lab = np.asarray(labels)
    if lab.shape != (len(p),) or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(
            f"labels must be an integer array of shape ({len(p)},), got "
            f"{lab.dtype} array of shape {lab.shape}"
        )
    if lab.min() < 0 or lab.max() >= n_groups:
        raise ValueError(
            f"labels must lie in [0, {n_groups}), got range [{lab.min()}, {lab.max()}]"
        )
    counts = np.bincount(lab, minlength=n_groups)
    if (counts == 0).any():
        raise ValueError(f"labels: groups {np.flatnonzero(counts == 0).tolist()} have no points")
    return np.stack([_abstraction(p[lab == j], c, margin, min_semi_axis, circular)
                     for j in range(n_groups)])


# ---------------------------------------------------------------------------------------
# Intersection of two borders: a quartic in w = exp(i tau)
# ---------------------------------------------------------------------------------------
#
# The controller calls this every step on a handful of pairs (1 at G = 2, at most 28 at
# G = 8), where the cost is the count of numpy calls, not their size. Up to
# ``_FLOAT_PAIRS`` pairs are solved one by one in Python floats (the section "A few pairs
# in floats" below); larger batches by the numpy helpers here, which share one (5, P)
# array of trigonometric terms, build the companion matrices from a template, stop the
# Newton iterations at their fixed point and skip the merge of duplicate roots when no
# two valid roots are close.

# Sub-diagonal of the 4x4 companion matrix; the last column is filled per pair.
_COMPANION = np.eye(4, k=-1, dtype=complex)
# [j, i]: i < j, the candidates earlier than j
_EARLIER = np.tril(np.ones((4, 4), dtype=bool), k=-1)
_OFF_DIAGONAL = ~np.eye(4, dtype=bool)


def _affine_in_frame_of(a: FloatArray, b: FloatArray) -> tuple[FloatArray, ...]:
    """a's unit-disk map ``d -> c + U d_x + V d_y`` in b's normalised frame.

    The frame is b's local frame with its axes divided by ``(s_b, t_b)``, where b becomes
    the unit disk. a's border is the image of the unit circle, a's interior that of the
    unit disk. Returns the (P,) components ``cx, cy, ux, uy, vx, vy``.
    """
    _, _, a_theta, a_s, a_t = a.T
    bx, by, b_theta, b_s, b_t = b.T
    c0x, c0y, _, _ = _local_components(a[:, :2], bx, by, b_theta)
    dth = a_theta - b_theta
    cd, sd = np.cos(dth), np.sin(dth)
    return (
        c0x / b_s, c0y / b_t,
        a_s * cd / b_s, a_s * sd / b_t,
        -a_t * sd / b_s, a_t * cd / b_t,
    )


def _trig_terms(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Terms of ``g(tau) = A0 + A1 cos + B1 sin + A2 cos 2tau + B2 sin 2tau``.

    ``g = |c + U cos tau + V sin tau|^2 - 1`` is b's implicit function along a's border
    ``p(tau) = mu_a + R_a (s_a cos tau, t_a sin tau)`` (``c``, ``U``, ``V`` as in
    ``_affine_in_frame_of``). Returns the (5, P) terms ``[A0, A1, B1, A2, B2]`` and the (P,)
    scale of the terms that make them up, for relative tolerances.

    As complex numbers ``x + i y``, ``c = (mu_a - mu_b) exp(-i theta_b)``,
    ``U = s_a exp(i (theta_a - theta_b))`` and ``V = i t_a exp(i (theta_a - theta_b))``,
    each then divided by ``(s_b, t_b)`` componentwise; the terms are linear in the dot
    products of these three vectors, one stack of 3x3 Gram matrices for the whole batch.
    (Stacked products, not one 2-D product over the batch: BLAS would sum a batch of one
    in another order than a batch of many, and a pair's result must not depend on its
    batch.)
    """
    n = len(a)
    ang = np.empty((n, 2))
    ang[:, 0] = b[:, 2]
    np.subtract(a[:, 2], b[:, 2], out=ang[:, 1])
    turn = np.exp(ang * np.array([-1j, 1j]))
    rows = np.empty((n, 3), dtype=complex)
    rows[:, 0] = (a[:, :2] - b[:, :2]).view(complex)[:, 0] * turn[:, 0]
    rows[:, 1:] = turn[:, 1, None] * (a[:, 3:5] * np.array([1.0, 1j]))
    r = rows.view(float).reshape(n, 3, 2) / b[:, None, 3:5]
    gram = (r @ r.transpose(0, 2, 1)).reshape(n, 9)
    cc, cu, cv, uu, uv, vv = gram[:, 0], gram[:, 1], gram[:, 2], gram[:, 4], gram[:, 5], gram[:, 8]
    half = 0.5 * (uu + vv)
    terms = np.empty((5, n))
    terms[0] = cc - 1.0 + half
    np.multiply(cu, 2.0, out=terms[1])
    np.multiply(cv, 2.0, out=terms[2])
    terms[3] = 0.5 * (uu - vv)
    terms[4] = uv
    return terms, 1.0 + cc + half


class _Harmonics:
    """``[g, g', g'']`` at (P, k) angles for (5, P) terms, as one (P, k, 3) array.

    ``g = Re[A0 + (A1 - i B1) w + (A2 - i B2) w^2]`` with ``w = exp(i tau)``, and each
    derivative multiplies the ``w^k`` term by ``i k``: all three are the real part of
    ``[1, w, w^2] K`` with a (3, 3) matrix ``K`` per pair, formed once per solve, so that
    an evaluation is three numpy calls whatever the batch size.
    """

    _POWERS = np.array([0.0, 1.0, 2.0]) * 1j

    # the rows of K from the coefficients [A0, A1 - i B1, A2 - i B2] of [1, w, w^2]
    _PATTERN = np.array([[1, 0, 0], [1, 1j, -1], [1, 2j, -4]])

    def __init__(self, terms: FloatArray) -> None:
        coefficients = np.empty((terms.shape[1], 3), dtype=complex)
        coefficients[:, 0] = terms[0]
        coefficients[:, 1] = terms[1] - 1j * terms[2]
        coefficients[:, 2] = terms[3] - 1j * terms[4]
        self.k = coefficients[:, :, None] * self._PATTERN

    def __call__(self, tau: FloatArray) -> FloatArray:
        return (np.exp(tau[..., None] * self._POWERS) @ self.k).real


def _quartic_roots(terms: FloatArray) -> NDArray[np.complex128]:
    """The 4 roots in ``w = exp(i tau)`` of ``w^2 g = 0``, (P, 4) complex.

    With ``cos k tau = (w^k + w^-k)/2`` and ``sin k tau = (w^k - w^-k)/(2i)`` the polynomial
    is ``c4 w^4 + c3 w^3 + A0 w^2 + conj(c3) w + conj(c4)``, ``c4 = (A2 - i B2)/2`` and
    ``c3 = (A1 - i B1)/2``. Its coefficients are conjugate-symmetric, so a vanishing leading
    coefficient means a vanishing constant: a root pair at 0 and infinity with no finite
    tau. Such rows drop both and solve the inner quadratic, padded with roots at 0.
    """
    a0, a1, b1, a2, b2 = terms
    c4 = 0.5 * (a2 - 1j * b2)
    c3 = 0.5 * (a1 - 1j * b1)
    abs4, abs3 = np.abs(c4), np.abs(c3)
    big = np.maximum(np.maximum(abs4, abs3), np.abs(a0))
    quartic = abs4 > _DEGREE_TOL * big
    # monic coefficients [m0, m1, m2, m3] of w^4 + m3 w^3 + m2 w^2 + m1 w + m0
    mono = np.empty((len(a0), 4), dtype=complex)
    if quartic.all():  # the generic case: every pair a true quartic
        mono[:, 0], mono[:, 1], mono[:, 2], mono[:, 3] = np.conj(c4), np.conj(c3), a0, c3
        lead = c4[:, None]
    else:
        quadratic = ~quartic & (abs3 > _DEGREE_TOL * big)
        mono[:] = 0.0
        lead = np.where(quartic, c4, np.where(quadratic, c3, 1.0))[:, None]
        mono[quartic] = np.stack([np.conj(c4), np.conj(c3), a0, c3], axis=-1)[quartic]
        mono[quadratic, 2:] = np.stack([np.conj(c3), a0], axis=-1)[quadratic]
    companion = np.empty((len(a0), 4, 4), dtype=complex)
    companion[:] = _COMPANION
    companion[:, :, -1] = -mono / lead
    return np.linalg.eigvals(companion)


def _newton_step(num: FloatArray, den: FloatArray) -> FloatArray:
    """``num / den`` clipped to half a radian, 0 where ``den`` vanishes."""
    step = np.divide(num, den, out=np.zeros_like(num), where=np.abs(den) > 1e-300)
    return np.minimum(np.maximum(step, -0.5), 0.5)


def _polish(
    harmonics: _Harmonics, scale: FloatArray, tau: FloatArray, candidate: BoolArray
) -> tuple[FloatArray, FloatArray]:
    """Guarded Newton steps on ``g(tau) = 0``, then on ``g'(tau) = 0``; returns tau and g.

    Newton on a double root (tangency) stalls at about sqrt(eps), where g is already at
    rounding level; the tangent point is the extremum of g, which Newton on g' finds. A
    step is taken only where it does not worsen the residual |g| beyond rounding, so that
    wandering from a non-real root, or leaving a true crossing for a nearby extremum,
    cannot happen.

    Only the ``candidate`` entries matter to the caller, and the rounds stop early:
    Newton on g for a root once its step is below ``_STEP_TOL`` (the next one would be of
    its square), Newton on g' once no root moves (a fixed point), and not at all where
    ``|g'| >= _FLAT_TOL * scale``: away from a tangency the step to the extremum of g
    cannot keep the residual at rounding level.
    """
    h = harmonics(tau)
    abs_g = np.abs(h[..., 0])
    # Each root stops on its own (so that a pair's result does not depend on its batch):
    # after a step it could not take (the next round would repeat it) or a step below
    # _STEP_TOL.
    active = candidate
    for _ in range(_NEWTON_STEPS):
        step = _newton_step(h[..., 0], h[..., 1])
        moved = tau - step
        h2 = harmonics(moved)
        abs_g2 = np.abs(h2[..., 0])
        better = active & (abs_g2 < abs_g)
        tau, h, abs_g = (np.where(better, moved, tau), np.where(better[..., None], h2, h),
                         np.where(better, abs_g2, abs_g))
        active = better & (np.abs(step) > _STEP_TOL)
        if not active.any():
            break
    flat = candidate & (np.abs(h[..., 1]) < _FLAT_TOL * scale[:, None])
    if flat.any():
        noise = 16 * np.finfo(float).eps * scale[:, None]
        for _ in range(2):
            moved = tau - _newton_step(h[..., 1], h[..., 2])
            h2 = harmonics(moved)
            abs_g2 = np.abs(h2[..., 0])
            better = flat & (abs_g2 < np.maximum(abs_g, noise))
            if not better.any():
                break
            tau, h, abs_g = (np.where(better, moved, tau), np.where(better[..., None], h2, h),
                             np.where(better, abs_g2, abs_g))
    return np.mod(tau, 2 * np.pi), h[..., 0]


def _merge_duplicates(
    harmonics: _Harmonics, scale: FloatArray, tau: FloatArray, valid: BoolArray, tol: float
) -> tuple[FloatArray, BoolArray]:
    """Merge candidates that are one point (multiple roots at or near tangency).

    Two candidates are the same point when they are closer than ``_MERGE_TOL`` times a's
    size, or when they are close and b's implicit function stays within tolerance between
    them (a cluster from a root of multiplicity 3 or 4, which eigenvalues resolve only to
    about eps^(1/4)). The first of a cluster survives, moved to the cluster's mean angle.
    """
    w = np.exp(1j * tau)
    chord = np.abs(w[:, :, None] - w[:, None, :])  # (P, 4, 4), |chord| ~ angle difference
    both = valid[:, :, None] & valid[:, None, :]
    if not ((chord < 1e-2) & both & _OFF_DIAGONAL).any():
        # no two valid candidates close enough to merge: every one is its own cluster
        return tau, valid
    mid = np.angle(w[:, :, None] + w[:, None, :]).reshape(len(tau), 16)
    flat = (np.abs(harmonics(mid)[..., 0]) <= tol * scale[:, None]).reshape(len(tau), 4, 4)
    # a's border moves at most max(s, t) per radian: a chord below _MERGE_TOL means points
    # closer than _MERGE_TOL relative to a's size
    same = (chord < _MERGE_TOL) | ((chord < 1e-2) & flat)
    same &= both
    keep = valid & ~(same & _EARLIER).any(axis=-1)
    members = same & ~_EARLIER  # [j, i]: j is i itself or a later member of i's cluster
    merged = np.angle(np.einsum("pji,pj->pi", members, w))
    return np.where(keep & (members.sum(axis=1) > 1), np.mod(merged, 2 * np.pi), tau), keep


def _solve_pairs(
    a: FloatArray, b: FloatArray, tol: float
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """Core of ``intersect_batched`` on flat (P, 5) arrays of pairs that may touch."""
    n = len(a)
    terms, scale = _trig_terms(a, b)
    coincident = np.abs(terms).max(axis=0) <= tol * scale
    roots = _quartic_roots(terms)
    candidate = (np.abs(np.abs(roots) - 1.0) < _MODULUS_TOL) & ~coincident[:, None]
    points = np.zeros((n, 4, 2))
    if not candidate.any():  # disjoint or nested within the bounding circles
        return points, np.zeros((n, 4), dtype=bool), coincident
    harmonics = _Harmonics(terms)
    tau, g = _polish(harmonics, scale, np.angle(roots), candidate)
    valid = candidate & (np.abs(g) <= tol * scale[:, None])
    tau, valid = _merge_duplicates(harmonics, scale, tau, valid, tol)
    # valid points first, in the order of a's border parameter
    order = np.argsort(np.where(valid, tau, np.inf), axis=1, kind="stable")
    rows = np.arange(n)[:, None]
    tau, valid = tau[rows, order], valid[rows, order]
    theta = a[:, 2, None]
    c, s = np.cos(theta), np.sin(theta)
    lx, ly = a[:, 3, None] * np.cos(tau), a[:, 4, None] * np.sin(tau)
    points[..., 0] = c * lx - s * ly + a[:, 0, None]
    points[..., 1] = s * lx + c * ly + a[:, 1, None]
    points[~valid] = 0.0
    return points, valid, coincident


# ---------------------------------------------------------------------------------------
# A few pairs in floats
# ---------------------------------------------------------------------------------------
#
# At G = 2 the controller intersects one pair per step, and a handful at small G: a numpy
# batch of one costs its ~60 calls. ``_intersect_pair`` is the same computation for one
# pair in Python floats: the same terms, the quartic's roots in closed form (Ferrari)
# checked against the quartic's coefficients (the companion eigenvalues where the check
# fails), the same Newton rounds, verification and merge. Before the quartic, three
# sufficient tests in b's normalised frame prove that no point of a's border can pass the
# verification (the borders are apart, or one inside the other), so the result is the
# batched path's without solving anything.

# pairs up to this many are solved one by one in floats, more in one numpy batch
_FLOAT_PAIRS = 10
# Ferrari's roots are accepted when the polynomial rebuilt from them matches the
# coefficients to this share of their scale (a backward-stable set of roots); otherwise
# the companion eigenvalues are taken
_FERRARI_TOL = 1e-10
_EPS64 = float(np.finfo(float).eps)
_CUBE_ROOTS = (1.0, complex(-0.5, math.sqrt(3.0) / 2), complex(-0.5, -math.sqrt(3.0) / 2))


def _pair_terms(a: list[float], b: list[float]) -> tuple[float, ...]:
    """``_trig_terms`` of one pair in floats, with ``|c|`` and the squared singular values
    of ``[U V]`` (the largest and smallest squared distance from a's centre to its border
    in b's normalised frame), for the disjointness tests."""
    ax, ay, a_theta, a_s, a_t = a
    bx, by, b_theta, b_s, b_t = b
    cb, sb = math.cos(b_theta), math.sin(b_theta)
    dx, dy = ax - bx, ay - by
    cx, cy = (dx * cb + dy * sb) / b_s, (dy * cb - dx * sb) / b_t
    dth = a_theta - b_theta
    cd, sd = math.cos(dth), math.sin(dth)
    ux, uy = a_s * cd / b_s, a_s * sd / b_t
    vx, vy = -a_t * sd / b_s, a_t * cd / b_t
    cc = cx * cx + cy * cy
    uu, vv, uv = ux * ux + uy * uy, vx * vx + vy * vy, ux * vx + uy * vy
    half = 0.5 * (uu + vv)
    a2 = 0.5 * (uu - vv)
    return (cc - 1.0 + half, 2.0 * (cx * ux + cy * uy), 2.0 * (cx * vx + cy * vy), a2, uv,
            1.0 + cc + half, cc, cx, cy, ux, uy, vx, vy, half, math.hypot(a2, uv))


def _apart(cc: float, cx: float, cy: float, ux: float, uy: float, vx: float, vy: float,
           half: float, spread: float, limit: float) -> bool:
    """Whether ``|g| > limit`` on all of a's border, for g = |x|^2 - 1 along a's border
    ``x = c + U cos + V sin`` in b's normalised frame (b the unit disk).

    Three sufficient cases: a beyond the disk's tangent perpendicular to c (a's support
    along ``n = c/|c|`` is ``|c| - sqrt((n.U)^2 + (n.V)^2)``); a inside the disk
    (``|x| <= |c| + sigma_max``); the disk inside a (``|x| >= sigma_min - |c|``).
    """
    norm_c = math.sqrt(cc)
    if norm_c > 0.0:
        nu, nv = (cx * ux + cy * uy) / norm_c, (cx * vx + cy * vy) / norm_c
        near = norm_c - math.sqrt(nu * nu + nv * nv)
        if near > 1.0 and near * near - 1.0 > limit:
            return True
    outer = norm_c + math.sqrt(half + spread)
    if outer < 1.0 and 1.0 - outer * outer > limit:
        return True
    inner = math.sqrt(max(half - spread, 0.0)) - norm_c
    return inner > 1.0 and inner * inner - 1.0 > limit


def _ferrari(b3: complex, b2: complex, b1: complex, b0: complex) -> list[complex] | None:
    """The 4 roots of ``w^4 + b3 w^3 + b2 w^2 + b1 w + b0`` in closed form (polished by
    Newton steps where they do not rebuild the coefficients), or None where they still do
    not rebuild them to ``_FERRARI_TOL`` (clusters, cancellation): then the caller takes
    the eigenvalues."""
    shift = -0.25 * b3
    s2 = b3 * b3
    # depressed quartic y^4 + p y^2 + q y + r, w = y + shift
    p = b2 - 0.375 * s2
    q = b1 - 0.5 * b3 * b2 + 0.125 * s2 * b3
    r = b0 - 0.25 * b3 * b1 + 0.0625 * s2 * b2 - 0.01171875 * s2 * s2
    # Ferrari's resolvent m^3 + p m^2 + (p^2/4 - r) m - q^2/8, depressed by m = x - p/3
    big_p = -p * p / 12.0 - r
    big_q = -p * p * p / 108.0 + p * r / 3.0 - q * q / 8.0
    root = (0.25 * big_q * big_q + big_p * big_p * big_p / 27.0) ** 0.5
    # the larger of -Q/2 +- sqrt(D), against cancellation
    u3 = -0.5 * big_q + root if abs(-0.5 * big_q + root) >= abs(-0.5 * big_q - root) else (
        -0.5 * big_q - root)
    u = u3 ** (1.0 / 3.0) if u3 != 0 else 0j
    best = 0j
    for k in _CUBE_ROOTS:
        uk = u * k
        m = (uk - big_p / (3.0 * uk) if uk != 0 else 0j) - p / 3.0
        if abs(m) > abs(best):
            best = m
    if best == 0:
        # q = 0 and a root m = 0 only: the biquadratic y^4 + p y^2 + r
        disc = (p * p - 4.0 * r) ** 0.5
        ys = []
        for y2 in (0.5 * (-p + disc), 0.5 * (-p - disc)):
            y = y2 ** 0.5
            ys += [y, -y]
    else:
        s = (2.0 * best) ** 0.5
        ys = []
        for sign in (1.0, -1.0):
            # y^2 - sign s y + (p/2 + m + sign q/(2 s)) = 0
            d = (-2.0 * p - 2.0 * best - sign * 2.0 * q / s) ** 0.5
            ys += [0.5 * (sign * s + d), 0.5 * (sign * s - d)]
    roots = [y + shift for y in ys]
    if _rebuilds(roots, b3, b2, b1, b0):
        return roots
    # clustered or disparate roots: Newton on the quartic, then the same check
    for k, w in enumerate(roots):
        for _ in range(3):
            f = (((w + b3) * w + b2) * w + b1) * w + b0
            df = ((4.0 * w + 3.0 * b3) * w + 2.0 * b2) * w + b1
            if df == 0:
                break
            moved = w - f / df
            if abs((((moved + b3) * moved + b2) * moved + b1) * moved + b0) >= abs(f):
                break
            w = moved
        roots[k] = w
    return roots if _rebuilds(roots, b3, b2, b1, b0) else None


def _rebuilds(roots: list[complex], b3: complex, b2: complex, b1: complex, b0: complex) -> bool:
    """Whether the monic quartic with these roots has the coefficients ``b3 ... b0`` to
    ``_FERRARI_TOL`` of the scale of its terms (a small backward error)."""
    r1, r2, r3, r4 = roots
    e1 = r1 + r2 + r3 + r4
    e2 = r1 * (r2 + r3 + r4) + r2 * (r3 + r4) + r3 * r4
    e3 = r1 * r2 * (r3 + r4) + r3 * r4 * (r1 + r2)
    e4 = r1 * r2 * r3 * r4
    size = (1.0 + abs(r1)) * (1.0 + abs(r2)) * (1.0 + abs(r3)) * (1.0 + abs(r4))
    error = abs(e1 + b3) + abs(e2 - b2) + abs(e3 + b1) + abs(e4 - b0)
    return error <= _FERRARI_TOL * size


def _pair_roots(a0: float, a1: float, b1: float, a2: float, b2: float) -> list[complex]:
    """``_quartic_roots`` of one pair: the roots in ``w`` of ``w^2 g``, with the same
    degree reduction (a vanishing leading coefficient drops the root pair at 0 and
    infinity; the dropped roots, and those of a vanishing quadratic, are 0)."""
    c4, c3 = complex(0.5 * a2, -0.5 * b2), complex(0.5 * a1, -0.5 * b1)
    abs4, abs3 = abs(c4), abs(c3)
    big = max(abs4, abs3, abs(a0))
    if abs4 > _DEGREE_TOL * big:
        roots = _ferrari(c3 / c4, a0 / c4, c3.conjugate() / c4, c4.conjugate() / c4)
        if roots is not None:
            return roots
        terms = np.array([[a0], [a1], [b1], [a2], [b2]])
        return _quartic_roots(terms)[0].tolist()
    if abs3 > _DEGREE_TOL * big:
        # c3 w^2 + A0 w + conj(c3), roots of modulus 1 when real angles; the smaller from
        # the product of the roots, conj(c3)/c3, against cancellation
        disc = (a0 * a0 - 4.0 * abs3 * abs3) ** 0.5
        top = -0.5 * (a0 + disc) if a0 >= 0 else -0.5 * (a0 - disc)
        first = top / c3
        return [first, c3.conjugate() / c3 / first, 0j, 0j]
    return [0j, 0j, 0j, 0j]


def _g3(terms: tuple[float, ...], tau: float) -> tuple[float, float, float]:
    """``g, g', g''`` at one angle (see ``_Harmonics``)."""
    a0, a1, b1, a2, b2 = terms
    c, s = math.cos(tau), math.sin(tau)
    c2, s2 = math.cos(2.0 * tau), math.sin(2.0 * tau)
    return (a0 + a1 * c + b1 * s + a2 * c2 + b2 * s2,
            -a1 * s + b1 * c - 2.0 * (a2 * s2 - b2 * c2),
            -a1 * c - b1 * s - 4.0 * (a2 * c2 + b2 * s2))


def _step(num: float, den: float) -> float:
    """``_newton_step`` in floats."""
    step = num / den if abs(den) > 1e-300 else 0.0
    return min(max(step, -0.5), 0.5)


def _polish_one(terms: tuple[float, ...], scale: float, tau: float) -> tuple[float, float]:
    """``_polish`` of one candidate: tau in [0, 2 pi) and g there."""
    h = _g3(terms, tau)
    for _ in range(_NEWTON_STEPS):
        step = _step(h[0], h[1])
        moved = tau - step
        h2 = _g3(terms, moved)
        if not abs(h2[0]) < abs(h[0]):
            break
        tau, h = moved, h2
        if not abs(step) > _STEP_TOL:
            break
    if abs(h[1]) < _FLAT_TOL * scale:
        noise = 16 * _EPS64 * scale
        for _ in range(2):
            moved = tau - _step(h[1], h[2])
            h2 = _g3(terms, moved)
            if not abs(h2[0]) < max(abs(h[0]), noise):
                break
            tau, h = moved, h2
    return tau % (2 * math.pi), h[0]


def _intersect_pair(
    a: list[float], b: list[float], tol: float = 1e-9
) -> tuple[list[tuple[float, float]], bool]:
    """``intersect_batched`` of one pair in floats: the valid points, in the order of a's
    border parameter, and whether the borders coincide.

    Parameters
    ----------
    a, b : list of 5 floats
        ``[x, y, theta, s, t]``; finite, positive semi-axes (not checked).
    tol : float
        See ``intersect_batched``.
    """
    t = _pair_terms(a, b)
    terms, scale = t[:5], t[5]
    limit = tol * scale
    if max(abs(x) for x in terms) <= limit:
        return [], True
    if _apart(*t[6:], 2.0 * limit):
        return [], False
    found = []
    for w in _pair_roots(*terms):
        if abs(abs(w) - 1.0) < _MODULUS_TOL:
            tau, g = _polish_one(terms, scale, math.atan2(w.imag, w.real))
            if abs(g) <= limit:
                found.append(tau)
    if len(found) > 1:
        found = _merge_floats(terms, scale, found, tol)
    found.sort()
    ax, ay, theta, s, t_ = a
    c, sn = math.cos(theta), math.sin(theta)
    out = []
    for tau in found:
        lx, ly = s * math.cos(tau), t_ * math.sin(tau)
        out.append((c * lx - sn * ly + ax, sn * lx + c * ly + ay))
    return out, False


def _merge_floats(
    terms: tuple[float, ...], scale: float, taus: list[float], tol: float
) -> list[float]:
    """``_merge_duplicates`` of one pair: a candidate is dropped when an earlier kept or
    dropped candidate is the same point (chord below ``_MERGE_TOL``, or below 1e-2 with
    b's implicit function within tolerance at their mid-angle)."""
    ws = [complex(math.cos(x), math.sin(x)) for x in taus]
    keep = []
    for j, wj in enumerate(ws):
        for i in range(j):
            chord = abs(wj - ws[i])
            if chord < _MERGE_TOL:
                break
            if chord < 1e-2:
                mid = ws[i] + wj
                if abs(_g3(terms, math.atan2(mid.imag, mid.real))[0]) <= tol * scale:
                    break
        else:
            keep.append(taus[j])
    return keep


def intersect_batched(
    a: ArrayLike, b: ArrayLike, tol: float = 1e-9
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """Intersection points of the borders of many ellipse pairs (the z points of eq. (5)).

    a's border ``mu_a + R_a (s_a cos tau, t_a sin tau)`` is substituted into b's implicit
    equation ``(p - mu_b)^T A_b (p - mu_b) - 1 = 0``; with ``w = exp(i tau)`` this is a
    quartic in ``w`` whose roots for all pairs come from one stack of 4x4 companion
    matrices. Roots near the unit circle give ``tau = angle(w)``, polished by Newton steps
    on the real equation, verified, and merged when they repeat (a tangency is one point).

    Up to ``_FLOAT_PAIRS`` pairs are solved one by one in floats instead: the same terms,
    rounds and verification, the quartic's roots in closed form where they pass a
    backward-error check (else the companion eigenvalues), and no quartic at all for pairs
    that provably have no crossing (apart, or one inside the other). Both paths give the
    same counts; points agree to rounding, tangent points to about sqrt(eps), and which
    of two nearly coincident candidates stands for a tangency may differ.

    Parameters
    ----------
    a, b : array_like, shape (..., 5)
        Ellipse arrays, broadcast against each other; pairs are ``(a[i], b[i])``. Only the
        shape is checked (this is the controller's hot path): values must be finite with
        positive semi-axes.
    tol : float
        Relative tolerance on b's normalised implicit function (about twice the distance to
        b's border over b's size): points are accepted where it is within ``tol``, and
        borders whose quartic vanishes to within ``tol`` are coincident.

    Returns
    -------
    points : ndarray, shape (..., 4, 2)
        Intersection points; the valid ones first, ordered along a's border; the others 0.
    valid : ndarray of bool, shape (..., 4)
        Which entries of ``points`` are intersection points (z = ``valid.sum(-1)``).
    coincident : ndarray of bool, shape (...)
        Borders that are the same curve (z = infinity); their ``valid`` is all False.
    """
    a_arr, b_arr = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a_arr.shape != b_arr.shape:
        a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    _ellipse_array(a_arr)
    lead = a_arr.shape[:-1]
    a_flat, b_flat = a_arr.reshape(-1, 5), b_arr.reshape(-1, 5)
    n = len(a_flat)
    if n <= _FLOAT_PAIRS:
        return _intersect_few(a_flat, b_flat, tol, lead)
    near = bounding_circles_overlap(a_flat, b_flat)
    if near.all():  # the controller passes only pairs that passed this test
        points, valid, coincident = _solve_pairs(a_flat, b_flat, tol)
    else:
        points = np.zeros((n, 4, 2))
        valid = np.zeros((n, 4), dtype=bool)
        coincident = np.zeros(n, dtype=bool)
        near = np.flatnonzero(near)
        if len(near):
            points[near], valid[near], coincident[near] = _solve_pairs(
                a_flat[near], b_flat[near], tol
            )
    return points.reshape(*lead, 4, 2), valid.reshape(*lead, 4), coincident.reshape(lead)


def _intersect_few(
    a: FloatArray, b: FloatArray, tol: float, lead: tuple[int, ...]
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """``intersect_batched`` of at most ``_FLOAT_PAIRS`` flat pairs, one by one in floats."""
    n = len(a)
    points = np.zeros((n, 4, 2))
    valid = np.zeros((n, 4), dtype=bool)
    coincident = np.zeros(n, dtype=bool)
    for k, (ea, eb) in enumerate(zip(a.tolist(), b.tolist(), strict=True)):
        # bounding_circles_overlap, with its slack
        dx, dy = ea[0] - eb[0], ea[1] - eb[1]
        if math.sqrt(dx * dx + dy * dy) > (max(ea[3], ea[4]) + max(eb[3], eb[4])) * (1.0 + 1e-9):
            continue
        found, coincident[k] = _intersect_pair(ea, eb, tol)
        if found:
            points[k, :len(found)] = found
            valid[k, :len(found)] = True
    return points.reshape(*lead, 4, 2), valid.reshape(*lead, 4), coincident.reshape(lead)


@dataclass(frozen=True, eq=False)
class Intersection:
    """Where two ellipse borders meet.

    Attributes
    ----------
    points : ndarray, shape (k, 2)
        The k in 0..4 intersection points, ordered along the first ellipse's border; a
        tangency counts once. Empty (0, 2) when ``coincident``.
    coincident : bool
        The borders are the same curve (the paper's z = infinity).
    """

    points: FloatArray
    coincident: bool

    @property
    def count(self) -> int:
        """Number of intersection points (0 when coincident)."""
        return len(self.points)

    @property
    def z(self) -> float:
        """The paper's z: the number of points, or infinity for coincident borders."""
        return math.inf if self.coincident else float(self.count)


def intersect(a: Ellipse, b: Ellipse, tol: float = 1e-9) -> Intersection:
    """Intersection of the borders of two ellipses; one pair of ``intersect_batched``.

    Parameters
    ----------
    a, b : Ellipse
    tol : float
        See ``intersect_batched``.

    Returns
    -------
    Intersection
    """
    points, valid, coincident = intersect_batched(a.as_array()[None], b.as_array()[None], tol)
    pts = points[0][valid[0]].copy()
    pts.setflags(write=False)
    return Intersection(points=pts, coincident=bool(coincident[0]))


# ---------------------------------------------------------------------------------------
# Overlap area of the filled ellipses
# ---------------------------------------------------------------------------------------


@lru_cache(maxsize=8)
def _sunflower(n: int) -> tuple[FloatArray, FloatArray]:
    """Vogel's sunflower lattice: n points of equal area weight in the unit disk, as
    contiguous x and y components."""
    k = np.arange(n) + 0.5
    r, ang = np.sqrt(k / n), k * _GOLDEN_ANGLE
    x, y = r * np.cos(ang), r * np.sin(ang)
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def overlap_area_batched(a: ArrayLike, b: ArrayLike, n_samples: int = 1024) -> FloatArray:
    """Area of the intersection of two filled ellipses, for many pairs.

    A fixed sunflower lattice of ``n_samples`` points is mapped into the smaller of the
    two ellipses (each point weighs its area / n) and the points inside the other one are
    counted: deterministic, vectorised, exact for nested ellipses (and 0 for pairs whose
    bounding circles are apart). Otherwise the error is a share of the smaller ellipse's
    area that falls roughly like ``n_samples ** -0.75``: with 1024 samples, below 1 % of
    that area, and below 2 % of the overlap when the overlap exceeds a quarter of it.
    Up to ``_FLOAT_PAIRS`` pairs are done one by one with their coefficients in floats,
    without the lattice where the sampled ellipse is provably apart from or inside the
    other; the areas are the batch's to the last bit.

    Parameters
    ----------
    a, b : array_like, shape (..., 5)
        Broadcast against each other.
    n_samples : int
        Lattice size.

    Returns
    -------
    ndarray, shape (...)
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples must be an int >= 1, got {n_samples!r}")
    a_arr, b_arr = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a_arr.shape != b_arr.shape:
        a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    _ellipse_array(a_arr)
    lead = a_arr.shape[:-1]
    a_flat, b_flat = a_arr.reshape(-1, 5), b_arr.reshape(-1, 5)
    if len(a_flat) <= _FLOAT_PAIRS:
        return np.array([_overlap_pair(ea, eb, int(n_samples)) for ea, eb in
                         zip(a_flat.tolist(), b_flat.tolist(), strict=True)]).reshape(lead)
    out = np.zeros(len(a_flat))
    near = np.flatnonzero(bounding_circles_overlap(a_flat, b_flat))
    if not len(near):
        return out.reshape(lead)
    a_near, b_near = a_flat[near], b_flat[near]
    swap = (b_near[:, 3] * b_near[:, 4] < a_near[:, 3] * a_near[:, 4])[:, None]
    sampled, other = np.where(swap, b_near, a_near), np.where(swap, a_near, b_near)
    disk_x, disk_y = _sunflower(int(n_samples))
    chunk = max(1, (1 << 18) // int(n_samples))  # bounds memory at a few MB per chunk
    for start in range(0, len(near), chunk):
        part = slice(start, start + chunk)
        cx, cy, ux, uy, vx, vy = (
            v[:, None] for v in _affine_in_frame_of(sampled[part], other[part])
        )
        # the lattice in the other ellipse's normalised frame, in place: (P, n) buffers
        frac = _lattice_inside(cx, cy, ux, uy, vx, vy, disk_x, disk_y) / int(n_samples)
        out[near[part]] = np.pi * sampled[part, 3] * sampled[part, 4] * frac
    return out.reshape(lead)


def _overlap_pair(a: list[float], b: list[float], n_samples: int) -> float:
    """``overlap_area_batched`` of one pair, with its coefficients in floats.

    Two cases need no lattice: the sampled ellipse beyond the other's tangent
    perpendicular to the centre line (no sample inside: 0) or inside the other (every
    sample inside: its whole area); see ``_apart``.
    """
    dx, dy = a[0] - b[0], a[1] - b[1]
    reach = (max(a[3], a[4]) + max(b[3], b[4])) * (1.0 + 1e-9)
    # bounding_circles_overlap's test; a NaN anywhere counts as apart there (np.maximum
    # propagates it where Python's max may not), and so here
    if not math.sqrt(dx * dx + dy * dy) <= reach or math.isnan(a[3] + a[4] + b[3] + b[4]):
        return 0.0
    sampled, other = (b, a) if b[3] * b[4] < a[3] * a[4] else (a, b)
    # _affine_in_frame_of in floats
    ox, oy, o_theta, o_s, o_t = other
    c, s = math.cos(o_theta), math.sin(o_theta)
    dx, dy = sampled[0] - ox, sampled[1] - oy
    cx, cy = (c * dx + s * dy) / o_s, (c * dy - s * dx) / o_t
    dth = sampled[2] - o_theta
    cd, sd = math.cos(dth), math.sin(dth)
    a_s, a_t = sampled[3], sampled[4]
    ux, uy, vx, vy = a_s * cd / o_s, a_s * sd / o_t, -a_t * sd / o_s, a_t * cd / o_t
    area = math.pi * a_s * a_t
    norm_c = math.sqrt(cx * cx + cy * cy)
    if norm_c > 0.0:
        nu, nv = (cx * ux + cy * uy) / norm_c, (cx * vx + cy * vy) / norm_c
        if norm_c - math.sqrt(nu * nu + nv * nv) > 1.0 + 1e-9:
            return 0.0
    uu, vv, uv = ux * ux + uy * uy, vx * vx + vy * vy, ux * vx + uy * vy
    half = 0.5 * (uu + vv)
    if norm_c + math.sqrt(half + math.hypot(0.5 * (uu - vv), uv)) < 1.0 - 1e-9:
        return area * 1.0
    disk_x, disk_y = _sunflower(n_samples)
    return area * (_lattice_inside(cx, cy, ux, uy, vx, vy, disk_x, disk_y) / n_samples)


def _lattice_inside(cx, cy, ux, uy, vx, vy, disk_x: FloatArray, disk_y: FloatArray):
    """How many lattice points ``c + u disk_x + v disk_y`` lie inside the unit disk, along
    the last axis: the coefficients are floats (one pair) or (P, 1) columns (a batch)."""
    x = ux * disk_x
    x += cx
    x += vx * disk_y
    y = uy * disk_x
    y += cy
    y += vy * disk_y
    x *= x
    y *= y
    x += y
    return np.count_nonzero(x < 1.0, axis=-1)


# ---------------------------------------------------------------------------------------
# The scalar face
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ellipse:
    """An ellipse abstraction ``a_j`` of eq. (1): pose ``(x, y, theta)``, shape ``(s, t)``.

    Parameters
    ----------
    x, y : float
        Centre.
    theta : float
        Orientation of the local x axis (radians).
    s, t : float
        Semi-axes along the local x and y axes, > 0.

    Raises
    ------
    ValueError
        Naming the field that is not finite or not positive.
    """

    x: float
    y: float
    theta: float
    s: float
    t: float

    def __post_init__(self) -> None:
        for name in ELLIPSE_FIELDS:
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        for name in ("s", "t"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def center(self) -> FloatArray:
        """Centre ``mu``, shape (2,)."""
        return np.array([self.x, self.y])

    @property
    def area(self) -> float:
        """``pi s t``."""
        return math.pi * self.s * self.t

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest circle about the centre containing the ellipse."""
        return max(self.s, self.t)

    def as_array(self) -> FloatArray:
        """``[x, y, theta, s, t]``, shape (5,)."""
        return np.array([self.x, self.y, self.theta, self.s, self.t])

    @classmethod
    def from_array(cls, a: ArrayLike) -> Ellipse:
        """Inverse of ``as_array``; ``a`` must have shape (5,)."""
        arr = np.asarray(a, dtype=float)
        if arr.shape != (5,):
            raise ValueError(f"a must have shape (5,) ([x, y, theta, s, t]), got {arr.shape}")
        return cls(*(float(v) for v in arr))

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        coverage: float = 0.99,
        margin: float = 0.0,
        min_semi_axis: float | None = None,
    ) -> Ellipse:
        """Belta-Kumar abstraction of a set of robot positions (the paper's [1]).

        ``mu`` is the mean; ``theta`` (the major axis, folded into (-pi/2, pi/2]; 0 when the
        spread is isotropic) and the variances ``lambda_1 >= lambda_2`` come from the
        eigendecomposition of the second-moment matrix ``(1/N) sum (q - mu)(q - mu)^T``;
        ``s = sqrt(c lambda_1)``, ``t = sqrt(c lambda_2)`` with ``c = -2 ln(1 - coverage)``.
        Each axis is then raised to at least ``min_semi_axis`` (this gives one robot, or
        coincident or collinear robots, a valid ellipse), and finally both axes are scaled
        by one common factor >= 1, where needed, so that every point has
        ``phi <= -margin``, with a relative slack of 1e-9 that makes it strict.

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Finite positions, N >= 1.
        coverage : float
            Gaussian coverage ``P`` in (0, 1); 0.99 gives ``c = 9.21``.
        margin : float
            Required inside clearance, >= 0 (e.g. robot radius plus a buffer).
        min_semi_axis : float, optional
            Smallest semi-axis before the enlargement, > 0; default ``max(margin, 1e-3)``
            (an absolute length, in the units of ``points``).

        Returns
        -------
        Ellipse

        Raises
        ------
        ValueError
            Naming ``points``, ``coverage``, ``margin`` or ``min_semi_axis``.
        """
        p = _check_points(points)
        c, margin, min_semi_axis = _abstraction_args(coverage, margin, min_semi_axis)
        return cls.from_array(_abstraction(p, c, margin, min_semi_axis))

    def to_local(self, points: ArrayLike) -> FloatArray:
        """``psi(q)`` of points (..., 2)."""
        return to_local(points, self.center, self.theta)

    def radial_distance(self, points: ArrayLike) -> FloatArray:
        """``phi`` of points (..., 2); negative inside (see ``radial_distance_local``)."""
        return radial_distance_local(self.to_local(points), self.s, self.t)

    def radial_distance_gradient(self, points: ArrayLike) -> FloatArray:
        """World-frame ``grad phi`` at points (..., 2); zero at the centre."""
        return radial_distance_gradient(points, self.as_array())

    def potential(self, points: ArrayLike, gamma: float) -> FloatArray:
        """Eq. (2), ``exp(-gamma phi^2)``, at points (..., 2)."""
        return potential(points, self.as_array(), gamma)

    def potential_gradient(self, points: ArrayLike, gamma: float) -> FloatArray:
        """World-frame gradient of eq. (2) at points (..., 2)."""
        return potential_gradient(points, self.as_array(), gamma)

    def contains(self, points: ArrayLike) -> BoolArray:
        """Strictly inside (``phi < 0``), for points (..., 2)."""
        return inside(points, self.as_array())

    def boundary(self, n: int = 64) -> FloatArray:
        """``n`` points on the border, evenly spaced in the parameter, shape (n, 2)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be an int >= 1, got {n!r}")
        tau = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
        local = np.stack([self.s * np.cos(tau), self.t * np.sin(tau)], axis=-1)
        return to_world_vectors(local, self.theta) + self.center

    def translated(self, dx: float, dy: float) -> Ellipse:
        """The same ellipse moved by ``(dx, dy)``."""
        return replace(self, x=self.x + dx, y=self.y + dy)

    def overlap_area(self, other: Ellipse, n_samples: int = 1024) -> float:
        """Area of the intersection with ``other`` (see ``overlap_area_batched``)."""
        return float(overlap_area_batched(self.as_array(), other.as_array(), n_samples))

    def intersect(self, other: Ellipse, tol: float = 1e-9) -> Intersection:
        """Intersection of the two borders (see ``intersect``)."""
        return intersect(self, other, tol)
