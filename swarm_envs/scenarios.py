"""Scenario specifications and the registry of named scenarios.

A scenario is data (``Scenario``): where each group starts and how spread out, where it
goes, its checkpoint line, the arena and its obstacles, the robot model, the contact model
and the controllers' default gains. A named scenario is one registered definition
(``register_scenario``, in the style of VMAS scenario files): a keyword-only builder
function with validated keyword arguments, a one-line summary, the part of the paper it
stands for, and the small size the tests run it at. ``make_scenario(name, **kwargs)``
looks one up; ``SCENARIOS`` maps each name to its ``ScenarioDefinition``; every scenario
test, the README's scenario table and the PettingZoo registration read that mapping.

Every builder takes the keyword arguments ``COMMON_PARAMETERS`` (``n_robots``,
``n_groups``, ``robot_radius``, ``robot_model``, ``contact``, ``max_cycles``, ``dt``),
validated by ``common_parameters``, plus its own extras, and assembles the ``Scenario``
with ``build_scenario`` (group sizes, start spreads, arena, model parameters, default
gains). A new scenario is one such definition (see the README's "Extending" section).

Robot placement (``place_robots``) draws each group from a normal distribution over its
start area without overlaps: it samples sites of a hexagonal lattice with probabilities
from the normal density (Gumbel top-k, vectorised) and jitters them within the lattice's
spare space.
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from swarm_envs import validation
from swarm_envs.control import FlatGains, GroupGains, HierarchicalGains, RepulsionGains
from swarm_envs.robots import ROBOT_MODELS, model_defaults
from swarm_envs.world import CONTACT_MODELS

__all__ = [
    "ABSTRACTION_MARGIN_RADII",
    "COMMON_PARAMETERS",
    "CONTACT_MODELS",
    "ENV_VERSION",
    "ROBOT_MODELS",
    "SCENARIOS",
    "Scenario",
    "ScenarioDefinition",
    "build_scenario",
    "common_parameters",
    "env_id",
    "headon_distance",
    "make_scenario",
    "place_robots",
    "start_sites",
    "register_scenario",
    "scenario_table",
]

#: Robots start inside their group's abstraction by this many robot radii (the centre's
#: radial distance), so that each starts clear of the wall's steepest part.
ABSTRACTION_MARGIN_RADII = 2.2

#: The keyword arguments every scenario builder takes.
COMMON_PARAMETERS: tuple[str, ...] = ("n_robots", "n_groups", "robot_radius", "robot_model",
                                      "contact", "max_cycles", "dt")


@dataclass(frozen=True)
class Scenario:
    """A scenario as data; build one with ``make_scenario``.

    Attributes
    ----------
    name : registry name.
    group_sizes : (G,) robots per group (robots are numbered group by group).
    starts, goals : (G, 2) group start centres and goals.
    spreads : (G, 2) standard deviations of the start distribution along and across the
        direction of travel.
    checkpoint_fraction : the paper's time measure: a group's checkpoint line is normal to
        its start-to-goal direction at this fraction of the way.
    arena : (xmin, ymin, xmax, ymax) walled rectangle.
    obstacles : static convex polygons, each (k, 2).
    robot_radius, robot_model, model_params, contact, dt, max_cycles : the world.
    spacing : lattice spacing of the start placement (centre to centre).
    goal_radius : if set, a robot is at its goal inside this disk around its group's goal;
        otherwise inside its start abstraction translated to the goal.
    circular_groups : abstract every group as a circle (the paper's Fig. 6 setup).
    hierarchical, group, flat : default gains of the scripted controllers.
    """

    name: str
    group_sizes: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    spreads: np.ndarray
    arena: tuple[float, float, float, float]
    robot_radius: float
    robot_model: str
    model_params: dict[str, float]
    contact: str
    dt: float
    max_cycles: int
    checkpoint_fraction: float = 0.75
    obstacles: tuple[np.ndarray, ...] = ()
    spacing: float = 0.0
    goal_radius: float | None = None
    circular_groups: bool = False
    hierarchical: HierarchicalGains = field(default_factory=HierarchicalGains)
    group: GroupGains = field(default_factory=GroupGains)
    flat: FlatGains = field(default_factory=FlatGains)

    @property
    def n_robots(self) -> int:
        return int(self.group_sizes.sum())

    @property
    def n_groups(self) -> int:
        return len(self.group_sizes)

    @property
    def group_of(self) -> np.ndarray:
        """(N,) group index of each robot."""
        return np.repeat(np.arange(self.n_groups), self.group_sizes)

    @property
    def max_speed(self) -> float:
        return float(self.model_params["max_speed"])


# ----------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class ScenarioDefinition:
    """One registered scenario.

    Attributes
    ----------
    name : the registry name (``make_scenario(name)``, ``env_id(name)``).
    build : the keyword-only builder; it returns the ``Scenario``.
    summary : what the scenario is, in one line (the README's scenario table).
    paper : the part of the paper it stands for ("" for none).
    test_size : keyword arguments of a small instance that the scripted baselines finish
        within its ``max_cycles``: every scenario test runs the scenario at this size.
    """

    name: str
    build: Callable[..., Scenario]
    summary: str
    paper: str
    test_size: Mapping[str, object]

    @property
    def defaults(self) -> dict[str, object]:
        """The builder's keyword arguments and their defaults."""
        return {k: p.default for k, p in inspect.signature(self.build).parameters.items()}

    def make(self, **kwargs: object) -> Scenario:
        """The scenario for these keyword arguments; an unknown one is a ValueError naming
        it and listing the valid ones."""
        valid = set(inspect.signature(self.build).parameters)
        unknown = sorted(set(kwargs) - valid)
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown} for scenario {self.name!r}; "
                             f"valid: {sorted(valid)}")
        scenario = self.build(**kwargs)
        if not isinstance(scenario, Scenario) or scenario.name != self.name:
            raise TypeError(f"the builder of scenario {self.name!r} must return a Scenario "
                            f"named {self.name!r}, got {scenario!r:.80}")
        return scenario


