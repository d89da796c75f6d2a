"""The paper's literal eq. (5), ``GroupGains(eq5="paper")``, on hand-checked pairs.

``F_g(m, n) = phi_m(p) (g_m_hat - p_hat)``: ``p`` the centroid of the border crossings,
``phi_m`` its signed radial distance to m's border (negative inside), ``x_hat = x / |x|``
the unit vector of a world position. The expected values are worked out here from that
formula (the crossing points by hand or from ``geometry.intersect``, phi in the local
frame by hand), not from the code under test.
"""

import math

import numpy as np
import pytest

from swarm_envs import geometry
from swarm_envs.control import EQ5_FORMS, GroupGains, deviation_forces, group_control

HEADON = np.array([[-1.0, 0.0, 0.0, 1.5, 1.5], [1.0, 0.0, 0.0, 1.5, 1.5]])
GOALS = np.array([[1.0, 0.0], [-1.0, 0.0]])
#: docs/design.md section 13.1's pair
PAIR = np.array([[-1.5, 0.3, 0.2, 3.0, 2.0], [1.5, -0.3, -0.1, 3.0, 2.0]])


def unit(v):
    n = math.hypot(*v)
    return np.zeros(2) if n == 0.0 else np.asarray(v, float) / n


def phi_by_hand(p, e):
    """phi = r (1 - 1/rho) in the local frame of e (docs/design.md section 3)."""
    c, s = math.cos(e[2]), math.sin(e[2])
    dx, dy = p[0] - e[0], p[1] - e[1]
    x, y = c * dx + s * dy, -s * dx + c * dy
    r, rho = math.hypot(x, y), math.hypot(x / e[3], y / e[4])
    return r * (1.0 - 1.0 / rho)


def literal(pair, p):
    return [phi_by_hand(p, e) * (unit(e[:2]) - unit(p)) for e in pair]


def test_literal_headon_pair_at_the_origin_pulls_the_groups_together():
    """Circles at (-1, 0), (1, 0), radius 1.5: crossings (0, +-1.118), centroid p at the
    origin, so p_hat = 0 and g_hat = (-1, 0), (1, 0); phi(p) = 1 - 1.5 = -0.5. F_g =
    -0.5 (-1, 0) = (0.5, 0) for the left group: towards the other group, where the
    reinterpreted force pushes it back by (-0.5, 0)."""
    fg, rg = deviation_forces(HEADON, GOALS, eq5="paper")
    np.testing.assert_allclose(fg, [[0.5, 0.0], [-0.5, 0.0]], atol=1e-9)
    np.testing.assert_allclose(rg, [[0.0, 0.5], [0.0, -0.5]], atol=1e-9)
    fr, _ = deviation_forces(HEADON, GOALS)
    np.testing.assert_allclose(fr, -fg, atol=1e-9)


def test_literal_headon_pair_translated_off_the_origin():
    """The same pair moved up by 10 m: g_hat = (-1, 10)/sqrt(101), p = (0, 10), p_hat =
    (0, 1); F_g = -0.5 (g_hat - p_hat): 10 times weaker and no longer along the centre
    line, while the reinterpreted force is unchanged."""
    e = HEADON.copy()
    e[:, 1] += 10.0
    fg, _ = deviation_forces(e, GOALS + [0.0, 10.0], eq5="paper")
    g_hat = np.array([-1.0, 10.0]) / math.sqrt(101.0)
    expected = -0.5 * (g_hat - [0.0, 1.0])
    np.testing.assert_allclose(fg[0], expected, atol=1e-9)
    np.testing.assert_allclose(fg[1], expected * [-1.0, 1.0], atol=1e-9)
    fr, _ = deviation_forces(e, GOALS + [0.0, 10.0])
    np.testing.assert_allclose(fr, [[-0.5, 0.0], [0.5, 0.0]], atol=1e-9)


@pytest.mark.parametrize("offset,expected", [((0.0, 0.0), (2.159, 0.319)),
                                             ((10.0, 5.0), (0.053, -0.095)),
                                             ((-40.0, 3.0), (-0.000, -0.003))])
