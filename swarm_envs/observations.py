"""Fixed-size local observations of robots and groups (docs/design.md section 11), as
array functions.

What a robot of the paper knows: its own motion, its group's abstraction ``a_j`` and its
place in it, its goals, its K nearest neighbours within a sensing radius and the
abstractions of the M nearest other groups. What a group (the high-level agent) knows:
its own abstraction and goal, the M nearest other groups, and summaries of its robots.
Where the scene has obstacles, both also see the nearest solids (walls and obstacles of
the scene, ``swarm_envs.obstacles.StaticScene``): W wall entries (``n_wall_points``).

Every function here works on whole arrays: one call returns the observations of all
robots, (N, D) float32, or of all groups, (G, D) float32, with one ``scipy`` cKDTree query
for every robot's K nearest neighbours and no Python loop over robots. An
``ObservationLayout`` names the fields, so that policies read them by name
(``layout.get(obs, "neighbors")``, ``layout.column(obs, "neighbors", "mask")``).

Conventions
-----------
- All vectors are in the world frame and relative: an observation uses only differences
  of positions, so it is unchanged when the whole scene is translated. Lengths are in
  metres, velocities in m/s, angles as (cos, sin).
- "Relative position of X" is ``X - observer``: the vector from the observer to X. The
  robot's observer point is its control point (``SwarmSim.control_points()``, the point
  its controller steers: the body centre for the holonomic and kinematic models, the
  offset point for the unicycle); every robot position below is a control point.
- An ellipse's orientation is given as (cos theta, sin theta) of the sim's theta; theta
  and theta + pi describe the same ellipse (its semi-axes s, t stay with their axes).
- Padding rows (fewer than K neighbours in range, fewer than M other groups) are all
  zeros, including their mask, which is 1 for a real entry and 0 for padding.
- Observations are clipped into their ``Box`` bounds (``ObservationBuilder.low/high``):
  lengths to ``+-length_bound`` (default twice the arena diagonal), velocities to
  ``+-speed_bound`` (default four times the robots' top speed). Inside the arena the
  clip never binds; it keeps a group an outside policy drove far away inside the space.

Robot observation (K = ``n_neighbors``, default 8; M = ``n_nearby_groups``, default 3;
W = ``n_wall_points``, by default 0 in a scene without obstacles and 4 in one with them;
the size is 16 + 6 K + 9 M + 3 W, 91 or 103 by default)

=================  ========  ==============================================================
field              shape     content
=================  ========  ==============================================================
velocity           (2,)      velocity of the robot's control point
pos_in_group       (2,)      robot - its group's centre (the robot's place in ``a_j``)
group_shape        (4,)      own group: cos theta, sin theta, s, t (semi-axes, m)
group_velocity     (2,)      own group's velocity
goal               (2,)      own goal - robot (the flat baseline's goal, ``robot_goals``)
group_goal         (2,)      own group's goal - robot
heading            (2,)      cos, sin of the robot's heading
neighbors          (K, 6)    K nearest robots within ``sensing_radius``, nearest first:
                             dx, dy (neighbour - robot), dvx, dvy (neighbour's velocity -
                             robot's), same_group (1 or 0), mask
nearby_groups      (M, 9)    M other groups whose border is nearest (smallest radial
                             distance ``phi`` of the robot to the border), nearest first:
                             dx, dy (centre - robot), cos, sin (theta), s, t, vx, vy
                             (the group's velocity), mask
walls (W > 0)      (W, 3)    the nearest point of each solid (an obstacle polygon, or one
                             arena wall), the W nearest within ``sensing_radius``, nearest
                             first: dx, dy (point - robot), mask
=================  ========  ==============================================================

Group observation (size 11 + 9 M + 4 W, 38 or 54 by default)

=================  ========  ==============================================================
field              shape     content
=================  ========  ==============================================================
goal               (2,)      goal - group centre
velocity           (2,)      group velocity
shape              (4,)      cos theta, sin theta, s, t
nearby_groups      (M, 9)    M other groups with the nearest centres, nearest first: dx, dy
                             (centre - own centre), cos, sin, s, t, vx, vy, mask
robots             (3,)      inside (fraction of its robots inside its ellipse),
                             mean_phi (mean signed radial distance of its robots to its
                             border, m, negative inside), at_goal (fraction at their goal)
walls (W > 0)      (W, 4)    the W solids with the smallest radial distance ``phi`` to its
                             border (``geometry.segment_radial_distance``, negative where a
                             solid enters the ellipse), nearest first: dx, dy (the solid's
                             point of that distance - centre), phi, mask
=================  ========  ==============================================================

The group summaries use the robots' body centres, as the metrics do (``cohesion``,
``at_goal``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from swarm_envs import validation
from swarm_envs.geometry import (
    local_from_columns,
    point_segment_distance,
    segment_radial_distances,
    squared_pair_distances,
)

if TYPE_CHECKING:
    from swarm_envs.obstacles import StaticScene
    from swarm_envs.sim import SwarmSim

__all__ = [
    "AUTO_WALL_POINTS",
    "GROUP_COLUMNS",
    "GROUP_WALL_COLUMNS",
    "NEIGHBOR_COLUMNS",
    "ROBOT_SUMMARY_COLUMNS",
    "WALL_COLUMNS",
    "Field",
    "ObservationBuilder",
    "ObservationLayout",
    "group_layout",
    "group_observations",
    "group_wall_points",
    "robot_layout",
    "robot_observations",
    "robot_wall_points",
    "wall_point_slots",
]

#: Columns of one neighbour entry of a robot observation.
NEIGHBOR_COLUMNS: tuple[str, ...] = ("dx", "dy", "dvx", "dvy", "same_group", "mask")
#: Columns of one other-group entry (robot and group observations alike).
GROUP_COLUMNS: tuple[str, ...] = ("dx", "dy", "cos", "sin", "s", "t", "vx", "vy", "mask")
#: Columns of a group observation's robot summaries.
ROBOT_SUMMARY_COLUMNS: tuple[str, ...] = ("inside", "mean_phi", "at_goal")
#: Columns of one wall entry of a robot observation: the nearest point of a solid.
WALL_COLUMNS: tuple[str, ...] = ("dx", "dy", "mask")
#: Columns of one wall entry of a group observation: the point of a solid with the
#: smallest radial distance to the group's border, and that distance.
GROUP_WALL_COLUMNS: tuple[str, ...] = ("dx", "dy", "phi", "mask")
#: The wall slots ``n_wall_points="auto"`` gives a scene with obstacles.
AUTO_WALL_POINTS = 4

# What each column measures, for the bounds: "length", "speed", "unit" ([-1, 1]) or
# "fraction" ([0, 1]); "positive_length" for semi-axes ([0, L]).
_KIND = {
    "dx": "length", "dy": "length", "dvx": "speed", "dvy": "speed", "vx": "speed",
    "vy": "speed", "cos": "unit", "sin": "unit", "s": "positive_length",
    "t": "positive_length", "same_group": "fraction", "mask": "fraction",
    "inside": "fraction", "mean_phi": "length", "at_goal": "fraction", "phi": "length",
}


@dataclass(frozen=True)
class Field:
    """One named field of an observation vector.

    Attributes
    ----------
    name : field name.
    start, stop : the field's columns in the flat observation, ``obs[..., start:stop]``.
    shape : the field's shape per agent, e.g. ``(2,)`` or ``(K, 6)`` (row-major).
    columns : names along the field's last axis.
    description : what it holds.
    """

    name: str
    start: int
    stop: int
    shape: tuple[int, ...]
    columns: tuple[str, ...]
    description: str

    @property
    def slice(self) -> slice:
        """``slice(start, stop)`` into the flat observation."""
        return slice(self.start, self.stop)

    @property
    def size(self) -> int:
        return self.stop - self.start


class ObservationLayout:
    """The named fields of a flat observation vector, in order.

    Parameters
    ----------
    fields : sequence of ``(name, shape, columns, description)``; the fields are laid out
        one after the other, each row-major.
    """

    def __init__(self, fields: list[tuple[str, tuple[int, ...], tuple[str, ...], str]]) -> None:
        built, start = [], 0
        for name, shape, columns, description in fields:
            if shape[-1] != len(columns):
                raise ValueError(f"field {name!r}: {len(columns)} column names for shape "
                                 f"{shape}")
            size = math.prod(shape)
            built.append(Field(name, start, start + size, tuple(shape), tuple(columns),
                               description))
            start += size
        self.fields: tuple[Field, ...] = tuple(built)
        self.size: int = start
        self._by_name = {f.name: f for f in self.fields}

    def __getitem__(self, name: str) -> Field:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no observation field {name!r}; fields: {self.names}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __len__(self) -> int:
        return len(self.fields)

    def __repr__(self) -> str:
        return f"ObservationLayout({', '.join(f'{f.name}{f.shape}' for f in self.fields)})"

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    def slices(self) -> list[tuple[str, slice]]:
        """``[(name, slice), ...]`` in order."""
        return [(f.name, f.slice) for f in self.fields]

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The field ``name`` of one observation ``(D,)`` or a batch ``(..., D)``, shaped
        ``(..., *field.shape)`` (a view where possible)."""
        f = self[name]
        obs = np.asarray(obs)
        return obs[..., f.start:f.stop].reshape(obs.shape[:-1] + f.shape)

    def column(self, obs: np.ndarray, name: str, column: str) -> np.ndarray:
        """One named column of a field, e.g. ``column(obs, "neighbors", "mask")`` gives the
        ``(..., K)`` neighbour masks."""
        f = self[name]
        if column not in f.columns:
            raise KeyError(f"field {name!r} has no column {column!r}; columns: {f.columns}")
        return self.get(obs, name)[..., f.columns.index(column)]

    def table(self) -> str:
        """The layout as a markdown table (field, columns, shape, content)."""
        lines = ["| field | columns | shape | content |", "|---|---|---|---|"]
        for f in self.fields:
            lines.append(f"| {f.name} | {f.start}:{f.stop} | {f.shape} | {f.description} |")
        return "\n".join(lines)

    def bounds(self, length_bound: float, speed_bound: float) -> tuple[np.ndarray, np.ndarray]:
        """float32 ``(low, high)`` for a ``Box``: lengths within ``+-length_bound`` (m),
        semi-axes within ``[0, length_bound]``, velocities within ``+-speed_bound``,
        cos/sin within ``[-1, 1]``, flags, masks and fractions within ``[0, 1]``."""
        ranges = {"length": (-length_bound, length_bound),
                  "positive_length": (0.0, length_bound),
                  "speed": (-speed_bound, speed_bound),
                  "unit": (-1.0, 1.0), "fraction": (0.0, 1.0)}
        low = np.empty(self.size, dtype=np.float32)
        high = np.empty(self.size, dtype=np.float32)
        for f in self.fields:
            lo = np.array([ranges[_KIND[c]][0] for c in f.columns], dtype=np.float32)
            hi = np.array([ranges[_KIND[c]][1] for c in f.columns], dtype=np.float32)
            reps = f.size // len(f.columns)
            low[f.slice] = np.tile(lo, reps)
            high[f.slice] = np.tile(hi, reps)
        return low, high


