"""Scenario registry, validation of scenario parameters, and start placement."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from shapely.geometry import Point, Polygon

from swarm_envs import scenarios
from swarm_envs.scenarios import (
    CONTACT_MODELS,
    ROBOT_MODELS,
    SCENARIOS,
    Scenario,
    build_scenario,
    common_parameters,
    make_scenario,
    place_robots,
    register_scenario,
    scenario_table,
)
from swarm_envs.sim import SwarmSim

ROOT = Path(__file__).resolve().parents[1]


def placement(name, seed=0, **kw):
    sc = make_scenario(name, **kw)
    return sc, place_robots(sc, np.random.default_rng(seed))


# ------------------------------------------------------------------------------ registry
def test_every_scenario_builds_with_consistent_defaults(scenario_name, scenario_size):
    """Defaults and the test size build; robot and group counts agree with the signature
    and each other."""
    name = scenario_name
    small = make_scenario(name, **scenario_size)
    assert small.n_robots == scenario_size.get("n_robots", small.n_robots)
    sc = make_scenario(name)
    d = SCENARIOS[name].defaults
    assert isinstance(sc, Scenario) and sc.name == name
    assert sc.n_robots == d["n_robots"] == int(sc.group_sizes.sum())
    assert sc.n_groups == d["n_groups"] == len(sc.group_sizes)
    assert sc.group_sizes.min() >= 1 and sc.group_sizes.max() - sc.group_sizes.min() <= 1
    assert np.array_equal(np.bincount(sc.group_of), sc.group_sizes)
    assert np.all(np.diff(sc.group_of) >= 0)  # numbered group by group
    g = sc.n_groups
    assert sc.starts.shape == sc.goals.shape == sc.spreads.shape == (g, 2)
    assert np.all(sc.spreads > 0)
    assert sc.robot_radius == d["robot_radius"] and sc.max_cycles == d["max_cycles"]
    assert sc.robot_model in ROBOT_MODELS and sc.contact in CONTACT_MODELS
    assert sc.max_speed > 0 and 0 < sc.checkpoint_fraction <= 1
    xmin, ymin, xmax, ymax = sc.arena
    for p in np.vstack([sc.starts, sc.goals]):
        assert xmin < p[0] < xmax and ymin < p[1] < ymax


@pytest.fixture
def registry(monkeypatch):
    """The registry, restored after the test (registrations go to a copy)."""
    copy = dict(SCENARIOS)
    monkeypatch.setattr(scenarios, "SCENARIOS", copy)
    return copy


def _lane(*, n_robots=4, n_groups=2, robot_radius=0.25, robot_model="holonomic",
          contact="slide", max_cycles=100, dt=0.05, name="lane"):
    common = common_parameters(n_robots=n_robots, n_groups=n_groups,
                               robot_radius=robot_radius, robot_model=robot_model,
                               contact=contact, max_cycles=max_cycles, dt=dt)
    starts = np.array([[-8.0, 0.0], [8.0, 0.0]])
    return build_scenario(name, common, starts, starts[::-1].copy(), margin=2.0)


def test_a_registered_definition_is_made_listed_and_tabled(registry):
    """One decorated builder is the whole scenario: make_scenario builds it (validating
    its keywords), SCENARIOS lists it with its test size, the table has its row."""
    register_scenario("lane", summary="two groups swap ends of a lane",
                      test_size={"n_robots": 2})(_lane)
    assert list(registry)[-1] == "lane"
    definition = registry["lane"]
    assert definition.build is _lane and definition.test_size == {"n_robots": 2}
    assert definition.defaults["max_cycles"] == 100
    sc = make_scenario("lane", n_robots=6)
    assert sc.name == "lane" and sc.n_robots == 6 and sc.n_groups == 2
    assert scenario_table().splitlines()[-1] == "| `lane` | two groups swap ends of a lane | - |"
    with pytest.raises(ValueError, match="speed"):
        make_scenario("lane", speed=2.0)
    with pytest.raises(ValueError, match="^dt must be in"):
        make_scenario("lane", dt=2.0)


@pytest.mark.parametrize(("name", "kwargs", "match"), [
    ("headon", {"summary": "again"}, "scenario name must be new, got 'headon'"),
    ("Lane", {"summary": "x"}, "scenario name must be lower-case"),
    ("lane", {"summary": " "}, "summary of scenario 'lane' must be a non-empty str"),
    ("lane", {"summary": "x", "test_size": {"n_robot": 2}}, r"test_size .*\['n_robot'\]"),
])
def test_registering_a_bad_definition_names_the_fault(registry, name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        register_scenario(name, **kwargs)(_lane)
    assert "lane" not in registry


def test_a_builder_must_be_keyword_only_with_the_common_parameters(registry):
    def positional(n_robots=4, n_groups=2, robot_radius=0.25, robot_model="holonomic",
                   contact="slide", max_cycles=100, dt=0.05):
        return _lane()

    def no_dt(*, n_robots=4, n_groups=2, robot_radius=0.25, robot_model="holonomic",
              contact="slide", max_cycles=100):
        return _lane()

    with pytest.raises(ValueError, match="keyword-only"):
        register_scenario("lane", summary="x")(positional)
    with pytest.raises(ValueError, match=r"must take \['dt'\]"):
        register_scenario("lane", summary="x")(no_dt)
    assert "lane" not in registry


def test_a_builder_must_return_its_own_scenario(registry):
    def misnamed(*, n_robots=4, n_groups=2, robot_radius=0.25, robot_model="holonomic",
                 contact="slide", max_cycles=100, dt=0.05):
        return _lane(name="other")

    register_scenario("lane", summary="x")(misnamed)
    with pytest.raises(TypeError, match="Scenario named 'lane'"):
        make_scenario("lane")


# A scenario added in one definition: a lane between two walls. The plugin registers
# it before the tests are collected, as a package that ships a scenario would on import,
# and records which tests take the scenario fixtures.
CORRIDOR_PLUGIN = textwrap.dedent('''
    import json
    import os

    import numpy as np
    import pytest

    import swarm_envs
    from swarm_envs import validation
    from swarm_envs.scenarios import build_scenario, common_parameters, register_scenario


    @register_scenario("walled_lane", summary="two groups swap ends of a walled lane",
                       test_size={"n_robots": 6})
    def walled_lane(*, n_robots=20, n_groups=2, robot_radius=0.25, robot_model="holonomic",
                    contact="slide", max_cycles=2000, dt=0.05, length=24.0, width=5.0):
        common = common_parameters(n_robots=n_robots, n_groups=n_groups,
                                   robot_radius=robot_radius, robot_model=robot_model,
                                   contact=contact, max_cycles=max_cycles, dt=dt)
        if common["n_groups"] != 2:
            raise ValueError(f"n_groups must be 2 for walled_lane, got {common['n_groups']}")
        half = validation.positive("length", length) / 2
        width = validation.positive("width", width)
        starts = np.array([[-half, 0.0], [half, 0.0]])
        walls = tuple(np.array([[-half / 2, y], [half / 2, y], [half / 2, y + 0.5],
                                [-half / 2, y + 0.5]]) for y in (width / 2, -width / 2 - 0.5))
        return build_scenario("walled_lane", common, starts, starts[::-1].copy(), margin=3.0,
                              obstacles=walls)


    swarm_envs.register_environments()


    @pytest.hookimpl(tryfirst=True)
    def pytest_collection_modifyitems(items):
        uses = {}
        for item in items:
            if "scenario_name" in item.fixturenames:
                name = item.callspec.params["scenario_name"]
                uses.setdefault(item.nodeid.split("[")[0], []).append(name)
        with open(os.environ["CORRIDOR_USES"], "w") as f:
            json.dump(uses, f)
''')


def test_a_scenario_in_one_definition_runs_in_every_scenario_test(tmp_path):
    """Registering the walled_lane (a plugin module, nothing else changed) gives every
    scenario test of the scenario, sim and env files a walled_lane case, and the walled_lane
    passes them all: placement, end-to-end runs with both baselines, the PettingZoo API,
    seed and render tests."""
    (tmp_path / "walled_lane_plugin.py").write_text(CORRIDOR_PLUGIN)
    uses_file = tmp_path / "uses.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(tmp_path), os.environ.get("PYTHONPATH", "")]), "CORRIDOR_USES": str(uses_file),
        "SDL_VIDEODRIVER": "dummy"}
    files = ["tests/test_scenarios.py", "tests/test_sim.py", "tests/test_env.py"]
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "walled_lane_plugin", "-p",
         "no:cacheprovider", "-k", "walled_lane", *files],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    uses = json.loads(uses_file.read_text())
    assert {nodeid.split("::")[0] for nodeid in uses} == set(files)
    for nodeid, names in uses.items():
        assert set(names) == {*SCENARIOS, "walled_lane"}, nodeid
    ran = sum(len(names) // len(set(names)) for names in uses.values())
    assert f"{ran} passed" in run.stdout


@pytest.mark.parametrize("n_robots,n_groups,sizes", [(11, 4, [3, 3, 3, 2]), (8, 8, [1] * 8),
                                                     (9, 2, [5, 4])])
def test_robots_are_split_evenly_first_groups_take_the_remainder(n_robots, n_groups, sizes):
    """group_sizes sum to n_robots and differ by at most one."""
    name = "crossing" if n_groups > 2 else "headon"
    sc = make_scenario(name, n_robots=n_robots, n_groups=n_groups)
    assert sc.group_sizes.tolist() == sizes
    assert sc.n_robots == n_robots and sc.n_groups == n_groups


def test_headon_geometry():
    """Two groups `distance` apart on the x axis swap places."""
    sc = make_scenario("headon", distance=10.0)
    np.testing.assert_allclose(sc.starts, [[-5, 0], [5, 0]])
    np.testing.assert_allclose(sc.goals, sc.starts[::-1])


@pytest.mark.parametrize("n_groups", [3, 4, 8])
def test_crossing_goals_are_antipodal_on_the_circle(n_groups):
    """Groups start on a circle of `radius` and go to the antipodal points."""
    sc = make_scenario("crossing", n_robots=4 * n_groups, n_groups=n_groups, radius=7.0)
    np.testing.assert_allclose(np.linalg.norm(sc.starts, axis=1), 7.0)
    np.testing.assert_allclose(sc.goals, -sc.starts)


def test_shared_goal_has_one_goal_region_large_enough_for_everyone():
    """All groups share the goal at the centre; its disk holds every robot."""
    sc = make_scenario("shared_goal", n_robots=30, n_groups=3)
    np.testing.assert_allclose(sc.goals, 0.0)
    assert sc.goal_radius is not None
    area_needed = sc.n_robots * np.sqrt(3) / 2 * (2 * sc.robot_radius) ** 2
    assert np.pi * sc.goal_radius**2 > area_needed


def test_bottleneck_wall_leaves_a_door_of_door_width():
    """Two wall pieces at x = 0 with a gap of `door_width` between them; the checkpoint
    lies beyond the wall."""
    sc = make_scenario("bottleneck", door_width=4.0, wall_thickness=0.5, distance=20.0)
    assert len(sc.obstacles) == 2
    ys = sorted((float(p[:, 1].min()), float(p[:, 1].max())) for p in sc.obstacles)
    assert ys[1][0] - ys[0][1] == pytest.approx(4.0)
    for p in sc.obstacles:
        np.testing.assert_allclose([p[:, 0].min(), p[:, 0].max()], [-0.25, 0.25])
    assert sc.checkpoint_fraction * 20.0 > 10.0 + 0.25


def test_corridor_blocks_leave_a_passage_of_its_width_and_length():
    """Two blocks over [-L/2, L/2] with a gap of `corridor_width` between them, the
    groups starting outside the corridor and the checkpoint beyond its far end."""
    sc = make_scenario("corridor", corridor_width=4.0, corridor_length=10.0)
    assert len(sc.obstacles) == 2
    ys = sorted((float(p[:, 1].min()), float(p[:, 1].max())) for p in sc.obstacles)
    assert ys[1][0] - ys[0][1] == pytest.approx(4.0)
    assert ys[0][0] == sc.arena[1] and ys[1][1] == sc.arena[3]  # wall to wall
    for p in sc.obstacles:
        np.testing.assert_allclose([p[:, 0].min(), p[:, 0].max()], [-5.0, 5.0])
    reach = 3.0 * sc.spreads.max()
    assert np.all(np.abs(sc.starts[:, 0]) - reach > 5.0)
    way = float(np.linalg.norm(sc.goals[0] - sc.starts[0]))
    assert sc.starts[0, 0] + sc.checkpoint_fraction * way > 5.0 + sc.robot_radius


def test_cross_corridors_is_a_plus_of_corridors_with_groups_at_the_arm_ends():
    sc = make_scenario("cross_corridors", corridor_width=8.0, arm_length=11.0)
    assert len(sc.obstacles) == 4
    # each block fills a corner of the arena up to the corridors' edges at +-4 m
    h = sc.arena[2]
    assert sc.arena == (-h, -h, h, h)
    corners = sorted(tuple(np.sign(p.mean(axis=0))) for p in sc.obstacles)
    assert corners == [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
    for p in sc.obstacles:
        np.testing.assert_allclose(sorted(np.abs(p).min(axis=0)), [4.0, 4.0])
        np.testing.assert_allclose(np.abs(p).max(axis=0), [h, h])
    np.testing.assert_allclose(np.linalg.norm(sc.starts, axis=1), 11.0)
    np.testing.assert_allclose(sc.goals, -sc.starts, atol=1e-12)
    # every start area lies across its arm, clear of the blocks
    assert np.all(3.0 * sc.spreads.max(axis=1) + sc.robot_radius <= 4.0)


def test_walled_scenarios_give_both_methods_the_wall_repulsion_unless_turned_off():
    """The scenes with walls turn the walls' F_r on for both methods by default;
    ``wall_repulsion=False`` is the paper's method, blind to walls."""
    for name, kwargs, want in (("corridor", {}, True), ("cross_corridors", {}, True),
                               ("bottleneck", {}, True),
                               ("bottleneck", {"wall_repulsion": False}, False),
                               ("corridor", {"wall_repulsion": False}, False),
                               ("headon", {}, False)):
        sc = make_scenario(name, **kwargs)
        assert sc.hierarchical.repulsion.walls is want
        assert sc.flat.repulsion == sc.hierarchical.repulsion