#: The registered scenarios by name, in registration order.
SCENARIOS: dict[str, ScenarioDefinition] = {}

#: The version of every registered env, ``swarm_envs/<scenario>-v<ENV_VERSION>``: it goes
#: up whenever a change of defaults changes what the same seed and actions do (the
#: version history is in ``swarm_envs.env.SwarmEnv``'s docstring).
ENV_VERSION = 1


def env_id(name: str) -> str:
    """The PettingZoo registry id of scenario ``name``: ``swarm_envs/<name>-v<ENV_VERSION>``."""
    return f"swarm_envs/{name}-v{ENV_VERSION}"


_NAME = re.compile(r"[a-z][a-z0-9_]*")


def register_scenario(name: str, *, summary: str, paper: str = "",
                      test_size: Mapping[str, object] | None = None
                      ) -> Callable[[Callable[..., Scenario]], Callable[..., Scenario]]:
    """Register the decorated builder as the scenario ``name``.

    The builder must take only keyword arguments, each with a default, among them every
    one of ``COMMON_PARAMETERS``; it validates them (``common_parameters``) and returns
    ``build_scenario(name, ...)``. ``test_size`` (keyword arguments of the builder, e.g.
    ``{"n_robots": 6}``) is the small instance every scenario test runs.

    Raises
    ------
    ValueError
        For a name that is taken or not lower-case letters, digits and underscores, a
        builder that breaks the rules above, an empty summary, or a ``test_size`` with a
        keyword the builder does not take.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"scenario name must be lower-case letters, digits and "
                         f"underscores, starting with a letter, got {name!r}")
    if name in SCENARIOS:
        raise ValueError(f"scenario name must be new, got {name!r}, which is registered")
    if not isinstance(summary, str) or not summary.strip():
        raise ValueError(f"summary of scenario {name!r} must be a non-empty str, "
                         f"got {summary!r}")
    size = dict(test_size or {})

    def decorator(build: Callable[..., Scenario]) -> Callable[..., Scenario]:
        params = inspect.signature(build).parameters
        bad = [k for k, p in params.items() if p.kind is not inspect.Parameter.KEYWORD_ONLY
               or p.default is inspect.Parameter.empty]
        if bad:
            raise ValueError(f"builder of scenario {name!r} must take keyword-only "
                             f"arguments with defaults, got {bad}")
        missing = [k for k in COMMON_PARAMETERS if k not in params]
        if missing:
            raise ValueError(f"builder of scenario {name!r} must take {missing}")
        unknown = sorted(set(size) - set(params))
        if unknown:
            raise ValueError(f"test_size of scenario {name!r} must hold keyword arguments "
                             f"of its builder, got {unknown}")
        SCENARIOS[name] = ScenarioDefinition(name, build, summary, paper,
                                             MappingProxyType(size))
        return build

    return decorator


def make_scenario(name: str, **kwargs: object) -> Scenario:
    """Build the named scenario; unknown names or keyword arguments raise ValueError."""
    return SCENARIOS[validation.choice("scenario", name, tuple(SCENARIOS))].make(**kwargs)


def scenario_table() -> str:
    """The registered scenarios as a markdown table (name, what, paper): the README's."""
    lines = ["| name | what | paper |", "|---|---|---|"]
    lines += [f"| `{d.name}` | {d.summary} | {d.paper or '-'} |" for d in SCENARIOS.values()]
    return "\n".join(lines)


# ------------------------------------------------------------------------- building


