"""What a policy is and what it sees: ``--policy`` specs, the policy protocol, the
``EnvInfo`` a factory receives, and the random baseline.

A factory is called as ``factory(info)`` with an ``EnvInfo``, plain data about the
episode's environment: the agent names, their spaces, the observation layouts, the
action scaling and the scenario's configuration, but no env object and no simulation
(``info.sim`` and ``info.observer`` hold the configuration the env's sim and observer
were built with, under the attribute names ``SwarmEnv`` has, so that code written for an
env, such as ``HierarchicalPolicy.for_env``, takes an ``EnvInfo`` unchanged).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.leaderboard.errors import LeaderboardError

#: The baseline the score is normalised by; always evaluated with the others.
REFERENCE_POLICY = "hierarchical"

#: The class that loads ``sb3:PATH`` checkpoints (named, not imported: the leaderboard
#: imports no policy code; it is loaded in the policy's own process).
SB3_POLICY = "baselines.sb3:SB3Policy"

#: ``PolicySpec.kind`` values: a name of the ``swarm_envs.policies`` entry-point group, a
#: ``module:callable`` factory, or a stable-baselines3 checkpoint.
POLICY_KINDS: tuple[str, ...] = ("registered", "module", "sb3")


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``--policy`` value.

    Attributes
    ----------
    label : the name in records and tables (``LABEL=`` prefix, else the spec itself).
    kind : ``"registered"``, ``"module"`` or ``"sb3"``.
    target : the registered name, ``module:callable``, or the checkpoint path (absolute).
    """

    label: str
    kind: str
    target: str

    @property
    def spec(self) -> str:
        """The spec without the label."""
        if self.kind == "sb3":
            return f"sb3:{self.target}"
        return self.target


def _is_name(text: str) -> bool:
    return bool(text) and all(ch.isalnum() or ch in "_.-" for ch in text)


def parse_policy(value: str) -> PolicySpec:
    """Parse ``[LABEL=]NAME | [LABEL=]module:callable | [LABEL=]sb3:PATH``.

    Only the syntax is checked here; ``runner.plan`` checks that the policy exists and
    loads (a ``NAME`` must be registered in the ``swarm_envs.policies`` entry points).
    """
    hint = "expected a registered name (see --list), module:callable or sb3:PATH"
    if not isinstance(value, str) or not value.strip():
        raise LeaderboardError(f"bad --policy value {value!r}: {hint}")
    text = value.strip()
    label = None
    head, sep, rest = text.partition("=")
    if sep and _is_name(head):
        label, text = head, rest.strip()
    if text.startswith("sb3:"):
        path = text[4:]
        if not path:
            raise LeaderboardError(f"bad --policy value {value!r}: sb3: needs a checkpoint "
                                   "path (sb3:PATH)")
        absolute = str(Path(path).expanduser().absolute())
        return PolicySpec(label or text, "sb3", absolute)
    if ":" in text:
        module, _, attr = text.partition(":")
        parts = attr.split(".") if attr else []
        if (not module or not parts
                or not all(p.isidentifier() for p in module.split("."))
                or not all(p.isidentifier() for p in parts)):
            raise LeaderboardError(f"bad --policy value {value!r}: expected "
                                   "module:callable (e.g. my_pkg.policies:make_policy)")
        return PolicySpec(label or text, "module", text)
    if _is_name(text):
        return PolicySpec(label or text, "registered", text)
    raise LeaderboardError(f"bad --policy value {value!r}: {hint}")


def load_object(target: str) -> Any:
    """Import ``module:attr.attr`` in this process and return the attribute.

    Raises
    ------
    ImportError, AttributeError
        With a message naming ``target``.
    """
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ImportError(f"cannot import module {module_name!r} ({exc})") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise AttributeError(f"{module_name!r} has no attribute {attr!r}") from None
    return obj


# ------------------------------------------------------------------------ EnvInfo


@dataclass(frozen=True)
class SimConfig:
    """The configuration a ``SwarmSim`` was built with, without its state: the
    attributes of the same names on ``SwarmSim``."""

    scenario: Any
    robot_controller: str
    group_controller: str
    hierarchical_gains: Any
    group_gains: Any
    flat_gains: Any
    model: Any
    damping: bool
    radius: float
    dt: float
    n_robots: int
    n_groups: int
    settings: Any = None  # the resolved controllers and gains (controllers.ControlSettings)


