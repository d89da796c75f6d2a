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

Limits: the observations hold no static obstacles or walls, so ORCA does not avoid them
(the contacts slide or stall there, as for the other baselines); for the unicycle model,
positions are the offset points the observations use, not the body centres; ORCA sees
at most ``n_neighbors`` neighbours within the env's ``sensing_radius``.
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
    safety_margin : ORCA's radius is ``radius * (1 + safety_margin)``.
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
        safety_margin: float = 0.1,
        goal_time: float = 0.5,
        group_policy: Any = None,
    ) -> None:
        self._pyrvo = _import_pyrvo()
        for label, value in (("radius", radius), ("max_speed", max_speed), ("dt", dt),
                             ("action_scale", action_scale), ("neighbor_dist", neighbor_dist),
                             ("time_horizon", time_horizon), ("goal_time", goal_time)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(safety_margin) and safety_margin >= 0):
            raise ValueError(f"safety_margin must be finite and >= 0, got {safety_margin!r}")
        self.robot_layout = robot_layout
        self.radius = float(radius)
        self.max_speed = float(max_speed)
        self.dt = float(dt)
        self.velocity_input = bool(velocity_input)
        self.action_scale = float(action_scale)
        self.neighbor_dist = float(neighbor_dist)
        self.time_horizon = float(time_horizon)
        self.safety_margin = float(safety_margin)
        self.goal_time = float(goal_time)
        self.group_policy = group_policy
        self.n_neighbors = int(robot_layout.get(np.zeros((1, robot_layout.size)),
                                                "neighbors").shape[1])
        self._sim: Any = None
        self._n = -1

    @classmethod
    def for_env(cls, env: SwarmEnv, *, group_policy: Any = None, **params: Any) -> ORCAPolicy:
        """The policy for an environment: its robot radius, top speed, step, action
        scaling, observation layout and sensing radius (``**params`` overrides
        ``time_horizon``, ``safety_margin``, ``goal_time`` or ``neighbor_dist``).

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
        """An RVO2 simulator with one scene of ``K + 1`` agents per robot."""
        k = self.n_neighbors
        rvo_radius = self.radius * (1.0 + self.safety_margin)
        # neighbours are observed within the sensing radius of their robot; scenes are
        # spaced beyond both ranges (a power of two keeps the offsets exact in float32)
        reach = self.neighbor_dist + self.neighbor_dist + 2.0 * rvo_radius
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
            # the robot: solves ORCA against up to K neighbours
            sim.add_agent(origin, self.neighbor_dist, k, self.time_horizon,
                          self.time_horizon, rvo_radius, self.max_speed, (0.0, 0.0))
            for _ in range(k):
                # passive neighbour rows: no neighbours of their own
                sim.add_agent(park, self.neighbor_dist, 0, self.time_horizon,
                              self.time_horizon, rvo_radius, 2.0 * self.max_speed,
                              (0.0, 0.0))
        self._sim = sim
        self._n = n
        self._parked = np.ones((n, k), dtype=bool)

    def preferred_velocities(self, obs: np.ndarray) -> np.ndarray:
        """(N, 2) preferred velocities: towards each robot's own goal, capped at the top
        speed, slowing down within ``goal_time * max_speed`` of it."""
        goal = self.robot_layout.get(np.asarray(obs, dtype=np.float64), "goal")
        return _clip_norm(goal / self.goal_time, self.max_speed)

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """ORCA's new velocity of each robot.

        Parameters
        ----------
        obs : (N, D) robot observations (``robot_layout``).

        Returns
        -------
        (N, 2) float64 collision-avoiding velocities, norm at most ``max_speed``.
        """
        lay = self.robot_layout
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != lay.size:
            raise ValueError(f"robot observations must have shape (n, {lay.size}), "
                             f"got {o.shape}")
        n, k = len(o), self.n_neighbors
        if n == 0:
            return np.zeros((0, 2))
        if self._sim is None or n != self._n:
            self._build(n)
        sim = self._sim
        velocity = lay.get(o, "velocity")
        pref = self.preferred_velocities(o)
        neighbors = lay.get(o, "neighbors")  # (N, K, 6): dx, dy, dvx, dvy, same, mask
        real = neighbors[..., 5] > 0.5
        positions = (self._origins[:, None, :] + neighbors[..., 0:2]).tolist()
        neighbor_vel = (velocity[:, None, :] + neighbors[..., 2:4]).tolist()
        origins = self._origins.tolist()
        vel_rows, pref_rows, real_rows = velocity.tolist(), pref.tolist(), real.tolist()
        parked = self._parked
        set_pos, set_vel = sim.set_agent_position, sim.set_agent_velocity
        for i in range(n):
            base = i * (k + 1)
            set_pos(base, origins[i])
            set_vel(base, vel_rows[i])
            sim.set_agent_pref_velocity(base, pref_rows[i])
            row_real = real_rows[i]
            for s in range(k):
                agent = base + 1 + s
                if row_real[s]:
                    set_pos(agent, positions[i][s])
                    set_vel(agent, neighbor_vel[i][s])
                    parked[i, s] = False
                elif not parked[i, s]:
                    set_pos(agent, self._parking[i])
                    set_vel(agent, (0.0, 0.0))
                    parked[i, s] = True
        sim.do_step()
        get = sim.get_agent_velocity
        out = np.array([get(i * (k + 1)).to_tuple() for i in range(n)], dtype=np.float64)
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
