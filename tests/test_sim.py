"""SwarmSim: shapes, action validation, external actions, determinism, every scenario end
to end with the scripted baselines, a qualitative paper result, and a long run."""

import math
import warnings

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy, StraightGroupPolicy
from swarm_envs import control, geometry
from swarm_envs.control import RepulsionGains
from swarm_envs.metrics import STEP_KEYS, SUMMARY_KEYS
from swarm_envs.scenarios import make_scenario
from swarm_envs.sim import ABSTRACTION_MARGIN_RADII, SimStep, SwarmSim, run_episode


def make(name="headon", seed=0, **kw):
    sim = SwarmSim(name, **kw)
    sim.reset(seed)
    return sim


def snapshot(sim):
    return {
        "positions": sim.positions.copy(),
        "velocities": sim.velocities.copy(),
        "headings": sim.headings.copy(),
        "ellipses": sim.ellipses.copy(),
        "group_velocities": sim.group_velocities.copy(),
        "t": sim.t,
        "steps": sim.tracker.steps,
    }


def assert_same_state(a, b):
    for key in a:
        assert np.array_equal(a[key], b[key]), key


# ------------------------------------------------------------------------ shapes and reset
def test_reset_and_step_shapes():
    """reset places N robots in G groups; a step returns a SimStep with every step metric
    and advances t by one."""
    sim = make("crossing", n_robots=10, n_groups=4)
    n, g = 10, 4
    assert sim.positions.shape == sim.velocities.shape == (n, 2)
    assert sim.headings.shape == (n,)
    assert sim.ellipses.shape == (g, 5) and sim.group_velocities.shape == (g, 2)
    assert np.array_equal(sim.group_velocities, np.zeros((g, 2)))
    assert sim.at_goal().shape == (n,) and sim.at_goal().dtype == bool
    assert sim.t == 0
    out = sim.step()
    assert isinstance(out, SimStep)
    assert set(out.metrics) == set(STEP_KEYS)
    assert all(isinstance(v, float) for v in out.metrics.values())
    assert out.terminated is False and out.truncated is False
    assert sim.t == 1
    assert set(sim.summary()) == set(SUMMARY_KEYS)
    r, ga = sim.scripted_robot_actions(), sim.scripted_group_actions()
    assert r.shape == (n, 2) and ga.shape == (g, 2)


def test_reset_starts_robots_at_rest_inside_their_own_ellipse():
    """After reset: at rest, every robot inside its own abstraction by r + margin."""
    sim = make("headon", n_robots=20, seed=3)
    assert np.array_equal(sim.velocities, np.zeros((20, 2)))
    phi = geometry.radial_distance(sim.positions, sim.ellipses[sim.group_of])
    assert np.all(phi < -ABSTRACTION_MARGIN_RADII * sim.radius + 1e-9)


def test_reset_restarts_the_episode():
    """A second reset with the same seed restores the first state and clears metrics."""
    sim = make("headon", n_robots=8, seed=5)
    first = snapshot(sim)
    for _ in range(30):
        sim.step()
    sim.reset(5)
    assert_same_state(first, snapshot(sim))
    assert sim.summary()["steps"] == 0


# ----------------------------------------------------------------------- action validation
N, G = 6, 2
GOOD_R = np.zeros((N, 2))
GOOD_G = np.zeros((G, 2))


def _with(value, row, col=0):
    a = np.zeros((N, 2))
    a[row, col] = value
    return a


BAD_ROBOT_ACTIONS = {
    "nan": (_with(np.nan, 3), ValueError),
    "inf": (_with(np.inf, 0, 1), ValueError),
    "-inf": (_with(-np.inf, 5), ValueError),
    "too_few_rows": (np.zeros((N - 1, 2)), ValueError),
    "too_many_columns": (np.zeros((N, 3)), ValueError),
    "flat": (np.zeros(2 * N), ValueError),
    "scalar": (0.0, ValueError),
    "strings": (np.full((N, 2), "a"), TypeError),
    "string_numbers": ([["1.0", "2.0"]] * N, TypeError),
    "complex": (np.zeros((N, 2), complex), TypeError),
    "objects": (np.full((N, 2), None), TypeError),
    "bools": (np.zeros((N, 2), bool), TypeError),
}


