"""The scripted policies apply the walls they observe (docs/design.md sections 5.7 and 11).

In the scenes with walls the simulation's scripted robots get the walls' share of F_r
(``RepulsionGains.walls``: ``control.wall_command`` from the scene); the observation face
of ``baselines.scripted`` gets the same term from the observed wall entries (the nearest
point of each solid within the sensing radius, W slots), through the same core
(``control.wall_command_nearest``). The two agree to the observations' float32 rounding
whenever the wall entries hold every solid within the term's range of a robot
(``delta + r`` for F_w, ``2 r`` for the removal of the push into a wall): at the env's
defaults (sensing radius ``delta + 2 r``, W = 4) in ``bottleneck``, ``corridor`` and
``cross_corridors``. They differ where a solid within that range is beyond the sensing
radius, or where more solids are that near than W slots hold (and where a robot touches
two solids whose normals are neither orthogonal nor opposite, which these scenes do not
have: the removal's order then matters).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from baselines import scripted
from baselines.scripted import HierarchicalPolicy, LocalRepulsionPolicy
from swarm_envs import control
from swarm_envs import observations as obs_mod
from swarm_envs.env import parallel_env
from swarm_envs.obstacles import StaticScene
from swarm_envs.scenarios import make_scenario

#: Small walled scenes whose robots reach the walls within a few dozen steps: a 2 m door
#: 3 m from the starts, a 2 m wide corridor 3 m from them, the + junction's arms as short
#: as its start areas allow.
SCENES = {
    "bottleneck": {"n_robots": 8, "distance": 6.0, "door_width": 2.0,
                   "wall_repulsion": True},
    "corridor": {"n_robots": 8, "corridor_length": 2.0, "corridor_width": 2.0},
    "cross_corridors": {"n_robots": 8, "n_groups": 4, "corridor_width": 3.0,
                        "arm_length": 3.5},
}
POLICIES = (HierarchicalPolicy, LocalRepulsionPolicy)
STEPS = 60
SEEDS = (0, 1)
#: Action tolerance: the observations' float32 rounding (the largest gap seen is 4.7e-6,
#: through F_w's stiffness near a wall); a wall term left out or misplaced is 1e-2 to 1.
TOL = 1e-5


def _env(policy, scenario, model, **kwargs):
    """A robots-track env of the scene whose scripted robot level is the policy's, every
    neighbour and every other group in the observations."""
    scene = SCENES[scenario]
    n, g = scene["n_robots"], scene.get("n_groups", 2)
    return parallel_env(scenario, "robots", robot_controller=policy.robot_controller,
                        group_controller=policy.group_controller, robot_model=model,
                        n_neighbors=n - 1, n_nearby_groups=g - 1, **{**scene, **kwargs})


def _normalised(u, scale):
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    return u / scale * np.minimum(1.0, scale / np.maximum(norm, 1e-300))


def _sim_actions(env, controller):
    """The sim's scripted robot actions (``scripted_robot_actions``) as env actions."""
    u = env.sim.scripted_robot_actions(controller=controller)
    return _normalised(u, env.robot_action_scale)


def _wall_activity(env, controller):
    """How many robots feel F_w, and how many lose a push into a wall they touch."""
    sim = env.sim
    points, _ = sim.control_points()
    gains = sim.settings.robot_gains[controller].repulsion
    scene = sim.world.scene
    force = control.wall_repulsion(points, scene, sim.radius, gains)
    plain = sim.scripted_robot_actions(
        controller=controller,
        gains=control.replace_gains(sim.settings.robot_gains[controller],
                                    repulsion={"walls": False}))
    removed = control.wall_command(points, plain, scene, sim.radius, gains) - plain - force
    return (int((np.abs(force).max(axis=1) > 0).sum()),
            int((np.abs(removed).max(axis=1) > 1e-9).sum()))


def _adversarial(rows, layout):
    """Actions that drive each robot into the nearest wall it sees, or towards its goal
    while it sees none: robots against the walls, where both wall terms act."""
    aim = layout.get(rows, "goal")
    if "walls" in layout:
        walls = layout.get(rows, "walls")
        aim = np.where(walls[:, 0, 2:3] > 0.5, walls[:, 0, 0:2], aim)
    return aim / np.maximum(np.linalg.norm(aim, axis=1, keepdims=True), 1e-9)


def _drive(policy, scenario, model, seed, steps=STEPS, **kwargs):
    """Drive the env's robots against the walls (``_adversarial``); at every step, the
    largest gap between the policy's actions from the observations and the sim's
    scripted ones, and the wall activity summed over the steps."""
    env = _env(policy, scenario, model, **kwargs)
    pol = policy.for_env(env)
    obs, _ = env.reset(seed=seed)
    gap = 0.0
    felt = removed = 0
    for _ in range(steps):
        rows = np.stack([obs[a] for a in env.robot_agents])
        a = pol.act_robots(rows)
        gap = max(gap, float(np.abs(a - _sim_actions(env, policy.robot_controller)).max()))
        f, r = _wall_activity(env, policy.robot_controller)
        felt, removed = felt + f, removed + r
        obs = env.step(dict(zip(env.robot_agents, _adversarial(rows, env.robot_layout),
                                strict=True)))[0]
    return gap, felt, removed