def test_epuck_defaults_are_the_papers_robots():
    """12 e-pucks of 7 cm diameter at about 0.13 m/s, kinematic model, 2 or 4 groups."""
    sc = make_scenario("epuck")
    assert sc.n_robots == 12 and sc.robot_radius == pytest.approx(0.035)
    assert sc.robot_model == "kinematic" and sc.max_speed == pytest.approx(0.13)
    assert make_scenario("epuck", n_groups=4).n_groups == 4


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("name,kwargs,match", [
    ("headon", {"n_robots": 0}, "n_robots"),
    ("headon", {"n_robots": -4}, "n_robots"),
    ("headon", {"n_robots": 2.5}, "n_robots"),
    ("headon", {"n_robots": "48"}, "n_robots"),
    ("crossing", {"n_groups": 0}, "n_groups"),
    ("crossing", {"n_groups": -1}, "n_groups"),
    ("crossing", {"n_robots": 3, "n_groups": 4}, "n_groups"),
    ("shared_goal", {"n_robots": 2, "n_groups": 3}, "n_groups"),
    ("headon", {"n_groups": 3}, "n_groups"),
    ("epuck", {"n_groups": 3}, "n_groups"),
    ("headon", {"robot_radius": 0.0}, "robot_radius"),
    ("headon", {"robot_radius": -0.25}, "robot_radius"),
    ("crossing", {"robot_radius": float("nan")}, "robot_radius"),
    ("headon", {"robot_model": "tank"}, "robot_model"),
    ("epuck", {"robot_model": "Holonomic"}, "robot_model"),
    ("headon", {"contact": "sticky"}, "contact"),
    ("bottleneck", {"contact": None}, "contact"),
    ("headon", {"max_cycles": 0}, "max_cycles"),
    ("scale", {"max_cycles": -5}, "max_cycles"),
    ("headon", {"dt": 0.0}, "dt"),
    ("headon", {"distance": -1.0}, "distance"),
    ("headon", {"checkpoint_fraction": 1.5}, "checkpoint_fraction"),
    ("bottleneck", {"door_width": 0.3}, "door_width"),
    ("bottleneck", {"wall_repulsion": 1}, "wall_repulsion"),
    ("corridor", {"corridor_width": 1.0}, "corridor_width"),
    ("corridor", {"corridor_length": 0.0}, "corridor_length"),
    ("corridor", {"n_groups": 3}, "n_groups"),
    ("cross_corridors", {"corridor_width": 3.0}, "corridor_width"),
    ("cross_corridors", {"arm_length": 4.0}, "arm_length"),
    ("cross_corridors", {"n_groups": 2}, "n_groups"),
    ("cross_corridors", {"wall_repulsion": "yes"}, "wall_repulsion"),
    ("headon", {"spacing": 0.2}, "spacing"),
    ("headon", {"start_spread": 0.0}, "start_spread"),
    ("headon", {"no_such_parameter": 1}, "no_such_parameter"),
    ("epuck", {"distance": 3.0}, "distance"),
])
def test_invalid_parameters_raise_value_error_naming_them(name, kwargs, match):
    """Each invalid scenario parameter is a ValueError whose message names it."""
    with pytest.raises(ValueError, match=match):
        make_scenario(name, **kwargs)


