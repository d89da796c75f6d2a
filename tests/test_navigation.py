"""The scripted group level in scenes with obstacles (docs/design.md section 5.8): when it
navigates, the roadmap's virtual goals, giving way in a squeeze, and the observation
face's reconstruction of the sim's."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.scripted import HierarchicalPolicy
from swarm_envs import SwarmSim, control, navigation, observations
from swarm_envs.control import GroupGains
from swarm_envs.env import parallel_env
from swarm_envs.obstacles import StaticScene
from swarm_envs.roadmap import Roadmap

# a wall across x = 0 with a door 3 m wide
WALLS = [np.array([[-0.25, -6.0], [0.25, -6.0], [0.25, -1.5], [-0.25, -1.5]]),
         np.array([[-0.25, 1.5], [0.25, 1.5], [0.25, 6.0], [-0.25, 6.0]])]
SCENE = StaticScene.build((-12.0, -6.0, 12.0, 6.0), WALLS)
R = 0.25


@pytest.mark.parametrize(("navigate", "confine", "obstacles", "external", "expected"), [
    ("confined", "external", True, True, True),      # the groups track
    ("confined", "external", True, False, False),    # the sim's own scripted level
    ("confined", "always", True, False, True),
    ("confined", "external", False, True, False),    # the arena alone
    ("confined", "never", True, True, False),
    ("always", "never", False, False, True),
    ("never", "always", True, True, False),
])
def test_the_group_level_navigates_where_its_ellipses_are_kept_off_obstacles(
        navigate, confine, obstacles, external, expected) -> None:
    gains = GroupGains(navigate=navigate, confine=confine, confine_obstacles=obstacles)
    assert control.navigates(gains, external) is expected
    with pytest.raises(ValueError, match="GroupGains.navigate"):
        GroupGains(navigate="sometimes")


NEED = np.array([16.0, 16.0])  # the area two groups of 25 robots take at 0.8 m spacing


def test_a_group_behind_the_wall_aims_at_the_door_and_one_that_sees_its_goal_at_it() -> None:
    roadmap = Roadmap.for_groups(SCENE, R)
    ellipses = np.array([[-5.0, -4.0, 0.0, 1.0, 1.0], [-5.0, 0.0, 0.0, 1.0, 1.0]])
    goals = np.array([[8.0, -4.0], [8.0, 0.0]])
    virtual = navigation.steering_goals(ellipses, goals, NEED, roadmap, SCENE, R, 2)
    # group 0 heads for the grown corner of the door's lower jamb, (-1.25, -0.5)
    lead = virtual[0] - ellipses[0, :2]
    corner = np.array([-1.25, -0.5]) - ellipses[0, :2]
    np.testing.assert_allclose(lead / np.hypot(*lead), corner / np.hypot(*corner))
    _, length = roadmap.paths(ellipses[:1, :2], goals[:1])
    np.testing.assert_allclose(np.hypot(*lead), length[0])
    np.testing.assert_array_equal(virtual[1], goals[1])


def test_of_two_groups_meeting_in_the_door_the_one_with_the_longer_way_gives_way() -> None:
    roadmap = Roadmap.for_groups(SCENE, R)
    # both flattened into the door (their support along y ends a radius off the jambs)
    # to 7.9 m^2, below a third of the 16 m^2 their robots take, and overlapping; group 1
    # is nearer its goal
    e = np.array([[-0.9, 0.0, 0.0, 2.0, 1.25], [0.8, 0.0, 0.0, 2.0, 1.25]])
    goals = np.array([[10.0, 0.0], [-6.0, 0.0]])
    need = np.array([24.0, 24.0])
    assert navigation.pressed(e, SCENE, R).all()
    assert navigation.squeezed(e, need, SCENE, R).all()
    virtual = navigation.steering_goals(e, goals, need, roadmap, SCENE, R, 2)
    assert virtual[0, 0] < e[0, 0]       # group 0 backs off, away from its goal
    np.testing.assert_array_equal(virtual[1], goals[1])
    # apart, in the open, or pressed but holding a third of what their robots take,
    # nobody gives way
    apart = e.copy()
    apart[0, 0] = -5.0
    np.testing.assert_array_equal(
        navigation.steering_goals(apart, goals, need, roadmap, SCENE, R, 2), goals)
    open_scene = StaticScene.build(SCENE.arena, [])
    assert not navigation.pressed(e, open_scene, R).any()
    roomy = need / 2.0
    assert not navigation.squeezed(e, roomy, SCENE, R).any()
    np.testing.assert_array_equal(
        navigation.steering_goals(e, goals, roomy, roadmap, SCENE, R, 2), goals)


class _Float64Numpy:
    """numpy with ``float32`` meaning ``float64`` (the observations then hold float64)."""

    float32 = np.float64

    def __getattr__(self, name: str):
        return getattr(np, name)


def test_the_policy_navigates_as_the_sim_does_on_the_groups_track(monkeypatch) -> None:
    # a bottleneck with a door narrower than the groups: the observation face, given
    # float64 observations, computes the accelerations of the sim's scripted group level
    # handed in as group actions, step by step, giving way included
    monkeypatch.setattr(observations, "np", _Float64Numpy())
    env = parallel_env("bottleneck", control="groups", n_robots=12, door_width=2.0,
                       distance=12.0)
    policy = HierarchicalPolicy.for_env(env)
    obs, _ = env.reset(seed=1)
    sim = env.sim
    gave_way = False
    for _ in range(200):
        rows = np.stack([obs[a] for a in env.group_agents])
        u_policy = policy.group_commands(rows)
        u_sim = sim.scripted_group_actions(external=True)
        np.testing.assert_allclose(u_policy, u_sim, atol=1e-9)
        tight = navigation.squeezed(sim.ellipses, sim._needed_areas, sim.world.scene,
                                    sim.radius)
        virtual = navigation.steering_goals(sim.ellipses, sim.group_goals,
                                            sim._needed_areas, sim.roadmap,
                                            sim.world.scene, sim.radius, sim.n_groups)
        back = np.sum((virtual - sim.ellipses[:, :2]) * (sim.group_goals
                                                         - sim.ellipses[:, :2]), axis=1)
        gave_way |= bool(tight.any() and (back < 0).any())
        obs = env.step(dict(zip(env.group_agents, policy.act_groups(rows), strict=True)))[0]
    assert gave_way


def test_the_sims_own_scripted_level_is_the_papers_unless_confined() -> None:
    # a group behind the wall, its goal beyond it: navigating would turn its goal force
    # towards the door; the robots track's scripted groups (unconfined by default) keep
    # eq. (7)'s, bit for bit the same as with navigate="never"
    actions = {}
    for navigate in ("confined", "never", "always"):
        sim = SwarmSim("bottleneck", n_robots=12, door_width=2.0,
                       group={"navigate": navigate})
        sim.reset(0)
        e = sim.ellipses.copy()
        e[0, :2] = [-4.0, -2.5]
        sim.ellipses = e
        actions[navigate] = sim.scripted_group_actions()
    np.testing.assert_array_equal(actions["confined"], actions["never"])
    assert not np.allclose(actions["always"][0], actions["never"][0])


def test_the_groups_pass_a_door_narrower_than_either_only_when_they_navigate() -> None:
    # v1's bottleneck-40x2-door3 on the groups track, seed 1: with the roadmap and giving
    # way, every robot is at its goal within 900 steps; without them the two groups
    # block each other in the door and none is
    from swarm_envs.leaderboard import SUITES

    cfg = SUITES["v1"].config("bottleneck-40x2-door3")
    at_goal = {}
    for navigate in ("confined", "never"):
        kwargs = cfg.env_arguments()
        kwargs["group"] = {**kwargs.get("group", {}), "navigate": navigate}
        env = parallel_env(cfg.scenario, control="groups", **kwargs)
        policy = HierarchicalPolicy.for_env(env)
        obs, _ = env.reset(seed=1)
        for _ in range(900):
            obs, _, _, _, infos = env.step(policy(obs))
            if not env.agents:
                break
        at_goal[navigate] = next(iter(infos.values()))["metrics"]["at_goal_fraction"]
    assert at_goal == {"confined": 1.0, "never": 0.0}