@pytest.mark.parametrize("key", sorted(BAD_ROBOT_ACTIONS))
def test_bad_robot_actions_raise_and_change_nothing(key):
    """NaN, infinity, wrong shapes and non-numeric dtypes are rejected naming
    robot_actions, before any state (robots, ellipses, t, metrics) changes."""
    value, error = BAD_ROBOT_ACTIONS[key]
    sim = make("headon", n_robots=N, seed=1)
    for _ in range(3):
        sim.step()
    before = snapshot(sim)
    with pytest.raises(error, match="robot_actions"):
        sim.step(value, GOOD_G)
    with pytest.raises(error, match="robot_actions"):
        sim.step(value)
    assert_same_state(before, snapshot(sim))


@pytest.mark.parametrize("value,error", [(np.array([[np.nan, 0.0], [0.0, 0.0]]), ValueError),
                                         (np.array([[0.0, 0.0], [np.inf, 0.0]]), ValueError),
                                         (np.zeros((3, 2)), ValueError),
                                         (np.full((G, 2), "x"), TypeError)])
def test_bad_group_actions_raise_and_change_nothing(value, error):
    """A bad group action fails the whole step, even with valid robot actions."""
    sim = make("headon", n_robots=N, seed=1)
    sim.step()
    before = snapshot(sim)
    with pytest.raises(error, match="group_actions"):
        sim.step(GOOD_R + 0.5, value)
    with pytest.raises(error, match="group_actions"):
        sim.step(group_actions=value)
    assert_same_state(before, snapshot(sim))


def test_integer_and_list_actions_are_accepted():
    """Integer arrays and nested lists are numeric actions."""
    a, b = make("headon", n_robots=N, seed=2), make("headon", n_robots=N, seed=2)
    a.step(np.ones((N, 2), dtype=int), [[0, 0], [0, 0]])
    b.step(np.ones((N, 2)), np.zeros((G, 2)))
    assert np.array_equal(a.positions, b.positions)


# ------------------------------------------------------------------------ external actions
def test_zero_group_actions_keep_the_ellipses_still():
    """External zero group accelerations from rest: the ellipses do not move while the
    robots run their scripted level."""
    sim = make("headon", n_robots=8, seed=0)
    e0 = sim.ellipses.copy()
    p0 = sim.positions.copy()
    for _ in range(40):
        sim.step(group_actions=np.zeros((2, 2)))
    assert np.array_equal(sim.ellipses, e0)
    assert np.array_equal(sim.group_velocities, np.zeros((2, 2)))
    assert not np.array_equal(sim.positions, p0)  # the robots did move
    # whereas the scripted group level moves them towards their goals
    scripted = make("headon", n_robots=8, seed=0)
    for _ in range(40):
        scripted.step()
    travel = scripted.ellipses[:, :2] - e0[:, :2]
    assert np.all(np.einsum("ij,ij->i", travel, scripted.group_goals - e0[:, :2]) > 0)


def test_external_group_actions_are_integrated():
    """A constant external group acceleration is integrated as integrate_groups says."""
    sim = make("headon", n_robots=8, seed=0)
    acc = np.array([[0.5, 0.2], [-0.1, 0.3]])
    e, v = sim.ellipses.copy(), sim.group_velocities.copy()
    for _ in range(10):
        sim.step(group_actions=acc)
        e, v = control.integrate_groups(e, v, acc, sim.group_max_speed, sim.dt,
                                        sim.group_gains.max_accel)
    np.testing.assert_allclose(sim.ellipses, e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.group_velocities, v, rtol=0, atol=1e-12)


