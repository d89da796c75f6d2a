"""The PettingZoo face: API tests for every scenario and control mode, determinism,
registration, rewards, episode end, bad input and clipping."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import subprocess
import sys
import types
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402
import pettingzoo  # noqa: E402
import pytest  # noqa: E402
from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)

import swarm_envs  # noqa: E402, F401  (registers the environments)
from swarm_envs import rewards as rw  # noqa: E402
from swarm_envs.env import SHAPE_LIMITS, SwarmEnv, env, parallel_env  # noqa: E402
from swarm_envs.scenarios import SCENARIOS, make_scenario  # noqa: E402
from swarm_envs.sim import SwarmSim  # noqa: E402

CONTROLS = ("robots", "groups", "both")


def _random_actions(e, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {a: rng.uniform(-1, 1, e.action_space(a).shape).astype(np.float32)
            for a in e.agents}


def _snapshot(e: SwarmEnv) -> dict:
    s = e.sim
    return {"positions": s.positions.copy(), "velocities": s.velocities.copy(),
            "headings": s.headings.copy(), "ellipses": s.ellipses.copy(),
            "group_velocities": s.group_velocities.copy(), "t": s.t,
            "summary": repr(s.summary()), "agents": list(e.agents),
            "contact_keys": s.tracker._prev_keys.copy(),
            "arrived": s.tracker._arrived_ever.copy(),
            "robot_distance": e._core.rewards._robot_distance.copy()}


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


# --------------------------------------------------------------------- PettingZoo tests
# every registered scenario at its test size (the scenario_name and scenario_size fixtures)
@pytest.mark.parametrize("control", CONTROLS)
def test_pettingzoo_api(scenario_name: str, scenario_size: dict, control: str) -> None:
    scenario = scenario_name
    kwargs = {**scenario_size, "max_cycles": 25}
    with warnings.catch_warnings():
        # "both" has two kinds of agent with different observation sizes, by design
        warnings.filterwarnings("ignore", "Agents have different observation space sizes")
        warnings.filterwarnings("ignore", "Observations are different shapes")
        parallel_api_test(parallel_env(scenario, control, **kwargs), num_cycles=25)
        api_test(env(scenario, control, **kwargs), num_cycles=25)
    shim = types.SimpleNamespace(
        parallel_env=functools.partial(parallel_env, scenario, control, **scenario_size),
        env=functools.partial(env, scenario, control, **scenario_size))
    max_cycles_test(shim)
    parallel_seed_test(functools.partial(parallel_env, scenario, control, **kwargs))


@pytest.mark.parametrize("control", CONTROLS)
def test_render(scenario_name: str, scenario_size: dict, control: str) -> None:
    pytest.importorskip("pygame")
    render_test(functools.partial(env, scenario_name, control, **scenario_size))


def test_render_without_mode_warns_and_returns_none() -> None:
    e = parallel_env("headon", n_robots=4)
    e.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert e.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env("headon", n_robots=4, render_mode="ansi")


def test_rgb_array_frame() -> None:
    pytest.importorskip("pygame")
    e = parallel_env("headon", n_robots=4, render_mode="rgb_array")
    e.reset(seed=0)
    frame = e.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    e.close()


# -------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("control", CONTROLS)
def test_determinism_over_120_steps(control: str) -> None:
    """Two fresh envs, same seed, same actions: identical observations, rewards and infos
    (reward terms and metrics included), bit for bit."""
    envs = [parallel_env("crossing", control, n_robots=16, n_groups=4, max_cycles=120)
            for _ in range(2)]
    outs = [e.reset(seed=11) for e in envs]
    rng = np.random.default_rng(5)
    steps = 0
    while envs[0].agents:
        acts = _random_actions(envs[0], rng)
        outs = [e.step(acts) for e in envs]
        steps += 1
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = outs
        assert o1.keys() == o2.keys() == set(acts)
        for a in o1:
            assert np.array_equal(o1[a], o2[a]), a
            assert np.array_equal(r1[a], r2[a]), a
            assert te1[a] == te2[a] and tr1[a] == tr2[a]
            assert i1[a].keys() == i2[a].keys()
            t1, t2 = i1[a]["reward_terms"], i2[a]["reward_terms"]
            assert t1.keys() == t2.keys()
            assert np.array_equal(list(t1.values()), list(t2.values())), a
            m1, m2 = i1[a]["metrics"], i2[a]["metrics"]
            assert np.array_equal(list(m1.values()), list(m2.values())), a
        assert envs[0].agents == envs[1].agents
    assert steps == 120
    assert repr(i1["robot_0" if control != "groups" else "group_0"]["episode_metrics"]) == \
        repr(i2["robot_0" if control != "groups" else "group_0"]["episode_metrics"])


def _trajectory_digest() -> str:
    """SHA-256 of 100 steps of observations, rewards and reward terms."""
    e = parallel_env("crossing", "both", n_robots=12, n_groups=4, max_cycles=100)
    obs, _ = e.reset(seed=21)
    rng = np.random.default_rng(8)
    h = hashlib.sha256()
    while e.agents:
        obs, rew, _, _, infos = e.step(_random_actions(e, rng))
        for a in sorted(obs):
            h.update(obs[a].tobytes())
            h.update(np.float64(rew[a]).tobytes())
            h.update(np.array(list(infos[a]["reward_terms"].values())).tobytes())
    return h.hexdigest()


def test_determinism_across_processes() -> None:
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from test_env import _trajectory_digest; print(_trajectory_digest())")
    out = subprocess.run([sys.executable, "-c", code, os.path.dirname(__file__)],
                         capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == _trajectory_digest()


def test_seeding_matches_the_sim_and_continues() -> None:
    e = parallel_env("headon", n_robots=10)
    e.reset(seed=7)
    sim = SwarmSim("headon", n_robots=10)
    sim.reset(7)
    np.testing.assert_array_equal(e.sim.positions, sim.positions)
    first = e.reset()[0]
    e2 = parallel_env("headon", n_robots=10)
    e2.reset(seed=7)
    second = e2.reset()[0]
    for a in first:
        np.testing.assert_array_equal(first[a], second[a])
    with pytest.raises(ValueError, match="seed"):
        e.reset(seed=-1)


# --------------------------------------------------------------------------- registry
@pytest.mark.skipif(not hasattr(pettingzoo, "parallel_registry"),
                    reason="PettingZoo < 1.27 has no registry")
def test_registration_and_make() -> None:
    for name in SCENARIOS:
        assert f"swarm_envs/{name}-v1" in pettingzoo.parallel_registry
        assert f"swarm_envs/{name}-v1" in pettingzoo.aec_registry
    par = pettingzoo.make("parallel", "swarm_envs/headon-v1", n_robots=6, control="both")
    assert isinstance(par, SwarmEnv)
    assert par.metadata["name"] == "swarm_envs/headon-v1"
    assert par.possible_agents[-1] == "group_1" and len(par.possible_agents) == 8
    aec = pettingzoo.make("aec", "swarm_envs/crossing-v1", n_robots=8, max_cycles=3)
    assert isinstance(aec, pettingzoo.AECEnv)
    assert aec.unwrapped.max_cycles == 3
    assert aec.metadata["name"] == "swarm_envs/crossing-v1"
    assert swarm_envs.parallel_env is parallel_env and swarm_envs.env is env
    assert swarm_envs.register_environments() == [f"swarm_envs/{s}-v1" for s in SCENARIOS]


def test_metadata_and_spaces() -> None:
    e = parallel_env("epuck", "both", n_robots=8, n_groups=4)
    assert e.metadata == {"name": "swarm_envs/epuck-v1",
                          "render_modes": ["rgb_array", "human"], "render_fps": 20,
                          "is_parallelizable": True}
    assert e.possible_agents == [f"robot_{i}" for i in range(8)] + [f"group_{j}"
                                                                     for j in range(4)]
    assert e.observation_space("robot_0").shape == (91,)
    assert e.observation_space("group_3").shape == (38,)
    assert e.observation_space("robot_1") is e.observation_space("robot_1")
    assert e.action_space("group_2") is e.action_space("group_2")
    for a in e.possible_agents:
        space = e.action_space(a)
        assert space.shape == (2,) and space.dtype == np.float32
        assert np.all(space.low == -1) and np.all(space.high == 1)
    with pytest.raises(KeyError, match="robot_8"):
        e.observation_space("robot_8")
    # the kinematic e-puck scales actions to velocities, the others to accelerations
    assert e.robot_action_scale == pytest.approx(0.13)
    assert parallel_env("headon", n_robots=4).robot_action_scale == 4.0
    e.reset(seed=0)
    assert e.state_space.contains(e.state())


# ------------------------------------------------------------------- actions, clipping
def test_actions_are_scaled_to_the_model() -> None:
    """From rest and without contacts, a holonomic robot reaches a * max_accel * dt; a
    group's velocity grows by a * group max_accel * dt."""
    e = parallel_env("headon", "both", n_robots=4)
    e.reset(seed=0)
    act = {a: np.array([0.5, -0.25], np.float32) for a in e.agents}
    e.step(act)
    np.testing.assert_allclose(e.sim.velocities, np.tile([0.5 * 4 * 0.05, -0.25 * 4 * 0.05],
                                                         (4, 1)), atol=1e-7)
    gmax = e.sim.group_gains.max_accel
    np.testing.assert_allclose(e.sim.group_velocities,
                               np.tile([0.5 * gmax * 0.05, -0.25 * gmax * 0.05], (2, 1)),
                               atol=1e-7)