def wall_point_slots(n_wall_points: object, scene: StaticScene) -> int:
    """The wall slots W of the observations of ``scene``: ``n_wall_points`` itself (an
    integer >= 0), or for ``"auto"`` 0 when the scene has no obstacle besides the arena's
    walls and ``AUTO_WALL_POINTS`` when it has. A ValueError naming ``n_wall_points``
    otherwise."""
    if isinstance(n_wall_points, str) and n_wall_points == "auto":
        return AUTO_WALL_POINTS if len(scene.polygons) else 0
    if isinstance(n_wall_points, (bool, np.bool_)) or not isinstance(
            n_wall_points, (int, np.integer)) or n_wall_points < 0:
        raise ValueError(f"n_wall_points must be 'auto' or an integer >= 0, got "
                         f"{n_wall_points!r}")
    return int(n_wall_points)


def robot_layout(n_neighbors: int = 8, n_nearby_groups: int = 3, n_wall_points: int = 0
                 ) -> ObservationLayout:
    """The layout of a robot observation (see the module docstring's table); the
    ``walls`` field only with ``n_wall_points > 0``."""
    walls = [("walls", (n_wall_points, 3), WALL_COLUMNS,
              "nearest points of the nearest solids within the sensing radius")]
    return ObservationLayout([
        ("velocity", (2,), ("vx", "vy"), "velocity of the robot's control point"),
        ("pos_in_group", (2,), ("dx", "dy"), "robot - its group's centre"),
        ("group_shape", (4,), ("cos", "sin", "s", "t"),
         "own group's orientation (cos, sin theta) and semi-axes"),
        ("group_velocity", (2,), ("vx", "vy"), "own group's velocity"),
        ("goal", (2,), ("dx", "dy"), "own goal - robot"),
        ("group_goal", (2,), ("dx", "dy"), "own group's goal - robot"),
        ("heading", (2,), ("cos", "sin"), "cos, sin of the robot's heading"),
        ("neighbors", (n_neighbors, 6), NEIGHBOR_COLUMNS,
         "nearest robots within the sensing radius, nearest first"),
        ("nearby_groups", (n_nearby_groups, 9), GROUP_COLUMNS,
         "other groups with the nearest borders, nearest first"),
    ] + (walls if n_wall_points > 0 else []))