def test_external_robot_accelerations_are_used_holonomic():
    """Holonomic robots from rest with u = (1, -0.5): v = u dt and q += v dt (free robots,
    nothing within reach)."""
    sim = make("headon", n_robots=N, seed=0)
    p0 = sim.positions.copy()
    u = np.tile([1.0, -0.5], (N, 1))
    sim.step(u)
    np.testing.assert_allclose(sim.velocities, u * sim.dt, rtol=1e-12)
    np.testing.assert_allclose(sim.positions, p0 + u * sim.dt**2, rtol=0, atol=1e-12)


def test_external_robot_velocities_are_used_kinematic():
    """Kinematic e-pucks: the robot action is the velocity, clipped at max_speed."""
    sim = make("epuck", n_robots=4, seed=0)
    p0 = sim.positions.copy()
    u = np.array([[0.05, 0.0], [0.0, -0.05], [0.03, 0.04], [3.0, 4.0]])
    sim.step(u)
    expected = u.copy()
    expected[3] = [0.6 * 0.13, 0.8 * 0.13]
    np.testing.assert_allclose(sim.velocities, expected, rtol=1e-12)
    np.testing.assert_allclose(sim.positions, p0 + expected * sim.dt, rtol=0, atol=1e-12)


def test_zero_robot_actions_hold_robots_still():
    """Holonomic robots at rest with zero commands stay exactly where they are."""
    sim = make("headon", n_robots=N, seed=0)
    p0 = sim.positions.copy()
    for _ in range(5):
        sim.step(np.zeros((N, 2)))
    assert np.array_equal(sim.positions, p0)


def test_zero_robot_actions_emit_no_warning():
    """Zero commands are ordinary input: no RuntimeWarning (e.g. under -W error), for
    every robot model."""
    for model in ("holonomic", "kinematic", "unicycle"):
        sim = make("headon", n_robots=N, seed=0, robot_model=model)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sim.step(np.zeros((N, 2)))


def test_step_before_reset_is_a_clear_error():
    """Stepping before the first reset raises RuntimeError naming reset."""
    sim = SwarmSim("headon", n_robots=4)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step()


# ------------------------------------------------------------------ constructor validation
def test_constructor_validation():
    """Unknown controllers, kwargs with a Scenario object, bad gain overrides."""
    with pytest.raises(ValueError, match="robot_controller"):
        SwarmSim("headon", robot_controller="orca")
    with pytest.raises(ValueError, match="group_controller"):
        SwarmSim("headon", group_controller="none")
    with pytest.raises(ValueError, match="n_robots"):
        SwarmSim(make_scenario("headon"), n_robots=4)
    with pytest.raises(ValueError, match="no_such_gain"):
        SwarmSim("headon", group={"no_such_gain": 1.0})
    with pytest.raises(TypeError, match="hierarchical"):
        SwarmSim("headon", hierarchical=control.FlatGains())
    with pytest.raises(ValueError, match="bogus"):
        SwarmSim("headon", bogus=3)
    with pytest.raises(ValueError, match="until"):
        run_episode(SwarmSim("headon", n_robots=4), 0, until="forever")


def test_gain_overrides_reach_the_controllers():
    """A dict override changes the sim's gains on top of the scenario's defaults."""
    sim = SwarmSim("headon", n_robots=4, group={"k3": 0.0, "speed_ratio": 0.5})
    assert sim.group_gains.k3 == 0.0
    assert sim.group_gains.k4 == sim.scenario.group.k4
    assert sim.group_max_speed == pytest.approx(0.5 * sim.scenario.max_speed)


# ---------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("contact", ["slide", "stall"])
def test_same_seed_same_trajectory(contact):
    """Two sims with one seed: identical positions after 200 steps (bit for bit); another
    seed gives another trajectory."""
    kw = {"n_robots": 20, "contact": contact}
    a, b, c = make(seed=11, **kw), make(seed=11, **kw), make(seed=12, **kw)
    for _ in range(200):
        ma, mb = a.step().metrics, b.step().metrics
        c.step()
        assert ma == mb
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)
    assert np.array_equal(a.ellipses, b.ellipses)
    assert not np.allclose(a.positions, c.positions)


