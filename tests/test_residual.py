"""Residual PPO (baselines.residual): the composition of the scripted action and the
network's, the same in the training VecEnv, in SB3Policy and on the leaderboard."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from baselines.residual import ResidualSpec, ResidualVecEnv, compose  # noqa: E402
from baselines.sb3 import SB3Policy, evaluate, save, train_ppo  # noqa: E402
from baselines.scripted import HierarchicalPolicy  # noqa: E402
from swarm_envs import leaderboard as lb  # noqa: E402
from swarm_envs.env import parallel_env  # noqa: E402
from swarm_envs.vector import SwarmVecEnv  # noqa: E402

ENV = {"n_robots": 4, "max_cycles": 40}
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


def _residual_model(timesteps: int = 0, scale: float = 1.0):
    return train_ppo("headon", "groups", total_timesteps=timesteps, seed=0, n_worlds=2,
                     ppo_kwargs=TINY, residual=ResidualSpec(scale=scale), **ENV)


def _zero_network(model) -> None:
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


def test_compose_adds_scales_and_clips():
    base = np.array([[0.2, 0.0], [0.9, -0.9], [0.5, 0.5]])
    net = np.array([[3.0, -0.4], [5.0, -5.0], [0.0, 0.0]])
    out = compose(base, net, 0.1)
    assert out.dtype == np.float32
    # the network's action is clipped to [-1, 1] before scaling, the sum to [-1, 1]
    np.testing.assert_allclose(out, [[0.3, -0.04], [1.0, -1.0], [0.5, 0.5]], rtol=1e-6)
    np.testing.assert_array_equal(compose(base, np.zeros_like(base), 1.0),
                                  base.astype(np.float32))
    assert np.abs(compose(base, net, 1.0)).max() <= 1.0


def test_spec_checks_its_arguments():
    assert ResidualSpec.from_dict(ResidualSpec(scale=0.5).to_dict()) == ResidualSpec(scale=0.5)
    with pytest.raises(ValueError, match="'orca'"):
        ResidualSpec(base="orca")
    for bad in (0.0, -1.0, float("nan"), True, "1"):
        with pytest.raises(ValueError, match="scale"):
            ResidualSpec(scale=bad)


def test_wrapper_with_zero_correction_steps_like_the_scripted_controller():
    hier = HierarchicalPolicy("headon", **ENV)
    plain = SwarmVecEnv("headon", "groups", 2, seed=3, **ENV)
    wrapped = ResidualVecEnv(SwarmVecEnv("headon", "groups", 2, seed=3, **ENV),
                             ResidualSpec(scale=0.5), "headon", ENV)
    obs_p, obs_w = plain.reset(), wrapped.reset()
    np.testing.assert_array_equal(obs_p, obs_w)
    np.testing.assert_array_equal(wrapped.base_actions(obs_w), hier.act_groups(obs_w))
    correction = np.full((4, 2), 0.3, np.float32)
    for step in range(45):  # across the auto-reset at 40 steps
        net = np.zeros((4, 2), np.float32) if step % 2 else correction
        obs_p, r_p, d_p, _ = plain.step(compose(hier.act_groups(obs_p), net, 0.5))
        obs_w, r_w, d_w, _ = wrapped.step(net)
        np.testing.assert_array_equal(obs_p, obs_w)
        np.testing.assert_array_equal(r_p, r_w)
        np.testing.assert_array_equal(d_p, d_w)
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        wrapped.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="not finite"):
        wrapped.step(np.full((4, 2), np.nan))
    # a rejected step left the worlds where they were
    obs_p, _, _, _ = plain.step(compose(hier.act_groups(obs_p), np.zeros((4, 2)), 0.5))
    obs_w, _, _, _ = wrapped.step(np.zeros((4, 2)))
    np.testing.assert_array_equal(obs_p, obs_w)


def test_wrapper_refuses_wrapped_or_unreset_envs():
    with pytest.raises(TypeError, match="SwarmVecEnv"):
        ResidualVecEnv(VecMonitor(SwarmVecEnv("headon", "groups", 1, **ENV)), ResidualSpec(),
                       "headon", ENV)
    venv = ResidualVecEnv(SwarmVecEnv("headon", "groups", 1, **ENV), ResidualSpec(),
                          "headon", ENV)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step_async(np.zeros((2, 2)))


def test_policy_composes_as_in_training(tmp_path):
    model = _residual_model(timesteps=64, scale=0.5)
    meta = model.swarm_envs_meta
    assert meta["residual"] == {"base": "hierarchical", "scale": 0.5}
    assert model.policy.log_std.detach().numpy() == pytest.approx(-1.0, abs=0.05)
    policy = SB3Policy(save(model, tmp_path / "res.zip"))
    train_env = model.get_env()
    inner = train_env.venv.venv  # VecNormalize > VecMonitor > ResidualVecEnv
    assert isinstance(inner, ResidualVecEnv)
    obs = inner.venv.reset()
    net, _ = model.predict(train_env.normalize_obs(obs), deterministic=True)
    expected = compose(inner.base_actions(obs), net, 0.5)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)
    assert np.abs(net).max() > 0  # a correction is there to compose


def test_zero_network_acts_as_hierarchical_in_env_and_on_leaderboard(tmp_path):
    model = _residual_model()
    _zero_network(model)
    policy = SB3Policy(model)
    hier = HierarchicalPolicy("headon", **ENV)
    env = parallel_env("headon", "groups", **ENV)
    obs, _ = env.reset(seed=4)
    batch = np.stack(list(obs.values()))
    np.testing.assert_array_equal(policy.act(batch), hier.act_groups(batch).astype(np.float32))
    [mine] = evaluate(policy, "headon", "groups", [4], **ENV)
    [theirs] = evaluate(hier, "headon", "groups", [4], **ENV)
    assert mine == theirs
    path = save(model, tmp_path / "res.zip")
    res = lb.run(lb.SUITES["_smoke"], "groups", [f"res=sb3:{path}"], out=tmp_path / "out",
                 workers=1, progress="none", plots=False)
    by = {r["policy"]: r for r in res.records}
    assert by["res"]["status"] == by["hierarchical"]["status"] == "ok"
    assert by["res"]["metrics"] == by["hierarchical"]["metrics"]