@pytest.mark.parametrize("control", CONTROLS)
def test_out_of_range_actions_are_clipped(control: str) -> None:
    envs = [parallel_env("headon", control, n_robots=6) for _ in range(2)]
    for e in envs:
        e.reset(seed=3)
    big = {a: np.array([7.0, -1e9], np.float64) for a in envs[0].agents}
    unit = {a: np.array([1.0, -1.0], np.float32) for a in envs[0].agents}
    for _ in range(3):
        o1, r1, *_ = envs[0].step(big)
        o2, r2, *_ = envs[1].step(unit)
    for a in o1:
        np.testing.assert_array_equal(o1[a], o2[a])
        assert r1[a] == r2[a]


def test_actions_accept_lists_ints_and_float64() -> None:
    """Lists, tuples, int and float16 arrays act as the float32 arrays of their values."""
    e, ref = parallel_env("headon", "both", n_robots=4), parallel_env("headon", "both",
                                                                      n_robots=4)
    e.reset(seed=0)
    ref.reset(seed=0)
    acts = {a: [0, 1] for a in e.agents}
    acts["robot_0"] = np.array([1, 0], np.int64)
    acts["robot_1"] = (0.5, 0.5)
    acts["group_0"] = np.zeros(2, np.float16)
    obs, rewards, *_ = e.step(acts)
    want_obs, want_rewards, *_ = ref.step({a: np.asarray(v, np.float32)
                                          for a, v in acts.items()})
    for a in e.agents:
        np.testing.assert_array_equal(obs[a], want_obs[a], err_msg=a)
        assert rewards[a] == want_rewards[a], a
    assert e.sim.velocities[0, 0] > 0 and e.sim.velocities[1, 0] > 0  # the actions acted


