"""PPO training on the VecEnv face, seeding, checkpoints, SB3Policy and evaluate
(baselines.sb3)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402

from baselines.sb3 import SB3Policy, evaluate, load, save, train_ppo  # noqa: E402
from swarm_envs.env import parallel_env  # noqa: E402
from swarm_envs.metrics import SUMMARY_KEYS  # noqa: E402

#: A tiny PPO: one world, short rollouts, one epoch.
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
ENV = {"n_robots": 4, "max_cycles": 40}


def _train(seed: int, control: str = "groups", timesteps: int = 128) -> PPO:
    return train_ppo("headon", control, total_timesteps=timesteps, seed=seed, n_worlds=1,
                     ppo_kwargs=TINY, **ENV)


def _digest(model: PPO) -> str:
    h = hashlib.sha256()
    for key, value in sorted(model.policy.state_dict().items()):
        h.update(key.encode())
        h.update(value.cpu().numpy().tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def groups_model() -> PPO:
    return _train(0)


def test_ppo_smoke_save_load(groups_model, tmp_path):
    model = groups_model
    assert model.num_timesteps >= 128
    meta = model.swarm_envs_meta
    assert meta["control"] == "groups" and meta["kind"] == "group"
    assert meta["obs_norm"] is not None
    assert len(meta["obs_norm"]["mean"]) == model.observation_space.shape[0]
    path = save(model, tmp_path / "sub" / "groups_ckpt")
    assert path == tmp_path / "sub" / "groups_ckpt" and path.is_file()  # no suffix added
    loaded = load(path)
    assert loaded.swarm_envs_meta["obs_norm"] == meta["obs_norm"]
    for key, value in model.policy.state_dict().items():
        assert torch.equal(value, loaded.policy.state_dict()[key]), key
    obs = np.random.default_rng(0).normal(size=(5, model.observation_space.shape[0]))
    a1, _ = model.predict(obs.astype(np.float32), deterministic=True)
    a2, _ = loaded.predict(obs.astype(np.float32), deterministic=True)
    np.testing.assert_array_equal(a1, a2)


def test_same_seed_same_weights_different_seed_different():
    a, b, c = _train(3), _train(3), _train(4)
    sa, sb, sc = (m.policy.state_dict() for m in (a, b, c))
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key
    assert any(not torch.equal(sa[key], sc[key]) for key in sa)
    np.testing.assert_array_equal(a.get_vec_normalize_env().obs_rms.mean,
                                  b.get_vec_normalize_env().obs_rms.mean)
    # training moved the weights away from their (seeded) initial values
    initial = _train(3, timesteps=0).policy.state_dict()
    assert any(not torch.equal(sa[key], initial[key]) for key in sa)


def test_same_seed_same_weights_across_processes(groups_model):
    code = ("import hashlib; from baselines.sb3 import train_ppo\n"
            f"m = train_ppo('headon', 'groups', total_timesteps=128, seed=0, n_worlds=1, "
            f"ppo_kwargs={TINY!r}, **{ENV!r})\n"
            "h = hashlib.sha256()\n"
            "for k, v in sorted(m.policy.state_dict().items()):\n"
            "    h.update(k.encode()); h.update(v.cpu().numpy().tobytes())\n"
            "print(h.hexdigest())\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env={**os.environ, "PYTHONHASHSEED": "123"})
    assert out.stdout.strip().splitlines()[-1] == _digest(groups_model)


def test_policy_acts_on_observation_dict(groups_model, tmp_path):
    path = save(groups_model, tmp_path / "ckpt.zip")
    policy = SB3Policy(path)
    assert policy.kind == "group"
    env = parallel_env("headon", "groups", **ENV)
    obs, _ = env.reset(seed=1)
    actions = policy(obs)
    assert set(actions) == set(env.agents)
    for agent, action in actions.items():
        assert env.action_space(agent).contains(action)
    env.step(actions)
    # batched act == the model on VecNormalize-normalised observations
    batch = np.stack(list(obs.values()))
    vn = groups_model.get_vec_normalize_env()
    expected, _ = groups_model.predict(vn.normalize_obs(batch), deterministic=True)
    np.testing.assert_allclose(policy.act(batch), expected, rtol=1e-5, atol=1e-6)
    assert policy.act(batch[0]).shape == (2,)
    with pytest.raises(ValueError, match="shape"):
        policy.act(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="group agents only"):
        policy({"robot_0": np.zeros(policy.obs_dim, np.float32)})
    with pytest.raises(TypeError):
        SB3Policy(42)


def test_robot_policy_and_evaluate():
    model = _train(0, "robots", timesteps=64)
    policy = SB3Policy(model, deterministic=False)
    assert policy.kind == "robot"
    records = evaluate(policy, "headon", "robots", seeds=[5, 6], **ENV)
    assert [r["seed"] for r in records] == [5, 6]
    for r in records:
        assert set(SUMMARY_KEYS) <= set(r)
        assert r["steps"] == 40 and r["truncated"] and not r["terminated"]
        assert np.isfinite(r["reward"])
        assert r["reward_per_agent"] == pytest.approx(r["reward"] / 4)


def test_evaluate_sums_rewards(groups_model):
    policy = SB3Policy(groups_model)
    [record] = evaluate(policy, "headon", "groups", seeds=[2], **ENV)
    env = parallel_env("headon", "groups", **ENV)
    obs, _ = env.reset(seed=2)
    total = 0.0
    while env.agents:
        obs, rewards, _, _, infos = env.step(policy(obs))
        total += sum(rewards.values())
    assert record["reward"] == pytest.approx(total)
    assert record["paper_time"] == infos["group_0"]["episode_metrics"]["paper_time"]


def test_loader_refuses_missing_paths(groups_model, tmp_path):
    missing = tmp_path / "nope.zip"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load(missing)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        SB3Policy(str(missing))
    with pytest.raises(FileNotFoundError, match="directory"):
        load(tmp_path)
    # no suffix guessing: "ckpt" is not resolved to an existing "ckpt.zip"
    save(groups_model, tmp_path / "ckpt.zip")
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "ckpt")
