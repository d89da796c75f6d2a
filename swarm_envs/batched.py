"""The batched array face: B worlds stepped by one call, observations (B, A, D).

``BatchedSwarmEnv(scenario, control, n_worlds)`` is the environment for users who write
their own training loops over many worlds at once (the model is VMAS's batched
environments): every world is an independent copy of one scenario configuration with its
own seed and episode, all of them simulated by one ``SwarmSim`` with a world axis, so a
step costs about what one world of ``B n`` robots costs, not B steps.

Arrays
------
With ``control="robots"`` the agents are the robots (A = n per world), with
``"groups"`` the groups (A = g); observations are (B, A, D) float32, actions (B, A, d)
(d = 2, or 5 for groups with ``shape_control``), rewards (B, A) float32, and the episode
flags ``terminated`` / ``truncated`` (B,) bool, one per world (a world's agents end
together). With ``control="both"`` observations, actions, rewards and reward terms are
dicts keyed ``"robots"`` and ``"groups"`` of those arrays. The observation and action
spaces of one agent are ``observation_spaces[kind]`` / ``action_spaces[kind]`` (the
PettingZoo env's ``Box`` spaces).

Episodes
--------
``reset(seed=s)`` starts every world (world ``w`` seeded ``s + w``); ``reset(seed,
worlds=...)`` only the worlds named (indices or a (B,) bool mask), leaving the others
bit for bit as they were. Without a seed each world continues its own chain of episode
seeds (``episode_seed``). A world whose episode ended (every robot at its goal, or
``max_cycles`` steps) keeps being simulated if it is not reset; with ``auto_reset=True``
each step resets the worlds that ended in it, returns their next episode's first
observations, and puts the last observations of the finished episodes in
``info["final_observation"]``.

``step`` returns ``(obs, rewards, terminated, truncated, info)``; ``info`` holds

- ``"metrics"``: the step's congestion metrics (``metrics.STEP_KEYS``), (B,) each;
- ``"reward_terms"``: the unweighted reward terms, (B, A, T) (``rewards.ROBOT_TERMS``,
  ``rewards.GROUP_TERMS``; a dict of both with ``control="both"``);
- ``"ended"``: (B,) worlds whose episode ended in this step, and ``"episode_metrics"``:
  one entry per world, that world's ``SwarmSim.summary()`` (undefined values as None) if
  it ended in this step, else None;
- ``"episode_seed"``: (B,) the seed of each world's episode this step belonged to;
- with ``auto_reset``, ``"final_observation"``: the observations before the reset (equal
  to ``obs`` in the rows of worlds that did not end).

Actions are validated once, here (shape, real numbers, finite; an error names the world
and the agent, and changes nothing), and clipped to [-1, 1].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from swarm_envs import rewards as rw
from swarm_envs.control import SHAPE_LIMITS
from swarm_envs.metrics import undefined_as_none
from swarm_envs.observations import ObservationBuilder
from swarm_envs.scenarios import SCENARIOS, Scenario, env_id, make_scenario
from swarm_envs.sim import SwarmSim, check_seed, world_mask

__all__ = ["CONTROL_MODES", "KINDS", "RENDER_MODES", "SHAPE_LIMITS", "BatchedSwarmEnv",
           "clip_unit_box", "episode_seed"]

#: The levels an env can expose as agents.
CONTROL_MODES: tuple[str, ...] = ("robots", "groups", "both")
#: The agent kinds of each control mode, in the order of their agents.
KINDS: dict[str, tuple[str, ...]] = {"robots": ("robots",), "groups": ("groups",),
                                     "both": ("robots", "groups")}

#: What ``render_mode`` may be.
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")

_SEED_BOUND = 2**63 - 1


def episode_seed(base: int, k: int) -> int:
    """The seed of episode ``k`` of a world whose reset seed is ``base``.

    Parameters
    ----------
    base : the world's seed (``s + w`` for world ``w`` of an env reset with seed ``s``).
    k : the episode index since that reset (0 for the first episode).

    Returns
    -------
    int
        ``base`` for ``k = 0``; otherwise a non-negative 63-bit integer derived from
        ``numpy.random.SeedSequence([base, k])``.
    """
    if k == 0:
        return int(base)
    hi, lo = np.random.SeedSequence([int(base), int(k)]).generate_state(2, np.uint32)
    return ((int(hi) << 32) | int(lo)) & _SEED_BOUND


def clip_unit_box(arr: np.ndarray) -> np.ndarray:
    """``arr`` (finite float64 actions) clipped to [-1, 1] in place, and returned: the
    action box of every face. ``np.clip`` without its Python-level dispatch."""
    np.minimum(arr, 1.0, out=arr)
    return np.maximum(arr, -1.0, out=arr)


def check_max_cycles(value: object) -> int:
    """``value`` as the step limit of an episode: an integer >= 1, else a ValueError
    naming ``max_cycles``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 1:
        raise ValueError(f"max_cycles must be an integer >= 1, got {value!r}")
    return int(value)


