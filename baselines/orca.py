"""ORCA (optimal reciprocal collision avoidance) as a robot-level baseline.

ORCA (van den Berg, Guy, Lin & Manocha, "Reciprocal n-body collision avoidance", 2011) is
the decentralised method a multi-robot engineer would pick instead of the paper's
hierarchy: every robot heads for its own goal and picks, each step, the velocity closest
to that preferred velocity that is collision-free for a time horizon, assuming that its
neighbours take half of the responsibility for each avoidance. There are no groups.

This module wraps the RVO2 library through ``pyrvo`` (``pip install 'swarm_envs[orca]'``).
Without it, ``ORCAPolicy`` raises an ImportError naming the extra.

How a step is computed (from the observations alone, like the scripted policies)
-------------------------------------------------------------------------------
ORCA for robot i needs only its own velocity and preferred velocity, and the relative
positions and velocities of its neighbours, which the robot observation holds
(``velocity``, ``goal``, ``neighbors``). All robots are evaluated in one RVO2 simulator:
robot i's scene (itself at a scene origin, its observed neighbours at their relative
positions with their velocities) is placed on a grid of scenes spaced so that no agent
sees another scene. Neighbour rows are passive RVO2 agents (no neighbours of their own,
so RVO2 does not solve for them); unused rows are parked between the scenes, out of
every robot's range. One ``do_step``
then gives every robot's ORCA velocity ``v_new``. This is exactly decentralised ORCA
with the observed neighbours (RVO2's answer for an agent depends only on its own state
and on its neighbours' positions, velocities and radii).

The preferred velocity points at the robot's own goal (the ``goal`` field: its start
offset carried to the group goal): ``clip(goal / goal_time, max_speed)``.

The env action from ``v_new`` (``SwarmEnv``'s action scaling):

- acceleration models (holonomic, unicycle's offset point): the acceleration that
  reaches ``v_new`` in one step, ``(v_new - v) / dt``, divided by ``max_accel``;
- kinematic model: the velocity itself, ``v_new / max_speed``;

in both cases with its norm clipped at 1 (so the env's per-component clip leaves it
unchanged and the robot model's norm cap gives the intended command).

Walls (the observation's ``walls`` field, where the env has one: ``n_wall_points``)
---------------------------------------------------------------------------------
Each observed wall point ``p`` (the nearest point of a solid, at distance ``d`` from the
robot, ``n`` the unit vector from ``p`` to the robot) is a static obstacle in the manner
of RVO2's obstacle lines (its ``Agent::computeNewVelocity``): the robot takes the whole
avoidance (no reciprocity) and the constraint is the half-plane of velocities

    v . n >= c,   c = -max(d - r_orca, 0) / time_horizon_obst

that do not reach the solid's tangent line at ``p`` within ``time_horizon_obst`` (for a
convex solid the tangent line at its nearest point bounds the whole solid, so the
half-plane keeps the robot off all of it; touching, ``c = 0``: no velocity into it).
That is RVO2's line for an obstacle edge seen face on (the projection on its cut-off
line); RVO2 adds obstacle lines only for obstacles it holds itself, as static polygons
built once, while here the walls come from each step's observations. So each wall point
is one more passive agent of the robot's scene, placed and sized each step so that
RVO2's ORCA line against it is exactly that half-plane: it moves with the robot's own
velocity (zero relative velocity, so RVO2 projects on its cut-off circle and the line's
normal is ``n``), at the distance ``D`` along ``-n`` with the combined radius ``R`` that
put the line at ``c``: ``D - R = 2 time_horizon (v . n - c)`` when ``v . n > c``, and
``R - D = 2 dt (c - v . n)`` (RVO2's collision branch) otherwise. Unlike RVO2's
obstacle lines, these lines can be relaxed with the neighbours' when the linear program
is infeasible (its ``linearProgram3`` keeps only its own obstacle lines hard); so the
new velocity is then projected onto each wall's half-plane (twice round the walls, a
loop over the W slots) before the speed cap, which keeps every ``c <= 0`` half-plane.

Limits: for the unicycle model, positions are the offset points the observations use,
not the body centres; ORCA sees at most ``n_neighbors`` neighbours and ``n_wall_points``
solids within the env's ``sensing_radius`` (RVO2 looks for obstacles within
``time_horizon_obst * max_speed + r_orca``: the default horizon of 1 s keeps that within
the sensing radius of every scenario).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from swarm_envs.env import SwarmEnv
    from swarm_envs.observations import ObservationLayout

__all__ = ["ORCA_EXTRA_HINT", "ORCAPolicy", "orca_available"]

#: How to get ORCA's dependency.
ORCA_EXTRA_HINT = ("ORCAPolicy needs the RVO2 bindings 'pyrvo': install the orca extra, "
                   "pip install 'swarm_envs[orca]' (or pip install pyrvo)")

_EPS = 1e-9


def _import_pyrvo() -> Any:
    try:
        import pyrvo
    except ImportError as exc:
        raise ImportError(ORCA_EXTRA_HINT) from exc
    return pyrvo


def orca_available() -> bool:
    """True when ``pyrvo`` can be imported (the ``orca`` extra is installed)."""
    try:
        _import_pyrvo()
    except ImportError:
        return False
    return True


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, cap / np.maximum(norm, _EPS))


class ORCAPolicy:
    """Robots steered by ORCA towards their own goals (RVO2 via ``pyrvo``).

    Build one for an environment with ``ORCAPolicy.for_env(env)``; call it with the
    observation dict (the leaderboard's protocol), or ``act_robots`` with (N, D) robot
    observations. It acts for robot agents only (on the ``both`` track combine it with a
    group policy; ``__call__`` leaves group agents to ``group_policy``).

    Parameters
    ----------
    robot_layout : the env's robot observation layout (``env.robot_layout``).
    radius : the robots' radius (m).
    max_speed : the robots' top speed (m/s).
    dt : the env's step (s); also RVO2's time step.
    velocity_input : True for the kinematic model (actions are velocities).
    action_scale : the env's ``robot_action_scale`` (``max_accel``, or ``max_speed`` for
        the kinematic model).
    neighbor_dist : RVO2's neighbour range (m); the env's ``sensing_radius``.
    time_horizon : ORCA's time horizon for other robots (s).
    time_horizon_obst : ORCA's time horizon for walls (s).
    walls : avoid the walls the observations hold (their ``walls`` field, if any); False
        ignores them (ORCA as without wall observations).
    safety_margin : ORCA's radius ``r_orca`` is ``radius * (1 + safety_margin)``.
    goal_time : the preferred velocity is ``clip(goal / goal_time, max_speed)`` (s).
    group_policy : callable for group agents on the ``both`` track (observation dict of
        the group agents to action dict); None leaves no group agents allowed.

    Raises
    ------
    ImportError
        If ``pyrvo`` is not installed (the message names the ``orca`` extra).
    """

    name = "orca"

    def __init__(
        self,
        robot_layout: ObservationLayout,
        *,
        radius: float,
        max_speed: float,
        dt: float,
        velocity_input: bool,
        action_scale: float,
        neighbor_dist: float,
        time_horizon: float = 1.0,
        time_horizon_obst: float = 1.0,
        walls: bool = True,
        safety_margin: float = 0.1,
        goal_time: float = 0.5,
        group_policy: Any = None,
    ) -> None:
        self._pyrvo = _import_pyrvo()
        for label, value in (("radius", radius), ("max_speed", max_speed), ("dt", dt),
                             ("action_scale", action_scale), ("neighbor_dist", neighbor_dist),
                             ("time_horizon", time_horizon), ("goal_time", goal_time),
                             ("time_horizon_obst", time_horizon_obst)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(safety_margin) and safety_margin >= 0):
            raise ValueError(f"safety_margin must be finite and >= 0, got {safety_margin!r}")
        if not isinstance(walls, (bool, np.bool_)):
            raise ValueError(f"walls must be True or False, got {walls!r}")
        self.robot_layout = robot_layout
        self.radius = float(radius)
        self.max_speed = float(max_speed)
        self.dt = float(dt)
        self.velocity_input = bool(velocity_input)
        self.action_scale = float(action_scale)
        self.neighbor_dist = float(neighbor_dist)
        self.time_horizon = float(time_horizon)
        self.time_horizon_obst = float(time_horizon_obst)
        self.safety_margin = float(safety_margin)
        self._rvo_radius = self.radius * (1.0 + self.safety_margin)
        self.goal_time = float(goal_time)
        self.group_policy = group_policy
        self.n_neighbors = int(robot_layout["neighbors"].shape[0])
        self.n_walls = (int(robot_layout["walls"].shape[0])
                        if walls and "walls" in robot_layout else 0)
        self._sim: Any = None
        self._n = -1

    @classmethod
    def for_env(cls, env: SwarmEnv, *, group_policy: Any = None, **params: Any) -> ORCAPolicy:
        """The policy for an environment: its robot radius, top speed, step, action
        scaling, observation layout and sensing radius (``**params`` overrides
        ``time_horizon``, ``time_horizon_obst``, ``walls``, ``safety_margin``,
        ``goal_time`` or ``neighbor_dist``).

        Raises
        ------
        ImportError
            If ``pyrvo`` is not installed.
        ValueError
            If the env has no robot agents (``control="groups"``).
        """
        _import_pyrvo()
        if env.control == "groups":
            raise ValueError("ORCAPolicy controls robots; the env's control is 'groups' "
                             "(use control='robots' or 'both')")
        sim = env.sim
        kwargs: dict[str, Any] = {
            "radius": float(sim.radius),
            "max_speed": float(sim.scenario.max_speed),
            "dt": float(sim.dt),
            "velocity_input": sim.model.input_kind == "velocity",
            "action_scale": float(env.robot_action_scale),
            "neighbor_dist": float(env.observer.sensing_radius),
        }
        kwargs.update(params)
        return cls(env.robot_layout, group_policy=group_policy, **kwargs)

    # ------------------------------------------------------------------ RVO2
    def _build(self, n: int) -> None:
        """An RVO2 simulator with one scene of ``1 + K + W`` agents per robot."""
        k, w = self.n_neighbors, self.n_walls
        rvo_radius = self._rvo_radius
        # a wall agent sits at most 2 r_orca + 2 time_horizon (max_speed + (range -
        # r_orca) / time_horizon_obst) from its robot (``_wall_agents``): the robot's
        # range covers it
        wall_reach = 2.0 * rvo_radius + 2.0 * self.time_horizon * (
            self.max_speed + max(self.neighbor_dist - rvo_radius, 0.0)
            / self.time_horizon_obst)
        self._range = self.neighbor_dist if w == 0 else max(self.neighbor_dist,
                                                            1.01 * wall_reach)
        extent = self.neighbor_dist if w == 0 else max(self.neighbor_dist, wall_reach)
        # neighbours are observed within the sensing radius of their robot; scenes are
        # spaced beyond both ranges (a power of two keeps the offsets exact in float32)
        reach = self._range + extent + 2.0 * rvo_radius
        self._spacing = 2.0 ** math.ceil(math.log2(2.0 * reach + 1.0))
        cols = max(1, math.ceil(math.sqrt(n)))
        idx = np.arange(n)
        self._origins = np.stack([(idx % cols) * self._spacing,
                                  (idx // cols) * self._spacing], axis=1).astype(np.float64)
        # unused neighbour rows wait half a diagonal off their scene, out of range of
        # every robot (each scene's own spot, so that RVO2's k-d tree stays balanced)
        self._parking = (self._origins + 0.5 * self._spacing).tolist()
        sim = self._pyrvo.RVOSimulator()
        sim.set_time_step(self.dt)
        for i in range(n):
            origin = (float(self._origins[i, 0]), float(self._origins[i, 1]))
            park = tuple(self._parking[i])
            # the robot: solves ORCA against up to K neighbours and W walls
            sim.add_agent(origin, self._range, k + w, self.time_horizon,
                          self.time_horizon, rvo_radius, self.max_speed, (0.0, 0.0))
            for _ in range(k + w):
                # passive neighbour and wall rows: no neighbours of their own
                sim.add_agent(park, self._range, 0, self.time_horizon,
                              self.time_horizon, rvo_radius, 2.0 * self.max_speed,
                              (0.0, 0.0))
        self._sim = sim
        self._n = n
        self._parked = np.ones((n, k + w), dtype=bool)

    def preferred_velocities(self, obs: np.ndarray) -> np.ndarray:
        """(N, 2) preferred velocities: towards each robot's own goal, capped at the top
        speed, slowing down within ``goal_time * max_speed`` of it."""
        goal = self.robot_layout.get(np.asarray(obs, dtype=np.float64), "goal")
        return _clip_norm(goal / self.goal_time, self.max_speed)

    def wall_constraints(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The walls' half-planes ``v . n >= c`` of each robot (the module docstring).

        Parameters
        ----------
        obs : (N, D) robot observations.

        Returns
        -------
        (N, W, 2) unit normals ``n`` (from the wall point to the robot), (N, W) offsets
        ``c <= 0`` (m/s) and (N, W) bool: the slot holds a wall (observed, at a nonzero
        distance). W is 0 when the policy uses no walls.
        """
        o = np.asarray(obs, dtype=np.float64)
        n = len(o)
        if self.n_walls == 0:
            return np.zeros((n, 0, 2)), np.zeros((n, 0)), np.zeros((n, 0), dtype=bool)
        walls = self.robot_layout.get(o, "walls")  # (N, W, 3): dx, dy, mask
        rel = walls[..., 0:2]
        dist = np.hypot(rel[..., 0], rel[..., 1])
        real = (walls[..., 2] > 0.5) & (dist > _EPS)
        normal = -rel / np.maximum(dist, _EPS)[..., None]
        normal[~real] = 0.0
        offset = -np.maximum(dist - self._rvo_radius, 0.0) / self.time_horizon_obst
        return normal, np.where(real, offset, 0.0), real

    def _wall_agents(self, velocity: np.ndarray, normal: np.ndarray, offset: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Where the wall agents go (relative to their robot, (N, W, 2)) and their radii
        (N, W), so that RVO2's ORCA line against each is ``v . n >= c``.

        The agent moves with the robot's velocity ``v``; against a neighbour at
        ``-D n`` with combined radius ``R`` and zero relative velocity RVO2 projects on the
        cut-off circle and gives the line ``v' . n >= v . n + (R - D) / (2 tau)`` when
        ``D > R``, ``v' . n >= v . n + (R - D) / (2 dt)`` otherwise (its collision case)."""
        r = self._rvo_radius
        vn = np.einsum("nwk,nk->nw", normal, velocity)
        free = vn > offset
        gap = 2.0 * self.time_horizon * (vn - offset)      # D - R, when free
        overlap = 2.0 * self.dt * (offset - vn)            # R - D, otherwise
        distance = np.where(free, 2.0 * r + gap, r)
        radius = np.where(free, r, np.maximum(overlap, 0.0))
        return -distance[..., None] * normal, radius

    def _load_scenes(self, o: np.ndarray, velocity: np.ndarray, normal: np.ndarray,
                     offset: np.ndarray, wall_real: np.ndarray) -> None:
        """Put every robot's scene into the RVO2 simulator: the robot, its observed
        neighbours and its wall agents (unused rows parked)."""
        n, k, w = len(o), self.n_neighbors, self.n_walls
        sim = self._sim
        pref = self.preferred_velocities(o)
        neighbors = self.robot_layout.get(o, "neighbors")  # (N, K, 6): dx, dy, dvx, dvy,
        real = neighbors[..., 5] > 0.5                       # same, mask
        rel = neighbors[..., 0:2]
        vel = velocity[:, None, :] + neighbors[..., 2:4]
        radii = np.full((n, k), self._rvo_radius)
        if w:
            wall_rel, wall_radii = self._wall_agents(velocity, normal, offset)
            real = np.concatenate([real, wall_real], axis=1)
            rel = np.concatenate([rel, wall_rel], axis=1)
            vel = np.concatenate([vel, np.broadcast_to(velocity[:, None, :], (n, w, 2))],
                                 axis=1)
            radii = np.concatenate([radii, wall_radii], axis=1)
        positions = (self._origins[:, None, :] + rel).tolist()
        neighbor_vel = vel.tolist()
        radius_rows = radii.tolist()
        origins = self._origins.tolist()
        vel_rows, pref_rows, real_rows = velocity.tolist(), pref.tolist(), real.tolist()
        parked = self._parked
        set_pos, set_vel = sim.set_agent_position, sim.set_agent_velocity
        set_radius = sim.set_agent_radius
        rows = k + w
        for i in range(n):
            base = i * (rows + 1)
            set_pos(base, origins[i])
            set_vel(base, vel_rows[i])
            sim.set_agent_pref_velocity(base, pref_rows[i])
            row_real = real_rows[i]
            for s in range(rows):
                agent = base + 1 + s
                if row_real[s]:
                    set_pos(agent, positions[i][s])
                    set_vel(agent, neighbor_vel[i][s])
                    if s >= k:
                        set_radius(agent, radius_rows[i][s])
                    parked[i, s] = False
                elif not parked[i, s]:
                    set_pos(agent, self._parking[i])
                    set_vel(agent, (0.0, 0.0))
                    parked[i, s] = True

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """ORCA's new velocity of each robot.

        Parameters
        ----------
        obs : (N, D) robot observations (``robot_layout``).

        Returns
        -------
        (N, 2) float64 collision-avoiding velocities, norm at most ``max_speed``, and
        within every observed wall's half-plane (``wall_constraints``).
        """
        lay = self.robot_layout
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != lay.size:
            raise ValueError(f"robot observations must have shape (n, {lay.size}), "
                             f"got {o.shape}")
        n, k, w = len(o), self.n_neighbors, self.n_walls
        if n == 0:
            return np.zeros((0, 2))
        if self._sim is None or n != self._n:
            self._build(n)
        velocity = lay.get(o, "velocity")
        normal, offset, wall_real = self.wall_constraints(o)
        self._load_scenes(o, velocity, normal, offset, wall_real)
        self._sim.do_step()
        get = self._sim.get_agent_velocity
        out = np.array([get(i * (k + w + 1)).to_tuple() for i in range(n)], dtype=np.float64)
        # RVO2 relaxes every agent line alike when its program is infeasible: the walls
        # are made hard again (a loop over the W slots, twice round)
        for _ in range(2 if w else 0):
            for s in range(w):
                short = np.maximum(offset[:, s] - np.einsum("nk,nk->n", out, normal[:, s]),
                                   0.0)
                out += short[:, None] * normal[:, s]
        # a cap that shrinks v keeps v . n >= c for c <= 0
        return _clip_norm(out, self.max_speed)

    def act_robots(self, obs: np.ndarray) -> np.ndarray:
        """Env actions of robots from their observations.

        Parameters
        ----------
        obs : (N, D) robot observations.

        Returns
        -------
        (N, 2) float64 actions with norm at most 1: ``(v_new - v) / dt / max_accel`` for
        the acceleration models, ``v_new / max_speed`` for the kinematic model.
        """
        v_new = self.velocities(obs)
        if self.velocity_input:
            command = v_new
        else:
            velocity = self.robot_layout.get(np.asarray(obs, dtype=np.float64), "velocity")
            command = (v_new - velocity) / self.dt
        return _clip_norm(command / self.action_scale, 1.0)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Batched face of the leaderboard protocol: ``act_robots`` as float32."""
        return self.act_robots(obs).astype(np.float32)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The leaderboard's policy protocol: agent name to observation in, agent name
        to float32 action out. Robot agents get ORCA; group agents (``both`` track) go to
        ``group_policy``."""
        robots = [a for a in observations if a.startswith("robot_")]
        others = [a for a in observations if not a.startswith("robot_")]
        actions: dict[str, np.ndarray] = {}
        if others:
            if self.group_policy is None:
                raise ValueError(f"ORCAPolicy acts for robot agents only; got {others[:3]} "
                                 "(give a group_policy for the other agents)")
            actions.update(self.group_policy({a: observations[a] for a in others}))
        if robots:
            rows = self.act(np.stack([observations[a] for a in robots]))
            actions.update(zip(robots, rows, strict=True))
        return {a: actions[a] for a in observations}

    def reset(self, seed: int | None = None) -> None:
        """Start of an episode (ORCA is stateless; the RVO2 scenes are rebuilt from each
        step's observations)."""
        if self.group_policy is not None and hasattr(self.group_policy, "reset"):
            self.group_policy.reset(seed)
