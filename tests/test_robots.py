"""Robot models: hand-checked commands, the offset-point kinematics and validation."""

import dataclasses

import numpy as np
import pytest

from swarm_envs.robots import (
    ROBOT_MODELS,
    Holonomic,
    Kinematic,
    Unicycle,
    make_robot_model,
    model_defaults,
)

DT = 0.05


def rest(n=1):
    return np.zeros((n, 2)), np.zeros(n), np.zeros(n)


# ----------------------------------------------------------------------------- holonomic
def test_holonomic_small_inputs_give_exactly_v_plus_a_dt():
    model = Holonomic()
    u = np.array([[1.0, 0.5], [-2.0, 1.0]])
    vel = np.array([[0.1, 0.2], [0.3, -0.4]])
    v, w = model.command(u, vel, np.array([0.3, -1.0]), np.array([0.0, 2.0]), DT)
    assert np.array_equal(v, vel + u * DT)
    assert np.array_equal(w, np.zeros(2))


def test_holonomic_acceleration_is_clipped_to_max_accel():
    model = Holonomic(max_speed=10.0, max_accel=4.0)
    vel, heading, omega = rest()
    # |u| = 50 along (0.6, 0.8): clipped to 4, so the velocity after 0.1 s is 0.4 there.
    v, _ = model.command(np.array([[30.0, 40.0]]), vel, heading, omega, 0.1)
    np.testing.assert_allclose(v, [[0.24, 0.32]], rtol=1e-12)