def build_scenario(scenario: str | Scenario, max_cycles: int | None,
                   scenario_kwargs: dict[str, Any]) -> Scenario:
    """The env's scenario: a registered name built with ``scenario_kwargs`` (and
    ``max_cycles``), or a ``Scenario`` (with ``max_cycles`` replaced if given)."""
    if max_cycles is not None:
        max_cycles = check_max_cycles(max_cycles)
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")
        if max_cycles is not None:
            scenario_kwargs["max_cycles"] = max_cycles
        return make_scenario(scenario, **scenario_kwargs)
    if isinstance(scenario, Scenario):
        if scenario_kwargs:
            raise ValueError("scenario keyword arguments need a scenario name, got a "
                             f"Scenario and {sorted(scenario_kwargs)}")
        if max_cycles is not None:
            scenario = dataclasses.replace(scenario, max_cycles=max_cycles)
        return scenario
    raise ValueError(f"scenario must be a scenario name or a Scenario, got "
                     f"{type(scenario).__name__}")


class BatchedSwarmEnv:
    """B independent worlds of one scenario configuration stepped together, as arrays;
    see the module docstring for the layout, the episodes and the infos.

    Parameters
    ----------
    scenario : a name of ``swarm_envs.SCENARIOS`` or a ``Scenario``.
    control : ``"robots"``, ``"groups"`` or ``"both"``: which level acts; the other one
        follows the paper's scripted controller.
    n_worlds : B >= 1. (None: one world whose ``sim`` has the single-world API; the
        PettingZoo env is built on that.)
    seed : if given, the first ``reset()`` without a seed uses it.
    auto_reset : reset the worlds that end, within the step that ends them.
    max_cycles : steps before truncation (default: the scenario's).
    n_neighbors, n_nearby_groups, sensing_radius, n_wall_points : the observations
        (``SwarmEnv``).
    reward_weights : dict of term name to weight, updating ``rewards.DEFAULT_WEIGHTS``.
    shape_control : group actions get rotation and stretching of the ellipse (5,).
    robot_controller, group_controller, hierarchical, group, flat : the scripted level
        and gain overrides (``SwarmSim``).
    **scenario_kwargs : keyword arguments of the scenario (``n_robots``, ...).

    Examples
    --------
    >>> from swarm_envs.batched import BatchedSwarmEnv
    >>> env = BatchedSwarmEnv("headon", "groups", n_worlds=64, n_robots=20)
    >>> obs, info = env.reset(seed=0)            # (64, 2, 38) float32
    >>> actions = np.zeros((64, 2, 2), np.float32)
    >>> obs, rewards, terminated, truncated, info = env.step(actions)
    >>> rewards.shape, terminated.shape
    ((64, 2), (64,))
    """

    def __init__(
        self,
        scenario: str | Scenario = "headon",
        control: str = "groups",
        n_worlds: int | None = 1,
        *,
        seed: int | None = None,
        auto_reset: bool = False,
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
        if not isinstance(control, str) or control not in CONTROL_MODES:
            raise ValueError(f"unknown control {control!r}; valid: {', '.join(CONTROL_MODES)}")
        if not isinstance(shape_control, (bool, np.bool_)):
            raise ValueError(f"shape_control must be True or False, got {shape_control!r}")
        if shape_control and control == "robots":
            raise ValueError("shape_control needs group agents: use control='groups' or "
                             "'both'")
        if not isinstance(auto_reset, (bool, np.bool_)):
            raise ValueError(f"auto_reset must be True or False, got {auto_reset!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: None, "
                             f"{', '.join(RENDER_MODES)}")
        if seed is not None:
            seed = check_seed(seed)
        scenario = build_scenario(scenario, max_cycles, dict(scenario_kwargs))
        self.sim = SwarmSim(scenario, n_worlds=n_worlds, robot_controller=robot_controller,
                            group_controller=group_controller, hierarchical=hierarchical,
                            group=group, flat=flat)
        sim = self.sim
        self.scenario = scenario
        self.control = control
        self.kinds = KINDS[control]
        self.n_worlds = sim.n_worlds
        self.n_robots, self.n_groups = sim.n_robots, sim.n_groups
        self.auto_reset = bool(auto_reset)
        self.render_mode = render_mode
        self._renderer: Any = None
        self.shape_control = bool(shape_control)
        self._max_cycles = int(scenario.max_cycles)
        self.reward_weights = rw.resolve_weights(reward_weights)
        self.observer = ObservationBuilder(sim, n_neighbors, n_nearby_groups, sensing_radius,
                                           n_wall_points=n_wall_points)
        self.robot_layout = self.observer.robot_layout
        self.group_layout = self.observer.group_layout
        self.rewards = rw.Rewards(sim, self.reward_weights, groups="groups" in self.kinds)
        model = sim.model
        # action scaling: acceleration (or velocity for the kinematic model) per unit
        self.robot_action_scale = float(model.max_speed if model.input_kind == "velocity"
                                        else model.max_accel)
        self.group_action_scale = float(sim.group_gains.max_accel)
        self.group_action_dim = 5 if self.shape_control else 2
        self.agents_per_world = {"robots": self.n_robots, "groups": self.n_groups}
        self.action_dims = {"robots": 2, "groups": self.group_action_dim}
        o = self.observer
        self.observation_spaces: dict[str, spaces.Box] = {
            "robots": spaces.Box(o.robot_low, o.robot_high, dtype=np.float32),
            "groups": spaces.Box(o.group_low, o.group_high, dtype=np.float32)}
        self.action_spaces: dict[str, spaces.Box] = {
            kind: spaces.Box(-1.0, 1.0, (d,), dtype=np.float32)
            for kind, d in self.action_dims.items()}
        b = self.n_worlds
        self._pending_seed = seed
        self._base_seeds: list[int | None] = [None] * b
        self._episode_index = np.zeros(b, dtype=np.int64)
        self.episode_seeds = np.zeros(b, dtype=np.int64)
        self._has_reset = False

    # ----------------------------------------------------------------- settings
    @property
    def max_cycles(self) -> int:
        """Steps before truncation (an integer >= 1; settable)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: object) -> None:
        self._max_cycles = check_max_cycles(value)

    # -------------------------------------------------------------------- reset
    def _seeds_for(self, seed: object, chosen: np.ndarray) -> list[int]:
        """The seeds of the episodes the worlds ``chosen`` start now: a given seed
        restarts their chains (world ``w`` from ``seed + w``, or one seed each), none
        continues them (a world that never had one draws its base from fresh entropy)."""
        if seed is None and self._pending_seed is not None and not self._has_reset:
            seed = self._pending_seed
        if isinstance(seed, (list, tuple, np.ndarray)):
            given = [None if s is None else check_seed(s) for s in seed]
            if len(given) != len(chosen):
                raise ValueError(f"seed: {len(given)} seeds for {len(chosen)} world(s)")
        elif seed is None:
            given = [None] * len(chosen)
        else:
            base = check_seed(seed)
            given = [base + int(w) for w in chosen]
        out = []
        for w, s in zip(chosen.tolist(), given, strict=True):
            if s is not None:
                self._base_seeds[w] = s
                self._episode_index[w] = 0
            elif self._base_seeds[w] is None:
                self._base_seeds[w] = int(np.random.SeedSequence().entropy) & _SEED_BOUND
                self._episode_index[w] = 0
            else:
                self._episode_index[w] += 1
            out.append(episode_seed(self._base_seeds[w], int(self._episode_index[w])))
        return out

    def reset(self, seed: object = None, worlds: object = None
              ) -> tuple[Any, dict[str, Any]]:
        """Start the episodes of every world, or of ``worlds`` (indices or a (B,) mask).

        ``seed``: an integer ``s`` (world ``w`` gets ``s + w``), a sequence of one seed
        per world reset (None entries continue that world's chain), or None (each world
        continues its chain of episode seeds).
        Returns the observations of every world and an info dict with the start state's
        ``"metrics"`` (B,) and ``"episode_seed"`` (B,).
        """
        mask = world_mask(worlds, self.n_worlds)
        chosen = np.flatnonzero(mask)
        if not chosen.size:
            raise ValueError("worlds must name at least one world")
        if not self._has_reset and not mask.all():
            raise ValueError("worlds: the first reset starts every world")
        seeds = self._seeds_for(seed, chosen)
        self._reset_worlds(mask, chosen, seeds)
        self._has_reset = True
        info = {"metrics": _per_world(self.sim.reset_metrics()),
                "episode_seed": self.episode_seeds.copy()}
        return self._observations(), info

    def _reset_worlds(self, mask: np.ndarray, chosen: np.ndarray, seeds: list[int]) -> None:
        sim = self.sim
        if sim.batched:
            sim.reset(seeds, worlds=None if mask.all() else mask)
        else:
            sim.reset(seeds[0])
        self.rewards.reset(mask)
        self.episode_seeds[chosen] = seeds

    # --------------------------------------------------------------------- step
    def check_actions(self, actions: Any) -> dict[str, np.ndarray]:
        """``actions`` as float64 arrays per kind, (B A, d), clipped to [-1, 1]; a
        TypeError or ValueError naming the world and agent for anything that is not a
        finite real array of the right shape."""
        if len(self.kinds) == 1:
            if isinstance(actions, Mapping):
                actions = _only(actions, self.kinds[0])
            given = {self.kinds[0]: actions}
        else:
            if not isinstance(actions, Mapping) or set(actions) != set(self.kinds):
                raise TypeError("control='both' takes a dict of 'robots' and 'groups' "
                                f"actions, got {type(actions).__name__}")
            given = dict(actions)
        out = {}
        for kind in self.kinds:
            out[kind] = self._checked(kind, given[kind])
        return out

    def _checked(self, kind: str, value: Any) -> np.ndarray:
        b, a, d = self.n_worlds, self.agents_per_world[kind], self.action_dims[kind]
        arr = np.asarray(value)
        if arr.dtype.kind not in "fiu":
            raise TypeError(f"{kind} actions must be a numeric array of shape {(b, a, d)}, "
                            f"got dtype {arr.dtype}")
        if arr.shape != (b, a, d):
            raise ValueError(f"{kind} actions must have shape {(b, a, d)} ({b} world(s) x "
                             f"{a} {kind} x {d}), got {arr.shape}")
        arr = arr.reshape(b * a, d).astype(np.float64)
        finite = np.isfinite(arr)
        if not finite.all():
            row = int(np.flatnonzero(~finite.all(axis=1))[0])
            w, agent = divmod(row, a)
            raise ValueError(f"{kind} action of world {w}, {kind[:-1]}_{agent} is not "
                             f"finite: {arr[row].tolist()}")
        return clip_unit_box(arr)

    def step(self, actions: Any, *, check: bool = True
             ) -> tuple[Any, Any, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every world; see the module docstring for what it returns.

        ``check=False`` is for faces that validated the actions themselves: a dict of
        float64 (B A, d) arrays per kind, in [-1, 1] (``check_actions``' output)."""
        if not self._has_reset:
            raise RuntimeError("reset() must be called before step()")
        acts = self.check_actions(actions) if check else actions
        sim = self.sim
        robot_u = group_u = shape = None
        if "robots" in acts:
            robot_u = acts["robots"] * self.robot_action_scale
        if "groups" in acts:
            group = acts["groups"]
            group_u = group[:, :2] * self.group_action_scale
            if self.shape_control:
                shape = group[:, 2:]
        out = sim.step(robot_u, group_u, shape, check=False)
        step_rewards = self.rewards.step(out)
        terminated = out.world_terminated
        truncated = ~terminated & (sim.steps >= self._max_cycles)
        obs = self._observations(out.events.at_goal)
        b = self.n_worlds
        per_kind = {"robots": (step_rewards.robot_rewards, step_rewards.robot_terms),
                    "groups": (step_rewards.group_rewards, step_rewards.group_terms)}
        rewards = {k: per_kind[k][0].astype(np.float32).reshape(b, -1) for k in self.kinds}
        terms = {k: per_kind[k][1].reshape(b, self.agents_per_world[k], -1)
                 for k in self.kinds}
        ended = terminated | truncated
        info: dict[str, Any] = {"metrics": out.world_metrics, "ended": ended,
                                "episode_seed": self.episode_seeds.copy()}
        summaries: list[dict | None] = [None] * b
        if ended.any():
            for w in np.flatnonzero(ended).tolist():
                summaries[w] = undefined_as_none(
                    sim.summary(w) if sim.batched else sim.summary())
        info["episode_metrics"] = summaries
        if self.auto_reset and ended.any():
            info["final_observation"] = obs
            chosen = np.flatnonzero(ended)
            self._reset_worlds(ended, chosen, self._seeds_for(None, chosen))
            fresh = self._observations()
            obs = _merged(obs, fresh, ended)
        info["reward_terms"] = self._unpack(terms)
        return obs, self._unpack(rewards), terminated, truncated, info

    # ------------------------------------------------------------ observations
    def _observations(self, at_goal: np.ndarray | None = None) -> Any:
        sim, b = self.sim, self.n_worlds
        out = {}
        if "robots" in self.kinds:
            out["robots"] = self.observer.robots(sim).reshape(b, self.n_robots, -1)
        if "groups" in self.kinds:
            out["groups"] = self.observer.groups(sim, at_goal).reshape(b, self.n_groups, -1)
        return self._unpack(out)

    def _unpack(self, per_kind: dict[str, Any]) -> Any:
        """One kind: its array alone; both: the dict."""
        return per_kind[self.kinds[0]] if len(self.kinds) == 1 else per_kind

    def observations(self) -> Any:
        """The observations of every world now (as ``reset`` and ``step`` return them)."""
        if not self._has_reset:
            raise RuntimeError("reset() must be called before observations()")
        return self._observations()

    # ------------------------------------------------------------------- render
    def render(self, world: int = 0) -> np.ndarray | None:
        """Draw world ``world`` (``swarm_envs.render.Renderer``): an (H, W, 3) uint8
        frame in ``"rgb_array"`` mode, a window in ``"human"`` mode (returns None)."""
        if self.render_mode is None:
            raise RuntimeError("render() needs a render_mode ('rgb_array' or 'human')")
        if not self._has_reset:
            raise RuntimeError("reset() must be called before render()")
        if self._renderer is None:
            from swarm_envs.render import Renderer

            self._renderer = Renderer(caption=env_id(self.scenario.name))
        return self._renderer.render(self.sim, self.render_mode, world=world)

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __repr__(self) -> str:
        return (f"BatchedSwarmEnv({self.scenario.name!r}, control={self.control!r}, "
                f"n_worlds={self.n_worlds}, n_robots={self.n_robots}, "
                f"n_groups={self.n_groups})")


def _only(actions: Mapping, kind: str) -> Any:
    if set(actions) != {kind}:
        raise TypeError(f"actions must be an array of the {kind}' actions (or a dict "
                        f"{{{kind!r}: ...}}), got a dict of {sorted(actions)}")
    return actions[kind]


def _per_world(metrics: dict) -> dict[str, np.ndarray]:
    """Step metrics with a (B,) array per key (a single-world sim gives floats)."""
    return {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in metrics.items()}


def _merged(before: Any, after: Any, ended: np.ndarray) -> Any:
    """``before`` with the rows of the ``ended`` worlds taken from ``after``."""
    if isinstance(before, dict):
        return {k: _merged(before[k], after[k], ended) for k in before}
    out = before.copy()
    out[ended] = after[ended]
    return out