# ------------------------------------------------------------------------- bad input
BAD_ACTIONS = [
    ("robot_2", np.array([np.nan, 0.0], np.float32), ValueError, "not finite"),
    ("robot_0", np.array([0.0, np.inf]), ValueError, "not finite"),
    ("robot_3", np.zeros(3, np.float32), ValueError, "shape"),
    ("robot_1", np.zeros((1, 2), np.float32), ValueError, "shape"),
    ("robot_1", np.zeros(2, bool), TypeError, "dtype bool"),
    ("robot_2", np.array(["a", "b"]), TypeError, "dtype"),
    ("robot_0", None, ValueError, "None"),
    ("robot_3", [[0.0, 1.0], [0.0]], ValueError, "robot_3"),
    ("robot_1", 0.5, ValueError, "shape"),
    ("group_1", np.array([0.0, -np.inf], np.float32), ValueError, "not finite"),
    ("group_0", np.zeros(5, np.float32), ValueError, "shape"),
]


@pytest.mark.parametrize(("agent", "value", "error", "message"), BAD_ACTIONS)
def test_bad_action_names_the_agent_and_changes_nothing(agent, value, error, message) -> None:
    e = parallel_env("headon", "both", n_robots=4)
    e.reset(seed=0)
    good = {a: np.full(2, 0.5, np.float32) for a in e.agents}
    e.step(good)
    before = _snapshot(e)
    bad = dict(good)
    bad[agent] = value
    with pytest.raises(error, match=message) as info:
        e.step(bad)
    assert agent in str(info.value)
    _assert_same(before, _snapshot(e))
    # a valid step afterwards works, and matches a fresh env that never saw the bad call
    ref = parallel_env("headon", "both", n_robots=4)
    ref.reset(seed=0)
    ref.step(good)
    o1 = e.step(good)[0]
    o2 = ref.step(good)[0]
    for a in o1:
        np.testing.assert_array_equal(o1[a], o2[a])


