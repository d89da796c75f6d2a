"""The recipes of docs/integrations.md: each example under examples/integrations trains for a
few steps in the library it names (skipped when that library is not installed; the RLlib
one, minutes long, also needs SWARM_ENVS_INTEGRATIONS=1), plus the package's own adapters:
``FlatInfoWrapper``'s fixed numeric infos and ``render(mode)`` as RLlib calls it."""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import swarm_envs
from swarm_envs.integrations import FlatInfoWrapper, flat_parallel_env
from swarm_envs.rewards import GROUP_TERMS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "integrations"


def _example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"integration_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses and pickling look modules up by name
    spec.loader.exec_module(module)
    return module


def _random_actions(env, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
            for a in env.agents}


# ------------------------------------------------------------------ FlatInfoWrapper
def test_flat_infos_have_the_reset_keys_and_numbers_at_every_step() -> None:
    env = flat_parallel_env("headon", "both", n_robots=6, max_cycles=12)
    _, infos = env.reset(seed=1)
    keys = {a: set(i) for a, i in infos.items()}
    assert set(keys) == set(env.possible_agents)
    assert "reward_terms/progress" in keys["robot_0"]
    assert "reward_terms/group_progress" in keys["group_0"]
    assert "episode_metrics/paper_time_per_group/1" in keys["group_0"]
    rng = np.random.default_rng(0)
    while env.agents:
        _, _, _, _, infos = env.step(_random_actions(env, rng))
        for agent, info in infos.items():
            assert set(info) == keys[agent]
            assert all(type(v) is float for v in info.values())
    assert not any(math.isnan(infos["robot_0"][k]) for k in
                   ("episode_metrics/steps", "episode_metrics/collisions"))


def test_flat_infos_carry_the_nested_values() -> None:
    plain = swarm_envs.parallel_env("headon", "groups", n_robots=6, max_cycles=8)
    flat = flat_parallel_env("headon", "groups", n_robots=6, max_cycles=8)
    _, nested = plain.reset(seed=4)
    _, flat_infos = flat.reset(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(8):
        actions = _random_actions(plain, rng)
        nested_out, flat_out = plain.step(actions), flat.step(actions)
        for a, info in nested_out[4].items():
            got = flat_out[4][a]
            for group in ("reward_terms", "metrics"):
                assert {k: got[f"{group}/{k}"] for k in info[group]} == info[group]
            episode = info.get("episode_metrics")
            for k, v in (episode or {}).items():
                if isinstance(v, list):
                    assert [got[f"episode_metrics/{k}/{i}"] for i in range(len(v))] == v
                elif v is None:
                    assert math.isnan(got[f"episode_metrics/{k}"])
                else:
                    assert got[f"episode_metrics/{k}"] == float(v)
            if episode is None:
                assert all(math.isnan(v) for k, v in got.items()
                           if k.startswith("episode_metrics/"))
        for d, d_flat in zip(nested_out[:4], flat_out[:4], strict=True):
            assert d.keys() == d_flat.keys()
            assert all(np.array_equal(d[k], d_flat[k]) for k in d)
    assert flat.observation_spaces == plain.observation_spaces
    assert np.array_equal(flat.state(), plain.state())


def test_flat_info_wrapper_names_a_foreign_env() -> None:
    class Other:
        unwrapped = object()

    with pytest.raises(TypeError, match="SwarmEnv"):
        FlatInfoWrapper(Other())


def test_flat_info_wrapper_passes_pettingzoos_parallel_api_test() -> None:
    from pettingzoo.test import parallel_api_test

    parallel_api_test(flat_parallel_env("headon", "both", n_robots=6, max_cycles=20),
                      num_cycles=30)


# ------------------------------------------------------------------ render(mode)
def test_render_takes_the_envs_own_mode_positionally() -> None:
    pytest.importorskip("pygame")
    env = swarm_envs.parallel_env("headon", "groups", n_robots=6, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert np.array_equal(env.render("rgb_array"), frame)
    assert np.array_equal(env.render(None), frame)
    with pytest.raises(ValueError, match="'human'.*'rgb_array'"):
        env.render("human")
    env.close()


def test_render_mode_none_warns_whatever_mode_is_passed_as_none() -> None:
    env = swarm_envs.parallel_env("headon", "groups", n_robots=6)
    env.reset(seed=0)
    assert env.render(None) is None
    with pytest.raises(ValueError, match="'rgb_array'"):
        env.render("rgb_array")


# ------------------------------------------------------------------ the recipes
def test_sb3_on_swarm_vec_env_trains() -> None:
    pytest.importorskip("stable_baselines3")
    out = _example("sb3_swarmvec").main(steps=256)
    assert out["agent_steps"] >= 256


def test_supersuit_sb3_sets_time_limit_truncation_and_trains() -> None:
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    module = _example("supersuit_sb3")
    venv = module.make_vec_env("groups", n_copies=1)
    venv.seed(3)
    venv.reset()
    for step in range(64):  # max_cycles: the last step ends every slot by the time limit
        _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))
        assert dones.all() == (step == 63)
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all("terminal_observation" in info for info in infos)
    venv.close()
    for control in ("groups", "both"):
        assert module.main(steps=256, control=control)["agent_steps"] >= 256


