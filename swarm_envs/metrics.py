"""Per-step and per-episode congestion metrics (docs/design.md section 10).

The simulation gathers per-robot arrays after each step and hands them to
:class:`MetricsTracker.update`, which returns that step's metrics (for ``infos``) and
accumulates the episode statistics returned by :meth:`MetricsTracker.summary`. Every
operation is vectorised over robots; a step costs O(N + M log M) for N robots and M
robot-robot contact pairs.

Time conventions
----------------
Iterations are counted as in the paper: the first call to ``update`` is iteration 1, so
an event first seen at the k-th update happened at iteration k. Times reported in
iterations (``paper_time``, ``makespan``, ``mean_arrival_time``) convert to seconds by
multiplying with ``dt``; rates (``throughput``, ``collisions_per_robot_minute``) are
already in seconds or minutes of simulated time.

Geometry that is expensive or belongs elsewhere (ellipse intersection areas, surface
clearance, who is inside which ellipse) is computed by the caller and passed in, so this
module depends on numpy and ``geometry.point_segment_distance`` alone: the one test
made here is a held robot's distance to the static scene's segments (``pinned``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs import validation
from swarm_envs.geometry import point_segment_distance

__all__ = [
    "STEP_KEYS",
    "SUMMARY_KEYS",
    "MetricsTracker",
    "RobotEvents",
    "checkpoint_passed",
    "undefined_as_none",
]

#: Keys of the dict returned by :meth:`MetricsTracker.update` (all values are floats).
STEP_KEYS: tuple[str, ...] = (
    "passed_fraction",
    "at_goal_fraction",
    "cohesion",
    "contacts_begun",
    "intergroup_contacts_begun",
    "contacts",
    "min_clearance",
    "overlap_area",
    "stall_fraction",
    "blocked_fraction",
    "mean_accel",
    "arrivals",
    "out_of_group_fraction",
    "pinned_fraction",
    "captured_fraction",
)

#: Keys of the dict returned by :meth:`MetricsTracker.summary`.
SUMMARY_KEYS: tuple[str, ...] = (
    "steps",
    "paper_time",
    "censored",
    "n_not_passed",
    "paper_time_per_group",
    "n_not_passed_per_group",
    "makespan",
    "makespan_censored",
    "n_arrived",
    "mean_arrival_time",
    "sum_of_costs",
    "success_rate",
    "throughput",
    "throughput_makespan",
    "collisions",
    "intergroup_collisions",
    "contacts_begun",
    "blocked_moves",
    "collisions_per_robot_minute",
    "min_clearance",
    "cohesion",
    "overlap_integral",
    "stall_fraction",
    "blocked_fraction",
    "smoothness",
    "out_of_group_fraction",
    "out_of_group_longest",
    "pinned_fraction",
    "pinned_longest",
    "captured_fraction",
    "captured_longest",
)

# A unit direction is checked with this tolerance: callers normalise in float64, so any
# larger error means an unnormalised vector was passed, which would silently scale the
# checkpoint distance.
_UNIT_TOL = 1e-6


def _float_array(name: str, value: ArrayLike, shape: tuple[int | None, ...]
                 ) -> NDArray[np.float64]:
    """``value`` as a finite float64 array of ``shape``, rows named as robots."""
    return validation.real_array(name, value, shape, row="robot")


# --------------------------------------------------------------------------- checkpoint


def checkpoint_passed(
    positions: ArrayLike,
    origin: ArrayLike,
    direction: ArrayLike,
    distance: ArrayLike,
) -> NDArray[np.bool_]:
    """Whether each robot has passed its group's checkpoint line.

    The checkpoint of a group is the line normal to its start-to-goal direction, at
    ``distance`` along that direction from ``origin`` (the group's start centre). A robot
    has passed it when ``dot(position - origin, direction) >= distance``; a robot exactly
    on the line counts as passed. This is the paper's time measure: "the number of
    iterations necessary for the last robot to overpass a fixed point in its initial
    movement direction".

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Robot positions (m).
    origin : array_like, shape (N, 2) or (2,)
        Start centre of each robot's group, gathered per robot by the caller
        (``group_origin[group_of]``); a single ``(2,)`` point applies to every robot.
    direction : array_like, shape (N, 2) or (2,)
        Unit start-to-goal direction of each robot's group, per robot or shared.
    distance : array_like, shape (N,) or scalar
        Distance of the checkpoint line from ``origin`` along ``direction`` (m).

    Returns
    -------
    numpy.ndarray of bool, shape (N,)
        True where the robot is on or beyond its checkpoint line.

    Raises
    ------
    ValueError
        If an argument has the wrong shape, is not finite, or a direction is not unit.
    """
    pos = _float_array("positions", positions, (None, 2))
    n = pos.shape[0]

    def per_robot(name: str, value: ArrayLike, tail: tuple[int, ...]) -> NDArray[np.float64]:
        arr = np.asarray(value)
        if arr.shape == tail:
            # One value for every robot: broadcast rather than make the caller tile it.
            arr = np.broadcast_to(arr, (n, *tail))
        return _float_array(name, arr, (n, *tail))

    org = per_robot("origin", origin, (2,))
    dirs = per_robot("direction", direction, (2,))
    dist = per_robot("distance", distance, ())
    norms = np.linalg.norm(dirs, axis=1)
    if not np.all(np.abs(norms - 1.0) <= _UNIT_TOL):
        raise ValueError("direction must contain unit vectors (norm 1)")
    along = np.einsum("ij,ij->i", pos - org, dirs)
    return along >= dist


def undefined_as_none(summary: dict[str, Any]) -> dict[str, Any]:
    """A copy of an episode summary with its undefined (NaN) values as ``None``.

    The environments hand summaries out in infos this way: ``None == None`` where
    ``nan != nan``, so that the infos of identically seeded runs compare equal (as
    PettingZoo's seed test requires), and they serialise as strict JSON.
    ``SwarmSim.summary()`` itself keeps NaN, for arithmetic.
    """
    return {k: None if isinstance(v, float) and math.isnan(v) else v
            for k, v in summary.items()}


def _new_keys(keys: NDArray[np.int64], previous: NDArray[np.int64]) -> NDArray[np.int64]:
    """The entries of sorted unique ``keys`` that are not in sorted unique ``previous``
    (``np.setdiff1d(keys, previous, assume_unique=True)``, by binary search)."""
    if keys.size == 0 or previous.size == 0:
        return keys
    at = np.searchsorted(previous, keys)
    np.minimum(at, previous.size - 1, out=at)
    return keys[previous[at] != keys]


def _sorted_pair_keys(pairs: NDArray[np.integer], n: int) -> NDArray[np.int64]:
    """Sorted unique keys ``i * n + k`` of robot pairs given as rows ``(i, k)`` with
    ``i < k`` (the world's contact pairs); rows in another order or repeated are
    normalised, so that any pair list gives the keys ``MetricsTracker`` counts."""
    if len(pairs) == 0:
        return np.empty(0, dtype=np.int64)
    keys = pairs[:, 0].astype(np.int64)
    keys *= n
    keys += pairs[:, 1]
    if (len(keys) > 1 and not (keys[1:] > keys[:-1]).all()) or (pairs[:, 0] >= pairs[:, 1]).any():
        lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
        hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
        keys = np.unique(lo * n + hi)
    return keys


# --------------------------------------------------------------------------- tracker
@dataclass(frozen=True)
class RobotEvents:
    """What one :meth:`MetricsTracker.update` found per robot (B n rows), for the reward
    terms built from the same definitions.

    Attributes
    ----------
    contacts_begun : (B n,) float, contacts that began this step involving the robot.
    slow : (B n,) bool, slower than ``slow_fraction * max_speed`` and not at its goal.
    arrived : (B n,) bool, at its goal for the first time this episode.
    at_goal : (B n,) bool, at its goal now.
    """

    contacts_begun: NDArray[np.float64]
    slow: NDArray[np.bool_]
    arrived: NDArray[np.bool_]
    at_goal: NDArray[np.bool_]


class MetricsTracker:
    """Accumulate congestion metrics over the episodes of one or more worlds.

    Call :meth:`reset` at the start of an episode (the constructor already does), then
    :meth:`update` once after every simulation step, and :meth:`summary` whenever the
    episode statistics are wanted (typically at termination or truncation).

    Parameters
    ----------
    group_of : array_like of int, shape (n,)
        Group index of every robot of one world, in ``[0, n_groups)``. Every group must
        have at least one robot.
    n_groups : int
        Number of groups per world (>= 1).
    dt : float
        Simulation time step (s), > 0. Converts iterations to seconds.
    max_speed : float
        Top speed of a robot (m/s), > 0. A robot slower than
        ``slow_fraction * max_speed`` while not at its goal counts as stalled.
    radius : float
        Robot radius (m), > 0. Kept as :attr:`radius` for consumers that normalise
        clearance by robot size; the metrics here report clearance in metres as given.
    slow_fraction : float, default 0.1
        Fraction of ``max_speed`` below which a robot counts as stalled, in ``[0, 1]``
        (the design's "below 10 % of top speed").
    contact_tolerance : float, optional
        Surface gap (m) below which a contact pair counts as touching for
        ``contacts_begun``; default ``0.01 radius``, the world's.
    segments : array_like, shape (S, 2, 2), optional
        The static scene's segments (arena walls and obstacle edges,
        ``StaticScene.segments``), for ``pinned``; without them no robot is ever pinned.
    pin_gap : float, optional
        Surface gap (m) to a segment within which a robot can be pinned against it;
        default ``radius + max_speed * dt``: the band in which ``control.wall_command``
        takes the push out of a command, and one step at top speed beyond it.
    pin_smoothing : float, default 0.5
        Time constant (s) of the exponential averages of the velocity and of the velocity
        asked for that ``pinned`` tests: a robot that jitters against a wall without
        getting anywhere, pushed in and bounced off in turn, is held and pushing, one
        that slides along it is not held.
    n_worlds : int or None
        None (default): one world; :meth:`update` returns floats and :meth:`summary` one
        dict. An integer B >= 1: B worlds of ``n`` robots each (robot ``w n + i`` is
        robot ``i`` of world ``w``), with an episode each; every per-robot argument
        then has B n rows, per-world ones (B,) entries, :meth:`update` returns (B,)
        arrays and :meth:`summary` a list of dicts (or one world's dict).

    Raises
    ------
    ValueError
        If an argument is out of range, naming it.

    Notes
    -----
    Contacts are counted between robots only (robot-wall and robot-obstacle contacts
    are not collisions between robots). A robot is *pinned* at an update (docs/design.md
    section 10.2) when its mean velocity (over ``pin_smoothing``) is below the slow
    speed and it is not at its goal, its body is within ``pin_gap`` of a segment, and
    the mean of the velocities its robot level asked for has a component of more than
    the slow speed into that segment. A pair counts as a *begun* contact at an update
    where it is in contact and was not at the previous update, mirroring pymunk's
    ``begin`` callback; a pair already touching at the first update therefore counts
    once, since nothing is in contact before the episode starts. Every reduction is per
    world (sums over a world's rows), so worlds never count each other.
    """

    def __init__(
        self,
        group_of: ArrayLike,
        n_groups: int,
        dt: float,
        max_speed: float,
        radius: float,
        slow_fraction: float = 0.1,
        n_worlds: int | None = None,
        contact_tolerance: float | None = None,
        segments: ArrayLike | None = None,
        pin_gap: float | None = None,
        pin_smoothing: float = 0.5,
    ) -> None:
        n_groups = validation.integer("n_groups", n_groups, low=1)
        groups = np.asarray(group_of)
        if groups.ndim != 1 or groups.shape[0] < 1:
            raise ValueError(f"group_of must have shape (N,) with N >= 1, got {groups.shape}")
        if not np.issubdtype(groups.dtype, np.integer):
            raise ValueError(f"group_of must be an integer array, got dtype {groups.dtype}")
        if groups.min() < 0 or groups.max() >= n_groups:
            raise ValueError(f"group_of values must lie in [0, {n_groups}), n_groups={n_groups}")
        counts = np.bincount(groups, minlength=n_groups)
        if np.any(counts == 0):
            empty = np.flatnonzero(counts == 0).tolist()
            raise ValueError(f"group_of leaves groups {empty} empty (n_groups={n_groups})")
        slow = validation.real("slow_fraction", slow_fraction, low=0.0, high=1.0)
        if n_worlds is not None:
            n_worlds = validation.integer("n_worlds", n_worlds, low=1)

        self.batched = n_worlds is not None
        self.n_worlds: int = 1 if n_worlds is None else int(n_worlds)
        self.n_groups: int = int(n_groups)
        #: Robots per world.
        self.n_robots: int = int(groups.shape[0])
        self.dt: float = validation.positive("dt", dt)
        self.max_speed: float = validation.positive("max_speed", max_speed)
        self.radius: float = validation.positive("radius", radius)
        self.slow_fraction: float = slow
        #: Surface gap below which two robots touch (m): the world's, ``0.01 radius``.
        self.contact_tolerance: float = (0.01 * self.radius if contact_tolerance is None
                                         else validation.positive("contact_tolerance",
                                                                  contact_tolerance))
        #: (S, 2, 2) segments a robot can be pinned against (none: never pinned).
        self.segments: NDArray[np.float64] = (
            np.empty((0, 2, 2)) if segments is None
            else validation.real_array("segments", segments, (None, 2, 2), row="segment"))
        #: Surface gap (m) within which a robot can be pinned against a segment.
        self.pin_gap: float = (self.radius + self.max_speed * self.dt if pin_gap is None
                               else validation.positive("pin_gap", pin_gap))
        #: Time constant (s) of the mean velocity ``pinned`` tests.
        self.pin_smoothing: float = validation.positive("pin_smoothing", pin_smoothing)
        self._pin_rate = min(1.0, self.dt / self.pin_smoothing)
        b, n, g = self.n_worlds, self.n_robots, self.n_groups
        #: (n,) group of each robot of one world.
        self.group_of: NDArray[np.int64] = groups.astype(np.int64)
        # global group per robot row (world w's groups are w g ... w g + g - 1)
        self._group_rows = (np.arange(b)[:, None] * g + self.group_of).ravel()
        self._group_sizes: NDArray[np.int64] = np.tile(counts.astype(np.int64), b)
        self._rows = b * n
        self._slow_speed = self.slow_fraction * self.max_speed
        self._all = np.ones(b, dtype=bool)
        self._init_state()

    def _init_state(self) -> None:
        b, rows = self.n_worlds, self._rows
        self._prev_vel: NDArray[np.float64] = np.zeros((rows, 2))
        self._steps = np.zeros(b, dtype=np.int64)
        # Iteration of the first pass / first arrival per robot; 0 means "not yet", which
        # is unambiguous because iterations start at 1.
        self._pass_iter = np.zeros(rows, dtype=np.int64)
        self._arrive_iter = np.zeros(rows, dtype=np.int64)
        # The same latches as flags and counts, so that a step tests them in one pass
        self._passed_ever = np.zeros(rows, dtype=bool)
        self._arrived_ever = np.zeros(rows, dtype=bool)
        self._n_passed = np.zeros(b, dtype=np.int64)
        self._n_arrived = np.zeros(b, dtype=np.int64)
        self._paper_time = np.zeros(b, dtype=np.int64)  # first all-passed iteration; 0 never
        self._makespan = np.zeros(b, dtype=np.int64)  # first all-arrived iteration; 0 never
        self._prev_keys = np.empty(0, dtype=np.int64)  # sorted pair keys i * (B n) + k
        self._last_at_goal = np.zeros(rows, dtype=bool)
        self._collisions = np.zeros(b, dtype=np.int64)
        self._intergroup = np.zeros(b, dtype=np.int64)
        self._touches = np.zeros(b, dtype=np.int64)  # touching pairs begun
        self._prev_touch = np.empty(0, dtype=np.int64)
        self._min_clearance = np.full(b, math.inf)
        self._cohesion_sum = np.zeros(b)
        self._overlap_integral = np.zeros(b)
        self._stall_count = np.zeros(b, dtype=np.int64)
        self._blocked_count = np.zeros(b, dtype=np.int64)
        self._accel_sum = np.zeros(b)
        # steps each robot has been outside its own ellipse without a break, and the
        # longest such stretch of each world's episode
        self._outside_run = np.zeros(rows, dtype=np.int64)
        self._outside_longest = np.zeros(b, dtype=np.int64)
        # the same for being pinned against a wall, and the pinned robot-steps
        self._pinned_run = np.zeros(rows, dtype=np.int64)
        self._pinned_longest = np.zeros(b, dtype=np.int64)
        self._pinned_count = np.zeros(b, dtype=np.int64)
        # robots outside their own ellipse and inside another group's
        self._captured_run = np.zeros(rows, dtype=np.int64)
        self._captured_longest = np.zeros(b, dtype=np.int64)
        self._captured_count = np.zeros(b, dtype=np.int64)
        # exponential averages over pin_smoothing of the velocities and of the velocities
        # asked for, for ``pinned``
        self._mean_vel: NDArray[np.float64] = np.zeros((rows, 2))
        self._mean_cmd: NDArray[np.float64] = np.zeros((rows, 2))
        self.events: RobotEvents | None = None

    # ------------------------------------------------------------------ episode state

    def reset(self, velocities: ArrayLike | None = None,
              worlds: ArrayLike | None = None) -> None:
        """Start a new episode (of every world, or of the worlds named).

        Parameters
        ----------
        velocities : array_like, shape (B n, 2) (or (k n, 2) with ``worlds``), optional
            Robot velocities at the start of the episode (m/s); the first update's
            ``mean_accel`` is measured against them. Default zeros (robots start at rest).
        worlds : array_like of int (k,) or of bool (B,), optional
            Only these worlds start a new episode; the others keep theirs untouched.

        Raises
        ------
        ValueError
            If ``velocities`` has the wrong shape or is not finite, or ``worlds`` names no
            world of the tracker.
        """
        mask = self._world_mask(worlds)
        k = int(np.count_nonzero(mask))
        vel = None
        if velocities is not None:
            vel = _float_array("velocities", velocities, (k * self.n_robots, 2)).copy()
        if k == self.n_worlds:
            self._init_state()
            if vel is not None:
                self._prev_vel = vel
                self._mean_vel = vel.copy()
            return
        rows = np.repeat(mask, self.n_robots)
        self._prev_vel[rows] = 0.0 if vel is None else vel
        self._mean_vel[rows] = 0.0 if vel is None else vel
        self._mean_cmd[rows] = 0.0
        for name in ("_pass_iter", "_arrive_iter", "_passed_ever", "_arrived_ever",
                     "_last_at_goal", "_outside_run", "_pinned_run", "_captured_run"):
            getattr(self, name)[rows] = 0
        for name in ("_steps", "_n_passed", "_n_arrived", "_paper_time", "_makespan",
                     "_collisions", "_intergroup", "_touches", "_cohesion_sum",
                     "_overlap_integral", "_stall_count", "_blocked_count", "_accel_sum",
                     "_outside_longest", "_pinned_longest", "_pinned_count",
                     "_captured_longest", "_captured_count"):
            getattr(self, name)[mask] = 0
        self._min_clearance[mask] = math.inf
        keys = self._prev_keys
        if keys.size:
            self._prev_keys = keys[~mask[keys // self._rows // self.n_robots]]
        keys = self._prev_touch
        if keys.size:
            self._prev_touch = keys[~mask[keys // self._rows // self.n_robots]]

    def _world_mask(self, worlds: ArrayLike | None) -> NDArray[np.bool_]:
        if worlds is None:
            return self._all
        arr = np.asarray(worlds)
        if arr.dtype == np.bool_:
            if arr.shape != (self.n_worlds,):
                raise ValueError(f"worlds as a mask must have shape ({self.n_worlds},), got "
                                 f"{arr.shape}")
            return arr
        if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
            raise ValueError(f"worlds must be world indices or a boolean mask, got {worlds!r}")
        if arr.size and (arr.min() < 0 or arr.max() >= self.n_worlds):
            raise ValueError(f"worlds must lie in [0, {self.n_worlds}), got {arr.tolist()}")
        mask = np.zeros(self.n_worlds, dtype=bool)
        mask[arr] = True
        return mask

    @property
    def steps(self) -> int | NDArray[np.int64]:
        """Number of updates since the last reset (per world when batched)."""
        return self._steps.copy() if self.batched else int(self._steps[0])

    @property
    def pass_iteration(self) -> NDArray[np.int64]:
        """Iteration at which each robot first passed its checkpoint, 0 if never (copy)."""
        return self._pass_iter.copy()

    @property
    def arrival_iteration(self) -> NDArray[np.int64]:
        """Iteration at which each robot first reached its goal, 0 if never (copy)."""
        return self._arrive_iter.copy()

    @property
    def all_passed(self) -> NDArray[np.bool_]:
        """(B,) whether every robot of the world has passed its checkpoint."""
        return self._n_passed == self.n_robots

    # ------------------------------------------------------------------ per step

    def _pair_keys(self, contact_pairs: ArrayLike) -> NDArray[np.int64]:
        """Validate robot-robot contact pairs and return their sorted unique keys."""
        n = self._rows
        pairs = np.asarray(contact_pairs)
        if pairs.size == 0:
            # An empty list arrives as a float array of shape (0,); accept any empty input.
            return np.empty(0, dtype=np.int64)
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise ValueError(f"contact_pairs must have shape (M, 2), got {pairs.shape}")
        if not np.issubdtype(pairs.dtype, np.integer):
            raise ValueError(f"contact_pairs must be an integer array, got dtype {pairs.dtype}")
        if pairs.min() < 0 or pairs.max() >= n:
            raise ValueError(f"contact_pairs indices must lie in [0, {n})")
        lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
        hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
        if np.any(lo == hi):
            raise ValueError("contact_pairs must not pair a robot with itself")
        if np.any(lo // self.n_robots != hi // self.n_robots):
            raise ValueError("contact_pairs must not pair robots of two worlds")
        # Order within a pair is normalised and duplicates (several contact points of one
        # pair) merged, so each touching pair is one key.
        return np.unique(lo * n + hi)

    def _per_world(self, name: str, value: ArrayLike, **bounds: object) -> NDArray[np.float64]:
        """A per-world argument as a (B,) float64 array: a number (one world, checked by
        ``validation.real`` with ``bounds``) or a (B,) array of numbers in ``bounds``."""
        if not self.batched:
            return np.array([validation.real(name, value, **bounds)])
        arr = np.asarray(value)
        if arr.shape != (self.n_worlds,) or arr.dtype.kind not in "iuf":
            raise ValueError(f"{name} must be a (B,) = ({self.n_worlds},) array of numbers, "
                             f"got {arr.dtype} array of shape {arr.shape}")
        for w, v in enumerate(arr.tolist()):
            validation.real(f"{name}[{w}]", v, **bounds)
        return arr.astype(np.float64)

    def update(
        self,
        *,
        velocities: ArrayLike,
        passed: ArrayLike,
        at_goal: ArrayLike,
        inside_own: ArrayLike,
        contact_pairs: ArrayLike,
        stalled: ArrayLike,
        overlap_area: ArrayLike,
        clearance: ArrayLike,
        positions: ArrayLike | None = None,
        commanded: ArrayLike | None = None,
        inside_other: ArrayLike | None = None,
        check: bool = True,
    ) -> dict[str, float] | dict[str, NDArray[np.float64]]:
        """Record one simulation step of every world and return its metrics.

        All arguments are validated before any state changes, so a rejected call leaves
        the tracker as it was. Per-robot arguments have one row per robot of every world
        (B n); per-world ones are numbers (one world) or (B,) arrays.

        Parameters
        ----------
        velocities : array_like, shape (B n, 2)
            Robot velocities after the step (m/s).
        passed : array_like of bool, shape (B n,)
            Whether each robot is on or beyond its checkpoint line now (see
            :func:`checkpoint_passed`). Latched: once passed, a robot stays passed.
        at_goal : array_like of bool, shape (B n,)
            Whether each robot is at its goal now.
        inside_own : array_like of bool, shape (B n,)
            Whether each robot is inside its own group's ellipse.
        contact_pairs : array_like of int, shape (M, 2)
            Robot index pairs in contact now, both robots of one world. Order within a
            pair and duplicate rows do not matter; an empty list or ``(0, 2)`` array
            means no contacts.
        stalled : array_like of bool, shape (B n,)
            The world's stall flag: robots held in place this step by the ``stall``
            contact rule (all False under ``slide``). Reported as ``blocked_fraction``.
        overlap_area : float or (B,)
            Sum of the pairwise ellipse intersection areas this step (m^2), >= 0.
        clearance : float or (B,)
            Minimum gap between robot surfaces this step (m); negative for penetration,
            ``inf`` when there is no pair to measure.
        positions : array_like, shape (B n, 2), optional
            Robot positions after the step (m). Given, the contact pairs whose surface
            gap is below ``contact_tolerance`` are the touching ones that
            ``contacts_begun`` counts (under ``stall`` the world's pairs also hold
            blocked moves); without them every contact pair counts as touching.
        commanded : array_like, shape (B n, 2), optional
            The velocity (m/s) each robot's robot level asked for this step, before the
            walls' share of F_r (the robot model's velocity command from it): with
            ``positions`` and the tracker's ``segments``, its mean over
            ``pin_smoothing`` says whether a held robot is pushed into a wall
            (``pinned_fraction``). Without it no robot is pinned.
        inside_other : array_like of bool, shape (B n,), optional
            Whether each robot is inside the ellipse of another group of its world; with
            ``inside_own`` False it is *captured* (``captured_fraction``). Without it
            no robot is captured.
        check : bool
            Validate the arguments (default). ``False`` is for callers that build them
            themselves (the simulation): boolean and float64 arrays of the shapes above,
            per-world values as (B,) arrays, and the contact pairs as the world reports
            them (rows ``i < k``, sorted, unique); nothing of them is kept.

        Returns
        -------
        dict of str to float (one world) or to (B,) float arrays
            Keys :data:`STEP_KEYS`:

            - ``passed_fraction``: fraction of robots that have passed their checkpoint
              at least once (latched, so it reaches 1 exactly at ``paper_time``).
            - ``at_goal_fraction``: fraction of robots at their goal now.
            - ``cohesion``: fraction of robots inside their own ellipse.
            - ``contacts_begun``: pairs in contact now that were not at the previous
              update.
            - ``intergroup_contacts_begun``: those between robots of different groups.
            - ``contacts``: pairs in contact now.
            - ``min_clearance``: ``clearance`` as given (m).
            - ``overlap_area``: ``overlap_area`` as given (m^2).
            - ``stall_fraction``: fraction of robots slower than
              ``slow_fraction * max_speed`` and not at their goal.
            - ``blocked_fraction``: fraction of robots with the ``stalled`` flag.
            - ``mean_accel``: mean over robots of ``|v_k - v_{k-1}| / dt`` (m/s^2); the
              first update compares with the velocities given to :meth:`reset`.
            - ``arrivals``: robots at their goal for the first time this episode.
            - ``out_of_group_fraction``: fraction of robots outside their own ellipse
              (``1 - cohesion``).
            - ``pinned_fraction``: fraction of robots pinned against a wall (held in
              place, not at the goal, within ``pin_gap`` of a segment and asking to move
              into it faster than the slow speed; see :meth:`pinned`).
            - ``captured_fraction``: fraction of robots outside their own ellipse and
              inside another group's.

            The per-robot findings are kept as :attr:`events` (:class:`RobotEvents`).

        Raises
        ------
        ValueError
            If an argument has the wrong shape, dtype or value, naming it.
        """
        if check:
            rows = self._rows
            if positions is not None:
                positions = _float_array("positions", positions, (rows, 2))
            if commanded is not None:
                commanded = _float_array("commanded", commanded, (rows, 2))
            if inside_other is not None:
                inside_other = validation.bool_array("inside_other", inside_other, (rows,))
            velocities = _float_array("velocities", velocities, (rows, 2))
            passed = validation.bool_array("passed", passed, (rows,))
            at_goal = validation.bool_array("at_goal", at_goal, (rows,))
            inside_own = validation.bool_array("inside_own", inside_own, (rows,))
            stalled = validation.bool_array("stalled", stalled, (rows,))
            keys = self._pair_keys(contact_pairs)
            overlap_area = self._per_world("overlap_area", overlap_area, low=0.0)
            # +inf: no pair to measure
            clearance = self._per_world("clearance", clearance, low=-math.inf,
                                        low_open=True, finite=False)
        else:
            keys = _sorted_pair_keys(np.asarray(contact_pairs), self._rows)
        return self._record(velocities, passed, at_goal, inside_own, keys, stalled,
                            overlap_area, clearance, positions, commanded, inside_other)

    def _record(self, vel: NDArray[np.float64], passed_now: NDArray[np.bool_],
                goal_now: NDArray[np.bool_], inside: NDArray[np.bool_],
                keys: NDArray[np.int64], blocked: NDArray[np.bool_],
                area: NDArray[np.float64], gap: NDArray[np.float64],
                positions: NDArray[np.float64] | None = None,
                commanded: NDArray[np.float64] | None = None,
                inside_other: NDArray[np.bool_] | None = None,
                ) -> dict[str, float] | dict[str, NDArray[np.float64]]:
        b, n, rows = self.n_worlds, self.n_robots, self._rows
        # np.linalg.norm(., axis=1) as x * x + y * y (the same sums), squares taken on
        # the (B n, 2) rows at once
        sq = vel * vel
        speed = np.add(sq[:, 0], sq[:, 1])
        np.sqrt(speed, out=speed)
        np.subtract(vel, self._prev_vel, out=sq)
        sq *= sq
        dv = np.add(sq[:, 0], sq[:, 1])
        np.sqrt(dv, out=dv)
        accel = (np.add.reduce(dv, keepdims=True) if b == 1
                 else np.add.reduce(dv.reshape(b, n), axis=1)) / n / self.dt
        if not np.isfinite(accel).all() and not np.isfinite(vel).all():
            raise ValueError("velocities must be finite (no NaN or infinity)")

        # ---- all inputs valid: mutate state from here on
        self._steps += 1
        k = self._steps

        # every per-robot flag of the step in one array, counted per world in one call:
        # newly passed, newly arrived ("now and not before" is a > b on booleans), at the
        # goal, slow and not at the goal, blocked, inside the own ellipse
        flags = np.empty((6, rows), dtype=bool)
        newly, new_arrivals, at_goal, slow = flags[0], flags[1], flags[2], flags[3]
        np.greater(passed_now, self._passed_ever, out=newly)
        np.greater(goal_now, self._arrived_ever, out=new_arrivals)
        at_goal[...] = goal_now
        np.less(speed, self._slow_speed, out=slow)
        np.greater(slow, goal_now, out=slow)
        flags[4] = blocked
        flags[5] = inside
        if b == 1:
            counts = np.count_nonzero(flags, axis=1)[:, None]
        else:
            counts = np.count_nonzero(flags.reshape(6, b, n), axis=2)
        n_new, n_arrivals, n_at_goal, n_slow, n_blocked, n_inside = counts

        # latched passes and arrivals
        if n_new.any():
            at = newly.nonzero()[0]
            self._pass_iter[at] = k[at // n]
            self._passed_ever[at] = True
            self._n_passed += n_new
            done = (self._n_passed == n) & (self._paper_time == 0)
            self._paper_time[done] = k[done]
        if n_arrivals.any():
            at = new_arrivals.nonzero()[0]
            self._arrive_iter[at] = k[at // n]
            self._arrived_ever[at] = True
            self._n_arrived += n_arrivals
            done = (self._n_arrived == n) & (self._makespan == 0)
            self._makespan[done] = k[done]
        self._last_at_goal = at_goal

        begun = _new_keys(keys, self._prev_keys)
        per_robot = np.zeros(rows)
        if begun.size:
            first, second = np.divmod(begun, rows)
            world = first // n
            n_begun = np.bincount(world, minlength=b)
            inter = self._group_rows[first] != self._group_rows[second]
            n_inter = np.bincount(world, weights=inter, minlength=b).astype(np.int64)
            per_robot += np.bincount(first, minlength=rows)
            per_robot += np.bincount(second, minlength=rows)
        else:
            n_begun = n_inter = np.zeros(b, dtype=np.int64)
        self._prev_keys = keys
        self._collisions += n_begun
        self._intergroup += n_inter
        touch = self._touching(keys, positions)
        touch_begun = _new_keys(touch, self._prev_touch)
        if touch_begun.size:
            self._touches += np.bincount(touch_begun // rows // n, minlength=b)
        self._prev_touch = touch
        if not keys.size:
            n_contacts = np.zeros(b, dtype=np.int64)
        elif b == 1:
            n_contacts = np.array([keys.size])
        else:
            n_contacts = np.bincount(keys // rows // n, minlength=b)

        self._stall_count += n_slow
        self._blocked_count += n_blocked
        self.events = RobotEvents(per_robot, slow, new_arrivals, at_goal)

        self._prev_vel = vel.copy()
        self._accel_sum += accel

        cohesion = n_inside / n
        self._cohesion_sum += cohesion
        self._count_runs(~inside, self._outside_run, self._outside_longest)
        n_pinned = self._record_pinned(vel, goal_now, positions, commanded)
        # captured: inside another group's ellipse and not in the own
        captured = (np.zeros(rows, dtype=bool) if inside_other is None
                    else inside_other > inside)
        n_captured = self._count_runs(captured, self._captured_run, self._captured_longest,
                                      self._captured_count)
        self._overlap_integral += area * self.dt
        np.minimum(self._min_clearance, gap, out=self._min_clearance)

        values = {
            "passed_fraction": self._n_passed / n,
            "at_goal_fraction": n_at_goal / n,
            "cohesion": cohesion,
            "contacts_begun": n_begun.astype(float),
            "intergroup_contacts_begun": n_inter.astype(float),
            "contacts": n_contacts.astype(float),
            "min_clearance": np.array(gap, dtype=float),
            "overlap_area": np.array(area, dtype=float),
            "stall_fraction": n_slow / n,
            "blocked_fraction": n_blocked / n,
            "mean_accel": accel,
            "arrivals": n_arrivals.astype(float),
            "out_of_group_fraction": (n - n_inside) / n,
            "pinned_fraction": n_pinned / n,
            "captured_fraction": n_captured / n,
        }
        if self.batched:
            return values
        return {key: float(v[0]) for key, v in values.items()}

    def _record_pinned(self, vel: NDArray[np.float64], goal_now: NDArray[np.bool_],
                       positions: NDArray[np.float64] | None,
                       commanded: NDArray[np.float64] | None) -> NDArray[np.int64]:
        """Advance the averages of ``pinned``, count the pinned robot-steps and runs;
        returns the (B,) robots pinned now."""
        mean = self._mean_vel
        mean += (vel - mean) * self._pin_rate
        sq = mean * mean
        held = np.add(sq[:, 0], sq[:, 1]) < self._slow_speed * self._slow_speed
        np.greater(held, goal_now, out=held)  # and not at the goal
        if commanded is not None:
            asked = self._mean_cmd
            asked += (commanded - asked) * self._pin_rate
            commanded = asked
        pinned = self.pinned(held, positions, commanded)
        return self._count_runs(pinned, self._pinned_run, self._pinned_longest,
                                self._pinned_count)

    def _count_runs(self, flag: NDArray[np.bool_], run: NDArray[np.int64],
                    longest: NDArray[np.int64], count: NDArray[np.int64] | None = None
                    ) -> NDArray[np.int64]:
        """Extend, in place, each robot's run of ``flag`` by this step (a robot without
        the flag starts again at 0), raise each world's ``longest`` run and, given
        ``count``, add the robots flagged to it and return them per world (B,); without
        ``count``, ``longest`` is returned."""
        b, n = self.n_worlds, self.n_robots
        if count is not None and not flag.any():
            # the usual step for the rare flags: nothing flagged, every run ends
            run[:] = 0
            return np.zeros(b, dtype=np.int64)
        run += 1
        run *= flag
        np.maximum(longest, run.max(keepdims=True) if b == 1
                   else run.reshape(b, n).max(axis=1), out=longest)
        if count is None:
            return longest
        flagged = (np.count_nonzero(flag, keepdims=True) if b == 1
                   else np.count_nonzero(flag.reshape(b, n), axis=1))
        count += flagged
        return flagged

    def pinned(self, held: NDArray[np.bool_], positions: NDArray[np.float64] | None,
               commanded: NDArray[np.float64] | None) -> NDArray[np.bool_]:
        """(B n,) which robots are pinned against a wall (docs/design.md section 10.2).

        A robot is pinned when it is ``held`` (what :meth:`update` passes: its mean
        velocity over :attr:`pin_smoothing` below the slow speed, and not at its goal;
        ``commanded`` is then the mean of the velocities asked for),
        the gap between its body and some segment ``k`` of :attr:`segments` is below
        :attr:`pin_gap`, ``|c_i - p_ik| - r < pin_gap`` (``p_ik`` the segment's nearest
        point to the body centre ``c_i``), and its ``commanded`` velocity points into that
        segment faster than the slow speed,
        ``-commanded_i . (c_i - p_ik) / |c_i - p_ik| > slow_speed``: it asks to move into
        the wall and the wall (or the walls' share of F_r) holds it. Only the held robots
        are tested, against every segment at once.
        """
        out = np.zeros(self._rows, dtype=bool)
        if positions is None or commanded is None or not len(self.segments):
            return out
        rows = np.flatnonzero(held)
        if not rows.size:
            return out
        # (rows, S) distances and vectors from each segment's nearest point to the centre
        dist, away = point_segment_distance(positions[rows], self.segments)
        # the speed into segment k, -cmd . away / dist, compared without dividing
        into = -(commanded[rows, 0:1] * away[..., 0] + commanded[rows, 1:2] * away[..., 1])
        near = dist < self.radius + self.pin_gap
        near &= into > self._slow_speed * dist
        out[rows] = near.any(axis=1)
        return out

    def _touching(self, keys: NDArray[np.int64], positions: NDArray[np.float64] | None
                  ) -> NDArray[np.int64]:
        """The keys of the pairs whose surface gap is below the contact tolerance (every
        key without positions)."""
        if positions is None or not keys.size:
            return keys
        i, k = np.divmod(keys, self._rows)
        d = positions[i] - positions[k]
        gap = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) - 2.0 * self.radius
        return keys[gap < self.contact_tolerance]

    # ------------------------------------------------------------------ per episode

    def summary(self, world: int | None = None
                ) -> dict[str, float | int | bool | list[int]] | list[dict]:
        """Episode metrics so far: one dict (one world, or world ``world`` of a batch) or,
        batched without ``world``, one dict per world.

        Well defined before any update (``steps`` 0): times are 0 and censored, counts 0,
        ``success_rate`` 0, ``min_clearance`` inf, and averages over steps (``cohesion``,
        ``stall_fraction``, ``blocked_fraction``, ``smoothness``,
        ``collisions_per_robot_minute``) NaN because there is nothing to average.

        Returns
        -------
        dict
            Keys :data:`SUMMARY_KEYS`, with Python scalars (JSON-serialisable):

            - ``steps`` (int): updates since reset.
            - ``paper_time`` (int): the paper's time measure, the first iteration at
              which every robot had passed its checkpoint (passing is latched); if not
              reached, ``steps`` and ``censored`` is True.
            - ``censored`` (bool), ``n_not_passed`` (int): robots that never passed.
            - ``paper_time_per_group`` (list of int), ``n_not_passed_per_group``
              (list of int): the same per group, censored per group at ``steps``.
            - ``makespan`` (int): first iteration at which every robot had reached its
              goal at least once; ``steps`` if not reached, with ``makespan_censored``.
            - ``makespan_censored`` (bool), ``n_arrived`` (int): robots that ever arrived.
            - ``mean_arrival_time`` (float): mean first-arrival iteration over robots
              that arrived; NaN if none did.
            - ``sum_of_costs`` (int): the sum over robots of the first-arrival iteration,
              a robot that never arrived counted at ``steps`` (then a lower bound, with
              ``makespan_censored``).
            - ``success_rate`` (float): fraction of robots at their goal at the last
              update.
            - ``throughput`` (float): arrivals per second, ``(k - 1) / max(t_last -
              t_first, dt)`` over the k first arrivals at times ``iteration * dt``
              (Marcolino et al.). The ``dt`` floor makes simultaneous arrivals finite
              (``(k - 1) / dt``: all arrived within one step). NaN if ``k < 2``.
              It rewards arriving together rather than early.
            - ``throughput_makespan`` (float): arrivals per second over the makespan,
              ``n_arrived / (makespan * dt)`` (over ``steps`` if censored); NaN before
              any update.
            - ``collisions`` (int): contact pairs begun, the world's contact pairs: under
              ``slide`` pairs that start touching (``contacts_begun``); under ``stall``
              pairs that start touching or in which one robot's move is blocked by the
              other (not comparable across contact models); ``intergroup_collisions``
              (int): those between groups.
            - ``contacts_begun`` (int): pairs that start touching (surface gap below
              ``contact_tolerance``), under both contact models.
            - ``blocked_moves`` (int): robot-steps whose move the ``stall`` rule
              blocked (0 under ``slide``).
            - ``collisions_per_robot_minute`` (float): ``collisions / (N * steps * dt /
              60)``.
            - ``min_clearance`` (float): minimum ``clearance`` over the episode (m).
            - ``cohesion`` (float): mean over steps of the step cohesion.
            - ``overlap_integral`` (float): sum of ``overlap_area * dt`` (m^2 s).
            - ``stall_fraction`` (float): slow-and-not-at-goal robot-steps over
              ``N * steps``; ``blocked_fraction`` (float): stall-flag robot-steps over
              ``N * steps``.
            - ``smoothness`` (float): mean over steps of ``mean_accel`` (m/s^2).
            - ``out_of_group_fraction`` (float): mean over steps of the step's
              ``out_of_group_fraction`` (``1 - cohesion``).
            - ``out_of_group_longest`` (int): the most consecutive updates any robot
              spent outside its own ellipse (0 if none ever was).
            - ``pinned_fraction`` (float): pinned robot-steps (:meth:`pinned`) over
              ``N * steps``.
            - ``pinned_longest`` (int): the most consecutive updates any robot spent
              pinned (0 if none ever was).
            - ``captured_fraction`` (float): robot-steps outside the own ellipse and
              inside another group's, over ``N * steps``; ``captured_longest`` (int):
              the most consecutive updates any robot spent so.
        """
        if world is not None:
            if isinstance(world, (bool, np.bool_)) or not isinstance(world, (int, np.integer)) \
                    or not 0 <= world < self.n_worlds:
                raise ValueError(f"world must be an index in [0, {self.n_worlds}), got "
                                 f"{world!r}")
            return self._summary(int(world))
        if not self.batched:
            return self._summary(0)
        return [self._summary(w) for w in range(self.n_worlds)]

    def _summary(self, w: int) -> dict[str, float | int | bool | list[int]]:
        n, g = self.n_robots, self.n_groups
        rows = slice(w * n, (w + 1) * n)
        steps = int(self._steps[w])
        nan = math.nan
        pass_iter = self._pass_iter[rows]

        passed = pass_iter > 0
        n_not_passed = int(n - np.count_nonzero(passed))
        censored = bool(self._paper_time[w] == 0)
        paper_time = steps if censored else int(self._paper_time[w])

        # Per group: the latest first-pass iteration; a group with a robot still to pass
        # is censored at the current step count.
        group_last = np.zeros(g, dtype=np.int64)
        np.maximum.at(group_last, self.group_of, pass_iter)
        group_passed = np.bincount(self.group_of, weights=passed, minlength=g)
        group_not_passed = self._group_sizes[:g] - group_passed.astype(np.int64)
        group_time = np.where(group_not_passed > 0, steps, group_last)

        arrive_iter = self._arrive_iter[rows]
        arrived = arrive_iter > 0
        n_arrived = int(np.count_nonzero(arrived))
        makespan_censored = bool(self._makespan[w] == 0)
        makespan = steps if makespan_censored else int(self._makespan[w])
        arrival_iters = arrive_iter[arrived]
        mean_arrival = float(arrival_iters.mean()) if n_arrived else nan
        sum_of_costs = int(arrival_iters.sum()) + (n - n_arrived) * steps
        if n_arrived >= 2:
            span = float(arrival_iters.max() - arrival_iters.min()) * self.dt
            throughput = (n_arrived - 1) / max(span, self.dt)
        else:
            throughput = nan

        robot_steps = n * steps
        minutes = steps * self.dt / 60.0
        collisions = int(self._collisions[w])
        return {
            "steps": steps,
            "paper_time": int(paper_time),
            "censored": censored,
            "n_not_passed": n_not_passed,
            "paper_time_per_group": [int(t) for t in group_time],
            "n_not_passed_per_group": [int(c) for c in group_not_passed],
            "makespan": int(makespan),
            "makespan_censored": makespan_censored,
            "n_arrived": n_arrived,
            "mean_arrival_time": mean_arrival,
            "sum_of_costs": sum_of_costs,
            "success_rate": float(np.count_nonzero(self._last_at_goal[rows])) / n,
            "throughput": float(throughput),
            "throughput_makespan": n_arrived / (makespan * self.dt) if steps else nan,
            "collisions": collisions,
            "intergroup_collisions": int(self._intergroup[w]),
            "contacts_begun": int(self._touches[w]),
            "blocked_moves": int(self._blocked_count[w]),
            "collisions_per_robot_minute": (collisions / (n * minutes)) if steps else nan,
            "min_clearance": float(self._min_clearance[w]),
            "cohesion": float(self._cohesion_sum[w]) / steps if steps else nan,
            "overlap_integral": float(self._overlap_integral[w]),
            "stall_fraction": int(self._stall_count[w]) / robot_steps if steps else nan,
            "blocked_fraction": int(self._blocked_count[w]) / robot_steps if steps else nan,
            "smoothness": float(self._accel_sum[w]) / steps if steps else nan,
            "out_of_group_fraction": (1.0 - float(self._cohesion_sum[w]) / steps) if steps
            else nan,
            "out_of_group_longest": int(self._outside_longest[w]),
            "pinned_fraction": int(self._pinned_count[w]) / robot_steps if steps else nan,
            "pinned_longest": int(self._pinned_longest[w]),
            "captured_fraction": (int(self._captured_count[w]) / robot_steps if steps
                                  else nan),
            "captured_longest": int(self._captured_longest[w]),
        }
