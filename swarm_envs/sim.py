"""The array-native simulation: world, groups, scripted levels and metrics.

``SwarmSim`` steps a pymunk world of robots and the groups' abstractions (ellipses). Each
level takes its actions from outside or from its scripted controller:

- group level: ``"avoidance"`` (the paper's eq. (5)-(7)) or ``"straight"`` (eq. (7)
  without the deviation term); an external (G, 2) group acceleration replaces it;
- robot level: ``"hierarchical"`` (eq. (4): the robots follow their group's ellipse) or
  ``"flat"`` (the paper's comparison: own goals and local repulsion only); an external
  (N, 2) command (acceleration, or velocity for the kinematic model) replaces it.

There are no PettingZoo types here; every quantity is a numpy array indexed by robot or
by group, and a step has no Python loop over robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_envs import control, geometry
from swarm_envs.metrics import MetricsTracker, _sorted_pair_keys
from swarm_envs.robots import make_robot_model
from swarm_envs.scenarios import Scenario, make_scenario, place_robots
from swarm_envs.world import World

ROBOT_CONTROLLERS = ("hierarchical", "flat")
GROUP_CONTROLLERS = ("avoidance", "straight")

#: Robots start inside their group's abstraction by this many robot radii (the centre's
#: radial distance), so that each starts clear of the wall's steepest part.
ABSTRACTION_MARGIN_RADII = 2.2


@dataclass(frozen=True)
class SimStep:
    """What one step returns: the step's metrics, and whether the episode ended."""

    metrics: dict[str, float]
    terminated: bool
    truncated: bool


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
    """A swarm of robots in groups, with the paper's two control levels.

    Parameters
    ----------
    scenario : a ``Scenario`` or a registered scenario name.
    robot_controller : scripted robot level, ``"hierarchical"`` or ``"flat"``.
    group_controller : scripted group level, ``"avoidance"`` or ``"straight"``.
    hierarchical, group, flat : gain overrides (dataclasses of ``control`` or dicts of
        their fields) on top of the scenario's defaults.
    **scenario_kwargs : keyword arguments of the named scenario.
    """

    def __init__(
        self,
        scenario: Scenario | str = "headon",
        *,
        robot_controller: str = "hierarchical",
        group_controller: str = "avoidance",
        hierarchical: control.HierarchicalGains | dict | None = None,
        group: control.GroupGains | dict | None = None,
        flat: control.FlatGains | dict | None = None,
        **scenario_kwargs: object,
    ) -> None:
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, **scenario_kwargs)
        elif scenario_kwargs:
            raise ValueError("scenario keyword arguments need a scenario name, "
                             f"got a Scenario and {sorted(scenario_kwargs)}")
        if robot_controller not in ROBOT_CONTROLLERS:
            raise ValueError(f"unknown robot_controller {robot_controller!r}; "
                             f"valid: {', '.join(ROBOT_CONTROLLERS)}")
        if group_controller not in GROUP_CONTROLLERS:
            raise ValueError(f"unknown group_controller {group_controller!r}; "
                             f"valid: {', '.join(GROUP_CONTROLLERS)}")
        self.scenario = scenario
        self.robot_controller = robot_controller
        self.group_controller = group_controller
        self.hierarchical_gains = control.resolve_gains(scenario.hierarchical, hierarchical,
                                                        "hierarchical")
        self.group_gains = control.resolve_gains(scenario.group, group, "group")
        self.flat_gains = control.resolve_gains(scenario.flat, flat, "flat")

        self.model = make_robot_model(scenario.robot_model, **scenario.model_params)
        self.damping = self.model.input_kind == "acceleration"
        # the holonomic and kinematic models steer the body centres themselves (no offset
        # point): their control points and velocities are the world's arrays
        self._steers_centres = float(getattr(self.model, "offset", 0.0)) == 0.0
        self.n_robots = scenario.n_robots
        self.n_groups = scenario.n_groups
        self.group_of = scenario.group_of
        self.radius = scenario.robot_radius
        self.dt = scenario.dt
        self.group_max_speed = self.group_gains.speed_ratio * scenario.max_speed
        self.world = World(scenario.robot_radius, scenario.arena, scenario.obstacles,
                           contact=scenario.contact, dt=scenario.dt)
        self.tracker = MetricsTracker(self.group_of, self.n_groups, scenario.dt,
                                      scenario.max_speed, scenario.robot_radius)
        self._pair_i, self._pair_k = np.triu_indices(self.n_groups, k=1)
        self._no_pairs = (np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp), np.empty(0))
        # the models' unchecked command: the step hands them its own float64 arrays
        self._command = getattr(self.model, "_command", self.model.command)
        self._last_overlap: tuple[np.ndarray, ...] | None = None
        self._pairs_cache: tuple | None = None
        # columns of the own ellipses and the goal regions (see _inside_table)
        self._inside_src: np.ndarray | None = None
        self.t = 0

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

    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The points the controllers steer and their velocities, (N, 2) each."""
        w = self.world
        return (self.model.control_points(w.positions, w.headings),
                self.model.control_velocities(w.velocities, w.headings,
                                              w.angular_velocities))

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None) -> None:
        """Place the robots, compute the groups' abstractions, clear the metrics.

        ``seed`` is a non-negative integer (or None for fresh entropy); anything else is a
        ValueError naming it, and the simulation is left as it was."""
        sc = self.scenario
        rng = np.random.default_rng(None if seed is None else check_seed(seed))
        positions = place_robots(sc, rng)
        travel = sc.goals - sc.starts
        headings = np.arctan2(travel[:, 1], travel[:, 0])[self.group_of]
        self.world.reset(positions, headings)
        self.ellipses = geometry.abstraction_from_points(
            positions, self.group_of, self.n_groups, margin=ABSTRACTION_MARGIN_RADII * self.radius,
            circular=sc.circular_groups)
        self.group_velocities = np.zeros((self.n_groups, 2))
        self.group_goals = sc.goals.copy()
        centres = self.ellipses[:, :2]
        # the flat baseline keeps the formation: start offsets carried to the group goal
        self.robot_goals = positions - centres[self.group_of] + self.group_goals[self.group_of]
        if sc.goal_radius is not None:
            self.goal_regions = np.zeros((self.n_groups, 5))
            self.goal_regions[:, :2] = self.group_goals
            self.goal_regions[:, 3:] = sc.goal_radius
        else:
            self.goal_regions = self.ellipses.copy()
            self.goal_regions[:, :2] = self.group_goals
            self.goal_regions[:, 3:] += self.radius
        direction = self.group_goals - centres
        length = np.linalg.norm(direction, axis=1)
        unit = direction / np.maximum(length, 1e-12)[:, None]
        # the line lies at checkpoint_fraction of the way, or before the goal region where
        # that reaches further back, so that no robot can arrive without passing it
        reach = _support(self.goal_regions, -unit) + self.radius
        self.checkpoint_distance = np.minimum(sc.checkpoint_fraction * length, length - reach)
        self.checkpoint_origin = centres
        self.checkpoint_direction = unit
        self._checkpoint_origin = centres[self.group_of]
        self._checkpoint_direction = unit[self.group_of]
        self._checkpoint_distance = self.checkpoint_distance[self.group_of]
        self._inside_src = None
        self._pairs_cache = None
        self.tracker.reset()
        self.last_world_step = None
        self.last_at_goal = self.at_goal()
        self.t = 0
        self.last_metrics = self._start_metrics()

    def _start_metrics(self) -> dict[str, float]:
        """The step metrics (``metrics.STEP_KEYS``) of the state just after a reset, as
        the first step would report them for a state it found: nothing has begun,
        arrived, moved or been blocked yet, and robots at rest count as slow."""
        pos = self.world.positions
        n = self.n_robots
        own, at_goal = self._inside_own_and_goal(pos)
        rel = (pos - self._checkpoint_origin) * self._checkpoint_direction
        passed = rel[:, 0] + rel[:, 1] >= self._checkpoint_distance
        contacts = self.world.neighbor_pairs(2 * self.radius + self.world.contact_tolerance)
        n_at_goal = int(np.count_nonzero(at_goal))
        return {
            "passed_fraction": int(np.count_nonzero(passed)) / n,
            "at_goal_fraction": n_at_goal / n,
            "cohesion": int(np.count_nonzero(own)) / n,
            "contacts_begun": 0.0,
            "intergroup_contacts_begun": 0.0,
            "contacts": float(len(contacts)),
            "min_clearance": self._min_gap(pos, self._neighbor_pairs(), contacts),
            "overlap_area": self._overlap_area(),
            "stall_fraction": (n - n_at_goal) / n,
            "blocked_fraction": 0.0,
            "mean_accel": 0.0,
            "arrivals": 0.0,
        }

    # ------------------------------------------------------------------- step
    def scripted_group_actions(self, controller: str | None = None,
                               gains: control.GroupGains | None = None) -> np.ndarray:
        """(G, 2) group accelerations of a scripted group level (eq. (7)); by default the
        sim's own ``group_controller`` and gains."""
        controller = controller or self.group_controller
        gains = gains or self.group_gains
        if controller == "straight" and gains.avoidance:
            gains = control.replace_gains(gains, avoidance=False)
        return control.group_control(self.ellipses, self.group_velocities, self.group_goals,
                                     gains)

    def neighbor_pairs(self, delta: float | None = None) -> np.ndarray:
        """Robot pairs whose control points' surface gap is within the local repulsion's
        sensing range ``delta`` (default: that of the sim's robot controller): the
        spatial index. Control points ahead of the body (the unicycle's offset point) can
        be up to twice the offset closer than the bodies, so the body search is widened
        by that much and filtered on the control points.

        Returns a fresh (M, 2) array; the search itself runs once per state (the step
        and the robot observations share it, see ``_neighbor_pairs``)."""
        return self._neighbor_pairs(delta).copy()

    def _default_delta(self) -> float:
        return (self.flat_gains if self.robot_controller == "flat"
                else self.hierarchical_gains).repulsion.delta

    def _neighbor_pairs(self, delta: float | None = None) -> np.ndarray:
        """``neighbor_pairs`` as a read-only array cached for the current state: the
        observations after a step search the same pairs the next step's controller and
        clearance use (the world's positions and headings are fresh arrays after every
        step and reset, so their identity names the state)."""
        if delta is None:
            delta = self._default_delta()
        w = self.world
        cache = self._pairs_cache
        if (cache is not None and cache[0] == delta and cache[1] is w.positions
                and cache[2] is w.headings):
            return cache[3]
        reach = delta + 2.0 * self.radius
        offset = float(getattr(self.model, "offset", 0.0))
        pairs = w.neighbor_pairs(reach + 2.0 * offset)
        if offset > 0.0 and len(pairs):
            points = self.model.control_points(w.positions, w.headings)
            d = points[pairs[:, 0]] - points[pairs[:, 1]]
            pairs = pairs[np.hypot(d[:, 0], d[:, 1]) < reach]
        if pairs.flags.writeable:
            pairs = pairs.copy() if pairs.base is not None else pairs
            pairs.flags.writeable = False
        self._pairs_cache = (delta, w.positions, w.headings, pairs)
        return pairs

    def _control_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``control_points()`` without the copies when the control points are the body
        centres (the world's read-only arrays)."""
        if self._steers_centres:
            return self.world.positions, self.world.velocities
        return self.control_points()

    def scripted_robot_actions(
        self,
        pairs: np.ndarray | None = None,
        controller: str | None = None,
        gains: control.HierarchicalGains | control.FlatGains | None = None,
    ) -> np.ndarray:
        """(N, 2) robot commands of a scripted robot level (eq. (4) or the flat one); by
        default the sim's own ``robot_controller`` and gains."""
        controller = controller or self.robot_controller
        if gains is None:
            gains = self.flat_gains if controller == "flat" else self.hierarchical_gains
        points, velocities = self._control_state()
        if pairs is None:
            pairs = self._neighbor_pairs(gains.repulsion.delta)
        if controller == "flat":
            return control.flat_robot_control(points, velocities, self.robot_goals, pairs,
                                              self.radius, gains, self.damping)
        return control.hierarchical_robot_control(
            points, velocities, self.group_of, self.ellipses, self.group_velocities, pairs,
            self.radius, gains, self.damping)

    def step(self, robot_actions: np.ndarray | None = None,
             group_actions: np.ndarray | None = None) -> SimStep:
        """Advance one step of ``dt``; either level may be driven from outside.

        Actions are validated before anything changes (shape, dtype, finiteness).
        """
        if not hasattr(self, "ellipses"):
            raise RuntimeError("SwarmSim.step called before reset()")
        if robot_actions is not None:
            robot_actions = action_array("robot_actions", robot_actions, (self.n_robots, 2))
        if group_actions is not None:
            group_actions = action_array("group_actions", group_actions, (self.n_groups, 2))
        return self._step(robot_actions, group_actions)

    def _step(self, robot_actions: np.ndarray | None, group_actions: np.ndarray | None
              ) -> SimStep:
        """``step`` on actions already valid: float64 arrays of the right shapes, finite
        (``action_array``'s output, or the env's own validated arrays)."""
        # both levels act on the same observed state, as an external policy does
        pairs = self._neighbor_pairs()
        u_groups = self.scripted_group_actions() if group_actions is None else group_actions
        u_robots = (self.scripted_robot_actions(pairs) if robot_actions is None
                    else robot_actions)
        self.ellipses, self.group_velocities = control.integrate_groups(
            self.ellipses, self.group_velocities, u_groups, self.group_max_speed, self.dt,
            self.group_gains.max_accel)
        w = self.world
        vel_cmd, omega_cmd = self._command(u_robots, w.velocities, w.headings,
                                           w.angular_velocities, self.dt)
        result = w.step(vel_cmd, omega_cmd)
        self.last_world_step = result
        self.t += 1
        metrics = self._measure(result, pairs)
        terminated = metrics["at_goal_fraction"] >= 1.0
        truncated = (not terminated) and self.t >= self.scenario.max_cycles
        return SimStep(metrics, terminated, truncated)

    # ---------------------------------------------------------------- metrics
    def _overlap_area(self) -> float:
        """Sum of the pairwise intersection areas of the groups' ellipses now; the
        ellipses, pairs and areas are kept as ``_last_overlap`` for the groups' rewards.
        (``overlap_area_batched`` itself skips pairs whose bounding circles are apart.)"""
        e = self.ellipses
        if self.n_groups < 2:
            self._last_overlap = (e, *self._no_pairs)
            return 0.0
        area = geometry.overlap_area_batched(e[self._pair_i], e[self._pair_k])
        self._last_overlap = (e, self._pair_i, self._pair_k, area)
        return float(area.sum())

    def _measure(self, result, pairs: np.ndarray) -> dict[str, float]:
        """The step's metrics from the state after the step and the pre-step neighbour
        ``pairs``, handed to the tracker without its validation (the arrays are built
        here, from the world's own)."""
        w = self.world
        pos = w.positions
        inside = self._inside_own_and_goal(pos)
        self.last_at_goal = at_goal = inside[1]
        contacts = result.contact_pairs
        # The pre-step neighbour pairs plus the pairs now in contact hold the closest pair
        # whenever its gap is below delta - 2 v_max dt or below the contact tolerance.
        clearance = self._min_gap(pos, pairs, contacts)
        n_inside = int(np.count_nonzero(inside[0]))
        passed = None  # once every robot has passed, the tracker's latches need no flags
        if self.tracker._n_passed < self.n_robots:
            # checkpoint_passed: dot(position - origin, direction) >= distance
            rel = pos - self._checkpoint_origin
            rel *= self._checkpoint_direction
            passed = np.add(rel[:, 0], rel[:, 1]) >= self._checkpoint_distance
        return self.tracker._record(
            w.velocities, passed, at_goal, n_inside, _sorted_pair_keys(contacts, self.n_robots),
            result.stalled, self._overlap_area(), clearance)

    def _inside_table(self) -> np.ndarray:
        """(6, 2G) columns of the groups' ellipses (first G, filled by the caller) and
        of their goal regions (last G: fixed for the episode, so their trig is done once
        per ``goal_regions`` array)."""
        regions = self.goal_regions
        if self._inside_src is not regions:
            g = self.n_groups
            self._inside_cols = np.empty((6, 2 * g))
            _fill_ellipse_columns(self._inside_cols[:, g:], regions)
            self._inside_index = np.stack([self.group_of, self.group_of + g])
            self._inside_src = regions
        return self._inside_cols

    def _inside_own_and_goal(self, pos: np.ndarray) -> np.ndarray:
        """(2, N): row 0 whether each robot is inside its own group's ellipse, row 1
        whether it is inside its goal region (``at_goal``): both tests in one pass over
        the columns of ``_inside_table``, gathered by a (2, N) index."""
        table = self._inside_table()
        _fill_ellipse_columns(table[:, :self.n_groups], self.ellipses)
        return _inside_columns(pos, table.take(self._inside_index, axis=1))

    def _min_gap(self, pos: np.ndarray, *pair_lists: np.ndarray) -> float:
        """Smallest surface gap (centre distance - 2 r) over the rows of ``pair_lists``,
        ``inf`` if there are none: the squared distances from 1-D gathers of x and y
        (much cheaper than gathering rows), one square root at the end."""
        lists = [p for p in pair_lists if len(p)]
        if not lists:
            return math.inf
        pairs = lists[0] if len(lists) == 1 else np.concatenate(lists)
        d2 = geometry.squared_pair_distances(pos, pairs[:, 0], pairs[:, 1])
        # sqrt and - 2 r are monotone: the same as min over norm(...) - 2 r
        return math.sqrt(float(d2.min())) - 2 * self.radius

    def at_goal(self) -> np.ndarray:
        """(N,) True for robots inside their group's goal region."""
        table = self._inside_table()
        return _inside_columns(self.world.positions, table.take(self._inside_index[1], axis=1))

    def summary(self) -> dict:
        """Episode metrics so far (see ``metrics.MetricsTracker.summary``)."""
        return self.tracker.summary()


def run_episode(sim: SwarmSim, seed: int | None = None, *, until: str = "passed",
                max_steps: int | None = None) -> dict:
    """Reset and run the scripted levels until every robot has passed its checkpoint
    (``until="passed"``, the paper's time measure), or until the episode ends
    (``until="end"``); returns the episode summary."""
    if until not in ("passed", "end"):
        raise ValueError(f"until must be 'passed' or 'end', got {until!r}")
    sim.reset(seed)
    limit = sim.scenario.max_cycles if max_steps is None else max_steps
    for _ in range(limit):
        out = sim.step()
        if out.terminated or out.truncated:
            break
        if until == "passed" and out.metrics["passed_fraction"] >= 1.0:
            break
    return sim.summary()