@pytest.mark.parametrize(("robot", "group", "error", "message"), [
    (np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]]), np.zeros((2, 2)),
     ValueError, "robot_actions has a non-finite value at row 1"),
    (np.zeros((4, 2)), np.array([[0.0, np.inf], [0.0, 0.0]]), ValueError,
     "group_actions has a non-finite value at row 0"),
    (np.zeros((4, 3)), np.zeros((2, 2)), ValueError, "robot_actions must have shape"),
    (np.zeros((4, 2), dtype=bool), np.zeros((2, 2)), TypeError, "robot_actions"),
    (np.zeros((4, 2)), [["a", "b"], ["c", "d"]], TypeError, "group_actions"),
])
def test_step_arrays_keeps_validating_and_changes_nothing(robot, group, error, message) -> None:
    """The array path checks its input as the dict path does, naming the argument."""
    e = parallel_env("headon", "both", n_robots=4)
    e.reset(seed=0)
    e.step_arrays(np.full((4, 2), 0.5), np.full((2, 2), 0.5))
    before = _snapshot(e)
    with pytest.raises(error, match=message):
        e.step_arrays(robot, group)
    _assert_same(before, _snapshot(e))


def test_step_arrays_rejects_a_non_finite_shape_action_before_changing_the_ellipses() -> None:
    """With shape control the last three columns reshape the ellipses: a NaN there is an
    error too (it used to reach the ellipses, since only the first two were checked)."""
    e = parallel_env("headon", "groups", n_robots=6, shape_control=True)
    e.reset(seed=0)
    before = _snapshot(e)
    bad = np.zeros((2, 5))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="group_actions has a non-finite value at row 1"):
        e.step_arrays(None, bad)
    _assert_same(before, _snapshot(e))


@pytest.mark.parametrize("control", CONTROLS)
def test_step_arrays_clips_and_converts_like_the_dict_step(control: str) -> None:
    """Out-of-range actions are clipped to [-1, 1] on both paths (and lists and ints are
    taken on the array path as well): the same actions give the same step."""
    rng = np.random.default_rng(3)
    a = parallel_env("crossing", control, n_robots=8, n_groups=4)
    b = parallel_env("crossing", control, n_robots=8, n_groups=4)
    a.reset(seed=5)
    b.reset(seed=5)
    for _ in range(6):
        robot = rng.uniform(-3.0, 3.0, (8, 2)) if a._robots_act else None
        group = rng.uniform(-3.0, 3.0, (4, 2)) if a._groups_act else None
        acts = {}
        if robot is not None:
            acts.update(zip(a.robot_agents, robot.astype(np.float32), strict=True))
        if group is not None:
            acts.update(zip(a.group_agents, group.astype(np.float32), strict=True))
        obs, rewards, *_ = a.step(acts)
        out = b.step_arrays(None if robot is None else robot.astype(np.float32).tolist(),
                            None if group is None else group.astype(np.float32))
        if robot is not None:
            np.testing.assert_array_equal(np.stack([obs[n] for n in a.robot_agents]),
                                          out.robot_obs)
            assert [rewards[n] for n in a.robot_agents] == out.robot_rewards.tolist()
        if group is not None:
            np.testing.assert_array_equal(np.stack([obs[n] for n in a.group_agents]),
                                          out.group_obs)
    np.testing.assert_array_equal(a.sim.positions, b.sim.positions)
    # integers are real numbers too
    b.step_arrays(np.zeros((8, 2), dtype=int) if b._robots_act else None,
                  np.ones((4, 2), dtype=int) if b._groups_act else None)


