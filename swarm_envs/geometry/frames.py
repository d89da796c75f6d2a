"""Frames and ellipse arrays: the conventions every geometry function shares.

An ellipse has centre ``mu = (x, y)``, orientation ``theta``, semi-axis ``s`` along its local
x axis and ``t`` along its local y axis (the abstraction ``a_j = (g_j, p_j)`` of eq. (1)).
In array form an ellipse is a float64 array of shape ``(..., 5)`` with columns
``[x, y, theta, s, t]``. ``psi(q) = R(theta)^T (q - mu)`` maps world points to the local
frame; a local vector goes back to the world by ``R(theta)`` alone.

The array functions here run every step on (N,) or (N, G) points, so they work on the x
and y components separately: no (..., 2) temporaries but the result, and cos/sin of each
angle taken once even where a function goes to the local frame and back.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ELLIPSE_FIELDS = ("x", "y", "theta", "s", "t")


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


def _ellipse_array(ellipses: ArrayLike) -> FloatArray:
    e = np.asarray(ellipses, dtype=float)
    if e.shape[-1:] != (5,):
        raise ValueError(
            f"ellipses must have a last dimension of 5 ([x, y, theta, s, t]), got shape {e.shape}"
        )
    return e


def squash_ellipses(ellipses: ArrayLike, factors: ArrayLike) -> FloatArray:
    """The image of each ellipse under the scaling ``diag(k_x, k_y)`` of the world axes
    about its centre: the ellipse of the points ``mu + diag(k) (q - mu)`` for ``q`` in it.

    Its bounding box's half-widths are the ellipse's times ``k`` and its area is the
    ellipse's times ``k_x k_y``. ``theta`` moves by at most pi/4 and ``s`` stays the
    semi-axis nearer its direction, so the result is continuous in ``k``; ``k = (1, 1)``
    gives the ellipse back to rounding.

    Parameters
    ----------
    ellipses : array_like, shape (..., 5)
    factors : array_like, shape (..., 2)
        ``(k_x, k_y)``, each > 0.

    Returns
    -------
    ndarray, shape (..., 5)
    """
    e = _ellipse_array(ellipses)
    k = np.asarray(factors, dtype=float)
    if k.shape[-1:] != (2,) or not np.all(k > 0.0):
        raise ValueError(f"factors must be (..., 2) and > 0, got shape {k.shape}")
    c, s = np.cos(e[..., 2]), np.sin(e[..., 2])
    # A = diag(k) R(theta) diag(s, t) maps the unit disc onto the image; P = A A^T
    a11, a12 = k[..., 0] * e[..., 3] * c, -k[..., 0] * e[..., 4] * s
    a21, a22 = k[..., 1] * e[..., 3] * s, k[..., 1] * e[..., 4] * c
    return _from_shape_matrix(e, a11 * a11 + a12 * a12, a11 * a21 + a12 * a22,
                              a21 * a21 + a22 * a22)


def ellipse_support(ellipses: ArrayLike, directions: ArrayLike) -> FloatArray:
    """The support function: the largest ``m . (q - mu)`` over each ellipse's points
    ``q`` for a unit direction ``m``, ``sqrt((s u)^2 + (t v)^2)`` with ``(u, v) = R^T m``.

    Parameters
    ----------
    ellipses : array_like, shape (..., 5)
    directions : array_like, shape (..., 2)
        Unit vectors, broadcast against ``ellipses[..., :2]``.

    Returns
    -------
    ndarray, shape (...)
    """
    e = _ellipse_array(ellipses)
    m = np.asarray(directions, dtype=float)
    c, s = np.cos(e[..., 2]), np.sin(e[..., 2])
    u = m[..., 0] * c + m[..., 1] * s
    v = m[..., 1] * c - m[..., 0] * s
    su, tv = e[..., 3] * u, e[..., 4] * v
    return np.sqrt(su * su + tv * tv)


def flatten_ellipses(ellipses: ArrayLike, normals: ArrayLike, room: ArrayLike
                     ) -> FloatArray:
    """Each ellipse flattened against walls of unit normals ``n_w``, one after the
    other, until its support along each is at most ``room_w``: the largest
    ``n_w . (mu - q)`` over its points ``q``, the depth it reaches towards the wall
    (``room_w <= 0`` flattens it to a 1e-9 sliver).

    With ``P = R diag(s^2, t^2) R^T`` (the ellipse is ``(q - mu)^T P^-1 (q - mu) <= 1``),
    a wall the ellipse reaches past, support ``h = sqrt(n^T P n) > room``, takes it to
    ``P' = P - (1 - k^2) P n n^T P / (n^T P n)`` with ``k = room / h``: the image under
    ``T = I - (1 - k) P n n^T / (n^T P n)``, which moves each point towards the diameter
    ``n . (q - mu) = 0`` along the direction conjugate to it, ``P n``. Its support is
    ``h'(m)^2 = h(m)^2 - (1 - k^2) (m^T P n)^2 / (n^T P n)``: ``k h`` along ``n`` and no
    more than before along any direction, so flattening against one wall never takes the
    ellipse closer to another, and the result lies inside the ellipse. Each wall scales
    the area by its ``k``. Along a principal axis a wall is a ``squash_ellipses``. An
    ellipse no wall touches is returned bit for bit.

    Parameters
    ----------
    ellipses : array_like, shape (..., 5)
    normals : array_like, shape (..., W, 2)
        Unit vectors, pointing from the wall towards the ellipse's centre.
    room : array_like, shape (..., W)
        The largest support allowed along each; ``inf`` for a wall that is not there.

    Returns
    -------
    ndarray, shape (..., 5)
    """
    e = _ellipse_array(ellipses)
    n = np.asarray(normals, dtype=float)
    room = np.asarray(room, dtype=float)
    if n.shape[-1:] != (2,) or n.shape[:-1] != room.shape or n.shape[:-2] != e.shape[:-1]:
        raise ValueError(f"normals (..., W, 2) and room (..., W) must match ellipses "
                         f"(..., 5), got {n.shape}, {room.shape} and {e.shape}")
    c, s = np.cos(e[..., 2]), np.sin(e[..., 2])
    s2, t2 = e[..., 3] ** 2, e[..., 4] ** 2
    p00, p01, p11 = s2 * c * c + t2 * s * s, (s2 - t2) * c * s, s2 * s * s + t2 * c * c
    touched = np.zeros(e.shape[:-1], dtype=bool)
    for w in range(room.shape[-1]):
        nx, ny, lim = n[..., w, 0], n[..., w, 1], room[..., w]
        # P n and the squared support n^T P n
        w0, w1 = p00 * nx + p01 * ny, p01 * nx + p11 * ny
        h2 = w0 * nx + w1 * ny
        hit = (lim < 0.0) | (lim * lim < h2)
        if not hit.any():
            continue
        k2 = np.clip(lim / np.sqrt(np.maximum(h2, 1e-300)), 1e-9, 1.0) ** 2
        cut = np.where(hit, (1.0 - k2) / np.maximum(h2, 1e-300), 0.0)
        p00, p01, p11 = p00 - cut * w0 * w0, p01 - cut * w0 * w1, p11 - cut * w1 * w1
        touched |= hit
    if not touched.any():
        return np.array(e, dtype=float)
    out = _from_shape_matrix(e, p00, p01, p11)
    out[~touched] = e[~touched]
    return out


def _from_shape_matrix(e: FloatArray, p00: FloatArray, p01: FloatArray, p11: FloatArray
                       ) -> FloatArray:
    """``e`` with the axes and orientation of the ellipse ``q^T P^-1 q <= 1`` about its
    centre, ``P = [[p00, p01], [p01, p11]]``: of the two principal directions the one
    within pi/4 of ``e``'s theta (modulo pi), so that the result is continuous in P."""
    major = 0.5 * np.arctan2(2.0 * p01, p00 - p11)
    turn = (major - e[..., 2] + np.pi / 4) % (np.pi / 2) - np.pi / 4
    theta = e[..., 2] + turn
    u, v = np.cos(theta), np.sin(theta)
    out = np.array(e, dtype=float)
    out[..., 2] = theta
    out[..., 3] = np.sqrt(np.maximum(u * u * p00 + 2.0 * u * v * p01 + v * v * p11, 0.0))
    out[..., 4] = np.sqrt(np.maximum(v * v * p00 - 2.0 * u * v * p01 + u * u * p11, 0.0))
    return out


def _flat_pairs(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Two ellipse arrays broadcast against each other, as flat (P, 5) rows of the pairs
    ``(a[i], b[i])``, and the leading shape to give the results back."""
    a_arr, b_arr = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a_arr.shape != b_arr.shape:
        a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    _ellipse_array(a_arr)
    return a_arr.reshape(-1, 5), b_arr.reshape(-1, 5), a_arr.shape[:-1]


def _local_of(points: ArrayLike, e: FloatArray) -> tuple[FloatArray, ...]:
    """``_local_components`` of points against a checked ellipse array."""
    return _local_components(points, e[..., 0], e[..., 1], e[..., 2])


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
