"""The array-native simulation: world, groups, scripted levels and metrics.

``SwarmSim`` steps a pymunk world of robots and the groups' abstractions (ellipses). Each
level takes its actions from outside or from its scripted controller:

- group level: ``"avoidance"`` (the paper's eq. (5)-(7)) or ``"straight"`` (eq. (7)
  without the deviation term); an external group acceleration replaces it;
- robot level: ``"hierarchical"`` (eq. (4): the robots follow their group's ellipse),
  ``"flat"`` (the paper's comparison: own goals and local repulsion only) or any other
  controller of ``controllers.ROBOT_CONTROLLERS``; an external robot command
  (acceleration, or velocity for the kinematic model) replaces it.

The controllers and their gains are resolved once into ``settings``
(``controllers.ControlSettings``), which the envs and the scripted policies read.

There are no PettingZoo types here; every quantity is a numpy array indexed by robot or
by group, and a step has no Python loop over robots or worlds.

Worlds
------
``SwarmSim(..., n_worlds=B)`` holds B independent copies of one scenario configuration,
each with its own seed and episode, stepped by one call: robot ``w n + i`` is robot ``i``
of world ``w`` (``n = n_robots``), group ``w g + j`` its group ``j`` (``g = n_groups``),
so every per-robot array has ``B n`` rows and every per-group array ``B g``. The worlds
share one pymunk space, their arenas tiled apart (``World``); every interaction stays
inside a world: contacts and neighbours, eq. (4)'s grouping term, eq. (5)-(7) between
groups, ellipse overlaps, and every metric. With the default ``n_worlds=None`` the sim is
one world with the single-world API (numbers where a batch has (B,) arrays, one summary
dict); ``n_worlds=1`` is the same world with the batched API.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_envs import control, controllers, geometry, navigation, validation
from swarm_envs.controllers import GROUP_CONTROLLERS, ROBOT_CONTROLLERS
from swarm_envs.metrics import MetricsTracker, RobotEvents
from swarm_envs.roadmap import Roadmap
from swarm_envs.robots import make_robot_model
from swarm_envs.scenarios import (
    ABSTRACTION_MARGIN_RADII,
    Scenario,
    make_scenario,
    place_robots,
    start_sites,
)
from swarm_envs.world import World, WorldStep

__all__ = ["BYTES_PER_ROBOT", "GROUP_CONTROLLERS", "ROBOT_CONTROLLERS", "SimStep", "SwarmSim",
           "available_memory", "check_size", "run_episode"]

#: The memory a robot of a sim takes (bytes), for ``check_size``'s estimate: measured
#: 4.2 to 5.0 KB per robot (peak RSS over construction, reset and 3 steps of ``scale``
#: with 2,000 to 20,000 robots, and of 10 worlds of 2,000); the estimate rounds up.
BYTES_PER_ROBOT = 5_000


def available_memory() -> int | None:
    """The memory available to a new allocation (bytes): ``MemAvailable`` of
    /proc/meminfo, else the physical memory; None where neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def check_size(n_robots: int, n_worlds: int = 1) -> None:
    """Refuse, before anything is allocated, a sim whose ``n_robots * n_worlds`` robots
    would need more memory (``BYTES_PER_ROBOT`` each) than ``available_memory()``: a
    ValueError naming both numbers, the estimate and the memory available."""
    total = n_robots * n_worlds
    need = total * BYTES_PER_ROBOT
    have = available_memory()
    if have is not None and need > have:
        raise ValueError(
            f"n_robots * n_worlds = {n_robots:,} * {n_worlds:,} = {total:,} robots would "
            f"need about {need / 2**30:.1f} GiB ({BYTES_PER_ROBOT:,} bytes a robot), more "
            f"than the {have / 2**30:.1f} GiB available; use fewer robots or worlds")


@dataclass(frozen=True)
class SimStep:
    """What one step returns.

    Attributes
    ----------
    world_metrics : the step's metrics (``metrics.STEP_KEYS``), a (B,) array each.
    world_terminated, world_truncated : (B,) bool, whether each world's episode ended by
        termination (every robot at its goal) or at ``max_cycles``.
    events : what the metrics found per robot (contacts begun, slow, first arrivals, at
        goal), for the reward terms (``metrics.RobotEvents``, B n rows).
    world_step : the world's record of the step (contacts, stalls).
    pair_areas : the intersection area of each pair of groups (``SwarmSim.group_pairs``).
    batched : whether the sim has a world axis; a single-world sim's ``metrics``,
        ``terminated`` and ``truncated`` are numbers and bools.
    """

    world_metrics: dict[str, np.ndarray]
    world_terminated: np.ndarray
    world_truncated: np.ndarray
    events: RobotEvents
    world_step: WorldStep
    pair_areas: np.ndarray
    group_pairs: tuple[np.ndarray, np.ndarray]
    n_group_rows: int
    batched: bool

    @functools.cached_property
    def metrics(self) -> dict:
        """The step's metrics: floats for a single-world sim, (B,) arrays with a world
        axis."""
        if self.batched:
            return self.world_metrics
        return {k: float(v[0]) for k, v in self.world_metrics.items()}

    @property
    def terminated(self) -> bool | np.ndarray:
        return self.world_terminated if self.batched else bool(self.world_terminated[0])

    @property
    def truncated(self) -> bool | np.ndarray:
        return self.world_truncated if self.batched else bool(self.world_truncated[0])

    @functools.cached_property
    def group_overlap(self) -> np.ndarray:
        """(B g,) each group's summed intersection area with the other groups of its world
        after the step (m^2)."""
        i, j = self.group_pairs
        m = self.n_group_rows
        if not len(i):
            return np.zeros(m)
        return (np.bincount(i, weights=self.pair_areas, minlength=m)
                + np.bincount(j, weights=self.pair_areas, minlength=m))


