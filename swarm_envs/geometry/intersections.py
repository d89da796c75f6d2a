"""Where two ellipse borders meet (the z points of eq. (5)): the batched entry point, which
solves up to ``_FLOAT_PAIRS`` pairs one by one in floats (``one_pair``) and more in one
numpy batch (``quartic``), and the scalar ``intersect``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs.geometry.frames import (
    BoolArray,
    FloatArray,
    _flat_pairs,
    bounding_circles_overlap,
)
from swarm_envs.geometry.one_pair import _FLOAT_PAIRS, _intersect_pair
from swarm_envs.geometry.quartic import _solve_pairs

if TYPE_CHECKING:
    from swarm_envs.geometry.ellipses import Ellipse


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
    a_flat, b_flat, lead = _flat_pairs(a, b)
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