def test_torchrl_mappo_trains() -> None:
    pytest.importorskip("torchrl")
    out = _example("torchrl_mappo").main(frames=200, frames_per_batch=100)
    assert math.isfinite(out["last_mean_reward"])


def test_torchrl_wrapper_reads_flat_infos() -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(flat_parallel_env("headon", "both", n_robots=6, max_cycles=10),
                            use_mask=False, categorical_actions=False, return_state=True)
    td = env.rollout(10)
    steps = td["next", "robot", "info", "episode_metrics/steps"]
    assert steps.shape == (10, 6)
    assert steps[:-1].isnan().all() and (steps[-1] == 10).all()
    assert td["next", "group", "info", "reward_terms/group_progress"].shape == (10, 2)


@pytest.mark.parametrize("batched", [True, False])
def test_benchmarl_task_trains_and_logs_the_episode_metrics(batched: bool) -> None:
    pytest.importorskip("benchmarl")
    # 2 worlds x 100 steps: every episode (max_cycles=100) ends in the second batch
    out = _example("benchmarl_mappo").main(frames=200, frames_per_batch=100, n_envs=2,
                                           batched=batched)
    assert out["frames"] == 200
    logged = out["logged"]
    assert logged["collection/episode_metrics/steps"] == 100
    assert logged["collection/episode_metrics/paper_time_per_group/1"] <= 100
    assert "collection/group/info/reward_terms/group_progress" in logged


def test_benchmarl_batched_task_builds_one_env_of_num_envs_worlds() -> None:
    pytest.importorskip("benchmarl")
    from swarm_envs.integrations.benchmarl import swarm_task
    from swarm_envs.integrations.torchrl import SwarmTorchRLEnv

    task = swarm_task("headon", "both", n_robots=6, max_cycles=9)
    env = task.get_env_fun(num_envs=5, continuous_actions=True, seed=0, device="cpu")()
    assert isinstance(env, SwarmTorchRLEnv) and env.batch_size == (5,)
    assert task.max_steps(env) == 9
    assert task.group_map(env) == {"robot": [f"robot_{i}" for i in range(6)],
                                   "group": ["group_0", "group_1"]}
    assert task.observation_spec(env)["robot", "observation"].shape == (6, 91)
    assert set(task.info_spec(env)["group", "info"].keys()) == {
        f"reward_terms/{t}" for t in GROUP_TERMS}
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=5, continuous_actions=False, seed=0, device="cpu")
    with pytest.raises(ValueError, match="n_robots"):
        swarm_task("headon", n_robots=-1)
    with pytest.raises(ValueError, match="batched"):
        swarm_task("headon", batched="yes")


def test_skrl_ippo_trains() -> None:
    pytest.importorskip("skrl")
    assert _example("skrl_ippo").main(timesteps=100, rollouts=50)["timesteps"] == 100


def test_tianshou_ppo_trains() -> None:
    pytest.importorskip("tianshou")
    assert _example("tianshou_ppo").main(steps=200)["agent_steps"] >= 200


@pytest.mark.skipif(not os.environ.get("SWARM_ENVS_INTEGRATIONS"),
                    reason="RLlib takes minutes: set SWARM_ENVS_INTEGRATIONS=1")
def test_rllib_ppo_trains() -> None:
    pytest.importorskip("ray.rllib")
    out = _example("rllib_ppo").main(iterations=1, batch=128, n_robots=4)
    assert out["env_steps"] >= 128


def test_rllib_wrapper_renders_through_render_mode() -> None:
    pytest.importorskip("ray.rllib")
    pytest.importorskip("pygame")
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = ParallelPettingZooEnv(swarm_envs.parallel_env("headon", "groups", n_robots=6,
                                                        render_mode="rgb_array"))
    assert env.render().ndim == 3


def test_agilerl_ippo_trains() -> None:
    pytest.importorskip("agilerl")
    assert _example("agilerl_ippo").main(steps=200, learn_step=100)["env_steps"] >= 200


def test_batched_torchrl_env_has_consistent_specs_and_partial_resets() -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from swarm_envs.integrations.torchrl import SwarmTorchRLEnv

    env = SwarmTorchRLEnv("headon", "both", n_worlds=3, n_robots=6, max_cycles=10)
    env.set_seed(0)
    check_env_specs(env)
    td = env.rollout(25, break_when_any_done=False)
    assert td["next", "robot", "reward"].shape == (3, 25, 6, 1)
    done = td["next", "done"].squeeze(-1)
    assert done[:, [9, 19]].all() and done.sum() == 6  # every world ends at max_cycles
    assert env.core.sim.steps.tolist() == [5, 5, 5]  # restarted by TorchRL's "_reset"


