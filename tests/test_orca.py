"""Tests of the ORCA baseline (baselines/orca.py); skipped without pyrvo."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import swarm_envs
from baselines import orca
from baselines.orca import ORCAPolicy

needs_pyrvo = pytest.mark.skipif(not orca.orca_available(),
                                 reason="pyrvo is not installed (the orca extra)")


def test_missing_pyrvo_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrvo", None)  # makes ``import pyrvo`` fail
    assert not orca.orca_available()
    env = swarm_envs.parallel_env("headon", "robots", n_robots=4, distance=5.0)
    with pytest.raises(ImportError, match=r"swarm_envs\[orca\]"):
        ORCAPolicy.for_env(env)


@needs_pyrvo
@pytest.mark.parametrize("model", ["holonomic", "kinematic"])
def test_action_conversion_free_space(model):
    kwargs = {"n_robots": 4, "robot_model": model}
    if model == "kinematic":
        kwargs["max_speed"] = 0.5
    env = swarm_envs.parallel_env("headon", "robots", distance=5.0, **kwargs)
    policy = ORCAPolicy.for_env(env)
    lay = env.robot_layout
    obs = np.zeros((2, lay.size), np.float32)
    obs[:, lay["goal"].slice] = [(10.0, 0.0),  # far: top speed towards it
                                 (0.0, 0.1)]  # near: goal / goal_time
    obs[1, lay["velocity"].slice] = (0.0, 0.2)
    v = policy.velocities(obs)
    vmax = env.sim.scenario.max_speed
    np.testing.assert_allclose(v[0], (vmax, 0.0), atol=1e-5)
    np.testing.assert_allclose(v[1], (0.0, min(vmax, 0.1 / policy.goal_time)), atol=1e-5)
    a = policy.act_robots(obs)
    if model == "kinematic":
        np.testing.assert_allclose(a, v / vmax, atol=1e-6)
    else:
        want = (v - lay.get(obs, "velocity")) / env.sim.dt / env.robot_action_scale
        want *= np.minimum(1.0, 1.0 / np.maximum(np.linalg.norm(want, axis=1, keepdims=True),
                                                 1e-12))
        np.testing.assert_allclose(a, want, atol=1e-5)
    assert np.all(np.linalg.norm(a, axis=1) <= 1.0 + 1e-9)


@needs_pyrvo
def test_scenes_equal_one_global_orca_step():
    """Robot i's ORCA velocity from its observation equals RVO2's in one global
    simulation of all robots (every neighbour observed)."""
    import pyrvo

    env = swarm_envs.parallel_env("headon", "robots", n_robots=6, distance=5.0,
                                  n_neighbors=8, sensing_radius=3.0)
    policy = ORCAPolicy.for_env(env)
    obs, _ = env.reset(seed=1)
    for _ in range(60):  # bring the groups close together
        obs, *_ = env.step(policy(obs))
    rows = np.stack([obs[a] for a in env.agents])
    mine = policy.velocities(rows)

    sim = env.sim
    points, vel = sim.control_points()
    r = policy.radius * (1 + policy.safety_margin)
    g = pyrvo.RVOSimulator()
    g.set_time_step(policy.dt)
    pref = policy.preferred_velocities(rows)
    for i in range(sim.n_robots):
        g.add_agent(tuple(points[i]), policy.neighbor_dist, 8, policy.time_horizon,
                    policy.time_horizon, r, policy.max_speed, tuple(vel[i]))
        g.set_agent_pref_velocity(i, tuple(pref[i]))
    g.do_step()
    theirs = np.array([g.get_agent_velocity(i).to_tuple() for i in range(sim.n_robots)])
    np.testing.assert_allclose(mine, theirs, atol=2e-3)


@needs_pyrvo
def test_stateless_and_deterministic():
    env = swarm_envs.parallel_env("crossing", "robots", n_robots=8, n_groups=4, radius=4.0)
    policy = ORCAPolicy.for_env(env)
    obs_a, _ = env.reset(seed=0)
    first = policy(obs_a)
    obs_b, *_ = env.step(first)
    policy(obs_b)
    again = policy(obs_a)
    assert all(np.array_equal(first[a], again[a]) for a in first)
    fresh = ORCAPolicy.for_env(env)(obs_a)
    assert all(np.array_equal(first[a], fresh[a]) for a in first)


@needs_pyrvo
def test_orca_episode_reaches_goals_without_collisions():
    env = swarm_envs.parallel_env("headon", "robots", n_robots=6, distance=5.0,
                                  max_cycles=400)
    policy = ORCAPolicy.for_env(env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
    m = next(iter(infos.values()))["episode_metrics"]
    assert m["success_rate"] == 1.0
    assert m["collisions"] == 0


@needs_pyrvo
def test_tracks():
    with pytest.raises(ValueError, match="groups"):
        ORCAPolicy.for_env(swarm_envs.parallel_env("headon", "groups", n_robots=4))
    env = swarm_envs.parallel_env("headon", "both", n_robots=4, distance=5.0)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="robot agents only"):
        ORCAPolicy.for_env(env)(obs)

    def groups(o):
        return {a: np.zeros(2, np.float32) for a in o}

    actions = ORCAPolicy.for_env(env, group_policy=groups)(obs)
    assert list(actions) == list(obs)
    env.step(actions)
