"""The scripted baselines act from the PettingZoo observations alone (docs/design.md
section 11).

Driven through the env, the observation-based policies reproduce the simulation's own
scripted levels (eq. (4) and eq. (5)-(7), or the flat comparison) as long as the
observations hold everything the controllers sum over: ``n_neighbors`` at least the
number of robots within the repulsion range of any robot, and ``n_nearby_groups >=
n_groups - 1``. The agreement is then limited only by the observations' float32
rounding. With the env's small defaults the policies are local, and still do the job.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from baselines import scripted
from baselines.scripted import (
    POLICIES,
    HierarchicalPolicy,
    LocalRepulsionPolicy,
    StraightGroupPolicy,
)
from swarm_envs import control, geometry
from swarm_envs import observations as obs_mod
from swarm_envs.env import parallel_env
from swarm_envs.sim import SwarmSim

CONTROLS = ("robots", "groups", "both")
SCENES = {
    "headon": {"n_robots": 20, "n_groups": 2},
    "crossing": {"n_robots": 20, "n_groups": 4},
}
#: Neighbour slots that hold every robot within the repulsion range in these scenes
#: (the largest count seen is 11).
FULL_K = 16
#: Steps, and the position tolerance (m), per policy. 300 steps for the hierarchical
#: policy take the groups into eq. (5)-(6)'s avoidance (from about step 200 on). The
#: tolerance is set by the float32 observations: relative errors of about 1e-7 in the
#: robot's place in its ellipse, through the wall's stiffness (k1 = 12 m/s^2 over a wall
#: of under a metre), give commands within about 1e-6 m/s^2 of the sim's; the largest
#: position gaps seen are 1.6e-6 m (eq. (4) robots, 300 steps) and 4e-8 m (flat robots).
RUNS = {
    HierarchicalPolicy: (300, 5e-6),
    StraightGroupPolicy: (200, 5e-6),
    LocalRepulsionPolicy: (200, 1e-6),
}


def _env(policy, scenario, control_mode, **kwargs):
    """An env whose scripted (uncontrolled) level is the policy's own controller."""
    return parallel_env(scenario, control_mode, robot_controller=policy.robot_controller,
                        group_controller=policy.group_controller, **kwargs)


def _drive(policy, scenario, control_mode, steps, seed=0, float64_actions=False):
    """Drive an env with the policy's dict actions (or, with ``float64_actions``, its
    float64 ``act_robots`` / ``act_groups`` rows) and a SwarmSim with its internal
    scripted levels from the same seed; returns the largest position and ellipse gaps,
    the largest neighbour count within the repulsion range, and whether eq. (5)-(6)'s
    deviation forces acted."""
    kwargs = SCENES[scenario]
    env = _env(policy, scenario, control_mode, n_neighbors=FULL_K,
               n_nearby_groups=kwargs["n_groups"] - 1, **kwargs)
    pol = policy.for_env(env)
    # (on the groups track the env's robot level releases robots outside their ellipse
    # at a wall, HierarchicalGains.release="walls"; none is, in these windows)
    sim = SwarmSim(scenario, robot_controller=policy.robot_controller,
                   group_controller=policy.group_controller, **kwargs)
    obs, _ = env.reset(seed=seed)
    pol.reset(seed)
    sim.reset(seed)
    gap = ellipse_gap = 0.0
    degree = 0
    deviated = False
    for _ in range(steps):
        pairs = env.sim.neighbor_pairs()
        if len(pairs):
            degree = max(degree, int(np.bincount(pairs.ravel()).max()))
        fg, _ = control.deviation_forces(sim.ellipses, sim.group_goals)
        deviated |= bool(np.abs(fg).max() > 0)
        if float64_actions:
            actions = {}
            if env.control != "groups":
                rows = pol.act_robots(np.stack([obs[a] for a in env.robot_agents]))
                actions.update(zip(env.robot_agents, rows, strict=True))
            if env.control != "robots":
                rows = pol.act_groups(np.stack([obs[a] for a in env.group_agents]))
                actions.update(zip(env.group_agents, rows, strict=True))
        else:
            actions = pol(obs)
        obs = env.step(actions)[0]
        sim.step()
        gap = max(gap, float(np.abs(env.sim.positions - sim.positions).max()))
        ellipse_gap = max(ellipse_gap, float(np.abs(env.sim.ellipses - sim.ellipses).max()))
    return gap, ellipse_gap, degree, deviated


