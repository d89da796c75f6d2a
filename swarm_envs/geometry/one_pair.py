"""Intersection of two ellipse borders for one pair in Python floats.

At G = 2 the controller intersects one pair per step, and a handful at small G: a numpy
batch of one costs its ~60 calls. ``_intersect_pair`` is the computation of ``quartic``
for one pair in Python floats: the same terms, the quartic's roots in closed form
(Ferrari) checked against the quartic's coefficients (the companion eigenvalues where the
check fails), the same Newton rounds, verification and merge. Before the quartic, three
sufficient tests in b's normalised frame prove that no point of a's border can pass the
verification (the borders are apart, or one inside the other), so the result is the
batched path's without solving anything.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_envs.geometry.quartic import (
    _DEGREE_TOL,
    _FLAT_TOL,
    _MERGE_TOL,
    _MODULUS_TOL,
    _NEWTON_STEPS,
    _STEP_TOL,
    _quartic_roots,
)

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
    roots = [_newton_on_quartic(w, b3, b2, b1, b0) for w in roots]
    return roots if _rebuilds(roots, b3, b2, b1, b0) else None


def _newton_on_quartic(w: complex, b3: complex, b2: complex, b1: complex, b0: complex
                       ) -> complex:
    """Up to 3 Newton steps from ``w`` on ``w^4 + b3 w^3 + b2 w^2 + b1 w + b0``, each taken
    only where it lowers the residual."""
    for _ in range(3):
        f = (((w + b3) * w + b2) * w + b1) * w + b0
        df = ((4.0 * w + 3.0 * b3) * w + 2.0 * b2) * w + b1
        if df == 0:
            break
        moved = w - f / df
        if abs((((moved + b3) * moved + b2) * moved + b1) * moved + b0) >= abs(f):
            break
        w = moved
    return w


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


def intersect_pair(
    a: list[float], b: list[float], tol: float = 1e-9
) -> tuple[list[tuple[float, float]], bool]:
    """``intersect_batched`` of one pair in floats: the valid points, in the order of a's
    border parameter, and whether the borders coincide (the group controller's path for a
    single close pair, which a batch of one costs more than).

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


_intersect_pair = intersect_pair  # the name the tests and the batched path use