@dataclass(frozen=True)
class ObserverConfig:
    """The settings of the env's observations (``SwarmEnv.observer``'s attributes)."""

    sensing_radius: float
    n_neighbors: int
    n_nearby_groups: int
    #: the wall slots of both observations (0 in scenes without obstacles)
    n_wall_points: int = 0


@dataclass(frozen=True)
class EnvInfo:
    """What a policy factory is told about its episode's environment (plain data).

    Attributes
    ----------
    control : the track: ``"robots"``, ``"groups"`` or ``"both"``.
    possible_agents : the agents the policy acts for (``robot_<i>``, ``group_<j>``).
    scenario : the resolved ``Scenario`` (its public configuration).
    robot_layout, group_layout : the observation layouts (``ObservationLayout``).
    robot_action_scale, group_action_scale : physical units per unit of action.
    shape_control : group actions carry the shape columns (5 entries instead of 2).
    max_cycles : the episode's step limit.
    sim : the simulation's configuration (``SimConfig``).
    observer : the observation settings (``ObserverConfig``).
    spaces : agent kind (``"robot"``, ``"group"``) to its (observation, action) spaces;
        use ``observation_space(agent)`` and ``action_space(agent)``.
    """

    control: str
    possible_agents: tuple[str, ...]
    scenario: Any
    robot_layout: Any
    group_layout: Any
    robot_action_scale: float
    group_action_scale: float
    shape_control: bool
    max_cycles: int
    sim: SimConfig
    observer: ObserverConfig
    spaces: Mapping[str, tuple[Any, Any]]

    @classmethod
    def from_env(cls, env: Any) -> EnvInfo:
        """The information of a ``SwarmEnv`` (before or after ``reset``)."""
        sim, observer = env.sim, env.observer
        kinds = {a.partition("_")[0] for a in env.possible_agents}
        first = {k: next(a for a in env.possible_agents if a.startswith(k + "_"))
                 for k in kinds}
        return cls(
            control=env.control, possible_agents=tuple(env.possible_agents),
            scenario=sim.scenario, robot_layout=env.robot_layout,
            group_layout=env.group_layout,
            robot_action_scale=float(env.robot_action_scale),
            group_action_scale=float(env.group_action_scale),
            shape_control=bool(env.shape_control), max_cycles=int(env.max_cycles),
            sim=SimConfig(sim.scenario, sim.robot_controller, sim.group_controller,
                          sim.hierarchical_gains, sim.group_gains, sim.flat_gains, sim.model,
                          bool(sim.damping), float(sim.radius), float(sim.dt),
                          int(sim.n_robots), int(sim.n_groups), sim.settings),
            observer=ObserverConfig(float(observer.sensing_radius), int(observer.n_neighbors),
                                    int(observer.n_nearby_groups),
                                    int(observer.n_wall_points)),
            spaces={k: (env.observation_space(a), env.action_space(a))
                    for k, a in first.items()},
        )

    def _kind(self, agent: str) -> str:
        kind, _, index = agent.partition("_") if isinstance(agent, str) else ("", "", "")
        count = {"robot": self.sim.n_robots, "group": self.sim.n_groups}.get(kind, 0)
        if (kind not in self.spaces or not index.isdigit() or str(int(index)) != index
                or int(index) >= count):
            raise KeyError(f"unknown agent {agent!r}; the agents are "
                           f"{', '.join(self.possible_agents[:3])}, ...")
        return kind

    def observation_space(self, agent: str) -> Any:
        """The agent's observation space (a ``gymnasium.spaces.Box``)."""
        return self.spaces[self._kind(agent)][0]

    def action_space(self, agent: str) -> Any:
        """The agent's action space (``Box(-1, 1)``)."""
        return self.spaces[self._kind(agent)][1]

    @property
    def n_robots(self) -> int:
        return self.sim.n_robots

    @property
    def n_groups(self) -> int:
        return self.sim.n_groups


# ---------------------------------------------------------------- policy protocol