# ------------------------------------------------------------ trajectory reproduction
@pytest.mark.parametrize("control_mode", CONTROLS)
@pytest.mark.parametrize("scenario", sorted(SCENES))
@pytest.mark.parametrize("policy", list(RUNS), ids=lambda p: p.name)
def test_policy_reproduces_the_sims_scripted_levels(policy, scenario, control_mode):
    """Env driven by the observation-based policy == SwarmSim with its own scripted
    levels (same seed), position for position."""
    steps, tol = RUNS[policy]
    gap, ellipse_gap, degree, deviated = _drive(policy, scenario, control_mode, steps)
    assert degree <= FULL_K  # the precondition: the observation held every neighbour
    assert gap < tol, f"positions differ by {gap:.2e} m"
    assert ellipse_gap < tol, f"ellipses differ by {ellipse_gap:.2e} m"
    if policy is HierarchicalPolicy:
        assert deviated  # the window covers the groups' avoidance of eq. (5)-(6)


class _Float64Numpy:
    """numpy, with ``float32`` meaning ``float64``: patched into the observations module,
    it makes the env's observations float64."""

    float32 = np.float64

    def __getattr__(self, name: str):
        return getattr(np, name)


@pytest.mark.parametrize("scenario", sorted(SCENES))
@pytest.mark.parametrize("policy", [HierarchicalPolicy, LocalRepulsionPolicy],
                         ids=lambda p: p.name)
def test_reconstruction_is_exact_with_float64_observations(policy, scenario, monkeypatch):
    """The gaps above are the observations' float32 rounding and nothing else: with
    float64 observations and actions, the trajectories agree to round-off."""
    monkeypatch.setattr(obs_mod, "np", _Float64Numpy())
    probe, _ = parallel_env(scenario, "both", **SCENES[scenario]).reset(seed=0)
    assert all(o.dtype == np.float64 for o in probe.values())  # the patch took
    steps = RUNS[policy][0]
    gap, ellipse_gap, _, _ = _drive(policy, scenario, "both", steps, float64_actions=True)
    assert gap < 1e-10 and ellipse_gap < 1e-10, (gap, ellipse_gap)


# ------------------------------------------------------------ single steps, random states
def _scramble(env, rng):
    """A random state: random robot motion for 30 steps, then the groups' ellipses
    moved over each other around a random robot, turned, resized and given random
    velocities (robots end up outside their own ellipse and inside others, ellipses
    intersect)."""
    env.reset(seed=int(rng.integers(10_000)))
    for _ in range(30):
        env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    sim = env.sim
    e = sim.ellipses.copy()
    g = len(e)
    anchor = sim.positions[rng.integers(sim.n_robots)]
    e[:, :2] = anchor + rng.normal(0, 1, (g, 2)) * e[:, 3:5].mean()
    e[:, 2] = rng.uniform(-np.pi, np.pi, g)
    e[:, 3:5] *= rng.uniform(0.7, 1.3, (g, 2))
    sim.ellipses = e
    sim.group_velocities = rng.normal(0, 0.5, (g, 2)) * sim.scenario.max_speed


def _normalised(u, scale):
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    return u / scale * np.minimum(1.0, scale / np.maximum(norm, 1e-300))


@pytest.mark.parametrize("policy", list(RUNS), ids=lambda p: p.name)
@pytest.mark.parametrize(("scenario", "model"), [("crossing", "holonomic"),
                                                 ("crossing", "unicycle"),
                                                 ("epuck", "kinematic")])