@pytest.mark.parametrize("model", ["holonomic", "unicycle"])
@pytest.mark.parametrize("scenario", sorted(SCENES))
@pytest.mark.parametrize("policy", POLICIES, ids=lambda p: p.name)
def test_actions_from_observations_equal_the_sims_in_scenes_with_walls(policy, scenario,
                                                                      model):
    """act_robots == the sim's scripted robot actions (walls included) at every state of
    an episode whose robots are driven against the walls, at the env's default sensing
    radius and W."""
    felt = removed = 0
    for seed in SEEDS:
        gap, f, r = _drive(policy, scenario, model, seed)
        assert gap < TOL, f"seed {seed}: actions differ by {gap:.2e}"
        felt, removed = felt + f, removed + r
    assert felt > 0  # F_w acted
    if scenario == "bottleneck":
        # the goals lie behind the wall: commands into it were cut (elsewhere the
        # removal is covered by test_the_observed_wall_term_is_the_scenes)
        assert removed > 0


def _observed_wall_command(policy, points, commands, scene, n_wall_points, sensing_radius):
    """The observation face's wall term (``_ObservedScene.wall_command``) on the float32
    wall entries of robots at ``points`` (``robot_wall_points``)."""
    layout = obs_mod.robot_layout(0, 0, n_wall_points)
    rows = np.zeros((len(points), layout.size), dtype=np.float32)
    entries = obs_mod.robot_wall_points(points, scene, n_wall_points, sensing_radius)
    rows[:, layout["walls"].slice] = entries.reshape(len(points), -1)
    observed = scripted._ObservedScene(layout, rows.astype(np.float64), policy.radius,
                                       True)
    return observed.wall_command(commands, policy.settings.gains.repulsion)


def _free_points(scene, arena, spacing):
    """Grid points of the arena outside every obstacle polygon (and inside the arena)."""
    x0, y0, x1, y1 = arena
    xs, ys = np.meshgrid(np.arange(x0, x1, spacing) + spacing / 2,
                         np.arange(y0, y1, spacing) + spacing / 2)
    points = np.column_stack([xs.ravel(), ys.ravel()])
    inside = np.zeros(len(points), dtype=bool)
    bounds = np.append(scene.solid_starts, len(scene.segments))
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        # a convex solid: inside where every edge's free-side normal points away
        side = np.einsum("nsk,sk->ns", points[:, None] - scene.segments[None, lo:hi, 0],
                         scene.normals[lo:hi])
        if hi - lo > 1:
            inside |= (side < 0).all(axis=1)
    return points[~inside]


@pytest.mark.parametrize("scenario", sorted(SCENES))
def test_the_observed_wall_term_is_the_scenes(scenario):
    """Random robots near the walls, random commands: the wall term from the observed
    entries == ``control.wall_command`` from the scene, the removal of pushes into
    walls included."""
    policy = HierarchicalPolicy(scenario, **SCENES[scenario])
    scene = StaticScene.from_scenario(policy.scenario)
    env = _env(HierarchicalPolicy, scenario, "holonomic")
    rng = np.random.default_rng(5)
    points = _free_points(scene, policy.scenario.arena, 0.05)
    dist = obs_mod.robot_wall_points(points, scene, 1, np.inf)[:, 0, 0:2]
    near = points[np.linalg.norm(dist, axis=1) < 1.2]
    near = near[rng.choice(len(near), 400, replace=False)]
    commands = rng.normal(0.0, 3.0, near.shape)
    want = control.wall_command(near, commands, scene, policy.radius,
                                policy.settings.gains.repulsion)
    got = _observed_wall_command(policy, near, commands, scene, env.observer.n_wall_points,
                                 env.observer.sensing_radius)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)
    force = control.wall_repulsion(near, scene, policy.radius,
                                   policy.settings.gains.repulsion)
    cut = np.abs(want - commands - force).max(axis=1) > 1e-9
    assert cut.sum() > 20 and (~cut).sum() > 20  # the removal acted, and not everywhere


