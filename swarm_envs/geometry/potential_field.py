"""The signed radial distance ``phi`` to an ellipse's border and the bowl potential of
eq. (2), ``f = exp(-gamma phi^2)``, with their gradients: local-frame kernels and their
world-frame faces over ellipse arrays (broadcast as described in ``geometry``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs.geometry.frames import (
    BoolArray,
    FloatArray,
    _ellipse_array,
    _local_of,
    _pack,
    _rotate_components,
)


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