def test_unknown_scenario_name_is_value_error_listing_valid_ones():
    """An unknown scenario name is a ValueError naming it and the valid ones."""
    with pytest.raises(ValueError, match="scenario must be one of 'headon'.*got "
                                         "'no_such_scenario'"):
        make_scenario("no_such_scenario")


@pytest.mark.parametrize("name,kwargs", [("headon", {"start_spread": 0.05}),
                                         ("headon", {"start_spread": 0.3, "n_robots": 100}),
                                         ("crossing", {"start_spread": 0.1})])
def test_spawn_area_too_small_raises_naming_start_spread(name, kwargs):
    """A start area that cannot hold its group is a ValueError naming start_spread, from
    the placement and so from SwarmSim.reset (make_scenario itself accepts it)."""
    sc = make_scenario(name, **kwargs)
    with pytest.raises(ValueError, match="start_spread"):
        place_robots(sc, np.random.default_rng(0))
    sim = SwarmSim(sc)
    with pytest.raises(ValueError, match="start_spread"):
        sim.reset(0)


# ----------------------------------------------------------------------------- placement
@pytest.mark.parametrize("size", ["test", "default"])
def test_placement_is_non_overlapping_inside_arena_and_clear_of_obstacles(
        scenario_name, scenario_size, size):
    """Start positions at the test size and the defaults: centre distances >= 2r, discs
    inside the arena and clear of every obstacle (shapely distances)."""
    kwargs = scenario_size if size == "test" else {}
    for seed in range(3):
        sc, pos = placement(scenario_name, seed, **kwargs)
        r = sc.robot_radius
        assert pos.shape == (sc.n_robots, 2) and np.all(np.isfinite(pos))
        assert pdist(pos).min() >= 2 * r
        xmin, ymin, xmax, ymax = sc.arena
        assert np.all(pos[:, 0] - r >= xmin) and np.all(pos[:, 0] + r <= xmax)
        assert np.all(pos[:, 1] - r >= ymin) and np.all(pos[:, 1] + r <= ymax)
        for poly in sc.obstacles:
            shape = Polygon(poly)
            assert min(shape.distance(Point(p)) for p in pos) >= r


