"""Frozen, versioned suites of scenario configurations, identified by content hashes.

A suite (``Suite``) is a list of ``ScenarioConfig`` entries, each a registered scenario
with every keyword argument that matters spelled out, plus the suite's public
development seeds. ``config_hash`` identifies an entry by its content (not its label),
``Suite.hash`` the whole suite; records carry both, so that records of two versions of a
suite are never mixed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from swarm_envs.leaderboard.canonical import canonical, digest
from swarm_envs.leaderboard.errors import LeaderboardError

#: Which level the evaluated policy controls (the ``control`` of ``parallel_env``).
TRACKS: tuple[str, ...] = ("robots", "groups", "both")

#: Salt-derived test seeds start here, above every development seed.
TEST_SEED_OFFSET = 1 << 32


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
        return {"scenario": self.scenario, "kwargs": canonical(dict(self.kwargs)),
                "env_kwargs": canonical(dict(self.env_kwargs))}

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
    return digest(config.to_dict())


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
        return digest({"name": self.name, "version": self.version,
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


def _walled(id: str, scenario: str, **kwargs: Any) -> ScenarioConfig:
    """An entry of a scene with walls: its observations hold the 4 nearest walls."""
    return ScenarioConfig(id, scenario, kwargs, {"n_wall_points": 4})


def _headon(n: int, contact: str, max_cycles: int) -> ScenarioConfig:
    # the distance the suites were frozen with (headon's default grows with large groups)
    return _cfg(f"headon-{n}-{contact}", "headon", n_robots=n, n_groups=2,
                robot_model="holonomic", contact=contact, max_cycles=max_cycles,
                distance=24.0)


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
        # as its records were measured: blind to walls in the robots' F_r and in the
        # observations, which the scene's defaults now both include
        ScenarioConfig("bottleneck-40x2", "bottleneck",
                       dict(n_robots=40, n_groups=2, robot_model="holonomic",
                            contact="slide", max_cycles=2000, distance=24.0, door_width=6.0,
                            wall_thickness=0.5, wall_repulsion=False),
                       {"n_wall_points": 0}),
        _cfg("scale-1000x8", "scale", n_robots=1000, n_groups=8, robot_model="holonomic",
             contact="slide", max_cycles=3000),
    ),
    dev_seeds=tuple(range(10)),
)

#: v0's entries and the scenes with walls: the doorway of ``bottleneck`` in the paper's
#: setup (unicycles, stall) and with a door half as wide, a long corridor, a + junction.
#: Every obstacle entry names its geometry, turns the robots' wall repulsion on
#: (``wall_repulsion``), for every method alike, and gives the observations the 4 nearest
#: walls (``n_wall_points``).
V1 = Suite(
    name="v1",
    version=1,
    description="v0 and scenes with walls: doorways, a corridor, a junction",
    configs=V0.configs + (
        _walled("bottleneck-40x2-stall", "bottleneck", n_robots=40, n_groups=2,
                robot_model="unicycle", contact="stall", max_cycles=3000, distance=24.0,
                door_width=6.0, wall_thickness=0.5, wall_repulsion=True),
        _walled("bottleneck-40x2-door3", "bottleneck", n_robots=40, n_groups=2,
                robot_model="holonomic", contact="slide", max_cycles=3000, distance=24.0,
                door_width=3.0, wall_thickness=0.5, wall_repulsion=True),
        _walled("corridor-40x2", "corridor", n_robots=40, n_groups=2,
                robot_model="holonomic", contact="slide", max_cycles=3000, corridor_width=5.0,
                corridor_length=12.0, wall_repulsion=True),
        _walled("cross_corridors-4x10", "cross_corridors", n_robots=40, n_groups=4,
                robot_model="holonomic", contact="slide", max_cycles=3000, corridor_width=7.0,
                arm_length=12.0, wall_repulsion=True),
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

#: One tiny episode per policy, for the tests that run many policies.
SMOKE_SUITE = Suite(
    name="_smoke",
    version=0,
    description="one tiny config and seed for the tests",
    configs=TEST_SUITE.configs[:1],
    dev_seeds=(0,),
    hidden=True,
)

SUITES: dict[str, Suite] = {s.name: s for s in (QUICK, V0, V1, TEST_SUITE, SMOKE_SUITE)}


def get_suite(suite: str | Suite) -> Suite:
    """The suite of that name (or the ``Suite`` itself); LeaderboardError if unknown."""
    if isinstance(suite, Suite):
        return suite
    if suite not in SUITES:
        shown = ", ".join(n for n, s in SUITES.items() if not s.hidden)
        raise LeaderboardError(f"unknown suite {suite!r}; valid: {shown}")
    return SUITES[suite]
