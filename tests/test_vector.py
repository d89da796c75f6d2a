"""The stable-baselines3 VecEnv face (swarm_envs.vector): spaces, slot layout, rewards
against the PettingZoo env, auto-reset, seeding, determinism, bad input, SB3's checks."""

from __future__ import annotations

import os
import subprocess
import sys

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.utils import check_for_correct_spaces  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    VecCheckNan,
    VecMonitor,
    VecNormalize,
)
from stable_baselines3.common.vec_env.base_vec_env import VecEnv  # noqa: E402

from swarm_envs.env import parallel_env  # noqa: E402
from swarm_envs.vector import SwarmVecEnv, episode_seed  # noqa: E402

#: Small worlds: (control, env kwargs).
SMALL = {
    "groups": {"n_robots": 6},
    "robots": {"n_robots": 5},
}


def _venv(control: str, n_worlds: int = 2, seed: int | None = 7, **kwargs) -> SwarmVecEnv:
    return SwarmVecEnv("headon", control, n_worlds=n_worlds, seed=seed,
                       **{**SMALL[control], **kwargs})


def _pz(control: str, **kwargs):
    return parallel_env("headon", control, **{**SMALL[control], **kwargs})


def _random_actions(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.2, 1.2, (n, 2)).astype(np.float32)


@pytest.mark.parametrize("control", ["groups", "robots"])
def test_spaces_shapes_and_dtypes(control):
    venv = _venv(control)
    pz = _pz(control)
    agent = pz.possible_agents[0]
    assert isinstance(venv, VecEnv)
    assert venv.agents_per_world == len(pz.possible_agents)
    assert venv.num_envs == 2 * len(pz.possible_agents)
    assert venv.observation_space == pz.observation_space(agent)
    assert venv.action_space == pz.action_space(agent)
    assert venv.action_space.shape == (2,)
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
    assert obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    obs, rewards, dones, infos = venv.step(_random_actions(np.random.default_rng(0),
                                                           venv.num_envs))
    assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
    assert obs.dtype == np.float32
    assert rewards.shape == (venv.num_envs,) and rewards.dtype == np.float32
    assert dones.shape == (venv.num_envs,) and dones.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == venv.num_envs
    assert all(isinstance(i, dict) for i in infos)
    venv.close()


@pytest.mark.parametrize("control", ["groups", "robots"])
def test_slot_layout(control):
    """Slot w * A + k is agent k of world w, and world w is seeded with seed + w."""
    venv = _venv(control, n_worlds=3, seed=11)
    obs = venv.reset()
    A = venv.agents_per_world
    assert venv.episode_seeds == [11, 12, 13]
    for w in range(3):
        ref, _ = _pz(control).reset(seed=11 + w)
        for k, agent in enumerate(venv.agent_names):
            assert venv.slot(w, k) == w * A + k and venv.world_of(w * A + k) == w
            np.testing.assert_array_equal(obs[w * A + k], ref[agent])


@pytest.mark.parametrize("control", ["groups", "robots"])
def test_rewards_and_auto_reset_match_pettingzoo(control):
    """Rewards, observations, episode ends and the auto-reset of every world equal those
    of a PettingZoo env replaying the same seeds and actions (two episodes per world)."""
    max_cycles = 6
    venv = _venv(control, n_worlds=2, seed=3, max_cycles=max_cycles)
    A = venv.agents_per_world
    refs = [_pz(control, max_cycles=max_cycles) for _ in range(2)]
    ref_obs = [refs[w].reset(seed=3 + w)[0] for w in range(2)]
    obs = venv.reset()
    for w in range(2):
        np.testing.assert_array_equal(obs[w * A:(w + 1) * A],
                                      np.stack([ref_obs[w][a] for a in venv.agent_names]))
    rng = np.random.default_rng(1)
    for t in range(2 * max_cycles):
        actions = _random_actions(rng, venv.num_envs)
        obs, rewards, dones, infos = venv.step(actions)
        for w, ref in enumerate(refs):
            sl = slice(w * A, (w + 1) * A)
            o, r, term, trunc, _ = ref.step(dict(zip(venv.agent_names, actions[sl],
                                                     strict=True)))
            np.testing.assert_array_equal(
                rewards[sl], np.array([r[a] for a in venv.agent_names], np.float32))
            ended = (t + 1) % max_cycles == 0
            assert dones[sl].tolist() == [ended] * A
            if not ended:
                assert not any(infos[i] for i in range(w * A, (w + 1) * A))
                np.testing.assert_array_equal(obs[sl], np.stack([o[a] for a in ref.agents]))
                continue
            episode = (t + 1) // max_cycles
            for k, agent in enumerate(venv.agent_names):
                info = infos[w * A + k]
                np.testing.assert_array_equal(info["terminal_observation"], o[agent])
                assert info["TimeLimit.truncated"] is True
                assert info["episode_seed"] == episode_seed(3 + w, episode - 1)
                assert info["episode_metrics"]["steps"] == max_cycles
            assert all(trunc.values()) and not any(term.values())
            new_obs, _ = ref.reset(seed=episode_seed(3 + w, episode))
            np.testing.assert_array_equal(obs[sl],
                                          np.stack([new_obs[a] for a in venv.agent_names]))
            assert venv.episode_seeds[w] == episode_seed(3 + w, episode)


