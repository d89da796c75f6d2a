"""``HierarchicalGains.release``: a robot outside its own ellipse feels no other group's
term of eq. (4), only the pull back into its own (docs/design.md section 4.5)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import SwarmSim, control, geometry
from swarm_envs.control import HierarchicalGains


@pytest.fixture(params=["batched", "within_reach"])
def grouping_path(request, monkeypatch):
    """Both evaluations of the grouping sum (every pair at once, or those within reach)."""
    monkeypatch.setattr(control, "_DENSE_MAX", 10**9 if request.param == "batched" else 0)
    return request.param


def _scene(seed: int, n: int = 300, g: int = 4):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-4.0, 4.0, (g, 2))
    ellipses = np.column_stack([centres, rng.uniform(-np.pi, np.pi, g),
                                rng.uniform(1.0, 3.0, g), rng.uniform(0.5, 2.0, g)])
    points = rng.uniform(-7.0, 7.0, (n, 2))
    own = rng.integers(0, g, n)
    return points, own, ellipses, control.group_gamma(ellipses, HierarchicalGains())


def _reference(points, own, ellipses, gamma, k1):
    """Robots inside their own border: the full sum; outside: their own group alone
    (``grouping_force`` over one group, robot by robot)."""
    full = control.grouping_force(points, own, ellipses, gamma, k1)
    phi = geometry.radial_distance(points, ellipses[own])
    out = full.copy()
    for i in np.flatnonzero(phi > 0.0):
        out[i] = control.grouping_force(points[i:i + 1], np.zeros(1, int),
                                        ellipses[own[i]:own[i] + 1], gamma[own[i]:own[i] + 1],
                                        k1)[0]
    return out, phi


@pytest.mark.parametrize("seed", range(4))
def test_released_robots_feel_only_their_own_group(seed: int, grouping_path: str) -> None:
    points, own, ellipses, gamma = _scene(seed)
    want, phi = _reference(points, own, ellipses, gamma, 12.0)
    got = control.grouping_force(points, own, ellipses, gamma, 12.0, release=True)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # the scene has robots outside their own ellipse that another group pushes
    default = control.grouping_force(points, own, ellipses, gamma, 12.0)
    changed = np.linalg.norm(got - default, axis=1) > 1e-6
    assert changed.any() and (phi[changed] > 0).all()


@pytest.mark.parametrize("seed", range(3))
def test_a_release_mask_releases_only_the_robots_it_marks(seed: int,
                                                          grouping_path: str) -> None:
    points, own, ellipses, gamma = _scene(seed)
    released = control.grouping_force(points, own, ellipses, gamma, 12.0, release=True)
    default = control.grouping_force(points, own, ellipses, gamma, 12.0)
    mask = np.random.default_rng(seed).random(len(points)) < 0.5
    got = control.grouping_force(points, own, ellipses, gamma, 12.0, release=mask)
    np.testing.assert_allclose(got[mask], released[mask], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[~mask], default[~mask], rtol=1e-12, atol=1e-12)
    with pytest.raises(TypeError, match="release must be a bool array"):
        control.grouping_force(points, own, ellipses, gamma, 12.0,
                               release=mask.astype(float))


def test_release_walls_releases_the_robots_near_a_wall_on_the_groups_track() -> None:
    # robots of crossing's group 0 moved to the right wall, outside their own ellipse,
    # with group 1's ellipse over them: release="walls" treats them as "external" does,
    # the robots far from the walls as release=False does
    sim = SwarmSim("crossing", n_robots=20, n_groups=4)
    sim.reset(0)
    xmax = sim.scenario.arena[2]
    pos = sim.positions.copy()
    mine = np.flatnonzero(sim.group_of == 0)
    pos[mine[:2]] = [[xmax - 1.2 * sim.radius, 0.0], [xmax - 1.2 * sim.radius, 1.0]]
    pos[mine[2:4]] = [[0.0, 0.0], [0.0, 1.0]]
    sim.world.reset(pos, sim.headings)
    e = sim.ellipses.copy()
    e[1] = [xmax - 1.0, 0.5, 0.0, 2.0, 2.0]
    e[2] = [0.5, 0.5, 0.0, 2.0, 2.0]
    sim.ellipses = e
    acts = {mode: sim.scripted_robot_actions(
        gains=HierarchicalGains(release=mode), external=True, walls=False)
        for mode in (False, "external", "walls")}
    near, far = mine[:2], mine[2:4]
    np.testing.assert_array_equal(acts["walls"][near], acts["external"][near])
    np.testing.assert_array_equal(acts["walls"][far], acts[False][far])
    assert not np.allclose(acts["external"][near], acts[False][near])
    assert not np.allclose(acts["external"][far], acts[False][far])
    # driven from inside (the scripted group level), "walls" releases nobody
    np.testing.assert_array_equal(
        sim.scripted_robot_actions(gains=HierarchicalGains(release="walls"), walls=False),
        sim.scripted_robot_actions(gains=HierarchicalGains(release=False), walls=False))


def test_the_slots_kernel_releases_alike() -> None:
    points, own, ellipses, gamma = _scene(11, n=200, g=3)
    n, g = len(points), len(ellipses)
    got = control.grouping_force_slots(points, np.broadcast_to(ellipses, (n, g, 5)), own,
                                       np.broadcast_to(gamma, (n, g)), 12.0, release=True)
    want, _ = _reference(points, own, ellipses, gamma, 12.0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_release_is_an_option_of_the_settings() -> None:
    sim = SwarmSim("crossing", n_robots=8, n_groups=4, hierarchical={"release": True})
    assert sim.settings.gains.release is True
    assert SwarmSim("crossing", n_robots=8, n_groups=4).settings.gains.release == "walls"
    gains = HierarchicalGains(release="walls")
    assert gains.releases(True) and not gains.releases(False)
    with pytest.raises(TypeError, match="release"):
        HierarchicalGains(release=1)
