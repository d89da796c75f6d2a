"""Many worlds in one step: SwarmSim's world axis and the batched array face.

Worlds never see, touch or count each other; resetting some leaves the others bit for bit
as they were; a world of a batch seeded s + w follows a lone world seeded s + w; the
batched face's arrays, episodes, auto-reset, seeding and errors.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_envs import rewards as rw
from swarm_envs.batched import BatchedSwarmEnv, episode_seed
from swarm_envs.env import parallel_env
from swarm_envs.sim import SwarmSim

sys.path.insert(0, str(Path(__file__).parent / "data"))
import record_reference as ref  # noqa: E402

HEADON = {"n_robots": 12, "robot_model": "holonomic", "max_cycles": 300}


def _world_state(sim: SwarmSim, w: int) -> dict[str, np.ndarray]:
    n, g = sim.n_robots, sim.n_groups
    rows, groups = slice(w * n, (w + 1) * n), slice(w * g, (w + 1) * g)
    return {"positions": sim.positions[rows].copy(), "velocities": sim.velocities[rows].copy(),
            "headings": sim.headings[rows].copy(), "ellipses": sim.ellipses[groups].copy(),
            "group_velocities": sim.group_velocities[groups].copy(),
            "robot_goals": sim.robot_goals[rows].copy(),
            "goal_regions": sim.goal_regions[groups].copy(),
            "t": np.atleast_1d(sim.t)[w], "summary": repr(sim.summary(w))}


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key]) if key != "summary" else a[key] == b[key], key


# ------------------------------------------------------------------------------- sim
@pytest.mark.parametrize("contact", ["slide", "stall"])
def test_a_frozen_world_stays_frozen_and_counts_nothing_while_others_crowd(contact):
    # the robots of worlds 0 and 2 are driven into a jam at their arena's centre; world
    # 1's robots and groups get zero commands and never move, touch or count anything
    sim = SwarmSim("headon", n_worlds=3, contact=contact, distance=8.0, **HEADON)
    sim.reset(0)
    start = _world_state(sim, 1)
    n, g = sim.n_robots, sim.n_groups
    for _ in range(150):
        u = -4.0 * sim.positions - 2.0 * sim.velocities
        u[n:2 * n] = 0.0
        a = sim.scripted_group_actions()
        a[g:2 * g] = 0.0
        out = sim.step(u, a)
    now = _world_state(sim, 1)
    for key in ("positions", "velocities", "headings", "ellipses", "group_velocities"):
        assert np.array_equal(now[key], start[key]), key
    assert out.metrics["contacts"][1] == 0.0
    summaries = sim.summary()
    assert summaries[1]["collisions"] == 0 and summaries[1]["n_arrived"] == 0
    assert summaries[1]["overlap_integral"] == 0.0 and summaries[1]["cohesion"] == 1.0
    assert summaries[0]["collisions"] > 0 and summaries[2]["collisions"] > 0
    # no contact pair ever joins two worlds
    pairs = sim.last_world_step.contact_pairs
    assert np.array_equal(pairs[:, 0] // n, pairs[:, 1] // n)


def test_groups_of_other_worlds_do_not_push_or_pull():
    # every world's groups placed on top of world 0's in their frames: no deviation force
    # or grouping term comes from another world
    sim = SwarmSim("crossing", n_worlds=2, n_robots=12, n_groups=4, robot_model="holonomic")
    sim.reset([5, 5])
    lone = SwarmSim("crossing", n_robots=12, n_groups=4, robot_model="holonomic")
    lone.reset(5)
    for _ in range(60):
        out = sim.step()
        lone.step()
    for w in range(2):
        np.testing.assert_allclose(sim.positions[w * 12:(w + 1) * 12], lone.positions,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(sim.ellipses[w * 4:(w + 1) * 4], lone.ellipses, rtol=0,
                                   atol=1e-9)
    assert out.metrics["overlap_area"][0] == pytest.approx(out.metrics["overlap_area"][1])


@pytest.mark.parametrize("contact", ["slide", "stall"])
def test_resetting_some_worlds_leaves_the_others_bit_identical(contact):
    sim = SwarmSim("headon", n_worlds=3, contact=contact, **HEADON)
    sim.reset(10)
    for _ in range(40):
        sim.step()
    before = [_world_state(sim, w) for w in (0, 2)]
    sim.reset([99], worlds=[1])
    for w, state in zip((0, 2), before, strict=True):
        _same(_world_state(sim, w), state)
    lone = SwarmSim("headon", contact=contact, **HEADON)
    lone.reset(99)
    fresh = _world_state(sim, 1)
    assert np.array_equal(fresh["positions"], lone.positions)
    assert np.array_equal(fresh["ellipses"], lone.ellipses)
    assert fresh["t"] == 0 and sim.summary(1)["steps"] == 0
    for _ in range(60):
        sim.step()
        lone.step()
    np.testing.assert_allclose(sim.positions[12:24], lone.positions, rtol=0, atol=1e-9)
    # a boolean mask names worlds too
    sim.reset(7, worlds=np.array([True, False, False]))
    assert np.atleast_1d(sim.t).tolist() == [0, 60, 100]


@pytest.mark.parametrize("case", sorted(ref.SIM_CASES))
def test_each_world_follows_the_lone_world_of_its_seed(case):
    """World w of a batch reset with seed s follows a lone world reset with s + w, to
    1e-9 m over the reference cases' first 100 steps (pymunk's contact solver visits the
    contacts of all worlds in one order, and offsets cost rounding: see World)."""
    name, kwargs, sim_kwargs, steps, _ = ref.SIM_CASES[case]
    steps = min(steps, 100 if kwargs.get("n_robots", 0) < 500 else 30)
    batch = SwarmSim(name, n_worlds=2, **sim_kwargs, **kwargs)
    batch.reset(ref.SEED)
    lone = [SwarmSim(name, **sim_kwargs, **kwargs) for _ in range(2)]
    for w, sim in enumerate(lone):
        sim.reset(ref.SEED + w)
    n = batch.n_robots
    for _ in range(steps):
        out = batch.step()
        lone_out = [sim.step() for sim in lone]
    for w, sim in enumerate(lone):
        np.testing.assert_allclose(batch.positions[w * n:(w + 1) * n], sim.positions, rtol=0,
                                   atol=1e-9)
        for key, value in lone_out[w].metrics.items():
            assert out.metrics[key][w] == pytest.approx(value, rel=1e-9, abs=1e-9), key


def test_batched_sim_api_and_errors():
    sim = SwarmSim("headon", n_worlds=2, **HEADON)
    with pytest.raises(RuntimeError, match="before reset"):
        sim.step()
    sim.reset([3, 4])
    single = SwarmSim("headon", **HEADON)
    single.reset(4)
    assert np.array_equal(sim.positions[12:], single.positions)
    out = sim.step()
    assert out.terminated.shape == (2,) and out.metrics["cohesion"].shape == (2,)
    assert isinstance(single.step().terminated, bool)
    for kwargs, match in [
        ({"seed": [1]}, "1 seeds for 2 world"),
        ({"seed": -1}, "seed must be"),
        ({"worlds": [2]}, "index 2 is not a world"),
        ({"worlds": [0, 0]}, "repeat"),
        ({"worlds": np.array([True])}, r"shape \(2,\)"),
    ]:
        with pytest.raises(ValueError, match=match):
            sim.reset(**kwargs)
    with pytest.raises(ValueError, match="single-world"):
        single.reset(0, worlds=[0])
    with pytest.raises(ValueError, match=r"robot_actions must have shape \(24, 2\)"):
        sim.step(np.zeros((12, 2)))
    with pytest.raises(TypeError, match="scenario must be a scenario name"):
        SwarmSim(5)
    with pytest.raises(ValueError, match="n_worlds"):
        SwarmSim("headon", n_worlds=0)
    assert len(sim.summary()) == 2 and sim.summary(1)["steps"] == 1


# ------------------------------------------------------------------------ batched face
def _random(env: BatchedSwarmEnv, rng: np.random.Generator):
    out = {k: rng.uniform(-1, 1, (env.n_worlds, env.agents_per_world[k], env.action_dims[k]))
           .astype(np.float32) for k in env.kinds}
    return out[env.kinds[0]] if len(env.kinds) == 1 else out


@pytest.mark.parametrize("control", ["robots", "groups", "both"])
def test_each_world_of_the_face_is_the_pettingzoo_env_of_its_seed(control):
    kwargs = {"n_robots": 10, "robot_model": "holonomic", "contact": "stall",
              "max_cycles": 40}
    env = BatchedSwarmEnv("headon", control, n_worlds=3, **kwargs)
    obs, info = env.reset(seed=20)
    assert info["episode_seed"].tolist() == [20, 21, 22]
    lone = [parallel_env("headon", control, **kwargs) for _ in range(3)]
    lone_obs = [e.reset(seed=20 + w)[0] for w, e in enumerate(lone)]
    kinds = env.kinds

    def names(e, kind):
        return e.robot_agents if kind == "robots" else e.group_agents

    per_kind = obs if isinstance(obs, dict) else {kinds[0]: obs}
    for w, o in enumerate(lone_obs):
        for k in kinds:
            np.testing.assert_array_equal(per_kind[k][w],
                                          np.stack([o[a] for a in names(lone[w], k)]))
    rng = np.random.default_rng(1)
    for t in range(40):
        actions = _random(env, rng)
        obs, rewards, terminated, truncated, info = env.step(actions)
        per_kind = obs if isinstance(obs, dict) else {kinds[0]: obs}
        per_reward = rewards if isinstance(rewards, dict) else {kinds[0]: rewards}
        per_action = actions if isinstance(actions, dict) else {kinds[0]: actions}
        for w, e in enumerate(lone):
            acts = {}
            for k in kinds:
                acts.update(zip(names(e, k), per_action[k][w], strict=True))
            o, r, term, trunc, infos = e.step(acts)
            for k in kinds:
                np.testing.assert_allclose(per_kind[k][w], np.stack([o[a] for a in names(e, k)]),
                                           rtol=1e-6, atol=1e-6)
                np.testing.assert_allclose(per_reward[k][w], [r[a] for a in names(e, k)],
                                           rtol=1e-5, atol=1e-6)
            assert bool(truncated[w]) == all(trunc.values()) == (t == 39)
            assert info["metrics"]["contacts"][w] == infos[e.possible_agents[0]]["metrics"][
                "contacts"]
    assert info["ended"].all()
    assert [m["paper_time"] for m in info["episode_metrics"]] == [
        e.sim.summary()["paper_time"] for e in lone]


def test_arrays_and_spaces():
    env = BatchedSwarmEnv("crossing", "both", n_worlds=4, n_robots=8, n_groups=4,
                          shape_control=True)
    obs, info = env.reset(seed=0)
    assert obs["robots"].shape == (4, 8, env.robot_layout.size)
    assert obs["groups"].shape == (4, 4, env.group_layout.size)
    assert obs["robots"].dtype == np.float32
    assert env.action_spaces["groups"].shape == (5,)
    assert info["metrics"]["cohesion"].shape == (4,)
    obs, rewards, terminated, truncated, info = env.step(_random(env, np.random.default_rng(0)))
    assert rewards["robots"].shape == (4, 8) and rewards["groups"].shape == (4, 4)
    assert info["reward_terms"]["robots"].shape == (4, 8, len(rw.ROBOT_TERMS))
    assert info["reward_terms"]["groups"].shape == (4, 4, len(rw.GROUP_TERMS))
    assert terminated.shape == truncated.shape == info["ended"].shape == (4,)
    assert info["episode_metrics"] == [None] * 4
    for kind in ("robots", "groups"):
        assert all(env.observation_spaces[kind].contains(o) for o in obs[kind].reshape(
            -1, obs[kind].shape[-1]))


def test_auto_reset_touches_only_the_worlds_that_ended():
    kwargs = {"n_robots": 10, "contact": "stall", "max_cycles": 12}
    auto = BatchedSwarmEnv("headon", "robots", n_worlds=2, auto_reset=True, **kwargs)
    plain = BatchedSwarmEnv("headon", "robots", n_worlds=2, **{**kwargs, "max_cycles": 99})
    rng = np.random.default_rng(2)
    for env in (auto, plain):
        env.reset(seed=0)
    actions = [_random(auto, rng) for _ in range(12)]
    for env in (auto, plain):
        for a in actions[:4]:
            env.step(a)
        env.reset(seed=[7], worlds=[1])  # world 1 is now 4 steps behind
    for a in actions[4:12]:
        out_auto = auto.step(a)
        out_plain = plain.step(a)
    # world 0 ended at its 12th step and started over; world 1 went on untouched
    obs, _, _, truncated, info = out_auto
    assert info["ended"].tolist() == [True, False] and truncated.tolist() == [True, False]
    np.testing.assert_array_equal(info["final_observation"][0], out_plain[0][0])
    np.testing.assert_array_equal(obs[1], out_plain[0][1])
    np.testing.assert_array_equal(info["final_observation"][1], obs[1])
    n = auto.n_robots
    np.testing.assert_array_equal(auto.sim.positions[n:], plain.sim.positions[n:])
    assert np.atleast_1d(auto.sim.t).tolist() == [0, 8]
    assert info["episode_metrics"][0]["steps"] == 12 and info["episode_metrics"][1] is None
    assert info["episode_seed"].tolist() == [0, 7]
    assert auto.episode_seeds.tolist() == [episode_seed(0, 1), 7]
    fresh = BatchedSwarmEnv("headon", "robots", n_worlds=1, **kwargs)
    first, _ = fresh.reset(seed=episode_seed(0, 1))
    np.testing.assert_array_equal(obs[0], first[0])


def test_seeding_gives_identical_runs_and_continues_the_chains():
    def run(seed):
        env = BatchedSwarmEnv("headon", "groups", n_worlds=3, auto_reset=True, n_robots=8,
                              max_cycles=6, seed=seed)
        out = [env.reset()[0]]
        rng = np.random.default_rng(4)
        for _ in range(15):
            obs, rewards, *_ = env.step(_random(env, rng))
            out += [obs, rewards]
        return out, env.episode_seeds.tolist()

    a, seeds_a = run(5)
    b, seeds_b = run(5)
    c, _ = run(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])
    assert seeds_a == seeds_b == [episode_seed(5 + w, 2) for w in range(3)]
    env = BatchedSwarmEnv("headon", "groups", n_worlds=2, n_robots=8)
    env.reset(seed=1)
    env.reset()  # no seed: each world continues its chain
    assert env.episode_seeds.tolist() == [episode_seed(1, 1), episode_seed(2, 1)]


def test_bad_actions_name_the_world_and_agent_and_change_nothing():
    env = BatchedSwarmEnv("headon", "both", n_worlds=3, n_robots=6)
    env.reset(seed=0)
    good = _random(env, np.random.default_rng(0))
    env.step(good)
    state = [_world_state(env.sim, w) for w in range(3)]
    bad = {k: v.copy() for k, v in good.items()}
    bad["robots"][2, 4, 1] = np.nan
    cases = [
        (bad, ValueError, r"robots action of world 2, robot_4 is not finite"),
        ({"robots": good["robots"], "groups": good["groups"][:, :1]}, ValueError,
         r"groups actions must have shape \(3, 2, 2\)"),
        ({"robots": good["robots"].astype(bool), "groups": good["groups"]}, TypeError,
         "numeric"),
        (good["robots"], TypeError, "dict of 'robots' and 'groups'"),
        ({"robots": good["robots"]}, TypeError, "dict of 'robots' and 'groups'"),
    ]
    inf = {k: v.copy() for k, v in good.items()}
    inf["groups"][1, 0, 0] = np.inf
    cases.append((inf, ValueError, r"groups action of world 1, group_0 is not finite"))
    for actions, error, match in cases:
        with pytest.raises(error, match=match):
            env.step(actions)
    for w in range(3):
        _same(_world_state(env.sim, w), state[w])
    one = BatchedSwarmEnv("headon", "robots", n_worlds=2, n_robots=6)
    with pytest.raises(RuntimeError, match="reset"):
        one.step(np.zeros((2, 6, 2)))
    with pytest.raises(ValueError, match="first reset starts every world"):
        one.reset(seed=0, worlds=[0])
    one.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 6, 2\)"):
        one.step(np.zeros((12, 2)))
    # out-of-range finite actions are clipped
    one.step(np.full((2, 6, 2), 9.0))
    with pytest.raises(ValueError, match="max_cycles"):
        one.max_cycles = 0
    with pytest.raises(ValueError, match="control"):
        BatchedSwarmEnv("headon", "swarm", n_worlds=2)


def test_scripted_policies_act_on_batches():
    from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy

    env = BatchedSwarmEnv("crossing", "both", n_worlds=3, n_robots=12, n_groups=4)
    obs, _ = env.reset(seed=0)
    lone = parallel_env("crossing", "both", n_robots=12, n_groups=4)
    for cls in (HierarchicalPolicy, LocalRepulsionPolicy):
        policy = cls.for_env(lone)
        robots = policy.act_robots(obs["robots"])
        groups = policy.act_groups(obs["groups"])
        assert robots.shape == (3, 12, 2) and groups.shape == (3, 4, 2)
        for w in range(3):
            np.testing.assert_array_equal(robots[w], policy.act_robots(obs["robots"][w]))
            np.testing.assert_array_equal(groups[w], policy.act_groups(obs["groups"][w]))
    env.step({"robots": robots.astype(np.float32), "groups": groups.astype(np.float32)})
