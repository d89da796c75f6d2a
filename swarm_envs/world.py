"""The pymunk world: robot bodies, arena walls, obstacles, contacts and one step.

A :class:`World` holds N circular robots of one radius in a walled rectangle with static
convex obstacles. Each step applies commanded linear and angular velocities (the output of
a robot model, :mod:`swarm_envs.robots`) for one step of ``dt`` under one of two contact
models:

``"slide"``
    pymunk's rigid contacts with low friction: touching robots slide past each other.
    Commanded velocities are written to all bodies at once with ``pymunk.batch``, the
    space is stepped, and the state is read back with ``pymunk.batch``.
``"stall"``
    The rule of the paper's simulator, Player/Stage: a robot whose next pose would overlap
    another robot, a wall or an obstacle does not translate this step and its linear
    velocity becomes zero; it still turns (a stalled unicycle can rotate in place).
    Stage applies the rule robot by robot in index order; here it is resolved in a few
    vectorised rounds over the proposed positions, so that a robot may move into space a
    neighbour vacates in the same step (see :meth:`World.step`).

Positions are in the world frame, headings in radians, unwrapped (they integrate the
angular velocity and are never reduced to ``(-pi, pi]``). A step has no Python loop over
robots. Neighbour queries go through a neighbour list (a Verlet list): one KD-tree query
(``scipy.spatial.cKDTree``) at the radius needed plus a skin, whose pairs' distances are
recomputed each step until some robot has moved half the skin; the pairs returned are
exactly those of a fresh query (see :meth:`World._candidates`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral

import numpy as np
import pymunk
import pymunk.batch as pbatch
from pymunk._chipmunk import lib as _cp
from scipy.spatial import cKDTree

from swarm_envs import validation
from swarm_envs.obstacles import StaticScene, validate_arena

__all__ = [
    "CONTACT_MODELS",
    "ROBOT_COLLISION_TYPE",
    "STATIC_COLLISION_TYPE",
    "World",
    "WorldStep",
]

#: The contact models :class:`World` accepts.
CONTACT_MODELS: tuple[str, ...] = ("slide", "stall")
#: ``pymunk.Shape.collision_type`` of the robots' circles (for users' collision handlers).
ROBOT_COLLISION_TYPE = 1
#: ``pymunk.Shape.collision_type`` of the walls and obstacles.
STATIC_COLLISION_TYPE = 2

_F = pbatch.BodyFields
_STATE_FIELDS = _F.POSITION | _F.ANGLE | _F.VELOCITY | _F.ANGULAR_VELOCITY
_POSE_FIELDS = _F.POSITION | _F.ANGLE
# While no robot turns (holonomic and kinematic models), angles and angular velocities
# stay as they are and only these fields are written and read: pymunk's angle setter
# recomputes each body's rotation, about half the cost of a full state write.
_LINEAR_FIELDS = _F.POSITION | _F.VELOCITY
_POSITION_FIELDS = _F.POSITION


def _batch_columns(fields: pbatch.BodyFields, n: int) -> dict[float, int]:
    """Which column of a ``pymunk.batch`` row holds which field: the order differs between
    pymunk releases (7.3: x, y, angle, vx, vy, omega; 7.4: angle first), so it is probed
    once on a body whose fields hold the values 1 to 6."""
    space = pymunk.Space()
    body = pymunk.Body(1.0, math.inf)
    body.position, body.angle = (1.0, 2.0), 3.0
    body.velocity, body.angular_velocity = (4.0, 5.0), 6.0
    space.add(body, pymunk.Circle(body, 0.1))
    buf = pbatch.Buffer()
    pbatch.get_space_bodies(space, fields, buf)
    row = np.frombuffer(buf.float_buf(), dtype=np.float64)[:n]
    return {float(v): i for i, v in enumerate(row)}


_SC = _batch_columns(_STATE_FIELDS, 6)
_PC = _batch_columns(_POSE_FIELDS, 3)
_LC = _batch_columns(_LINEAR_FIELDS, 4)
# x and y are adjacent in every pymunk release (a Vec2d is two doubles), so each vector
# field is a slice: numpy views of the rows, no fancy-index copies.
if not (_SC[2.0] == _SC[1.0] + 1 and _SC[5.0] == _SC[4.0] + 1 and _PC[2.0] == _PC[1.0] + 1):
    raise RuntimeError("pymunk.batch does not store vector components next to each other")
_S_POS, _S_ANGLE = slice(_SC[1.0], _SC[1.0] + 2), _SC[3.0]
_S_VEL, _S_OMEGA = slice(_SC[4.0], _SC[4.0] + 2), _SC[6.0]
_P_POS, _P_ANGLE = slice(_PC[1.0], _PC[1.0] + 2), _PC[3.0]
if not (_LC[2.0] == _LC[1.0] + 1 and _LC[5.0] == _LC[4.0] + 1):
    raise RuntimeError("pymunk.batch does not store vector components next to each other")
_L_POS, _L_VEL = slice(_LC[1.0], _LC[1.0] + 2), slice(_LC[4.0], _LC[4.0] + 2)

# Slide mode. pymunk moves bodies before it resolves contacts, so a velocity written
# straight into a body pushes it into its contacts for one substep before the solver
# reacts; a robot commanded into a neighbour every step would sit ~v*dt deep in it. Each
# step therefore starts with a contact pass that leaves the poses where they are and only
# lets the solver correct the commanded velocities (see World._step_slide). What remains
# is the first impact of robots that were apart: a robot travels at most this fraction
# of its radius per substep, so an impact at full speed overlaps by at most ~r/8 for a
# moment (e.g. 4 substeps at 1 m/s, dt = 0.05 s, r = 0.2 m; one at slow speeds).
_SUBSTEP_TRAVEL = 1.0 / 16.0
_MAX_SUBSTEPS = 64
# Fraction of an overlap left after one second: pymunk's default (0.0018) lets crowds
# stay about twice as deep in each other.
_COLLISION_BIAS = 1e-6
_SOLVER_ITERATIONS = 10
_MAX_STALL_ROUNDS = 50
# Neighbour list (a Verlet list): one KD-tree query at the radius needed plus a skin of
# this many robot radii serves the following steps, which only recompute the distances of
# its pairs, until some robot has moved half the skin since the query. Robots move about
# v dt per step (0.05 m at 1 m/s, dt = 0.05 s); with r = 0.25 m the 1 m skin lasts about
# ten steps. On the benchmark's scenes at N = 1,000 and 10,000, skins of 2 to 4 r cost
# about the same (4 r a little less), 1 r and 6 r clearly more.
_SKIN_RADII = 4.0


@dataclass(frozen=True)
class WorldStep:
    """What happened in one :meth:`World.step`.

    Attributes
    ----------
    stalled : (N,) bool array
        Stall mode: the robot was commanded to move but its translation was blocked this
        step. Slide mode: all False.
    contact_pairs : (M, 2) int array
        Robot pairs ``(i, k)``, ``i < k``, rows sorted, in contact after the step: centre
        distance minus ``2 r`` below :attr:`World.contact_tolerance`. In stall mode also
        the pairs in which one robot's move was blocked by the other this step.
    substeps : int
        pymunk substeps taken (slide mode; 1 in stall mode, where pymunk only mirrors).
    stall_rounds : int
        Rounds of stall resolution (0 in slide mode).
    """

    stalled: np.ndarray
    contact_pairs: np.ndarray
    substeps: int = 1
    stall_rounds: int = 0


def _direct_step_supported() -> bool:
    """Whether this pymunk has the internals ``_space_steps`` reads (those of pymunk 7's
    ``Space.step``); another release falls back to ``Space.step`` instead of breaking."""
    space = pymunk.Space()
    names = ("_handlers", "_post_step_callbacks", "_add_later", "_remove_later",
             "_bodies_to_check", "_space", "_locked", "_removed_shapes")
    return all(hasattr(space, name) for name in names) and hasattr(_cp, "cpSpaceStep")


_DIRECT_STEP = _direct_step_supported()


def _space_steps(space: pymunk.Space, h: float, count: int) -> None:
    """``count`` calls of ``space.step(h)``.

    With no Python callbacks anywhere (no collision handlers, post-step callbacks or
    deferred adds and removes, nothing threaded) ``Space.step``'s Python bookkeeping
    around chipmunk's ``cpSpaceStep`` has nothing to do: the C step is called directly,
    the same calls with the same ``h``, so the state is bit for bit that of ``step``.
    Anything else (a user's handler on ``ROBOT_COLLISION_TYPE``, say) takes ``step``.
    """
    # pymunk's own bookkeeping of Space.step, read and kept as it does (probed at import
    # by _direct_step_supported): private to pymunk, hence the noqa
    if (not _DIRECT_STEP or space._handlers or space._post_step_callbacks  # noqa: SLF001
            or space._add_later or space._remove_later  # noqa: SLF001
            or space._bodies_to_check or space.threaded):  # noqa: SLF001
        for _ in range(count):
            space.step(h)
        return
    ptr, step = space._space, _cp.cpSpaceStep  # noqa: SLF001
    space._locked = True  # noqa: SLF001
    try:
        for _ in range(count):
            step(ptr, h)
    finally:
        space._locked = False  # noqa: SLF001
    space._removed_shapes.clear()  # noqa: SLF001


_SHAPE_IDS = all(hasattr(_cp, name) for name in (
    "cpShapeGetHashID", "cpSpaceGetShapeIDCounter", "cpSpaceSetShapeIDCounter",
    "cpSpaceAddShape", "cpSpaceRemoveShape"))


def _readd_shapes(space: pymunk.Space, shapes: Sequence[pymunk.Shape]) -> None:
    """Take ``shapes`` out of ``space`` and put them back in this order, each with the id
    it had (chipmunk numbers a shape from a counter when it is added), which drops their
    cached contacts and rebuilds their entries of the spatial index from their bodies'
    current poses. Without chipmunk's id calls, pymunk's remove and add (new ids)."""
    if not _SHAPE_IDS:
        space.remove(*shapes)
        space.add(*shapes)
        return
    # chipmunk's own calls: pymunk's bookkeeping does not change (the shapes stay in the
    # space), and a Python remove and add cost 40 us a shape
    ptr = space._space  # noqa: SLF001
    handles = [shape._shape for shape in shapes]  # noqa: SLF001
    ids = [_cp.cpShapeGetHashID(h) for h in handles]
    counter = _cp.cpSpaceGetShapeIDCounter(ptr)
    for h in handles:
        _cp.cpSpaceRemoveShape(ptr, h)
    for h, i in zip(handles, ids, strict=True):
        _cp.cpSpaceSetShapeIDCounter(ptr, i)
        _cp.cpSpaceAddShape(ptr, h)
    _cp.cpSpaceSetShapeIDCounter(ptr, counter)


def _arena(arena: object, radius: float) -> tuple[float, float, float, float]:
    xmin, ymin, xmax, ymax = validate_arena(arena)
    if xmax - xmin <= 2 * radius or ymax - ymin <= 2 * radius:
        raise ValueError(f"arena {(xmin, ymin, xmax, ymax)} must satisfy xmin < xmax and "
                         f"ymin < ymax with room for a robot of radius {radius}")
    return xmin, ymin, xmax, ymax


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


def _decode(code: np.ndarray, n: int) -> np.ndarray:
    """(M, 2) intp rows ``(code // n, code % n)`` of sorted pair codes ``i n + k``."""
    out = np.empty((len(code), 2), dtype=np.intp)
    np.floor_divide(code, n, out=out[:, 0])
    np.subtract(code, out[:, 0] * n, out=out[:, 1])
    return out


def _sorted_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Unique rows ``(i, k)``, ``i < k``, sorted lexicographically, as read-only intp.

    For pair lists that may repeat a pair or list it as ``(k, i)`` (stall mode's candidates
    and blocked pairs); a KD-tree's ``query_pairs`` needs only :func:`_sort_unique_pairs`.
    """
    if len(pairs) == 0:
        return _readonly(np.empty((0, 2), dtype=np.intp))
    lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    return _readonly(_decode(np.unique(lo * n + hi), n))


def _sort_unique_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Rows of ``pairs`` sorted lexicographically, as intp; the rows must already be
    distinct with ``i < k`` (as ``cKDTree.query_pairs`` returns them), so sorting their
    codes gives what :func:`_sorted_pairs` would, without its hash-based ``unique``."""
    code = pairs[:, 0].astype(np.int64) * n + pairs[:, 1]
    code.sort()
    return _decode(code, n)


def _distances(pos: np.ndarray, i: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Centre distances of the pairs ``(i[j], k[j])``: bit for bit ``np.linalg.norm(pos[i]
    - pos[k], axis=1)`` (the same products and the same two-term sum), with ``take``
    gathers that cost a fraction of 2-D fancy indexing (less with contiguous indices)."""
    diff = pos.take(i, axis=0)
    diff -= pos.take(k, axis=0)
    diff *= diff
    dist = diff[:, 0] + diff[:, 1]
    return np.sqrt(dist, out=dist)


def _pair_distances(pos: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Centre distances of the rows ``(i, k)`` of ``pairs`` (see :func:`_distances`)."""
    return _distances(pos, pairs[:, 0], pairs[:, 1])


def _select(pairs: np.ndarray, dist: np.ndarray,
            max_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """The rows of ``pairs`` and ``dist`` with ``dist < max_distance``, as new arrays.

    ``take`` at the kept indices: boolean indexing of (M, 2) rows costs several times
    more when the mask is irregular, as a distance filter's is.
    """
    keep = (dist < max_distance).nonzero()[0]  # flatnonzero of a 1-D mask
    return pairs.take(keep, axis=0), dist.take(keep)


@dataclass(frozen=True)
class _NeighbourList:
    """A Verlet list: the pairs closer than ``reach + skin`` at the ``anchor`` positions.

    ``first`` and ``second`` are its pairs' columns (sorted lexicographically), ``dist``
    their distances at the anchor; ``limit`` is the squared displacement from the anchor
    up to which the list holds every pair closer than ``reach`` (see
    :meth:`World._candidates`).
    """

    reach: float
    anchor: np.ndarray
    first: np.ndarray
    second: np.ndarray
    dist: np.ndarray
    limit: float


# ----------------------------------------------------------------------------- world
class World:
    """N circular robots in a walled arena with static convex obstacles, in one or more
    independent copies (worlds) stepped together.

    Parameters
    ----------
    radius : float
        Robot radius (m), > 0.
    arena : (xmin, ymin, xmax, ymax)
        The walled rectangle. The walls are static pymunk segments of thickness
        ``4 * radius`` whose inner faces lie exactly on the rectangle.
    obstacles : sequence of (k, 2) arrays
        Static convex polygons (vertices in either orientation; stored counter-clockwise).
    contact : {"slide", "stall"}
        The contact model (see the module docstring).
    dt : float
        Step length (s).
    friction : float
        Coulomb friction of robots, walls and obstacles (pymunk multiplies the two shapes'
        values), >= 0. The default 0 lets touching robots slide freely.
    n_worlds : int
        B, the number of independent copies of the arena (>= 1); each holds the same
        number of robots (see *Worlds* below).

    Attributes
    ----------
    space : pymunk.Space
        The pymunk mirror of the worlds; valid in both modes. Built by the first
        :meth:`reset` (and again when the number of robots changes).
    bodies : tuple of pymunk.Body
        The robots' bodies in robot index order.
    radius, arena, obstacles, contact, dt, friction, n_worlds
        The validated parameters (``obstacles`` as read-only counter-clockwise arrays).
    scene : swarm_envs.obstacles.StaticScene
        The arena's walls and the obstacles as scene data (polygons, every edge and wall
        as a segment); the static shapes are built from it, the controllers read it.
    wall_thickness : float
        ``4 * radius``: thickness of the wall segments behind the arena's border.
    contact_tolerance : float
        ``1e-2 * radius``: robots whose gap is below it are in contact.
    overlap_tolerance : float
        ``1e-3 * radius``: how deep start positions may overlap in :meth:`reset`.
    offsets : (B, 2) array
        Where world ``w``'s arena lies in the pymunk space (see *Worlds*).

    Notes
    -----
    pymunk settings are fixed for determinism (no threads, no sleeping, 10 solver
    iterations, ``collision_slop = 1e-3 * radius``): the same inputs give bitwise the same
    trajectory, also across processes. Robot bodies have mass 1 and an infinite moment,
    so contacts never spin them; their angular velocity is the commanded one.

    Worlds. Robot ``w * n + i`` is robot ``i`` of world ``w`` (``n`` robots per world).
    All worlds live in one pymunk space, each arena (with its walls and obstacles)
    translated by ``offsets[w]``: the arenas are tiled on a grid with a gap of the arena's
    diagonal plus two wall thicknesses between neighbours, so walls never touch, every
    robot of another world is farther than any two robots of one world can be, and each
    neighbour query is capped at that distance (:attr:`reach_limit`): no pair, contact or
    neighbour ever crosses worlds. Positions, velocities and every other array are in
    each world's own frame (the arena's coordinates); only pymunk sees the offsets, so a
    world's robots move as in a world of their own up to rounding (offsets cost a few
    ulp of their magnitude where pymunk integrates) and to the order of pymunk's contact
    solver, which visits the contacts of all worlds in one pass.

    Neighbour pairs (:meth:`neighbor_pairs`, the contact pairs, stall mode's candidates
    while a step's moves fit in the skin) come from one neighbour list: a KD-tree query
    at the largest radius asked for plus a skin of ``4 * radius``, kept while no robot
    has moved more than half the skin from where it was at the query; a step then only
    recomputes the distances of the list's pairs. The list is rebuilt after a reset, for
    a larger radius, and after such a move. Which pairs are returned, in which order, and
    their distances do not depend on it.
    """

    def __init__(self, radius: float, arena: Sequence[float],
                 obstacles: Sequence[np.ndarray] = (), contact: str = "slide",
                 dt: float = 0.05, friction: float = 0.0, *, n_worlds: int = 1) -> None:
        self.radius = validation.positive("radius", radius)
        self.arena = _arena(arena, self.radius)
        self.scene = StaticScene.build(self.arena, obstacles)
        self.obstacles = self.scene.polygons
        if not isinstance(contact, str):
            raise TypeError(f"contact must be a str, got {type(contact).__name__}")
        if contact not in CONTACT_MODELS:
            raise ValueError(f"unknown contact model {contact!r}; valid models: "
                             + ", ".join(repr(c) for c in CONTACT_MODELS))
        self.contact = contact
        self.dt = validation.positive("dt", dt)
        self.friction = validation.real("friction", friction)
        if self.friction < 0:
            raise ValueError(f"friction must be >= 0, got {self.friction!r}")
        if isinstance(n_worlds, (bool, np.bool_)) or not isinstance(n_worlds, Integral) \
                or n_worlds < 1:
            raise ValueError(f"n_worlds must be an integer >= 1, got {n_worlds!r}")
        self.n_worlds = int(n_worlds)
        self.contact_tolerance = 1e-2 * self.radius
        self.overlap_tolerance = 1e-3 * self.radius
        self.wall_thickness = 4.0 * self.radius
        xmin, ymin, xmax, ymax = self.arena
        diagonal = math.hypot(xmax - xmin, ymax - ymin)
        gap = diagonal + 2.0 * self.wall_thickness
        #: No query reaches further: two robots of one world are closer than the arena's
        #: diagonal, robots of two worlds farther than the gap between their arenas.
        self.reach_limit = gap
        self.offsets = _readonly(_tile_offsets(self.n_worlds, xmax - xmin + gap,
                                               ymax - ymin + gap))
        self._reset_done = False
        # The largest neighbour radius asked for between the last two steps: the query
        # after a step runs at it (if beyond the contact reach), so that the next
        # neighbor_pairs call, typically at the same radius, filters that query's result.
        self._wanted_radius = 0.0
        self._asked_since_step = False
        self._skin = _SKIN_RADII * self.radius
        # Rounding allowance of the list's displacement test: distances computed at
        # coordinates of magnitude x are off by a few ulp(x), far below this (the
        # KD-tree sees the tiled coordinates).
        scale = (max(abs(v) for v in self.arena) + self.radius
                 + float(np.abs(self.offsets).max(initial=0.0)))
        self._skin_margin = 1e-9 * self._skin + 1e-12 * scale
        self._list_builds = 0
        self._per_world = 0
        self._install(np.empty((0, 2)), np.empty(0))

    # ------------------------------------------------------------------ state
    @property
    def n_robots(self) -> int:
        """Number of robots of all worlds (0 before the first :meth:`reset`)."""
        return int(self._pos.shape[0])

    @property
    def robots_per_world(self) -> int:
        """Robots in each world (0 before the first :meth:`reset`)."""
        return self._per_world

    @property
    def positions(self) -> np.ndarray:
        """(B n, 2) robot centres, each in its world's frame; a read-only array that later
        steps do not modify."""
        return self._pos

    @property
    def velocities(self) -> np.ndarray:
        """(B n, 2) robot velocities after the last step (read-only, never modified)."""
        return self._vel

    @property
    def headings(self) -> np.ndarray:
        """(B n,) robot headings in radians, unwrapped (read-only, never modified)."""
        return self._heading

    @property
    def angular_velocities(self) -> np.ndarray:
        """(B n,) robot angular velocities (read-only, never modified)."""
        return self._omega

    # ------------------------------------------------------------------ reset
    def reset(self, positions: np.ndarray, headings: np.ndarray | None = None,
              worlds: Sequence[int] | np.ndarray | None = None) -> None:
        """Place robots at ``positions``, at rest.

        Parameters
        ----------
        positions : (B n, 2) array, or (k n, 2) with ``worlds``
            Robot centres in the world frame, ``n >= 1`` per world, world by world; each
            robot must lie inside the arena and clear of the obstacles and of the other
            robots of its world (up to :attr:`overlap_tolerance`).
        headings : array of one heading per robot, optional
            Initial headings (rad); zeros by default.
        worlds : sequence of k distinct world indices, optional
            Reset only these worlds (their robots in this order): every other world's
            state, pymunk bodies included, is left bit for bit as it was. Needs a first
            reset of all worlds; the number of robots per world cannot change.

        Raises
        ------
        ValueError
            For a wrong shape, a non-finite value, a bad world index, or a robot outside
            the arena or overlapping an obstacle or another robot (naming the lowest such
            index). The world is unchanged.
        TypeError
            For non-numeric input.
        """
        pos = validation.real_array("positions", positions, (None, 2), row="robot")
        chosen = None if worlds is None else self._world_indices(worlds)
        count = self.n_worlds if chosen is None else len(chosen)
        if pos.shape[0] == 0:
            raise ValueError("positions must hold at least one robot")
        if pos.shape[0] % count:
            raise ValueError(f"positions must hold the same number of robots for each of "
                             f"the {count} world(s) reset, got {pos.shape[0]} rows")
        per_world = pos.shape[0] // count
        if chosen is not None and per_world != self._per_world:
            raise ValueError(f"positions must hold {self._per_world} robots per world "
                             f"(the worlds' size), got {per_world}")
        heading = (np.zeros(pos.shape[0]) if headings is None
                   else validation.real_array("headings", headings, (pos.shape[0],),
                                              row="robot"))
        offsets = np.repeat(self.offsets if chosen is None else self.offsets[chosen],
                            per_world, axis=0)
        self._check_placement(pos, offsets)
        if chosen is not None:
            self._reset_worlds(chosen, pos, heading)
        elif self._reset_done and per_world == self._per_world and _SHAPE_IDS:
            # every robot re-inserted with its id, in index order: pymunk's contact order
            # (which follows the shapes' ids and insertion history) is a fresh space's,
            # so the same start gives the same trajectory whatever ran before
            self._reset_worlds(np.arange(self.n_worlds), pos, heading)
        else:
            self._install(pos.copy(), heading.copy())
        self._reset_done = True

    def _world_indices(self, worlds: object) -> np.ndarray:
        if not self._reset_done:
            raise ValueError("worlds: the first reset places every world")
        idx = np.asarray(worlds)
        if idx.ndim != 1 or (idx.size and idx.dtype.kind not in "iu"):
            raise ValueError(f"worlds must be a sequence of world indices, got {worlds!r}")
        idx = idx.astype(np.intp)
        if idx.size == 0:
            raise ValueError("worlds must name at least one world")
        bad = (idx < 0) | (idx >= self.n_worlds)
        if bad.any():
            raise ValueError(f"worlds: index {int(idx[bad][0])} is not a world "
                             f"(n_worlds={self.n_worlds})")
        if len(np.unique(idx)) != len(idx):
            raise ValueError("worlds must not repeat a world")
        return idx

    def _check_placement(self, pos: np.ndarray, offsets: np.ndarray) -> None:
        r, tol = self.radius, self.overlap_tolerance
        wall, obstacle = self._static_clearances(pos)
        out = wall < r - tol
        into = (obstacle < r - tol) if obstacle.size else np.zeros((len(pos), 0), bool)
        # the tiled coordinates keep robots of different worlds apart
        pairs = cKDTree(pos + offsets).query_pairs(2 * r - tol, output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            pairs = pairs[d < 2 * r - tol]
        bad_pair = np.zeros(len(pos), bool)
        bad_pair[pairs[:, 0]] = True
        bad = out | into.any(axis=1) | bad_pair
        if not bad.any():
            return
        i = int(np.flatnonzero(bad)[0])
        where = f"robot {i} at ({pos[i, 0]:.6g}, {pos[i, 1]:.6g})"
        if out[i]:
            raise ValueError(f"positions: {where} is not inside the arena {self.arena} "
                             f"by the radius {r}")
        if into[i].any():
            raise ValueError(f"positions: {where} overlaps obstacle "
                             f"{int(np.flatnonzero(into[i])[0])}")
        k = int(pairs[pairs[:, 0] == i, 1].min())
        raise ValueError(f"positions: {where} overlaps robot {k} (centre distance "
                         f"{np.linalg.norm(pos[i] - pos[k]):.6g} < 2 * radius = {2 * r})")

    def _install(self, pos: np.ndarray, heading: np.ndarray) -> None:
        """Build the pymunk space for a validated state of all worlds and make it
        current."""
        r = self.radius
        space = pymunk.Space(threaded=False)
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.iterations = _SOLVER_ITERATIONS
        space.sleep_time_threshold = math.inf
        space.collision_slop = 1e-3 * r
        space.collision_bias = _COLLISION_BIAS

        # All static shapes hang on the space's one static body, so the batch buffers
        # carry exactly one static row, after the robots.
        static = space.static_body
        w = 0.5 * self.wall_thickness
        xmin, ymin, xmax, ymax = self.scene.arena
        corners = np.array([(xmin - w, ymin - w), (xmax + w, ymin - w),
                            (xmax + w, ymax + w), (xmin - w, ymax + w)])
        shapes: list[pymunk.Shape] = []
        for ox, oy in self.offsets.tolist():
            tiled = (corners + (ox, oy)).tolist()
            shapes += [pymunk.Segment(static, tiled[j], tiled[(j + 1) % 4], w)
                       for j in range(4)]
            shapes += [pymunk.Poly(static, (poly + (ox, oy)).tolist())
                       for poly in self.scene.polygons]
        for shape in shapes:
            shape.friction = self.friction
            shape.elasticity = 0.0
            shape.collision_type = STATIC_COLLISION_TYPE

        n = len(pos)
        self._per_world = n // self.n_worlds
        self._row_offsets = (None if not self.offsets.any() else
                             _readonly(np.repeat(self.offsets, self._per_world, axis=0)))
        tiled_pos = self._tiled(pos)
        bodies, circles = [], []
        for (x, y), h in zip(tiled_pos.tolist(), heading.tolist(), strict=True):
            body = pymunk.Body(1.0, math.inf)
            body.position = (x, y)
            body.angle = h
            circle = pymunk.Circle(body, r)
            circle.friction = self.friction
            circle.elasticity = 0.0
            circle.collision_type = ROBOT_COLLISION_TYPE
            bodies.append(body)
            circles.append(circle)
        space.add(*bodies, *shapes, *circles)

        self.space = space
        self.bodies = tuple(bodies)
        self._circles = tuple(circles)
        self._static_body = static
        self._make_buffers()
        self._commit(pos, np.zeros((n, 2)), heading, np.zeros(n))
        self._list = None

    def _reset_worlds(self, worlds: np.ndarray, pos: np.ndarray, heading: np.ndarray
                      ) -> None:
        """Rewrite the robots of ``worlds`` (validated rows, world by world), at rest, in
        the existing space: the others' rows are read from pymunk and written back as
        they are, and the reset robots' shapes are taken out of the space and put back
        with the ids they had, which drops their cached contacts (pymunk keeps a
        contact's impulses for a few steps after it ends, and would warm-start the new
        episode with them) and leaves pymunk's spatial index as a fresh space builds it
        when every robot is reset."""
        n = self._per_world
        rows = (worlds[:, None] * n + np.arange(n)).ravel()
        self._get_buf.clear()
        pbatch.get_space_bodies(self.space, _STATE_FIELDS, self._get_buf)
        raw = np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(-1, 6)
        state = self._state_rows
        state[...] = raw
        tiled = pos if self._row_offsets is None else pos + self._row_offsets[rows]
        state[rows, _S_POS] = tiled
        state[rows, _S_ANGLE] = heading
        state[rows, _S_VEL] = 0.0
        state[rows, _S_OMEGA] = 0.0
        pbatch.set_space_bodies(self.space, _STATE_FIELDS, self._state_buf)
        _readd_shapes(self.space, [self._circles[i] for i in rows.tolist()])
        new = [np.array(a) for a in (self._pos, self._vel, self._heading, self._omega)]
        new[0][rows] = pos
        new[1][rows] = 0.0
        new[2][rows] = heading
        new[3][rows] = 0.0
        self._spin = bool(new[3].any())
        self._commit(*new)

    def _make_buffers(self) -> None:
        """The ``pymunk.batch`` buffers of the current space: one to read the state, and
        set-buffers wrapping numpy arrays (zero copy), whose robot rows are written in
        place each step; the static row keeps the static body's own state, so writing it
        back is a no-op. The buffer objects are made once and reused for every space:
        each new read buffer that pymunk fills keeps its memory for good (49 KB per
        1,000 bodies, measured with pymunk 7.4)."""
        if not hasattr(self, "_get_buf"):
            self._get_buf = pbatch.Buffer()
            self._pose_buf, self._state_buf = pbatch.Buffer(), pbatch.Buffer()
            self._linear_buf, self._position_buf = pbatch.Buffer(), pbatch.Buffer()
        buf = self._get_buf
        buf.clear()
        pbatch.get_space_bodies(self.space, _F.BODY_ID | _STATE_FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        expected = np.array([b.id for b in self.bodies] + [self._static_body.id],
                            dtype=np.uintp)
        # The whole batch I/O relies on this order; fail loudly if pymunk ever changes it.
        if ids.shape != expected.shape or not np.array_equal(ids, expected):
            raise RuntimeError("pymunk.batch does not list the robot bodies in index order "
                               "followed by the static body")
        rows = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 6)
        n = len(self.bodies)
        pose_rows = np.empty((len(rows), 3))
        pose_rows[:, _P_POS] = rows[:, _S_POS]
        pose_rows[:, _P_ANGLE] = rows[:, _S_ANGLE]
        self._pose_buf.set_float_buf(pose_rows)
        state_rows = rows.copy()
        self._state_buf.set_float_buf(state_rows)
        self._state_rows = state_rows
        robots = state_rows[:n]
        self._set_pos, self._set_angle = robots[:, _S_POS], robots[:, _S_ANGLE]
        self._set_vel, self._set_omega = robots[:, _S_VEL], robots[:, _S_OMEGA]
        self._pose_pos, self._pose_angle = pose_rows[:n, _P_POS], pose_rows[:n, _P_ANGLE]
        linear_rows = np.empty((len(rows), 4))
        linear_rows[:, _L_POS] = rows[:, _S_POS]
        linear_rows[:, _L_VEL] = rows[:, _S_VEL]
        self._linear_buf.set_float_buf(linear_rows)
        position_rows = rows[:, _S_POS].copy()
        self._position_buf.set_float_buf(position_rows)
        self._lin_pos, self._lin_vel = linear_rows[:n, _L_POS], linear_rows[:n, _L_VEL]
        self._only_pos = position_rows[:n]
        # whether a body may carry an angular velocity (then every field is written)
        self._spin = bool(rows[:n, _S_OMEGA].any())

    # The batch buffers are C data (cffi) that cannot be pickled; they are views of the
    # space, rebuilt from it. The space itself pickles whole, its cached contact impulses
    # and time step included (pymunk >= 7), so a copy steps exactly like the original.
    _BUFFERS = ("_get_buf", "_pose_buf", "_state_buf", "_state_rows", "_set_pos",
                "_set_angle", "_set_vel", "_set_omega", "_pose_pos", "_pose_angle",
                "_linear_buf", "_position_buf", "_lin_pos", "_lin_vel", "_only_pos")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in self._BUFFERS:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._make_buffers()

    # ------------------------------------------------------------------ geometry
    def _tiled(self, points: np.ndarray) -> np.ndarray:
        """Per-robot points (B n, 2) in the space's tiled coordinates."""
        return points if self._row_offsets is None else points + self._row_offsets

    def _static_clearances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances of ``points`` to the arena walls (N,) and obstacles (N, J).

        Positive outside the solid, negative inside (the wall distance is negative outside
        the arena rectangle; an obstacle distance is negative inside the polygon).
        """
        xmin, ymin, xmax, ymax = self.arena
        x, y = points[:, 0], points[:, 1]
        wall = np.minimum(np.minimum(x - xmin, xmax - x), np.minimum(y - ymin, ymax - y))
        obstacle = np.empty((len(points), len(self.obstacles)))
        for j, verts in enumerate(self.obstacles):
            edge = np.roll(verts, -1, axis=0) - verts                      # (k, 2)
            rel = points[:, None, :] - verts[None, :, :]                   # (N, k, 2)
            t = np.clip(np.einsum("nkd,kd->nk", rel, edge) / np.sum(edge * edge, axis=1),
                        0.0, 1.0)
            gap = rel - t[:, :, None] * edge[None, :, :]
            dist = np.sqrt(np.min(np.einsum("nkd,nkd->nk", gap, gap), axis=1))
            # Counter-clockwise vertices: a point left of every edge is inside.
            cross = edge[None, :, 0] * rel[:, :, 1] - edge[None, :, 1] * rel[:, :, 0]
            obstacle[:, j] = np.where((cross >= 0).all(axis=1), -dist, dist)
        return wall, obstacle

    def _static_clearance(self, points: np.ndarray) -> np.ndarray:
        wall, obstacle = self._static_clearances(points)
        return np.minimum(wall, obstacle.min(axis=1)) if obstacle.size else wall

    def _kdtree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self._tiled(self._pos))
        return self._tree

    def _candidates(self, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs ``(i[j], k[j])``, ``i < k``, sorted lexicographically, among which are all
        pairs closer than ``reach`` at the current positions, and their current centre
        distances: three (M,) arrays (the first two may be the list's own, not to modify).

        The neighbour list: a KD-tree query at ``reach + skin`` at earlier positions, the
        anchor. If no robot has moved more than ``m <= skin / 2`` (less a rounding margin)
        from its anchor position, a pair now closer than ``reach`` was closer than ``reach
        + 2 m`` at the anchor (triangle inequality): the list holds it, and only the list's
        pairs within ``reach + 2 m`` at the anchor need their distance recomputed. The list
        is rebuilt when a robot has moved further, when a larger ``reach`` is asked for,
        and after a reset. Queries stop at :attr:`reach_limit`, beyond which only robots
        of other worlds lie.
        """
        pos = self._pos
        held = self._list
        if held is not None and held.reach >= reach:
            step = pos - held.anchor
            step *= step
            moved = float((step[:, 0] + step[:, 1]).max(initial=0.0))
            if moved <= held.limit:
                cut = reach + 2.0 * math.sqrt(moved) + self._skin_margin
                if cut >= held.reach + self._skin:
                    first, second = held.first, held.second
                else:
                    near = (held.dist <= cut).nonzero()[0]
                    first, second = held.first.take(near), held.second.take(near)
                return first, second, _distances(pos, first, second)
        found = self._kdtree().query_pairs(min(reach + self._skin, self.reach_limit),
                                           output_type="ndarray")
        pairs = _sort_unique_pairs(found, self.n_robots)
        # Contiguous columns: the gathers of every later step run faster.
        first, second = pairs[:, 0].copy(), pairs[:, 1].copy()
        dist = _distances(pos, first, second)
        half = max(0.5 * self._skin - self._skin_margin, 0.0)
        self._list = _NeighbourList(reach, pos, first, second, dist, half * half)
        self._list_builds += 1
        return first, second, dist

    def _pairs_below(self, max_distance: float,
                     query_distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Sorted pairs ``(i, k)``, ``i < k``, with centre distance below ``max_distance``,
        and those distances, at the current positions.

        One pass over the neighbour list (:meth:`_candidates`) per set of positions: its
        result, at ``max(max_distance, query_distance)``, is kept until the positions
        change, and a call at a smaller distance filters it. Membership is decided by the
        same test, ``distance < max_distance`` on the same distances (bit for bit those of
        a fresh query), whichever list or pass found the pair; the rows of the cache are
        never handed out (callers get masked or copied arrays).
        """
        near = self._near
        if near is None or near[0] < max_distance:
            reach = max(max_distance, query_distance)
            first, second, dist = self._candidates(reach)
            keep = (dist < reach).nonzero()[0]
            pairs = np.empty((keep.size, 2), dtype=first.dtype)
            pairs[:, 0] = first.take(keep)  # cheaper than np.stack's generic path
            pairs[:, 1] = second.take(keep)
            near = self._near = (reach, pairs, dist.take(keep))
        reach, pairs, dist = near
        if max_distance < reach:
            return _select(pairs, dist, max_distance)
        return pairs.copy(), dist.copy()

    def _contacts(self) -> np.ndarray:
        """Pairs whose gap is below the contact tolerance, at the current positions (also
        the step's neighbour query, at the radius asked for before it)."""
        reach = 2 * self.radius + self.contact_tolerance
        return self._pairs_below(reach, self._wanted_radius)[0]

    # ------------------------------------------------------------------ queries
    def neighbor_pairs(self, max_distance: float) -> np.ndarray:
        """Robot pairs of one world whose centre distance is below ``max_distance``.

        Parameters
        ----------
        max_distance : float
            Centre-distance threshold (m), > 0 (strict: pairs at exactly this distance
            are left out; beyond the arena's diagonal every pair of a world is in).

        Returns
        -------
        (M, 2) intp array
            Rows ``(i, k)`` with ``i < k``, sorted lexicographically (deterministic).
        """
        max_distance = min(validation.positive("max_distance", max_distance), self.reach_limit)
        if self._asked_since_step:
            self._wanted_radius = max(self._wanted_radius, max_distance)
        else:
            self._wanted_radius, self._asked_since_step = max_distance, True
        if self._per_world < 2:
            return np.empty((0, 2), dtype=np.intp)
        return self._pairs_below(max_distance, self._wanted_radius)[0]

    def nearest(self, k: int, max_distance: float = math.inf,
                points: np.ndarray | None = None) -> np.ndarray:
        """(B n, k) indices of each robot's k nearest other robots of its world closer
        than ``max_distance``, nearest first; ``B n`` where there are fewer. Distances
        are between the robots' centres, or between ``points`` (B n, 2; one per robot,
        in its world's frame, e.g. the unicycles' offset points) if given. One KD-tree
        query for all robots."""
        n = self.n_robots
        bound = min(float(max_distance), self.reach_limit)
        if points is None:
            tree, where = self._kdtree(), self._tiled(self._pos)
        else:
            where = self._tiled(np.asarray(points, dtype=float))
            tree = cKDTree(where)
        _, idx = tree.query(where, k=k + 1, distance_upper_bound=bound)
        idx = idx.reshape(n, k + 1)
        rows = np.arange(n)
        if np.array_equal(idx[:, 0], rows):
            return idx[:, 1:]
        # a stable sort moves the robot itself to the back, keeping distance order (two
        # coincident robots may list each other first)
        keep = np.argsort(idx == rows[:, None], axis=1, kind="stable")[:, :k]
        return np.take_along_axis(idx, keep, axis=1)

    def clearances(self) -> np.ndarray:
        """(B n,) gap from each robot to its nearest other robot of its world (``inf``
        if alone). The gap is the centre distance minus ``2 * radius``; negative means
        overlap."""
        if self._per_world < 2:
            return np.full(self.n_robots, np.inf)
        d, _ = self._kdtree().query(self._tiled(self._pos), k=2,
                                    distance_upper_bound=self.reach_limit)
        return d[:, 1] - 2 * self.radius

    def min_clearance(self) -> float:
        """Smallest gap between any two robots of a world (``inf`` with fewer than two
        robots per world)."""
        gaps = self.clearances()
        return float(gaps.min()) if gaps.size else math.inf

    def static_clearances(self) -> np.ndarray:
        """(B n,) gap from each robot to the nearest wall or obstacle (negative: overlap)."""
        return self._static_clearance(self._pos) - self.radius

    def inside_arena(self, margin: float = 0.0) -> np.ndarray:
        """(B n,) True where a robot's disc lies inside the arena, allowing ``margin``.

        Parameters
        ----------
        margin : float
            How far (m, >= 0) a disc may reach into a wall and still count as inside.
        """
        margin = validation.real("margin", margin)
        if margin < 0:
            raise ValueError(f"margin must be >= 0, got {margin!r}")
        return self._static_clearances(self._pos)[0] >= self.radius - margin

    # ------------------------------------------------------------------ step
    def step(self, vel_cmd: np.ndarray, omega_cmd: np.ndarray, *, check: bool = True
             ) -> WorldStep:
        """Apply commanded velocities for one step of ``dt`` in every world.

        Parameters
        ----------
        vel_cmd : (B n, 2) array
            Commanded world-frame linear velocities of the robot centres.
        omega_cmd : (B n,) array
            Commanded angular velocities.
        check : bool
            Validate the commands (shape, dtype, finiteness); ``False`` is for callers
            that hand in float64 arrays of the right shapes they built themselves (the
            simulation), and leaves them unread after the call.

        Returns
        -------
        WorldStep

        Raises
        ------
        ValueError
            For a wrong shape or a non-finite value (the world is unchanged).
        TypeError
            For non-numeric input.
        RuntimeError
            Before the first :meth:`reset`.

        Notes
        -----
        Slide mode: the commands are written to the bodies (``pymunk.batch``) and pymunk
        steps ``dt`` in ``n`` equal substeps of ``h = dt / n``,
        ``n = ceil(max |vel_cmd| dt / (r / 16))`` clipped to ``[1, 64]`` (the fastest
        robot of every world: the worlds share pymunk's steps), after one contact pass of
        length ``h`` that leaves the poses unchanged and lets the solver remove the
        commanded motion into current contacts (pymunk moves bodies before solving
        contacts, so without it a robot commanded into a neighbour every step would sit
        about ``|v| h`` deep in it). Contacts may change the velocities within
        the step; the state read back (``pymunk.batch``) is pymunk's. A free robot moves
        ``vel_cmd * dt`` (bit for bit when ``n = 1`` in a lone world). A robot pushed
        into a contact stays within pymunk's slop (``1e-3 r``); an impact at speed ``v``
        overlaps by up to about ``2 v h`` (``r / 8``) until the next substeps push the
        bodies apart. As a safety net, a robot whose centre has left the arena rectangle
        (only possible far above ``64 r / (16 dt)``) is put back inside with its outward
        velocity removed.

        Stall mode: with ``P = pos + vel_cmd dt``, robots whose proposed disc overlaps a
        wall or an obstacle stall; then, in rounds over ``X = where(moving, P, pos)``,
        every overlapping pair in which one robot moves stalls that robot, and in a pair
        where both move the higher index yields to the lower one (Stage updates robots in
        index order) -- provided the lower one is not itself yielding or stalling in that
        round, so stalls propagate down a chain rather than all at once. Rounds repeat
        until no pair overlaps; after 50 rounds every moving robot still in an overlap
        stalls, until none is. A pair already closer than ``2 r`` (within the reset
        tolerance) only conflicts if it gets closer. Stalled robots keep their position
        and get zero velocity; every heading integrates ``omega_cmd * dt``. Worlds do not
        share pairs, so each world's rounds are those it would have alone.
        """
        if not self._reset_done:
            raise RuntimeError("World.step called before World.reset")
        n = self.n_robots
        if check:
            vel = validation.real_array("vel_cmd", vel_cmd, (n, 2), row="robot")
            omega = validation.real_array("omega_cmd", omega_cmd, (n,), row="robot")
        else:
            vel, omega = vel_cmd, omega_cmd
        self._asked_since_step = False
        if self.contact == "slide":
            return self._step_slide(vel, omega)
        return self._step_stall(vel, omega)

    def _read(self, n: int, fields: pbatch.BodyFields, width: int) -> np.ndarray:
        self._get_buf.clear()
        pbatch.get_space_bodies(self.space, fields, self._get_buf)
        return np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(
            -1, width)[:n]

    def _write_state(self, pos: np.ndarray, heading: np.ndarray, vel: np.ndarray,
                     omega: np.ndarray, spin: bool = True) -> None:
        """Write the bodies' state: every field, or only positions and velocities when
        no body turns (``spin`` False: the angles and the zero angular velocities pymunk
        holds are then the world's)."""
        if spin:
            self._set_pos[...] = self._tiled(pos)
            self._set_angle[...] = heading
            self._set_vel[...] = vel
            self._set_omega[...] = omega
            pbatch.set_space_bodies(self.space, _STATE_FIELDS, self._state_buf)
        else:
            self._lin_pos[...] = self._tiled(pos)
            self._lin_vel[...] = vel
            pbatch.set_space_bodies(self.space, _LINEAR_FIELDS, self._linear_buf)

    def _spins(self, omega: np.ndarray) -> bool:
        """Whether this step must write angles and angular velocities: some body turns
        now, or carries the angular velocity of a step before (which must be zeroed)."""
        was, self._spin = self._spin, bool(omega.any())
        return was or self._spin

    def _substeps(self, vel: np.ndarray) -> int:
        # the largest squared speed, one square root (a quarter of np.hypot's cost here;
        # the count can only differ where a speed lies within an ulp of a count's edge,
        # which the allowance below already keeps from mattering)
        sq = vel * vel
        top = math.sqrt(float(np.maximum.reduce(np.add(sq[:, 0], sq[:, 1], out=sq[:, 0]))))
        # The small allowance keeps a robot at exactly a multiple of the travel limit
        # (e.g. at its speed cap) from taking an extra substep through rounding.
        travel = top * self.dt / (_SUBSTEP_TRAVEL * self.radius)
        return int(min(_MAX_SUBSTEPS, max(1, math.ceil(travel * (1.0 - 1e-9)))))

    def _step_slide(self, vel: np.ndarray, omega: np.ndarray) -> WorldStep:
        n = self.n_robots
        substeps = self._substeps(vel)
        h = self.dt / substeps
        # Contact pass: start the bodies one substep behind their poses, so that pymunk's
        # position update brings them back onto them; it then finds the contacts at the
        # current poses and corrects the commanded velocities (no pushing into a touching
        # neighbour). The exact poses are then restored, removing rounding.
        # (vel * -h + pos is bit for bit pos - vel * h, computed in the set-buffer itself.)
        pos, heading = self._pos, self._heading
        tiled = self._tiled(pos)
        spin = self._spins(omega)
        if spin:
            np.multiply(vel, -h, out=self._set_pos)
            self._set_pos += tiled
            np.multiply(omega, -h, out=self._set_angle)
            self._set_angle += heading
            self._set_vel[...] = vel
            self._set_omega[...] = omega
            pbatch.set_space_bodies(self.space, _STATE_FIELDS, self._state_buf)
            _space_steps(self.space, h, 1)
            self._pose_pos[...] = tiled
            self._pose_angle[...] = heading
            pbatch.set_space_bodies(self.space, _POSE_FIELDS, self._pose_buf)
            _space_steps(self.space, h, substeps)
            state = self._read(n, _STATE_FIELDS, 6)
            raw_pos, raw_vel = state[:, _S_POS], state[:, _S_VEL]
            heading, new_omega = state[:, _S_ANGLE].copy(), state[:, _S_OMEGA].copy()
        else:
            np.multiply(vel, -h, out=self._lin_pos)
            self._lin_pos += tiled
            self._lin_vel[...] = vel
            pbatch.set_space_bodies(self.space, _LINEAR_FIELDS, self._linear_buf)
            _space_steps(self.space, h, 1)
            self._only_pos[...] = tiled
            pbatch.set_space_bodies(self.space, _POSITION_FIELDS, self._position_buf)
            _space_steps(self.space, h, substeps)
            state = self._read(n, _LINEAR_FIELDS, 4)
            raw_pos, raw_vel = state[:, _L_POS], state[:, _L_VEL]
            new_omega = omega.copy()
        # Contiguous copies: the read buffer is reused, the arrays handed out must not be.
        if self._row_offsets is None:
            pos = raw_pos.copy()
        else:
            # each world's frame: the old positions plus pymunk's displacement (exact: the
            # tiled poses before and after are close), so a robot pymunk did not move
            # keeps its position bit for bit
            pos = raw_pos - tiled
            pos += self._pos
        new_vel = raw_vel.copy()

        xmin, ymin, xmax, ymax = self.arena
        # Column reductions settle the usual case (nobody outside) without an (N, 2)
        # comparison (ufunc reductions: pos.min/max without their Python-level dispatch;
        # a NaN compares False either way).
        # (per column: a reduction along the long axis of an (N, 2) array runs an inner
        # loop of length 2, several times slower)
        x, y = pos[:, 0], pos[:, 1]
        low_x, low_y = float(np.minimum.reduce(x)), float(np.minimum.reduce(y))
        high_x, high_y = float(np.maximum.reduce(x)), float(np.maximum.reduce(y))
        if low_x < xmin or low_y < ymin or high_x > xmax or high_y > ymax:
            lo = np.array([xmin, ymin])
            hi = np.array([xmax, ymax])
            escaped = ((pos < lo) | (pos > hi)).any(axis=1)
            r = self.radius
            inner = np.clip(pos, lo + r, hi - r)
            push = inner - pos
            # Drop only the velocity component that points further out of the arena.
            outward = (np.sign(push) * new_vel) < 0
            new_vel = np.where(escaped[:, None] & outward, 0.0, new_vel)
            pos = np.where(escaped[:, None], inner, pos)
            self._write_state(pos, heading, new_vel, new_omega, spin)

        self._commit(pos, new_vel, heading, new_omega)
        return WorldStep(stalled=_readonly(np.zeros(n, dtype=bool)),
                         contact_pairs=_readonly(self._contacts()),
                         substeps=substeps, stall_rounds=0)

    def _step_stall(self, vel: np.ndarray, omega: np.ndarray) -> WorldStep:
        n, r, dt = self.n_robots, self.radius, self.dt
        pos = self._pos
        proposed = pos + vel * dt
        movers = np.flatnonzero((vel[:, 0] != 0.0) | (vel[:, 1] != 0.0))
        moving = np.zeros(n, dtype=bool)
        moving[movers] = True

        # Walls and obstacles do not move: one check at the proposed positions settles them.
        # Like robot pairs, a robot already touching them may move if it does not go deeper.
        clear_now = self._static_clearance(pos[movers])
        clear_next = self._static_clearance(proposed[movers])
        moving[movers[(clear_next < r) & (clear_next < clear_now)]] = False

        # All candidate pairs up front; the rounds then only recompute distances over them.
        # A pair that can overlap in some round, at some mix of current and proposed
        # positions, is now closer than 2 r plus the two robots' moves (triangle
        # inequality). While the moves fit in the neighbour list's skin, the list gives
        # those pairs (and their current distances) without a new KD-tree; pairs that
        # cannot overlap never conflict, so the rounds are the same as over the exact set.
        # Faster moves take one KD-tree over both positions, pairs close in some mix.
        shift = proposed[movers] - pos[movers]
        shift *= shift
        travel = math.sqrt(float((shift[:, 0] + shift[:, 1]).max(initial=0.0)))
        if 2.0 * travel <= self._skin:
            bound = (2.0 * r + 2.0 * travel) * (1.0 + 1e-9) + self._skin_margin
            cand, d_now = self._pairs_below(bound, self._wanted_radius)
        else:
            tiled = self._tiled(pos)
            points = np.vstack([tiled, tiled[movers] + (proposed[movers] - pos[movers])])
            owner = np.concatenate([np.arange(n), movers])
            found = cKDTree(points).query_pairs(2 * r, output_type="ndarray")
            a, b = owner[found[:, 0]], owner[found[:, 1]]
            cand = _sorted_pairs(np.stack([a, b], axis=1)[a != b], n)
            d_now = _pair_distances(pos, cand)
        ci, ck = cand[:, 0].copy(), cand[:, 1].copy()

        blocked: list[np.ndarray] = []
        rounds = 0
        while len(cand):
            x = np.where(moving[:, None], proposed, pos)
            d = _distances(x, ci, ck)
            # A pair where neither robot moves keeps d == d_now and never conflicts.
            conflict = (d < 2 * r) & (d < d_now)
            if not conflict.any():
                break
            rounds += 1
            i, k = ci[conflict], ck[conflict]
            mi, mk = moving[i], moving[k]
            if rounds > _MAX_STALL_ROUNDS:
                losers = np.concatenate([i[mi], k[mk]])
                blocked.append(np.stack([i, k], axis=1))
            else:
                # A robot in conflict with a still robot stalls for certain: the still one
                # stays put whatever else happens.
                one = mi != mk
                certain = np.where(mi[one], i[one], k[one])
                # Among moving pairs the higher index yields, but only to a robot sure to
                # keep moving this round (not yielding, not stalling itself).
                both = mi & mk
                unsure = np.zeros(n, dtype=bool)
                unsure[k[both]] = True
                unsure[certain] = True
                yields = both & ~unsure[i]
                losers = np.concatenate([certain, k[yields]])
                blocked.append(np.stack([i[one | yields], k[one | yields]], axis=1))
            moving[losers] = False

        stalled = np.zeros(n, dtype=bool)
        stalled[movers] = ~moving[movers]
        new_pos = np.where(moving[:, None], proposed, pos)
        new_vel = np.where(moving[:, None], vel, 0.0)
        new_heading = self._heading + omega * dt

        # Stepping pymunk from the old poses with the effective velocities refreshes its
        # spatial index and arbiters; the exact state is written afterwards, so the space
        # mirrors the world (up to the offsets' rounding).
        spin = self._spins(omega)
        self._write_state(pos, self._heading, new_vel, omega, spin)
        _space_steps(self.space, dt, 1)
        self._write_state(new_pos, new_heading, new_vel, omega, spin)

        self._commit(new_pos, new_vel, new_heading, omega.copy())
        contacts = self._contacts()
        # Blocked pairs may repeat or already be in contact: only then is unique needed.
        contacts = (_sorted_pairs(np.vstack([contacts, *blocked]), n) if blocked
                    else _readonly(contacts))
        return WorldStep(stalled=_readonly(stalled),
                         contact_pairs=contacts,
                         substeps=1, stall_rounds=rounds)

    def _commit(self, pos: np.ndarray, vel: np.ndarray, heading: np.ndarray,
                omega: np.ndarray) -> None:
        # Fresh arrays each step: arrays handed out earlier stay valid snapshots.
        self._pos = _readonly(pos)
        self._vel = _readonly(vel)
        self._heading = _readonly(heading)
        self._omega = _readonly(omega)
        self._tree = None
        self._near = None


def _tile_offsets(n_worlds: int, pitch_x: float, pitch_y: float) -> np.ndarray:
    """(B, 2) offsets of B arenas on a grid of ``ceil(sqrt(B))`` columns: world 0 at the
    arena's own place (a lone world is not moved at all)."""
    cols = math.ceil(math.sqrt(n_worlds))
    w = np.arange(n_worlds)
    return np.stack([(w % cols) * pitch_x, (w // cols) * pitch_y], axis=1).astype(float)