def test_literal_form_of_the_design_pair_depends_on_the_origin(offset, expected):
    """docs/design.md section 13.1's pair at three offsets: the literal form's published
    values (3 decimals), and the formula with the crossings of ``geometry.intersect``."""
    e = PAIR.copy()
    e[:, :2] += offset
    p = geometry.intersect(geometry.Ellipse(*e[0]), geometry.Ellipse(*e[1])).points.mean(0)
    fg, _ = deviation_forces(e, np.zeros((2, 2)), eq5="paper")
    np.testing.assert_allclose(fg, literal(e, p), atol=1e-9)
    np.testing.assert_allclose(fg[0], expected, atol=5e-4)
    fr, _ = deviation_forces(e, np.zeros((2, 2)))
    np.testing.assert_allclose(fr[0], (-1.148, 0.158), atol=5e-4)


def test_literal_form_in_a_batch_of_crossing_pairs():
    """Three mutually crossing groups (the batched path): sum over n of the literal pair
    forces, each from that pair's own crossings."""
    e = np.array([[-1.0, 0.5, 0.0, 1.5, 1.5], [1.0, 0.2, 0.4, 1.8, 1.2],
                  [0.2, 2.0, -0.3, 1.6, 1.0]])
    fg, _ = deviation_forces(e, np.zeros((3, 2)), eq5="paper")
    expected = np.zeros((3, 2))
    for m, n in ((0, 1), (0, 2), (1, 2)):
        inter = geometry.intersect(geometry.Ellipse(*e[m]), geometry.Ellipse(*e[n]))
        assert inter.count > 0
        fm, fn = literal(e[[m, n]], inter.points.mean(0))
        expected[m] += fm
        expected[n] += fn
    np.testing.assert_allclose(fg, expected, atol=1e-9)


def test_literal_form_keeps_the_nested_and_apart_cases():
    """Only the crossing case changes: nested groups are still pushed apart (section
    13.2) and groups apart feel nothing."""
    nested = np.array([[0.0, 0.0, 0.0, 3.0, 3.0], [0.5, 0.5, 0.0, 1.0, 1.0]])
    goals = np.array([[5.0, 0.0], [-5.0, 0.0]])
    np.testing.assert_array_equal(deviation_forces(nested, goals, eq5="paper")[0],
                                  deviation_forces(nested, goals)[0])
    apart = HEADON * [3.0, 1.0, 1.0, 1.0, 1.0]
    assert not deviation_forces(apart, GOALS, eq5="paper")[0].any()


def test_group_control_uses_the_gains_form():
    """group_control passes GroupGains.eq5 to the deviation term."""
    vel = np.zeros((2, 2))
    lit = group_control(HEADON, vel, GOALS, GroupGains(k3=1.0, r_goal=0.0, eq5="paper"))
    fg, rg = deviation_forces(HEADON, GOALS, eq5="paper")
    base = group_control(HEADON, vel, GOALS, GroupGains(k3=1.0, r_goal=0.0,
                                                        avoidance=False))
    np.testing.assert_allclose(lit - base, fg + rg, atol=1e-12)


def test_eq5_is_validated():
    assert EQ5_FORMS == ("reinterpreted", "paper")
    with pytest.raises(ValueError, match="eq5"):
        GroupGains(eq5="literal")
    with pytest.raises(TypeError, match="eq5"):
        GroupGains(eq5=1)
    with pytest.raises(ValueError, match="eq5"):
        deviation_forces(HEADON, GOALS, eq5="Paper")


def test_observation_face_refuses_the_literal_form():
    """A group's observation is relative to its own centre: it holds no world origin, so
    the scripted policy's observation face cannot compute the literal eq. (5)."""
    from baselines.scripted import HierarchicalPolicy

    policy = HierarchicalPolicy("headon", n_robots=4, group={"eq5": "paper"})
    obs = np.zeros((2, policy.group_layout.size))
    with pytest.raises(ValueError, match="origin"):
        policy.act_groups(obs)
    assert HierarchicalPolicy("headon", n_robots=4).act_groups(obs).shape == (2, 2)
