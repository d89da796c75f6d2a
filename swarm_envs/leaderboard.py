"""The leaderboard benchmark: frozen suites, seeds, policies, statistics and outputs.

``swarm-leaderboard`` (``main``) or ``run(...)`` evaluates policies on a versioned, frozen
suite of scenario configurations, one full PettingZoo episode per (configuration, policy,
seed), and writes

- ``records.jsonl``: one JSON line per finished episode (append-only, fsync'ed, resumable
  with ``--resume``);
- ``leaderboard.md`` and ``leaderboard.json``: per configuration and policy the mean and
  the interquartile mean (IQM) of every metric with 95 % bootstrap intervals, a score
  normalised by the hierarchical baseline, and an overall ranking;
- ``paper_time.png``, ``score.png``, ``metrics.png`` (matplotlib).

Tracks (``TRACKS``) say which level the evaluated policy controls: ``robots``, ``groups``
or ``both``; the other level is scripted by the simulation (the paper's eq. (5)-(7)
group avoidance, or eq. (4) robots following their ellipse).

Policies (``--policy``, repeatable; ``LABEL=SPEC`` names one in the tables):

- a built-in baseline by name (``BUILTIN_POLICIES``): ``hierarchical``,
  ``local_repulsion``, ``straight_groups``, ``orca`` (needs ``pyrvo``), ``random``;
- ``module:callable``: a factory called as ``factory(env)`` with the episode's
  ``SwarmEnv`` (before ``reset``), once per episode, returning a policy;
- ``sb3:PATH``: a stable-baselines3 checkpoint (``baselines.sb3.SB3Policy``).

A policy is a callable ``policy(observations: dict[str, np.ndarray]) -> dict[str,
np.ndarray]`` with an optional ``reset(seed)``, or an object with a batched ``act(obs:
np.ndarray) -> np.ndarray`` over the agents of one kind, or a dict ``{"robot": p,
"group": q}`` of those (for the ``both`` track). SB3 checkpoints and ``module:callable``
policies execute code: only the modules and paths the user names are opened.

Episodes run in local worker processes (``--workers N``), or as Ray tasks
(``--backend ray``, ``--ray-address``); the records are the same either way: a record is
a deterministic function of (configuration, seed, policy), apart from ``wall_time``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib
import inspect
import json
import math
import os
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = [
    "BUILTIN_POLICIES",
    "METRICS",
    "PRIMARY_METRIC",
    "REFERENCE_POLICY",
    "SUITES",
    "TRACKS",
    "EpisodeTask",
    "LeaderboardError",
    "PolicySpec",
    "RandomPolicy",
    "RecordStore",
    "RunResult",
    "ScenarioConfig",
    "Suite",
    "as_dict_policy",
    "bootstrap_ci",
    "compute_leaderboard",
    "config_hash",
    "dev_seeds",
    "get_suite",
    "iqm",
    "main",
    "parse_policy",
    "record_key",
    "run",
    "run_episode",
    "test_seeds",
]

#: Which level the evaluated policy controls (the ``control`` of ``parallel_env``).
TRACKS: tuple[str, ...] = ("robots", "groups", "both")

#: The metric of the normalised score and the ranking (the paper's time measure:
#: iterations until every robot has passed its group's checkpoint; lower is better).
PRIMARY_METRIC = "paper_time"

#: The baseline the score is normalised by; always evaluated with the others.
REFERENCE_POLICY = "hierarchical"

#: Per-episode metrics reported (DESIGN 5), with a label and whether lower is better.
METRICS: dict[str, tuple[str, bool]] = {
    "paper_time": ("paper time (it)", True),
    "makespan": ("makespan (it)", True),
    "mean_arrival_time": ("mean arrival (it)", True),
    "success_rate": ("success rate", False),
    "throughput": ("throughput (1/s)", False),
    "collisions_per_robot_minute": ("collisions / robot-min", True),
    "min_clearance": ("min clearance (m)", False),
    "cohesion": ("cohesion", False),
    "overlap_integral": ("overlap (m^2 s)", True),
    "stall_fraction": ("stall fraction", True),
    "smoothness": ("smoothness (m/s^2)", True),
    "reward_robot": ("robot reward (sum)", False),
    "reward_group": ("group reward (sum)", False),
}

#: Salt-derived test seeds start here, above every development seed.
TEST_SEED_OFFSET = 1 << 32

RECORDS_FILE = "records.jsonl"
CONFIDENCE = 0.95
N_RESAMPLES = 9999


class LeaderboardError(ValueError):
    """A bad argument (suite, track, policy, seeds, output directory), raised before any
    episode runs."""


# ============================================================================ suites


def _canonical(obj: Any) -> Any:
    """``obj`` as plain JSON data, deterministically (dataclasses as dicts, arrays and
    tuples as lists, numpy scalars as Python scalars)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, np.ndarray):
        return _canonical(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    return obj


def _digest(obj: Any, length: int = 12) -> str:
    text = json.dumps(_canonical(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


@dataclass(frozen=True)
class ScenarioConfig:
    """One entry of a suite: a scenario with its keyword arguments.

    Parameters
    ----------
    id : short unique label within the suite (``headon-48-slide``).
    scenario : registered scenario name (``swarm_envs.SCENARIOS``).
    kwargs : scenario keyword arguments (``n_robots``, ``contact``, ``max_cycles``, ...);
        frozen configs spell out every argument that matters, so that a change of a
        scenario's defaults does not silently change the entry.
    env_kwargs : other ``parallel_env`` keyword arguments (``n_neighbors``, ...).
    """

    id: str
    scenario: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The identifying content (what ``config_hash`` hashes)."""
        return {"scenario": self.scenario, "kwargs": _canonical(dict(self.kwargs)),
                "env_kwargs": _canonical(dict(self.env_kwargs))}

    @property
    def hash(self) -> str:
        """``config_hash(self)``."""
        return config_hash(self)

    def env_arguments(self) -> dict[str, Any]:
        """All keyword arguments of ``parallel_env`` but ``control``."""
        return {**dict(self.kwargs), **dict(self.env_kwargs)}

    @property
    def horizon(self) -> int:
        """The episode's step limit (``max_cycles``)."""
        from swarm_envs.scenarios import make_scenario

        if "max_cycles" in self.env_kwargs:
            return int(self.env_kwargs["max_cycles"])
        return int(make_scenario(self.scenario, **dict(self.kwargs)).max_cycles)


def config_hash(config: ScenarioConfig) -> str:
    """12 hex digits of the SHA-256 of the config's canonical JSON (scenario name, scenario
    keyword arguments, env keyword arguments; not the ``id`` label). Stable across
    processes, platforms and Python versions; any change of a value changes it."""
    return _digest(config.to_dict())


@dataclass(frozen=True)
class Suite:
    """A versioned, frozen list of scenario configurations with development seeds.

    Changing a frozen config (or the seeds) is a new suite version: the hash changes, and
    records of the old version are never mixed with the new (they carry the config hash).

    Parameters
    ----------
    name : the ``--suite`` name.
    version : integer version of this suite's content.
    configs : the entries.
    dev_seeds : the public development seeds.
    description : one line for ``--list``.
    hidden : left out of ``--list`` and the help (test suites).
    """

    name: str
    version: int
    configs: tuple[ScenarioConfig, ...]
    dev_seeds: tuple[int, ...]
    description: str = ""
    hidden: bool = False

    def __post_init__(self) -> None:
        ids = [c.id for c in self.configs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"suite {self.name!r}: config ids must be unique, got {ids}")
        hashes = [c.hash for c in self.configs]
        if len(set(hashes)) != len(hashes):
            raise ValueError(f"suite {self.name!r}: two configs are identical")
        if not self.configs:
            raise ValueError(f"suite {self.name!r} has no configs")
        if not self.dev_seeds or any(not 0 <= s < TEST_SEED_OFFSET for s in self.dev_seeds):
            raise ValueError(f"suite {self.name!r}: dev seeds must be in [0, 2**32)")

    @property
    def hash(self) -> str:
        """12 hex digits identifying the suite's content (name, version, config hashes
        and development seeds)."""
        return _digest({"name": self.name, "version": self.version,
                        "configs": [c.hash for c in self.configs],
                        "dev_seeds": list(self.dev_seeds)})

    def config(self, config_id: str) -> ScenarioConfig:
        """The entry with this id."""
        for c in self.configs:
            if c.id == config_id:
                return c
        raise KeyError(config_id)


def _cfg(id: str, scenario: str, **kwargs: Any) -> ScenarioConfig:
    return ScenarioConfig(id, scenario, kwargs)


def _headon(n: int, contact: str, max_cycles: int) -> ScenarioConfig:
    return _cfg(f"headon-{n}-{contact}", "headon", n_robots=n, n_groups=2,
                robot_model="holonomic", contact=contact, max_cycles=max_cycles)


def _crossing(groups: int, size: int, contact: str, max_cycles: int) -> ScenarioConfig:
    return _cfg(f"crossing-{groups}x{size}-{contact}", "crossing", n_robots=groups * size,
                n_groups=groups, robot_model="holonomic", contact=contact,
                max_cycles=max_cycles)


QUICK = Suite(
    name="quick",
    version=0,
    description="small scenarios; about two minutes on 2 cores with the built-in baselines",
    configs=(
        _headon(20, "slide", 1000),
        _headon(20, "stall", 1000),
        _crossing(4, 5, "slide", 1000),
        _crossing(4, 5, "stall", 1000),
        _cfg("epuck-12x2", "epuck", n_robots=12, n_groups=2, robot_model="kinematic",
             contact="slide", max_cycles=800),
    ),
    dev_seeds=(0, 1, 2, 3),
)

V0 = Suite(
    name="v0",
    version=0,
    description="the benchmark: the paper's scenarios, both contact models, 1,000 robots",
    configs=(
        _headon(48, "slide", 1500),
        _headon(48, "stall", 1500),
        _headon(100, "slide", 1500),
        _headon(100, "stall", 1500),
        _crossing(4, 10, "slide", 1500),
        _crossing(4, 10, "stall", 1500),
        _crossing(8, 5, "slide", 1500),
        _crossing(8, 5, "stall", 1500),
        _cfg("epuck-12x2", "epuck", n_robots=12, n_groups=2, robot_model="kinematic",
             contact="slide", max_cycles=1200),
        _cfg("shared_goal-30x3", "shared_goal", n_robots=30, n_groups=3,
             robot_model="holonomic", contact="slide", max_cycles=1200),
        _cfg("bottleneck-40x2", "bottleneck", n_robots=40, n_groups=2,
             robot_model="holonomic", contact="slide", max_cycles=2000),
        _cfg("scale-1000x8", "scale", n_robots=1000, n_groups=8, robot_model="holonomic",
             contact="slide", max_cycles=3000),
    ),
    dev_seeds=tuple(range(10)),
)

#: A tiny hidden suite for the tests (a few seconds).
TEST_SUITE = Suite(
    name="_test",
    version=0,
    description="tiny configs for the tests",
    configs=(
        _cfg("headon-6-slide", "headon", n_robots=6, n_groups=2, robot_model="holonomic",
             contact="slide", max_cycles=200, distance=5.0),
        _cfg("epuck-4x2-stall", "epuck", n_robots=4, n_groups=2, robot_model="kinematic",
             contact="stall", max_cycles=220, radius=0.3),
    ),
    dev_seeds=(0, 1),
    hidden=True,
)

SUITES: dict[str, Suite] = {s.name: s for s in (QUICK, V0, TEST_SUITE)}


def get_suite(suite: str | Suite) -> Suite:
    """The suite of that name (or the ``Suite`` itself); LeaderboardError if unknown."""
    if isinstance(suite, Suite):
        return suite
    if suite not in SUITES:
        shown = ", ".join(n for n, s in SUITES.items() if not s.hidden)
        raise LeaderboardError(f"unknown suite {suite!r}; valid: {shown}")
    return SUITES[suite]


# ============================================================================= seeds


def dev_seeds(suite: Suite, n: int | None = None) -> list[int]:
    """The suite's public development seeds (the first ``n`` of them)."""
    seeds = list(suite.dev_seeds)
    return seeds if n is None else seeds[:n]


def test_seeds(suite: Suite, salt: str, n: int | None = None) -> list[int]:
    """Held-out test seeds derived from a secret salt.

    ``seed_i = 2**32 + int(sha256("swarm_envs-leaderboard|<suite>|<version>|<salt>|<i>")
    [:6 bytes])``: deterministic in (suite, version, salt, i), different for every salt,
    and never one of the development seeds (which are below 2**32).

    Parameters
    ----------
    suite : the suite.
    salt : a non-empty secret string.
    n : how many (default: as many as the suite's development seeds).
    """
    if not isinstance(salt, str) or not salt:
        raise LeaderboardError("test seeds need a non-empty salt (--salt S or the "
                               "SWARM_LEADERBOARD_SALT environment variable)")
    n = len(suite.dev_seeds) if n is None else int(n)
    out = []
    for i in range(n):
        text = f"swarm_envs-leaderboard|{suite.name}|{suite.version}|{salt}|{i}"
        digest = hashlib.sha256(text.encode()).digest()
        out.append(TEST_SEED_OFFSET + int.from_bytes(digest[:6], "big"))
    return out


test_seeds.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def salt_id(salt: str) -> str:
    """8 hex digits naming a salt in the records without revealing it."""
    return hashlib.sha256(f"salt|{salt}".encode()).hexdigest()[:8]


# ========================================================================== policies


class RandomPolicy:
    """Uniform random actions in each agent's action space (a floor for the tables),
    seeded by ``reset(seed)``."""

    name = "random"

    def __init__(self, action_dims: Mapping[str, int]) -> None:
        self.action_dims = dict(action_dims)
        self.rng = np.random.default_rng(0)

    @classmethod
    def for_env(cls, env: Any) -> RandomPolicy:
        """The policy for an env's agents (every action space is ``Box(-1, 1)``)."""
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


def _hierarchical(env: Any) -> Any:
    from baselines.scripted import HierarchicalPolicy

    return HierarchicalPolicy.for_env(env)


def _local_repulsion(env: Any) -> Any:
    from baselines.scripted import LocalRepulsionPolicy

    return LocalRepulsionPolicy.for_env(env)


def _straight_groups(env: Any) -> Any:
    from baselines.scripted import StraightGroupPolicy

    return StraightGroupPolicy.for_env(env)


def _orca(env: Any) -> Any:
    from baselines.orca import ORCAPolicy

    group = None
    if env.control == "both":
        from baselines.scripted import StraightGroupPolicy

        group = StraightGroupPolicy.for_env(env)
    return ORCAPolicy.for_env(env, group_policy=group)


def _random(env: Any) -> Any:
    return RandomPolicy.for_env(env)


def _orca_available() -> bool:
    from baselines.orca import orca_available

    return orca_available()


@dataclass(frozen=True)
class BuiltinPolicy:
    """A built-in baseline: its factory, the tracks it has a meaning on, and whether its
    dependencies are installed."""

    factory: Callable[[Any], Any]
    tracks: tuple[str, ...]
    description: str
    available: Callable[[], bool] = lambda: True
    missing_hint: str = ""


BUILTIN_POLICIES: dict[str, BuiltinPolicy] = {
    "hierarchical": BuiltinPolicy(
        _hierarchical, TRACKS,
        "the paper: robots follow their ellipse (eq. 4), groups avoid each other (eq. 5-7)"),
    "local_repulsion": BuiltinPolicy(
        _local_repulsion, ("robots", "both"),
        "the paper's comparison: robots to their own goals with local repulsion only"),
    "straight_groups": BuiltinPolicy(
        _straight_groups, ("groups", "both"),
        "groups straight to their goals without avoidance (robots as the hierarchy's)"),
    "orca": BuiltinPolicy(
        _orca, ("robots", "both"),
        "robots by ORCA (RVO2) to their own goals; groups straight on the both track",
        _orca_available, "install the orca extra: pip install 'swarm_envs[orca]'"),
    "random": BuiltinPolicy(_random, TRACKS, "uniform random actions"),
}


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``--policy`` value.

    Attributes
    ----------
    label : the name in records and tables (``LABEL=`` prefix, else the spec itself).
    kind : ``"builtin"``, ``"module"`` or ``"sb3"``.
    target : the built-in name, ``module:callable``, or the checkpoint path (absolute).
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


def parse_policy(value: str) -> PolicySpec:
    """Parse ``[LABEL=]hierarchical | [LABEL=]module:callable | [LABEL=]sb3:PATH``.

    Only the syntax is checked here; ``validate_policy`` checks that it can be loaded.
    """
    if not isinstance(value, str) or not value.strip():
        raise LeaderboardError(f"bad --policy value {value!r}: expected a built-in name "
                               f"({', '.join(BUILTIN_POLICIES)}), module:callable or "
                               "sb3:PATH")
    text = value.strip()
    label = None
    head, sep, rest = text.partition("=")
    if sep and head and all(ch.isalnum() or ch in "_.-" for ch in head) and ":" not in head:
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
    if text in BUILTIN_POLICIES:
        return PolicySpec(label or text, "builtin", text)
    raise LeaderboardError(f"unknown policy {value!r}: expected a built-in name "
                           f"({', '.join(BUILTIN_POLICIES)}), module:callable or sb3:PATH")


def _resolve_callable(target: str) -> Callable[..., Any]:
    """Import ``module:attr.attr`` and return the attribute (the module must be
    importable; the current directory is searched after the installed packages)."""
    module_name, _, attr = target.partition(":")
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.append(cwd)
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise LeaderboardError(f"policy {target!r}: cannot import module {module_name!r} "
                               f"({exc})") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise LeaderboardError(f"policy {target!r}: {module_name!r} has no attribute "
                                   f"{attr!r}") from None
    if not callable(obj):
        raise LeaderboardError(f"policy {target!r}: {attr!r} is not callable (expected a "
                               "factory called with the env)")
    return obj


_SB3_CACHE: dict[str, Any] = {}


def _sb3_policy(path: str) -> Any:
    """The checkpoint as an ``SB3Policy``, loaded once per process (it is stateless)."""
    if path not in _SB3_CACHE:
        from baselines.sb3 import SB3Policy

        _SB3_CACHE[path] = SB3Policy(path, deterministic=True)
    return _SB3_CACHE[path]


def validate_policy(spec: PolicySpec, track: str) -> None:
    """Check, before any work, that the policy exists and fits the track.

    Built-ins: known, available (``orca`` needs ``pyrvo``), meaningful on the track.
    ``module:callable``: importable and callable (this imports the user's module).
    ``sb3:PATH``: the file exists and loads (this runs the checkpoint's pickled code),
    and its kind of agent fits the track.
    """
    if spec.kind == "builtin":
        builtin = BUILTIN_POLICIES[spec.target]
        if track not in builtin.tracks:
            raise LeaderboardError(f"policy {spec.target!r} is not defined on the {track!r} "
                                   f"track (its tracks: {', '.join(builtin.tracks)})")
        if not builtin.available():
            raise LeaderboardError(f"policy {spec.target!r} is not available: "
                                   f"{builtin.missing_hint}")
    elif spec.kind == "module":
        _resolve_callable(spec.target)
    elif spec.kind == "sb3":
        path = Path(spec.target)
        if not path.is_file():
            what = "is a directory" if path.is_dir() else "does not exist"
            raise LeaderboardError(f"SB3 checkpoint {spec.target!r} {what}; expected a "
                                   "checkpoint file (sb3:PATH; only that exact path is "
                                   "opened)")
        if track == "both":
            raise LeaderboardError("an SB3 checkpoint acts for one kind of agent; use the "
                                   "robots or groups track, or a module:callable factory "
                                   "returning {'robot': ..., 'group': ...} for both")
        try:
            policy = _sb3_policy(spec.target)
        except ImportError as exc:
            raise LeaderboardError(f"sb3 policies need stable-baselines3 (pip install "
                                   f"'swarm_envs[train]'): {exc}") from exc
        except Exception as exc:
            raise LeaderboardError(f"cannot load SB3 checkpoint {spec.target!r}: "
                                   f"{type(exc).__name__}: {exc}") from exc
        expected = {"robots": "robot", "groups": "group"}[track]
        if policy.kind is not None and policy.kind != expected:
            raise LeaderboardError(f"SB3 checkpoint {spec.target!r} acts for {policy.kind} "
                                   f"agents; the {track!r} track needs {expected} agents")
    else:  # pragma: no cover - PolicySpec is built by parse_policy
        raise LeaderboardError(f"unknown policy kind {spec.kind!r}")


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


def build_policy(spec: PolicySpec, env: Any) -> _DictPolicy:
    """The policy of ``spec`` for ``env`` (in the process that runs the episode)."""
    if spec.kind == "builtin":
        policy = BUILTIN_POLICIES[spec.target].factory(env)
    elif spec.kind == "module":
        policy = _resolve_callable(spec.target)(env)
    else:
        policy = _sb3_policy(spec.target)
    return as_dict_policy(policy, env.control)


# ========================================================================== episodes


@dataclass(frozen=True)
class EpisodeTask:
    """Everything a worker needs to play one episode (picklable, plain data)."""

    suite: str
    suite_version: int
    config_id: str
    scenario: str
    env_arguments: Mapping[str, Any]
    config_hash: str
    track: str
    policy: PolicySpec
    seed_set: str
    seed: int
    salt_id: str | None = None

    @property
    def key(self) -> tuple:
        """The record's identity (``record_key``)."""
        return (self.suite, self.suite_version, self.config_hash, self.track,
                self.policy.label, self.seed)


def record_key(record: Mapping[str, Any]) -> tuple:
    """(suite, suite_version, config_hash, track, policy, seed): no two records share
    it; ``--resume`` skips the tasks whose key is already recorded."""
    return (record["suite"], record["suite_version"], record["config_hash"],
            record["track"], record["policy"], record["seed"])


def _json_safe(value: Any) -> Any:
    """Non-finite floats become None (strict JSON); numpy scalars Python scalars."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def scenario_fingerprint(env: Any) -> str:
    """12 hex digits of the resolved scenario and the sim's gains: changes when the
    package's defaults change, although the config (and its hash) stays the same."""
    sim = env.sim
    return _digest({"scenario": sim.scenario, "hierarchical": sim.hierarchical_gains,
                    "group": sim.group_gains, "flat": sim.flat_gains,
                    "controllers": [sim.robot_controller, sim.group_controller]})


def run_episode(task: EpisodeTask) -> dict[str, Any]:
    """Play one episode and return its record; never raises for a policy's error.

    The env is ``parallel_env(scenario, control=track, **config)``, reset with the task's
    seed; the policy is built for it and reset with the same seed; the episode runs until
    every agent is done (termination or truncation at ``max_cycles``). The record holds
    the sim's episode summary (``infos[agent]["episode_metrics"]``) and the summed
    rewards per agent kind, or, if the policy (or the env, on its actions) raised, status
    ``"failed"`` with the error.
    """
    import swarm_envs
    from swarm_envs.env import parallel_env

    start = time.perf_counter()
    record: dict[str, Any] = {
        "suite": task.suite, "suite_version": task.suite_version,
        "config_id": task.config_id, "scenario": task.scenario,
        "config_hash": task.config_hash, "track": task.track, "policy": task.policy.label,
        "policy_spec": task.policy.spec if task.policy.kind != "sb3" else
        f"sb3:{Path(task.policy.target).name}",
        "seed_set": task.seed_set, "seed": int(task.seed), "salt_id": task.salt_id,
        "package_version": swarm_envs.__version__,
    }
    caught: list[str] = []

    def collect(message: Any, category: type, *args: Any, **kwargs: Any) -> None:
        text = f"{category.__name__}: {message}"
        if text not in caught and len(caught) < 10:
            caught.append(text)

    step = -1
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = collect  # type: ignore[assignment]
        try:
            env = parallel_env(task.scenario, control=task.track, **dict(task.env_arguments))
            record["scenario_fingerprint"] = scenario_fingerprint(env)
            try:
                step = 0
                policy = build_policy(task.policy, env)
                obs, _ = env.reset(seed=int(task.seed))
                policy.reset(int(task.seed))
                robots = [a for a in env.possible_agents if a.startswith("robot_")]
                groups = [a for a in env.possible_agents if a.startswith("group_")]
                reward_robot = 0.0
                reward_group = 0.0
                infos: dict[str, Any] = {}
                terminations: dict[str, bool] = {}
                truncations: dict[str, bool] = {}
                while env.agents:
                    actions = policy(obs)
                    obs, rewards, terminations, truncations, infos = env.step(actions)
                    step += 1
                    if robots:
                        reward_robot += math.fsum(rewards[a] for a in robots)
                    if groups:
                        reward_group += math.fsum(rewards[a] for a in groups)
                summary = dict(next(iter(infos.values()))["episode_metrics"])
                summary["reward_robot"] = reward_robot if robots else None
                summary["reward_group"] = reward_group if groups else None
                summary["terminated"] = bool(any(terminations.values()))
                summary["truncated"] = bool(any(truncations.values()))
                record.update(status="ok", metrics=_json_safe(summary), error=None)
            finally:
                env.close()
        except Exception as exc:
            tb = traceback.format_exc()
            record.update(status="failed", metrics=None,
                          error=f"{type(exc).__name__}: {exc}"[:2000],
                          failed_at_step=step, traceback=tb[-6000:])
    record["warnings"] = caught
    record["wall_time"] = round(time.perf_counter() - start, 3)
    return record


# =========================================================================== records


class RecordStore:
    """The append-only ``records.jsonl`` of a run.

    ``append`` writes one full line with a single ``write`` on an ``O_APPEND``
    descriptor, then flushes it to disk (``fsync``); only the parent process writes. A run
    killed mid-write leaves at most a truncated last line, which ``load`` reports and
    skips and ``repair`` moves aside before new records are appended.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def load(self) -> tuple[list[dict[str, Any]], list[str]]:
        """The complete records, and a message per skipped line (truncated, not JSON, not
        a record, or a duplicate key)."""
        if not self.path.exists():
            return [], []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        tail = lines.pop()  # after the last newline: b"" unless truncated
        records: list[dict[str, Any]] = []
        problems: list[str] = []
        seen: set[tuple] = set()
        for number, raw in enumerate(lines, start=1):
            if not raw.strip():
                continue
            try:
                rec = json.loads(raw)
                key = record_key(rec)
            except (ValueError, KeyError, TypeError):
                problems.append(f"{self.path}: line {number} is not a record; skipped")
                continue
            if key in seen:
                problems.append(f"{self.path}: line {number} repeats a recorded episode "
                                f"{key}; skipped")
                continue
            seen.add(key)
            records.append(rec)
        if tail.strip():
            problems.append(f"{self.path}: line {len(lines) + 1} is truncated ({len(tail)} "
                            "bytes without a newline: the run was killed while writing); "
                            "skipped")
        return records, problems

    def repair(self) -> str | None:
        """Cut a truncated last line off the file (saving it next to the file as
        ``records.jsonl.partial``); returns a message if there was one."""
        if not self.path.exists():
            return None
        data = self.path.read_bytes()
        if not data or data.endswith(b"\n"):
            return None
        cut = data.rfind(b"\n") + 1
        partial = self.path.with_name(self.path.name + ".partial")
        with open(partial, "ab") as f:
            f.write(data[cut:] + b"\n")
        os.truncate(self.path, cut)
        return (f"{self.path}: removed a truncated last line ({len(data) - cut} bytes, kept "
                f"in {partial.name})")

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one record atomically: one write of the full line, then fsync."""
        line = (json.dumps(_json_safe(record), sort_keys=True, allow_nan=False,
                           separators=(",", ":")) + "\n").encode()
        if self._fd is None:
            created = not self.path.exists()
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if created:
                _fsync_dir(self.path.parent)
        view = memoryview(line)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        os.fsync(self._fd)

    def close(self) -> None:
        """Close the file."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ========================================================================= execution


def _worker_init() -> None:
    """Worker processes: one thread each for the numeric libraries."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if "torch" in sys.modules:  # pragma: no cover - only with SB3 policies
        sys.modules["torch"].set_num_threads(1)


def _execute_local(tasks: Sequence[EpisodeTask], workers: int
                   ) -> Iterator[tuple[EpisodeTask, dict[str, Any] | None, str | None]]:
    """Yield (task, record, None) as episodes finish, or (task, None, error) for an
    episode lost to a crashed worker process."""
    if workers <= 1:
        for task in tasks:
            yield task, run_episode(task), None
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_worker_init) as pool:
        futures = {pool.submit(run_episode, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    yield task, fut.result(), None
                except Exception as exc:  # a worker died (BrokenProcessPool) and the like
                    yield task, None, f"{type(exc).__name__}: {exc}"
        finally:
            for fut in futures:
                fut.cancel()


def _execute_ray(tasks: Sequence[EpisodeTask], address: str | None
                 ) -> Iterator[tuple[EpisodeTask, dict[str, Any] | None, str | None]]:
    """Yield results as Ray tasks finish (``ray.init(address)`` unless Ray is already
    initialised; a Ray instance started here is shut down at the end)."""
    import ray

    started = False
    if not ray.is_initialized():
        if address is None:  # a local instance, quiet
            ray.init(include_dashboard=False, log_to_driver=False)
        else:  # a cluster ("auto", "host:port" or a "ray://host:port" client)
            try:
                ray.init(address=address)
            except ConnectionError as exc:
                raise LeaderboardError(f"cannot reach the Ray cluster at {address!r} "
                                       f"(--ray-address): {exc}") from exc
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_episode)
        refs = {remote.remote(t): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        yield refs[ref], ray.get(ref), None
                    except Exception as exc:
                        yield refs[ref], None, f"{type(exc).__name__}: {exc}"
        finally:
            for ref in pending:
                ray.cancel(ref)
    finally:
        if started:
            ray.shutdown()


class _Progress:
    """A tqdm bar on a terminal, plain lines otherwise (or nothing)."""

    def __init__(self, total: int, mode: str, stream: TextIO) -> None:
        self.total, self.done, self.stream = total, 0, stream
        if mode == "auto":
            mode = "bar" if getattr(stream, "isatty", lambda: False)() else "lines"
        self.mode = mode
        self.bar = None
        if mode == "bar":
            try:
                from tqdm import tqdm
            except ImportError:
                self.mode = "lines"
            else:
                self.bar = tqdm(total=total, file=stream, unit="ep", dynamic_ncols=True)

    def update(self, task: EpisodeTask, status: str, wall: float | None) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{task.config_id} {task.policy.label}", refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            extra = f" ({wall:.1f} s)" if wall is not None else ""
            print(f"[{self.done}/{self.total}] {task.config_id} {task.policy.label} "
                  f"seed {task.seed}: {status}{extra}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ======================================================================== statistics


def iqm(values: Iterable[float]) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x,
    0.25)``, which cuts ``floor(n / 4)`` values at each end); NaN when empty."""
    from scipy import stats

    x = np.asarray(list(values), dtype=np.float64)
    if x.size == 0:
        return math.nan
    return float(stats.trim_mean(x, 0.25))


def _stat_fn(name: str) -> Callable[..., np.ndarray]:
    from scipy import stats

    if name == "mean":
        return lambda x, axis=-1: np.mean(x, axis=axis)
    if name == "iqm":
        return lambda x, axis=-1: stats.trim_mean(x, 0.25, axis=axis)
    raise ValueError(f"unknown statistic {name!r}; valid: mean, iqm")


def _bootstrap(data: tuple[np.ndarray, ...], statistic: Callable[..., np.ndarray],
               confidence: float, n_resamples: int, seed: int) -> tuple[float, float]:
    from scipy import stats

    params = inspect.signature(stats.bootstrap).parameters
    rng_arg = "rng" if "rng" in params else "random_state"
    res = stats.bootstrap(data, statistic, n_resamples=n_resamples, vectorized=True,
                          confidence_level=confidence, method="percentile",
                          **{rng_arg: np.random.default_rng(seed)})
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return lo, hi


def bootstrap_ci(values: Iterable[float], statistic: str = "iqm",
                 confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean or the IQM (``scipy.stats.bootstrap``,
    resampling the episodes; a fixed generator seed makes it reproducible).

    Returns (NaN, NaN) for fewer than two values, and (v, v) when all values equal v.
    """
    x = np.asarray(list(values), dtype=np.float64)
    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    return _bootstrap((x,), _stat_fn(statistic), confidence, n_resamples, seed)


def ratio_ci(reference: Iterable[float], values: Iterable[float],
             confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
             seed: int = 0) -> tuple[float, float]:
    """Bootstrap interval of ``IQM(reference) / IQM(values)``, both samples resampled
    independently; (NaN, NaN) with fewer than two values in either."""
    ref = np.asarray(list(reference), dtype=np.float64)
    x = np.asarray(list(values), dtype=np.float64)
    if ref.size < 2 or x.size < 2:
        return math.nan, math.nan
    if np.all(ref == ref[0]) and np.all(x == x[0]):
        value = float(ref[0] / x[0]) if x[0] != 0 else math.nan
        return value, value
    iqm_fn = _stat_fn("iqm")

    def ratio(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return iqm_fn(a, axis=axis) / iqm_fn(b, axis=axis)

    return _bootstrap((ref, x), ratio, confidence, n_resamples, seed)


def _metric_stats(values: list[float]) -> dict[str, Any]:
    x = [v for v in values if v is not None and math.isfinite(v)]
    if not x:
        return {"n": 0, "mean": None, "mean_ci": [None, None], "iqm": None,
                "iqm_ci": [None, None]}
    return {"n": len(x), "mean": float(np.mean(x)), "mean_ci": list(bootstrap_ci(x, "mean")),
            "iqm": iqm(x), "iqm_ci": list(bootstrap_ci(x, "iqm"))}


def compute_leaderboard(records: Iterable[Mapping[str, Any]], suite: Suite, track: str,
                        policies: Sequence[str], seeds: Sequence[int],
                        seed_set: str = "dev") -> dict[str, Any]:
    """Statistics and ranking from the records of one (suite, track, seeds) evaluation.

    Per configuration and policy: every metric's mean and IQM with 95 % bootstrap
    intervals over the successful episodes, the counts of episodes and failures, and the
    normalised score ``IQM(reference paper_time) / IQM(policy paper_time)`` (above 1:
    faster than the hierarchical baseline to get every robot past its checkpoint), in
    which a failed episode counts as never finishing (``paper_time`` = the horizon).
    Overall: policies ranked by the geometric mean of their scores over the
    configurations (ties: fewer failed episodes, then the better mean rank), with their
    mean rank (by the IQM of ``paper_time``, failures counted as the horizon) beside it.
    """
    wanted = set(seeds)
    by_cell: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    hashes = {c.hash: c for c in suite.configs}
    for rec in records:
        if (rec.get("suite") != suite.name or rec.get("suite_version") != suite.version
                or rec.get("track") != track or rec.get("config_hash") not in hashes
                or rec.get("policy") not in policies or rec.get("seed") not in wanted):
            continue
        config = hashes[rec["config_hash"]]
        by_cell.setdefault((config.id, rec["policy"]), []).append(rec)

    results: dict[str, dict[str, Any]] = {}
    primary: dict[str, dict[str, list[float]]] = {}
    for config in suite.configs:
        horizon = config.horizon
        results[config.id] = {}
        primary[config.id] = {}
        for policy in policies:
            recs = sorted(by_cell.get((config.id, policy), []), key=lambda r: r["seed"])
            ok = [r for r in recs if r.get("status") == "ok"]
            failed = [r for r in recs if r.get("status") != "ok"]
            metrics = {m: _metric_stats([r["metrics"].get(m) for r in ok]) for m in METRICS}
            imputed = [float(r["metrics"][PRIMARY_METRIC]) for r in ok] + \
                [float(horizon)] * len(failed)
            primary[config.id][policy] = imputed
            results[config.id][policy] = {
                "n": len(recs), "n_ok": len(ok), "n_failed": len(failed),
                "errors": sorted({r.get("error") or "" for r in failed})[:3],
                "metrics": metrics,
            }
        ref = primary[config.id].get(REFERENCE_POLICY, [])
        for policy in policies:
            vals = primary[config.id][policy]
            cell = results[config.id][policy]
            if ref and vals:
                cell["score"] = iqm(ref) / iqm(vals)
                cell["score_ci"] = list(ratio_ci(ref, vals))
            else:
                cell["score"], cell["score_ci"] = None, [None, None]
            cell["primary_iqm"] = iqm(vals) if vals else None

    from scipy.stats import rankdata

    ranks: dict[str, list[float]] = {p: [] for p in policies}
    for config in suite.configs:
        present = [p for p in policies if results[config.id][p]["primary_iqm"] is not None]
        if not present:
            continue
        r = rankdata([results[config.id][p]["primary_iqm"] for p in present])
        for p, value in zip(present, r, strict=True):
            ranks[p].append(float(value))
    ranking = []
    for p in policies:
        scores = [results[c.id][p]["score"] for c in suite.configs
                  if results[c.id][p]["score"] is not None]
        positive = [s for s in scores if s > 0 and math.isfinite(s)]
        geo = float(np.exp(np.mean(np.log(positive)))) if positive else None
        ranking.append({
            "policy": p, "score": geo, "mean_rank": float(np.mean(ranks[p])) if ranks[p]
            else None, "n_configs": len(scores),
            "n_episodes": sum(results[c.id][p]["n"] for c in suite.configs),
            "n_failed": sum(results[c.id][p]["n_failed"] for c in suite.configs),
        })
    ranking.sort(key=lambda e: (-(e["score"] if e["score"] is not None else -math.inf),
                                e["n_failed"],
                                e["mean_rank"] if e["mean_rank"] is not None else math.inf,
                                e["policy"]))
    for i, entry in enumerate(ranking, start=1):
        entry["rank"] = i
    import swarm_envs

    return _json_safe({
        "suite": suite.name, "suite_version": suite.version, "suite_hash": suite.hash,
        "track": track, "seed_set": seed_set, "seeds": list(seeds),
        "package_version": swarm_envs.__version__,
        "primary_metric": PRIMARY_METRIC, "reference_policy": REFERENCE_POLICY,
        "confidence": CONFIDENCE, "n_resamples": N_RESAMPLES,
        "policies": list(policies),
        "configs": [{"id": c.id, "config_hash": c.hash, **c.to_dict()} for c in suite.configs],
        "results": results,
        "ranking": ranking,
    })


# =========================================================================== outputs


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    v = float(value)
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits}g}"
    if abs(v) >= 100:
        return f"{v:.0f}"
    if abs(v) >= 10:
        return f"{v:.1f}"
    return f"{v:.{digits - 1}f}" if abs(v) >= 1 else f"{v:.{digits}f}"


def _fmt_ci(value: Any, ci: Sequence[Any]) -> str:
    if value is None:
        return "–"
    if ci is None or ci[0] is None:
        return _fmt(value)
    return f"{_fmt(value)} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return out


def summary_markdown(board: Mapping[str, Any]) -> str:
    """The ranking, the primary metric and the score tables (what the CLI prints)."""
    policies = board["policies"]
    lines = [f"## Ranking (suite {board['suite']} v{board['suite_version']} "
             f"[{board['suite_hash']}], track {board['track']}, {board['seed_set']} seeds "
             f"x{len(board['seeds'])})", ""]
    lines += _table(
        ["rank", "policy", "score (geo. mean)", "mean rank", "configs", "episodes",
         "failed"],
        [[str(e["rank"]), e["policy"], _fmt(e["score"]), _fmt(e["mean_rank"]),
          str(e["n_configs"]), str(e["n_episodes"]), str(e["n_failed"])]
         for e in board["ranking"]])
    label = METRICS[PRIMARY_METRIC][0]
    lines += ["", f"## {label}: IQM [95 % CI] (lower is better)", ""]
    rows = []
    for c in board["configs"]:
        cells = board["results"][c["id"]]
        row = [c["id"]]
        for p in policies:
            m = cells[p]["metrics"][PRIMARY_METRIC]
            text = _fmt_ci(m["iqm"], m["iqm_ci"])
            if cells[p]["n_failed"]:
                text += f" ({cells[p]['n_failed']} failed)"
            row.append(text)
        rows.append(row)
    lines += _table(["config"] + list(policies), rows)
    lines += ["", f"## Score: IQM {PRIMARY_METRIC} of {board['reference_policy']} / the "
              "policy's [95 % CI] (above 1 is better)", ""]
    rows = [[c["id"]] + [_fmt_ci(board["results"][c["id"]][p]["score"],
                                 board["results"][c["id"]][p]["score_ci"])
                         for p in policies] for c in board["configs"]]
    lines += _table(["config"] + list(policies), rows)
    return "\n".join(lines) + "\n"


def to_markdown(board: Mapping[str, Any]) -> str:
    """The full ``leaderboard.md``: summary, then every metric per configuration."""
    lines = [f"# swarm_envs leaderboard: suite {board['suite']} v{board['suite_version']}, "
             f"track {board['track']}", "",
             f"Package {board['package_version']}; {board['seed_set']} seeds "
             f"{', '.join(str(s) for s in board['seeds'])}; intervals are 95 % percentile "
             f"bootstraps ({board['n_resamples']} resamples) over episodes; IQM is the "
             "interquartile mean. Statistics are over successful episodes; in the score a "
             "failed episode counts as never finishing.", ""]
    lines += [summary_markdown(board).rstrip("\n"), ""]
    lines += ["## Configurations", ""]
    lines += _table(["config", "hash", "scenario", "arguments"],
                    [[c["id"], f"`{c['config_hash']}`", c["scenario"],
                      ", ".join(f"{k}={v}" for k, v in {**c["kwargs"],
                                                         **c["env_kwargs"]}.items())]
                     for c in board["configs"]])
    for c in board["configs"]:
        cells = board["results"][c["id"]]
        lines += ["", f"## {c['id']} (`{c['config_hash']}`): mean / IQM [95 % CI]", ""]
        header = ["metric"] + list(board["policies"])
        rows = [["episodes (failed)"] + [f"{cells[p]['n']} ({cells[p]['n_failed']})"
                                         for p in board["policies"]]]
        for m, (label, lower) in METRICS.items():
            if all(cells[p]["metrics"][m]["n"] == 0 for p in board["policies"]):
                continue
            row = [f"{label} {'↓' if lower else '↑'}"]
            for p in board["policies"]:
                s = cells[p]["metrics"][m]
                row.append(f"{_fmt(s['mean'])} / {_fmt_ci(s['iqm'], s['iqm_ci'])}"
                           if s["n"] else "–")
            rows.append(row)
        lines += _table(header, rows)
        errors = {p: cells[p]["errors"] for p in board["policies"] if cells[p]["n_failed"]}
        for p, errs in errors.items():
            shown = (" ".join(e.replace("`", "'").split()) for e in errs)
            lines.append(f"\n{p} failed: " + "; ".join(f"`{e}`" for e in shown))
    return "\n".join(lines) + "\n"


def write_plots(board: Mapping[str, Any], out: Path) -> list[Path]:
    """``paper_time.png`` (IQM with intervals), ``score.png`` (normalised score) and
    ``metrics.png`` (IQM of six more metrics), grouped by configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = [c["id"] for c in board["configs"]]
    policies = board["policies"]
    x = np.arange(len(configs))
    width = 0.8 / max(1, len(policies))

    def bars(ax: Any, metric: str | None) -> None:
        for k, p in enumerate(policies):
            vals, lo, hi = [], [], []
            for c in configs:
                cell = board["results"][c][p]
                if metric is None:
                    v, ci = cell["score"], cell["score_ci"]
                else:
                    v, ci = cell["metrics"][metric]["iqm"], cell["metrics"][metric]["iqm_ci"]
                v = math.nan if v is None else v
                vals.append(v)
                lo.append(v - ci[0] if ci[0] is not None else 0.0)
                hi.append(ci[1] - v if ci[1] is not None else 0.0)
            ax.bar(x + (k - (len(policies) - 1) / 2) * width, vals, width, label=p,
                   yerr=[np.maximum(lo, 0), np.maximum(hi, 0)], capsize=2)
        ax.set_xticks(x)
        ax.set_xticklabels(configs, rotation=30, ha="right", fontsize=8)

    paths = []
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(configs) + 2), 4))
    bars(ax, PRIMARY_METRIC)
    ax.set_ylabel(f"{METRICS[PRIMARY_METRIC][0]}, IQM and 95 % CI")
    ax.set_title(f"{board['suite']} v{board['suite_version']}, track {board['track']}")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "paper_time.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(configs) + 2), 4))
    bars(ax, None)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_ylabel(f"score vs {board['reference_policy']} (higher is better)")
    ax.set_title(f"normalised score, {board['suite']} v{board['suite_version']}, "
                 f"track {board['track']}")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "score.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    more = ["makespan", "success_rate", "collisions_per_robot_minute", "cohesion",
            "stall_fraction", "min_clearance"]
    fig, axes = plt.subplots(2, 3, figsize=(max(9, 1.6 * len(configs) + 4), 6.5))
    for ax, m in zip(axes.ravel(), more, strict=True):
        bars(ax, m)
        ax.set_title(f"{METRICS[m][0]} {'(lower better)' if METRICS[m][1] else ''}",
                     fontsize=9)
    axes.ravel()[2].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "metrics.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


# =============================================================================== run


@dataclass
class RunResult:
    """What ``run`` did.

    Attributes
    ----------
    board : the leaderboard (``compute_leaderboard``), as written to leaderboard.json.
    records : the records of this evaluation (every task's, sorted by key).
    n_new : episodes run now; n_skipped : episodes already recorded (``--resume``).
    lost : episodes lost to a crashed worker (not recorded; rerun with ``--resume``).
    problems : messages about skipped lines of the records file.
    outputs : the files written.
    wall_time : seconds.
    complete : every task has a record.
    """

    board: dict[str, Any] | None
    records: list[dict[str, Any]]
    n_new: int
    n_skipped: int
    lost: list[str]
    problems: list[str]
    outputs: list[Path]
    wall_time: float
    complete: bool


def _consistency_warnings(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Records of one evaluation made with different package versions or scenario
    defaults (a resumed run after an upgrade)."""
    out = []
    versions = sorted({str(r.get("package_version")) for r in records})
    if len(versions) > 1:
        out.append(f"the records come from package versions {versions}")
    prints: dict[str, set[str]] = {}
    for r in records:
        if r.get("scenario_fingerprint"):
            prints.setdefault(r["config_id"], set()).add(r["scenario_fingerprint"])
    changed = sorted(c for c, fp in prints.items() if len(fp) > 1)
    if changed:
        out.append(f"the scenario defaults changed between records of {changed} (same "
                   "config, different resolved parameters); rerun them in a fresh --out")
    return out


def _default_policies(track: str, notes: list[str]) -> list[PolicySpec]:
    specs = []
    for name, builtin in BUILTIN_POLICIES.items():
        if track not in builtin.tracks:
            continue
        if not builtin.available():
            notes.append(f"policy {name!r} skipped: {builtin.missing_hint}")
            continue
        specs.append(PolicySpec(name, "builtin", name))
    return specs


def plan(suite: str | Suite = "quick", track: str = "robots",
         policies: Sequence[str | PolicySpec] | None = None, *, seeds: str = "dev",
         salt: str | None = None, n_seeds: int | None = None,
         notes: list[str] | None = None) -> tuple[Suite, list[PolicySpec], list[int],
                                                   list[EpisodeTask]]:
    """Validate the arguments and list the episodes (no episode runs here).

    Raises
    ------
    LeaderboardError
        For an unknown suite or track, a bad or unloadable policy, a missing checkpoint,
        test seeds without a salt, or a bad seed count.
    """
    notes = [] if notes is None else notes
    suite = get_suite(suite)
    if track not in TRACKS:
        raise LeaderboardError(f"unknown track {track!r}; valid: {', '.join(TRACKS)}")
    if n_seeds is not None and (isinstance(n_seeds, bool) or int(n_seeds) < 1):
        raise LeaderboardError(f"--n-seeds must be >= 1, got {n_seeds!r}")
    if seeds == "dev":
        seed_list = dev_seeds(suite, n_seeds)
        sid = None
    elif seeds == "test":
        if salt is None:
            salt = os.environ.get("SWARM_LEADERBOARD_SALT")
        seed_list = test_seeds(suite, salt or "", n_seeds)
        sid = salt_id(salt or "")
    else:
        raise LeaderboardError(f"unknown seed set {seeds!r}; valid: dev, test")

    if policies is None or len(policies) == 0:
        specs = _default_policies(track, notes)
    else:
        specs = [p if isinstance(p, PolicySpec) else parse_policy(p) for p in policies]
    labels = [s.label for s in specs]
    dupes = sorted({x for x in labels if labels.count(x) > 1})
    if dupes:
        raise LeaderboardError(f"policy label(s) {dupes} given twice; name them with "
                               "LABEL=SPEC")
    if REFERENCE_POLICY not in labels:
        specs.insert(0, PolicySpec(REFERENCE_POLICY, "builtin", REFERENCE_POLICY))
        notes.append(f"added {REFERENCE_POLICY!r}: the score is normalised by it")
    for spec in specs:
        validate_policy(spec, track)
    tasks = [EpisodeTask(suite.name, suite.version, c.id, c.scenario, c.env_arguments(),
                         c.hash, track, spec, seeds, int(seed), sid)
             for c in suite.configs for spec in specs for seed in seed_list]
    return suite, specs, seed_list, tasks


def _holds_exactly(store: RecordStore, tasks: Sequence[EpisodeTask]) -> bool:
    """True when the store's records are exactly the plan's episodes, all recorded by
    this package version, and nothing in it is damaged."""
    import swarm_envs

    records, problems = store.load()
    keys = [record_key(r) for r in records]
    return (not problems and len(keys) == len(set(keys)) == len(tasks)
            and set(keys) == {t.key for t in tasks}
            and all(r.get("package_version") == swarm_envs.__version__ for r in records))


def run(suite: str | Suite = "quick", track: str = "robots",
        policies: Sequence[str | PolicySpec] | None = None, *, seeds: str = "dev",
        salt: str | None = None, n_seeds: int | None = None,
        out: str | os.PathLike | None = None, resume: bool = False,
        workers: int | None = None, backend: str = "local", ray_address: str | None = None,
        progress: str = "auto", plots: bool = True, max_episodes: int | None = None,
        log: TextIO | None = None) -> RunResult:
    """Evaluate policies on a suite and write the records, tables and plots.

    Parameters
    ----------
    suite : a suite name (``SUITES``) or a ``Suite``.
    track : ``"robots"``, ``"groups"`` or ``"both"``.
    policies : ``--policy`` values or ``PolicySpec``; default every built-in baseline
        defined on the track and installed (the hierarchical reference is always added).
    seeds : ``"dev"`` (the suite's public seeds) or ``"test"`` (derived from ``salt``).
    salt : the test-seed salt (default ``$SWARM_LEADERBOARD_SALT``).
    n_seeds : use this many seeds (default: as many as the suite's dev seeds).
    out : output directory (default ``leaderboard/<suite>-<track>-<seeds>``).
    resume : continue from an existing ``records.jsonl`` (skip recorded episodes); without
        it an existing non-empty records file is an error.
    workers : local worker processes (default: the CPUs available; 1 runs in-process).
    backend : ``"local"`` or ``"ray"``.
    ray_address : ``ray.init(address=...)`` (default: a local Ray instance, or the one
        already initialised).
    progress : ``"auto"`` (a bar on a terminal, lines otherwise), ``"bar"``, ``"lines"``,
        ``"none"``.
    plots : write the PNG plots.
    max_episodes : stop after this many new episodes (as if killed; for tests).
    log : where progress and notes go (default stderr).

    Raises
    ------
    LeaderboardError
        For bad arguments, before any episode runs.
    """
    log = sys.stderr if log is None else log
    t0 = time.perf_counter()
    notes: list[str] = []
    suite_obj, specs, seed_list, tasks = plan(suite, track, policies, seeds=seeds, salt=salt,
                                              n_seeds=n_seeds, notes=notes)
    if backend not in ("local", "ray"):
        raise LeaderboardError(f"unknown backend {backend!r}; valid: local, ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise LeaderboardError("--backend ray needs Ray: pip install "
                                   "'swarm_envs[ray]'") from exc
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
    if isinstance(workers, bool) or int(workers) < 1:
        raise LeaderboardError(f"--workers must be >= 1, got {workers!r}")
    if progress not in ("auto", "bar", "lines", "none"):
        raise LeaderboardError(f"unknown progress mode {progress!r}")
    out_dir = Path(out if out is not None else
                   os.path.join("leaderboard", f"{suite_obj.name}-{track}-{seeds}"))
    if out_dir.exists() and not out_dir.is_dir():
        raise LeaderboardError(f"--out {str(out_dir)!r} exists and is not a directory")
    store = RecordStore(out_dir / RECORDS_FILE)
    if store.path.exists() and store.path.stat().st_size > 0 and not resume:
        if not _holds_exactly(store, tasks):
            raise LeaderboardError(f"{store.path} already holds records; pass --resume to "
                                   "continue that run, or choose another --out")
        # Running the same command again (the README's first one) shows the finished
        # table instead of failing; nothing is rerun or overwritten.
        notes.append(f"{store.path} already holds all {len(tasks)} episodes of this plan; "
                     "showing them (choose another --out, or delete it, to run again)")
        resume = True
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LeaderboardError(f"cannot create the output directory {str(out_dir)!r} "
                               f"(--out): {exc.strerror or exc}") from exc

    for note in notes:
        print(f"note: {note}", file=log)
    problems: list[str] = []
    existing: list[dict[str, Any]] = []
    if resume:
        existing, problems = store.load()
        fixed = store.repair()
        for msg in problems + ([fixed] if fixed else []):
            print(f"warning: {msg}", file=log)
    done_keys = {record_key(r) for r in existing}
    todo = [t for t in tasks if t.key not in done_keys]
    if max_episodes is not None:
        todo = todo[: int(max_episodes)]
    n_skipped = sum(t.key in done_keys for t in tasks)
    if n_skipped:
        print(f"resume: {n_skipped} of {len(tasks)} episodes already recorded", file=log)

    new: list[dict[str, Any]] = []
    lost: list[str] = []
    bar = _Progress(len(todo), progress, log)
    interrupted = False
    try:
        results = (_execute_ray(todo, ray_address) if backend == "ray"
                   else _execute_local(todo, min(int(workers), max(1, len(todo)))))
        for task, record, error in results:
            if record is None:
                lost.append(f"{task.config_id} {task.policy.label} seed {task.seed}: {error}")
                bar.update(task, "lost", None)
                continue
            store.append(record)
            new.append(record)
            bar.update(task, record["status"], record.get("wall_time"))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        store.close()
    if interrupted:
        print(f"interrupted: {len(new)} new episodes recorded in {store.path}; run again "
              "with --resume to continue", file=log)
        raise KeyboardInterrupt
    for msg in lost:
        print(f"lost (worker crashed, not recorded; rerun with --resume): {msg}", file=log)

    task_keys = {t.key for t in tasks}
    records = sorted((r for r in existing + new if record_key(r) in task_keys),
                     key=lambda r: [str(x) for x in record_key(r)])
    for msg in _consistency_warnings(records):
        print(f"warning: {msg}", file=log)
    complete = len(records) == len(tasks)
    outputs: list[Path] = [store.path]
    board = None
    if records:
        board = compute_leaderboard(records, suite_obj, track, [s.label for s in specs],
                                    seed_list, seeds)
        board["complete"] = complete
        md = out_dir / "leaderboard.md"
        md.write_text(to_markdown(board))
        js = out_dir / "leaderboard.json"
        js.write_text(json.dumps(board, indent=1, sort_keys=False, allow_nan=False) + "\n")
        outputs += [md, js]
        if plots:
            try:
                outputs += write_plots(board, out_dir)
            except ImportError as exc:
                print(f"note: no plots ({exc}; pip install 'swarm_envs[leaderboard]')",
                      file=log)
    return RunResult(board, records, len(new), n_skipped, lost, problems, outputs,
                     time.perf_counter() - t0, complete)


# =============================================================================== CLI


def _list_text() -> str:
    lines = ["Suites:"]
    for s in SUITES.values():
        if s.hidden:
            continue
        lines.append(f"  {s.name} (version {s.version}, hash {s.hash}): {s.description}; "
                     f"dev seeds {list(s.dev_seeds)}")
        for c in s.configs:
            args = ", ".join(f"{k}={v}" for k, v in c.env_arguments().items())
            lines.append(f"    {c.id:<22} {c.hash}  {c.scenario}({args})")
    lines.append("Built-in policies:")
    for name, b in BUILTIN_POLICIES.items():
        avail = "" if b.available() else f"  [not installed: {b.missing_hint}]"
        lines.append(f"  {name:<16} tracks {', '.join(b.tracks)}: {b.description}{avail}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm-leaderboard`` argument parser."""
    visible = [n for n, s in SUITES.items() if not s.hidden]
    p = argparse.ArgumentParser(
        prog="swarm-leaderboard",
        description="Evaluate policies on a frozen swarm_envs suite and write records, "
                    "tables and plots. SB3 checkpoints and module:callable policies run "
                    "code: only name files and modules you trust.")
    p.add_argument("--suite", default="quick", help=f"suite ({', '.join(visible)}; "
                   "default quick)")
    p.add_argument("--track", default="robots", help="level the policy controls: robots, "
                   "groups or both (default robots)")
    p.add_argument("--policy", action="append", dest="policies", metavar="[LABEL=]SPEC",
                   help="built-in name, module:callable (a factory called with the env) or "
                   "sb3:PATH; repeatable; default every installed built-in of the track")
    p.add_argument("--seeds", default="dev", help="dev (public) or test (from --salt)")
    p.add_argument("--salt", default=None, help="secret salt of the test seeds (default "
                   "$SWARM_LEADERBOARD_SALT)")
    p.add_argument("--n-seeds", type=int, default=None, help="number of seeds")
    p.add_argument("--out", default=None, help="output directory (default "
                   "leaderboard/<suite>-<track>-<seeds>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run "
                   "(skip the recorded episodes)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes "
                   "(default: the CPUs available)")
    p.add_argument("--backend", default="local", choices=("local", "ray"))
    p.add_argument("--ray-address", default=None, help="address of a Ray cluster "
                   "(default: start a local instance)")
    p.add_argument("--progress", default="auto", choices=("auto", "bar", "lines", "none"))
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--list", action="store_true", help="list suites and policies and exit")
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The ``swarm-leaderboard`` console script; returns the exit status (0 when every
    episode is recorded, 1 when some were lost, 2 for bad arguments)."""
    args = build_parser().parse_args(argv)
    if args.list:
        print(_list_text())
        return 0
    try:
        result = run(args.suite, args.track, args.policies, seeds=args.seeds, salt=args.salt,
                     n_seeds=args.n_seeds, out=args.out, resume=args.resume,
                     workers=args.workers,
                     backend=args.backend, ray_address=args.ray_address,
                     progress=args.progress, plots=not args.no_plots,
                     max_episodes=args.stop_after)
    except LeaderboardError as exc:
        print(f"swarm-leaderboard: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    try:
        if result.board is not None:
            print(summary_markdown(result.board))
        print(f"{result.n_new} episodes run, {result.n_skipped} resumed, {len(result.lost)} "
              f"lost; {result.wall_time:.1f} s; wrote "
              + ", ".join(str(p) for p in result.outputs), flush=True)
    except BrokenPipeError:  # e.g. piped into head; the files are written
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    if not result.complete:
        print("incomplete: run again with --resume to finish", file=sys.stderr)
    return 0 if result.complete else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