@pytest.mark.parametrize(("change", "message"), [
    ({"robot_9": np.zeros(2, np.float32)}, "robot_9"),
    ({"group_2": np.zeros(2, np.float32)}, "group_2"),
    ({"player_0": np.zeros(2, np.float32)}, "player_0"),
    ({0: np.zeros(2, np.float32)}, "0"),
])
def test_unknown_agent_names(change: dict, message: str) -> None:
    e = parallel_env("headon", "both", n_robots=4)
    e.reset(seed=0)
    before = _snapshot(e)
    acts = {a: np.zeros(2, np.float32) for a in e.agents}
    acts.update(change)
    with pytest.raises(ValueError, match=f"unknown agent.*{message}"):
        e.step(acts)
    _assert_same(before, _snapshot(e))
    e.step({a: np.zeros(2, np.float32) for a in e.agents})


def test_missing_agents() -> None:
    e = parallel_env("headon", "both", n_robots=4)
    e.reset(seed=0)
    before = _snapshot(e)
    acts = {a: np.zeros(2, np.float32) for a in e.agents if a not in ("robot_2", "group_1")}
    with pytest.raises(ValueError, match="missing.*'robot_2', 'group_1'"):
        e.step(acts)
    with pytest.raises(TypeError, match="dict"):
        e.step([np.zeros(2)] * 6)
    _assert_same(before, _snapshot(e))
    e.step({a: np.zeros(2, np.float32) for a in e.agents})
    # a robots-only env does not take group actions
    r = parallel_env("headon", "robots", n_robots=4)
    r.reset(seed=0)
    acts = {a: np.zeros(2, np.float32) for a in r.agents}
    acts["group_0"] = np.zeros(2, np.float32)
    with pytest.raises(ValueError, match="unknown agent.*group_0"):
        r.step(acts)


def test_aec_checks_each_action_at_once() -> None:
    aec = env("headon", "robots", n_robots=4)
    aec.reset(seed=0)
    aec.step(np.zeros(2, np.float32))  # robot_0
    before = _snapshot(aec.unwrapped)
    assert aec.agent_selection == "robot_1"
    with pytest.raises(ValueError, match="robot_1.*not finite"):
        aec.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(TypeError, match="robot_1"):
        aec.step(np.zeros(2, bool))
    assert aec.agent_selection == "robot_1"
    _assert_same(before, _snapshot(aec.unwrapped))
    for _ in range(3):
        aec.step(np.array([3.0, 0.0], np.float32))  # out of range: clipped, allowed
    assert aec.unwrapped.sim.t == 1


def test_undefined_episode_metrics_are_none_and_compare_equal() -> None:
    """A censored episode's undefined metrics are None in infos (NaN in the sim's
    summary), so that two identically seeded runs give equal infos."""
    import math

    def run() -> tuple[dict, SwarmEnv]:
        e = parallel_env("headon", n_robots=6, max_cycles=3)
        e.reset(seed=4)
        while e.agents:
            _, _, _, _, infos = e.step({a: np.zeros(2, np.float32) for a in e.agents})
        return infos, e

    first, e = run()
    second, _ = run()
    ep = first["robot_0"]["episode_metrics"]
    assert ep["throughput"] is None and ep["mean_arrival_time"] is None
    assert math.isnan(e.sim.summary()["throughput"])
    assert not any(isinstance(v, float) and math.isnan(v) for v in ep.values())
    assert first == second


def test_step_leaves_the_garbage_collector_as_it_found_it() -> None:
    """step pauses Python's cyclic collector while it builds the per-agent dicts (a
    collection there walks the whole process); it resumes it afterwards, and never
    starts one the caller had stopped. A cycle through the dicts is still collected."""
    import gc
    import weakref

    class Holder:
        pass

    e = parallel_env("headon", n_robots=6, max_cycles=5)
    e.reset(seed=0)
    acts = {a: np.zeros(2, np.float32) for a in e.agents}
    assert gc.isenabled()
    e.step(acts)
    assert gc.isenabled()
    gc.disable()
    try:
        e.step(acts)
        assert not gc.isenabled()
    finally:
        gc.enable()
    _, _, _, _, infos = e.step(acts)
    holder = Holder()
    holder.infos = infos
    infos["robot_0"]["holder"] = holder
    ref = weakref.ref(holder)
    del infos, holder
    gc.collect()
    assert ref() is None