def _split(n_robots: int, n_groups: int) -> np.ndarray:
    """Robots divided evenly into groups (the first groups take the remainder)."""
    sizes = np.full(n_groups, n_robots // n_groups)
    sizes[: n_robots % n_groups] += 1
    return sizes


def _lattice_site_area(spacing: float) -> float:
    return math.sqrt(3.0) / 2.0 * spacing**2


def _default_spread(group_size: int, spacing: float, fill: float = 0.45) -> float:
    """Isotropic standard deviation whose 2.5-sigma disk holds ``group_size`` robots at the
    given lattice fill fraction."""
    area = group_size * _lattice_site_area(spacing) / fill
    return math.sqrt(area / math.pi) / 2.5


def _gains_for(robot_model: str, contact: str, crossing: bool = False, walls: bool = False
               ) -> tuple[HierarchicalGains, GroupGains, FlatGains]:
    """Default gains per robot and contact model, tuned with the same effort for both
    methods (docs/design.md section 9.3; docs/results/reproduction.md says how).

    Both methods share the local repulsion F_r. Under ``stall`` contacts it is strong and
    long-ranged (k_r 1, delta 2 m, cap 16, four times the flat baseline's goal
    attraction of 4, the baseline's best cap in the reproduction's sweep): robots keep their
    distance instead of pushing into the frozen wall that a weaker repulsion produces.
    Under sliding contacts it is the robot model's own (``repulsion_defaults``, or
    ``crossing_repulsion_defaults`` for groups that cross). Groups move at the robots' top
    speed; under sliding contacts at 0.8 of it while one of their robots is outside their
    ellipse, so that a robot that has fallen behind can catch up (``GroupGains.catch_up``,
    docs/design.md section 4.5: under ``stall`` the robots outside are mostly frozen in
    contacts, and waiting for them costs time). The wall's peak force k1 is 12 m/s^2.
    ``walls`` gives both methods' F_r the walls and obstacles too
    (``RepulsionGains.walls``, docs/design.md section 5.7).
    """
    model = ROBOT_MODELS[robot_model]
    if contact == "stall":
        rep = RepulsionGains(k_r=1.0, delta=2.0, cap=16.0, walls=walls)
    else:
        rep = RepulsionGains(**(model.crossing_repulsion_defaults if crossing
                                else model.repulsion_defaults), walls=walls)
    hier = HierarchicalGains(k1=12.0, k2=2.0, repulsion=rep)
    group = GroupGains(k3=2.0, speed_ratio=1.0, catch_up=1.0 if contact == "stall" else 0.8)
    flat = FlatGains(k_goal=4.0, goal_saturation=1.0, k2=2.0, repulsion=rep)
    return hier, group, flat


def common_parameters(*, n_robots: object, n_groups: object, robot_radius: object,
                      robot_model: object, contact: object, max_cycles: object,
                      dt: object) -> dict:
    """The validated ``COMMON_PARAMETERS`` of a builder, as a dict for ``build_scenario``.

    Raises ValueError (``validation.ParameterTypeError`` for a wrong type) naming the
    parameter."""
    n = validation.integer("n_robots", n_robots, low=1)
    g = validation.integer("n_groups", n_groups, low=1)
    if g > n:
        raise ValueError(f"n_groups must be <= n_robots ({n}), got {g}")
    return {
        "n_robots": n,
        "n_groups": g,
        "robot_radius": validation.positive("robot_radius", robot_radius),
        "robot_model": validation.choice("robot_model", robot_model, tuple(ROBOT_MODELS)),
        "contact": validation.choice("contact", contact, CONTACT_MODELS),
        "max_cycles": validation.integer("max_cycles", max_cycles, low=1),
        "dt": validation.positive("dt", dt, high=1.0),
    }


def _model_params(robot_model: str, max_speed: float | None,
                  robot_radius: float) -> dict[str, float]:
    params = model_defaults(robot_model, robot_radius)
    if max_speed is not None:
        params["max_speed"] = validation.positive("max_speed", max_speed)
    return params


def _arena_around(points: np.ndarray, margin: float) -> tuple[float, float, float, float]:
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _ring(k: int, radius: float, phase: float = 0.0) -> np.ndarray:
    angle = phase + 2.0 * np.pi * np.arange(k) / k
    return radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def _check_start_areas_apart(starts: np.ndarray, reach: np.ndarray, param: str) -> None:
    """Robots are placed within ``reach`` of their start centre; start areas that could
    overlap are rejected here, whatever the seed."""
    if len(starts) < 2:
        return
    i, j = np.triu_indices(len(starts), k=1)
    gap = np.linalg.norm(starts[i] - starts[j], axis=1) - reach[i] - reach[j]
    if gap.min() < 0:
        k = int(np.argmin(gap))
        raise ValueError(
            f"{param}: the start areas of groups {i[k]} and {j[k]} overlap by "
            f"{-gap[k]:.2f} m; place the groups further apart or shrink start_spread")


def build_scenario(name: str, common: dict, starts: np.ndarray, goals: np.ndarray, *,
                   margin: float, spread: float | None = None, aspect: float = 1.0,
                   spacing: float | None = None, max_speed: float | None = None,
                   crossing: bool = False, arena: tuple[float, float, float, float] | None = None,
                   apart_param: str = "distance", walls: bool = False,
                   **extra: object) -> Scenario:
    """The ``Scenario`` of a builder from its validated ``common_parameters``.

    Parameters
    ----------
    name : the registry name.
    common : ``common_parameters(...)``.
    starts, goals : (G, 2) start centres and goals of the groups.
    margin : room around the start areas and goals when ``arena`` is None (m).
    spread : standard deviation of the start areas (m); None sizes each from its group
        (its 2.5-sigma disk holds the group at 45 % of the lattice).
    aspect : > 1 stretches the start areas across the direction of travel.
    spacing : lattice spacing of the placement (m); None gives ``2 r + 0.3``.
    max_speed : the robots' top speed (m/s); None keeps the model's default.
    crossing : take the robot model's repulsion gains for crossing groups.
    arena : (xmin, ymin, xmax, ymax), or None for the box around starts and goals.
    apart_param : the builder's argument named when two start areas could overlap.
    walls : F_r of both methods from the walls and obstacles too (``_gains_for``).
    **extra : further ``Scenario`` fields (``obstacles``, ``checkpoint_fraction``,
        ``goal_radius``, ``circular_groups``).

    Raises ValueError naming the parameter at fault.
    """
    sizes = _split(common["n_robots"], common["n_groups"])
    if len(starts) != len(sizes):
        raise ValueError(f"{name}: {len(starts)} start areas for {len(sizes)} groups")
    r = common["robot_radius"]
    spacing = validation.positive("spacing", spacing) if spacing is not None else 2.0 * r + 0.3
    if spacing < 2.0 * r:
        raise ValueError(f"spacing must be >= the robot diameter {2 * r}, got {spacing}")
    aspect = validation.positive("start_aspect", aspect)
    if spread is None:
        base = np.array([_default_spread(int(s), spacing) for s in sizes])
    else:
        base = np.full(len(sizes), validation.positive("start_spread", spread))
    # aspect > 1 stretches the start area across the direction of travel
    spreads = np.stack([base / np.sqrt(aspect), base * np.sqrt(aspect)], axis=1)
    _check_start_areas_apart(starts, 3.0 * spreads.max(axis=1) + r + spacing, apart_param)
    reach = 3.0 * spreads.max() + margin
    arena = arena or _arena_around(np.vstack([starts, goals]), reach)
    hier, group, flat = _gains_for(common["robot_model"], common["contact"], crossing, walls)
    return Scenario(
        name=name, group_sizes=sizes, starts=np.asarray(starts, float),
        goals=np.asarray(goals, float), spreads=spreads, arena=arena,
        robot_radius=r, robot_model=common["robot_model"],
        model_params=_model_params(common["robot_model"], max_speed, r),
        contact=common["contact"], dt=common["dt"], max_cycles=common["max_cycles"],
        spacing=spacing, hierarchical=hier, group=group, flat=flat, **extra,
    )


# ----------------------------------------------------------------------------- scenarios


@register_scenario("headon", summary="two groups swap places, moving in opposite directions",
                   paper="Fig. 3-5", test_size={"n_robots": 6})
def headon(*, n_robots: int = 48, n_groups: int = 2, robot_radius: float = 0.25,
           robot_model: str = "holonomic", contact: str = "slide", max_cycles: int = 1500,
           dt: float = 0.05, distance: float | None = None,
           start_spread: float | None = None, start_aspect: float = 1.0,
           spacing: float | None = None, max_speed: float | None = None,
           checkpoint_fraction: float = 0.75) -> Scenario:
    """Two groups swap places moving in opposite directions (the paper's Fig. 3-5).

    Extras: ``distance`` between the start centres (m; default ``headon_distance``: 24 m,
    longer for large groups so that the checkpoint line at ``checkpoint_fraction`` of the
    way lies before the goal region), ``start_spread`` (m, the normal distribution's
    standard deviation; default from the group size), ``start_aspect`` (> 1 stretches the
    start areas across the direction of travel), ``spacing`` (lattice spacing of the
    placement), ``max_speed``, ``checkpoint_fraction``.
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    if common["n_groups"] != 2:
        raise ValueError(f"n_groups must be 2 for headon, got {common['n_groups']}")
    fraction = validation.positive("checkpoint_fraction", checkpoint_fraction, high=1.0)
    if distance is None:
        r = common["robot_radius"]
        sp = validation.positive("spacing", spacing) if spacing is not None else 2.0 * r + 0.3
        sigma = (validation.positive("start_spread", start_spread) if start_spread is not None
                 else _default_spread(int(_split(common["n_robots"], 2).max()), sp))
        # the larger of the spreads along and across travel (build_scenario's)
        root = math.sqrt(validation.positive("start_aspect", start_aspect))
        sigma *= max(root, 1.0 / root)
        d = headon_distance(sigma, r, fraction)
    else:
        d = validation.positive("distance", distance)
    starts = np.array([[-d / 2, 0.0], [d / 2, 0.0]])
    # room to swerve: the arena reaches a third of the distance to each side
    return build_scenario(
        "headon", common, starts, starts[::-1].copy(), spread=start_spread,
        aspect=start_aspect, spacing=spacing, margin=d / 3.0, max_speed=max_speed,
        checkpoint_fraction=fraction)


def headon_distance(spread: float, robot_radius: float, checkpoint_fraction: float = 0.75
                    ) -> float:
    """The default start-to-start distance of ``headon`` (m): 24 m, or more where a group
    is large enough that its goal region would reach back over the checkpoint line.

    The line at ``checkpoint_fraction`` ``f`` of the way ``d`` lies before the goal region
    when ``(1 - f) d`` exceeds the region's extent behind the goal along the direction of
    travel plus a robot radius (docs/design.md section 10.1): the abstraction's semi-axis
    along travel, plus ``r`` (the region is the abstraction grown by ``r``), plus ``r``.
    That semi-axis is at most ``4.1 spread + 0.5 r`` over seeds 0-99 at every group of 20
    to 500 robots (``tests/test_scenarios.py``); the bound used, ``4.25 spread + r``, keeps
    the 24 m of the paper-sized runs up to about 50 robots and makes
    ``SwarmSim``'s guard (the line moved back before the goal region) never bind.
    A fraction above 0.75 gets the distance of 0.75: the line at the goal (``f = 1``)
    needs no distance, the guard moves it back.
    """
    behind = 4.25 * spread + 3.0 * robot_radius
    return max(24.0, behind / (1.0 - min(checkpoint_fraction, 0.75)))


@register_scenario("crossing", summary="K groups on a circle swap to antipodal points, "
                   "circular abstractions", paper="Fig. 6",
                   test_size={"n_robots": 8, "n_groups": 4})
def crossing(*, n_robots: int = 40, n_groups: int = 4, robot_radius: float = 0.25,
             robot_model: str = "holonomic", contact: str = "slide", max_cycles: int = 1500,
             dt: float = 0.05, radius: float = 12.0, start_spread: float | None = None,
             spacing: float | None = None, max_speed: float | None = None,
             checkpoint_fraction: float = 0.75) -> Scenario:
    """K groups on a circle swap to the antipodal points (the paper's Fig. 6).

    Groups start in isotropic areas, so their abstractions are close to circles, the case
    the paper found best. Extras: ``radius`` of the start circle (m), ``start_spread``,
    ``spacing``, ``max_speed``, ``checkpoint_fraction``.
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    if common["n_groups"] < 2:
        raise ValueError(f"n_groups must be >= 2 for crossing, got {common['n_groups']}")
    starts = _ring(common["n_groups"], validation.positive("radius", radius))
    return build_scenario(
        "crossing", common, starts, -starts, spread=start_spread, spacing=spacing, margin=4.0,
        max_speed=max_speed, crossing=True, circular_groups=True, apart_param="radius",
        checkpoint_fraction=validation.positive("checkpoint_fraction", checkpoint_fraction,
                                                high=1.0))


@register_scenario("epuck", summary="12 e-pucks (7 cm, 0.13 m/s, kinematic), 2 or 4 groups",
                   paper="Fig. 8, 9", test_size={"n_robots": 8, "n_groups": 4})
def epuck(*, n_robots: int = 12, n_groups: int = 2, robot_radius: float = 0.035,
          robot_model: str = "kinematic", contact: str = "slide", max_cycles: int = 1200,
          dt: float = 0.05, radius: float = 0.8, max_speed: float | None = 0.13) -> Scenario:
    """The paper's real-robot experiments (Fig. 8, 9): 12 e-pucks (7 cm, about 0.13 m/s,
    kinematic model) in 2 groups head-on or 4 groups crossing.

    Extras: ``radius`` of the start circle (m), ``max_speed`` (m/s).
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    if common["n_groups"] not in (2, 4):
        raise ValueError(f"n_groups must be 2 or 4 for epuck, got {common['n_groups']}")
    starts = _ring(common["n_groups"], validation.positive("radius", radius))
    sc = build_scenario("epuck", common, starts, -starts,
                        spacing=2.0 * common["robot_radius"] + 0.03, margin=0.3,
                        max_speed=max_speed, crossing=common["n_groups"] > 2)
    # The defaults are for 0.5 m robots at 1 m/s; the e-puck is 7 cm at 0.13 m/s, and
    # for the kinematic model the controllers' outputs are velocities (the paper drops
    # eq. (4)'s damping). Lengths and speeds scale with the robot; the group keeps some
    # of the robots' speed in reserve so that they can correct their place in it.
    v, r = sc.max_speed, sc.robot_radius
    rep = RepulsionGains(k_r=2e-6 * (r / 0.035) ** 3 * (v / 0.13), delta=3.0 * r, cap=v)
    return replace(
        sc,
        hierarchical=replace(sc.hierarchical, k1=2.0 * v, repulsion=rep),
        flat=replace(sc.flat, k_goal=1.0, goal_saturation=v, repulsion=rep),
        group=replace(sc.group, speed_ratio=0.7, r_goal=10.0 * r, goal_saturation=0.1,
                      max_accel=0.2),
    )


@register_scenario("shared_goal", summary="groups that must all stop in one goal region",
                   paper="the circular-motion remark", test_size={"n_robots": 6, "n_groups": 3})
def shared_goal(*, n_robots: int = 30, n_groups: int = 3, robot_radius: float = 0.25,
                robot_model: str = "holonomic", contact: str = "slide",
                max_cycles: int = 1200, dt: float = 0.05, radius: float = 10.0,
                max_speed: float | None = None) -> Scenario:
    """Groups from a circle must all stop in one goal region at its centre (the paper's
    remark on circular motion: R_g is switched off near the goal).

    A robot is at its goal inside a disk around the centre large enough to hold every
    robot. Extras: ``radius`` of the start circle (m), ``max_speed``.
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    g = common["n_groups"]
    starts = _ring(g, validation.positive("radius", radius), phase=np.pi / 2)
    spacing = 2.0 * common["robot_radius"] + 0.3
    # the goal disk holds the groups' abstractions side by side around the centre, and
    # R_g is off inside it: otherwise the groups push each other out and circle
    group_radius = (3.0 * _default_spread(int(_split(common["n_robots"], g).max()), spacing)
                    + ABSTRACTION_MARGIN_RADII * common["robot_radius"])
    goal_radius = group_radius * (1.0 + (1.0 / math.sin(math.pi / g) if g > 1 else 0.0))
    sc = build_scenario("shared_goal", common, starts, np.zeros_like(starts), spacing=spacing,
                        margin=2.0, max_speed=max_speed, crossing=True,
                        goal_radius=goal_radius, checkpoint_fraction=0.5)
    return replace(sc, group=replace(sc.group, r_goal=goal_radius))


@register_scenario("bottleneck", summary="two groups swap sides through a doorway in a wall",
                   paper="future work: obstacles", test_size={"n_robots": 6})
def bottleneck(*, n_robots: int = 40, n_groups: int = 2, robot_radius: float = 0.25,
               robot_model: str = "holonomic", contact: str = "slide",
               max_cycles: int = 2000, dt: float = 0.05, distance: float = 24.0,
               door_width: float = 6.0, wall_thickness: float = 0.5,
               max_speed: float | None = None, wall_repulsion: bool = True) -> Scenario:
    """Two groups swap sides through a doorway in a wall across the arena (the paper's
    future work: obstacles). The checkpoint line lies beyond the door.

    Extras: ``distance`` between the start centres, ``door_width`` (m; the 6 m default
    is already narrower than a group of 20), ``wall_thickness`` (m), ``max_speed``,
    ``wall_repulsion`` (both methods' F_r from the walls too, ``RepulsionGains.walls``,
    as in ``corridor`` and ``cross_corridors``; ``False`` is the paper's method as
    published, blind to walls, docs/design.md section 5.7).
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    if common["n_groups"] != 2:
        raise ValueError(f"n_groups must be 2 for bottleneck, got {common['n_groups']}")
    d = validation.positive("distance", distance)
    w = validation.positive("door_width", door_width)
    th = validation.positive("wall_thickness", wall_thickness)
    if w <= 2.0 * common["robot_radius"]:
        raise ValueError(f"door_width must be > the robot diameter "
                         f"{2.0 * common['robot_radius']}, got {w}")
    starts = np.array([[-d / 2, 0.0], [d / 2, 0.0]])
    sizes = _split(common["n_robots"], 2)
    spacing = 2.0 * common["robot_radius"] + 0.3
    half_height = max(3.0 * _default_spread(int(sizes.max()), spacing) + 2.0, w / 2 + 2.0)
    arena = (-d / 2 - half_height, -half_height, d / 2 + half_height, half_height)
    walls = (_box(-th / 2, -half_height, th / 2, -w / 2),
             _box(-th / 2, w / 2, th / 2, half_height))
    return build_scenario("bottleneck", common, starts, starts[::-1].copy(), spacing=spacing,
                          margin=2.0, max_speed=max_speed, arena=arena, obstacles=walls,
                          walls=validation.flag("wall_repulsion", wall_repulsion),
                          checkpoint_fraction=0.5 + (th / 2 + 2.0 * common["robot_radius"]) / d)


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """The rectangle [x0, x1] x [y0, y1] as a counter-clockwise (4, 2) polygon."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def _passage_setup(name: str, common: dict, n_groups: int, width: float
                   ) -> tuple[float, float, float, float]:
    """The robot radius, the lattice spacing, the validated ``corridor_width`` (m: at
    least two robot diameters and one spacing, so that robots pass in both directions)
    and the start areas' reach (three spreads) of a scene of passages; a ValueError for
    another number of groups."""
    if common["n_groups"] != n_groups:
        raise ValueError(f"n_groups must be {n_groups} for {name}, got {common['n_groups']}")
    r = common["robot_radius"]
    spacing = 2.0 * r + 0.3
    w = validation.positive("corridor_width", width)
    if w < 4.0 * r + spacing:
        raise ValueError(f"corridor_width must be >= {4.0 * r + spacing:.3g} m (two robots "
                         f"side by side and a spacing), got {w}")
    group_size = int(_split(common["n_robots"], n_groups).max())
    return r, spacing, w, 3.0 * _default_spread(group_size, spacing)


@register_scenario("corridor", summary="two groups swap sides through a long narrow corridor",
                   paper="future work: obstacles", test_size={"n_robots": 6})
def corridor(*, n_robots: int = 40, n_groups: int = 2, robot_radius: float = 0.25,
             robot_model: str = "holonomic", contact: str = "slide", max_cycles: int = 3000,
             dt: float = 0.05, corridor_width: float = 5.0, corridor_length: float = 12.0,
             max_speed: float | None = None, wall_repulsion: bool = True) -> Scenario:
    """Two groups swap sides through a corridor between two wall blocks, narrower than
    either group: they meet head-on inside it.

    The groups start ``corridor_length / 2`` plus three start spreads and 2 m beyond the
    corridor's ends; the arena is as tall as a start area. Extras: ``corridor_width`` and
    ``corridor_length`` (m), ``max_speed``, ``wall_repulsion`` (both methods' F_r from the
    walls too, on by default; docs/design.md section 5.7).
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    r, spacing, w, reach = _passage_setup("corridor", common, 2, corridor_width)
    length = validation.positive("corridor_length", corridor_length)
    half_height = max(reach + 2.0, w / 2 + 2.0)
    x = length / 2 + reach + 2.0
    starts = np.array([[-x, 0.0], [x, 0.0]])
    arena = (-x - reach - 2.0, -half_height, x + reach + 2.0, half_height)
    blocks = (_box(-length / 2, -half_height, length / 2, -w / 2),
              _box(-length / 2, w / 2, length / 2, half_height))
    return build_scenario("corridor", common, starts, starts[::-1].copy(), spacing=spacing,
                          margin=2.0, max_speed=max_speed, arena=arena, obstacles=blocks,
                          walls=validation.flag("wall_repulsion", wall_repulsion),
                          checkpoint_fraction=0.5 + (length / 2 + 2.0 * r) / (2.0 * x))


@register_scenario("cross_corridors", summary="four groups cross at a + junction of corridors",
                   paper="future work: obstacles", test_size={"n_robots": 8, "n_groups": 4})
def cross_corridors(*, n_robots: int = 40, n_groups: int = 4, robot_radius: float = 0.25,
                    robot_model: str = "holonomic", contact: str = "slide",
                    max_cycles: int = 3000, dt: float = 0.05, corridor_width: float = 7.0,
                    arm_length: float | None = None, max_speed: float | None = None,
                    wall_repulsion: bool = True) -> Scenario:
    """Four groups start at the ends of the four arms of a + shaped junction of two
    corridors (square blocks fill the arena's corners) and go to the opposite arm's end.

    Extras: ``corridor_width`` (m; each start area must fit across its arm),
    ``arm_length`` (m, from the junction's centre to a start centre; default: the width
    of a start area and 4 m past the junction), ``max_speed``, ``wall_repulsion`` (both
    methods' F_r from the walls too, on by default; docs/design.md section 5.7).
    """
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    r, spacing, w, reach = _passage_setup("cross_corridors", common, 4, corridor_width)
    if reach + r > w / 2:
        raise ValueError(f"corridor_width must hold a start area across its arm: >= "
                         f"{2.0 * (reach + r):.3g} m, got {w}")
    default_arm = w / 2 + reach + 4.0
    arm = (default_arm if arm_length is None
           else validation.positive("arm_length", arm_length))
    if arm < w / 2 + reach + r:
        raise ValueError(f"arm_length must put the start areas outside the junction: >= "
                         f"{w / 2 + reach + r:.3g} m, got {arm}")
    h = arm + reach + 2.0
    c = w / 2
    blocks = (_box(c, c, h, h), _box(-h, c, -c, h), _box(-h, -h, -c, -c), _box(c, -h, h, -c))
    starts = _ring(4, arm)
    return build_scenario("cross_corridors", common, starts, -starts, spacing=spacing,
                          margin=2.0, max_speed=max_speed, arena=(-h, -h, h, h),
                          obstacles=blocks, apart_param="arm_length", crossing=True,
                          walls=validation.flag("wall_repulsion", wall_repulsion))


@register_scenario("scale", summary="1,000 to 10,000 robots in 8 or more groups",
                   paper="large swarms", test_size={"n_robots": 64, "n_groups": 8})
def scale(*, n_robots: int = 1000, n_groups: int = 8, robot_radius: float = 0.25,
          robot_model: str = "holonomic", contact: str = "slide", max_cycles: int = 3000,
          dt: float = 0.05, max_speed: float | None = None) -> Scenario:
    """Large swarms: 1,000 to 10,000 robots in 8 or more groups crossing to antipodal
    points on a circle sized so that the groups start well apart."""
    common = common_parameters(n_robots=n_robots, n_groups=n_groups, robot_radius=robot_radius,
                               robot_model=robot_model, contact=contact,
                               max_cycles=max_cycles, dt=dt)
    if common["n_groups"] < 2:
        raise ValueError(f"n_groups must be >= 2 for scale, got {common['n_groups']}")
    sizes = _split(common["n_robots"], common["n_groups"])
    spacing = 2.0 * common["robot_radius"] + 0.3
    reach = 3.0 * _default_spread(int(sizes.max()), spacing) + common["robot_radius"] + spacing
    # neighbouring start areas must not touch: chord between centres > two reaches
    ring = max(4.0 * reach, 1.2 * reach / math.sin(math.pi / len(sizes)))
    starts = _ring(common["n_groups"], ring)
    return build_scenario("scale", common, starts, -starts, spacing=spacing, margin=2.0,
                          max_speed=max_speed, crossing=True, circular_groups=True)


# ----------------------------------------------------------------------------- placement


def _hex_lattice(half_extent: np.ndarray, spacing: float) -> np.ndarray:
    nx = int(np.ceil(half_extent[0] / spacing)) + 1
    ny = int(np.ceil(half_extent[1] / (spacing * math.sqrt(3) / 2))) + 1
    i, j = np.meshgrid(np.arange(-nx, nx + 1), np.arange(-ny, ny + 1), indexing="xy")
    x = (i + 0.5 * (j % 2)) * spacing
    y = j * spacing * math.sqrt(3) / 2
    return np.stack([x.ravel(), y.ravel()], axis=1)


def start_sites(scenario: Scenario) -> list[tuple[np.ndarray, np.ndarray]]:
    """Where ``place_robots`` may put each group, which does not depend on the seed: per
    group, the lattice sites of its start area (k, 2) inside the arena and clear of the
    obstacles, and their log-weights under the group's start distribution (k,).

    Raises ValueError when a start area cannot hold its group.
    """
    r = scenario.robot_radius
    jitter = _jitter(scenario)
    xmin, ymin, xmax, ymax = scenario.arena
    out = []
    for g, size in enumerate(scenario.group_sizes):
        heading = scenario.goals[g] - scenario.starts[g]
        angle = math.atan2(heading[1], heading[0]) if np.any(heading) else 0.0
        c, s = math.cos(angle), math.sin(angle)
        sigma = scenario.spreads[g]
        local = _hex_lattice(3.0 * sigma, scenario.spacing)
        z = local / sigma
        inside = np.sum(z**2, axis=1) <= 9.0
        world = scenario.starts[g] + local @ np.array([[c, s], [-s, c]])
        inside &= ((world[:, 0] >= xmin + r + jitter) & (world[:, 0] <= xmax - r - jitter)
                   & (world[:, 1] >= ymin + r + jitter) & (world[:, 1] <= ymax - r - jitter))
        for poly in scenario.obstacles:
            lo, hi = poly.min(axis=0) - r - jitter, poly.max(axis=0) + r + jitter
            inside &= ~np.all((world >= lo) & (world <= hi), axis=1)
        sites = world[inside]
        if len(sites) < size:
            raise ValueError(
                f"start_spread: the start area of group {g} holds {len(sites)} robots at "
                f"spacing {scenario.spacing:.3g} m but the group has {size}")
        out.append((sites, -0.5 * np.sum(z[inside] ** 2, axis=1)))
    return out


def _jitter(scenario: Scenario) -> float:
    return max(0.0, (scenario.spacing - 2.0 * scenario.robot_radius) / 2.0 - 1e-6)


def place_robots(scenario: Scenario, rng: np.random.Generator,
                 sites: list[tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """Start positions (N, 2), group by group: normally distributed over each start area
    (standard deviations ``scenario.spreads`` along and across the travel direction),
    without overlaps, inside the arena and clear of obstacles.

    ``sites`` is ``start_sites(scenario)``, computed here when not given (a caller that
    places many episodes computes it once).

    Raises ValueError when a start area cannot hold its group.
    """
    if sites is None:
        sites = start_sites(scenario)
    jitter = _jitter(scenario)
    out = []
    for size, (where, log_p) in zip(scenario.group_sizes.tolist(), sites, strict=True):
        # Gumbel top-k: a weighted sample without replacement, all at once
        keys = log_p + rng.gumbel(size=len(where))
        chosen = where[np.argsort(-keys, kind="stable")[:size]]
        if jitter > 0:
            radius = jitter * np.sqrt(rng.uniform(size=size))
            phi = rng.uniform(0.0, 2.0 * np.pi, size=size)
            chosen = chosen + radius[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        out.append(chosen)
    positions = np.vstack(out)
    return positions
