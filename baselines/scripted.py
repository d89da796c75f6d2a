"""Scripted baseline policies: the paper's method and the paper's comparison.

Each policy has two faces.

- The observation face (docs/design.md section 11: the scripted policies "act from these
  observations alone, so they compete with learned policies on equal terms"):
  ``act_robots(obs)`` and ``act_groups(obs)`` map batches of PettingZoo observations,
  (N, D) robot rows or (G, D) group rows, to env actions in [-1, 1]; ``policy(observations)``
  does the same for the leaderboard's dict protocol (agent name to observation, agent name
  to action). A policy bound to an environment (``HierarchicalPolicy.for_env(env)``) or to
  a scenario (``HierarchicalPolicy("headon", n_robots=20)``) knows the configuration that
  is not observed: the gains, the robot radius, the robot model's limits and the
  observation layouts.
- The simulation face: ``act(sim)`` returns the robot commands (N, 2) and the group
  accelerations (G, 2) computed from a ``SwarmSim``'s full state with the policy's gains;
  ``make_sim`` builds a simulation whose scripted levels are the policy's controllers,
  and ``run(scenario, seed)`` plays one episode with them (the paper's reproduction).

The policies:

- ``HierarchicalPolicy``: groups avoid each other with eq. (5)-(7); robots follow their
  group's ellipse with eq. (4) (the paper's method).
- ``LocalRepulsionPolicy``: robots go to their own goals with local repulsion only (the
  paper's comparison); the group abstractions move straight to their goals and are not
  used for control.
- ``StraightGroupPolicy``: robots follow their ellipses (eq. (4)) but the groups go
  straight to their goals with no avoidance (an ablation of eq. (5)-(6)).

How the observation face reproduces the simulation's scripted levels
--------------------------------------------------------------------
The controllers of ``swarm_envs.control`` depend on differences of positions only, so
each agent's observation row is turned back into the local scene its controller needs,
in a frame centred on the agent, and the ``control`` functions are evaluated on it:

- eq. (4): the robot at the origin; its own ellipse at ``-pos_in_group`` with
  ``group_shape``; the nearby groups' ellipses at their relative centres; its
  neighbours at their relative positions (F_r needs only ``q_i - q_k``); its velocity
  and its group's velocity for the damping. The repulsion is ``control.local_repulsion``
  on per-robot scenes stacked into one array (robot row plus K neighbour rows, one pair
  per neighbour). The grouping term is ``control.grouping_force_slots``: where
  ``control.grouping_force`` evaluates every robot against one shared list of ellipses
  indexed by absolute group number, each robot here sees its own short list (own group
  first), and that function evaluates the same fused per-group kernel on the (N, S)
  robot-slot pairs.
- the flat controller: ``control.flat_robot_control`` itself, on the same stacked scenes
  (the goal relative to the robot is the ``goal`` field).
- the walls' share of F_r (where the gains have ``RepulsionGains.walls`` on, as
  ``SwarmSim.scripted_robot_actions`` adds it to either robot controller's command):
  ``control.wall_command_nearest``, the core of the sim's ``control.wall_command``, on
  the observed wall entries: each is the nearest point of a solid minus the robot's
  control point (the point the sim's wall term acts on, 0.6 radii ahead of a unicycle's
  centre), so ``q_i - p_k`` is minus the entry; masked slots hold no solid.
- eq. (5)-(7): ``control.group_control`` itself, on all groups' local scenes at once
  (own ellipse at the origin, the nearby groups at their relative centres, the goal
  relative), each scene translated far from the others so that no cross-scene pair
  passes ``deviation_forces``' bounding-circle test.
- navigation (where ``control.navigates``: on the groups track of a scene with
  obstacles, by default): the goal is replaced by ``navigation.steering_goals``' (the
  roadmap, and giving way in a squeeze), as the sim's scripted group level does. The
  policy knows the map (the scene and the groups' goals are configuration); a group's
  centre is its goal minus the observed ``goal`` field, which is why the group rows must
  be in group order, whole worlds (``act_groups``' ``groups`` names them otherwise).

The commands are then divided by the env's action scale (``max_accel``, or ``max_speed``
for the kinematic model; ``group.max_accel`` for groups) and their norm is clipped at 1:
the env's per-component clip to [-1, 1] then leaves them unchanged, and the robot
model's (or the group integrator's) norm cap gives the command the simulation's own
scripted level would give.

The reproduction is exact up to the observations' float32 rounding when the
observations hold everything the controllers sum over:

- every neighbour within the repulsion range: ``n_neighbors`` at least the largest
  number of robots within ``delta + 2 r`` (centre to centre) of a robot (16 is plenty for
  the default scenarios), and the env's ``sensing_radius`` at least ``delta + 2 r`` of
  the policy's repulsion (the env's default is that of its ``robot_controller``);
- every other group: ``n_nearby_groups >= n_groups - 1`` (with fewer, robots sum over
  the nearest borders and groups avoid the nearest centres, which is what a robot of
  the paper senses, but may differ from the simulation's all-group sums);
- with the walls on, every solid within their range: F_w acts within ``delta + r`` of a
  solid and the removal of the push into it within ``2 r``, so the two differ where a
  solid that near lies beyond the env's ``sensing_radius`` (its default ``delta + 2 r``
  covers both) or where more solids are that near than the W wall slots hold (the
  default W = 4 holds them in ``bottleneck``, ``corridor`` and ``cross_corridors``: no
  point of their free space has more than three that near;
  ``tests/test_scripted_walls.py``). The entries list the solids nearest first, the
  scene in its own order: where a robot touches two solids whose normals at it are
  neither orthogonal nor opposite (in those scenes only in a door narrower than 4 r),
  the removal's order and so its result may differ (``control.wall_command_nearest``).
  With ``n_wall_points=0`` the policy's robots get no wall term (``for_env`` warns).

With the env's defaults (K = 8, M = 3) the policies stay local and approximate.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from baselines.orca import ORCAPolicy  # noqa: F401  (re-exported: every baseline here)
from swarm_envs import control, navigation
from swarm_envs.control import (
    FlatGains,
    GroupGains,
    HierarchicalGains,
    replace_gains,
)
from swarm_envs.controllers import ControlSettings, resolve_settings
from swarm_envs.observations import (
    ObservationLayout,
    group_layout,
    robot_layout,
    wall_point_slots,
)
from swarm_envs.obstacles import StaticScene
from swarm_envs.roadmap import Roadmap
from swarm_envs.robots import make_robot_model
from swarm_envs.scenarios import Scenario, make_scenario
from swarm_envs.sim import SwarmSim, run_episode

if TYPE_CHECKING:
    from typing import Self  # Python 3.11; annotations only

    from swarm_envs.env import SwarmEnv

__all__ = [
    "POLICIES",
    "HierarchicalPolicy",
    "LocalRepulsionPolicy",
    "StraightGroupPolicy",
    "ORCAPolicy",
    "grouping_force_local",
]

_EPS = 1e-9  # the same guard as swarm_envs.control


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    """``v`` (..., 2) with the norm of each last-axis vector clipped at ``cap``."""
    # sqrt of the sum of squares: several times faster than np.linalg.norm here
    norm = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    return v * np.minimum(1.0, cap / np.maximum(norm, _EPS))[..., None]


def _ellipses_from_columns(centre: np.ndarray, cos_sin_s_t: np.ndarray) -> np.ndarray:
    """``(..., 5)`` ellipses ``[x, y, theta, s, t]`` from observed centres ``(..., 2)`` and
    ``(cos, sin, s, t)`` columns ``(..., 4)``."""
    out = np.empty(centre.shape[:-1] + (5,))
    out[..., 0:2] = centre
    out[..., 2] = np.arctan2(cos_sin_s_t[..., 1], cos_sin_s_t[..., 0])
    out[..., 3:5] = cos_sin_s_t[..., 2:4]
    return out


def grouping_force_local(
    ellipses: np.ndarray,
    own: np.ndarray,
    valid: np.ndarray,
    gamma: np.ndarray,
    k1: float,
) -> np.ndarray:
    """The grouping term of eq. (4), ``-k1 sum_j R(theta_j) grad f(psi_j(q_i), a_j)``, for
    robots at the origins of their own frames, each seeing its own list of ellipses:
    ``control.grouping_force_slots`` with the robots at the origin.

    Parameters
    ----------
    ellipses : (N, S, 5) ellipses ``[x, y, theta, s, t]`` in each robot's frame (the
        robot at the origin).
    own : (N, S) bool, the robot's own group: exactly one slot per robot.
    valid : (N, S) bool, real entries (padding contributes nothing; its ellipse must
        still be non-degenerate).
    gamma : (N, S) potential width of eq. (2) per entry (``control.group_gamma``).
    k1 : gain (the wall's peak force, m/s^2).

    Returns
    -------
    (N, 2) world-frame force on each robot.
    """
    own = np.asarray(own, dtype=bool)
    if not np.all(own.sum(axis=1) == 1):
        raise ValueError("own must mark exactly one slot per robot")
    return control.grouping_force_slots(np.zeros((len(ellipses), 2)), ellipses,
                                        np.argmax(own, axis=1), gamma, k1, valid)


def _stacked_robot_scenes(neighbors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-robot scenes for the local repulsion, stacked into one array.

    Parameters
    ----------
    neighbors : (N, K, 6) the ``neighbors`` field (dx, dy, dvx, dvy, same_group, mask).

    Returns
    -------
    positions : (N (K + 1), 2): robot i's row ``i (K + 1)`` at the origin, its
        neighbours' rows after it at their relative positions.
    pairs : (P, 2) one pair (robot row, neighbour row) per real neighbour.
    """
    n, k = neighbors.shape[:2]
    positions = np.zeros((n, k + 1, 2))
    positions[:, 1:, :] = neighbors[..., 0:2]
    robot_row, slot = np.nonzero(neighbors[..., 5] > 0.5)
    base = robot_row * (k + 1)
    pairs = np.column_stack([base, base + slot + 1]).astype(np.intp)
    return positions.reshape(n * (k + 1), 2), pairs


def _flat_rows(obs: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    """Observations (..., D) as rows (M, D), and the leading shape to restore: the
    controllers read each row on its own, so a batch of worlds is a batch of rows."""
    arr = np.asarray(obs)
    if arr.ndim < 2:
        return arr, (len(arr),) if arr.ndim else ()
    return arr.reshape(-1, arr.shape[-1]), arr.shape[:-1]


class _ObservedScene:
    """Robot observation rows as a ``control.RobotScene``: each robot at the origin of
    its own frame, its own group's ellipse at ``-pos_in_group`` and the nearby groups at
    their relative centres (``control.grouping_force_slots``), its neighbours in a scene
    of its own (``_stacked_robot_scenes``), its goal relative to it. Each field is read
    from the rows when a controller first asks for it."""

    def __init__(self, layout: ObservationLayout, rows: np.ndarray, radius: float,
                 damping: bool) -> None:
        self.layout, self.rows, self.radius, self.damping = layout, rows, radius, damping

    @functools.cached_property
    def points(self) -> np.ndarray:
        return np.zeros((len(self.rows), 2))

    @functools.cached_property
    def velocities(self) -> np.ndarray:
        return self.layout.get(self.rows, "velocity")

    @functools.cached_property
    def goals(self) -> np.ndarray:
        return self.layout.get(self.rows, "goal")

    @functools.cached_property
    def group_velocities(self) -> np.ndarray:
        return self.layout.get(self.rows, "group_velocity")

    def grouping(self, gains: HierarchicalGains) -> np.ndarray:
        lay, o = self.layout, self.rows
        n = len(o)
        nearby = lay.get(o, "nearby_groups")  # (N, M, 9)
        m = nearby.shape[1]
        ellipses = np.empty((n, 1 + m, 5))
        ellipses[:, 0] = _ellipses_from_columns(-lay.get(o, "pos_in_group"),
                                                lay.get(o, "group_shape"))
        ellipses[:, 1:] = _ellipses_from_columns(nearby[..., 0:2], nearby[..., 2:6])
        valid = np.ones((n, 1 + m), dtype=bool)
        valid[:, 1:] = nearby[..., 8] > 0.5
        # padding: a harmless unit circle off the robot, masked out of the sum
        ellipses[~valid] = (2.0, 0.0, 0.0, 1.0, 1.0)
        gamma = control.group_gamma(ellipses.reshape(-1, 5), gains).reshape(n, 1 + m)
        # the robot at the origin of its frame, its own group in slot 0; its group level
        # is taken as the sim's own (release "external" is off)
        return control.grouping_force_slots(self.points, ellipses, 0, gamma, gains.k1,
                                            valid, gains.releases(False))

    def repulsion(self, gains: control.RepulsionGains) -> np.ndarray:
        neighbors = self.layout.get(self.rows, "neighbors")
        scene, pairs = _stacked_robot_scenes(neighbors)
        robot_rows = np.arange(len(self.rows)) * (neighbors.shape[1] + 1)
        return control.local_repulsion(scene, pairs, self.radius, gains)[robot_rows]

    def wall_command(self, commands: np.ndarray, gains: control.RepulsionGains
                     ) -> np.ndarray:
        """``commands`` with the walls' share of F_r (``control.wall_command_nearest``)
        from the observed wall entries: ``dx, dy`` is the solid's nearest point minus the
        robot's control point, so ``q_i - p_k = -(dx, dy)``; a masked slot holds no
        solid (distance ``inf``). Without wall entries (W = 0), ``commands`` unchanged."""
        if "walls" not in self.layout:
            return commands
        walls = self.layout.get(self.rows, "walls")  # (N, W, 3)
        away = -walls[..., 0:2]
        real = walls[..., 2] > 0.5
        away[~real] = 0.0
        dist = np.where(real, np.sqrt(away[..., 0] ** 2 + away[..., 1] ** 2), np.inf)
        return control.wall_command_nearest(commands, dist, away, self.radius, gains)


class _ScriptedPolicy:
    """Base of the scripted policies: the observation face and the simulation face.

    Parameters
    ----------
    scenario : a ``Scenario`` or a registered scenario name (with ``**scenario_kwargs``)
        whose configuration the observation face uses: gains (the scenario's defaults,
        with the overrides on top), robot radius and robot model limits. None leaves the
        policy unbound: ``act(sim)``, ``make_sim`` and ``run`` work, the observation face
        needs ``for_env(env)`` or a scenario.
    hierarchical, group, flat : gain overrides (dataclasses of ``swarm_envs.control`` or
        dicts of their fields), for both faces.
    n_neighbors, n_nearby_groups, n_wall_points : K, M and W of the observations the
        policy reads (the env's ``n_neighbors``, ``n_nearby_groups`` and
        ``n_wall_points``; the robots' wall entries give the walls' share of F_r where
        the gains have ``RepulsionGains.walls`` on).
    shape_control : the env's ``shape_control`` (group actions then have 5 entries; the
        policy leaves the shape alone: zero rotation and stretch).
    **scenario_kwargs : keyword arguments of the named scenario.
    """

    name: ClassVar[str] = ""
    robot_controller: ClassVar[str] = "hierarchical"
    group_controller: ClassVar[str] = "avoidance"

    def __init__(
        self,
        scenario: Scenario | str | None = None,
        *,
        hierarchical: HierarchicalGains | dict | None = None,
        group: GroupGains | dict | None = None,
        flat: FlatGains | dict | None = None,
        n_neighbors: int = 8,
        n_nearby_groups: int = 3,
        n_wall_points: int | str = "auto",
        shape_control: bool = False,
        **scenario_kwargs: Any,
    ) -> None:
        self.overrides = {"hierarchical": hierarchical, "group": group, "flat": flat}
        self.scenario: Scenario | None = None
        if scenario is None:
            if scenario_kwargs:
                raise ValueError("scenario keyword arguments need a scenario, got "
                                 f"{sorted(scenario_kwargs)}")
            return
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, **scenario_kwargs)
        elif scenario_kwargs:
            raise ValueError("scenario keyword arguments need a scenario name, got a "
                             f"Scenario and {sorted(scenario_kwargs)}")
        model = make_robot_model(scenario.robot_model, **scenario.model_params)
        velocity_input = model.input_kind == "velocity"
        settings = resolve_settings(scenario, self.robot_controller, self.group_controller,
                                    self.overrides, damping=not velocity_input)
        walls = wall_point_slots(n_wall_points, StaticScene.from_scenario(scenario))
        self._bind(
            scenario, settings,
            robot_action_scale=float(model.max_speed if velocity_input else model.max_accel),
            group_action_scale=float(settings.group.max_accel),
            robot_layout=robot_layout(n_neighbors, n_nearby_groups, walls),
            group_layout=group_layout(n_nearby_groups, walls),
            group_action_dim=5 if shape_control else 2,
        )

    def _bind(self, scenario: Scenario, settings: ControlSettings, *,
              robot_action_scale: float, group_action_scale: float,
              robot_layout: ObservationLayout, group_layout: ObservationLayout,
              group_action_dim: int) -> None:
        self.scenario = scenario
        self.radius = float(scenario.robot_radius)
        self.settings = settings
        self.robot_action_scale = robot_action_scale
        self.group_action_scale = group_action_scale
        self.robot_layout = robot_layout
        self.group_layout = group_layout
        self.group_action_dim = group_action_dim
        self._scene = StaticScene.from_scenario(scenario)
        self._roadmap = (Roadmap.for_groups(self._scene, self.radius)
                         if self._scene.polygons else None)

    @classmethod
    def for_env(
        cls,
        env: SwarmEnv,
        *,
        hierarchical: HierarchicalGains | dict | None = None,
        group: GroupGains | dict | None = None,
        flat: FlatGains | dict | None = None,
    ) -> Self:
        """The policy bound to an environment's configuration.

        Reads the scenario (``env.sim.scenario``), the sim's gains (the scenario's
        defaults with the env's overrides; ``hierarchical``, ``group`` and ``flat`` change
        them further for this policy only), the robot model's damping, the action scales
        (``env.robot_action_scale``, ``env.group_action_scale``) and the observation
        layouts. Warns when the env's neighbour range is shorter than this policy's
        repulsion range (``delta + 2 r``): the robots would then miss neighbours their
        local repulsion sums over.
        """
        env = getattr(env, "unwrapped", env)
        policy = cls(hierarchical=hierarchical, group=group, flat=flat)
        sim = env.sim
        policy._bind(
            sim.scenario,
            sim.settings.derive(cls.robot_controller, cls.group_controller, policy.overrides),
            robot_action_scale=float(env.robot_action_scale),
            group_action_scale=float(env.group_action_scale),
            robot_layout=env.robot_layout,
            group_layout=env.group_layout,
            group_action_dim=5 if env.shape_control else 2,
        )
        needed = policy.settings.gains.repulsion.delta + 2.0 * policy.radius
        if env.control != "groups" and env.observer.sensing_radius < needed * (1 - 1e-12):
            warnings.warn(f"{cls.__name__}: the env's sensing_radius "
                          f"({env.observer.sensing_radius:g} m) is shorter than the "
                          f"policy's repulsion range delta + 2 r ({needed:g} m); robots "
                          "miss some of the neighbours that repel them", stacklevel=2)
        if (policy.settings.gains.repulsion.walls and env.control != "groups"
                and "walls" not in policy.robot_layout):
            warnings.warn(f"{cls.__name__}: the gains give the robots the walls' share of "
                          "F_r (RepulsionGains.walls) but their observations hold no wall "
                          "entries (n_wall_points=0): the policy's robots ignore the "
                          "walls the simulation's scripted robots avoid", stacklevel=2)
        return policy

    # ----------------------------------------------------------- observation face
    def _check_bound(self) -> None:
        if self.scenario is None:
            raise RuntimeError(f"{type(self).__name__} is not bound to a configuration: "
                               f"use {type(self).__name__}.for_env(env) or "
                               f"{type(self).__name__}(scenario, ...)")

    def _rows(self, obs: np.ndarray, layout: ObservationLayout, kind: str) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != layout.size:
            raise ValueError(f"{kind} observations must have shape (n, {layout.size}) for "
                             f"{layout!r}, got {arr.shape}")
        return arr

    def robot_commands(self, obs: np.ndarray) -> np.ndarray:
        """The robot controller's commands from robot observations, in physical units.

        Eq. (4) for the hierarchical robot level, ``u_i = -k1 sum_j R_j grad f_j -
        k2 (qdot_i - gdot_{j(i)}) + sum_k F_r(q_i, q_k)`` (the kinematic model feeds the
        group velocity forward instead of the damping), or the flat comparison
        ``k_goal sat(goal_i - q_i) - k2 qdot_i + sum_k F_r``.

        Parameters
        ----------
        obs : (N, D) robot observations (``robot_layout``).

        Returns
        -------
        (N, 2) float64 commanded accelerations (velocities for the kinematic model),
        before the robot model's norm cap.
        """
        self._check_bound()
        lay = self.robot_layout
        scene = _ObservedScene(lay, self._rows(obs, lay, "robot"), self.radius,
                               self.settings.damping)
        gains = self.settings.gains
        u = self.settings.robot.command(scene, gains)
        if gains.repulsion.walls:
            # the walls' share of F_r, as SwarmSim.scripted_robot_actions adds it
            u = scene.wall_command(u, gains.repulsion)
        return u

    def group_commands(self, obs: np.ndarray, groups: np.ndarray | None = None
                       ) -> np.ndarray:
        """The group controller's accelerations from group observations, eq. (7):
        ``u_m = k3 sum_n D(m, n) - k4 gdot_m + F_goal(g_m)`` with ``D = F_g + R_g`` of
        eq. (5)-(6) over the observed nearby groups (``"avoidance"``), or without the
        deviation term (``"straight"``); the goal force along the roadmap's shortest
        path where the gains navigate (``control.navigates``, as group actions).

        Parameters
        ----------
        obs : (G, D) group observations (``group_layout``).
        groups : (G,) the group index of each row; default: the rows in group order,
            one world after the other. Only navigation reads it.

        Returns
        -------
        (G, 2) float64 accelerations, before the group integrator's norm cap.
        """
        self._check_bound()
        lay = self.group_layout
        o = self._rows(obs, lay, "group")
        g = len(o)
        gains = self.settings.group_gains()
        if gains.eq5 != "reinterpreted":
            raise ValueError(f"GroupGains.eq5={gains.eq5!r} depends on where the world's "
                             "origin is, which the group observations do not hold; use "
                             "the simulation face (act, run)")
        own = np.zeros((g, 5))
        own[:, 2:] = _ellipses_from_columns(np.zeros((g, 2)), lay.get(o, "shape"))[:, 2:]
        goal = lay.get(o, "goal")
        if self._roadmap is not None and control.navigates(gains, external=True):
            goal = self._steering_goal(goal, lay.get(o, "shape"), groups)
        velocity = lay.get(o, "velocity")
        nearby = lay.get(o, "nearby_groups")  # (G, M, 9)
        valid = nearby[..., 8] > 0.5
        if not gains.avoidance or not valid.any():
            # no other group in sight: eq. (7) without the deviation term (the scenes
            # all sit at the origin here, so they must not be intersected)
            if gains.avoidance:
                gains = replace_gains(gains, avoidance=False)
            return control.group_control(own, velocity, goal, gains)
        others = _ellipses_from_columns(nearby[..., 0:2], nearby[..., 2:6])  # (G, M, 5)
        # one scene per group (own ellipse first), translated apart along x so that no
        # pair of ellipses from different scenes passes the bounding-circle test; a
        # power-of-two spacing keeps the translation exact for float32 inputs
        rel = others[valid]
        reach = max(float(np.maximum(own[:, 3], own[:, 4]).max()),
                    float((np.hypot(rel[:, 0], rel[:, 1])
                           + np.maximum(rel[:, 3], rel[:, 4])).max()))
        spacing = 2.0 ** math.ceil(math.log2(4.0 * reach + 1.0))
        offset = np.zeros((g, 2))
        offset[:, 0] = spacing * np.arange(g)
        scene_of = np.concatenate([np.arange(g), np.nonzero(valid)[0]])
        ellipses = np.concatenate([own, others[valid]])
        ellipses[:, 0:2] += offset[scene_of]
        velocities = np.concatenate([velocity, nearby[..., 6:8][valid]])
        # the other groups' goals are not observed; they matter only for the forces on
        # those groups, which are discarded
        goals = ellipses[:, 0:2].copy()
        goals[:g] = goal + offset
        return control.group_control(ellipses, velocities, goals, gains)[:g]

    def _steering_goal(self, goal: np.ndarray, shape: np.ndarray,
                       groups: np.ndarray | None) -> np.ndarray:
        """The observed relative goals (G, 2) replaced by ``navigation.steering_goals``'
        on the groups' absolute ellipses: each centre is its configured goal minus the
        observed offset. Rows in group order (``groups`` None) are whole worlds; rows
        named by ``groups`` are one world."""
        targets = self.scenario.goals
        g = len(targets)
        if groups is None:
            if len(goal) % g:
                raise ValueError(f"{len(goal)} group rows are not whole worlds of {g} "
                                 "groups: name their groups (groups=)")
            groups, per_world = np.arange(len(goal)) % g, g
        else:
            groups, per_world = np.asarray(groups, dtype=np.intp), len(goal)
        targets = targets[groups]
        ellipses = _ellipses_from_columns(targets - goal, shape)
        sc = self.scenario
        areas = navigation.needed_area(sc.group_sizes[groups], sc.spacing, self.radius)
        virtual = navigation.steering_goals(ellipses, targets, areas, self._roadmap,
                                            self._scene, self.radius, per_world)
        return virtual - ellipses[:, :2]

    def _to_actions(self, u: np.ndarray, scale: float) -> np.ndarray:
        return _clip_norm(u / scale, 1.0)

    def act_robots(self, obs: np.ndarray) -> np.ndarray:
        """Env actions of robots from their observations alone.

        Parameters
        ----------
        obs : (N, D) robot observations, or a batch (B, N, D) (the batched face's).

        Returns
        -------
        (N, 2) (or (B, N, 2)) float64 actions in [-1, 1]: the controller's command
        (``robot_commands``, eq. (4) or the flat one) divided by the env's robot action
        scale, its norm clipped at 1, so that the env's scaling and the robot model's
        norm cap give the command the simulation's scripted robot level gives.
        """
        rows, lead = _flat_rows(obs)
        u = self.robot_commands(rows)
        return self._to_actions(u, self.robot_action_scale).reshape(*lead, 2)

    def act_groups(self, obs: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """Env actions of groups from their observations alone.

        Parameters
        ----------
        obs : (G, D) group observations, or a batch (B, G, D) (the batched face's).
        groups : the group index of each row (``group_commands``), (G,) or (B, G);
            default: the rows in group order.

        Returns
        -------
        (G, 2) (or (B, G, 2)) float64 actions in [-1, 1] (with zero shape actions, d = 5,
        when bound with ``shape_control``): eq. (7)'s acceleration divided by the env's
        group action scale, its norm clipped at 1.
        """
        rows, lead = _flat_rows(obs)
        if groups is not None:
            groups = np.asarray(groups).reshape(-1)
        a = self._to_actions(self.group_commands(rows, groups), self.group_action_scale)
        if self.group_action_dim > 2:
            a = np.concatenate([a, np.zeros((len(a), self.group_action_dim - 2))], axis=1)
        return a.reshape(*lead, self.group_action_dim)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The leaderboard's policy protocol: an action for every agent.

        Parameters
        ----------
        observations : agent name (``robot_<i>`` or ``group_<j>``) to its observation.

        Returns
        -------
        Agent name to float32 action in [-1, 1], in the order of ``observations``; the
        rows of each kind are computed in one batch.
        """
        robots = [a for a in observations if a.startswith("robot_")]
        groups = [a for a in observations if a.startswith("group_")]
        if len(robots) + len(groups) != len(observations):
            bad = [a for a in observations if not a.startswith(("robot_", "group_"))]
            raise ValueError(f"unknown agent name(s) {bad[:5]}; expected robot_<i> or "
                             "group_<j>")
        actions: dict[str, np.ndarray] = {}
        if robots:
            rows = self.act_robots(np.stack([observations[a] for a in robots]))
            actions.update(zip(robots, rows.astype(np.float32), strict=True))
        if groups:
            rows = self.act_groups(np.stack([observations[a] for a in groups]),
                                   np.array([int(a[len("group_"):]) for a in groups]))
            actions.update(zip(groups, rows.astype(np.float32), strict=True))
        return {a: actions[a] for a in observations}

    def reset(self, seed: int | None = None) -> None:
        """Start of an episode: nothing to do (the policies are stateless)."""

    # ------------------------------------------------------------ simulation face
    def make_sim(self, scenario: Scenario | str = "headon", **scenario_kwargs: Any) -> SwarmSim:
        """A simulation whose scripted levels are this policy's controllers and gains."""
        return SwarmSim(scenario, robot_controller=self.robot_controller,
                        group_controller=self.group_controller, **self.overrides,
                        **scenario_kwargs)

    def act(self, sim: SwarmSim) -> tuple[np.ndarray, np.ndarray]:
        """Robot commands (N, 2) and group accelerations (G, 2) from the sim's full state,
        with the sim's scenario gains and this policy's overrides."""
        settings = resolve_settings(sim.scenario, self.robot_controller,
                                    self.group_controller, self.overrides)
        return (sim.scripted_robot_actions(controller=self.robot_controller,
                                           gains=settings.gains),
                sim.scripted_group_actions(controller=self.group_controller,
                                           gains=settings.group))

    def run(self, scenario: Scenario | str = "headon", seed: int | None = None,
            until: str = "passed", **scenario_kwargs: Any) -> dict:
        """Play one episode with ``make_sim`` and return its metrics summary."""
        return run_episode(self.make_sim(scenario, **scenario_kwargs), seed, until=until)


class HierarchicalPolicy(_ScriptedPolicy):
    """The paper's hierarchical congestion control: robots follow their group's ellipse
    with eq. (4), groups avoid each other with eq. (5)-(7)."""

    name = "hierarchical"
    robot_controller = "hierarchical"
    group_controller = "avoidance"


class LocalRepulsionPolicy(_ScriptedPolicy):
    """The paper's comparison: only local repulsive forces, each robot to its own goal;
    groups go straight to their goals (their abstractions are not used)."""

    name = "local_repulsion"
    robot_controller = "flat"
    group_controller = "straight"


class StraightGroupPolicy(_ScriptedPolicy):
    """Robots follow their ellipses (eq. (4)); groups go straight to their goals, without
    the avoidance of eq. (5)-(6)."""

    name = "straight_groups"
    robot_controller = "hierarchical"
    group_controller = "straight"


POLICIES: dict[str, type[_ScriptedPolicy]] = {
    p.name: p for p in (HierarchicalPolicy, LocalRepulsionPolicy, StraightGroupPolicy)
}
