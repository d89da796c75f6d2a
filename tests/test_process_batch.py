"""Worlds split over worker processes (swarm_envs.process_batch, SwarmVecEnv's
n_processes): the same trajectories, infos and seeds as one process per slice, the
attributes reaching every worker, failures that name the worker, clean shutdown."""

from __future__ import annotations

import os
import pickle
import signal

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from swarm_envs.process_batch import ProcessBatch  # noqa: E402
from swarm_envs.vector import SwarmVecEnv  # noqa: E402

SMALL = {"groups": {"n_robots": 6, "max_cycles": 25}, "robots": {"n_robots": 4, "max_cycles": 25}}


def _venv(control: str, n_worlds: int, seed: int, **kwargs) -> SwarmVecEnv:
    return SwarmVecEnv("headon", control, n_worlds=n_worlds, seed=seed,
                       **{**SMALL[control], **kwargs})


def _assert_same_step(got, parts) -> None:
    obs, rewards, dones, infos = got
    assert np.array_equal(obs, np.concatenate([p[0] for p in parts]))
    assert np.array_equal(rewards, np.concatenate([p[1] for p in parts]))
    assert np.array_equal(dones, np.concatenate([p[2] for p in parts]))
    expected = [info for p in parts for info in p[3]]
    assert len(infos) == len(expected)
    for a, b in zip(infos, expected, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            if key == "terminal_observation":
                assert np.array_equal(a[key], b[key])
            else:
                assert a[key] == b[key]


@pytest.mark.parametrize("control", ["groups", "robots"])
def test_worker_slices_step_like_one_process_each(control):
    # worlds 0-2 in worker 0 and 3-4 in worker 1 (array_split): each worker is the
    # batch of its slice, seeded from the slice's first world, bit for bit, across
    # auto-resets (three episodes of 25 steps)
    pooled = _venv(control, 5, seed=11, n_processes=2)
    try:
        parts = [_venv(control, 3, seed=11), _venv(control, 2, seed=14)]
        a = pooled.agents_per_world
        assert np.array_equal(pooled.reset(), np.concatenate([p.reset() for p in parts]))
        assert pooled.episode_seeds == parts[0].episode_seeds + parts[1].episode_seeds
        rng = np.random.default_rng(3)
        ended = 0
        for _ in range(60):
            actions = rng.uniform(-1.2, 1.2, (5 * a, 2)).astype(np.float32)
            got = pooled.step(actions)
            _assert_same_step(got, [parts[0].step(actions[:3 * a]),
                                    parts[1].step(actions[3 * a:])])
            ended += int(got[2].sum()) // a
        assert ended == 10  # every world ended twice, by max_cycles
        assert pooled.episode_seeds == parts[0].episode_seeds + parts[1].episode_seeds
        # a new seed restarts every world's chain, in every worker
        pooled.seed(40)
        for p, s in zip(parts, (40, 43), strict=True):
            p.seed(s)
        assert np.array_equal(pooled.reset(), np.concatenate([p.reset() for p in parts]))
    finally:
        pooled.close()


def test_attributes_reach_every_worker():
    venv = _venv("groups", 4, seed=0, n_processes=2)
    try:
        assert venv.get_attr("max_cycles") == [25] * venv.num_envs
        venv.set_attr("max_cycles", 3)
        assert venv.get_attr("max_cycles", indices=[7]) == [3]
        venv.reset()
        zeros = np.zeros((venv.num_envs, 2), np.float32)
        dones = [venv.step(zeros)[2] for _ in range(3)]
        assert not dones[0].any() and not dones[1].any() and dones[2].all()
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            venv.get_attr("nope")
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            venv.set_attr("nope", 1)
        with pytest.raises(RuntimeError, match="worker 0 .* failed during setattr"):
            venv.set_attr("max_cycles", 0)
        assert venv.get_attr("max_cycles")[0] == 3  # the bad value changed nothing
        assert venv.env_method("observations")[0].shape == (2, 2, venv.observation_space.shape[0])
    finally:
        venv.close()


def test_bad_arguments_are_rejected_before_any_process():
    with pytest.raises(ValueError, match=r"n_processes \(3\) must not exceed n_worlds \(2\)"):
        _venv("groups", 2, seed=0, n_processes=3)
    with pytest.raises(ValueError, match="n_processes must be"):
        _venv("groups", 2, seed=0, n_processes=0)
    with pytest.raises(TypeError, match="n_processes must be an integer"):
        _venv("groups", 2, seed=0, n_processes=2.0)
    with pytest.raises(ValueError, match="start_method needs n_processes > 1"):
        _venv("groups", 2, seed=0, start_method="spawn")
    with pytest.raises(ValueError, match="start_method must be one of"):
        _venv("groups", 2, seed=0, n_processes=2, start_method="teleport")
    with pytest.raises(ValueError, match="n_robots"):
        _venv("groups", 2, seed=0, n_processes=2, n_robots=-1)
    with pytest.raises(ValueError, match="always auto-reset"):
        ProcessBatch("headon", "groups", 2, 2, auto_reset=False)


def test_a_dead_worker_is_named_and_close_stops_the_rest():
    venv = _venv("groups", 4, seed=0, n_processes=2)
    procs = venv.batch._procs
    venv.reset()
    os.kill(procs[1].pid, signal.SIGKILL)
    procs[1].join(timeout=10)
    with pytest.raises(RuntimeError, match="worker 1 .*worlds 2 to 3.* exited"):
        venv.step(np.zeros((venv.num_envs, 2), np.float32))
    venv.close()
    assert not any(p.is_alive() for p in procs)
    with pytest.raises(RuntimeError, match="closed"):
        venv.batch.reset()


def test_bad_actions_are_caught_in_the_parent_and_change_nothing():
    venv = _venv("groups", 2, seed=5, n_processes=2)
    lone = _venv("groups", 2, seed=5)
    try:
        assert np.array_equal(venv.reset(), lone.reset())
        bad = np.zeros((venv.num_envs, 2), np.float32)
        bad[3, 1] = np.nan
        with pytest.raises(ValueError, match=r"slot 3 \(world 1, group_1\) is not finite"):
            venv.step(bad)
        zeros = np.zeros((venv.num_envs, 2), np.float32)
        assert np.array_equal(venv.step(zeros)[0], lone.step(zeros)[0])
    finally:
        venv.close()


def test_workers_cannot_be_pickled():
    venv = _venv("groups", 2, seed=0, n_processes=2)
    try:
        with pytest.raises(TypeError, match="cannot be pickled"):
            pickle.dumps(venv.batch)
    finally:
        venv.close()


def test_render_reaches_the_worker_of_the_world():
    venv = _venv("groups", 3, seed=0, n_processes=2, render_mode="rgb_array")
    lone = _venv("groups", 3, seed=0, render_mode="rgb_array")
    try:
        venv.reset()
        lone.reset()
        assert venv.batch.worker_of(2) == (1, 0)
        frames, expected = venv.get_images(), lone.get_images()
        assert len(frames) == venv.num_envs
        # worker 1 holds world 2 alone, seeded 2: the frame of a lone world seeded 2
        solo = _venv("groups", 1, seed=2, render_mode="rgb_array")
        solo.reset()
        assert np.array_equal(frames[4], solo.get_images()[0])
        assert np.array_equal(frames[0], expected[0])
    finally:
        venv.close()


def test_ppo_over_worker_processes_is_deterministic():
    import torch

    from baselines.sb3 import train_ppo, worker_cpu_seconds

    def run():
        model = train_ppo("headon", "groups", total_timesteps=1024, seed=3, n_worlds=4,
                          n_processes=2, ppo_kwargs={"n_steps": 128, "batch_size": 256,
                                                     "n_epochs": 2}, n_robots=6)
        try:
            assert model.swarm_envs_meta["n_processes"] == 2
            assert worker_cpu_seconds(model) > 0.0
            return [p.detach().clone() for p in model.policy.parameters()]
        finally:
            model.get_env().close()

    for a, b in zip(run(), run(), strict=True):
        assert torch.equal(a, b)
