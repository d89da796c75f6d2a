"""The controller registry and the resolved settings that sim, env and policies share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
from scipy.spatial import cKDTree

from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy, _ScriptedPolicy
from swarm_envs import control, controllers
from swarm_envs.controllers import (
    GROUP_CONTROLLERS,
    ROBOT_CONTROLLERS,
    register_robot_controller,
    resolve_settings,
)
from swarm_envs.env import parallel_env
from swarm_envs.scenarios import make_scenario
from swarm_envs.sim import SwarmSim


@dataclass(frozen=True)
class PullGains:
    """A plain pull to the own goal, unsaturated, with the shared local repulsion."""

    k: float = 0.5
    repulsion: control.RepulsionGains = field(default_factory=control.RepulsionGains)


def pull_command(scene: control.RobotScene, gains: PullGains) -> np.ndarray:
    return gains.k * (scene.goals - scene.points) + scene.repulsion(gains.repulsion)


@pytest.fixture
def pull():
    """The controller ``pull`` registered for one test."""
    entry = register_robot_controller(
        "pull", gains_type=PullGains, command=pull_command,
        defaults=lambda sc: PullGains(repulsion=sc.flat.repulsion),
        summary="a linear pull to the own goal")
    yield entry
    del ROBOT_CONTROLLERS["pull"]


def test_a_controller_in_one_registration_drives_sim_env_and_policy(pull):
    """One registration: the sim's scripted robot level runs it with its default gains
    (from the scenario) or overrides, the env takes it as its robot_controller, and a
    scripted policy naming it acts from observations with the settings the env's sim
    resolved, giving the sim's commands up to float32 rounding."""
    sim = SwarmSim("crossing", n_robots=16, n_groups=4, robot_controller="pull")
    assert sim.settings.robot is pull
    assert sim.settings.gains == PullGains(repulsion=sim.scenario.flat.repulsion)
    assert sim.sensing_range == sim.scenario.flat.repulsion.delta + 2 * sim.radius
    sim.reset(0)
    pairs = sim.neighbor_pairs()
    expected = 0.5 * (sim.robot_goals - sim.positions) + control.local_repulsion(
        sim.positions, pairs, sim.radius, sim.scenario.flat.repulsion)
    np.testing.assert_array_equal(sim.scripted_robot_actions(), expected)
    before = sim.positions.copy()
    sim.step()
    assert not np.array_equal(sim.positions, before)

    slow = SwarmSim("crossing", n_robots=16, n_groups=4, robot_controller="pull",
                    gains={"pull": {"k": 0.25}})
    assert slow.settings.gains.k == 0.25

    class PullPolicy(_ScriptedPolicy):
        name = "pull"
        robot_controller = "pull"
        group_controller = "straight"

    env = parallel_env("crossing", "both", n_robots=16, n_groups=4, n_neighbors=15,
                       robot_controller="pull", group_controller="straight")
    env.reset(seed=1)
    policy = PullPolicy.for_env(env)
    assert policy.settings.robot_gains == env.sim.settings.robot_gains
    assert policy.settings.group_gains() == env.sim.settings.group_gains("straight")
    sim = env.sim
    points, _ = sim.control_points()
    obs_pairs = cKDTree(points).query_pairs(sim.sensing_range, output_type="ndarray")
    u = sim.scripted_robot_actions(pairs=obs_pairs)
    np.testing.assert_allclose(policy.robot_commands(env.robot_observations()), u,
                               atol=1e-5)


def test_the_settings_are_resolved_once_and_shared():
    """The sim's gain attributes are its settings', the env's sim holds them, and a
    policy bound to the env starts from them (its own overrides on top)."""
    env = parallel_env("headon", "both", n_robots=6, hierarchical={"k1": 9.0},
                       flat={"k_goal": 2.0}, group={"k3": 0.5})
    s = env.sim.settings
    assert (env.sim.hierarchical_gains, env.sim.flat_gains, env.sim.group_gains) == (
        s.robot_gains["hierarchical"], s.robot_gains["flat"], s.group)
    assert s.robot_gains["hierarchical"].k1 == 9.0 and s.group.k3 == 0.5
    pol = HierarchicalPolicy.for_env(env, hierarchical={"k2": 1.0})
    assert pol.settings.gains.k1 == 9.0 and pol.settings.gains.k2 == 1.0
    assert pol.settings.robot_gains["flat"].k_goal == 2.0
    assert LocalRepulsionPolicy.for_env(env).settings.gains == s.robot_gains["flat"]


def test_group_controllers_set_the_avoidance():
    sc = make_scenario("headon", n_robots=6)
    s = resolve_settings(sc, group_controller="straight")
    assert s.group == sc.group and s.group.avoidance
    assert not s.group_gains().avoidance and s.group_gains("avoidance") is s.group
    assert set(GROUP_CONTROLLERS) == {"avoidance", "straight"}


@pytest.mark.parametrize("kwargs, match", [
    ({"robot_controller": "pid"}, "robot_controller must be one of 'hierarchical', 'flat'"),
    ({"group_controller": "swarm"}, "group_controller must be one of"),
    ({"overrides": {"hierarchy": {"k1": 1.0}}}, r"unknown gain override\(s\) \['hierarchy'\]"),
    ({"overrides": {"flat": {"k_goal": -1.0}}}, "FlatGains.k_goal"),
])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        resolve_settings(make_scenario("headon", n_robots=6), **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"name": "flat"}, "must be new"),
    ({"name": "group"}, "not 'group'"),
    ({"name": "Bad-Name"}, "lower-case"),
    ({"gains_type": control.GroupGains}, "repulsion field"),
    ({"command": None}, "command"),
    ({"summary": " "}, "summary"),
])
def test_a_bad_registration_is_refused_and_changes_nothing(kwargs, match):
    args = {"name": "new_one", "gains_type": PullGains, "command": pull_command,
            "defaults": lambda sc: PullGains(), "summary": "a pull", **kwargs}
    before = dict(ROBOT_CONTROLLERS)
    with pytest.raises(ValueError, match=match):
        register_robot_controller(args.pop("name"), **args)
    assert controllers.ROBOT_CONTROLLERS == before


def test_the_settings_pickle_with_the_sim():
    """An env pickles (the leaderboard's workers, SB3's subprocesses): so do the settings."""
    import pickle

    sim = SwarmSim("headon", n_robots=6, flat={"k_goal": 2.0})
    back = pickle.loads(pickle.dumps(sim.settings))
    assert back == sim.settings and back.gains == sim.settings.gains