def test_single_step_actions_equal_the_sims_on_random_states(policy, scenario, model):
    """act_robots / act_groups == the sim's scripted commands divided by the action
    scale and norm-clipped at 1, on random states, for every robot model."""
    n, g = 24, 4
    env = _env(policy, scenario, "both", n_robots=n, n_groups=g, robot_model=model,
               n_neighbors=n - 1, n_nearby_groups=g - 1)
    pol = policy.for_env(env)
    rng = np.random.default_rng(7)
    seen = {"deviation": False, "outside_own": False, "inside_other": False,
            "repulsion": False}
    for _ in range(8):
        _scramble(env, rng)
        sim = env.sim
        points, _ = sim.control_points()
        gains = sim.settings.robot_gains[policy.robot_controller]
        # F_r acts between control points; the sim finds its pairs on the body centres,
        # which differ from the control points for the unicycle: give it the pairs of
        # the control points, as the observation's neighbours are
        pairs = cKDTree(points).query_pairs(gains.repulsion.delta + 2 * sim.radius,
                                            output_type="ndarray")
        u = sim.scripted_robot_actions(pairs=pairs, controller=policy.robot_controller)
        a = pol.act_robots(env.robot_observations())
        np.testing.assert_allclose(a, _normalised(u, env.robot_action_scale), atol=5e-6)
        ug = sim.scripted_group_actions(controller=policy.group_controller)
        ag = pol.act_groups(env.group_observations())
        np.testing.assert_allclose(ag, _normalised(ug, env.group_action_scale), atol=5e-6)
        assert np.linalg.norm(a, axis=1).max() <= 1 + 1e-12
        assert np.linalg.norm(ag, axis=1).max() <= 1 + 1e-12

        fg, _ = control.deviation_forces(sim.ellipses, sim.group_goals)
        seen["deviation"] |= bool(np.abs(fg).max() > 0)
        phi = geometry.radial_distance(points[:, None], sim.ellipses[None])  # (N, G)
        own = np.arange(g)[None] == sim.group_of[:, None]
        seen["outside_own"] |= bool((phi[own] > 0).any())
        seen["inside_other"] |= bool((phi[~own] < 0).any())
        rep = control.local_repulsion(points, pairs, sim.radius, gains.repulsion)
        seen["repulsion"] |= bool(np.abs(rep).max() > 0)
    assert all(seen.values()), seen  # the random states exercise every branch


def test_robot_commands_are_the_controllers_commands():
    """robot_commands / group_commands return the controllers' commands in physical
    units (before the models' caps), including with gain overrides."""
    env = parallel_env("crossing", "both", n_robots=20, n_groups=4, n_neighbors=19)
    overrides = {"k1": 20.0, "k2": 1.0, "relative_damping": False}
    pol = HierarchicalPolicy.for_env(env, hierarchical=overrides, group={"k3": 3.0})
    rng = np.random.default_rng(3)
    _scramble(env, rng)
    sim = env.sim
    hier = control.replace_gains(sim.hierarchical_gains, **overrides)
    np.testing.assert_allclose(pol.robot_commands(env.robot_observations()),
                               sim.scripted_robot_actions(gains=hier), atol=2e-5)
    group = control.replace_gains(sim.group_gains, k3=3.0)
    np.testing.assert_allclose(pol.group_commands(env.group_observations()),
                               sim.scripted_group_actions(gains=group), atol=2e-5)


# ------------------------------------------------------------ configuration
def test_scenario_constructor_matches_for_env():
    """A policy built from the scenario (gains, radius, model limits from the scenario)
    acts like one bound to an env of that scenario."""
    for model in ("holonomic", "kinematic", "unicycle"):
        kwargs = {"n_robots": 12, "n_groups": 4, "robot_model": model}
        env = parallel_env("crossing", "both", n_neighbors=11, **kwargs)
        env.reset(seed=1)
        bound = HierarchicalPolicy.for_env(env)
        built = HierarchicalPolicy("crossing", n_neighbors=11, **kwargs)
        assert built.robot_action_scale == env.robot_action_scale
        assert built.group_action_scale == env.group_action_scale
        ro, go = env.robot_observations(), env.group_observations()
        np.testing.assert_array_equal(built.act_robots(ro), bound.act_robots(ro))
        np.testing.assert_array_equal(built.act_groups(go), bound.act_groups(go))


