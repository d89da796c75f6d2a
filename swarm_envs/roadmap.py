"""Shortest paths round the obstacles: the visibility graph of a scene's corners.

A group whose ellipse the confinement keeps off the obstacles (docs/design.md section
5.5) cannot pass through a wall to a goal behind it; it has to find the door. The
scripted group level then steers its goal force along the shortest path round the
obstacles (docs/design.md section 5.8): ``leads`` on ``Roadmap.paths`` points a
virtual goal along the path's first leg, as far as the path is long
(``navigation.steering_goals``).

The graph (Lozano-Perez and Wesley's visibility graph): its nodes are the obstacles'
corners moved out by ``node_clearance`` along both edges' normals (the corners of the
polygon grown by that much), less those inside the arena's margin or inside another
grown obstacle; two points see each other when the segment between them does not enter
any obstacle grown by ``clearance`` (a convex polygon each: its edges moved out).
Shortest paths between the nodes come from Floyd-Warshall at build time; a query runs a
visibility test of every point against every node and every goal against every node,
as arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_envs.obstacles import StaticScene

__all__ = ["CLEARANCE_RADII", "NODE_CLEARANCE_RADII", "Roadmap", "leads"]

#: The clearance of the groups' roadmap, in robot radii: its segments keep one radius
#: from the obstacles (less than the two by which the confinement holds a centre off
#: them, so that a held centre still sees), its nodes sit four radii out from the
#: corners (a group's centre rounds a corner a metre off it at r = 0.25 m).
CLEARANCE_RADII = 1.0
NODE_CLEARANCE_RADII = 4.0


def _grown_polygons(scene: StaticScene, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, K, 2) start points and (P, K, 2) outward normals of the scene's polygons with
    every edge moved out by ``clearance`` (padded as ``StaticScene.polygon_edges``)."""
    start, _, _, normal = scene.polygon_edges
    return start + clearance * normal, normal


def _corner_offsets(polygon: np.ndarray, normal: np.ndarray, clearance: float
                    ) -> np.ndarray:
    """(k, 2) the corners of a counter-clockwise convex polygon, its edges' outward unit
    normals (k, 2) given, with its edges moved out by ``clearance``: each vertex plus
    ``c (n1 + n2) / (1 + n1 . n2)``."""
    before = np.roll(normal, 1, axis=0)
    return polygon + clearance * (before + normal) / (1.0 + np.sum(before * normal,
                                                                   axis=1))[:, None]