def test_termination_is_not_truncation():
    """A world whose robots all reach their goals ends with TimeLimit.truncated False."""
    kwargs = {"n_robots": 2, "distance": 4.0, "max_cycles": 300}
    venv = SwarmVecEnv("headon", "groups", n_worlds=1, seed=0, **kwargs)
    venv.reset()
    env = venv.batch
    for _ in range(300):
        u = env.sim.scripted_group_actions()
        _, _, dones, infos = venv.step(np.clip(u / env.group_action_scale, -1, 1))
        if dones.any():
            break
    assert dones.all()
    assert env.sim.summary(0)["steps"] == 0  # already reset
    for info in infos:
        assert info["TimeLimit.truncated"] is False
        assert info["episode_metrics"]["success_rate"] == 1.0
        assert info["episode_metrics"]["steps"] < 300


@pytest.mark.parametrize("control", ["groups", "robots"])
def test_determinism_across_auto_reset(control):
    def rollout(seed):
        venv = _venv(control, n_worlds=2, seed=seed, max_cycles=5)
        out = [venv.reset()]
        rng = np.random.default_rng(5)
        for _ in range(12):
            obs, rewards, dones, infos = venv.step(_random_actions(rng, venv.num_envs))
            out += [obs, rewards, dones]
            out += [i["terminal_observation"] for i in infos if "terminal_observation" in i]
        return out

    a, b, c = rollout(4), rollout(4), rollout(5)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_seed_and_reset_chain():
    venv = _venv("groups", n_worlds=2, seed=None)
    seeds = venv.seed(20)
    A = venv.agents_per_world
    assert seeds == [20] * A + [21] * A
    venv.reset()
    assert venv.episode_seeds == [20, 21]
    venv.reset()  # no new seed: the chain continues
    assert venv.episode_seeds == [episode_seed(20, 1), episode_seed(21, 1)]
    # SB3's _seeds mechanism: a pending per-slot seed list is read per world
    venv._seeds = [30] * A + [None] * A
    venv.reset()
    assert venv.episode_seeds == [30, episode_seed(21, 2)]
    assert venv._seeds == [None] * venv.num_envs
    assert venv.reset_infos[0] == {"episode_seed": 30}
    # unseeded worlds get a recorded seed from fresh entropy
    fresh = _venv("groups", n_worlds=2, seed=None)
    fresh.reset()
    assert all(isinstance(s, int) and s >= 0 for s in fresh.episode_seeds)
    assert episode_seed(5, 0) == 5 and episode_seed(5, 1) != episode_seed(5, 2)
    assert 0 <= episode_seed(5, 1) < 2**63


def test_bad_actions_raise_clearly():
    venv = _venv("groups", n_worlds=2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((venv.num_envs, 2)))
    venv.reset()
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        venv.step(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        venv.step(np.zeros(8))
    bad = np.zeros((4, 2))
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"slot 3 \(world 1, group_1\) is not finite"):
        venv.step(bad)
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="not finite"):
        venv.step(bad)
    with pytest.raises(TypeError, match="numeric"):
        venv.step(np.array([["a", "b"]] * 4))
    # nothing changed: the worlds are still at step 0
    assert (venv.batch.sim.t == 0).all()
    # out-of-range finite actions are clipped, as in the PettingZoo env
    venv.step(np.full((4, 2), 5.0))
    with pytest.raises(ValueError, match="control"):
        SwarmVecEnv("headon", "both", n_robots=4)
    with pytest.raises(ValueError, match="n_worlds"):
        SwarmVecEnv("headon", "groups", n_worlds=0, n_robots=4)
    with pytest.raises(ValueError, match="seed"):
        SwarmVecEnv("headon", "groups", seed=-1, n_robots=4)


def test_attributes_methods_and_wrappers():
    venv = _venv("groups", n_worlds=2)
    n = venv.num_envs
    assert venv.get_attr("n_robots") == [6] * n
    assert venv.get_attr("control", indices=2) == ["groups"]
    assert venv.has_attr("max_cycles") and not venv.has_attr("no_such_attribute")
    # the worlds are one simulation: an attribute is set for all of them, validated
    with pytest.raises(ValueError, match="every slot"):
        venv.set_attr("max_cycles", 7, indices=[2, 3])
    with pytest.raises(ValueError, match="max_cycles must be an integer >= 1"):
        venv.set_attr("max_cycles", -5)
    with pytest.raises(AttributeError, match="no attribute 'marker'"):
        venv.set_attr("marker", "x")
    assert venv.get_attr("max_cycles") == [venv.batch.max_cycles] * n
    venv.set_attr("max_cycles", 7)
    assert venv.get_attr("max_cycles") == [7] * n
    assert venv.env_method("__repr__", indices=[0, 1, 2]) == [repr(venv.batch)] * 3
    assert venv.env_is_wrapped(VecMonitor) == [False] * n
    with pytest.raises(IndexError):
        venv.get_attr("n_robots", indices=[n])
    # SB3's own checks: NaN/inf watchdog, normalisation and monitor wrappers
    wrapped = VecNormalize(VecMonitor(VecCheckNan(venv, raise_exception=True)))
    check_for_correct_spaces(wrapped, venv.observation_space, venv.action_space)
    wrapped.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, rewards, dones, infos = wrapped.step(_random_actions(rng, n))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    wrapped.close()


def test_render_world_zero():
    pytest.importorskip("pygame")
    venv = _venv("groups", n_worlds=2, render_mode="rgb_array")
    venv.reset()
    frame = venv.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    lone = parallel_env("headon", "groups", n_robots=6, render_mode="rgb_array")
    lone.reset(seed=venv.episode_seeds[0])
    np.testing.assert_array_equal(frame, lone.render())
    assert len(venv.get_images()) == venv.num_envs
    venv.close()
    quiet = _venv("groups", n_worlds=1)
    quiet.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None


def test_core_import_does_not_load_torch():
    code = ("import sys, swarm_envs, swarm_envs.env; "
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