@pytest.mark.parametrize("scenario", sorted(SCENES))
def test_the_default_observations_hold_every_solid_within_the_wall_terms_range(scenario):
    """At the env's defaults the observed entries hold every solid the wall terms act on
    (F_w within ``delta + r`` of a solid, the removal within ``2 r``): the sensing radius
    covers that range, and no free point of the leaderboard's v1 geometry of the scene
    has more solids within it than W."""
    from swarm_envs.leaderboard.suites import V1

    for config in [c for c in V1.configs
                   if c.scenario == scenario and c.kwargs.get("wall_repulsion") is True]:
        env = parallel_env(config.scenario, "robots", **config.kwargs)
        sim, observer = env.sim, env.observer
        for controller in ("hierarchical", "flat"):
            g = sim.settings.robot_gains[controller].repulsion
            reach = max(g.delta + sim.radius, 2.0 * sim.radius)
            assert g.walls and observer.sensing_radius >= reach, (controller, reach)
        scene = sim.world.scene
        points = _free_points(scene, sim.scenario.arena, 0.1)
        seen = obs_mod.robot_wall_points(points, scene, len(scene.solid_starts), reach)
        assert seen[..., 2].sum(axis=1).max() <= observer.n_wall_points


def test_the_observed_wall_term_differs_where_the_entries_miss_a_solid_in_range():
    """In a 1.2 m door both wall stubs lie within F_w's range (``delta + r``, 0.85 m) of
    robots 0.5 to 0.7 m from them: with W = 1, or a sensing radius (0.6 m) short of the
    farther stub, the observed wall term misses it; with W = 2 and the default radius
    it is the scene's."""
    policy = HierarchicalPolicy("bottleneck", n_robots=6, door_width=1.2,
                                wall_repulsion=True)
    scene = StaticScene.from_scenario(policy.scenario)
    points = np.array([[0.0, 0.1], [0.0, -0.1], [0.1, 0.05]])
    commands = np.zeros_like(points)
    g = policy.settings.gains.repulsion
    want = control.wall_command(points, commands, scene, policy.radius, g)
    assert np.abs(want).max() > 0.1
    full = _observed_wall_command(policy, points, commands, scene, 2, g.delta + 2 * 0.25)
    np.testing.assert_allclose(full, want, rtol=0, atol=1e-5)
    for w, radius in ((1, g.delta + 2 * 0.25), (2, 0.6)):
        short = _observed_wall_command(policy, points, commands, scene, w, radius)
        assert np.abs(short - want).max(axis=1).min() > 0.1, (w, radius)


@pytest.mark.parametrize("policy", POLICIES, ids=lambda p: p.name)
def test_without_wall_repulsion_or_wall_entries_the_policies_ignore_the_walls(policy):
    """``wall_repulsion=False`` (the v0 entry ``bottleneck-40x2``) or ``n_wall_points=0``:
    the policy's actions are those of the controller without the walls."""
    for kwargs, warns in (({"wall_repulsion": False}, False), ({"n_wall_points": 0}, True)):
        env = _env(policy, "bottleneck", "holonomic", **kwargs)
        obs, _ = env.reset(seed=0)
        for _ in range(STEPS):
            obs = env.step({a: _adversarial(obs[a][None], env.robot_layout)[0]
                            for a in env.robot_agents})[0]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            pol = policy.for_env(env)
        assert any("wall" in str(w.message) for w in caught) is warns
        rows = np.stack([obs[a] for a in env.robot_agents])
        gains = control.replace_gains(env.sim.settings.robot_gains[policy.robot_controller],
                                      repulsion={"walls": False})
        plain = env.sim.scripted_robot_actions(controller=policy.robot_controller,
                                               gains=gains)
        np.testing.assert_allclose(pol.act_robots(rows),
                                   _normalised(plain, env.robot_action_scale), atol=TOL)
        assert _wall_activity(env, policy.robot_controller)[0] > 0  # walls were near


def test_the_core_ignores_padding_and_the_order_of_solids_a_robot_does_not_touch_twice():
    """``wall_command_nearest`` on the scene's solids is ``wall_command``; slots of
    infinite distance (padding) add nothing, and reordering the slots changes nothing
    for robots within one radius of at most one solid."""
    sc = make_scenario("bottleneck", n_robots=6, wall_repulsion=True)
    scene = StaticScene.from_scenario(sc)
    g, r = sc.hierarchical.repulsion, sc.robot_radius
    rng = np.random.default_rng(2)
    points = _free_points(scene, sc.arena, 0.05)
    points = points[rng.choice(len(points), 2000, replace=False)]
    commands = rng.normal(0.0, 3.0, points.shape)
    dist, away = control._nearest_of_solids(points, scene)
    want = control.wall_command(points, commands, scene, r, g)
    np.testing.assert_array_equal(control.wall_command_nearest(commands, dist, away, r, g),
                                  want)
    k = dist.shape[1]
    perm = rng.permutation(k + 2)
    padded_dist = np.concatenate([dist, np.full((len(dist), 2), np.inf)], axis=1)[:, perm]
    padded_away = np.concatenate([away, np.zeros((len(dist), 2, 2))], axis=1)[:, perm]
    once = (dist < 2 * r).sum(axis=1) <= 1
    got = control.wall_command_nearest(commands, padded_dist, padded_away, r, g)
    np.testing.assert_allclose(got[once], want[once], rtol=0, atol=1e-12)
    touched = (dist < 2 * r).any(axis=1)
    assert (once & touched).sum() > 20 and not np.isnan(got).any()
