"""The static scene: the arena's walls and the obstacles, as arrays.

One definition per scenario (``StaticScene.from_scenario``) serves every consumer: the
physics builds its static pymunk shapes from ``polygons`` and the arena
(``World``), the controllers read ``segments`` (the group level's wall term and the
robots' wall repulsion, ``control.obstacle_forces`` and ``control.wall_repulsion``), the
groups track's confinement reads ``polygon_edges`` and ``solid_gaps``
(``control.confine_groups``), the groups' roadmap the polygons (``roadmap.Roadmap``),
the renderer draws ``polygons``.

``segments`` holds every edge of every polygon, counter-clockwise, and the four walls of
the arena, counter-clockwise along its inner faces (bottom, right, top, left): an
(S, 2, 2) array of end points. ``owner`` says where each comes from: the polygon's index,
or ``ARENA_WALL`` (-1) for an arena wall. The solid lies to the left of an obstacle's
edges (its inside) and to the right of the arena's walls (outside the rectangle).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from swarm_envs import geometry, validation

__all__ = ["ARENA_WALL", "StaticScene", "convex_polygon", "validate_arena", "validate_polygons"]

#: ``StaticScene.owner`` of the arena's walls.
ARENA_WALL = -1


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


def validate_arena(arena: object) -> tuple[float, float, float, float]:
    """``arena`` as a validated ``(xmin, ymin, xmax, ymax)`` of floats with ``xmin < xmax``
    and ``ymin < ymax``; a TypeError or ValueError naming it otherwise."""
    if isinstance(arena, (str, bytes)) or not isinstance(arena, (Sequence, np.ndarray)):
        raise TypeError("arena must be a sequence (xmin, ymin, xmax, ymax)")
    if len(arena) != 4:
        raise ValueError(f"arena must be (xmin, ymin, xmax, ymax), got {len(arena)} values")
    xmin, ymin, xmax, ymax = (validation.real(f"arena[{i}]", v) for i, v in enumerate(arena))
    if xmax <= xmin or ymax <= ymin:
        raise ValueError(f"arena {(xmin, ymin, xmax, ymax)} must satisfy xmin < xmax and "
                         f"ymin < ymax")
    return xmin, ymin, xmax, ymax


def validate_polygons(obstacles: object) -> tuple[np.ndarray, ...]:
    """Validated convex polygons, counter-clockwise, as read-only (k, 2) arrays."""
    if isinstance(obstacles, np.ndarray) and obstacles.ndim == 2:
        raise TypeError("obstacles must be a sequence of (k, 2) vertex arrays, "
                        "not a single array (wrap one polygon in a list)")
    try:
        items = list(obstacles)  # type: ignore[call-overload]
    except TypeError:
        raise TypeError("obstacles must be a sequence of (k, 2) vertex arrays") from None
    return tuple(convex_polygon(f"obstacles[{j}]", item) for j, item in enumerate(items))


def convex_polygon(name: str, item: object) -> np.ndarray:
    """``item`` as a read-only (k, 2) float64 array of a convex polygon's vertices,
    counter-clockwise; a TypeError or ValueError naming ``name`` otherwise."""
    verts = np.asarray(item)
    if verts.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {verts.dtype}")
    if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
        raise ValueError(f"{name} must have shape (k, 2) with k >= 3, got {verts.shape}")
    verts = verts.astype(np.float64)
    if not np.isfinite(verts).all():
        raise ValueError(f"{name} must be finite")
    edges = np.roll(verts, -1, axis=0) - verts
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    scale = float(lengths.max())
    if lengths.min() <= 1e-12 * scale:
        raise ValueError(f"{name} has a repeated vertex")
    area = 0.5 * float(np.sum(verts[:, 0] * np.roll(verts[:, 1], -1)
                              - np.roll(verts[:, 0], -1) * verts[:, 1]))
    if abs(area) <= 1e-12 * scale * scale:
        raise ValueError(f"{name} has zero area")
    if area < 0:
        verts = verts[::-1].copy()
        edges = np.roll(verts, -1, axis=0) - verts
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    turning = np.arctan2(cross, np.sum(edges * nxt, axis=1))
    # All left turns adding up to one full turn: convex and simple (a pentagram turns
    # left everywhere too, but twice around).
    if (cross < -1e-9 * scale * scale).any() or abs(turning.sum() - 2 * np.pi) > 1e-6:
        raise ValueError(f"{name} must be a convex polygon")
    verts.flags.writeable = False
    return verts


def _polygon_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between two convex polygons (0 where they touch or overlap): the
    smallest distance of a vertex of one to an edge of the other."""
    gap = np.inf
    for p, q in ((a, b), (b, a)):
        edge = np.roll(q, -1, axis=0) - q
        gap = min(gap, float(geometry.point_segment_distance(
            p, np.stack([q, q + edge], axis=1))[0].min()))
        # a vertex inside the other polygon: they overlap
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
        rel = p[:, None, :] - q[None, :, :]
        if (np.einsum("vkc,kc->vk", rel, normal) < 0).all(axis=1).any():
            return 0.0
    return gap