class _DictPolicy:
    """The dict protocol over any accepted policy form (see ``as_dict_policy``)."""

    def __init__(self, parts: dict[str, tuple[Any, bool]], whole: Any = None) -> None:
        self.parts = parts  # kind -> (policy, batched)
        self.whole = whole

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.whole is not None:
            return self.whole(observations)
        actions: dict[str, np.ndarray] = {}
        for kind, (policy, batched) in self.parts.items():
            names = [a for a in observations if a.startswith(kind + "_")]
            if not names:
                continue
            if batched:
                rows = np.asarray(policy.act(np.stack([observations[a] for a in names])))
                if rows.ndim != 2 or len(rows) != len(names):
                    raise ValueError(f"act() for {kind} agents must return an array of "
                                     f"shape ({len(names)}, d), got {rows.shape}")
                actions.update(zip(names, rows, strict=True))
            else:
                actions.update(policy({a: observations[a] for a in names}))
        missing = [a for a in observations if a not in actions]
        if missing:
            raise ValueError(f"the policy gave no action for {missing[:3]} (agent kinds "
                             f"covered: {', '.join(self.parts)})")
        return actions

    def reset(self, seed: int | None) -> None:
        targets = [self.whole] if self.whole is not None else [p for p, _ in
                                                                self.parts.values()]
        for policy in targets:
            reset = getattr(policy, "reset", None)
            if callable(reset):
                reset(seed)


def as_dict_policy(policy: Any, track: str) -> _DictPolicy:
    """Wrap a policy of any accepted form into the dict protocol.

    Accepted: a callable ``policy(observations) -> actions`` (used as is); an object with
    a batched ``act(obs)`` (and not callable) for the agents of the track's single kind;
    a dict ``{"robot": p, "group": q}`` of either form (one entry per kind the track
    controls). ``reset(seed)`` is forwarded where present.
    """
    kinds = {"robots": ("robot",), "groups": ("group",), "both": ("robot", "group")}[track]
    if isinstance(policy, Mapping):
        unknown = set(policy) - {"robot", "group"}
        if unknown:
            raise TypeError(f"a policy dict has keys 'robot' and/or 'group', got "
                            f"{sorted(unknown)}")
        missing = [k for k in kinds if k not in policy]
        if missing:
            raise TypeError(f"the {track!r} track needs a policy for {missing} agents")
        parts = {}
        for kind in kinds:
            p = policy[kind]
            if callable(p):
                parts[kind] = (p, False)
            elif callable(getattr(p, "act", None)):
                parts[kind] = (p, True)
            else:
                raise TypeError(f"the {kind} policy is neither callable nor has act()")
        return _DictPolicy(parts)
    if callable(policy):
        return _DictPolicy({}, whole=policy)
    if callable(getattr(policy, "act", None)):
        if len(kinds) != 1:
            raise TypeError("an act(obs) policy acts for one kind of agent; on the 'both' "
                            "track return {'robot': ..., 'group': ...}")
        return _DictPolicy({kinds[0]: (policy, True)})
    raise TypeError(f"a policy must be callable (dict of observations to dict of actions), "
                    f"have a batched act(obs), or be a dict of those; got "
                    f"{type(policy).__name__}")


def build_policy(factory: Callable[[EnvInfo], Any], info: EnvInfo) -> _DictPolicy:
    """``factory(info)`` in the dict protocol of ``info``'s track."""
    return as_dict_policy(factory(info), info.control)


class RandomPolicy:
    """Uniform random actions in each agent's action space (a floor for the tables),
    seeded by ``reset(seed)``."""

    name = "random"

    def __init__(self, action_dims: Mapping[str, int]) -> None:
        self.action_dims = dict(action_dims)
        self.rng = np.random.default_rng(0)

    @classmethod
    def for_env(cls, env: Any) -> RandomPolicy:
        """The policy for an env's (or ``EnvInfo``'s) agents (every action space is
        ``Box(-1, 1)``)."""
        return cls({a: int(env.action_space(a).shape[0]) for a in env.possible_agents})

    def reset(self, seed: int | None = None) -> None:
        """Restart the generator from ``seed``."""
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        names = list(observations)
        dims = {self.action_dims.get(a, 2) for a in names}
        if len(dims) == 1:
            rows = self.rng.uniform(-1.0, 1.0, (len(names), dims.pop())).astype(np.float32)
            return dict(zip(names, rows, strict=True))
        return {a: self.rng.uniform(-1.0, 1.0, self.action_dims.get(a, 2)).astype(np.float32)
                for a in names}