@pytest.mark.parametrize("seed", [-3, 1.5, True, "a", np.bool_(False)])
def test_a_bad_seed_names_it_and_changes_nothing(seed):
    sim = make(seed=2, n_robots=6)
    sim.step()
    before = sim.positions.copy(), sim.ellipses.copy(), sim.t
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        sim.reset(seed)
    assert np.array_equal(sim.positions, before[0]) and np.array_equal(sim.ellipses, before[1])
    assert sim.t == before[2]
    sim.reset(np.int64(2))  # numpy integers are seeds
    assert np.array_equal(sim.positions, make(seed=2, n_robots=6).positions)


# ------------------------------------------------------------- every scenario, end to end
def _finite_summary(s):
    for key in ("paper_time", "makespan", "collisions", "intergroup_collisions", "steps",
                "overlap_integral", "cohesion", "smoothness", "stall_fraction",
                "success_rate", "collisions_per_robot_minute"):
        assert math.isfinite(s[key]), key


@pytest.mark.parametrize("policy", [HierarchicalPolicy, LocalRepulsionPolicy])
def test_every_scenario_runs_to_its_end(scenario_name, scenario_size, policy):
    """until="end": each registered scenario at its test size ends before max_cycles with
    every robot at its goal and every robot past its checkpoint; the summary is finite
    and consistent."""
    sim = policy().make_sim(scenario_name, **scenario_size)
    s = run_episode(sim, seed=0, until="end")
    _finite_summary(s)
    assert 0 < s["steps"] < sim.scenario.max_cycles
    assert s["success_rate"] == 1.0 and not s["makespan_censored"]
    assert s["makespan"] <= s["steps"]
    assert not s["censored"] and s["n_not_passed"] == 0
    assert 0 < s["paper_time"] <= s["makespan"]
    assert max(s["paper_time_per_group"]) == s["paper_time"]
    assert np.all(np.isfinite(sim.positions))
    assert np.all(sim.world.inside_arena(margin=sim.radius / 4))


@pytest.mark.parametrize("policy", [HierarchicalPolicy, LocalRepulsionPolicy])
@pytest.mark.parametrize("model,contact", [("unicycle", "slide"), ("holonomic", "stall"),
                                           ("unicycle", "stall")])
def test_reduced_max_cycles_truncates(policy, model, contact):
    """With max_cycles = 60 an episode is truncated at exactly 60 steps, censored, and
    still finite (other robot models and contact models)."""
    sim = policy().make_sim("headon", n_robots=8, robot_model=model, contact=contact,
                            max_cycles=60)
    sim.reset(0)
    for k in range(60):
        out = sim.step()
        assert out.truncated == (k == 59) and not out.terminated
    s = sim.summary()
    _finite_summary(s)
    assert s["steps"] == 60 and s["censored"] and s["paper_time"] == 60


def test_until_passed_stops_when_every_robot_has_passed():
    """until="passed" (the paper's time measure) stops at paper_time."""
    s = HierarchicalPolicy().run("headon", seed=0, n_robots=4)
    assert not s["censored"] and s["steps"] == s["paper_time"]


@pytest.mark.parametrize("policy", [HierarchicalPolicy, LocalRepulsionPolicy,
                                    StraightGroupPolicy])
def test_policy_act_equals_the_sims_scripted_actions(policy):
    """act(sim) returns (N, 2) robot and (G, 2) group actions equal to the sim's own
    scripted levels, along an episode."""
    pol = policy()
    sim = pol.make_sim("crossing", n_robots=12, n_groups=4)
    assert sim.robot_controller == pol.robot_controller
    assert sim.group_controller == pol.group_controller
    sim.reset(0)
    for k in range(120):
        if k % 20 == 0:
            r, g = pol.act(sim)
            assert r.shape == (12, 2) and g.shape == (4, 2)
            assert np.array_equal(r, sim.scripted_robot_actions())
            assert np.array_equal(g, sim.scripted_group_actions())
        sim.step()