@dataclass(frozen=True, eq=False)
class StaticScene:
    """Walls and obstacles of one arena (build it with ``StaticScene.build`` or
    ``from_scenario``).

    Attributes
    ----------
    arena : (xmin, ymin, xmax, ymax), the inner faces of the walls.
    polygons : the static convex obstacles, each a read-only (k, 2) counter-clockwise
        vertex array (as validated by ``World``).
    segments : (S, 2, 2) read-only end points of every obstacle edge, then the four arena
        walls.
    owner : (S,) int, the polygon each segment bounds, ``ARENA_WALL`` for the arena's.
    normals : (S, 2) read-only unit normals of the segments pointing into the free space
        (out of a polygon, into the arena).
    solid_starts : (P + 4,) index of the first segment of each solid: each polygon, then
        each arena wall on its own (the segments of a solid are contiguous).
    """

    arena: tuple[float, float, float, float]
    polygons: tuple[np.ndarray, ...]
    segments: np.ndarray
    owner: np.ndarray
    normals: np.ndarray
    solid_starts: np.ndarray

    @classmethod
    def build(cls, arena: Sequence[float], polygons: Sequence[np.ndarray] = ()
              ) -> StaticScene:
        """The scene of an arena and convex polygons (validated: ``World``'s rules, a
        TypeError or ValueError naming the culprit)."""
        box = validate_arena(arena)
        polys = validate_polygons(polygons)
        xmin, ymin, xmax, ymax = box
        corners = np.array([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])
        parts = [np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in polys]
        parts.append(np.stack([corners, np.roll(corners, -1, axis=0)], axis=1))
        owner = np.concatenate([np.full(len(p), j) for j, p in enumerate(polys)]
                               + [np.full(4, ARENA_WALL)]).astype(np.intp)
        segments = np.concatenate(parts).astype(float)
        edge = segments[:, 1] - segments[:, 0]
        # counter-clockwise boundaries: the free side is right of an obstacle's edge, left
        # of an arena wall
        side = np.where(owner == ARENA_WALL, -1.0, 1.0)[:, None]
        normals = side * np.stack([edge[:, 1], -edge[:, 0]], axis=1)
        normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
        starts = np.concatenate([[0], np.cumsum([len(p) for p in polys])]).astype(np.intp)
        starts = np.concatenate([starts, starts[-1] + np.arange(1, 4)])
        return cls(box, polys, _readonly(segments), _readonly(owner), _readonly(normals),
                   _readonly(starts))

    @cached_property
    def polygon_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The polygons' edges as (P, K, 2) start points, (P, K, 2) edge vectors, (P, K)
        inverse squared lengths and (P, K, 2) outward unit normals, ``K`` the most
        vertices of a polygon; a polygon with fewer repeats its last edge (which changes
        neither its nearest point nor its inside test)."""
        n_seg = int(self.solid_starts[len(self.polygons)])
        k = max((len(p) for p in self.polygons), default=0)
        index = np.array([[self.solid_starts[j] + min(i, len(p) - 1) for i in range(k)]
                          for j, p in enumerate(self.polygons)], dtype=np.intp)
        index = index.reshape(len(self.polygons), k)
        seg, normals = self.segments[:n_seg], self.normals[:n_seg]
        start = seg[index, 0]
        edge = seg[index, 1] - start
        inv_len2 = 1.0 / np.sum(edge * edge, axis=-1)
        return tuple(_readonly(np.ascontiguousarray(a))  # type: ignore[return-value]
                     for a in (start, edge, inv_len2, normals[index]))

    @cached_property
    def solid_gaps(self) -> np.ndarray:
        """(P, P + 4) the smallest distance (m) from each polygon to each solid: the
        polygons, then the arena walls (bottom, right, top, left); 0 where they touch or
        overlap, and for a polygon and itself."""
        xmin, ymin, xmax, ymax = self.arena
        n = len(self.polygons)
        out = np.zeros((n, n + 4))
        for j, poly in enumerate(self.polygons):
            for k, other in enumerate(self.polygons):
                if k != j:
                    out[j, k] = _polygon_gap(poly, other)
            out[j, n:] = np.maximum([poly[:, 1].min() - ymin, xmax - poly[:, 0].max(),
                                     ymax - poly[:, 1].max(), poly[:, 0].min() - xmin], 0.0)
        out.flags.writeable = False
        return out

    @classmethod
    def from_scenario(cls, scenario: object) -> StaticScene:
        """The scene of a ``Scenario`` (its ``arena`` and ``obstacles``)."""
        return cls.build(scenario.arena, scenario.obstacles)  # type: ignore[attr-defined]
