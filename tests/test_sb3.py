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


# ------------------------------------------------------------------ the seed sweep
def _example(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def sweep():
    return _example("train_sweep")


def test_sweep_parses_seed_lists(sweep):
    assert sweep.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert sweep.parse_seeds("7, 1-2") == [7, 1, 2]
    for bad, match in (("a", "'a'"), ("3-1", "3-1"), ("1,1", "twice"), ("-2", "-2")):
        with pytest.raises(ValueError, match=match):
            sweep.parse_seeds(bad)


def test_sweep_parses_group_gains(sweep):
    assert sweep.parse_group_gains([]) is None
    assert sweep.parse_group_gains(["speed_ratio=1.0", "avoidance=False"]) == {
        "speed_ratio": 1.0, "avoidance": False}
    for bad, match in ((["speed_ratio"], "KEY=VALUE"), (["speed_ratio=fast"], "literal"),
                       (["speed=1.0"], "speed"), (["speed_ratio=-1"], "speed_ratio")):
        with pytest.raises(ValueError, match=match):
            sweep.parse_group_gains(bad)


def test_sweep_statistics(sweep):
    # IQM of five per-seed values: the mean of the middle three
    s = sweep.over_seeds([5.0, 1.0, 100.0, 3.0, 4.0])
    assert s["iqm"] == pytest.approx((3.0 + 4.0 + 5.0) / 3)
    assert s["n"] == 5 and s["min"] == 1.0 and s["max"] == 100.0
    lo, hi = s["iqm_ci"]
    assert 1.0 <= lo <= s["iqm"] <= hi <= 100.0
    assert sweep.verdict([2.0, 3.0], 1.0, higher_is_better=True) == "better"
    assert sweep.verdict([2.0, 3.0], 1.0, higher_is_better=False) == "worse"
    assert sweep.verdict([2.0, 3.0], 2.5, higher_is_better=True) == "not resolved"
    assert sweep.verdict([float("nan")] * 2, 2.5, higher_is_better=True) == "not resolved"
    episodes = [{"t": t, "reward_per_agent": r, "paper_time": 10.0 * t,
                 "intergroup_collisions": float("nan")}
                for t, r in ((1, 1.0), (4, 3.0), (6, 5.0), (9, 7.0), (10, 9.0))]
    c = sweep.curve(episodes, total=10, points=2)
    assert c["t"] == [2.5, 7.5]
    assert c["reward_per_agent"] == [2.0, 7.0]  # [0, 5): t 1, 4; [5, 10]: t 6, 9, 10
    assert c["paper_time"] == pytest.approx([25.0, 250.0 / 3])
    assert all(np.isnan(c["intergroup_collisions"]))


def test_sweep_writes_runs_summary_and_plot(sweep, tmp_path, capsys):
    import json

    out = tmp_path / "out"
    result = sweep.main(["--control", "groups", "--seeds", "0-1", "--timesteps", "256",
                         "--n-robots", "4", "--max-cycles", "40", "--n-worlds", "1",
                         "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1",
                         "--eval-seeds", "2", "--curve-points", "2", "--out", str(out),
                         "--checkpoints", str(tmp_path / "ck"), "--eval-at", "128"])
    data = json.loads((out / "sweep_headon_groups.json").read_text())
    assert (out / "curves_headon_groups.png").stat().st_size > 0
    assert [r["seed"] for r in data["runs"]] == [0, 1]
    assert data["eval_seeds"] == [10000, 10001]
    assert data["ppo_settings"]["n_steps"] == 32 and data["ppo_settings"]["n_worlds"] == 1
    for run in data["runs"]:
        assert [e["seed"] for e in run["episodes"]] == [10000, 10001]
        assert run["agent_steps"] >= 256 and (tmp_path / "ck").exists()
        assert run["n_training_episodes"] >= 2  # 128 world steps, 40-step episodes
        assert len(run["curve"]["t"]) == 2
    assert set(data["scripted"]) == {"hierarchical (eq. 5-7)", "straight groups"}
    # the summary is the IQM over seeds of each seed's held-out mean, from the records
    per_seed = [np.mean([e["paper_time"] for e in r["episodes"]]) for r in data["runs"]]
    summary = data["summary"]["paper_time"]
    assert summary["ppo"]["iqm"] == pytest.approx(np.mean(per_seed))  # n=2: nothing cut
    straight = [e["reward_per_agent"] for e in data["scripted"]["straight groups"]]
    assert summary["scripted"]["straight groups"]["n"] == 2
    assert data["summary"]["reward_per_agent"]["scripted"]["straight groups"]["mean"] == \
        pytest.approx(np.mean(straight))
    band = data["curves"]["reward_per_agent"]
    for b in range(2):
        seeds = [r["curve"]["reward_per_agent"][b] for r in data["runs"]]
        seeds = [v for v in seeds if v is not None]
        if seeds:
            assert band["mean"][b] == pytest.approx(np.mean(seeds))
    # --eval-at: each seed also played the held-out seeds after 128 agent-steps
    early = data["budget_summaries"]["128"]["reward_per_agent"]["ppo"]
    per_seed = [np.mean([e["reward_per_agent"] for e in r["budget_episodes"]["128"]])
                for r in data["runs"]]
    assert early["iqm"] == pytest.approx(np.mean(per_seed))
    assert all([e["seed"] for e in r["budget_episodes"]["128"]] == [10000, 10001]
               for r in data["runs"])
    assert data["ppo_settings"]["residual"] is None
    # the comparison table: a row per evaluated budget, then the scripted controllers
    rows = sweep.compare_table([data]).splitlines()
    assert [r.split(" | ")[1] for r in rows[2:4]] == ["0.128k", "0.256k"]
    assert rows[-1].startswith("| straight groups |")
    with pytest.raises(ValueError, match="held-out seeds"):
        sweep.compare_table([data, {**data, "eval_seeds": [1]}])
    assert data["machine"]["torch"] == torch.__version__
    assert "PPO IQM" in capsys.readouterr().out
    assert result["summary"].keys() == data["summary"].keys()


def test_sweep_evaluation_during_training_leaves_training_as_it_was(sweep):
    """An evaluation that draws on every generator (a stochastic policy's torch samples,
    numpy's and Python's global ones, the action space's) leaves the final model of a
    run as it is without evaluations; the policy it sees at ``b`` agent-steps is the
    final policy of a run of ``b`` agent-steps (rollouts of 64 agent-steps here: the
    evaluation at 100 runs at the rollout start at 128)."""
    import random

    def stochastic_evaluation(model):
        evaluate(SB3Policy(model, deterministic=False), "headon", "groups", [3], **ENV)
        np.random.random()  # noqa: NPY002
        random.random()
        model.action_space.sample()
        torch.rand(3)
        return [{"digest": _digest(model), "steps": int(model.num_timesteps)}]

    def run(total, budgets=()):
        log = sweep.EpisodeLog(budgets, stochastic_evaluation)
        model = train_ppo("headon", "groups", total_timesteps=total, seed=3, n_worlds=1,
                          ppo_kwargs=TINY, callback=log, **ENV)
        return _digest(model), log.evals

    plain, none = run(256)
    evaluated, evals = run(256, (100, 200))
    assert none == {} and evaluated == plain
    assert evals[100][0]["steps"] == 128 and evals[200][0]["steps"] == 256
    assert evals[100][0]["digest"] == run(128)[0] == run(100)[0]
    assert evals[200][0]["digest"] == plain  # past the last rollout: the final policy
    with sweep.rng_preserved(PPO("MlpPolicy", "Pendulum-v1", seed=0)):
        first = np.random.random()  # noqa: NPY002
    assert np.random.random() == first  # noqa: NPY002
