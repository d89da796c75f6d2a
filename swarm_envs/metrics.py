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
module depends on numpy alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_envs import validation

__all__ = [
    "STEP_KEYS",
    "SUMMARY_KEYS",
    "MetricsTracker",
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
    "success_rate",
    "throughput",
    "collisions",
    "intergroup_collisions",
    "collisions_per_robot_minute",
    "min_clearance",
    "cohesion",
    "overlap_integral",
    "stall_fraction",
    "blocked_fraction",
    "smoothness",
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


class MetricsTracker:
    """Accumulate congestion metrics over one episode.

    Call :meth:`reset` at the start of an episode (the constructor already does), then
    :meth:`update` once after every simulation step, and :meth:`summary` whenever the
    episode statistics are wanted (typically at termination or truncation).

    Parameters
    ----------
    group_of : array_like of int, shape (N,)
        Group index of every robot, in ``[0, n_groups)``. Every group must have at least
        one robot.
    n_groups : int
        Number of groups (>= 1).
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

    Raises
    ------
    ValueError
        If an argument is out of range, naming it.

    Notes
    -----
    Contacts are counted between robots only (robot-wall and robot-obstacle contacts
    are not collisions between robots). A pair counts as a *begun* contact at an update
    where it is in contact and was not at the previous update, mirroring pymunk's
    ``begin`` callback; a pair already touching at the first update therefore counts
    once, since nothing is in contact before the episode starts.
    """

    def __init__(
        self,
        group_of: ArrayLike,
        n_groups: int,
        dt: float,
        max_speed: float,
        radius: float,
        slow_fraction: float = 0.1,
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

        self.group_of: NDArray[np.int64] = groups.astype(np.int64)
        self.n_groups: int = int(n_groups)
        self.n_robots: int = int(groups.shape[0])
        self.dt: float = validation.positive("dt", dt)
        self.max_speed: float = validation.positive("max_speed", max_speed)
        self.radius: float = validation.positive("radius", radius)
        self.slow_fraction: float = slow
        self._group_sizes: NDArray[np.int64] = counts.astype(np.int64)
        self.reset()

    # ------------------------------------------------------------------ episode state

    def reset(self, velocities: ArrayLike | None = None) -> None:
        """Start a new episode.

        Parameters
        ----------
        velocities : array_like, shape (N, 2), optional
            Robot velocities at the start of the episode (m/s); the first update's
            ``mean_accel`` is measured against them. Default zeros (robots start at rest).

        Raises
        ------
        ValueError
            If ``velocities`` has the wrong shape or is not finite.
        """
        n = self.n_robots
        if velocities is None:
            prev_vel = np.zeros((n, 2))
        else:
            prev_vel = _float_array("velocities", velocities, (n, 2)).copy()
        self._prev_vel: NDArray[np.float64] = prev_vel
        self._steps = 0
        # Iteration of the first pass / first arrival per robot; 0 means "not yet", which
        # is unambiguous because iterations start at 1.
        self._pass_iter = np.zeros(n, dtype=np.int64)
        self._arrive_iter = np.zeros(n, dtype=np.int64)
        # The same latches as flags and counts, so that a step tests them in one pass
        self._passed_ever = np.zeros(n, dtype=bool)
        self._arrived_ever = np.zeros(n, dtype=bool)
        self._n_passed = 0
        self._n_arrived = 0
        self._paper_time = 0  # first iteration at which every robot had passed; 0 = never
        self._makespan = 0  # first iteration at which every robot had arrived; 0 = never
        self._prev_keys = np.empty(0, dtype=np.int64)  # sorted pair keys i * N + k
        # What the last update found, for callers that derive more from the same step
        # (the env's per-robot contact and stall terms): the keys before it, the keys of
        # the contacts it saw begin, its slow flags and the velocities they came from.
        self._keys_before = self._prev_keys
        self._last_begun = self._prev_keys
        self._last_slow: NDArray[np.bool_] | None = None
        self._last_vel: NDArray[np.float64] | None = None
        self._last_at_goal = np.zeros(n, dtype=bool)
        self._collisions = 0
        self._intergroup = 0
        self._min_clearance = math.inf
        self._cohesion_sum = 0.0
        self._overlap_integral = 0.0
        self._stall_count = 0
        self._blocked_count = 0
        self._accel_sum = 0.0

    @property
    def steps(self) -> int:
        """Number of updates since the last reset."""
        return self._steps

    @property
    def pass_iteration(self) -> NDArray[np.int64]:
        """Iteration at which each robot first passed its checkpoint, 0 if never (copy)."""
        return self._pass_iter.copy()

    @property
    def arrival_iteration(self) -> NDArray[np.int64]:
        """Iteration at which each robot first reached its goal, 0 if never (copy)."""
        return self._arrive_iter.copy()

    # ------------------------------------------------------------------ per step

    def _pair_keys(self, contact_pairs: ArrayLike) -> NDArray[np.int64]:
        """Validate robot-robot contact pairs and return their sorted unique keys."""
        n = self.n_robots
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
        # Order within a pair is normalised and duplicates (several contact points of one
        # pair) merged, so each touching pair is one key.
        return np.unique(lo * n + hi)

    def update(
        self,
        *,
        positions: ArrayLike,
        velocities: ArrayLike,
        passed: ArrayLike,
        at_goal: ArrayLike,
        inside_own: ArrayLike,
        contact_pairs: ArrayLike,
        stalled: ArrayLike,
        overlap_area: float,
        clearance: float,
    ) -> dict[str, float]:
        """Record one simulation step and return its metrics.

        All arguments are validated before any state changes, so a rejected call leaves
        the tracker as it was.

        Parameters
        ----------
        positions : array_like, shape (N, 2)
            Robot positions after the step (m). Validated; kept for API symmetry.
        velocities : array_like, shape (N, 2)
            Robot velocities after the step (m/s).
        passed : array_like of bool, shape (N,)
            Whether each robot is on or beyond its checkpoint line now (see
            :func:`checkpoint_passed`). Latched: once passed, a robot stays passed.
        at_goal : array_like of bool, shape (N,)
            Whether each robot is at its goal now.
        inside_own : array_like of bool, shape (N,)
            Whether each robot is inside its own group's ellipse.
        contact_pairs : array_like of int, shape (M, 2)
            Robot index pairs in contact now. Order within a pair and duplicate rows do
            not matter; an empty list or ``(0, 2)`` array means no contacts.
        stalled : array_like of bool, shape (N,)
            The world's stall flag: robots held in place this step by the ``stall``
            contact rule (all False under ``slide``). Reported as ``blocked_fraction``.
        overlap_area : float
            Sum of the pairwise ellipse intersection areas this step (m^2), >= 0.
        clearance : float
            Minimum gap between robot surfaces this step (m); negative for penetration,
            ``inf`` when there is no pair to measure.

        Returns
        -------
        dict of str to float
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

        Raises
        ------
        ValueError
            If an argument has the wrong shape, dtype or value, naming it.
        """
        n = self.n_robots
        _float_array("positions", positions, (n, 2))
        vel = _float_array("velocities", velocities, (n, 2))
        passed_now = validation.bool_array("passed", passed, (n,))
        goal_now = validation.bool_array("at_goal", at_goal, (n,))
        inside = validation.bool_array("inside_own", inside_own, (n,))
        blocked = validation.bool_array("stalled", stalled, (n,))
        keys = self._pair_keys(contact_pairs)
        area = validation.real("overlap_area", overlap_area, low=0.0)
        # +inf: no pair to measure
        gap = validation.real("clearance", clearance, low=-math.inf, low_open=True,
                              finite=False)
        return self._record(vel, passed_now, goal_now, int(np.count_nonzero(inside)), keys,
                            blocked, area, gap)

    def _record(self, vel: NDArray[np.float64], passed_now: NDArray[np.bool_] | None,
                goal_now: NDArray[np.bool_], n_inside: int, keys: NDArray[np.int64],
                blocked: NDArray[np.bool_], area: float, gap: float) -> dict[str, float]:
        """The body of :meth:`update` on inputs already known to be valid: ``keys`` are
        the sorted unique contact keys ``i * N + k`` (``i < k``), ``n_inside`` the number
        of robots inside their own ellipse; ``passed_now`` may be None once every robot
        has passed (the latches are all set then). ``SwarmSim`` calls it directly with the
        arrays it built itself; nothing here keeps a reference to an argument except
        ``keys`` (kept as the previous keys) and ``vel`` (as :attr:`_last_vel`, an
        identity tag for :attr:`_last_slow`)."""
        n = self.n_robots
        # np.linalg.norm(., axis=1) as x * x + y * y (the same sums), squares taken on
        # the (N, 2) rows at once
        sq = vel * vel
        speed = np.add(sq[:, 0], sq[:, 1])
        np.sqrt(speed, out=speed)
        np.subtract(vel, self._prev_vel, out=sq)
        sq *= sq
        dv = np.add(sq[:, 0], sq[:, 1])
        accel = float(np.add.reduce(np.sqrt(dv, out=dv))) / n / self.dt
        if not math.isfinite(accel) and not np.isfinite(vel).all():
            raise ValueError("velocities must be finite (no NaN or infinity)")

        # ---- all inputs valid: mutate state from here on
        self._steps += 1
        k = self._steps

        # latched passes and arrivals: "now and not before" is a > b on booleans
        if self._n_passed < n:
            newly = np.greater(passed_now, self._passed_ever)
            n_new = int(np.count_nonzero(newly))
            if n_new:
                self._pass_iter[newly] = k
                self._passed_ever |= newly
                self._n_passed += n_new
                if self._n_passed == n and self._paper_time == 0:
                    self._paper_time = k
        new_arrivals = np.greater(goal_now, self._arrived_ever)
        n_arrivals = int(np.count_nonzero(new_arrivals))
        if n_arrivals:
            self._arrive_iter[new_arrivals] = k
            self._arrived_ever |= new_arrivals
            self._n_arrived += n_arrivals
            if self._n_arrived == n and self._makespan == 0:
                self._makespan = k
        self._last_at_goal = goal_now.copy()

        begun = _new_keys(keys, self._prev_keys)
        n_begun = int(begun.size)
        if n_begun:
            n_inter = int(np.count_nonzero(self.group_of[begun // n]
                                           != self.group_of[begun % n]))
        else:
            n_inter = 0
        self._keys_before = self._prev_keys
        self._last_begun = begun
        self._prev_keys = keys
        self._collisions += n_begun
        self._intergroup += n_inter

        slow = np.less(speed, self.slow_fraction * self.max_speed)
        np.greater(slow, goal_now, out=slow)  # slow and not at the goal
        n_slow = int(np.count_nonzero(slow))
        n_blocked = int(np.count_nonzero(blocked))
        self._last_slow = slow
        self._last_vel = vel
        self._stall_count += n_slow
        self._blocked_count += n_blocked

        self._prev_vel = vel.copy()
        self._accel_sum += accel

        cohesion = n_inside / n
        self._cohesion_sum += cohesion
        self._overlap_integral += area * self.dt
        self._min_clearance = min(self._min_clearance, gap)

        return {
            "passed_fraction": self._n_passed / n,
            "at_goal_fraction": float(np.count_nonzero(goal_now)) / n,
            "cohesion": cohesion,
            "contacts_begun": float(n_begun),
            "intergroup_contacts_begun": float(n_inter),
            "contacts": float(keys.size),
            "min_clearance": gap,
            "overlap_area": area,
            "stall_fraction": n_slow / n,
            "blocked_fraction": n_blocked / n,
            "mean_accel": accel,
            "arrivals": float(n_arrivals),
        }

    # ------------------------------------------------------------------ per episode

    def summary(self) -> dict[str, float | int | bool | list[int]]:
        """Episode metrics so far.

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
            - ``success_rate`` (float): fraction of robots at their goal at the last
              update.
            - ``throughput`` (float): arrivals per second, ``(k - 1) / max(t_last -
              t_first, dt)`` over the k first arrivals at times ``iteration * dt``
              (Marcolino et al.). The ``dt`` floor makes simultaneous arrivals finite
              (``(k - 1) / dt``: all arrived within one step). NaN if ``k < 2``.
            - ``collisions`` (int): robot-robot contacts begun; ``intergroup_collisions``
              (int): those between groups.
            - ``collisions_per_robot_minute`` (float): ``collisions / (N * steps * dt /
              60)``.
            - ``min_clearance`` (float): minimum ``clearance`` over the episode (m).
            - ``cohesion`` (float): mean over steps of the step cohesion.
            - ``overlap_integral`` (float): sum of ``overlap_area * dt`` (m^2 s).
            - ``stall_fraction`` (float): slow-and-not-at-goal robot-steps over
              ``N * steps``; ``blocked_fraction`` (float): stall-flag robot-steps over
              ``N * steps``.
            - ``smoothness`` (float): mean over steps of ``mean_accel`` (m/s^2).
        """
        n = self.n_robots
        steps = self._steps
        nan = math.nan

        passed = self._pass_iter > 0
        n_not_passed = int(n - np.count_nonzero(passed))
        censored = self._paper_time == 0
        paper_time = steps if censored else self._paper_time

        # Per group: the latest first-pass iteration; a group with a robot still to pass
        # is censored at the current step count.
        group_last = np.zeros(self.n_groups, dtype=np.int64)
        np.maximum.at(group_last, self.group_of, self._pass_iter)
        group_passed = np.bincount(self.group_of, weights=passed, minlength=self.n_groups)
        group_not_passed = self._group_sizes - group_passed.astype(np.int64)
        group_time = np.where(group_not_passed > 0, steps, group_last)

        arrived = self._arrive_iter > 0
        n_arrived = int(np.count_nonzero(arrived))
        makespan_censored = self._makespan == 0
        makespan = steps if makespan_censored else self._makespan
        arrival_iters = self._arrive_iter[arrived]
        mean_arrival = float(arrival_iters.mean()) if n_arrived else nan
        if n_arrived >= 2:
            span = float(arrival_iters.max() - arrival_iters.min()) * self.dt
            throughput = (n_arrived - 1) / max(span, self.dt)
        else:
            throughput = nan

        robot_steps = n * steps
        minutes = steps * self.dt / 60.0
        return {
            "steps": steps,
            "paper_time": int(paper_time),
            "censored": bool(censored),
            "n_not_passed": n_not_passed,
            "paper_time_per_group": [int(t) for t in group_time],
            "n_not_passed_per_group": [int(c) for c in group_not_passed],
            "makespan": int(makespan),
            "makespan_censored": bool(makespan_censored),
            "n_arrived": n_arrived,
            "mean_arrival_time": mean_arrival,
            "success_rate": float(np.count_nonzero(self._last_at_goal)) / n,
            "throughput": float(throughput),
            "collisions": self._collisions,
            "intergroup_collisions": self._intergroup,
            "collisions_per_robot_minute": (self._collisions / (n * minutes)) if steps else nan,
            "min_clearance": float(self._min_clearance),
            "cohesion": self._cohesion_sum / steps if steps else nan,
            "overlap_integral": float(self._overlap_integral),
            "stall_fraction": self._stall_count / robot_steps if steps else nan,
            "blocked_fraction": self._blocked_count / robot_steps if steps else nan,
            "smoothness": self._accel_sum / steps if steps else nan,
        }
