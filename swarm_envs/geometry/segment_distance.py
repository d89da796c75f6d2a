"""The radial distance of a wall segment to an ellipse's border, and its gradient with
respect to the ellipse: the paper's ``phi`` against an obstacle (docs/design.md section
5.6), the start of a group-level obstacle term in the spirit of eq. (5)-(7).

For an ellipse ``a = [x, y, theta, s, t]`` and a segment ``[p0, p1]``,

    d(a) = min_{p in [p0, p1]} phi_a(p)

the smallest signed radial distance of the segment's points: negative when the segment
enters the ellipse (its depth along the ray from the centre), zero when it touches the
border, positive when it is apart. The minimiser ``p*`` is found on a grid of the segment
and refined by golden-section search in the grid cell around the best node
(``segment_radial_distance``, pairs); ``segment_radial_distances`` finds it for every
ellipse against every segment at once, on nested grids (the observations' wall entries). By the
envelope theorem (the constraint ``p in [p0, p1]`` does not depend on ``a``) the gradient
of ``d`` is the partial gradient of ``phi_a(p*)`` at fixed ``p*``: with ``q = R^T (p* -
mu) = (u, v)``, ``r = |q|``, ``rho = sqrt(u^2/s^2 + v^2/t^2)`` and ``grad_q phi`` of
``radial_distance_gradient_local``,

    dd/dmu    = -R grad_q phi
    dd/dtheta = grad_q phi . (v, -u)
    dd/ds     = -r u^2 / (s^3 rho^3),   dd/dt = -r v^2 / (t^3 rho^3)

valid where the minimiser is unique (almost everywhere).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs.geometry.frames import FloatArray
from swarm_envs.geometry.potential_field import (
    radial_distance_gradient_local,
    radial_distance_local,
)

_GRID = 33
_GOLDEN_STEPS = 40
_INV_PHI = (np.sqrt(5.0) - 1.0) / 2.0


def _local(ellipses: FloatArray, points: FloatArray) -> FloatArray:
    """Points (M, K, 2) in the local frames of ellipses (M, 5)."""
    c, s = np.cos(ellipses[:, 2])[:, None], np.sin(ellipses[:, 2])[:, None]
    dx = points[..., 0] - ellipses[:, 0, None]
    dy = points[..., 1] - ellipses[:, 1, None]
    return np.stack([c * dx + s * dy, c * dy - s * dx], axis=-1)


def _phi_along(ellipses: FloatArray, p0: FloatArray, p1: FloatArray,
               tau: FloatArray) -> FloatArray:
    """phi of the points ``p0 + tau (p1 - p0)``, tau (M, K), against ellipses (M, 5)."""
    pts = p0[:, None, :] + tau[..., None] * (p1 - p0)[:, None, :]
    q = _local(ellipses, pts)
    return radial_distance_local(q, ellipses[:, 3, None], ellipses[:, 4, None])


def segment_radial_distance(
    ellipses: ArrayLike, segments: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """``d = min_{p in segment} phi(p)`` for M (ellipse, segment) pairs.

    Parameters
    ----------
    ellipses : (M, 5) rows ``[x, y, theta, s, t]``.
    segments : (M, 2, 2) end points ``[[x0, y0], [x1, y1]]``.

    Returns
    -------
    (M,) distances and the (M, 2) minimising points ``p*``.
    """
    e = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if len(e) != len(seg):
        raise ValueError(f"segments: {len(seg)} segments for {len(e)} ellipses")
    p0, p1 = seg[:, 0], seg[:, 1]
    m = len(e)
    grid = np.broadcast_to(np.linspace(0.0, 1.0, _GRID), (m, _GRID))
    best = np.argmin(_phi_along(e, p0, p1, grid), axis=1)
    h = 1.0 / (_GRID - 1)
    lo = np.maximum(best - 1, 0) * h
    hi = np.minimum(best + 1, _GRID - 1) * h
    # golden-section search on [lo, hi]: phi is smooth there away from the centre
    a = hi - _INV_PHI * (hi - lo)
    b = lo + _INV_PHI * (hi - lo)
    fa = _phi_along(e, p0, p1, a[:, None])[:, 0]
    fb = _phi_along(e, p0, p1, b[:, None])[:, 0]
    for _ in range(_GOLDEN_STEPS):
        left = fa < fb  # the minimum lies in [lo, b]
        hi = np.where(left, b, hi)
        lo = np.where(left, lo, a)
        a_new = np.where(left, hi - _INV_PHI * (hi - lo), b)
        b_new = np.where(left, a, lo + _INV_PHI * (hi - lo))
        f_new = _phi_along(e, p0, p1, np.where(left, a_new, b_new)[:, None])[:, 0]
        fa, fb = np.where(left, f_new, fb), np.where(left, fa, f_new)
        a, b = a_new, b_new
    tau = np.stack([lo, hi, (lo + hi) / 2.0, np.zeros(m), np.ones(m)], axis=1)
    values = _phi_along(e, p0, p1, tau)
    k = np.argmin(values, axis=1)
    tau_star = tau[np.arange(m), k]
    return values[np.arange(m), k], p0 + tau_star[:, None] * (p1 - p0)


def segment_radial_distance_gradient(
    ellipses: ArrayLike, segments: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """``d`` of ``segment_radial_distance`` and its (M, 5) gradient with respect to the
    ellipse ``[x, y, theta, s, t]`` (see the module docstring)."""
    e = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    d, p = segment_radial_distance(e, segments)
    q = _local(e, p[:, None, :])[:, 0]
    s, t = e[:, 3], e[:, 4]
    g = radial_distance_gradient_local(q, s, t)  # (M, 2), local frame
    c, sn = np.cos(e[:, 2]), np.sin(e[:, 2])
    grad = np.empty((len(e), 5))
    # d/dmu = -R grad_q phi
    grad[:, 0] = -(c * g[:, 0] - sn * g[:, 1])
    grad[:, 1] = -(sn * g[:, 0] + c * g[:, 1])
    u, v = q[:, 0], q[:, 1]
    grad[:, 2] = g[:, 0] * v - g[:, 1] * u
    r = np.hypot(u, v)
    rho = np.hypot(u / s, v / t)
    with np.errstate(divide="ignore", invalid="ignore"):
        grad[:, 3] = np.where(rho > 0, -r * u * u / (s**3 * rho**3), 0.0)
        grad[:, 4] = np.where(rho > 0, -r * v * v / (t**3 * rho**3), 0.0)
    return d, grad


def point_segment_distance(points: ArrayLike, segments: ArrayLike
                           ) -> tuple[FloatArray, FloatArray]:
    """Euclidean distances (N, S) of points (N, 2) to segments (S, 2, 2), and the (N, S, 2)
    vectors from each segment's nearest point to the point."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    segments = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    p0 = segments[:, 0]
    edge = segments[:, 1] - p0                                   # (S, 2)
    rel = points[:, None, :] - p0[None, :, :]                    # (N, S, 2)
    length2 = np.maximum(np.sum(edge * edge, axis=1), 1e-300)
    t = np.clip((rel[..., 0] * edge[:, 0] + rel[..., 1] * edge[:, 1]) / length2, 0.0, 1.0)
    away = rel - t[..., None] * edge[None, :, :]
    return np.sqrt(away[..., 0] ** 2 + away[..., 1] ** 2), away


