"""The groups track cannot leave the arena (docs/design.md section 5.5): the projection of
``control.confine_groups`` and the sim under group actions that push outwards."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import SwarmSim, control, geometry
from swarm_envs.control import HierarchicalGains

ARENA = (-10.0, -5.0, 10.0, 5.0)


def _bbox_half_widths(ellipse: np.ndarray) -> np.ndarray:
    """Half-widths of the bounding box from many border points (an independent reference
    for ``ellipse_half_extents``)."""
    border = geometry.Ellipse.from_array(ellipse).boundary(20000)
    return (border.max(axis=0) - border.min(axis=0)) / 2.0


@pytest.mark.parametrize("theta", [0.0, 0.3, np.pi / 2, -1.2, 2.5])
def test_half_extents_match_the_border(theta: float) -> None:
    e = np.array([[1.0, -2.0, theta, 3.0, 1.2]])
    np.testing.assert_allclose(control.ellipse_half_extents(e)[0], _bbox_half_widths(e[0]),
                               rtol=1e-6)


def test_groups_well_inside_are_returned_as_they_were() -> None:
    e = np.array([[0.0, 0.0, 0.4, 2.0, 1.0], [5.0, 1.0, 0.0, 1.0, 1.0]])
    v = np.array([[1.0, -0.5], [-2.0, 3.0]])
    out_e, out_v = control.confine_groups(e, v, ARENA, margin=0.25)
    assert out_e is e and out_v is v


def test_a_group_past_a_wall_is_squashed_against_it() -> None:
    # group 0 reaches 1.5 m past the right wall moving out and up; group 1 reaches 1.8 m
    # past the bottom wall (its long axis upright) moving back in; group 2 inside
    e = np.array([[9.5, 0.0, 0.0, 2.0, 1.0], [0.0, -4.8, np.pi / 2, 2.0, 1.5],
                  [0.0, 0.0, 0.0, 1.0, 1.0]])
    v = np.array([[0.8, 0.3], [-0.2, 0.5], [0.1, 0.1]])
    margin = 0.25
    out_e, out_v = control.confine_groups(e, v, ARENA, margin)
    # group 0: its centre may stay 1 m (half its 2 m half-width) from the wall's margin,
    # so it moves back to 8.75 and is squashed to the 1 m left along x
    np.testing.assert_allclose(out_e[0], [10.0 - margin - 1.0, 0.0, 0.0, 1.0, 1.0])
    # group 1: centred 1 m above the margin and squashed along y, where its axis s lies
    # (theta = pi/2): s halves, t (along x) stays
    np.testing.assert_allclose(out_e[1], [0.0, -5.0 + margin + 1.0, np.pi / 2, 1.0, 1.5],
                               atol=1e-12)
    np.testing.assert_array_equal(out_e[2], e[2])
    # the outward component is gone where the centre was held, the rest kept (group 1
    # was already moving back in)
    np.testing.assert_array_equal(out_v, [[0.0, 0.3], [-0.2, 0.5], [0.1, 0.1]])
    # the inputs are untouched
    assert e[0, 0] == 9.5 and v[0, 0] == 0.8


def test_a_group_squashed_less_than_the_floor_keeps_its_centre() -> None:
    # 0.5 m past the wall: squashed along x by 1.5 / 2, centre and velocity unchanged
    e = np.array([[8.25, 1.0, 0.0, 2.0, 1.0]])
    v = np.array([[0.4, -0.1]])
    out_e, out_v = control.confine_groups(e, v, ARENA, margin=0.25)
    np.testing.assert_allclose(out_e[0], [8.25, 1.0, 0.0, 1.5, 1.0])
    np.testing.assert_array_equal(out_v, v)


@pytest.mark.parametrize("theta", [0.0, 0.3, 0.7, np.pi / 2, -1.2, 2.5])
@pytest.mark.parametrize("centre", [(12.0, 6.0), (9.0, 0.0), (-9.5, -4.5), (0.0, 4.9)])
def test_a_confined_group_lies_inside_and_touches_the_wall(theta: float,
                                                           centre: tuple) -> None:
    e = np.array([[*centre, theta, 3.0, 1.0]])
    out_e, _ = control.confine_groups(e, np.zeros((1, 2)), ARENA, margin=0.25)
    border = geometry.Ellipse.from_array(out_e[0]).boundary(20000)
    lo, hi = np.array(ARENA[:2]) + 0.25, np.array(ARENA[2:]) - 0.25
    assert (border >= lo - 1e-6).all() and (border <= hi + 1e-6).all()
    touches = np.isclose(border.min(axis=0), lo, atol=1e-5) | np.isclose(
        border.max(axis=0), hi, atol=1e-5)
    assert touches.any()
    # squashed to no less than confine_squash's default, 0.5, of each half-extent
    ratio = _bbox_half_widths(out_e[0]) / _bbox_half_widths(e[0])
    assert (ratio >= 0.5 - 1e-6).all() and (ratio <= 1 + 1e-6).all()


def test_a_group_wider_than_the_arena_is_centred_and_squashed_to_fit() -> None:
    # 11 m tall in an arena 10 m tall: even squashed to half it is centred on y
    e = np.array([[9.0, 4.0, 0.0, 2.0, 11.0]])
    v = np.array([[0.5, 0.5]])
    out_e, out_v = control.confine_groups(e, v, ARENA, margin=0.25)
    np.testing.assert_allclose(out_e[0], [10.0 - 0.25 - 1.0, 0.0, 0.0, 1.0, 4.75])
    np.testing.assert_array_equal(out_v, [[0.0, 0.0]])


def test_squash_ellipses_maps_the_border_onto_the_border() -> None:
    # the squashed ellipse of geometry.squash_ellipses holds exactly the scaled border
    rng = np.random.default_rng(0)
    for _ in range(200):
        e = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-4, 4), *rng.uniform(0.3, 5, 2)])
        k = rng.uniform(0.2, 1.5, 2)
        border = geometry.Ellipse.from_array(e).boundary(400)
        out = geometry.squash_ellipses(e, k)
        phi = geometry.radial_distance(e[:2] + (border - e[:2]) * k, out)
        np.testing.assert_allclose(phi, 0.0, atol=1e-9)
        assert abs(out[2] - e[2]) <= np.pi / 4 + 1e-12
        np.testing.assert_allclose(out[3] * out[4], e[3] * e[4] * k[0] * k[1])
    with pytest.raises(ValueError, match="factors"):
        geometry.squash_ellipses(e, [0.0, 1.0])


def test_the_sim_keeps_the_free_shape_and_a_group_leaving_the_wall_regains_it() -> None:
    sim = SwarmSim("headon", n_robots=20)
    sim.reset(3)
    start = sim.ellipses.copy()
    for _ in range(200):
        sim.step(group_actions=_outward(sim, 0))
    squashed = ~np.isclose(sim.ellipses[:, 3:], sim.free_ellipses[:, 3:]).all(axis=1)
    assert squashed.any()
    np.testing.assert_array_equal(sim.free_ellipses[:, 2:], start[:, 2:])
    np.testing.assert_array_equal(sim.free_ellipses[:, :2], sim.ellipses[:, :2])
    for _ in range(300):
        sim.step(group_actions=-_outward(sim, 0))
    np.testing.assert_array_equal(sim.ellipses, sim.free_ellipses)
    np.testing.assert_array_equal(sim.ellipses[:, 2:], start[:, 2:])


def _outward(sim: SwarmSim, step: int) -> np.ndarray:
    """Group accelerations far beyond the cap that push each group out: away from the
    arena's centre, towards its nearest corner every other 50 steps."""
    xmin, ymin, xmax, ymax = sim.scenario.arena
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    d = sim.ellipses[:, :2] - centre
    if (step // 50) % 2:
        d = np.sign(d) + (d == 0)
    return 100.0 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


@pytest.mark.parametrize("shape", [False, True])
@pytest.mark.parametrize("name, kwargs", [
    ("headon", {"n_robots": 20}),
    ("crossing", {"n_robots": 8, "n_groups": 4}),
])
def test_groups_pushed_outwards_every_step_stay_in_the_arena(name: str, kwargs: dict,
                                                             shape: bool) -> None:
    sim = SwarmSim(name, n_worlds=2, **kwargs)
    sim.reset(3)
    xmin, ymin, xmax, ymax = sim.scenario.arena
    lo, hi = np.array([xmin, ymin]), np.array([xmax, ymax])
    touched = np.zeros(len(sim.ellipses), dtype=bool)
    # shape actions that turn every group and stretch it as far as allowed
    grow = np.tile([1.0, 1.0, 1.0], (len(sim.ellipses), 1)) if shape else None
    for step in range(300):
        sim.step(group_actions=_outward(sim, step), shape_actions=grow)
        e = sim.ellipses
        half = control.ellipse_half_extents(e) + sim.radius
        centre = e[:, :2]
        assert ((centre >= lo) & (centre <= hi)).all(), f"step {step}: a centre is outside"
        tol = 1e-9
        inside = (centre - half >= lo - tol) & (centre + half <= hi + tol)
        assert inside.all(), f"step {step}: an ellipse reaches past the walls"
        touched |= np.isclose(centre - half, lo).any(axis=1) | np.isclose(centre + half,
                                                                          hi).any(axis=1)
    assert touched.all()  # every group was driven onto the walls


def test_confine_never_lets_the_groups_leave() -> None:
    sim = SwarmSim("headon", n_robots=20, group={"confine": "never"})
    sim.reset(3)
    xmax = sim.scenario.arena[2]
    for _ in range(400):
        sim.step(group_actions=_outward(sim, 0))
    assert sim.ellipses[:, 0].max() > xmax


def _farthest_past_the_walls(sim: SwarmSim, steps: int) -> float:
    """How far (m) any ellipse reached past the arena's walls over ``steps`` scripted
    steps."""
    xmin, ymin, xmax, ymax = sim.scenario.arena
    lo, hi = np.array([xmin, ymin]), np.array([xmax, ymax])
    worst = -np.inf
    for _ in range(steps):
        sim.step()
        half = control.ellipse_half_extents(sim.ellipses)
        centre = sim.ellipses[:, :2]
        worst = max(worst, float(np.max(np.maximum(lo - (centre - half),
                                                   centre + half - hi))))
    return worst


def test_the_scripted_group_level_is_confined_only_when_asked() -> None:
    # bottleneck's scripted groups swerve past the side walls; by default only the
    # groups track is confined, so the scripted trajectories are the paper's method's
    # (40 robots, seed 0: 3.7 m past the walls within the first 400 steps)
    free = SwarmSim("bottleneck", n_robots=40)
    free.reset(0)
    assert free.group_gains.confine == "external"
    assert _farthest_past_the_walls(free, 400) > 2.0
    held = SwarmSim("bottleneck", n_robots=40, group={"confine": "always"})
    held.reset(0)
    assert _farthest_past_the_walls(held, 400) <= -held.radius + 1e-9


def test_confine_must_be_a_mode_and_the_squash_a_fraction() -> None:
    with pytest.raises(ValueError, match="GroupGains.confine must be one of"):
        SwarmSim("headon", n_robots=20, group={"confine": "sometimes"})
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="GroupGains.confine_squash"):
            SwarmSim("headon", n_robots=20, group={"confine_squash": bad})


