"""The abstraction of a group from its robots' positions (Belta & Kumar 2004, the paper's
[1]): mean, second-moment ellipse at a Gaussian coverage, minimum size, and a common
enlargement until every robot is inside by a margin."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs import validation
from swarm_envs.geometry.frames import FloatArray, to_local
from swarm_envs.geometry.potential_field import _border_distance

# Relative inflation that turns "inside by exactly margin" into "strictly inside".
_STRICT = 1e-9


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
    coverage = validation.real("coverage", coverage, low=0.0, high=1.0, low_open=True,
                               high_open=True)
    return -2.0 * math.log1p(-coverage)


def _check_points(points: ArrayLike) -> FloatArray:
    p = validation.real_array("points", points, (None, 2), row="point")
    if p.shape[0] < 1:
        raise ValueError(f"points must hold at least one point, got shape {p.shape}")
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
    margin = validation.real("margin", margin, low=0.0)
    if min_semi_axis is None:
        min_semi_axis = max(margin, 1e-3)
    min_semi_axis = validation.positive("min_semi_axis", min_semi_axis)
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
    n_groups = validation.integer("n_groups", n_groups, low=1)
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