def test_batched_torchrl_env_steps_like_the_pettingzoo_env() -> None:
    pytest.importorskip("torchrl")
    import torch

    from swarm_envs.integrations.torchrl import SwarmTorchRLEnv

    env = SwarmTorchRLEnv("headon", "groups", n_worlds=1, n_robots=6, max_cycles=30)
    plain = swarm_envs.parallel_env("headon", "groups", n_robots=6, max_cycles=30)
    env.set_seed(7)
    td = env.reset()
    obs, _ = plain.reset(seed=7)
    rng = np.random.default_rng(1)
    for _ in range(30):
        assert np.array_equal(td["group", "observation"][0].numpy(),
                              np.stack([obs[a] for a in plain.possible_agents]))
        actions = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        td["group", "action"] = torch.from_numpy(actions)[None]
        out = env.step(td)
        obs, rewards, _, truncs, _ = plain.step(dict(zip(plain.possible_agents, actions,
                                                         strict=True)))
        assert np.allclose(out["next", "group", "reward"][0, :, 0].numpy(),
                           [rewards[a] for a in plain.possible_agents])
        td = out["next"]
    assert td["truncated"].item() and all(truncs.values())


def _expected_episode_metrics(summary: dict | None, keys: tuple[str, ...]) -> list[float]:
    """The flat floats a finished world's summary should give (NaN for no episode end and
    for undefined values, list entries one key each, booleans 0 / 1)."""
    if summary is None:
        return [math.nan] * len(keys)
    flat = {}
    for key, value in summary.items():
        for k, v in ([(f"{key}/{i}", x) for i, x in enumerate(value)]
                     if isinstance(value, list) else [(key, value)]):
            flat[k] = math.nan if v is None else float(v)
    assert set(flat) == set(keys)
    return [flat[k] for k in keys]


def test_batched_torchrl_env_infos_are_the_batched_envs() -> None:
    pytest.importorskip("torchrl")
    import torch

    from swarm_envs.batched import BatchedSwarmEnv
    from swarm_envs.integrations.torchrl import SwarmTorchRLEnv
    from swarm_envs.metrics import STEP_KEYS
    from swarm_envs.rewards import GROUP_TERMS, ROBOT_TERMS

    kwargs = dict(n_robots=6, max_cycles=7)
    env = SwarmTorchRLEnv("headon", "both", n_worlds=3, seed=5, **kwargs)
    ref = BatchedSwarmEnv("headon", "both", 3, seed=5, **kwargs)
    td = env.reset()
    _, info = ref.reset()
    for k in STEP_KEYS:
        assert np.array_equal(td["info", f"metrics/{k}"].numpy(), info["metrics"][k],
                              equal_nan=True)
    assert (td["robot", "info", "reward_terms/progress"] == 0).all()
    assert td["episode_metrics", "paper_time"].isnan().all()
    rng = np.random.default_rng(3)
    ends = 0
    for _ in range(16):  # two episode ends, each followed by TorchRL's partial reset
        actions = {"robots": rng.uniform(-1, 1, (3, 6, 2)).astype(np.float32),
                   "groups": rng.uniform(-1, 1, (3, 2, 2)).astype(np.float32)}
        td["robot", "action"] = torch.from_numpy(actions["robots"])
        td["group", "action"] = torch.from_numpy(actions["groups"])
        out, td = env.step_and_maybe_reset(td)
        obs, _, _, _, info = ref.step(actions)
        nxt = out["next"]
        assert np.array_equal(nxt["group", "observation"].numpy(), obs["groups"])
        for name, kind, terms in (("robot", "robots", ROBOT_TERMS),
                                  ("group", "groups", GROUP_TERMS)):
            for i, t in enumerate(terms):
                assert np.array_equal(nxt[name, "info", f"reward_terms/{t}"].numpy(),
                                      info["reward_terms"][kind][..., i])
        for k in STEP_KEYS:
            assert np.array_equal(nxt["info", f"metrics/{k}"].numpy(), info["metrics"][k],
                                  equal_nan=True)
        got = np.stack([nxt["episode_metrics", k].numpy() for k in env.episode_keys], 1)
        want = [_expected_episode_metrics(s, env.episode_keys)
                for s in info["episode_metrics"]]
        assert np.array_equal(got, np.array(want), equal_nan=True)
        assert np.array_equal(nxt["done"].squeeze(-1).numpy(), info["ended"])
        if info["ended"].any():
            ends += 1
            assert (nxt["episode_metrics", "steps"][info["ended"]] == 7).all()
            ref.reset(worlds=info["ended"])
    assert ends == 2
    assert set(env.episode_keys) >= {"paper_time", "success_rate", "collisions",
                                     "intergroup_collisions", "paper_time_per_group/1"}


def test_batched_torchrl_env_names_agents_like_the_pettingzoo_env() -> None:
    pytest.importorskip("torchrl")
    from swarm_envs.integrations.torchrl import SwarmTorchRLEnv

    env = SwarmTorchRLEnv("headon", "both", n_worlds=2, n_robots=6)
    plain = swarm_envs.parallel_env("headon", "both", n_robots=6)
    assert [a for agents in env.group_map.values() for a in agents] == plain.possible_agents


def test_the_integrations_package_imports_no_torch() -> None:
    import subprocess

    code = ("import sys, swarm_envs, swarm_envs.integrations; "
            "print(sorted(m for m in ('torch', 'torchrl', 'benchmarl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
