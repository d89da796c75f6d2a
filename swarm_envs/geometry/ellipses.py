"""``Ellipse``: the scalar face over the array functions of ``geometry``."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs import validation
from swarm_envs.geometry.abstraction import _abstraction, _abstraction_args, _check_points
from swarm_envs.geometry.frames import (
    ELLIPSE_FIELDS,
    BoolArray,
    FloatArray,
    to_local,
    to_world_vectors,
)
from swarm_envs.geometry.intersections import Intersection, intersect
from swarm_envs.geometry.overlap import overlap_area_batched
from swarm_envs.geometry.potential_field import (
    inside,
    potential,
    potential_gradient,
    radial_distance_gradient,
    radial_distance_local,
)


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
            check = validation.positive if name in ("s", "t") else validation.real
            object.__setattr__(self, name, check(name, getattr(self, name)))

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
        n = validation.integer("n", n, low=1)
        tau = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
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