def group_layout(n_nearby_groups: int = 3, n_wall_points: int = 0) -> ObservationLayout:
    """The layout of a group observation (see the module docstring's table); the
    ``walls`` field only with ``n_wall_points > 0``."""
    walls = [("walls", (n_wall_points, 4), GROUP_WALL_COLUMNS,
              "solids with the smallest radial distance to the border, nearest first")]
    return ObservationLayout([
        ("goal", (2,), ("dx", "dy"), "goal - group centre"),
        ("velocity", (2,), ("vx", "vy"), "group velocity"),
        ("shape", (4,), ("cos", "sin", "s", "t"), "orientation (cos, sin theta), semi-axes"),
        ("nearby_groups", (n_nearby_groups, 9), GROUP_COLUMNS,
         "other groups with the nearest centres, nearest first"),
        ("robots", (3,), ROBOT_SUMMARY_COLUMNS,
         "fraction inside the ellipse, mean radial distance, fraction at goal"),
    ] + (walls if n_wall_points > 0 else []))


# ----------------------------------------------------------------------------- helpers


def _nearest_groups(distance: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(A, m)`` of the m smallest finite entries of each row of ``distance``
    (A, G) in ascending order (ties by index), and their validity mask."""
    a, g = distance.shape
    take = min(m, g)
    if take == 0:
        return np.zeros((a, m), dtype=np.intp), np.zeros((a, m), dtype=bool)
    order = np.argsort(distance, axis=1, kind="stable")[:, :take]
    valid = np.isfinite(np.take_along_axis(distance, order, axis=1))
    if take < m:
        order = np.concatenate([order, np.zeros((a, m - take), dtype=order.dtype)], axis=1)
        valid = np.concatenate([valid, np.zeros((a, m - take), dtype=bool)], axis=1)
    return order, valid


def _radial_distance_parts(px: np.ndarray, py: np.ndarray, cols: tuple[np.ndarray, ...]
                           ) -> np.ndarray:
    """The signed radial distance ``phi`` of eq. (2) (``geometry.radial_distance``,
    negative inside) of points with coordinates ``px``, ``py`` against ellipses given by
    their columns ``x, y, cos theta, sin theta, s, t``, all broadcast against each other
    (points (N, 1) against columns (G,) give (N, G)).

    ``phi = r - r / rho`` with ``r = |q|`` and ``rho = |(x/s, y/t)|`` in the local frame,
    the lengths as ``sqrt(x^2 + y^2)`` rather than ``hypot`` (ten times dearer here; the
    coordinates are metres, far from overflow): equal to geometry's up to rounding."""
    cx, cy, c, s, a, b = cols
    x, y = local_from_columns(px, py, cx, cy, c, s)
    r = x * x
    r += y * y
    np.sqrt(r, out=r)
    x /= a
    y /= b
    rho = np.square(x, out=x)
    rho += np.square(y, out=y)
    np.sqrt(rho, out=rho)
    with np.errstate(divide="ignore", invalid="ignore"):
        border = np.divide(r, rho, out=y)
    if not rho.all():
        # at the centre the ray is undefined; geometry returns -min(s, t) there
        centre = rho == 0.0
        border[centre] = np.broadcast_to(np.minimum(a, b), border.shape)[centre]
    return np.subtract(r, border, out=r)


def _radial_distance_is_finite(points: np.ndarray, table: np.ndarray) -> bool:
    """A cheap sufficient condition for ``_radial_distance_parts`` of every point against
    every group of ``_group_table`` to be finite: coordinates below 1e100 in magnitude,
    semi-axes within [1e-100, 1e100], finite orientations.

    Then the local coordinates stay below 4e100, ``r`` below 6e100, and ``rho`` is 0 (the
    centre, handled), infinite (``r / rho = 0``) or at least ``sqrt(5e-324)`` (its square
    is at least the smallest subnormal), so ``r / rho`` stays below 3e262 and ``phi`` is
    finite. NaN fails every comparison and so the test."""
    if points.size == 0:
        return True
    lo, hi = float(points.min()), float(points.max())
    if not (-1e100 < lo and hi < 1e100):
        return False
    if len(table) > 8:
        # one pass of array comparisons (a few hundred groups of a batch of worlds)
        cols = table[:, 0:6]
        small, axes = np.abs(cols[:, 0:4]), cols[:, 4:6]
        return bool((small[:, 0:2] < 1e100).all() and (small[:, 2:4] <= 1.0).all()
                    and (axes >= 1e-100).all() and (axes <= 1e100).all())
    for x, y, c, s, a, b in table[:, 0:6].tolist():
        if not (abs(x) < 1e100 and abs(y) < 1e100 and abs(c) <= 1.0 and abs(s) <= 1.0
                and 1e-100 <= a <= 1e100 and 1e-100 <= b <= 1e100):
            return False
    return True


def _group_table(ellipses: np.ndarray, group_velocities: np.ndarray) -> np.ndarray:
    """(G, 8) per-group rows ``x, y, cos theta, sin theta, s, t, vx, vy``: the trig once
    per group, then gathers of whole rows."""
    table = np.empty((len(ellipses), 8))
    table[:, 0:2] = ellipses[:, 0:2]
    np.cos(ellipses[:, 2], out=table[:, 2])
    np.sin(ellipses[:, 2], out=table[:, 3])
    table[:, 4:6] = ellipses[:, 3:5]
    table[:, 6:8] = group_velocities
    return table


def _group_entries_into(dest: np.ndarray, index: np.ndarray, valid: np.ndarray,
                        origin: np.ndarray, table: np.ndarray) -> None:
    """Write the ``(A, m, 9)`` other-group entries (GROUP_COLUMNS) relative to ``origin``
    (A, 2) into ``dest`` (a float32 view of the observations): rows of ``_group_table``
    gathered by ``index`` (A, m), zero where not ``valid``."""
    padded = np.empty((len(table), 9))
    padded[:, 0:8] = table
    padded[:, 8] = 1.0
    _padded_group_entries_into(dest, index, valid, origin, padded)


def _padded_group_entries_into(dest: np.ndarray, index: np.ndarray, valid: np.ndarray,
                               origin: np.ndarray, padded: np.ndarray) -> None:
    """``_group_entries_into`` from rows whose first 9 columns are ``_group_table``'s and
    the mask 1 (``padded`` may be a column slice of a wider table)."""
    m = index.shape[1]
    # the real entries are usually the first slots of every row (the nearest groups,
    # then padding): only those are gathered, the padding written as zeros
    real = int(np.count_nonzero(valid[0])) if len(valid) else 0
    prefix = bool(valid[:, :real].all()) and not valid[:, real:].any()
    if prefix:
        if real < m:
            dest[:, real:] = 0.0
        dest, index = dest[:, :real], index[:, :real]
    # the columns gathered into the float32 block, the relative position subtracted in
    # float64 on the way: the same values as a float64 (A, m, 9) block cast at the end
    # (the mask's zeros and ones scale exactly in either width), without that block
    dest[..., 2:9] = padded[:, 2:9].take(index, axis=0)
    np.subtract(padded[:, 0].take(index), origin[:, 0, None], out=dest[..., 0],
                casting="unsafe")
    np.subtract(padded[:, 1].take(index), origin[:, 1, None], out=dest[..., 1],
                casting="unsafe")
    if not prefix:
        dest *= valid[..., None]


def _neighbor_indices(points: np.ndarray, k: int, sensing_radius: float,
                      tree: cKDTree | None) -> np.ndarray:
    """(N, k) indices of each point's k nearest other points within ``sensing_radius``,
    nearest first, ``N`` where there are fewer: one KD-tree query for all points (k + 1
    to skip the point itself, which need not come first when two points coincide)."""
    n = len(points)
    if tree is None:
        tree = cKDTree(points)
    _, idx = tree.query(points, k=k + 1, distance_upper_bound=sensing_radius)
    idx = idx.reshape(n, k + 1)
    rows = np.arange(n)
    if np.array_equal(idx[:, 0], rows):
        return idx[:, 1:]
    # a stable sort moves the point itself to the back, keeping distance order
    keep = np.argsort(idx == rows[:, None], axis=1, kind="stable")[:, :k]
    return np.take_along_axis(idx, keep, axis=1)


def _neighbor_entries_into(dest: np.ndarray, idx: np.ndarray, points: np.ndarray,
                           velocities: np.ndarray, group_of: np.ndarray) -> None:
    """Write the ``(N, K, 6)`` neighbour entries (NEIGHBOR_COLUMNS) of the neighbour
    indices ``idx`` (N, K; ``N`` for padding) into ``dest`` (a float32 view).

    Tables with a padding row at index ``N`` make every gather valid (``np.take`` on
    whole rows is several times cheaper than fancy indexing or a boolean assignment
    here); the padding is then zeroed by the mask, and its group -1 is never the same
    group."""
    n = len(points)
    state = np.empty((n + 1, 4))
    state[:n, 0:2] = points
    state[:n, 2:4] = velocities
    state[n] = 0.0
    present = np.not_equal(idx, n)
    nb = state.take(idx, axis=0)  # (N, K, 4)
    nb -= state[:n, None, :]
    if not present.all():
        nb *= present[..., None]
    dest[..., 0:4] = nb
    groups = np.empty(n + 1, dtype=np.int64)
    groups[:n] = group_of
    groups[n] = -1
    np.equal(groups.take(idx), group_of[:, None], out=dest[..., 4], casting="unsafe")
    dest[..., 5] = present


def _neighbor_block_from_pairs(dest: np.ndarray, pairs: np.ndarray, points: np.ndarray,
                               velocities: np.ndarray, group_of: np.ndarray, k: int,
                               sensing_radius: float) -> None:
    """``_neighbor_entries_into`` of the neighbours found in a list of candidate pairs
    (M, 2), ``i < k``, sorted by ``i`` (``SwarmSim.neighbor_pairs``), that holds every
    pair of ``points`` closer than ``sensing_radius``: no second spatial search. Writes
    the ``(N, k, 6)`` entries into ``dest`` (a float32 view), scattering only the real
    entries (about 3 per robot in a crowd, against ``k`` slots) into a zeroed block.

    Each pair within ``sensing_radius`` is an entry of both its robots' rows; the entries
    are ordered by (row, squared distance, direction, pair index) - the order of the
    dense-table version: the pairs ``(r, j)`` before the pairs ``(i, r)`` at equal
    distances, each in list order - and the first ``k`` of each row fill its slots. The
    order comes from one sort of unique integer keys built from the distances' dense
    ranks (an unstable sort of unique keys is as deterministic as a stable one, and
    several times cheaper than two stable sorts once there are some hundred pairs)."""
    n = len(points)
    dest[...] = 0.0
    if len(pairs) == 0:
        return
    i, j = pairs[:, 0], pairs[:, 1]
    d2 = squared_pair_distances(points, i, j)
    if sensing_radius != math.inf:
        near = d2 < sensing_radius * sensing_radius
        if not near.all():
            i, j, d2 = i[near], j[near], d2[near]
    m = len(i)
    if m == 0:
        return
    rows = np.concatenate([i, j])
    cols = np.concatenate([j, i])
    if m <= 320 or n * m * m >= 2**61:
        # few entries: two stable sorts (by distance, then by row) are the cheapest (and
        # the keys below would overflow int64 beyond some 10^6 robots)
        by_d = np.concatenate([d2, d2]).argsort(kind="stable")
        rows = rows[by_d]
        by_row = rows.argsort(kind="stable")
        rows = rows[by_row]
        cols = cols[by_d[by_row]]
    else:
        by_d = d2.argsort()
        sd = d2[by_d]
        dense = np.empty(m, dtype=np.intp)
        dense[0] = 0
        (sd[1:] != sd[:-1]).cumsum(out=dense[1:])
        rank = np.empty(m, dtype=np.intp)
        rank[by_d] = dense
        # key = ((row * m + rank) * 2m + position): unique, in the order above
        key = rows.astype(np.int64)
        key *= m
        key[:m] += rank
        key[m:] += rank
        key *= 2 * m
        key += np.arange(2 * m)
        order = key.argsort()
        rows = rows[order]
        cols = cols[order]
    deg = np.bincount(rows, minlength=n)
    start = deg.cumsum()
    start -= deg
    slot = np.arange(len(rows))
    slot -= start[rows]
    if int(deg.max()) > k:
        keep = slot < k
        rows, cols, slot = rows[keep], cols[keep], slot[keep]
    # (dx, dy, dvx, dvy, group, 0) differences: the group column is 0 for the same group
    # and the zero column becomes the mask
    state = np.empty((n, 6))
    state[:, 0:2] = points
    state[:, 2:4] = velocities
    state[:, 4] = group_of
    state[:, 5] = 0.0
    e = state.take(cols, axis=0)
    e -= state.take(rows, axis=0)
    np.equal(e[:, 4], 0.0, out=e[:, 4])
    e[:, 5] = 1.0
    dest[rows, slot] = e


# ------------------------------------------------------------------------------ walls


@functools.lru_cache(maxsize=16)
def _solid_table(solid_starts: tuple[int, ...], n_segments: int) -> np.ndarray:
    """(P, L) segment indices of each solid (L its most edges), padded with
    ``n_segments``: an index of the +inf column ``_per_solid`` appends (cached: a few
    scenes' tables, read only)."""
    bounds = np.append(solid_starts, n_segments)
    sizes = np.diff(bounds)
    table = np.full((len(sizes), int(sizes.max())), n_segments, dtype=np.intp)
    for j, (lo, size) in enumerate(zip(bounds[:-1].tolist(), sizes.tolist(), strict=True)):
        table[j, :size] = np.arange(lo, lo + size)  # a loop over the few solids
    table.flags.writeable = False
    return table


def _per_solid(dist: np.ndarray, solid_starts: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Each row's smallest ``dist`` (A, S) per solid (A, P), and the segment that has it
    (the solids' segments are contiguous from ``solid_starts``): one gather into (A, P,
    L) and one argmin."""
    a, s = dist.shape
    table = _solid_table(tuple(solid_starts.tolist()), s)
    padded = np.empty((a, s + 1))
    padded[:, :s] = dist
    padded[:, s] = np.inf
    grouped = padded[:, table]  # (A, P, L)
    best = np.argmin(grouped, axis=2)
    nearest = table[np.arange(len(table)), best]
    return np.take_along_axis(grouped, best[..., None], axis=2)[..., 0], nearest


def _ranked_solids(value: np.ndarray, nearest: np.ndarray, w: int
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """The first ``min(w, P)`` solids of each row by ``value`` (A, P), ascending (ties by
    solid order): their segment indices (A, take) from ``nearest`` and their values."""
    take = min(w, value.shape[1])
    order = np.argsort(value, axis=1, kind="stable")[:, :take]
    return (np.take_along_axis(nearest, order, axis=1),
            np.take_along_axis(value, order, axis=1), take)


def robot_wall_points(points: np.ndarray, scene: StaticScene, n_wall_points: int,
                      sensing_radius: float = math.inf) -> np.ndarray:
    """The wall entries of robot observations (docs/design.md section 11).

    For each robot, the nearest point of each solid of ``scene`` (an obstacle polygon,
    or one arena wall: the nearest point over its edges), the W nearest of those within
    ``sensing_radius`` (strictly), nearest first.

    Parameters
    ----------
    points : (N, 2) the robots' control points.
    scene : the static scene (``StaticScene``: its ``segments`` and ``solid_starts``).
    n_wall_points : W, wall slots per robot.
    sensing_radius : points at this distance or farther are padding (m).

    Returns
    -------
    (N, W, 3) float64 rows ``dx, dy, mask`` (``WALL_COLUMNS``): the point minus the
    robot, and 1; padding rows all zero.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    n, w = len(points), int(n_wall_points)
    out = np.zeros((n, w, 3))
    if n == 0 or w == 0:
        return out
    dist, away = point_segment_distance(points, scene.segments)
    # most robots see no wall at all: rank the solids of the others only
    rows = np.flatnonzero(dist.min(axis=1) < sensing_radius)  # NaN rows drop out
    if len(rows) == 0:
        return out
    seg, d, take = _ranked_solids(*_per_solid(dist[rows], scene.solid_starts), w)
    real = d < sensing_radius
    near = np.where(real[..., None], -away[rows[:, None], seg], 0.0)
    out[rows, :take, 0:2] = near
    out[rows, :take, 2] = real
    return out


def group_wall_points(ellipses: np.ndarray, scene: StaticScene, n_wall_points: int
                      ) -> np.ndarray:
    """The wall entries of group observations (docs/design.md section 11).

    For each group and each solid of ``scene``, the radial distance of the solid to the
    group's border, ``d = min over the solid's edges of geometry.segment_radial_distance``
    (the paper's ``phi`` against the obstacle: negative when the solid enters the
    ellipse; computed by ``geometry.segment_radial_distances``), and the point ``p*`` where it is
    reached; the W solids with the smallest ``d``, nearest first. Every solid is seen
    (no range), as the other groups are.

    Parameters
    ----------
    ellipses : (G, 5) group abstractions ``[x, y, theta, s, t]``.
    scene : the static scene.
    n_wall_points : W, wall slots per group.

    Returns
    -------
    (G, W, 4) float64 rows ``dx, dy, phi, mask`` (``GROUP_WALL_COLUMNS``): ``p*`` minus
    the centre, ``d``, and 1; padding rows (fewer solids than W, or a non-finite
    ellipse) all zero.
    """
    e = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    g, w = len(e), int(n_wall_points)
    out = np.zeros((g, w, 4))
    if g == 0 or w == 0:
        return out
    with np.errstate(invalid="ignore", divide="ignore"):
        d, p = segment_radial_distances(e, scene.segments)
    seg, dd, take = _ranked_solids(*_per_solid(d, scene.solid_starts), w)
    rows = np.arange(g)[:, None]
    real = np.isfinite(dd)
    out[:, :take, 0:2] = p[rows, seg] - e[:, None, 0:2]
    out[:, :take, 2] = dd
    out[:, :take, 3] = 1.0
    out[:, :take] = np.where(real[..., None], out[:, :take], 0.0)
    return out


# ------------------------------------------------------------------------ observations


def robot_observations(
    points: np.ndarray,
    velocities: np.ndarray,
    headings: np.ndarray,
    group_of: np.ndarray,
    ellipses: np.ndarray,
    group_velocities: np.ndarray,
    robot_goals: np.ndarray,
    group_goals: np.ndarray,
    *,
    n_neighbors: int = 8,
    n_nearby_groups: int = 3,
    sensing_radius: float = math.inf,
    low: np.ndarray | None = None,
    high: np.ndarray | None = None,
    tree: cKDTree | None = None,
    groups_per_world: int | None = None,
    scene: StaticScene | None = None,
    n_wall_points: int = 0,
) -> np.ndarray:
    """Observations of every robot, ``(N, D)`` float32 in ``robot_layout`` order.

    Parameters
    ----------
    points, velocities : (N, 2) the robots' control points and their velocities.
    headings : (N,) robot headings (rad).
    group_of : (N,) int group of each robot.
    ellipses : (G, 5) group abstractions ``[x, y, theta, s, t]``.
    group_velocities : (G, 2) group velocities.
    robot_goals : (N, 2) each robot's own goal.
    group_goals : (G, 2) each group's goal.
    n_neighbors : K, neighbour slots.
    n_nearby_groups : M, other-group slots.
    sensing_radius : neighbours farther than this (centre to centre, m) are masked out.
    low, high : optional float32 bounds (``ObservationLayout.bounds``) to clip into.
    tree : optional ``cKDTree`` already built on ``points`` (saves building one).
    groups_per_world : the groups form worlds of this many groups (groups ``w m`` to
        ``w m + m - 1``, see ``SwarmSim``) and a robot sees only the groups of its world;
        its neighbours must then come from ``tree`` or be its world's (the points of
        different worlds, in their own frames, overlap). None: one world.
    scene : the static scene whose solids the wall entries hold (``robot_wall_points``);
        needed when ``n_wall_points > 0``.
    n_wall_points : W, wall slots (within ``sensing_radius``, like the neighbours).

    Returns
    -------
    (N, 16 + 6 K + 9 M + 3 W) float32 array.
    """
    if n_wall_points and scene is None:
        raise ValueError(f"n_wall_points={n_wall_points} needs the scene's walls: pass "
                         "scene=StaticScene")
    return _robot_observations(points, velocities, headings, group_of, ellipses,
                               group_velocities, robot_goals, group_goals, n_neighbors,
                               n_nearby_groups, sensing_radius, low, high, tree,
                               groups_per_world=groups_per_world, scene=scene,
                               n_wall_points=n_wall_points)


def _robot_observations(points: np.ndarray, velocities: np.ndarray, headings: np.ndarray,
                        group_of: np.ndarray, ellipses: np.ndarray,
                        group_velocities: np.ndarray, robot_goals: np.ndarray,
                        group_goals: np.ndarray, k: int, m: int, sensing_radius: float,
                        low: np.ndarray | None, high: np.ndarray | None,
                        tree: cKDTree | None, pairs: np.ndarray | None = None,
                        neighbors: np.ndarray | None = None,
                        groups_per_world: int | None = None,
                        scene: StaticScene | None = None,
                        n_wall_points: int = 0) -> np.ndarray:
    """``robot_observations``; ``pairs`` (``_neighbor_block_from_pairs``) or
    ``neighbors`` (the (N, K) indices of ``_neighbor_indices``), if given, replace the
    neighbour query."""
    n = len(points)
    g_all = len(ellipses)
    g = g_all if groups_per_world is None else int(groups_per_world)
    points = np.asarray(points, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    group_of = np.asarray(group_of)
    # per group: _group_table's columns, the entry mask 1 and the goal, so that one
    # table serves the own-group gather and the other-group entries
    table = np.empty((g_all, 11))
    table[:, 0:2] = ellipses[:, 0:2]
    np.cos(ellipses[:, 2], out=table[:, 2])
    np.sin(ellipses[:, 2], out=table[:, 3])
    table[:, 4:6] = ellipses[:, 3:5]
    table[:, 6:8] = group_velocities
    table[:, 8] = 1.0
    table[:, 9:11] = group_goals
    # one gather of the own group's row (its centre, shape, velocity and goal) per robot
    own = table.take(group_of, axis=0)
    walls = 16 + 6 * k + 9 * m  # the first column of the wall entries
    out = np.empty((n, walls + 3 * n_wall_points), dtype=np.float32)
    out[:, 0:2] = velocities
    np.subtract(points, own[:, 0:2], out=out[:, 2:4])
    out[:, 4:10] = own[:, 2:8]
    np.subtract(robot_goals, points, out=out[:, 10:12])
    np.subtract(own[:, 9:11], points, out=out[:, 12:14])
    np.cos(headings, out=out[:, 14], casting="unsafe")
    np.sin(headings, out=out[:, 15], casting="unsafe")

    # K nearest neighbours within the sensing radius, nearest first
    if k > 0:
        block = out[:, 16:16 + 6 * k]
        if n > 1:
            if pairs is None:
                idx = (_neighbor_indices(points, k, sensing_radius, tree) if neighbors is None
                       else neighbors)
                _neighbor_entries_into(block.reshape(n, k, 6), idx, points, velocities,
                                       group_of)
            else:
                _neighbor_block_from_pairs(block.reshape(n, k, 6), pairs, points, velocities,
                                           group_of, k, sensing_radius)
        else:
            block[:] = 0.0

    # M other groups of its world with the nearest borders (radial distance phi)
    if m > 0:
        _nearby_groups_into(out[:, 16 + 6 * k:walls].reshape(n, m, 9), points, group_of,
                            table, g)

    # the nearest points of the W nearest solids within the sensing radius
    if n_wall_points > 0:
        out[:, walls:] = robot_wall_points(points, scene, n_wall_points,
                                           sensing_radius).reshape(n, -1)

    if low is not None and high is not None:
        _clip_into(out, low, high)
    return out


def _nearby_groups_into(block: np.ndarray, points: np.ndarray, group_of: np.ndarray,
                        table: np.ndarray, g: int) -> None:
    """Write each robot's (M, 9) entries of the M other groups of its world whose borders
    are nearest (radial distance phi; own group excluded, padding zero) into ``block``
    (N, M, 9). ``table`` holds every group's row (``_robot_observations``'), ``g`` the
    groups per world: a robot's groups are its world's first group plus 0 ... g - 1."""
    n, m = block.shape[:2]
    g_all = len(table)
    local = group_of if g == g_all else group_of % g
    base = 0 if g == g_all else group_of - local
    if g == 2 and _radial_distance_is_finite(points, table):
        # one other group: nothing to rank. phi (finite here) would put it first and
        # the own group (inf) second, then padding, as the general branch does
        index = np.zeros((n, max(m, 2)), dtype=np.intp)
        np.subtract(1, local, out=index[:, 0])
        index[:, 1] = local
        index = index[:, :m] + (base if np.ndim(base) == 0 else base[:, None])
        valid = np.zeros((n, m), dtype=bool)
        valid[:, 0] = True
        _padded_group_entries_into(block, index, valid, points, table)
        return
    if g < 2:
        block[:] = 0.0
        return
    if g == g_all:
        cols = tuple(table[:, c] for c in range(6))
    else:
        # each robot against the groups of its own world
        idx = base[:, None] + np.arange(g)
        cols = tuple(table[:, c].take(idx) for c in range(6))
    phi = _radial_distance_parts(points[:, 0, None], points[:, 1, None], cols)
    finite = bool(np.isfinite(phi).all())
    phi[np.arange(n), local] = np.inf
    if finite:
        # only the own group is inf and it sorts last: the first min(m, G - 1) slots are
        # real groups, the rest padding
        take = min(m, g)
        index = np.argsort(phi, axis=1, kind="stable")[:, :take]
        valid = np.zeros((n, m), dtype=bool)
        valid[:, :min(m, g - 1)] = True
        if take < m:
            index = np.concatenate([index, np.zeros((n, m - take), dtype=index.dtype)],
                                   axis=1)
    else:
        index, valid = _nearest_groups(phi, m)
    if g != g_all:
        index = index + base[:, None]
    _padded_group_entries_into(block, index, valid, points, table)


def _clip_into(out: np.ndarray, low: np.ndarray, high: np.ndarray) -> None:
    """``np.clip(out, low, high, out=out)`` (for ``low <= high``) as two ufunc calls:
    several times cheaper than ``np.clip`` with array bounds, NaN kept alike."""
    np.minimum(out, high, out=out)
    np.maximum(out, low, out=out)


def group_observations(
    ellipses: np.ndarray,
    group_velocities: np.ndarray,
    group_goals: np.ndarray,
    group_of: np.ndarray,
    robot_positions: np.ndarray,
    at_goal: np.ndarray,
    *,
    n_nearby_groups: int = 3,
    low: np.ndarray | None = None,
    high: np.ndarray | None = None,
    groups_per_world: int | None = None,
    scene: StaticScene | None = None,
    n_wall_points: int = 0,
) -> np.ndarray:
    """Observations of every group, ``(G, D)`` float32 in ``group_layout`` order.

    Parameters
    ----------
    ellipses : (G, 5) group abstractions.
    group_velocities : (G, 2).
    group_goals : (G, 2).
    group_of : (N,) int group of each robot.
    robot_positions : (N, 2) robot body centres (for the summaries).
    at_goal : (N,) bool, robots at their goal.
    n_nearby_groups : M, other-group slots.
    low, high : optional float32 bounds to clip into.
    groups_per_world : the groups form worlds of this many groups (see
        ``robot_observations``); a group sees only the groups of its world.
    scene : the static scene whose solids the wall entries hold (``group_wall_points``);
        needed when ``n_wall_points > 0``.
    n_wall_points : W, wall slots.

    Returns
    -------
    (G, 11 + 9 M + 4 W) float32 array.
    """
    if n_wall_points and scene is None:
        raise ValueError(f"n_wall_points={n_wall_points} needs the scene's walls: pass "
                         "scene=StaticScene")
    g = len(ellipses)
    per = g if groups_per_world is None else int(groups_per_world)
    m = n_nearby_groups
    summary = 8 + 9 * m  # the first column of the robot summaries
    out = np.empty((g, summary + 3 + 4 * n_wall_points), dtype=np.float32)
    table = _group_table(ellipses, group_velocities)
    centres = ellipses[:, 0:2]
    out[:, 0:2] = group_goals - centres
    out[:, 2:4] = group_velocities
    out[:, 4:8] = table[:, 2:6]
    if m > 0:
        if per == 2 and np.isfinite(centres).all():
            # one other group per world: nothing to rank (the other first, then padding,
            # as the general branch orders them)
            index = np.zeros((g, max(m, 2)), dtype=np.intp)
            index[:, 0] = np.arange(g) ^ 1
            index[:, 1] = np.arange(g)
            index = index[:, :m]
            valid = np.zeros((g, m), dtype=bool)
            valid[:, 0] = True
        else:
            c = centres.reshape(g // per, per, 2)
            diff = c[:, None, :, :] - c[:, :, None, :]
            dist = np.hypot(diff[..., 0], diff[..., 1])  # (world, group, other)
            dist[:, np.arange(per), np.arange(per)] = np.inf
            index, valid = _nearest_groups(dist.reshape(g, per), m)
            if per != g:
                index = index + (np.arange(g) // per * per)[:, None]
        _group_entries_into(out[:, 8:8 + 9 * m].reshape(g, m, 9), index, valid, centres,
                            table)
    # the robots' radial distance to their own group's border
    own = table[:, 0:6].T.take(group_of, axis=1)
    phi = _radial_distance_parts(robot_positions[:, 0], robot_positions[:, 1], own)
    sizes = np.bincount(group_of, minlength=g).astype(float)
    out[:, summary] = np.bincount(group_of, weights=phi < 0, minlength=g) / sizes
    out[:, summary + 1] = np.bincount(group_of, weights=phi, minlength=g) / sizes
    out[:, summary + 2] = np.bincount(group_of, weights=at_goal, minlength=g) / sizes
    if n_wall_points > 0:
        out[:, summary + 3:] = group_wall_points(ellipses, scene, n_wall_points
                                                 ).reshape(g, -1)
    if low is not None and high is not None:
        _clip_into(out, low, high)
    return out


class ObservationBuilder:
    """Observations of a ``SwarmSim``'s robots and groups with fixed settings.

    Parameters
    ----------
    sim : the simulation (its arena and top speed set the default bounds).
    n_neighbors : K, neighbour slots of a robot observation (>= 0).
    n_nearby_groups : M, other-group slots (>= 0).
    sensing_radius : robots farther than this (m) are not neighbours; None gives the
        sensing range of the sim's robot controller (its local repulsion's ``delta`` plus
        one robot diameter: the paper's N_i, centre to centre).
    length_bound, speed_bound : observation bounds (m, m/s); None gives twice the arena
        diagonal and four times the robots' top speed.
    n_wall_points : W, wall slots of both observations (``robot_wall_points``,
        ``group_wall_points``) against the sim's static scene; ``"auto"``: 0 when the
        scene has no obstacle besides the arena's walls, ``AUTO_WALL_POINTS`` when it
        has (``wall_point_slots``).

    Attributes
    ----------
    robot_layout, group_layout : the layouts.
    n_wall_points : the resolved W.
    scene : the sim's static scene.
    robot_low, robot_high, group_low, group_high : float32 ``Box`` bounds.
    """

    def __init__(self, sim: SwarmSim, n_neighbors: int = 8, n_nearby_groups: int = 3,
                 sensing_radius: float | None = None, length_bound: float | None = None,
                 speed_bound: float | None = None, n_wall_points: int | str = "auto"
                 ) -> None:
        for name, value in (("n_neighbors", n_neighbors), ("n_nearby_groups", n_nearby_groups)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if sensing_radius is None:
            sensing_radius = sim.sensing_range
        sensing_radius = validation.positive("sensing_radius", sensing_radius, allow_inf=True)
        xmin, ymin, xmax, ymax = sim.scenario.arena
        if length_bound is None:
            length_bound = 2.0 * math.hypot(xmax - xmin, ymax - ymin)
        if speed_bound is None:
            speed_bound = 4.0 * sim.scenario.max_speed
        self.length_bound = validation.positive("length_bound", length_bound)
        self.speed_bound = validation.positive("speed_bound", speed_bound)
        self.scene = sim.world.scene
        self.n_wall_points = wall_point_slots(n_wall_points, self.scene)
        self.n_neighbors = int(n_neighbors)
        self.n_nearby_groups = int(n_nearby_groups)
        self.sensing_radius = sensing_radius
        self.robot_layout = robot_layout(self.n_neighbors, self.n_nearby_groups,
                                         self.n_wall_points)
        self.group_layout = group_layout(self.n_nearby_groups, self.n_wall_points)
        self.robot_low, self.robot_high = self.robot_layout.bounds(self.length_bound,
                                                                   self.speed_bound)
        self.group_low, self.group_high = self.group_layout.bounds(self.length_bound,
                                                                   self.speed_bound)

    def robots(self, sim: SwarmSim) -> np.ndarray:
        """(B n, D) float32 robot observations of the sim's current state (every world).

        The neighbours come from the sim's neighbour pairs of the current state when
        they cover the sensing radius (the default radius is their range): the search
        the next step's controller needs anyway, done once. Otherwise from one KD-tree
        query over the control points (``SwarmSim.nearest_robots``)."""
        points, velocities = sim.control_points()
        pairs = neighbors = None
        if sim.n_robots > 1 and self.n_neighbors > 0:
            if self.sensing_radius <= sim.sensing_range:
                pairs = sim.neighbor_pairs()
            else:
                neighbors = sim.nearest_robots(self.n_neighbors, self.sensing_radius)
        return _robot_observations(
            points, velocities, sim.headings, sim.group_of, sim.ellipses,
            sim.group_velocities, sim.robot_goals, sim.group_goals, self.n_neighbors,
            self.n_nearby_groups, self.sensing_radius, self.robot_low, self.robot_high, None,
            pairs, neighbors, sim.n_groups, self.scene, self.n_wall_points)

    def groups(self, sim: SwarmSim, at_goal: np.ndarray | None = None) -> np.ndarray:
        """(B g, D) float32 group observations of the sim's current state (every world);
        ``at_goal`` (B n,) the robots at their goal, if known."""
        if at_goal is None:
            at_goal = sim.at_goal()
        return group_observations(
            sim.ellipses, sim.group_velocities, sim.group_goals, sim.group_of,
            sim.positions, at_goal, n_nearby_groups=self.n_nearby_groups,
            low=self.group_low, high=self.group_high, groups_per_world=sim.n_groups,
            scene=self.scene, n_wall_points=self.n_wall_points)