def test_unbound_policy_and_bad_observations_raise():
    pol = HierarchicalPolicy()
    with pytest.raises(RuntimeError, match="for_env"):
        pol.act_robots(np.zeros((3, 91)))
    env = parallel_env("headon", "both", n_robots=4)
    pol = HierarchicalPolicy.for_env(env)
    with pytest.raises(ValueError, match="91"):
        pol.act_robots(np.zeros((3, 90)))
    with pytest.raises(ValueError, match="unknown agent"):
        pol({"drone_0": np.zeros(91)})
    with pytest.raises(ValueError, match="scenario"):
        HierarchicalPolicy(n_robots=4)


def test_for_env_warns_when_the_sensing_range_misses_repelling_neighbours():
    env = parallel_env("headon", "robots", n_robots=4, sensing_radius=0.5)
    with pytest.warns(UserWarning, match="sensing_radius"):
        HierarchicalPolicy.for_env(env)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        HierarchicalPolicy.for_env(parallel_env("headon", "robots", n_robots=4))


# ------------------------------------------------------------ the dict protocol
@pytest.mark.parametrize("control_mode", CONTROLS)
@pytest.mark.parametrize("policy", list(POLICIES.values()), ids=lambda p: p.name)
def test_dict_protocol_gives_every_agent_an_action_in_its_space(policy, control_mode):
    env = parallel_env("crossing", control_mode, n_robots=12, n_groups=4)
    pol = policy.for_env(env)
    obs, _ = env.reset(seed=0)
    assert pol.reset(seed=0) is None
    for _ in range(5):
        actions = pol(obs)
        assert list(actions) == list(obs) and set(actions) == set(env.agents)
        for agent, a in actions.items():
            assert a.dtype == np.float32
            assert env.action_space(agent).contains(a), (agent, a)
        robots = [a for a in obs if a.startswith("robot_")]
        if robots:
            rows = pol.act_robots(np.stack([obs[a] for a in robots]))
            np.testing.assert_array_equal(np.stack([actions[a] for a in robots]),
                                          rows.astype(np.float32))
        obs = env.step(actions)[0]


def test_dict_protocol_with_shape_control_keeps_the_shape():
    env = parallel_env("headon", "groups", n_robots=8, shape_control=True)
    pol = HierarchicalPolicy.for_env(env)
    obs, _ = env.reset(seed=0)
    actions = pol(obs)
    for agent, a in actions.items():
        assert a.shape == (5,) and env.action_space(agent).contains(a)
        assert np.all(a[2:] == 0)


# ------------------------------------------------------------ local policies do the job
@pytest.mark.parametrize(("scenario", "kwargs"), [
    ("headon", {"n_robots": 20}),
    ("crossing", {"n_robots": 40, "n_groups": 8}),
])
def test_hierarchical_policy_with_default_observations_completes(scenario, kwargs):
    """With the env's default K = 8 and M = 3 (fewer than the 7 other groups of the
    crossing) the observation-based hierarchical policy gets every robot past its
    checkpoint, and no robot touches one of another group."""
    env = parallel_env(scenario, "both", **kwargs)
    pol = HierarchicalPolicy.for_env(env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
        if next(iter(infos.values()))["metrics"]["passed_fraction"] >= 1.0:
            break
    summary = env.sim.summary()
    assert summary["n_not_passed"] == 0 and not summary["censored"]
    assert summary["intergroup_collisions"] == 0


def test_grouping_force_local_is_the_slot_controller_at_the_origin():
    rng = np.random.default_rng(5)
    n, s = 30, 4
    ellipses = np.column_stack([rng.uniform(-3, 3, (n * s, 2)), rng.uniform(-3, 3, n * s),
                                rng.uniform(0.5, 3.0, (n * s, 2))]).reshape(n, s, 5)
    own = np.zeros((n, s), dtype=bool)
    own[np.arange(n), rng.integers(0, s, n)] = True
    valid = rng.random((n, s)) < 0.8
    valid[own] = True
    gamma = rng.uniform(0.5, 5.0, (n, s))
    got = scripted.grouping_force_local(ellipses, own, valid, gamma, 12.0)
    want = control.grouping_force_slots(np.zeros((n, 2)), ellipses, np.argmax(own, axis=1),
                                        gamma, 12.0, valid)
    np.testing.assert_array_equal(got, want)
    own[0] = False
    with pytest.raises(ValueError, match="exactly one"):
        scripted.grouping_force_local(ellipses, own, valid, gamma, 12.0)
