"""Area of the intersection of two filled ellipses, for many pairs (the overlap metric and
the groups' overlap reward): a sunflower lattice mapped into the smaller ellipse."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from swarm_envs import validation
from swarm_envs.geometry.frames import (
    FloatArray,
    _flat_pairs,
    _local_components,
    bounding_circles_overlap,
)
from swarm_envs.geometry.one_pair import _FLOAT_PAIRS

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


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
    n_samples = validation.integer("n_samples", n_samples, low=1)
    a_flat, b_flat, lead = _flat_pairs(a, b)
    if len(a_flat) <= _FLOAT_PAIRS:
        return np.array([_overlap_pair(ea, eb, n_samples) for ea, eb in
                         zip(a_flat.tolist(), b_flat.tolist(), strict=True)]).reshape(lead)
    out = np.zeros(len(a_flat))
    near = np.flatnonzero(bounding_circles_overlap(a_flat, b_flat))
    if not len(near):
        return out.reshape(lead)
    a_near, b_near = a_flat[near], b_flat[near]
    swap = (b_near[:, 3] * b_near[:, 4] < a_near[:, 3] * a_near[:, 4])[:, None]
    sampled, other = np.where(swap, b_near, a_near), np.where(swap, a_near, b_near)
    coef = _affine_in_frame_of(sampled, other)
    area = np.pi * sampled[:, 3] * sampled[:, 4]
    # the cases that need no lattice, as _overlap_pair decides them: the lattice would
    # count no sample or every sample inside, so its areas are these to the last bit
    apart, inside = _apart_or_inside(*coef)
    out[near[inside]] = area[inside]
    rest = np.flatnonzero(~(apart | inside))
    if not len(rest):
        return out.reshape(lead)
    disk_x, disk_y = _sunflower(n_samples)
    chunk = max(1, (1 << 18) // n_samples)  # bounds memory at a few MB per chunk
    for start in range(0, len(rest), chunk):
        part = rest[start:start + chunk]
        cx, cy, ux, uy, vx, vy = (v[part, None] for v in coef)
        # the lattice in the other ellipse's normalised frame, in place: (P, n) buffers
        frac = _lattice_inside(cx, cy, ux, uy, vx, vy, disk_x, disk_y) / n_samples
        out[near[part]] = area[part] * frac
    return out.reshape(lead)


def _apart_or_inside(cx: FloatArray, cy: FloatArray, ux: FloatArray, uy: FloatArray,
                     vx: FloatArray, vy: FloatArray) -> tuple[np.ndarray, np.ndarray]:
    """(P,) whether the sampled ellipse ``c + U d_x + V d_y`` (d in the unit disk) lies
    beyond the unit disk's tangent perpendicular to ``c`` (apart), or inside the unit
    disk: ``_overlap_pair``'s two shortcuts, with its margins, on arrays."""
    norm_c = np.sqrt(cx * cx + cy * cy)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = (cx * ux + cy * uy) / norm_c
        nv = (cx * vx + cy * vy) / norm_c
    apart = (norm_c > 0.0) & (norm_c - np.sqrt(nu * nu + nv * nv) > 1.0 + 1e-9)
    uu, vv, uv = ux * ux + uy * uy, vx * vx + vy * vy, ux * vx + uy * vy
    inside = norm_c + np.sqrt(0.5 * (uu + vv) + np.hypot(0.5 * (uu - vv), uv)) < 1.0 - 1e-9
    return apart, inside & ~apart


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
