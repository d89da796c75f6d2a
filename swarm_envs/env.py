"""The PettingZoo face of ``swarm_envs``: a ``ParallelEnv`` over ``SwarmSim``.

``parallel_env(scenario, control, **kwargs)`` builds the parallel environment, ``env(...)``
its AEC form (``parallel_to_aec`` with PettingZoo's order enforcing and an immediate
per-agent action check). ``register_environments()`` registers every scenario as
``swarm_envs/<scenario>-v1`` (``scenarios.env_id``) in PettingZoo's registries (both
``"parallel"`` and ``"aec"``); ``import swarm_envs`` does it, after which
``pettingzoo.make("parallel", "swarm_envs/headon-v1", n_robots=20)`` works.

The dict face is kept thin: it is the batched array face (``swarm_envs.batched``) with
one world. Actions are validated and stacked into one (N, 2) / (G, 2) array in a fixed
agent order, the world steps once, and the observation, reward and info dicts are built
from pre-sliced rows of (N, D) / (G, D) arrays.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gc
from collections.abc import Iterator, Mapping
from operator import attrgetter
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
from gymnasium import spaces
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import BaseWrapper, OrderEnforcingWrapper

from swarm_envs import rewards as rw
from swarm_envs.batched import CONTROL_MODES, BatchedSwarmEnv, clip_unit_box
from swarm_envs.control import SHAPE_LIMITS
from swarm_envs.scenarios import SCENARIOS, Scenario, env_id
from swarm_envs.sim import action_array, check_seed

__all__ = [
    "CONTROL_MODES",
    "SHAPE_LIMITS",
    "SwarmEnv",
    "clip_unit_box",
    "env",
    "parallel_env",
    "register_environments",
]

_NUMERIC_KINDS = frozenset("fiu")
#: The action spaces' dtype, the one a well-behaved policy hands in.
_ACTION_DTYPE = np.dtype(np.float32)


@dataclasses.dataclass(frozen=True)
class ArrayStep:
    """What ``SwarmEnv.step_arrays`` returns. Arrays of a kind that is not an agent of the
    env are None."""

    robot_obs: np.ndarray | None
    group_obs: np.ndarray | None
    robot_rewards: np.ndarray | None
    group_rewards: np.ndarray | None
    robot_terms: np.ndarray | None
    group_terms: np.ndarray | None
    metrics: dict[str, float]
    terminated: bool
    truncated: bool
    summary: dict | None

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


def _action_error(agent: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as an array of ``shape`` with a real numeric dtype, or a clear error
    naming ``agent``."""
    if value is None:
        raise ValueError(f"action for agent {agent!r} is None; a live agent must act "
                         f"(an array of shape {shape})")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged sequences and the like
        raise ValueError(f"action for agent {agent!r} is not an array of shape {shape}: "
                         f"{value!r}") from exc
    if arr.dtype.kind not in _NUMERIC_KINDS:
        raise TypeError(f"action for agent {agent!r} must hold real numbers (float or int), "
                        f"got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"action for agent {agent!r} must have shape {shape}, "
                         f"got {arr.shape}")
    return arr