def test_step_before_reset_and_after_the_end() -> None:
    e = parallel_env("headon", n_robots=4, max_cycles=2)
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})
    e.reset(seed=0)
    acts = {a: np.zeros(2, np.float32) for a in e.agents}
    e.step(acts)
    _, _, term, trunc, infos = e.step(acts)
    assert e.agents == [] and all(trunc.values()) and not any(term.values())
    assert infos["robot_0"]["episode_metrics"]["steps"] == 2
    assert infos["robot_0"]["episode_metrics"] is infos["robot_3"]["episode_metrics"]
    with pytest.raises(RuntimeError, match="ended"):
        e.step(acts)
    e.reset(seed=0)
    assert len(e.agents) == 4


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"control": "everyone"}, "control"),
    ({"scenario": "nowhere"}, "nowhere"),
    ({"scenario": 3}, "scenario"),
    ({"n_robots": 0}, "n_robots"),
    ({"n_groups": 3}, "n_groups"),
    ({"warp_drive": 1}, "warp_drive"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"reward_weights": {"speed": 1.0}}, "speed"),
    ({"reward_weights": {"progress": float("nan")}}, "progress"),
    ({"shape_control": True}, "shape_control"),
    ({"robot_controller": "magic"}, "robot_controller"),
    ({"n_neighbors": -2}, "n_neighbors"),
])
def test_invalid_arguments(kwargs: dict, message: str) -> None:
    args = {"scenario": "headon", "control": "robots", "n_robots": 4, **kwargs}
    with pytest.raises(ValueError, match=message):
        parallel_env(**args)


# ---------------------------------------------------------------------------- rewards
def test_reward_terms_and_weights() -> None:
    weights = {"progress": 2.0, "stall": -1.0, "robot_mean": 0.5}
    e = parallel_env("headon", "both", n_robots=6, reward_weights=weights)
    w = e.reward_weights
    assert w == {**rw.DEFAULT_WEIGHTS, **weights}
    e.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pos0 = e.sim.positions.copy()
        centres0 = e.sim.ellipses[:, :2].copy()
        _, rewards, _, _, infos = e.step(_random_actions(e, rng))
        goals = e.sim.robot_goals
        progress = (np.linalg.norm(goals - pos0, axis=1)
                    - np.linalg.norm(goals - e.sim.positions, axis=1))
        robot_r = []
        for i in range(6):
            terms = infos[f"robot_{i}"]["reward_terms"]
            assert tuple(terms) == rw.ROBOT_TERMS
            assert terms["progress"] == pytest.approx(progress[i])
            expect = sum(w[k] * v for k, v in terms.items())
            assert rewards[f"robot_{i}"] == pytest.approx(expect)
            robot_r.append(expect)
        gprog = (np.linalg.norm(e.sim.group_goals - centres0, axis=1)
                 - np.linalg.norm(e.sim.group_goals - e.sim.ellipses[:, :2], axis=1))
        for j in range(2):
            terms = infos[f"group_{j}"]["reward_terms"]
            assert tuple(terms) == rw.GROUP_TERMS
            assert terms["group_progress"] == pytest.approx(gprog[j])
            assert terms["robot_mean"] == pytest.approx(np.mean(robot_r[3 * j:3 * j + 3]))
            assert rewards[f"group_{j}"] == pytest.approx(
                sum(w[k] * v for k, v in terms.items()))


def test_reward_terms_add_up_to_the_metrics() -> None:
    """Per-robot contact and stall terms agree with the step metrics; the overlap terms
    with the sim's overlap area; arrival fires once per robot."""
    e = parallel_env("headon", "both", n_robots=20, distance=8.0, max_cycles=400)
    e.reset(seed=1)
    left = [f"robot_{i}" for i in range(10)]
    arrivals = np.zeros(20)
    contacts = 0
    overlap_seen = False
    while e.agents:
        # drive the groups and their robots into each other
        acts = {a: np.array([1.0 if a in ("group_0", *left) else -1.0, 0.0], np.float32)
                for a in e.agents}
        _, _, _, _, infos = e.step(acts)
        m = infos["robot_0"]["metrics"]
        terms = np.array([list(infos[f"robot_{i}"]["reward_terms"].values())
                          for i in range(20)])
        assert terms[:, 1].sum() == 2 * m["contacts_begun"]
        assert terms[:, 2].mean() == pytest.approx(m["stall_fraction"])
        assert terms[:, 3].sum() == m["arrivals"]
        contacts += m["contacts_begun"]
        arrivals += terms[:, 3]
        overlap = sum(infos[f"group_{j}"]["reward_terms"]["overlap"] for j in range(2))
        assert overlap == pytest.approx(2 * m["overlap_area"] * e.sim.dt, rel=1e-9)
        overlap_seen |= overlap > 0
    assert overlap_seen and contacts > 0
    assert arrivals.max() <= 1