def test_driving_the_sim_with_act_reproduces_the_scripted_episode():
    """sim.step(*policy.act(sim)) follows the same trajectory as sim.step()."""
    pol = HierarchicalPolicy()
    a, b = pol.make_sim("headon", n_robots=8), pol.make_sim("headon", n_robots=8)
    a.reset(1)
    b.reset(1)
    for _ in range(200):
        a.step()
        b.step(*pol.act(b))
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)


def test_min_clearance_is_the_true_minimum_gap():
    """summary()['min_clearance'] is the smallest surface gap of the episode, whatever
    the repulsion's sensing range."""
    sim = SwarmSim("headon", n_robots=20, robot_controller="flat",
                   flat={"repulsion": RepulsionGains(k_r=0.0, delta=0.01, cap=1.0)})
    sim.reset(0)
    true_min = math.inf
    for _ in range(600):
        sim.step()
        true_min = min(true_min, pdist(sim.positions).min() - 2 * sim.radius)
    assert true_min < 0
    assert sim.summary()["min_clearance"] == pytest.approx(true_min, abs=1e-9)


# ------------------------------------------------------------------ a paper result (Fig. 3)
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_headon_hierarchical_groups_never_touch(seed):
    """headon, 20 holonomic robots, slide contacts: with the hierarchical policy no robot
    touches a robot of the other group, and every robot passes its checkpoint within
    max_cycles."""
    s = HierarchicalPolicy().run("headon", seed=seed, n_robots=20, robot_model="holonomic",
                                 contact="slide")
    assert not s["censored"] and s["n_not_passed"] == 0
    assert s["paper_time"] < make_scenario("headon").max_cycles
    assert s["intergroup_collisions"] == 0


def test_headon_flat_baseline_does_mix_the_groups():
    """The contrast that makes the result meaningful: the flat baseline's groups touch."""
    s = LocalRepulsionPolicy().run("headon", seed=0, n_robots=20)
    assert not s["censored"]
    assert s["intergroup_collisions"] > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_epuck_hierarchical_groups_keep_together_and_never_touch(seed):
    """The paper's e-puck experiment (Fig. 8): robots stay in their ellipse (cohesion
    >= 0.9) and never touch the other group."""
    s = HierarchicalPolicy().run("epuck", seed=seed, until="end")
    assert s["success_rate"] == 1.0
    assert s["cohesion"] >= 0.9 and s["intergroup_collisions"] == 0


def test_groups_sharing_a_goal_come_to_rest():
    """R_g = 0 near the goal: groups that share a goal stop instead of circling."""
    sim = HierarchicalPolicy().make_sim("shared_goal", max_cycles=10**6)
    sim.reset(0)
    speeds = []
    for _ in range(1500):
        sim.step()
        speeds.append(np.linalg.norm(sim.group_velocities, axis=1).max())
    assert max(speeds[-300:]) < 0.05


# ----------------------------------------------------------------------------- long runs
def _check_inside(sim):
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))
    assert np.all(np.isfinite(sim.ellipses)) and np.all(np.isfinite(sim.group_velocities))
    xmin, ymin, xmax, ymax = sim.scenario.arena
    r = sim.radius
    x, y = sim.positions[:, 0], sim.positions[:, 1]
    tol = r / 4  # an impact may dent a wall by up to ~r/8 for a moment
    assert np.all((x >= xmin + r - tol) & (x <= xmax - r + tol))
    assert np.all((y >= ymin + r - tol) & (y <= ymax - r + tol))


def _long_run(sim, steps, scripted, random, seed, recover):
    """Alternate blocks of scripted steps and of random bounded actions: per robot a
    random drift for the block plus noise, clipped at twice the robots' limits (so robots
    are driven into walls and each other, and the models' clipping is exercised), and
    random group accelerations. With ``recover``, every robot is back at its goal at the
    end of each scripted block."""
    rng = np.random.default_rng(seed)
    limit = 2 * sim.model.max_speed if not sim.damping else 2 * sim.model.max_accel
    n, g = sim.n_robots, sim.n_groups
    period = scripted + random
    for k in range(steps):
        phase = k % period
        if phase == scripted:
            drift = rng.uniform(-limit, limit, (n, 2))
        if phase >= scripted:
            u = np.clip(drift + rng.uniform(-limit, limit, (n, 2)), -limit, limit)
            sim.step(u, rng.uniform(-4.0, 4.0, (g, 2)))
        else:
            out = sim.step()
            if recover and phase == scripted - 1:
                assert out.metrics["at_goal_fraction"] == 1.0, k
        if k % 100 == 99:
            _check_inside(sim)
    assert sim.t == steps