def check_seed(seed: object) -> int:
    """``seed`` as an int: a ValueError naming it unless it is a non-negative integer
    (Python's or numpy's; a bool is not a seed)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def action_array(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as a new float64 array of ``shape``: a ValueError for another shape or a
    non-finite entry (naming ``name`` and the row), a TypeError for anything but real
    numbers (bool included)."""
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if arr.dtype.kind not in "fiu":  # np.floating or np.integer (bool is neither)
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise ValueError(f"{name} has a non-finite value at row {bad}")
    return arr


def world_mask(worlds: object, n_worlds: int) -> np.ndarray:
    """(B,) bool mask of ``worlds``: None (every world), a sequence of distinct world
    indices, or a (B,) bool mask; a ValueError naming ``worlds`` for anything else."""
    if worlds is None:
        return np.ones(n_worlds, dtype=bool)
    arr = np.asarray(worlds)
    if arr.dtype == np.bool_:
        if arr.shape != (n_worlds,):
            raise ValueError(f"worlds as a mask must have shape ({n_worlds},), got "
                             f"{arr.shape}")
        return arr.copy()
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise ValueError(f"worlds must be world indices or a boolean mask, got {worlds!r}")
    bad = (arr < 0) | (arr >= n_worlds)
    if bad.any():
        raise ValueError(f"worlds: index {int(arr[bad][0])} is not a world "
                         f"(n_worlds={n_worlds})")
    if len(np.unique(arr)) != len(arr):
        raise ValueError(f"worlds must not repeat a world, got {arr.tolist()}")
    mask = np.zeros(n_worlds, dtype=bool)
    mask[arr] = True
    return mask


def world_seeds(seed: object, worlds: np.ndarray) -> list[int | None]:
    """One seed per world of ``worlds`` (indices): None (fresh entropy each), an integer
    ``s`` (world ``w`` gets ``s + w``) or a sequence of one seed per world."""
    if seed is None:
        return [None] * len(worlds)
    if isinstance(seed, Sequence) or isinstance(seed, np.ndarray):
        seeds = [check_seed(s) for s in seed]
        if len(seeds) != len(worlds):
            raise ValueError(f"seed: {len(seeds)} seeds for {len(worlds)} world(s)")
        return seeds
    base = check_seed(seed)
    return [base + int(w) for w in worlds]


