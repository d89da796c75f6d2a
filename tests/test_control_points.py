"""The unicycle's control point and the group level: the offset scaled to the robot, the
abstraction built from the control points, and the paper's slowing of the ellipse near a
robot at its border (docs/design.md sections 2, 5.4, 7, 13.9, 13.10)."""

import numpy as np
import pytest

from swarm_envs import geometry
from swarm_envs.control import GroupGains, border_speed_factor
from swarm_envs.robots import OFFSET_RADII, model_defaults
from swarm_envs.scenarios import ABSTRACTION_MARGIN_RADII, make_scenario
from swarm_envs.sim import SwarmSim


def test_offset_is_a_fixed_number_of_radii():
    """0.6 r: exactly the model's 0.15 m on the 0.25 m robots, 2.1 cm on a 3.5 cm e-puck;
    models without an offset are unchanged."""
    assert OFFSET_RADII == 0.6
    assert model_defaults("unicycle", 0.25) == model_defaults("unicycle")
    assert model_defaults("unicycle", 0.25)["offset"] == 0.15
    assert model_defaults("unicycle", 0.035)["offset"] == pytest.approx(0.021, abs=1e-15)
    assert model_defaults("holonomic", 0.035) == model_defaults("holonomic")
    assert make_scenario("epuck", robot_model="unicycle").model_params["offset"] == \
        pytest.approx(0.021, abs=1e-15)
    assert make_scenario("headon", robot_model="unicycle").model_params["offset"] == 0.15
    with pytest.raises(ValueError, match="robot_radius"):
        model_defaults("unicycle", -1.0)


def _sims(scenario, **kw):
    out = {}
    for points in ("centres", "control"):
        s = SwarmSim(scenario, group={"abstraction_points": points}, **kw)
        s.reset(3)
        out[points] = s
    return out


@pytest.mark.parametrize("scenario,kw", [("epuck", {"robot_model": "unicycle"}),
                                         ("headon", {"n_robots": 20,
                                                     "robot_model": "unicycle"})])
def test_abstraction_from_control_points_holds_them_inside(scenario, kw):
    """With ``abstraction_points="control"`` every control point starts the abstraction
    margin (2.2 r) inside its ellipse, which is the abstraction of those points; the goal
    regions, checkpoints and the flat baseline's slots stay those of the body centres."""
    sims = _sims(scenario, **kw)
    c, b = sims["control"], sims["centres"]
    np.testing.assert_array_equal(c.positions, b.positions)
    points = c.control_points()[0]
    margin = ABSTRACTION_MARGIN_RADII * c.radius
    phi = geometry.radial_distance(points, c.ellipses[c.group_of])
    assert phi.max() <= -margin + 1e-9
    expected = geometry.abstraction_from_points(points, c.group_of, c.n_groups,
                                                margin=margin,
                                                circular=c.scenario.circular_groups)
    np.testing.assert_allclose(c.ellipses, expected, atol=1e-12)
    np.testing.assert_array_equal(c.start_ellipses, c.ellipses)
    bodies = geometry.abstraction_from_points(b.positions, b.group_of, b.n_groups,
                                              margin=margin,
                                              circular=b.scenario.circular_groups)
    np.testing.assert_allclose(b.ellipses, bodies, atol=1e-12)
    for name in ("goal_regions", "checkpoint_origin", "checkpoint_distance", "robot_goals"):
        np.testing.assert_array_equal(getattr(c, name), getattr(b, name), err_msg=name)
    # every robot of a group faces the way from its start area to its goal at reset, so
    # the centre moves the offset forward along that way
    heading = b.scenario.goals - b.scenario.starts
    heading /= np.linalg.norm(heading, axis=1)[:, None]
    shift = c.ellipses[:, :2] - b.ellipses[:, :2]
    np.testing.assert_allclose(shift, c.model.offset * heading, atol=1e-9)


def test_abstraction_points_make_no_difference_without_an_offset():
    sims = _sims("headon", n_robots=12, robot_model="holonomic")
    np.testing.assert_array_equal(sims["control"].ellipses, sims["centres"].ellipses)


def test_border_speed_factor_by_hand():
    """max phi per group: -0.2 of a 0.5 band gives 0.4; a robot outside (0.1) stops its
    group; deeper than the band (-0.5) is full speed; a group without robots keeps 1."""
    phi = np.array([-1.0, -0.2, 0.1, -0.5, -0.7])
    group_of = np.array([0, 0, 1, 2, 2])
    np.testing.assert_allclose(border_speed_factor(phi, group_of, 4, 0.5),
                               [0.4, 0.0, 1.0, 1.0])


def test_gains_validate_the_new_fields():
    with pytest.raises(ValueError, match="border_slowdown"):
        GroupGains(border_slowdown=-1.0)
    with pytest.raises(ValueError, match="abstraction_points"):
        GroupGains(abstraction_points="bodies")
    assert GroupGains().border_slowdown == 0.0
    assert GroupGains().abstraction_points == "centres"


def test_border_slowdown_caps_each_group_speed_by_its_factor():
    """With a band of 4 radii every group starts slowed (its outermost control point at
    least 2.2 r inside: a factor of at least 0.55, below 1) and never moves faster than
    its factor times the cap; without the option the groups reach the full cap. Both at
    the robots' top speed: below it the slowed groups too reach their cap within the 60
    steps."""
    sim = SwarmSim("headon", n_robots=12, robot_model="unicycle", contact="stall",
                   group={"border_slowdown": 4.0, "abstraction_points": "control",
                          "speed_ratio": 1.0})
    sim.reset(0)
    phi = geometry.radial_distance(sim.control_points()[0], sim.ellipses[sim.group_of])
    worst = np.array([phi[sim.group_of == g].max() for g in range(sim.n_groups)])
    factors = []
    for _ in range(60):
        f = sim._border_speed_factor()
        factors.append(f)
        sim.step()
        speed = np.linalg.norm(sim.group_velocities, axis=1)
        assert np.all(speed <= f * sim.group_max_speed + 1e-12)
    np.testing.assert_allclose(factors[0], -worst / (4.0 * sim.radius), atol=1e-12)
    assert np.all((factors[0] >= 0.55 - 1e-9) & (factors[0] < 1.0))
    free = SwarmSim("headon", n_robots=12, robot_model="unicycle", contact="stall",
                    group={"speed_ratio": 1.0})
    free.reset(0)
    for _ in range(60):
        free.step()
    assert np.linalg.norm(free.group_velocities, axis=1).max() == pytest.approx(
        free.group_max_speed)
    assert np.linalg.norm(sim.group_velocities, axis=1).max() < free.group_max_speed