def test_holonomic_speed_is_clipped_keeping_direction():
    model = Holonomic(max_speed=1.0)
    v, _ = model.command(np.array([[3.0, 4.0], [4.0, 0.0]]),
                         np.array([[0.6, 0.8], [0.9, 0.0]]), np.zeros(2), np.zeros(2), DT)
    np.testing.assert_allclose(v, [[0.6, 0.8], [1.0, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-12)


def test_holonomic_control_point_is_the_centre_and_a_copy():
    model = Holonomic()
    pos = np.array([[1.0, 2.0], [3.0, 4.0]])
    pts = model.control_points(pos, np.array([0.5, 1.0]))
    assert np.array_equal(pts, pos) and not np.shares_memory(pts, pos)
    vel = np.array([[0.1, 0.0], [0.0, 0.2]])
    assert np.array_equal(model.control_velocities(vel, np.zeros(2), np.ones(2)), vel)
    assert model.name == "holonomic" and model.input_kind == "acceleration"


# ----------------------------------------------------------------------------- kinematic
def test_kinematic_velocity_is_u_clipped():
    model = Kinematic(max_speed=1.0)
    vel, heading, omega = rest(2)
    v, w = model.command(np.array([[3.0, 4.0], [0.1, -0.2]]), vel, heading, omega, DT)
    np.testing.assert_allclose(v[0], [0.6, 0.8], rtol=1e-12)
    assert np.array_equal(v[1], [0.1, -0.2])
    assert np.array_equal(w, [0.0, 0.0])
    # The damping-free controller needs to know u is a velocity here.
    assert model.input_kind == "velocity" and model.name == "kinematic"


# ----------------------------------------------------------------------------- unicycle
def test_unicycle_command_along_heading_is_pure_forward_motion():
    model = Unicycle()
    h = 0.3
    u = 2.0 * np.array([[np.cos(h), np.sin(h)]])
    v, w = model.command(u, np.zeros((1, 2)), np.array([h]), np.zeros(1), DT)
    # v_p' = u dt = 0.1 along the heading: forward speed 0.1, no turning.
    np.testing.assert_allclose(v, 0.1 * np.array([[np.cos(h), np.sin(h)]]), atol=1e-15)
    assert abs(w[0]) < 1e-14


def test_unicycle_backward_command_drives_backward():
    model = Unicycle()
    v, w = model.command(np.array([[-2.0, 0.0]]), np.zeros((1, 2)), np.zeros(1),
                         np.zeros(1), DT)
    np.testing.assert_allclose(v, [[-0.1, 0.0]], atol=1e-15)
    assert abs(w[0]) < 1e-14


def test_unicycle_lateral_command_turns_towards_it():
    model = Unicycle(offset=0.15)
    # Heading +x; u to the left (+y) gives v_p' = (0, 0.1): v = 0, w = 0.1 / 0.15 > 0.
    u = np.array([[0.0, 2.0], [0.0, -2.0], [-2.0, 0.0]])
    heading = np.array([0.0, 0.0, np.pi / 2])          # the third faces +y; -x is its left
    v, w = model.command(u, np.zeros((3, 2)), heading, np.zeros(3), DT)
    np.testing.assert_allclose(w, [0.1 / 0.15, -0.1 / 0.15, 0.1 / 0.15], rtol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-15)


def test_unicycle_joint_saturation_keeps_v_over_w():
    model = Unicycle(max_speed=0.7, max_omega=2.5, offset=0.15)
    # vel (0.6, 0), w 2: v_p = (0.6, 0.3); + u dt = (0.2, 0.2) -> v_p' = (0.8, 0.5):
    # v = 0.8, w = 0.5 / 0.15 = 10/3; scale = max(1, 0.8/0.7, (10/3)/2.5) = 4/3.
    v, w = model.command(np.array([[2.0, 2.0]]), np.array([[0.6, 0.0]]), np.zeros(1),
                         np.array([2.0]), 0.1)
    np.testing.assert_allclose(v, [[0.6, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(w, [2.5], rtol=1e-12)
    assert v[0, 0] / w[0] == pytest.approx(0.8 / (10.0 / 3.0), rel=1e-12)


def test_unicycle_saturation_limits_speed_and_turn_rate():
    model = Unicycle(max_speed=0.7, max_omega=2.5)
    rng = np.random.default_rng(0)
    n = 500
    heading = rng.uniform(-np.pi, np.pi, n)
    fwd = rng.uniform(-2, 2, n)
    vel = fwd[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    v, w = model.command(rng.normal(0, 20, (n, 2)), vel, heading, rng.normal(0, 5, n), DT)
    speed = np.linalg.norm(v, axis=1)
    assert (speed <= 0.7 + 1e-12).all() and (np.abs(w) <= 2.5 + 1e-12).all()
    # The commanded velocity is along the heading (no sideways slip).
    cross = np.cos(heading) * v[:, 1] - np.sin(heading) * v[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)


def test_unicycle_control_point_moves_exactly_as_commanded_when_unsaturated():
    model = Unicycle(max_speed=10.0, max_omega=100.0)
    rng = np.random.default_rng(1)
    n = 200
    heading = rng.uniform(-np.pi, np.pi, n)
    vel = rng.uniform(-0.5, 0.5, n)[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
    omega = rng.uniform(-1, 1, n)
    u = rng.uniform(-2.5, 2.5, (n, 2))              # |u| < max_accel = 4
    v, w = model.command(u, vel, heading, omega, DT)
    before = model.control_velocities(vel, heading, omega)
    after = model.control_velocities(v, heading, w)
    np.testing.assert_allclose(after, before + u * DT, atol=1e-12)


@pytest.mark.parametrize("fwd, omega", [(0.5, 1.3), (-0.3, -2.0), (0.4, 0.0)])
def test_unicycle_control_point_and_velocity_match_rigid_motion(fwd, omega):
    model = Unicycle(offset=0.15)
    c0, h0 = np.array([1.0, -2.0]), 0.7

    def pose(t):
        # Exact unicycle motion: an arc of radius fwd / omega (a line when omega = 0).
        h = h0 + omega * t
        if omega == 0.0:
            c = c0 + fwd * t * np.array([np.cos(h0), np.sin(h0)])
        else:
            c = c0 + fwd / omega * np.array([np.sin(h) - np.sin(h0), np.cos(h0) - np.cos(h)])
        return c[None], np.array([h])

    eps = 1e-6
    p_plus = model.control_points(*pose(eps))
    p_minus = model.control_points(*pose(-eps))
    fd = (p_plus - p_minus) / (2 * eps)
    centre_vel = fwd * np.array([[np.cos(h0), np.sin(h0)]])
    analytic = model.control_velocities(centre_vel, np.array([h0]), np.array([omega]))
    np.testing.assert_allclose(analytic, fd, atol=1e-8)
    np.testing.assert_allclose(model.control_points(c0[None], np.array([h0])),
                               [c0 + 0.15 * np.array([np.cos(h0), np.sin(h0)])], rtol=1e-14)


def test_unicycle_control_velocity_is_rigid_body_velocity_for_any_centre_velocity():
    # A contact may push the centre sideways; the offset point still moves rigidly.
    model = Unicycle(offset=0.2)
    c0, vel, h0, omega = np.array([0.0, 0.0]), np.array([0.3, -0.7]), -1.1, 0.9

    def point(t):
        return model.control_points((c0 + vel * t)[None], np.array([h0 + omega * t]))

    eps = 1e-6
    fd = (point(eps) - point(-eps)) / (2 * eps)
    np.testing.assert_allclose(
        model.control_velocities(vel[None], np.array([h0]), np.array([omega])), fd, atol=1e-8)


def test_inputs_are_not_modified():
    model = Unicycle()
    u = np.array([[5.0, 5.0]])
    vel = np.array([[0.3, 0.0]])
    heading, omega = np.array([0.2]), np.array([1.0])
    copies = [a.copy() for a in (u, vel, heading, omega)]
    model.command(u, vel, heading, omega, DT)
    for a, b in zip((u, vel, heading, omega), copies, strict=True):
        assert np.array_equal(a, b)


# ----------------------------------------------------------------------------- factory
@pytest.mark.parametrize("name, cls", [("holonomic", Holonomic), ("kinematic", Kinematic),
                                       ("unicycle", Unicycle)])
def test_factory_builds_each_model(name, cls):
    model = make_robot_model(name, max_speed=0.5)
    assert type(model) is cls and model.name == name and model.max_speed == 0.5
    assert ROBOT_MODELS[name] is cls


@pytest.mark.parametrize("name", sorted(ROBOT_MODELS))
def test_model_defaults_are_the_models_own(name):
    """The defaults a scenario starts from are the model's fields, in order: the P2DX-like
    unicycle (0.7 m/s, 2.5 rad/s, offset 0.15 m) and 1 m/s holonomic and kinematic robots."""
    defaults = model_defaults(name)
    assert list(defaults) == [f.name for f in dataclasses.fields(ROBOT_MODELS[name])]
    assert make_robot_model(name, **defaults) == make_robot_model(name)
    assert model_defaults("unicycle") == {"max_speed": 0.7, "max_omega": 2.5, "offset": 0.15,
                                          "max_accel": 4.0}
    with pytest.raises(ValueError, match="robot_model"):
        model_defaults("tank")


def test_factory_passes_parameters():
    model = make_robot_model("unicycle", offset=0.2, max_omega=3.0)
    assert model == Unicycle(offset=0.2, max_omega=3.0)


def test_unknown_model_name_lists_valid_ones():
    with pytest.raises(ValueError, match="robot_model must be one of 'holonomic', "
                                         "'kinematic', 'unicycle', got 'tank'"):
        make_robot_model("tank")
    with pytest.raises(TypeError, match="str"):
        make_robot_model(3)


def test_unknown_parameter_is_named():
    with pytest.raises(TypeError, match="'offset'"):
        make_robot_model("holonomic", offset=0.1)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs, culprit", [
    ({"max_speed": -1.0}, "max_speed"), ({"max_speed": 0.0}, "max_speed"),
    ({"max_accel": float("nan")}, "max_accel"), ({"max_omega": float("inf")}, "max_omega"),
    ({"offset": 0.0}, "offset"),
])
def test_bad_parameters_are_named(kwargs, culprit):
    with pytest.raises(ValueError, match=culprit):
        Unicycle(**kwargs)


def test_non_numeric_parameters_raise_type_error():
    with pytest.raises(TypeError, match="max_speed"):
        Holonomic(max_speed="1")
    with pytest.raises(TypeError, match="max_speed"):
        Kinematic(max_speed=True)


def test_models_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Holonomic().max_speed = 2.0


@pytest.mark.parametrize("model", [Holonomic(), Kinematic(), Unicycle()])
def test_bad_command_inputs_are_named(model):
    vel, heading, omega = rest(2)
    u = np.zeros((2, 2))
    with pytest.raises(ValueError, match="u must have shape"):
        model.command(np.zeros((2, 3)), vel, heading, omega, DT)
    with pytest.raises(ValueError, match="vel must have shape"):
        model.command(u, np.zeros((3, 2)), heading, omega, DT)
    with pytest.raises(ValueError, match="heading must have shape"):
        model.command(u, vel, np.zeros(3), omega, DT)
    with pytest.raises(ValueError, match="omega must have shape"):
        model.command(u, vel, heading, np.zeros((2, 1)), DT)
    with pytest.raises(ValueError, match=r"u must be finite \(robot 1"):
        model.command(np.array([[0.0, 0.0], [np.nan, 0.0]]), vel, heading, omega, DT)
    with pytest.raises(ValueError, match="vel must be finite"):
        model.command(u, np.array([[np.inf, 0.0], [0.0, 0.0]]), heading, omega, DT)
    with pytest.raises(ValueError, match="dt"):
        model.command(u, vel, heading, omega, 0.0)
    with pytest.raises(TypeError, match="u must hold real numbers"):
        model.command(np.array([["a", "b"], ["c", "d"]]), vel, heading, omega, DT)
    with pytest.raises(ValueError, match="pos must have shape"):
        model.control_points(np.zeros(2), heading)
    with pytest.raises(ValueError, match="omega must be finite"):
        model.control_velocities(vel, heading, np.array([0.0, np.nan]))


# ------------------------------------------------------------ the simulation's fast path
def _reference_command(model, u, vel, heading, omega, dt):
    """The commands as computed before the speed work (``_clip_norm`` on each call)."""
    from swarm_envs.robots import _clip_norm

    if isinstance(model, Holonomic):
        return _clip_norm(vel + _clip_norm(u, model.max_accel) * dt, model.max_speed)
    if isinstance(model, Kinematic):
        return _clip_norm(u, model.max_speed)
    return None


@pytest.mark.parametrize("name", sorted(ROBOT_MODELS))
def test_unchecked_command_is_bit_identical(name):
    model = make_robot_model(name)
    rng = np.random.default_rng(5)
    n = 500
    u = rng.normal(0, 4, (n, 2))
    u[:5] = 0.0                                   # zero rows
    u[5] = [model.max_speed if name == "kinematic" else model.max_accel, 0.0]  # at the cap
    u[6] = [3.0, 4.0]                             # norm exactly 5
    vel = rng.normal(0, 0.6, (n, 2))
    vel[7] = [0.6, 0.8]                           # speed exactly 1
    heading, omega = rng.uniform(-4, 4, n), rng.normal(0, 2, n)
    u_before = u.copy()
    v_fast, w_fast = model.command(u, vel, heading, omega, DT, check=False)
    v_pub, w_pub = model.command(u, vel, heading, omega, DT)
    assert np.array_equal(u, u_before)           # the caller's array is not modified
    assert np.array_equal(v_fast, v_pub) and np.array_equal(w_fast, w_pub)
    want = _reference_command(model, u, vel, heading, omega, DT)
    if want is not None:
        assert np.array_equal(v_fast, want)
        assert np.array_equal(w_fast, np.zeros(n))


def test_clip_rows_matches_clip_norm():
    from swarm_envs.robots import _clip_norm, _clip_rows

    rng = np.random.default_rng(6)
    v = rng.normal(0, 2, (2000, 2))
    v[:3] = 0.0
    v[3] = [1.0, 0.0]
    v[4] = [0.6, -0.8]
    for limit in (1.0, 0.3, 7.5):
        want = _clip_norm(v, limit)
        got = _clip_rows(v.copy(), limit)
        assert np.array_equal(got, want)


# ------------------------------------------------------------------ a model in one place
def test_a_robot_model_in_one_definition_runs_everywhere():
    """A new model is one registered dataclass: the scenarios take its name and its
    defaults (parameters and slide repulsion), the sim steers its control point, the env
    scales the actions by its input kind, and the renderer draws headings because the
    model says they matter; no other file names it."""
    from dataclasses import dataclass
    from types import MappingProxyType
    from typing import ClassVar

    from swarm_envs import make_scenario, robots
    from swarm_envs.batched import BatchedSwarmEnv
    from swarm_envs.sim import SwarmSim

    @robots.register_robot_model
    @dataclass(frozen=True)
    class Crawler(robots.CentreSteered):
        """A velocity-input robot whose command is clipped per axis (a box, not a disc)."""

        max_speed: float = 0.4
        name: ClassVar[str] = "crawler"
        input_kind: ClassVar[str] = "velocity"
        has_heading: ClassVar[bool] = True
        repulsion_defaults: ClassVar = MappingProxyType({"k_r": 0.1, "delta": 0.5, "cap": 3.0})

        def command(self, u, vel, heading, omega, dt, *, check=True):
            return np.clip(u, -self.max_speed, self.max_speed), np.zeros(len(u))

    try:
        sc = make_scenario("headon", n_robots=6, robot_model="crawler")
        assert sc.model_params == {"max_speed": 0.4}
        assert (sc.flat.repulsion.k_r, sc.flat.repulsion.delta, sc.flat.repulsion.cap) == (
            0.1, 0.5, 3.0)
        assert sc.hierarchical.repulsion == sc.flat.repulsion
        sim = SwarmSim(sc)
        sim.reset(0)
        assert isinstance(sim.model, Crawler) and not sim.damping and sim.steers_centres
        start = sim.positions.copy()
        sim.step()
        # a box clip: each axis moves at most max_speed dt
        assert np.abs(sim.positions - start).max() <= 0.4 * sc.dt + 1e-9
        assert np.abs(sim.positions - start).max() > 0.0
        env = BatchedSwarmEnv("headon", n_worlds=2, n_robots=6, robot_model="crawler")
        assert env.robot_action_scale == 0.4  # a velocity-input model: its max_speed
        pytest.importorskip("pygame")
        from swarm_envs.render import Renderer

        def frame(show):
            return Renderer(width=800, height=400, show_headings=show,
                            show_text=False).render(sim)

        assert np.array_equal(frame(None), frame(True))
        assert not np.array_equal(frame(None), frame(False))
    finally:
        del robots.ROBOT_MODELS["crawler"]


@pytest.mark.parametrize("change, match", [
    ({"name": "unicycle"}, "must be new"),
    ({"input_kind": "jerk"}, "input_kind"),
    ({"repulsion_defaults": {"k_r": 1.0}}, "repulsion_defaults"),
])
def test_registering_a_bad_robot_model_is_refused(change, match):
    from dataclasses import make_dataclass

    from swarm_envs import robots

    namespace = {"name": "bad_model", "input_kind": "velocity", **change,
                 "command": Kinematic.command}
    cls = make_dataclass("Bad", [("max_speed", float, 1.0)], bases=(robots.CentreSteered,),
                         namespace=namespace, frozen=True)
    before = dict(robots.ROBOT_MODELS)
    with pytest.raises(ValueError, match=match):
        robots.register_robot_model(cls)
    assert robots.ROBOT_MODELS == before
