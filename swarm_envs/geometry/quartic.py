"""Intersection of two ellipse borders as a quartic in ``w = exp(i tau)``: the numpy batch.

a's border ``mu_a + R_a (s_a cos tau, t_a sin tau)`` substituted into b's implicit equation
is a trigonometric polynomial ``g(tau)`` of degree 2, and ``w^2 g`` a quartic in ``w``.
The controller calls the intersection every step on a handful of pairs (1 at G = 2, at
most 28 at G = 8), where the cost is the count of numpy calls, not their size. Up to
``_FLOAT_PAIRS`` pairs are solved one by one in Python floats (``one_pair``); larger
batches by the numpy functions here, which share one (5, P) array of trigonometric terms,
build the companion matrices from a template, stop the Newton iterations at their fixed
point and skip the merge of duplicate roots when no two valid roots are close.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm_envs.geometry.frames import BoolArray, FloatArray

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

# Sub-diagonal of the 4x4 companion matrix; the last column is filled per pair.
_COMPANION = np.eye(4, k=-1, dtype=complex)
# [j, i]: i < j, the candidates earlier than j
_EARLIER = np.tril(np.ones((4, 4), dtype=bool), k=-1)
_OFF_DIAGONAL = ~np.eye(4, dtype=bool)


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