def test_a_squash_of_one_holds_the_centre_with_the_whole_ellipse_inside() -> None:
    # the rule with confine_squash=1: the centre is projected, the shape untouched
    e = np.array([[9.5, 0.0, 0.0, 2.0, 1.0]])
    out_e, out_v = control.confine_groups(e, np.array([[0.8, 0.3]]), ARENA, 0.25,
                                          min_squash=1.0)
    np.testing.assert_allclose(out_e[0], [10.0 - 0.25 - 2.0, 0.0, 0.0, 2.0, 1.0])
    np.testing.assert_array_equal(out_v, [[0.0, 0.3]])


def _positions_after(release: object, steps: int, actions: bool) -> np.ndarray:
    """Robot positions after ``steps`` of crossing, the scripted group controller acting
    from inside the sim or (``actions``) handed in as group actions. The groups do not
    wait for the robots outside (``catch_up`` off), so that some fall behind and stay out."""
    sim = SwarmSim("crossing", n_robots=20, n_groups=4, hierarchical={"release": release},
                   group={"catch_up": 1.0})
    sim.reset(0)
    for _ in range(steps):
        sim.step(group_actions=sim.scripted_group_actions() if actions else None)
    return sim.positions


def test_release_external_is_on_exactly_while_the_group_level_is_driven_from_outside(
) -> None:
    # 300 steps of crossing take robots outside their ellipses near other groups, where
    # releasing changes their commands
    for actions, same in ((True, True), (False, False)):
        got = _positions_after("external", 300, actions)
        np.testing.assert_array_equal(got, _positions_after(same, 300, actions))
        assert not np.array_equal(got, _positions_after(not same, 300, actions))
    gains = HierarchicalGains(release="external")
    assert gains.releases(True) and not gains.releases(False)
    assert HierarchicalGains(release=True).releases(False)
    with pytest.raises(TypeError, match="release must be True, False, 'external' or 'walls'"):
        HierarchicalGains(release="sometimes")