#: Points per level of ``segment_radial_distances``' nested grids: 65 along the segment,
#: then 17 across the best node's two cells, three times (a resolution of 1/32768 of it).
_WALL_GRIDS = (65, 17, 17, 17)
_WALL_GRID_NODES = tuple(np.linspace(0.0, 1.0, k) for k in _WALL_GRIDS)


def _phi_along_frames(tau: FloatArray, frame: list[FloatArray], centre: FloatArray
                      ) -> FloatArray:
    """``phi = r - r / rho`` (eq. (2)'s radial distance, ``geometry.radial_distance``) of
    the points ``tau`` (G, S, k) along segments given in their ellipses' frames
    (``segment_radial_distances``' ``frame``); ``-min(s, t)`` at a centre. Call it
    under ``np.errstate(divide="ignore", invalid="ignore")``."""
    u0, v0, eu, ev, ua, vb, eua, evb = frame
    x = tau * eu
    x += u0
    y = tau * ev
    y += v0
    r = np.sqrt(x * x + y * y)
    np.multiply(tau, eua, out=x)
    x += ua
    np.multiply(tau, evb, out=y)
    y += vb
    rho = np.sqrt(x * x + y * y)
    phi = r - r / rho  # (the caller silences rho = 0's warnings)
    if not rho.all():
        at = rho == 0.0
        phi[at] = -np.broadcast_to(centre, phi.shape)[at]
    return phi


def segment_radial_distances(ellipses: ArrayLike, segments: ArrayLike
                             ) -> tuple[FloatArray, FloatArray]:
    """``segment_radial_distance`` of every ellipse (G, 5) against every segment
    (S, 2, 2) at once: (G, S) distances ``d = min over the segment of phi`` and the (G, S,
    2) points where they are reached. Call it under ``np.errstate(divide="ignore",
    invalid="ignore")`` (a point at an ellipse's centre, a non-finite ellipse).

    The same minimum, found on nested grids instead of by golden-section search: the
    best node of 65 along the segment, then 17 points across its two neighbouring
    cells, three times. Each level is one array evaluation of ``phi`` over all (G, S,
    k) points, in the ellipses' frames computed once, where the golden-section search
    makes some 45 small evaluations: 214 to 229 against 2,102 to 2,332 us for 22 pairs
    (2 ellipses, 11 segments), side by side on 2 shared cores at load average 2.0. On
    44,000 random pairs the two agree to 5e-5 m but for 2, where this finds the lower
    minimum, by 3 and 14 mm (the one a 200,001-point sampling of the segment finds)."""
    ellipses = np.asarray(ellipses, dtype=float)
    segments = np.asarray(segments, dtype=float)
    g, s = len(ellipses), len(segments)
    p0 = segments[:, 0]
    edge = segments[:, 1] - p0
    # the segments in each ellipse's frame, once: (G, S) start points and edges, also
    # divided by the semi-axes for rho; each level then only walks along them
    c, sn = np.cos(ellipses[:, 2])[:, None], np.sin(ellipses[:, 2])[:, None]
    dx, dy = p0[:, 0] - ellipses[:, 0, None], p0[:, 1] - ellipses[:, 1, None]
    u0, v0 = c * dx + sn * dy, c * dy - sn * dx
    eu, ev = c * edge[:, 0] + sn * edge[:, 1], c * edge[:, 1] - sn * edge[:, 0]
    a, b = ellipses[:, 3, None], ellipses[:, 4, None]
    frame = [x[..., None] for x in (u0, v0, eu, ev, u0 / a, v0 / b, eu / a, ev / b)]
    centre = np.minimum(a, b)[..., None]
    lo = np.zeros((g, s))
    width = np.ones((g, s))
    for grid in _WALL_GRID_NODES:
        tau = lo[..., None] + width[..., None] * grid  # (G, S, k)
        phi = _phi_along_frames(tau, frame, centre)
        cell = width / (len(grid) - 1)
        t_best = lo + cell * np.argmin(phi, axis=2)
        lo = np.maximum(t_best - cell, 0.0)
        width = np.minimum(t_best + cell, 1.0) - lo
    d = phi.min(axis=2)
    return d, p0 + t_best[..., None] * edge