def test_placement_near_the_bottleneck_wall_avoids_it():
    """A start area over the wall: no robot overlaps an obstacle, and the area around
    the wall is still populated (the doorway)."""
    sc = make_scenario("bottleneck", n_robots=40, door_width=4.0)
    # group 0 starts centred on the wall (the scenario is data: move its start area)
    sc = dataclasses.replace(sc, starts=np.array([[0.0, 0.0], sc.starts[1]]))
    for seed in range(3):
        pos = place_robots(sc, np.random.default_rng(seed))
        shapes = [Polygon(p) for p in sc.obstacles]
        gaps = [min(s.distance(Point(p)) for s in shapes) for p in pos]
        assert min(gaps) >= sc.robot_radius
        assert np.any(np.abs(pos[:, 0]) < 1.0)  # the wall region is populated


def test_placement_is_deterministic_per_seed(scenario_name):
    """Same seed, same positions (bit for bit); different seeds, different positions."""
    _, a = placement(scenario_name, 7)
    _, b = placement(scenario_name, 7)
    _, c = placement(scenario_name, 8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_placement_centres_each_group_on_its_start():
    """Each group's mean position is its start centre (within sampling error)."""
    sc, pos = placement("crossing", 0, n_robots=160, n_groups=4)
    for g in range(sc.n_groups):
        mine = pos[sc.group_of == g]
        tol = 4 * sc.spreads[g].max() / np.sqrt(len(mine))
        assert np.linalg.norm(mine.mean(axis=0) - sc.starts[g]) < tol


@pytest.mark.parametrize("kwargs", [{"n_robots": 400, "start_spread": 6.0, "distance": 60.0},
                                    {"n_robots": 400, "start_spread": 3.0,
                                     "start_aspect": 4.0, "distance": 40.0},
                                    {"n_robots": 48},
                                    {"n_robots": 200}])
def test_start_spread_roughly_matches_spreads(kwargs):
    """The standard deviations along and across the travel direction are within 25 % of
    ``spreads`` (an aspect > 1 stretches the area across the direction of travel)."""
    sc = make_scenario("headon", **kwargs)
    stds = []
    for seed in range(4):
        pos = place_robots(sc, np.random.default_rng(seed))
        for g in range(2):
            heading = sc.goals[g] - sc.starts[g]
            heading = heading / np.linalg.norm(heading)
            rel = pos[sc.group_of == g] - sc.starts[g]
            along = rel @ heading
            across = rel @ np.array([-heading[1], heading[0]])
            stds.append([along.std(), across.std()])
    ratio = np.mean(stds, axis=0) / sc.spreads[0]
    assert np.all(ratio > 0.75) and np.all(ratio < 1.25), ratio
    if kwargs.get("start_aspect", 1.0) > 1:
        assert sc.spreads[0, 1] == pytest.approx(4 * sc.spreads[0, 0])
        assert np.mean(stds, axis=0)[1] > 3 * np.mean(stds, axis=0)[0]


def test_model_names_and_contact_models_are_those_of_the_robots_and_the_world():
    """One definition each: the scenarios validate against the robot models' registry and
    the world's contact models, and size the shared goal with the sim's abstraction
    margin."""
    from swarm_envs import robots, scenarios, sim, world
    assert scenarios.ROBOT_MODELS is robots.ROBOT_MODELS
    assert scenarios.CONTACT_MODELS is world.CONTACT_MODELS
    assert sim.ABSTRACTION_MARGIN_RADII == scenarios.ABSTRACTION_MARGIN_RADII
    sc = make_scenario("headon", robot_model="unicycle")
    assert sc.model_params == robots.model_defaults("unicycle")


def test_placement_with_unicycles_and_stall_is_valid_for_the_world():
    """Every robot model and contact builds and resets (the world accepts the placement)."""
    for model in ROBOT_MODELS:
        for contact in CONTACT_MODELS:
            sim = SwarmSim("headon", n_robots=12, robot_model=model, contact=contact)
            sim.reset(3)
            assert sim.positions.shape == (12, 2)


@pytest.mark.parametrize("name,kwargs", [("headon", {"distance": 2.0}),
                                         ("crossing", {"radius": 1.0})])
def test_overlapping_start_areas_never_give_overlapping_robots(name, kwargs):
    """Start areas that could overlap are rejected when the scenario is made, with a
    ValueError naming the parameter, whatever the seed."""
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_scenario(name, **kwargs)
    spread = {"headon": {"distance": 12.0}, "crossing": {"radius": 6.0}}[name]
    sc = make_scenario(name, **spread)
    for seed in range(3):
        pos = place_robots(sc, np.random.default_rng(seed))
        first = sc.group_of == 0
        assert cdist(pos[first], pos[~first]).min() >= 2 * sc.robot_radius


def test_whether_a_scenario_can_be_placed_does_not_depend_on_the_seed():
    """A scenario either places for every seed or is rejected for every seed."""
    with pytest.raises(ValueError, match="distance"):
        make_scenario("headon", distance=6.0)
    sc = make_scenario("headon", distance=12.0)
    outcomes = set()
    for seed in range(30):
        try:
            place_robots(sc, np.random.default_rng(seed))
            outcomes.add("placed")
        except ValueError:
            outcomes.add("rejected")
    assert len(outcomes) == 1, outcomes


# ------------------------------------------------------------- one time measure at every N
@pytest.mark.parametrize("n_robots", [20, 50, 100, 200, 500])
def test_headon_checkpoint_lies_at_three_quarters_of_the_way_at_every_size(n_robots):
    """The paper's time measure is one definition at every N: with the default distance
    each group's checkpoint line lies at exactly 3/4 of its start-to-goal way (the sim's
    guard, which moves the line back before the goal region, never binds), for every
    seed tried; and 500 robots are placed (the distance grows with the groups)."""
    sim = SwarmSim("headon", n_robots=n_robots, robot_model="unicycle", contact="stall")
    for seed in range(5):
        sim.reset(seed)
        way = np.linalg.norm(sim.group_goals - sim.checkpoint_origin, axis=1)
        np.testing.assert_allclose(sim.checkpoint_distance / way, 0.75, rtol=1e-12)
        first = sim.group_of == 0
        assert cdist(sim.positions[first], sim.positions[~first]).min() >= 2 * sim.radius


@pytest.mark.parametrize("n_robots", [20, 50, 100, 200, 500])
def test_headon_distance_bounds_the_goal_regions_reach_with_room(n_robots):
    """``headon_distance`` takes the abstraction's semi-axis along travel to be at most
    ``4.25 spread + r``; over seeds 0-99 it is below that (the default distance holds the
    3/4 line before the goal region for seeds not tried above too)."""
    from swarm_envs import geometry

    sc = make_scenario("headon", n_robots=n_robots)
    spread, r = sc.spreads.max(), sc.robot_radius
    d = 2 * sc.starts[1, 0]
    assert d == scenarios.headon_distance(spread, r)
    worst = 0.0
    for seed in range(100):
        e = geometry.abstraction_from_points(
            place_robots(sc, np.random.default_rng(seed)), sc.group_of, 2,
            margin=scenarios.ABSTRACTION_MARGIN_RADII * r)
        along = np.hypot(e[:, 3] * np.cos(e[:, 2]), e[:, 4] * np.sin(e[:, 2]))
        worst = max(worst, along.max())
    # the goal region reaches worst + r behind the goal; the guard wants one more r
    assert worst + 2 * r < 0.25 * d
    if d > 24.0:
        assert worst < 4.25 * spread + r


def test_headon_distance_keeps_24_m_for_paper_sized_groups_and_grows_beyond():
    """24 m up to about 50 robots (the paper's distance for its sizes), then 4 times the
    reach behind the goal; an explicit distance is kept as given."""
    assert 2 * make_scenario("headon", n_robots=48).starts[1, 0] == 24.0
    assert 2 * make_scenario("headon", n_robots=100).starts[1, 0] > 24.0
    assert 2 * make_scenario("headon", n_robots=100, distance=24.0).starts[1, 0] == 24.0
    small = scenarios.headon_distance(1.0, 0.25)
    assert small == 24.0
    assert scenarios.headon_distance(5.0, 0.25) == pytest.approx(4 * (4.25 * 5.0 + 0.75))
    assert scenarios.headon_distance(5.0, 0.25, 0.5) == pytest.approx(2 * (4.25 * 5.0 + 0.75))
    assert scenarios.headon_distance(5.0, 0.25, 1.0) == scenarios.headon_distance(5.0, 0.25)
