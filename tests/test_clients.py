"""What the RL libraries that drive PettingZoo envs need from them: copies (SuperSuit's
vector route cloudpickles the env, others deep-copy it) that step exactly like the
original, the declared space dicts, reset infos with the step infos' keys, and an import
that works on every PettingZoo release pyproject admits."""

from __future__ import annotations

import copy
import importlib
import pickle
import re
import sys
from pathlib import Path

import numpy as np
import pettingzoo
import pytest

from swarm_envs.env import env as aec_env
from swarm_envs.env import parallel_env

cloudpickle = pytest.importorskip("cloudpickle")

COPIES = {
    "pickle": lambda e: pickle.loads(pickle.dumps(e)),
    "cloudpickle": lambda e: pickle.loads(cloudpickle.dumps(e)),
    "deepcopy": copy.deepcopy,
}
# robots driven at random crowd into each other: the copies must carry pymunk's contact
# state (cached impulses) as well as the bodies
KWARGS = {"n_robots": 24, "max_cycles": 400}


def _actions(env, n: int, seed: int) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [{a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
             for a in env.possible_agents} for _ in range(n)]


def _state(env) -> tuple[np.ndarray, ...]:
    sim = env.unwrapped.sim
    return (sim.positions, sim.velocities, sim.headings, sim.ellipses, sim.group_velocities)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("contact", ["slide", "stall"])
def test_parallel_copies_step_exactly_like_the_original(how: str, contact: str) -> None:
    env = parallel_env("headon", "both", contact=contact, **KWARGS)
    fresh = COPIES[how](env)  # before any reset
    actions = _actions(env, 160, seed=1)
    env.reset(seed=3)
    fresh.reset(seed=3)
    for a in actions[:80]:
        env.step(a)
        fresh.step(a)
    assert all(np.array_equal(x, y) for x, y in zip(_state(env), _state(fresh), strict=True))
    middle = COPIES[how](env)  # in the middle of an episode, robots in contact
    assert env.sim.summary()["collisions"] > 0
    for a in actions[80:]:
        out = env.step(a)
        out_copy = middle.step(a)
        for d, d_copy in zip(out[:4], out_copy[:4], strict=True):
            assert d.keys() == d_copy.keys()
            for k in d:
                assert np.array_equal(d[k], d_copy[k]), k
        assert out[4] == out_copy[4]
    assert all(np.array_equal(x, y) for x, y in zip(_state(env), _state(middle), strict=True))
    assert env.sim.summary() == middle.sim.summary()


def _aec_run(e, actions: list[dict[str, np.ndarray]]) -> list[float]:
    rewards = []
    for a in actions:
        for _ in e.possible_agents:
            agent = e.agent_selection
            e.step(a[agent])
            rewards.append(e.rewards[agent])
    return rewards


@pytest.mark.parametrize("how", sorted(COPIES))
def test_aec_copies_step_exactly_like_the_original(how: str) -> None:
    e = aec_env("headon", "robots", **KWARGS)
    fresh = COPIES[how](e)
    actions = _actions(e, 60, seed=2)
    e.reset(seed=5)
    fresh.reset(seed=5)
    assert _aec_run(e, actions[:30]) == _aec_run(fresh, actions[:30])
    middle = COPIES[how](e)
    assert _aec_run(e, actions[30:]) == _aec_run(middle, actions[30:])
    assert all(np.array_equal(x, y) for x, y in zip(_state(e), _state(middle), strict=True))