def test_termination_when_every_group_is_at_its_goal() -> None:
    base = make_scenario("headon", n_robots=4)
    sc = dataclasses.replace(base, goals=base.starts.copy())  # already there
    e = parallel_env(sc, "groups")
    e.reset(seed=0)
    _, rewards, term, trunc, infos = e.step({a: np.zeros(2, np.float32) for a in e.agents})
    assert all(term.values()) and not any(trunc.values())
    assert e.agents == []
    assert infos["group_0"]["episode_metrics"]["success_rate"] == 1.0
    assert set(rewards) == {"group_0", "group_1"}


# ---------------------------------------------------------------------- shape control
def test_shape_control_is_rate_limited_and_bounded() -> None:
    e = parallel_env("headon", "groups", n_robots=10, shape_control=True)
    assert e.action_space("group_0").shape == (5,)
    e.reset(seed=0)
    start = e.sim.ellipses.copy()
    act = {"group_0": np.array([0, 0, 1, 1, -1], np.float32),
           "group_1": np.array([0, 0, -1, 0, 0], np.float32)}
    e.step(act)
    dt = e.sim.dt
    lim = SHAPE_LIMITS
    assert e.sim.ellipses[0, 2] - start[0, 2] == pytest.approx(lim["rotation_rate"] * dt)
    assert e.sim.ellipses[1, 2] - start[1, 2] == pytest.approx(-lim["rotation_rate"] * dt)
    assert e.sim.ellipses[0, 3] / start[0, 3] == pytest.approx(np.exp(lim["strain_rate"] * dt))
    for _ in range(200):
        e.step(act)
    s, t = e.sim.ellipses[0, 3:5]
    assert s <= lim["max_factor"] * start[0, 3] + 1e-9
    assert t >= lim["min_factor"] * start[0, 4] - 1e-9
    assert s * t >= lim["min_area_factor"] * start[0, 3] * start[0, 4] * (1 - 1e-9)
    obs = e.group_observations()[0]
    np.testing.assert_allclose(e.group_layout.get(obs, "shape")[2:], [s, t], rtol=1e-6)


def test_infos_and_observations_are_fresh_each_step() -> None:
    e = parallel_env("headon", "both", n_robots=6)
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    obs, _, _, _, infos = e.step(_random_actions(e, rng))
    kept = {a: o.copy() for a, o in obs.items()}
    terms = {a: dict(i["reward_terms"]) for a, i in infos.items()}
    e.step(_random_actions(e, rng))
    for a in obs:
        np.testing.assert_array_equal(obs[a], kept[a])
        assert infos[a]["reward_terms"] == terms[a]
    names = {"robot": rw.ROBOT_TERMS, "group": rw.GROUP_TERMS}
    for a, info in infos.items():
        assert tuple(info["reward_terms"]) == names[a.split("_")[0]]
        assert set(info) == {"reward_terms", "metrics"}


@pytest.mark.parametrize(("value", "error"), [
    (np.zeros((1, 2), np.float32), ValueError),   # every agent: stacks to (N, 1, 2)
    (np.zeros(3, np.float32), ValueError),        # every agent: stacks to (N, 3)
    (np.zeros(2, np.float64), None),              # another float dtype: accepted
])
def test_uniform_bad_shapes_are_caught_by_the_stacked_check(value, error) -> None:
    e = parallel_env("headon", "robots", n_robots=4)
    e.reset(seed=0)
    before = _snapshot(e)
    acts = dict.fromkeys(e.agents, value)
    if error is None:
        e.step(acts)
        return
    with pytest.raises(error, match="robot_0"):
        e.step(acts)
    _assert_same(before, _snapshot(e))