def _support(ellipses: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Support function of each ellipse (G, 5) along unit directions (G, 2): how far its
    border reaches from its centre in that direction."""
    c, s = np.cos(ellipses[:, 2]), np.sin(ellipses[:, 2])
    along = directions[:, 0] * c + directions[:, 1] * s
    across = -directions[:, 0] * s + directions[:, 1] * c
    return np.hypot(ellipses[:, 3] * along, ellipses[:, 4] * across)


def _fill_ellipse_columns(table: np.ndarray, ellipses: np.ndarray) -> None:
    """Write the (6, G) columns ``x, y, cos theta, sin theta, s, t`` of the ellipses
    (G, 5) into ``table``: the trig once per ellipse, gathered per robot afterwards
    (column arrays keep the elementwise work of ``_inside_columns`` on contiguous
    memory)."""
    table[0:2] = ellipses[:, 0:2].T
    np.cos(ellipses[:, 2], out=table[2])
    np.sin(ellipses[:, 2], out=table[3])
    table[4:6] = ellipses[:, 3:5].T


def _inside_columns(points: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(N,) whether each point (N, 2) lies strictly inside its ellipse, given as the
    (6, N) columns of ``_fill_ellipse_columns`` gathered per point:
    ``geometry.radial_distance(points, ellipses) < 0``.

    ``phi = r (1 - 1/rho) < 0`` exactly when ``rho < 1`` (and at the centre, where
    ``phi = -min(s, t)``), so the test is ``(x/s)^2 + (y/t)^2 < 1`` in the local frame
    ``(x, y) = R(theta)^T (q - mu)``: no square roots or ``hypot`` (ten times dearer
    than a product here); only a point within rounding of the border can differ."""
    cx, cy, c, s, a, b = cols
    x, y = geometry.local_from_columns(points[:, 0], points[:, 1], cx, cy, c, s)
    x /= a
    y /= b
    x *= x
    y *= y
    x += y
    return x < 1.0


class SwarmSim:
    """A swarm of robots in groups, with the paper's two control levels, in one or more
    independent worlds.

    Parameters
    ----------
    scenario : a ``Scenario`` or a registered scenario name.
    n_worlds : None (one world, single-world API) or B >= 1 worlds (see the module
        docstring).
    robot_controller : scripted robot level, a name of ``ROBOT_CONTROLLERS``
        (``"hierarchical"``, ``"flat"``).
    group_controller : scripted group level, ``"avoidance"`` or ``"straight"``.
    hierarchical, group, flat : gain overrides (dataclasses of ``control`` or dicts of
        their fields) on top of the scenario's defaults.
    gains : gain overrides by controller name (those of further registered robot
        controllers; the three keywords above take precedence).
    **scenario_kwargs : keyword arguments of the named scenario.

    Attributes
    ----------
    n_robots, n_groups : robots and groups per world.
    n_worlds : B (1 for a single-world sim).
    group_of : (B n,) the global group (``w g + j``) of each robot.
    positions, velocities, headings : the robots' state (B n rows, each world's frame).
    ellipses, group_velocities, group_goals, goal_regions : per group (B g rows).
    free_ellipses : (B g, 5) the groups' ellipses as the group level made them, before the
        confinement squashed them at the arena's walls and flattened them against the
        obstacles (``ellipses`` differ only where it confines a group).
    robot_goals : (B n, 2) the flat baseline's goals (start offsets carried to the goal).
    settings : the resolved controllers and gains (``controllers.ControlSettings``).
    """

    def __init__(
        self,
        scenario: Scenario | str = "headon",
        *,
        n_worlds: int | None = None,
        robot_controller: str = "hierarchical",
        group_controller: str = "avoidance",
        hierarchical: control.HierarchicalGains | dict | None = None,
        group: control.GroupGains | dict | None = None,
        flat: control.FlatGains | dict | None = None,
        gains: dict | None = None,
        **scenario_kwargs: object,
    ) -> None:
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, **scenario_kwargs)
        elif not isinstance(scenario, Scenario):
            raise TypeError(f"scenario must be a scenario name or a Scenario, got "
                            f"{type(scenario).__name__} {scenario!r}")
        elif scenario_kwargs:
            raise ValueError("scenario keyword arguments need a scenario name, "
                             f"got a Scenario and {sorted(scenario_kwargs)}")
        if n_worlds is not None and (isinstance(n_worlds, (bool, np.bool_)) or not isinstance(
                n_worlds, (int, np.integer)) or n_worlds < 1):
            raise ValueError(f"n_worlds must be None or an integer >= 1, got {n_worlds!r}")
        check_size(scenario.n_robots, 1 if n_worlds is None else int(n_worlds))
        self.model = make_robot_model(scenario.robot_model, **scenario.model_params)
        overrides = dict(gains or {})
        for key, value in (("hierarchical", hierarchical), ("group", group), ("flat", flat)):
            if value is not None:
                overrides[key] = value
        self.settings = controllers.resolve_settings(
            scenario, robot_controller, group_controller, overrides,
            damping=self.model.input_kind == "acceleration")
        self.scenario = scenario
        self.batched = n_worlds is not None
        self.n_worlds = 1 if n_worlds is None else int(n_worlds)
        self.robot_controller = robot_controller
        self.group_controller = group_controller
        #: whether the last step's robot commands came from outside (``step``'s
        #: ``robot_actions``), not from ``robot_controller`` (the renderer's header says so)
        self.robots_external = False
        self.hierarchical_gains = self.settings.robot_gains["hierarchical"]
        self.group_gains = self.settings.group
        self.flat_gains = self.settings.robot_gains["flat"]
        self.damping = self.settings.damping
        #: models without an offset point (holonomic, kinematic) steer the body centres:
        #: their control points and velocities are the world's arrays
        self.steers_centres = self.model.control_offset == 0.0
        b = self.n_worlds
        self.n_robots = n = scenario.n_robots
        self.n_groups = g = scenario.n_groups
        self.radius = scenario.robot_radius
        self.dt = scenario.dt
        self.group_max_speed = self.group_gains.speed_ratio * scenario.max_speed
        self.group_of = (np.arange(b)[:, None] * g + scenario.group_of).ravel()
        self.world_of_robot = np.repeat(np.arange(b), n)
        self.world_of_group = np.repeat(np.arange(b), g)
        # the group pairs that interact: those within each world
        i, j = np.triu_indices(g, k=1)
        offset = (np.arange(b) * g)[:, None]
        self.group_pairs = ((offset + i).ravel(), (offset + j).ravel())
        self.world = World(scenario.robot_radius, scenario.arena, scenario.obstacles,
                           contact=scenario.contact, dt=scenario.dt, n_worlds=b)
        self.tracker = MetricsTracker(scenario.group_of, g, scenario.dt, scenario.max_speed,
                                      scenario.robot_radius, n_worlds=b,
                                      segments=self.world.scene.segments)
        self._steps = np.zeros(b, dtype=np.int64)
        self._pairs_cache: tuple | None = None
        self._state = 0  # counts the states the sim has been in: the caches' key
        self._outside_cache: tuple[int, np.ndarray] | None = None
        self._inside_cols: np.ndarray | None = None
        # the start areas' lattice sites, per scenario (placement draws only the seeds')
        self._sites: tuple[Scenario, list] | None = None

    # ------------------------------------------------------------------ state
    @property
    def positions(self) -> np.ndarray:
        return self.world.positions

    @property
    def velocities(self) -> np.ndarray:
        return self.world.velocities

    @property
    def headings(self) -> np.ndarray:
        return self.world.headings

    @property
    def t(self) -> int | np.ndarray:
        """Steps since each world's reset: an int for a single-world sim, a (B,) array
        (a copy) with a world axis."""
        return self._steps.copy() if self.batched else int(self._steps[0])

    @property
    def steps(self) -> np.ndarray:
        """(B,) steps since each world's reset (read-only; a sim of one world too)."""
        out = self._steps.view()
        out.flags.writeable = False
        return out

    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The points the controllers steer and their velocities, (B n, 2) each: for the
        holonomic and kinematic models the world's own (read-only) arrays of the body
        centres, for the unicycle new arrays of its offset points."""
        w = self.world
        if self.steers_centres:
            return w.positions, w.velocities
        return (self.model.control_points(w.positions, w.headings),
                self.model.control_velocities(w.velocities, w.headings,
                                              w.angular_velocities))

    # ------------------------------------------------------------------ reset
    def reset(self, seed: object = None, worlds: object = None) -> None:
        """Place the robots, compute the groups' abstractions, clear the metrics.

        Parameters
        ----------
        seed : a non-negative integer, or None for fresh entropy. With a world axis:
            an integer ``s`` gives world ``w`` the seed ``s + w``, and a sequence gives
            one seed per reset world.
        worlds : with a world axis, the worlds to reset (indices or a (B,) bool mask;
            default all); every other world is left bit for bit as it was.

        A bad argument is a ValueError naming it, and the simulation is left as it was.
        """
        if not self.batched and worlds is not None:
            raise ValueError("worlds: a single-world sim resets its one world (use "
                             "n_worlds=... for a batch)")
        mask = world_mask(worlds, self.n_worlds)
        chosen = np.flatnonzero(mask)
        if not chosen.size:
            return
        if self.batched:
            seeds = world_seeds(seed, chosen)
        else:
            seeds = [None if seed is None else check_seed(seed)]
        sc = self.scenario
        if self._sites is None or self._sites[0] is not sc:
            self._sites = (sc, start_sites(sc))
        sites = self._sites[1]
        positions = np.concatenate([place_robots(sc, np.random.default_rng(s), sites)
                                    for s in seeds])
        travel = sc.goals - sc.starts
        headings = np.tile(np.arctan2(travel[:, 1], travel[:, 0])[sc.group_of], len(chosen))
        every = len(chosen) == self.n_worlds
        self.world.reset(positions, headings, worlds=None if every else chosen)

        n, g = self.n_robots, self.n_groups
        rows = np.repeat(mask, n)
        groups = np.repeat(mask, g)
        labels = np.repeat(np.arange(len(chosen)), n) * g + np.tile(sc.group_of, len(chosen))
        margin = ABSTRACTION_MARGIN_RADII * self.radius
        ellipses = geometry.abstraction_from_points(
            positions, labels, len(chosen) * g, margin=margin, circular=sc.circular_groups)
        followed = ellipses
        if self.group_gains.abstraction_points == "control" and not self.steers_centres:
            # the ellipses the controllers follow hold the points they steer; the goal
            # regions, checkpoints and slots below describe the bodies (design section 2)
            followed = geometry.abstraction_from_points(
                self.model.control_points(positions, headings), labels, len(chosen) * g,
                margin=margin, circular=sc.circular_groups)
        goals = np.tile(sc.goals, (len(chosen), 1))
        centres = ellipses[:, :2]
        # the flat baseline keeps the formation: start offsets carried to the group goal
        robot_goals = positions - centres[labels] + goals[labels]
        if sc.goal_radius is not None:
            regions = np.zeros((len(ellipses), 5))
            regions[:, :2] = goals
            regions[:, 3:] = sc.goal_radius
        else:
            regions = ellipses.copy()
            regions[:, :2] = goals
            regions[:, 3:] += self.radius
        direction = goals - centres
        length = np.linalg.norm(direction, axis=1)
        unit = direction / np.maximum(length, 1e-12)[:, None]
        # the line lies at checkpoint_fraction of the way, or before the goal region where
        # that reaches further back, so that no robot can arrive without passing it
        reach = _support(regions, -unit) + self.radius
        distance = np.minimum(sc.checkpoint_fraction * length, length - reach)
        fresh = {
            "_ellipses": (groups, followed), "free_ellipses": (groups, followed),
            "start_ellipses": (groups, followed),
            "group_velocities": (groups, np.zeros((len(ellipses), 2))),
            "group_goals": (groups, goals), "goal_regions": (groups, regions),
            "checkpoint_origin": (groups, centres), "checkpoint_direction": (groups, unit),
            "checkpoint_distance": (groups, distance), "robot_goals": (rows, robot_goals),
        }
        for name, (where, value) in fresh.items():
            if every:
                new = np.array(value)
            else:
                new = np.array(getattr(self, name))
                new[where] = value
            setattr(self, name, new)
        g_of = self.group_of
        self._checkpoint_origin = self.checkpoint_origin[g_of]
        self._checkpoint_direction = self.checkpoint_direction[g_of]
        self._checkpoint_distance = self.checkpoint_distance[g_of]
        self._inside_cols = None
        self.tracker.reset(worlds=mask)
        self._steps[mask] = 0
        self._state += 1
        self.last_world_step = None
        self.last_at_goal = self.at_goal()

    def reset_metrics(self) -> dict:
        """The step metrics (``metrics.STEP_KEYS``) of the state just after a reset, as
        the first step would report them for a state it found: nothing has begun,
        arrived, moved or been blocked yet, and robots at rest count as slow. Floats for
        a single-world sim, (B,) arrays with a world axis (meaningful for the worlds just
        reset)."""
        pos = self.world.positions
        b, n = self.n_worlds, self.n_robots
        own, at_goal = self._inside_own_and_goal(pos)
        rel = (pos - self._checkpoint_origin) * self._checkpoint_direction
        passed = rel[:, 0] + rel[:, 1] >= self._checkpoint_distance
        contacts = self.world.neighbor_pairs(2 * self.radius + self.world.contact_tolerance)

        def count(flags: np.ndarray) -> np.ndarray:
            return np.count_nonzero(flags.reshape(b, n), axis=1)

        n_at_goal = count(at_goal)
        zeros = np.zeros(b)
        values = {
            "passed_fraction": count(passed) / n,
            "at_goal_fraction": n_at_goal / n,
            "cohesion": count(own) / n,
            "contacts_begun": zeros,
            "intergroup_contacts_begun": zeros,
            "contacts": np.bincount(contacts[:, 0] // n, minlength=b).astype(float),
            "min_clearance": self._min_gaps(pos, self.neighbor_pairs(), contacts),
            "overlap_area": self._overlap()[0],
            "stall_fraction": (n - n_at_goal) / n,
            "blocked_fraction": zeros,
            "mean_accel": zeros,
            "arrivals": zeros,
            "out_of_group_fraction": (n - count(own)) / n,
            "pinned_fraction": zeros,
            "captured_fraction": count(self._captured(pos, own)) / n,
        }
        if self.batched:
            return values
        return {k: float(v[0]) for k, v in values.items()}

    @property
    def ellipses(self) -> np.ndarray:
        """(B g, 5) the groups' ellipses the robots follow, observe and are measured
        against: ``free_ellipses`` as the confinement squashes and flattens them
        (docs/design.md section 5.5). Setting it sets the groups' own ellipses
        (``free_ellipses``) too."""
        return self._ellipses

    @ellipses.setter
    def ellipses(self, value: np.ndarray) -> None:
        value = np.array(value, dtype=float)
        if value.shape != self._ellipses.shape:
            raise ValueError(f"ellipses must have shape {self._ellipses.shape}, got "
                             f"{value.shape}")
        self._ellipses = self.free_ellipses = value
        self._outside_cache = None

    # ------------------------------------------------------------------- step
    def scripted_group_actions(self, controller: str | None = None,
                               gains: control.GroupGains | None = None, *,
                               external: bool = False) -> np.ndarray:
        """(B g, 2) group accelerations of a scripted group level (eq. (7)); by default
        the sim's own ``group_controller`` and gains. ``external``: the accelerations
        will be handed back as group actions (the groups track), which decides whether
        the level navigates (``GroupGains.navigate``, ``navigation.steering_goals``,
        docs/design.md section 5.8)."""
        controller = validation.choice("controller", controller or self.group_controller,
                                       tuple(GROUP_CONTROLLERS))
        gains = GROUP_CONTROLLERS[controller].gains(gains or self.group_gains)
        goals = self.group_goals
        if self.world.scene.polygons and control.navigates(gains, external):
            goals = navigation.steering_goals(
                self.ellipses, goals, np.tile(self._needed_areas, self.n_worlds),
                self.roadmap, self.world.scene, self.radius, self.n_groups)
        return control.group_control(self.ellipses, self.group_velocities, goals,
                                     gains, self.group_pairs, self.world.scene, self.radius)

    @functools.cached_property
    def _needed_areas(self) -> np.ndarray:
        sc = self.scenario
        return navigation.needed_area(sc.group_sizes, sc.spacing, sc.robot_radius)

    @functools.cached_property
    def roadmap(self) -> Roadmap:
        """The visibility graph of the scene's obstacles the scripted group level follows
        where it navigates (``Roadmap.for_groups``)."""
        return Roadmap.for_groups(self.world.scene, self.radius)

    def _default_delta(self) -> float:
        return self.settings.gains.repulsion.delta

    @property
    def sensing_range(self) -> float:
        """``delta + 2 r`` of the sim's robot controller: the centre-to-centre range of
        its local repulsion (the paper's N_i), the range of ``neighbor_pairs()``."""
        return self._default_delta() + 2.0 * self.radius

    def neighbor_pairs(self, delta: float | None = None) -> np.ndarray:
        """Robot pairs (of one world) whose control points' surface gap is within the
        local repulsion's sensing range ``delta`` (default: that of the sim's robot
        controller): the spatial index. Control points ahead of the body (the unicycle's
        offset point) can be up to twice the offset closer than the bodies, so the body
        search is widened by that much and filtered on the control points.

        Returns a read-only (M, 2) array, rows ``(i, k)``, ``i < k``, sorted; the search
        runs once per state and range (the step's controller and the observations after
        it share it)."""
        if delta is None:
            delta = self._default_delta()
        cache = self._pairs_cache
        if cache is not None and cache[0] == delta and cache[1] == self._state:
            return cache[2]
        w = self.world
        reach = delta + 2.0 * self.radius
        offset = float(self.model.control_offset)
        pairs = w.neighbor_pairs(reach + 2.0 * offset)
        if offset > 0.0 and len(pairs):
            points = self.model.control_points(w.positions, w.headings)
            d = points[pairs[:, 0]] - points[pairs[:, 1]]
            pairs = pairs[np.hypot(d[:, 0], d[:, 1]) < reach]
        if pairs.base is not None:
            pairs = pairs.copy()
        pairs.flags.writeable = False
        self._pairs_cache = (delta, self._state, pairs)
        return pairs

    def nearest_robots(self, k: int, max_distance: float) -> np.ndarray:
        """(B n, k) indices of each robot's k nearest other robots of its world by their
        control points, within ``max_distance`` (centre to centre), nearest first;
        ``B n`` where there are fewer."""
        points = None if self.steers_centres else self.control_points()[0]
        return self.world.nearest(k, max_distance, points)

    def scripted_robot_actions(
        self,
        pairs: np.ndarray | None = None,
        controller: str | None = None,
        gains: control.HierarchicalGains | control.FlatGains | None = None,
        walls: bool = True,
        external: bool = False,
    ) -> np.ndarray:
        """(B n, 2) robot commands of a scripted robot level (``ROBOT_CONTROLLERS``: eq.
        (4), the flat one, ...); by default the sim's own ``robot_controller`` and
        gains. ``walls=False`` leaves out the walls' share of F_r where the gains ask
        for it (``_wall_share`` adds it); ``external``: the group level is driven from
        outside this step (``HierarchicalGains.release`` ``"external"`` and ``"walls"``
        then release)."""
        name = validation.choice("controller", controller or self.robot_controller,
                                 tuple(ROBOT_CONTROLLERS))
        if gains is None:
            gains = self.settings.robot_gains[name]
        points, velocities = self.control_points()
        if pairs is None:
            pairs = self.neighbor_pairs(gains.repulsion.delta)
        near_wall = None
        if external and getattr(gains, "release", None) == "walls":
            near_wall = self._near_wall(points, control.RELEASE_WALL_RANGE * self.radius)
        scene = control.ArrayScene(points, velocities, pairs, self.radius, self.damping,
                                   self.robot_goals, self.group_of, self.ellipses,
                                   self.group_velocities, self.n_groups, external,
                                   near_wall)
        u = ROBOT_CONTROLLERS[name].command(scene, gains)
        return self._wall_share(u, gains) if walls else u

    def _near_wall(self, points: np.ndarray, reach: float) -> np.ndarray:
        """(N,) whether each point is within ``reach`` of a wall: the arena's box in
        four comparisons, the obstacles' edges (if any) by ``point_segment_distance``."""
        scene = self.world.scene
        xmin, ymin, xmax, ymax = scene.arena
        x, y = points[:, 0], points[:, 1]
        near = (x < xmin + reach) | (x > xmax - reach) | (y < ymin + reach) | (
            y > ymax - reach)
        if scene.polygons:
            # the arena's four walls are the scene's last segments
            gaps = geometry.point_segment_distance(points, scene.segments[:-4])[0]
            near |= gaps.min(axis=1) < reach
        return near

    def _wall_share(self, u: np.ndarray, gains: control.HierarchicalGains | control.FlatGains
                    ) -> np.ndarray:
        """``u`` with the walls' share of F_r (docs/design.md section 5.7) where ``gains``
        ask for it, else ``u`` itself."""
        if not gains.repulsion.walls:
            return u
        return control.wall_command(self.control_points()[0], u, self.world.scene,
                                    self.radius, gains.repulsion)

    def step(self, robot_actions: np.ndarray | None = None,
             group_actions: np.ndarray | None = None,
             shape_actions: np.ndarray | None = None, *, check: bool = True) -> SimStep:
        """Advance every world one step of ``dt``; either level may be driven from
        outside.

        Parameters
        ----------
        robot_actions : (B n, 2) robot commands (accelerations, velocities for the
            kinematic model), or None for the scripted robot level.
        group_actions : (B g, 2) group accelerations, or None for the scripted group level.
        shape_actions : (B g, 3) shape control in [-1, 1] (rotation, stretch of each
            semi-axis; ``control.shape_step``), applied before the groups move; or None.
        check : validate the actions (shape, dtype, finiteness) before anything changes
            (default). ``False`` is for callers that hand in float64 arrays of the right
            shapes they built and checked themselves (the envs); nothing of them is kept.
        """
        if not hasattr(self, "ellipses"):
            raise RuntimeError("SwarmSim.step called before reset()")
        b = self.n_worlds
        if check:
            if robot_actions is not None:
                robot_actions = action_array("robot_actions", robot_actions,
                                             (b * self.n_robots, 2))
            if group_actions is not None:
                group_actions = action_array("group_actions", group_actions,
                                             (b * self.n_groups, 2))
            if shape_actions is not None:
                shape_actions = action_array("shape_actions", shape_actions,
                                             (b * self.n_groups, 3))
        # both levels act on the same observed state, as an external policy does
        pairs = self.neighbor_pairs()
        u_groups = self.scripted_group_actions() if group_actions is None else group_actions
        if robot_actions is None:
            # what the robot level asks for before the walls' share: the metrics' test
            # of a robot pinned against a wall (docs/design.md section 10.2)
            u_asked = self.scripted_robot_actions(
                pairs, walls=False,
                external=group_actions is not None or shape_actions is not None)
            u_robots = self._wall_share(u_asked,
                                        self.settings.robot_gains[self.robot_controller])
        else:
            u_asked = u_robots = robot_actions
        self.robots_external = robot_actions is not None
        # the group level steers its own shapes; the arena only squashes what it shows
        ellipses = self.free_ellipses
        if shape_actions is not None:
            ellipses = control.shape_step(ellipses, self.start_ellipses, shape_actions,
                                          self.dt)
        free, self.group_velocities = control.integrate_groups(
            ellipses, self.group_velocities, u_groups, self._group_speed_caps(), self.dt,
            self.group_gains.max_accel)
        shown = free
        confine = self.group_gains.confine
        if confine == "always" or (confine == "external" and (
                group_actions is not None or shape_actions is not None)):
            # the groups track cannot leave the arena (docs/design.md section 5.5)
            shown, self.group_velocities = control.confine_groups(
                free, self.group_velocities, self.scenario.arena, self.radius,
                self.group_gains.confine_squash,
                self.world.scene if self.group_gains.confine_obstacles else None)
            free[:, :2] = shown[:, :2]
        self._ellipses, self.free_ellipses = shown, free
        w = self.world
        vel_cmd, omega_cmd = self.model.command(u_robots, w.velocities, w.headings,
                                                w.angular_velocities, self.dt, check=False)
        asked = vel_cmd if u_asked is u_robots else self.model.command(
            u_asked, w.velocities, w.headings, w.angular_velocities, self.dt, check=False)[0]
        result = w.step(vel_cmd, omega_cmd, check=False)
        self.last_world_step = result
        self._steps += 1
        self._state += 1
        metrics, pair_areas = self._measure(result, pairs, asked)
        terminated = metrics["at_goal_fraction"] >= 1.0
        truncated = ~terminated & (self._steps >= self.scenario.max_cycles)
        return SimStep(metrics, terminated, truncated, self.tracker.events, result,
                       pair_areas, self.group_pairs, b * self.n_groups, self.batched)

    def _group_speed_caps(self) -> float | np.ndarray:
        """The groups' speed caps for this step: ``group_max_speed``, scaled per group by
        the paper's border slowdown and by the catch-up while a robot is outside
        (``GroupGains.border_slowdown`` and ``catch_up``, when they are on)."""
        cap = self.group_max_speed
        if self.group_gains.border_slowdown > 0.0:
            cap = cap * self._border_speed_factor()
        if self.group_gains.catch_up < 1.0:
            # the last step measured this state: its robots outside their ellipses
            cached = self._outside_cache
            outside = (cached[1] if cached is not None and cached[0] == self._state
                       else ~self._inside_own_and_goal(self.world.positions)[0])
            cap = cap * control.catch_up_factor(outside, self.group_of, len(self.ellipses),
                                                self.group_gains.catch_up)
        return cap

    def _border_speed_factor(self) -> np.ndarray:
        """(B g,) factor of each group's speed cap for ``GroupGains.border_slowdown``
        (``control.border_speed_factor``), from the robots' control points now."""
        points = self.control_points()[0]
        phi = geometry.radial_distance(points, self.ellipses[self.group_of])
        return control.border_speed_factor(phi, self.group_of, len(self.ellipses),
                                           self.group_gains.border_slowdown * self.radius)

    # ---------------------------------------------------------------- metrics
    def _overlap(self) -> tuple[np.ndarray, np.ndarray]:
        """(B,) summed pairwise intersection area of each world's ellipses now, and the
        area of each pair of ``group_pairs`` (``overlap_area_batched`` itself skips pairs
        whose bounding circles are apart)."""
        e = self.ellipses
        b = self.n_worlds
        i, j = self.group_pairs
        if not len(i):
            return np.zeros(b), np.zeros(0)
        area = geometry.overlap_area_batched(e[i], e[j])
        if b == 1:
            return np.array([float(area.sum())]), area
        return np.add.reduce(area.reshape(b, len(i) // b), axis=1), area

    def _measure(self, result: WorldStep, pairs: np.ndarray, asked: np.ndarray
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The step's per-world metrics from the state after the step, the pre-step
        neighbour ``pairs`` and the velocities the robot level ``asked`` for, and the
        overlap area of each pair of groups."""
        w = self.world
        pos = w.positions
        inside, at_goal = self._inside_own_and_goal(pos)
        self._outside_cache = (self._state, ~inside)
        self.last_at_goal = at_goal
        contacts = result.contact_pairs
        # The pre-step neighbour pairs plus the pairs now in contact hold the closest pair
        # whenever its gap is below delta - 2 v_max dt or below the contact tolerance.
        clearance = self._min_gaps(pos, pairs, contacts)
        # checkpoint_passed: dot(position - origin, direction) >= distance
        rel = pos - self._checkpoint_origin
        rel *= self._checkpoint_direction
        passed = np.add(rel[:, 0], rel[:, 1]) >= self._checkpoint_distance
        area, pair_areas = self._overlap()
        metrics = self.tracker.update(
            velocities=w.velocities, passed=passed, at_goal=at_goal, inside_own=inside,
            contact_pairs=contacts, stalled=result.stalled, overlap_area=area,
            clearance=clearance, positions=pos, commanded=asked,
            inside_other=self._captured(pos, inside), check=False)
        return metrics, pair_areas

    def _captured(self, pos: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """(B n,) whether each robot is outside its own ellipse (``inside`` False) and
        inside another group's of its world: only the robots outside are tested, against
        the ellipse columns ``_inside_own_and_goal`` filled for the state."""
        out = np.zeros(len(pos), dtype=bool)
        rows = np.flatnonzero(~inside)
        if not rows.size or self.n_groups == 1:
            return out
        g = self.n_groups
        groups = (rows // self.n_robots * g)[:, None] + np.arange(g)
        cols = self._inside_cols.take(groups.ravel(), axis=1)
        hit = _inside_columns(np.repeat(pos[rows], g, axis=0), cols)
        out[rows] = hit.reshape(len(rows), g).any(axis=1)
        return out

    def _inside_own_and_goal(self, pos: np.ndarray) -> np.ndarray:
        """(2, B n): row 0 whether each robot is inside its own group's ellipse, row 1
        whether it is inside its goal region (``at_goal``): both tests in one pass over
        (6, 2 B g) columns of the ellipses and the goal regions (these fixed between
        resets, their trig done once), gathered by a (2, B n) index."""
        m = self.n_worlds * self.n_groups
        if self._inside_cols is None:
            self._inside_cols = np.empty((6, 2 * m))
            _fill_ellipse_columns(self._inside_cols[:, m:], self.goal_regions)
            self._inside_index = np.stack([self.group_of, self.group_of + m])
        table = self._inside_cols
        _fill_ellipse_columns(table[:, :m], self.ellipses)
        return _inside_columns(pos, table.take(self._inside_index, axis=1))

    def _min_gaps(self, pos: np.ndarray, *pair_lists: np.ndarray) -> np.ndarray:
        """(B,) smallest surface gap (centre distance - 2 r) of each world over the rows of
        ``pair_lists``, ``inf`` where there are none: the squared distances from 1-D
        gathers of x and y (much cheaper than gathering rows), one square root at the
        end."""
        b = self.n_worlds
        out = np.full(b, math.inf)
        lists = [p for p in pair_lists if len(p)]
        if not lists:
            return out
        pairs = lists[0] if len(lists) == 1 else np.concatenate(lists)
        d2 = geometry.squared_pair_distances(pos, pairs[:, 0], pairs[:, 1])
        # sqrt and - 2 r are monotone: the same as min over norm(...) - 2 r
        if b == 1:
            out[0] = float(d2.min())
        else:
            np.minimum.at(out, pairs[:, 0] // self.n_robots, d2)
        return np.sqrt(out) - 2 * self.radius

    def at_goal(self) -> np.ndarray:
        """(B n,) True for robots inside their group's goal region."""
        return self._inside_own_and_goal(self.world.positions)[1]

    def summary(self, world: int | None = None) -> dict | list[dict]:
        """Episode metrics so far (see ``metrics.MetricsTracker.summary``): one dict for
        a single-world sim or for world ``world``, else one per world."""
        if not self.batched and world is None:
            world = 0
        return self.tracker.summary(world)


def run_episode(sim: SwarmSim, seed: int | None = None, *, until: str = "passed",
                max_steps: int | None = None) -> dict:
    """Reset a single-world sim and run the scripted levels until every robot has
    passed its checkpoint (``until="passed"``, the paper's time measure), or until the
    episode ends (``until="end"``); returns the episode summary."""
    if until not in ("passed", "end"):
        raise ValueError(f"until must be 'passed' or 'end', got {until!r}")
    if sim.batched:
        raise ValueError("run_episode plays one world: use a sim without n_worlds")
    sim.reset(seed)
    limit = sim.scenario.max_cycles if max_steps is None else max_steps
    for _ in range(limit):
        out = sim.step()
        if out.terminated or out.truncated:
            break
        if until == "passed" and out.metrics["passed_fraction"] >= 1.0:
            break
    return sim.summary()