def _clipped(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as a new float64 array of ``shape``, clipped to [-1, 1]: a TypeError for
    anything but real numbers (bool included), a ValueError for a wrong shape or a
    non-finite entry, each naming ``name``."""
    return clip_unit_box(action_array(name, value, shape))


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused for the block (if it was running).

    A step hands out a few dicts per agent: at N = 10,000 some 20,000 new containers,
    which set off about 28 young-generation collections per step while they are built;
    each promotes the dicts built so far (alive), and the promoted ones soon set off full
    collections that walk every tracked object of the process, pymunk's bodies and
    shapes included: 15.6 of 55 to 59 ms per step, measured. Paused, the count of new
    containers is paid back when the previous step's dicts are freed, so collections
    hardly ever start (nothing is lost: cycles left are collected at the next one).
    Another thread that stops the collector meanwhile finds it running again afterwards
    (the collector's switch is process-wide).
    """
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _space_per_agent(agents: list[str], kind_of: Mapping[str, str],
                     templates: Mapping[str, spaces.Box]) -> dict[str, spaces.Box]:
    """One space per agent, a shallow copy of its kind's template: each agent's space
    seeds and samples on its own generator (the bounds arrays are shared and never
    written), at a few microseconds per agent where building a ``Box`` takes some 150."""
    return {agent: copy.copy(templates[kind_of[agent]]) for agent in agents}


def _term_dicts(names: tuple[str, ...], rows: list[list[float]]) -> list[dict[str, float]]:
    """One ``{term: value}`` dict per row; dict displays for the env's fixed term tuples
    (about twice as fast as ``dict(zip(names, row))`` per agent)."""
    if len(names) == 5:
        a, b, c, d, e = names
        return [{a: w, b: x, c: y, d: z, e: v} for w, x, y, z, v in rows]
    if len(names) == 4:
        a, b, c, d = names
        return [{a: w, b: x, c: y, d: z} for w, x, y, z in rows]
    return [dict(zip(names, row, strict=True)) for row in rows]


class SwarmEnv(pettingzoo.ParallelEnv):
    """Robot-swarm navigation under congestion (Santos & Chaimowicz, IROS 2011).

    Description
    -----------
    Robots (pymunk circles with real contacts) split into groups must each reach their
    group's goal; each group is abstracted as an ellipse ``a_j = (mu, theta, s, t)``.
    Depending on ``control``, the agents are the robots (``robot_<i>``: the groups' ellipses
    follow the paper's group controller, eq. (5)-(7)), the groups (``group_<j>``, the
    high-level agents: the robots follow their ellipse with eq. (4)), or both at once,
    each kind with its own spaces. The agent set is fixed for the episode.

    Observation Space
    -----------------
    ``Box(low, high, (D,), float32)``, fixed size and local (see ``swarm_envs.observations``
    for the layouts as tables, and ``env.robot_layout`` / ``env.group_layout`` to read
    fields by name). All vectors are world-frame differences (translation invariant), in
    metres and m/s; values are clipped into the bounds (lengths to twice the arena
    diagonal, velocities to four times the top speed). With K = ``n_neighbors`` (8),
    M = ``n_nearby_groups`` (3) and W = ``n_wall_points`` (``"auto"``: 0 in a scene
    without obstacles, 4 in one with them):

    ===============  =========  ========================================================
    robot field      shape      content
    ===============  =========  ========================================================
    velocity         (2,)       its control point's velocity
    pos_in_group     (2,)       itself - its group's centre
    group_shape      (4,)       own group cos theta, sin theta, s, t
    group_velocity   (2,)       own group's velocity
    goal             (2,)       own goal - itself
    group_goal       (2,)       group goal - itself
    heading          (2,)       cos, sin of its heading
    neighbors        (K, 6)     nearest robots within ``sensing_radius``: dx, dy, dvx, dvy,
                                same_group, mask (0 for padding)
    nearby_groups    (M, 9)     other groups, nearest border first: dx, dy, cos, sin, s, t,
                                vx, vy, mask
    walls (W > 0)    (W, 3)     the nearest point of each solid (obstacle polygon or arena
                                wall), the W nearest within ``sensing_radius``, nearest
                                first: dx, dy (point - itself), mask (0 for padding)
    ===============  =========  ========================================================

    Robot D = 16 + 6 K + 9 M + 3 W (91 without walls, 103 with 4). Group D = 11 + 9 M +
    4 W (38, or 54):

    ===============  =========  ========================================================
    group field      shape      content
    ===============  =========  ========================================================
    goal             (2,)       goal - centre
    velocity         (2,)       group velocity
    shape            (4,)       cos theta, sin theta, s, t
    nearby_groups    (M, 9)     other groups, nearest centre first: dx, dy, cos, sin, s,
                                t, vx, vy, mask
    robots           (3,)       fraction of its robots inside its ellipse, their mean
                                radial distance to its border (m), fraction at goal
    walls (W > 0)    (W, 4)     the W solids nearest its border by radial distance phi:
                                dx, dy (the solid's point of least phi - centre), phi
                                (m, negative where the solid enters the ellipse), mask
    ===============  =========  ========================================================

    Action Space
    ------------
    ``Box(-1, 1, (2,), float32)`` for every agent, scaled to the model's limits:

    - robot: the commanded acceleration ``a * max_accel`` (holonomic and unicycle models;
      for the unicycle it is the acceleration of its offset point), or the commanded
      velocity ``a * max_speed`` for the kinematic model; the robot model then caps the
      norm (``|u| <= max_accel`` or ``max_speed``);
    - group: the acceleration of its centre ``a * group.max_accel`` (norm-capped at
      ``max_accel``; the group's speed is capped at ``speed_ratio * max_speed``, times
      ``catch_up`` while one of its robots is outside its ellipse).
      With ``shape_control=True`` group actions are ``(5,)``: ``(ax, ay, rotation,
      stretch_s, stretch_t)``, the last three changing theta at up to
      ``SHAPE_LIMITS["rotation_rate"]`` rad/s and each semi-axis by up to
      ``strain_rate`` per second (exponentially), within ``[min_factor, max_factor]`` of
      its value at reset and an area of at least ``min_area_factor`` of the reset area
      (expansion, contraction and rotation: the paper's future work).
      The arena confines driven groups (``GroupGains.confine``): an ellipse that reaches
      past a wall is squashed along the wall's normal, to half its extent
      (``confine_squash``), before its centre is held; the observations show the
      squashed ellipse, shape actions act on the group's own (``SwarmSim.free_ellipses``).
      Robots outside their own ellipse at a wall feel its pull alone while groups are
      driven (``HierarchicalGains.release="walls"``; docs/design.md sections 4.5, 5.5).

    Finite out-of-range actions are clipped to ``[-1, 1]``. NaN or infinite values, wrong
    shapes, non-numeric dtypes (bool, str, object), unknown agent names and missing
    agents raise an error naming the culprit; the whole action dict is checked before
    anything changes.

    Rewards
    -------
    A weighted sum of terms (``swarm_envs.rewards``); weights are set with
    ``reward_weights={...}`` (defaults in ``rewards.DEFAULT_WEIGHTS``):

    - robots: ``progress`` (m towards its own goal this step, +1.0), ``contact`` (robot
      contacts begun this step involving it, -0.5), ``stall`` (slower than 10 % of top
      speed and not at goal, -0.01), ``arrival`` (first step at its goal, +2.0), ``time``
      (1 while not at its goal, 0.0);
    - groups: ``group_progress`` (m of the centre towards the goal, +1.0), ``overlap``
      (intersection area with other groups times dt, m^2 s, -0.05), ``robot_mean`` (mean
      reward of its robots, +1.0), ``group_time`` (1 while one of its robots is not at
      its goal, 0.0).

    Contacts are the world's robot pairs in contact after the step (a pair counts when it
    starts touching; under ``contact="stall"`` a pair also counts when one robot's move
    was blocked by the other), the same pairs the metrics count.

    ``infos[agent]["reward_terms"]`` holds the agent's unweighted terms,
    ``infos[agent]["metrics"]`` the step's congestion metrics (``metrics.STEP_KEYS``; one
    dict shared by all agents), and at the end of the episode
    ``infos[agent]["episode_metrics"]`` the episode's ``SwarmSim.summary()`` (shared), with
    undefined values (NaN there, e.g. ``throughput`` with fewer than two arrivals) as
    ``None``.

    Starting State
    --------------
    Each group's robots are drawn from a normal distribution over its start area without
    overlaps (``scenarios.place_robots``), at rest, facing their group's goal; each
    group's ellipse is computed from its robots (Belta & Kumar), so that every robot
    starts inside by ``scenarios.ABSTRACTION_MARGIN_RADII`` (2.2) robot radii. ``reset(seed=s)``
    places the robots exactly as ``SwarmSim.reset(s)``; ``reset()`` without a seed
    continues the chain of episode seeds from the last seed (``batched.episode_seed``:
    episode k after ``reset(seed=s)`` uses ``episode_seed(s, k)``).

    Episode End
    -----------
    Termination when every robot is inside its group's goal region (``SimStep.terminated``;
    every group is at its goal); truncation after ``max_cycles`` steps (the scenario's
    default unless given). All agents end together: after the final step
    ``env.agents`` is empty and ``step`` raises until ``reset``.

    Arguments
    ---------
    scenario : a name of ``swarm_envs.SCENARIOS`` (headon, crossing, epuck, shared_goal,
        bottleneck, scale, corridor, cross_corridors) or a ``Scenario``.
    control : ``"robots"``, ``"groups"`` or ``"both"``.
    max_cycles : steps before truncation (default: the scenario's).
    render_mode : None, ``"rgb_array"`` or ``"human"``.
    n_neighbors, n_nearby_groups : K and M of the observations (8 and 3).
    sensing_radius : neighbour range (m), also the robots' wall range; default the robot
        controller's repulsion range ``delta + 2 r``.
    n_wall_points : W, the wall slots of both observations: an integer >= 0, or
        ``"auto"`` (the default): 0 when the scene has no obstacle besides the arena's
        walls (headon, crossing, epuck, shared_goal, scale: their spaces stay as
        without walls), 4 when it has (bottleneck, corridor, cross_corridors).
    reward_weights : dict of term name to weight, updating the defaults.
    shape_control : add group shape actions (needs group agents).
    robot_controller, group_controller : the scripted level that is not controlled
        (``"hierarchical"`` / ``"flat"`` and ``"avoidance"`` / ``"straight"``).
    hierarchical, group, flat : gain overrides for ``SwarmSim``.
    **scenario_kwargs : keyword arguments of the scenario (``n_robots``, ``n_groups``,
        ``robot_model``, ``contact``, ...), validated by the scenario.

    Version History
    ---------------
    v0: initial release.
    v1: under sliding contacts the scenarios' groups slow to 0.8 of their speed cap while
    one of their robots is outside their ellipse (``GroupGains.catch_up``; off in v0), so
    that robots that fall behind catch up: trajectories change from the first step at
    which a robot is outside its ellipse. Under ``stall`` contacts nothing changed.
    """

    metadata: dict[str, Any] = {
        "name": env_id("headon"),
        "render_modes": ["rgb_array", "human"],
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario = "headon",
        control: str = "robots",
        *,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        n_neighbors: int = 8,
        n_nearby_groups: int = 3,
        sensing_radius: float | None = None,
        n_wall_points: int | str = "auto",
        reward_weights: Mapping[str, float] | None = None,
        shape_control: bool = False,
        robot_controller: str = "hierarchical",
        group_controller: str = "avoidance",
        hierarchical: Any = None,
        group: Any = None,
        flat: Any = None,
        **scenario_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: None, "
                             f"{', '.join(self.metadata['render_modes'])}")
        if isinstance(scenario, str) and scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")
        core = BatchedSwarmEnv(
            scenario, control, None, max_cycles=max_cycles, n_neighbors=n_neighbors,
            n_nearby_groups=n_nearby_groups, sensing_radius=sensing_radius,
            n_wall_points=n_wall_points, reward_weights=reward_weights,
            shape_control=shape_control,
            robot_controller=robot_controller, group_controller=group_controller,
            hierarchical=hierarchical, group=group, flat=flat, **scenario_kwargs)
        self._core = core
        self.sim = core.sim
        self.scenario = core.scenario
        self.control = control
        self.render_mode = render_mode
        self.shape_control = core.shape_control
        self.reward_weights = core.reward_weights
        self.metadata = {**type(self).metadata, "name": env_id(self.scenario.name)}
        self.observer = core.observer
        self.robot_layout = core.robot_layout
        self.group_layout = core.group_layout
        self.robot_action_scale = core.robot_action_scale
        self.group_action_scale = core.group_action_scale

        self.n_robots, self.n_groups = core.n_robots, core.n_groups
        self.robot_agents: list[str] = [f"robot_{i}" for i in range(self.n_robots)]
        self.group_agents: list[str] = [f"group_{j}" for j in range(self.n_groups)]
        self._robots_act = control in ("robots", "both")
        self._groups_act = control in ("groups", "both")
        self.possible_agents: list[str] = ((self.robot_agents if self._robots_act else [])
                                           + (self.group_agents if self._groups_act else []))
        self._agent_kind = {**dict.fromkeys(self.robot_agents, "robot"),
                            **dict.fromkeys(self.group_agents, "group")}
        self._possible_set = frozenset(self.possible_agents)
        self.agents: list[str] = []
        self._group_action_dim = core.group_action_dim
        self._action_shape = {"robot": (2,), "group": (self._group_action_dim,)}
        self.observation_spaces: dict[str, spaces.Box] = _space_per_agent(
            self.possible_agents, self._agent_kind,
            {"robot": core.observation_spaces["robots"],
             "group": core.observation_spaces["groups"]})
        self.action_spaces: dict[str, spaces.Box] = _space_per_agent(
            self.possible_agents, self._agent_kind,
            {"robot": core.action_spaces["robots"], "group": core.action_spaces["groups"]})
        self._renderer: Any = None
        self._has_reset = False
        self.state_space = self._make_state_space()

    @property
    def max_cycles(self) -> int:
        """Steps before truncation (an integer >= 1; settable)."""
        return self._core.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: object) -> None:
        self._core.max_cycles = value

    # ------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space: ``observation_spaces[agent]``."""
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise KeyError(self._unknown_agent(agent)) from None

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space: ``action_spaces[agent]``."""
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise KeyError(self._unknown_agent(agent)) from None

    def _unknown_agent(self, agent: object) -> str:
        return f"unknown agent {agent!r}; this env's agents are {self._agent_summary()}"

    def _agent_summary(self) -> str:
        parts = []
        if self._robots_act:
            parts.append(f"robot_0 .. robot_{self.n_robots - 1}")
        if self._groups_act:
            parts.append(f"group_0 .. group_{self.n_groups - 1}")
        return " and ".join(parts)

    # -------------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``options`` is accepted and ignored. The infos hold each
        agent's ``reward_terms`` (zeros) and the start state's ``metrics``, the keys of
        the step infos.

        ``seed`` gives the same start as ``SwarmSim.reset(seed)``; without one, the
        episode's seed continues the chain of the last seed (``batched.episode_seed``;
        fresh entropy if there never was one).
        """
        if seed is not None:
            seed = check_seed(seed)
        obs, info = self._core.reset(seed)
        self.agents = list(self.possible_agents)
        self._has_reset = True
        # the step infos' keys with the start state's values (libraries that build their
        # info spec from the reset keep every step's infos)
        metrics = {k: float(v[0]) for k, v in info["metrics"].items()}
        infos: dict[str, dict[str, Any]] = {}
        for names, terms in ((self.robot_agents if self._robots_act else [], rw.ROBOT_TERMS),
                             (self.group_agents if self._groups_act else [], rw.GROUP_TERMS)):
            zeros = dict.fromkeys(terms, 0.0)
            infos.update({a: {"reward_terms": dict(zeros), "metrics": metrics} for a in names})
        return self._obs_dict(obs), infos

    def _obs_dict(self, obs: Any) -> dict[str, np.ndarray]:
        per_kind = obs if isinstance(obs, dict) else {self._core.kinds[0]: obs}
        out: dict[str, np.ndarray] = {}
        if self._robots_act:
            out.update(zip(self.robot_agents, per_kind["robots"][0], strict=True))
        if self._groups_act:
            out.update(zip(self.group_agents, per_kind["groups"][0], strict=True))
        return out

    # --------------------------------------------------------------------- step
    def check_action(self, agent: str, action: object) -> np.ndarray:
        """Validate one agent's action without stepping; returns it clipped to [-1, 1] as
        float64. Raises ValueError or TypeError naming the agent."""
        if agent not in self._possible_set:
            raise ValueError(f"unknown agent {agent!r}; this env's agents are "
                             f"{self._agent_summary()}")
        # every agent is live until the episode ends for all of them at once (a set test,
        # not a scan of the list: the AEC face checks every agent's action)
        if not self.agents:
            raise ValueError(f"agent {agent!r} is not live (the episode has ended; call "
                             f"reset())")
        arr = _action_error(agent, action, self._action_shape[self._agent_kind[agent]])
        arr = arr.astype(np.float64)
        if not np.isfinite(arr).all():
            raise ValueError(f"action for agent {agent!r} is not finite: {arr.tolist()}")
        return clip_unit_box(arr)

    def _stack(self, names: list[str], actions: Mapping[str, object], shape: tuple[int, ...]
               ) -> np.ndarray:
        """The actions of ``names`` as one (n, d) float64 array clipped to [-1, 1]."""
        values = list(map(actions.__getitem__, names))
        arr = None
        # The usual case, every action an ndarray of the space's dtype: one stacking call
        # (which also rejects any other shape) instead of a check per agent.
        if set(map(type, values)) == {np.ndarray} and set(
                map(attrgetter("dtype"), values)) == {_ACTION_DTYPE}:
            try:
                # stacked in float32 (exact), then widened: cheaper than stacking to float64
                arr = np.array(values).astype(np.float64)
            except ValueError:  # ragged shapes: the per-agent check names the culprit
                arr = None
            if arr is not None and arr.shape != (len(names), *shape):
                arr = None
        if arr is None:
            for j, v in enumerate(values):
                if type(v) is not np.ndarray or v.shape != shape or v.dtype.kind not in "fiu":
                    values[j] = _action_error(names[j], v, shape)
            arr = np.array(values, dtype=np.float64)
        if not np.isfinite(arr).all():
            row = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise ValueError(f"action for agent {names[row]!r} is not finite: "
                             f"{arr[row].tolist()}")
        return clip_unit_box(arr)

    def _parse_actions(self, actions: Mapping[str, object]
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict of agent name to action, got "
                            f"{type(actions).__name__}")
        # live agents are all the possible agents (they end together), so a dict of the
        # right length holding only known names holds every agent
        if len(actions) != len(self.agents) or not self._possible_set.issuperset(actions):
            unknown = [a for a in actions if a not in self._possible_set]
            if unknown:
                shown = ", ".join(repr(a) for a in unknown[:5])
                raise ValueError(f"unknown agent(s) in actions: {shown}"
                                 f"{' ...' if len(unknown) > 5 else ''}; this env's agents "
                                 f"are {self._agent_summary()}")
            missing = [a for a in self.agents if a not in actions]
            shown = ", ".join(repr(a) for a in missing[:5])
            raise ValueError(f"actions missing for agent(s) {shown}"
                             f"{f' and {len(missing) - 5} more' if len(missing) > 5 else ''}"
                             "; every live agent must act every step")
        robot = (self._stack(self.robot_agents, actions, (2,)) if self._robots_act
                 else None)
        group = (self._stack(self.group_agents, actions, (self._group_action_dim,))
                 if self._groups_act else None)
        return robot, group

    def step(self, actions: Mapping[str, object]) -> tuple[
            dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        """Apply every live agent's action for one step of ``dt``.

        The whole dict is validated first; a bad action raises (naming the agent) and
        leaves the environment as it was. Python's cyclic garbage collector is paused
        while the returned dicts are built (and resumed, if it was running; see
        ``_gc_paused``).
        """
        self._check_live()
        robot_a, group_a = self._parse_actions(actions)
        names = self.agents  # the step's agents (an episode's end empties self.agents)
        out = self._step_checked(robot_a, group_a)
        with _gc_paused():
            return self._step_dicts(out, names)

    def _check_live(self) -> None:
        if not self._has_reset:
            raise RuntimeError("reset() must be called before step()")
        if not self.agents:
            raise RuntimeError("the episode has ended (every agent is done); call reset()")

    def _step_dicts(self, out: ArrayStep, names: list[str]) -> tuple[
            dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        """The five dicts :meth:`step` returns for the agents ``names``, from the step's
        arrays ``out``."""
        if self._robots_act and not self._groups_act:
            # one kind of agent: build each dict at once, no merging
            obs = dict(zip(self.robot_agents, out.robot_obs, strict=True))
            rewards = dict(zip(self.robot_agents, out.robot_rewards.tolist(), strict=True))
            infos = self._infos(self.robot_agents, rw.ROBOT_TERMS, out.robot_terms,
                                out.metrics, out.summary)
        else:
            rewards: dict[str, float] = {}
            infos: dict[str, dict[str, Any]] = {}
            obs: dict[str, np.ndarray] = {}
            if self._robots_act:
                rewards.update(zip(self.robot_agents, out.robot_rewards.tolist(), strict=True))
                infos.update(self._infos(self.robot_agents, rw.ROBOT_TERMS, out.robot_terms,
                                         out.metrics, out.summary))
                obs.update(zip(self.robot_agents, out.robot_obs, strict=True))
            if self._groups_act:
                rewards.update(zip(self.group_agents, out.group_rewards.tolist(), strict=True))
                infos.update(self._infos(self.group_agents, rw.GROUP_TERMS, out.group_terms,
                                         out.metrics, out.summary))
                obs.update(zip(self.group_agents, out.group_obs, strict=True))
        terminations = dict.fromkeys(names, out.terminated)
        # the usual step: both all False, and a dict copy is cheaper than a second build
        truncations = (terminations.copy() if out.truncated == out.terminated
                       else dict.fromkeys(names, out.truncated))
        return obs, rewards, terminations, truncations, infos

    def step_arrays(self, robot_actions: np.ndarray | None = None,
                    group_actions: np.ndarray | None = None) -> ArrayStep:
        """One step with arrays: the array path under ``step``.

        Parameters
        ----------
        robot_actions : (N, 2) env actions of every robot, in agent order; given exactly
            when robots are agents.
        group_actions : (G, 2) (or (G, 5) with shape control) env actions of every group.

        Actions are validated as in :meth:`step` (real numbers, finite, the right shape; a
        bad array raises, naming the argument and row, and changes nothing) and clipped
        to [-1, 1].

        Returns
        -------
        ArrayStep with the observations, rewards and reward terms of each kind that acts,
        the step's metrics and, at the end of the episode, its summary.
        """
        self._check_live()
        if (robot_actions is None) == self._robots_act or \
                (group_actions is None) == self._groups_act:
            raise ValueError(f"control={self.control!r} needs actions for exactly its agents")
        if robot_actions is not None:
            robot_actions = _clipped("robot_actions", robot_actions, (self.n_robots, 2))
        if group_actions is not None:
            group_actions = _clipped("group_actions", group_actions,
                                     (self.n_groups, self._group_action_dim))
        return self._step_checked(robot_actions, group_actions)

    def _step_checked(self, robot_actions: np.ndarray | None,
                      group_actions: np.ndarray | None) -> ArrayStep:
        """One step on actions already validated and clipped (float64 arrays)."""
        acts = {}
        if robot_actions is not None:
            acts["robots"] = robot_actions
        if group_actions is not None:
            acts["groups"] = group_actions
        obs, rewards, terminated, truncated, info = self._core.step(acts, check=False)
        kinds = self._core.kinds
        if len(kinds) == 1:
            obs, rewards = {kinds[0]: obs}, {kinds[0]: rewards}
            terms = {kinds[0]: info["reward_terms"]}
        else:
            terms = info["reward_terms"]

        def first(table: dict, kind: str) -> np.ndarray | None:
            return table[kind][0] if kind in table else None

        ended = bool(info["ended"][0])
        if ended:
            self.agents = []
        return ArrayStep(first(obs, "robots"), first(obs, "groups"),
                         first(rewards, "robots"), first(rewards, "groups"),
                         first(terms, "robots"), first(terms, "groups"),
                         {k: float(v[0]) for k, v in info["metrics"].items()},
                         bool(terminated[0]), bool(truncated[0]),
                         info["episode_metrics"][0])

    @staticmethod
    def _infos(names: list[str], term_names: tuple[str, ...], terms: np.ndarray,
               metrics: dict[str, float], summary: dict | None) -> dict[str, dict]:
        # one comprehension over the term columns builds each agent's dicts at once
        cols = terms.T.tolist()
        if len(term_names) == 5 and summary is None:
            a, b, c, d, e = term_names
            return {name: {"reward_terms": {a: w, b: x, c: y, d: z, e: v}, "metrics": metrics}
                    for name, w, x, y, z, v in zip(names, *cols, strict=True)}
        if len(term_names) == 4 and summary is None:
            a, b, c, d = term_names
            return {name: {"reward_terms": {a: w, b: x, c: y, d: z}, "metrics": metrics}
                    for name, w, x, y, z in zip(names, *cols, strict=True)}
        term_dicts = _term_dicts(term_names, terms.tolist())
        if summary is None:
            per_agent = [{"reward_terms": rt, "metrics": metrics} for rt in term_dicts]
        else:
            per_agent = [{"reward_terms": rt, "metrics": metrics, "episode_metrics": summary}
                         for rt in term_dicts]
        return dict(zip(names, per_agent, strict=True))

    # ------------------------------------------------------------ array faces
    def robot_observations(self) -> np.ndarray:
        """(N, D) float32 observations of every robot now (robot agents or not)."""
        return self.observer.robots(self.sim)

    def group_observations(self) -> np.ndarray:
        """(G, D) float32 observations of every group now (group agents or not)."""
        return self.observer.groups(self.sim)

    # -------------------------------------------------------------------- state
    def _make_state_space(self) -> spaces.Box:
        n, g = self.n_robots, self.n_groups
        xmin, ymin, xmax, ymax = self.scenario.arena
        reach = max(abs(xmin), abs(ymin), abs(xmax), abs(ymax)) + self.observer.length_bound
        v, length = self.observer.speed_bound, self.observer.length_bound
        per_robot = [reach, reach, v, v, 1.0, 1.0]
        per_group_high = [reach, reach, 1.0, 1.0, length, length, v, v, reach, reach]
        per_group_low = [-reach, -reach, -1.0, -1.0, 0.0, 0.0, -v, -v, -reach, -reach]
        high = np.concatenate([np.tile(per_robot, n), np.tile(per_group_high, g)])
        low = np.concatenate([-np.tile(per_robot, n), np.tile(per_group_low, g)])
        return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    def state(self) -> np.ndarray:
        """Global state for centralised critics, float32: per robot ``x, y, vx, vy, cos,
        sin`` (heading), then per group ``x, y, cos, sin`` (theta), ``s, t, vx, vy`` and its
        goal ``x, y``; absolute world coordinates, clipped into ``state_space``."""
        if not self._has_reset:
            raise RuntimeError("reset() must be called before state()")
        sim = self.sim
        h = sim.headings
        robots = np.column_stack([sim.positions, sim.velocities, np.cos(h), np.sin(h)])
        e = sim.ellipses
        groups = np.column_stack([e[:, :2], np.cos(e[:, 2]), np.sin(e[:, 2]), e[:, 3:5],
                                  sim.group_velocities, sim.group_goals])
        out = np.concatenate([robots.ravel(), groups.ravel()]).astype(np.float32)
        return np.clip(out, self.state_space.low, self.state_space.high, out=out)

    # ------------------------------------------------------------------- render
    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Draw the current state with ``swarm_envs.render.Renderer``: an (H, W, 3) uint8
        frame in ``"rgb_array"`` mode, a window in ``"human"`` mode (returns None).

        ``mode`` is accepted for wrappers that pass one (RLlib's PettingZoo wrappers call
        ``render(self.render_mode)``, None unless set): None or the env's own
        ``render_mode``; the mode is fixed when the env is built."""
        if mode is not None and mode != self.render_mode:
            raise ValueError(f"render(mode={mode!r}) on an env built with render_mode="
                             f"{self.render_mode!r}; the mode is fixed at construction")
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass "
                                  "render_mode='rgb_array' or 'human' to the env")
            return None
        if not self._has_reset:
            raise RuntimeError("reset() must be called before render()")
        if self._renderer is None:
            try:
                from swarm_envs.render import Renderer
            except ImportError as exc:
                raise NotImplementedError(
                    "rendering needs swarm_envs.render and pygame-ce "
                    "(pip install 'swarm_envs[render]')") from exc
            self._renderer = Renderer(render_fps=self.metadata["render_fps"],
                                      caption=self.metadata["name"])
        return self._renderer.render(self.sim, self.render_mode)

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        # A copy or pickle carries the whole episode state (``World`` pickles its pymunk
        # space); the renderer holds a pygame surface or window, so a copy draws with a
        # renderer of its own, made at its first ``render()``.
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __repr__(self) -> str:
        return (f"SwarmEnv({self.scenario.name!r}, control={self.control!r}, "
                f"n_robots={self.n_robots}, n_groups={self.n_groups})")


class ActionCheckWrapper(BaseWrapper):
    """AEC wrapper that validates each action when it is given (the parallel env only
    sees the actions at the end of a cycle): an action with NaN or infinity, a wrong
    shape or dtype raises at once, naming the agent, and is not stored. Finite
    out-of-range actions pass (the env clips them), unlike PettingZoo's
    ``AssertOutOfBoundsWrapper``."""

    def step(self, action: Any) -> None:
        agent = self.env.agent_selection
        done = self.env.terminations[agent] or self.env.truncations[agent]
        if not (done and action is None):
            self.env.unwrapped.check_action(agent, action)
        self.env.step(action)

    def __str__(self) -> str:
        return str(self.env)


def parallel_env(scenario: str | Scenario = "headon", control: str = "robots",
                 **kwargs: Any) -> SwarmEnv:
    """The parallel environment; see ``SwarmEnv`` for the arguments."""
    return SwarmEnv(scenario, control, **kwargs)


def env(scenario: str | Scenario = "headon", control: str = "robots",
        **kwargs: Any) -> pettingzoo.AECEnv:
    """The AEC environment: ``parallel_env`` through ``parallel_to_aec``, with an
    immediate per-agent action check inside PettingZoo's ``OrderEnforcingWrapper``."""
    par = SwarmEnv(scenario, control, **kwargs)
    return OrderEnforcingWrapper(ActionCheckWrapper(parallel_to_aec_wrapper(par)))


def register_environments() -> list[str]:
    """Register every scenario as ``env_id(scenario)`` (``swarm_envs/<scenario>-v1``) in
    PettingZoo's parallel and AEC registries (skipping ids already there); returns the ids.

    PettingZoo has a registry from 1.27 on; with an older release (which some training
    libraries pin) nothing is registered and the ids list is empty: build the envs with
    ``swarm_envs.parallel_env`` / ``swarm_envs.env`` instead of ``pettingzoo.make``."""
    if not all(hasattr(pettingzoo, name)
               for name in ("register", "parallel_registry", "aec_registry")):
        return []
    ids = []
    for name in SCENARIOS:
        registry_id = env_id(name)
        for kind, entry in (("parallel", "swarm_envs.env:parallel_env"),
                            ("aec", "swarm_envs.env:env")):
            registry = (pettingzoo.parallel_registry if kind == "parallel"
                        else pettingzoo.aec_registry)
            if registry_id not in registry:
                pettingzoo.register(kind, registry_id, entry_point=entry,
                                    kwargs={"scenario": name})
        ids.append(registry_id)
    return ids