def test_a_copy_of_a_rendering_env_draws_on_its_own() -> None:
    pytest.importorskip("pygame")
    env = parallel_env("headon", "robots", n_robots=6, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    twin = copy.deepcopy(env)
    assert twin._renderer is None  # noqa: SLF001
    assert np.array_equal(twin.render(), frame)
    assert env._renderer is not None  # noqa: SLF001  (the original keeps its own)


@pytest.mark.parametrize("control", ["robots", "groups", "both"])
def test_space_dicts_cover_the_possible_agents(control: str) -> None:
    env = parallel_env("crossing", control, n_robots=8, n_groups=4)
    for spaces_, one in ((env.observation_spaces, env.observation_space),
                         (env.action_spaces, env.action_space)):
        assert list(spaces_) == env.possible_agents
        for agent in env.possible_agents:
            assert spaces_[agent] is one(agent)
    first, second = env.possible_agents[:2]
    # each agent's space samples on its own generator
    assert env.action_spaces[first] is not env.action_spaces[second]
    env.action_spaces[first].seed(0)
    env.action_spaces[second].seed(0)
    assert np.array_equal(env.action_spaces[first].sample(), env.action_spaces[second].sample())
    assert env.observation_spaces[first] == env.observation_space(first)


@pytest.mark.parametrize("control", ["robots", "groups", "both"])
def test_reset_infos_have_the_step_infos_keys(control: str) -> None:
    env = parallel_env("headon", control, n_robots=12)
    _, reset_infos = env.reset(seed=0)
    _, _, _, _, step_infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert reset_infos.keys() == step_infos.keys() == set(env.possible_agents)
    for agent in env.possible_agents:
        assert reset_infos[agent].keys() == step_infos[agent].keys()
        assert reset_infos[agent]["reward_terms"].keys() == step_infos[agent]["reward_terms"].keys()
        assert reset_infos[agent]["metrics"].keys() == step_infos[agent]["metrics"].keys()
        assert set(reset_infos[agent]["reward_terms"].values()) == {0.0}


def test_reset_metrics_describe_the_start_state() -> None:
    env = parallel_env("headon", "groups", n_robots=12)
    _, infos = env.reset(seed=4)
    m = infos["group_0"]["metrics"]
    sim = env.sim
    # every robot starts inside its group's ellipse, at rest, away from its goal
    assert m["cohesion"] == 1.0
    assert m["at_goal_fraction"] == 0.0 and m["passed_fraction"] == 0.0
    assert m["stall_fraction"] == 1.0
    assert m["contacts"] == 0.0 and m["contacts_begun"] == 0.0 and m["arrivals"] == 0.0
    assert m["min_clearance"] == pytest.approx(sim.world.min_clearance(), abs=1e-12)
    assert m["overlap_area"] == 0.0


def _pettingzoo_lower_bound() -> tuple[int, ...]:
    text = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    spec = re.search(r'"pettingzoo([^"]*)"', text)
    assert spec, "pyproject.toml lists no pettingzoo requirement"
    low = re.search(r">=\s*([0-9.]+)", spec.group(1))
    assert low, f"the pettingzoo requirement {spec.group(0)} has no lower bound"
    return tuple(int(p) for p in low.group(1).split("."))


def test_the_pettingzoo_lower_bound_matches_the_api_used(monkeypatch) -> None:
    # PettingZoo has a registry (register, parallel_registry, aec_registry) from 1.27 on.
    # Below that bound the package must import and build envs without one.
    if _pettingzoo_lower_bound() >= (1, 27):
        return
    for name in ("register", "parallel_registry", "aec_registry", "make"):
        monkeypatch.delattr(pettingzoo, name, raising=False)
    modules = [m for m in sys.modules if m == "swarm_envs" or m.startswith("swarm_envs.")]
    saved = {m: sys.modules.pop(m) for m in modules}
    try:
        fresh = importlib.import_module("swarm_envs")
        assert fresh.register_environments() == []
        env = fresh.parallel_env("headon", "groups", n_robots=6)
        env.reset(seed=0)
        env.step({a: env.action_space(a).sample() for a in env.agents})
    finally:
        for m in [m for m in sys.modules if m == "swarm_envs" or m.startswith("swarm_envs.")]:
            del sys.modules[m]
        sys.modules.update(saved)