def _blocked(a: np.ndarray, b: np.ndarray, start: np.ndarray, normal: np.ndarray
             ) -> np.ndarray:
    """(...,) whether each segment ``a -> b`` (..., 2) enters the interior of any of the
    convex polygons given by their edges' start points and outward normals (P, K, 2)
    (Cyrus-Beck clipping: the segment's parameter interval inside every edge's
    half-plane is not empty)."""
    d = b - a
    # n . (a + u d - s) <= 0 inside an edge's half-plane: u den <= num
    num = np.einsum("pkc,pkc->pk", normal, start)[(None,) * (a.ndim - 1)] - (
        a[..., None, None, 0] * normal[..., 0] + a[..., None, None, 1] * normal[..., 1])
    den = d[..., None, None, 0] * normal[..., 0] + d[..., None, None, 1] * normal[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    enter = np.where(den < 0.0, ratio, -np.inf).max(axis=-1)
    leave = np.where(den > 0.0, ratio, np.inf).min(axis=-1)
    parallel_out = ((den == 0.0) & (num < 0.0)).any(axis=-1)
    inside = (np.maximum(enter, 0.0) < np.minimum(leave, 1.0)) & ~parallel_out
    return inside.any(axis=-1)


@dataclass(frozen=True, eq=False)
class Roadmap:
    """The visibility graph of a scene's obstacles (build it with ``Roadmap.build``).

    Attributes
    ----------
    nodes : (V, 2) the grown obstacles' corners that lie inside the arena's margin and
        outside every other grown obstacle.
    lengths : (V, V) shortest path lengths between the nodes (``inf`` where none).
    clearance : how far (m) a segment between two points that see each other keeps
        from every obstacle.
    grown_start, grown_normal : (P, K, 2) the obstacles grown by ``clearance``.
    """

    nodes: np.ndarray
    lengths: np.ndarray
    clearance: float
    grown_start: np.ndarray
    grown_normal: np.ndarray

    @classmethod
    def build(cls, scene: StaticScene, clearance: float, node_clearance: float) -> Roadmap:
        """The roadmap of ``scene``: segments keep ``clearance`` (m) from the obstacles,
        the nodes sit ``node_clearance`` (m, >= ``clearance``) out from their corners."""
        if not 0.0 <= clearance <= node_clearance:
            raise ValueError(f"need 0 <= clearance <= node_clearance, got {clearance} and "
                             f"{node_clearance}")
        grown_start, grown_normal = _grown_polygons(scene, clearance)
        if not scene.polygons:
            return cls(np.zeros((0, 2)), np.zeros((0, 0)), clearance, grown_start,
                       grown_normal)
        nodes = np.concatenate([
            _corner_offsets(p, scene.normals[a:a + len(p)], node_clearance)
            for p, a in zip(scene.polygons, scene.solid_starts[:len(scene.polygons)],
                            strict=True)])
        xmin, ymin, xmax, ymax = scene.arena
        keep = ((nodes[:, 0] > xmin + clearance) & (nodes[:, 0] < xmax - clearance)
                & (nodes[:, 1] > ymin + clearance) & (nodes[:, 1] < ymax - clearance))
        # inside a grown obstacle: on the inner side of all its edges
        side = (np.einsum("nc,pkc->npk", nodes, grown_normal)
                - np.einsum("pkc,pkc->pk", grown_start, grown_normal)[None])
        keep &= ~(side < 0.0).all(axis=2).any(axis=1)
        nodes = nodes[keep]
        v = len(nodes)
        a, b = np.broadcast_to(nodes[:, None], (v, v, 2)), np.broadcast_to(nodes[None], (v, v, 2))
        step = np.hypot(*(b - a).transpose(2, 0, 1))
        lengths = np.where(_blocked(a, b, grown_start, grown_normal), np.inf, step)
        for k in range(v):
            lengths = np.minimum(lengths, lengths[:, k, None] + lengths[None, k, :])
        for arr in (nodes, lengths):
            arr.flags.writeable = False
        return cls(nodes, lengths, float(clearance), grown_start, grown_normal)

    @classmethod
    def for_groups(cls, scene: StaticScene, radius: float) -> Roadmap:
        """The roadmap the scripted group level follows: ``CLEARANCE_RADII`` and
        ``NODE_CLEARANCE_RADII`` robot radii."""
        return cls.build(scene, CLEARANCE_RADII * radius, NODE_CLEARANCE_RADII * radius)

    def sees(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(...,) whether each point of ``a`` (..., 2) sees the one of ``b``: the segment
        between them keeps ``clearance`` from every obstacle."""
        a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        if not self.grown_start.size:
            return np.ones(a.shape[:-1], dtype=bool)
        return ~_blocked(a, b, self.grown_start, self.grown_normal)

    def paths(self, points: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The first waypoint (M, 2) and the length (M,) of the shortest path from each
        point (M, 2) to its goal (M, 2) through the nodes: the goal itself where the
        point sees it; the goal and the straight distance where no path exists (a point
        inside a grown obstacle sees nothing)."""
        points, goals = np.asarray(points, dtype=float), np.asarray(goals, dtype=float)
        straight = np.hypot(*(goals - points).T)
        direct = self.sees(points, goals)
        if direct.all() or not len(self.nodes):
            return goals.copy(), straight
        rows = np.flatnonzero(~direct)
        p, g = points[rows], goals[rows]
        to_node = np.hypot(*(self.nodes[None] - p[:, None]).transpose(2, 0, 1))
        to_node[~self.sees(p[:, None], self.nodes[None])] = np.inf
        node_goal = np.hypot(*(self.nodes[None] - g[:, None]).transpose(2, 0, 1))
        node_goal[~self.sees(g[:, None], self.nodes[None])] = np.inf
        # from node v: the shortest way to a node u that sees the goal, then the goal
        remaining = (self.lengths[None] + node_goal[:, None, :]).min(axis=2)
        total = to_node + remaining
        best = total.argmin(axis=1)
        length = total[np.arange(len(rows)), best]
        found = np.isfinite(length)
        waypoints, lengths = goals.copy(), straight.copy()
        waypoints[rows[found]] = self.nodes[best[found]]
        lengths[rows[found]] = length[found]
        return waypoints, lengths

def leads(points: np.ndarray, waypoints: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(M, 2) from each point towards its waypoint, as long as its path (``lengths``)."""
    lead = waypoints - points
    norm = np.hypot(lead[:, 0], lead[:, 1])
    scale = np.where(norm > 0.0, lengths / np.maximum(norm, 1e-300), 0.0)
    return lead * scale[:, None]