def test_long_run_epuck_stays_finite_and_inside_the_arena():
    """30,000 steps of 4 e-pucks (a 2.7 x 1.1 m arena, walls hit often), alternating
    1,000 steps of the scripted controllers and 1,000 of random bounded actions: finite,
    inside the arena, and back at the goals after every scripted block (15 of each)."""
    sim = make("epuck", n_robots=4, seed=0, max_cycles=10**6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no overflow, no invalid value
        _long_run(sim, 30_000, 1000, 1000, seed=0, recover=True)
    s = sim.summary()
    assert s["steps"] == 30_000 and math.isfinite(s["smoothness"])


@pytest.mark.parametrize("contact", ["slide", "stall"])
def test_random_actions_holonomic_stay_inside(contact):
    """6,000 steps of holonomic head-on robots under mixed scripted and random bounded
    actions in both contact models: finite and inside the arena (and, with sliding
    contacts, back at the goals after every scripted block)."""
    sim = make("headon", n_robots=6, seed=1, contact=contact, distance=8.0,
               max_cycles=10**6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        _long_run(sim, 6_000, 600, 400, seed=1, recover=contact == "slide")


# ------------------------------------------------------- fast per-step paths vs reference
def _reference_measure(sim, tracker, result, pairs):
    """The step's metrics as ``SwarmSim._measure`` computed them before the speed work:
    public geometry and metrics functions, the validated ``MetricsTracker.update``."""
    from swarm_envs.metrics import checkpoint_passed

    pos = sim.world.positions
    at_goal = geometry.radial_distance(pos, sim.goal_regions[sim.group_of]) < 0
    candidates = np.vstack([pairs.reshape(-1, 2), result.contact_pairs.reshape(-1, 2)])
    if len(candidates):
        gaps = (np.linalg.norm(pos[candidates[:, 0]] - pos[candidates[:, 1]], axis=1)
                - 2 * sim.radius)
        clearance = float(gaps.min())
    else:
        clearance = float("inf")
    area = 0.0
    if sim.n_groups > 1:
        i, k = np.triu_indices(sim.n_groups, k=1)
        a, b = sim.ellipses[i], sim.ellipses[k]
        close = geometry.bounding_circles_overlap(a, b)
        if close.any():
            area = float(geometry.overlap_area_batched(a[close], b[close]).sum())
    return at_goal, tracker.update(
        positions=pos, velocities=sim.world.velocities,
        passed=checkpoint_passed(pos, sim._checkpoint_origin, sim._checkpoint_direction,
                                 sim._checkpoint_distance),
        at_goal=at_goal,
        inside_own=geometry.radial_distance(pos, sim.ellipses[sim.group_of]) < 0,
        contact_pairs=result.contact_pairs, stalled=result.stalled, overlap_area=area,
        clearance=clearance)


@pytest.mark.parametrize(("name", "kw"), [
    ("headon", {"n_robots": 24}),
    ("headon", {"n_robots": 24, "contact": "stall"}),
    ("crossing", {"n_robots": 16, "n_groups": 4, "robot_model": "unicycle"}),
    ("shared_goal", {"n_robots": 12, "n_groups": 3, "robot_model": "kinematic"}),
    ("scale", {"n_robots": 64, "n_groups": 8}),
    ("shared_goal", {"n_robots": 2, "n_groups": 2}),  # one robot per group
])
def test_measure_matches_the_reference_implementation(name, kw):
    from swarm_envs.metrics import MetricsTracker

    sim = make(name, seed=3, **kw)
    ref = MetricsTracker(sim.group_of, sim.n_groups, sim.dt, sim.scenario.max_speed,
                         sim.radius)
    rng = np.random.default_rng(0)
    for t in range(60):
        # strong random group pushes drive groups into each other (contacts, overlaps)
        pairs = sim.neighbor_pairs()
        out = sim.step(group_actions=rng.uniform(-3, 3, (sim.n_groups, 2)) if t % 2 else None)
        at_goal, want = _reference_measure(sim, ref, sim.last_world_step, pairs)
        np.testing.assert_array_equal(sim.last_at_goal, at_goal)
        assert out.metrics.keys() == want.keys()
        for key, value in want.items():
            assert out.metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    got, want = sim.summary(), ref.summary()
    for key, value in want.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(got[key]), key
        else:
            assert got[key] == pytest.approx(value, rel=1e-12), key


def test_inside_test_matches_the_radial_distance():
    from swarm_envs.sim import _fill_ellipse_columns, _inside_columns

    rng = np.random.default_rng(1)
    ellipses = np.column_stack([rng.uniform(-5, 5, (7, 2)), rng.uniform(-4, 4, 7),
                                rng.uniform(0.2, 3, (7, 2))])
    group = rng.integers(0, 7, 5000)
    points = ellipses[group, :2] + rng.normal(0, 2.0, (5000, 2))
    points[:7] = ellipses[:7, :2]                                   # the centres
    points[7:14] = ellipses[:7, :2] + rng.uniform(-1e-300, 1e-300, (7, 2))
    group[:14] = np.tile(np.arange(7), 2)
    want = geometry.radial_distance(points, ellipses[group]) < 0
    table = np.empty((6, 7))
    _fill_ellipse_columns(table, ellipses)
    got = _inside_columns(points, table.take(group, axis=1))
    np.testing.assert_array_equal(got, want)
    assert got[:14].all()


def test_min_gap_matches_norms_and_handles_empty_lists():
    sim = make("headon", n_robots=30)
    pos = sim.positions
    rng = np.random.default_rng(2)
    a = np.sort(rng.integers(0, 30, (40, 2)), axis=1)
    a = a[a[:, 0] != a[:, 1]]
    b = a[:5]
    want = float((np.linalg.norm(pos[a[:, 0]] - pos[a[:, 1]], axis=1) - 2 * sim.radius).min())
    assert sim._min_gaps(pos, a, b).tolist() == [want]
    assert sim._min_gaps(pos, np.empty((0, 2), int), b).tolist() == [float(
        (np.linalg.norm(pos[b[:, 0]] - pos[b[:, 1]], axis=1) - 2 * sim.radius).min())]
    assert sim._min_gaps(pos, np.empty((0, 2), int), np.empty((0, 2), int)).tolist() == [
        math.inf]


def test_neighbor_pairs_are_searched_once_per_state_and_read_only():
    sim = make("headon", n_robots=40, robot_model="unicycle")
    cached = sim.neighbor_pairs()
    assert cached is sim.neighbor_pairs() and not cached.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        cached[:] = -1
    reach = sim.sensing_range
    points = sim.model.control_points(sim.positions, sim.headings)
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    want = np.argwhere(np.triu(d < reach, k=1))
    np.testing.assert_array_equal(cached, want)
    sim.step()
    assert sim.neighbor_pairs() is not cached
    points = sim.model.control_points(sim.positions, sim.headings)
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.testing.assert_array_equal(sim.neighbor_pairs(), np.argwhere(np.triu(d < reach, k=1)))
    other = sim.neighbor_pairs(delta=0.05)
    assert len(other) <= len(sim.neighbor_pairs())
    before = sim.neighbor_pairs()
    sim.reset(1)
    assert sim.neighbor_pairs() is not before


def test_fused_inside_tests_match_the_separate_ones():
    from swarm_envs.sim import _fill_ellipse_columns, _inside_columns

    for name, kw in (("headon", {"n_robots": 30}), ("scale", {"n_robots": 80, "n_groups": 8})):
        sim = make(name, seed=4, **kw)
        rng = np.random.default_rng(1)
        for _ in range(5):
            sim.step(group_actions=rng.uniform(-3, 3, (sim.n_groups, 2)))
            pos = sim.positions
            both = sim._inside_own_and_goal(pos)
            table = np.empty((6, sim.n_groups))
            _fill_ellipse_columns(table, sim.ellipses)
            own = _inside_columns(pos, table.take(sim.group_of, axis=1))
            np.testing.assert_array_equal(both[0], own)
            np.testing.assert_array_equal(both[1], sim.at_goal())
        # the goal regions change identity at reset: the table follows
        sim.goal_regions = sim.goal_regions.copy()
        sim.goal_regions[:, :2] = sim.positions[:sim.n_groups]
        np.testing.assert_array_equal(sim._inside_own_and_goal(sim.positions)[1],
                                      sim.at_goal())


def test_overlap_area_sums_the_pairs_whose_bounding_circles_meet():
    """The overlap metric is the sum of geometry's areas over the group pairs whose
    bounding circles meet, near their tangency too, and keeps the pairs' areas for the
    groups' rewards."""
    sim = make("headon", n_robots=10)
    rng = np.random.default_rng(3)
    for _ in range(300):
        e = np.column_stack([rng.uniform(-3, 3, (2, 2)), rng.uniform(-4, 4, 2),
                             rng.uniform(0.2, 2, (2, 2))])
        if rng.random() < 0.5:
            # the second centre at the bounding circles' reach, within rounding
            reach = e[0, 3:].max() + e[1, 3:].max()
            angle = rng.uniform(-np.pi, np.pi)
            scale = 1.0 + rng.choice([-2e-9, -1e-9, 0.0, 1e-9, 2e-9, 1e-12])
            e[1, :2] = e[0, :2] + reach * scale * np.array([np.cos(angle), np.sin(angle)])
        sim.ellipses = e
        close = bool(geometry.bounding_circles_overlap(e[0], e[1]))
        want = float(geometry.overlap_area_batched(e[:1], e[1:])[0]) if close else 0.0
        total, pair_areas = sim._overlap()
        assert total.tolist() == [want] and pair_areas.tolist() == [want]
    # a NaN semi-axis counts as apart, as in bounding_circles_overlap
    e = np.array([[0.0, 0.0, 0.0, 1.0, np.nan], [0.5, 0.0, 0.0, 1.0, 1.0]])
    sim.ellipses = e
    assert sim._overlap()[0].tolist() == [0.0]
    assert not geometry.bounding_circles_overlap(e[0], e[1])




def test_a_sim_too_large_for_memory_is_refused_up_front(monkeypatch):
    """The memory estimate (BYTES_PER_ROBOT a robot) against the memory available
    refuses a sim before anything is allocated, naming the robots and worlds; a sim
    that fits is built as before."""
    from swarm_envs import sim as sim_mod

    monkeypatch.setattr(sim_mod, "available_memory", lambda: 16 * 2**30)  # 16 GiB
    with pytest.raises(ValueError, match=r"10,000,000 \* 1 = 10,000,000 robots would need "
                                         r"about 46\.6 GiB .* than the 16\.0 GiB available"):
        SwarmSim("scale", n_robots=10**7)
    with pytest.raises(ValueError, match=r"n_robots \* n_worlds = 1,000 \* 4,000 "):
        SwarmSim("scale", n_robots=1000, n_worlds=4000)
    monkeypatch.setattr(sim_mod, "available_memory", lambda: 48 * sim_mod.BYTES_PER_ROBOT)
    with pytest.raises(ValueError, match="robots would need"):
        SwarmSim("headon", n_robots=49)
    SwarmSim("headon", n_robots=48).reset(0)
    monkeypatch.setattr(sim_mod, "available_memory", lambda: None)  # unknown: no limit
    SwarmSim("headon", n_robots=49)


def test_available_memory_is_a_positive_byte_count():
    from swarm_envs.sim import available_memory

    have = available_memory()
    assert have is None or (isinstance(have, int) and have > 2**20)
