"""The one set of parameter checks: canonical values, "<name> must be ..., got ..."
messages, wrong types as errors that are both TypeError and ValueError, and no bool
taken for a number, through every module that uses them."""

import math

import numpy as np
import pytest

from swarm_envs import geometry, validation
from swarm_envs.metrics import MetricsTracker
from swarm_envs.observations import ObservationBuilder
from swarm_envs.robots import Holonomic, Unicycle, make_robot_model
from swarm_envs.scenarios import make_scenario
from swarm_envs.sim import SwarmSim
from swarm_envs.validation import ParameterTypeError


def test_a_wrong_type_is_both_a_type_error_and_a_value_error():
    with pytest.raises(TypeError):
        validation.real("dt", "0.1")
    with pytest.raises(ValueError):
        validation.real("dt", "0.1")
    assert issubclass(ParameterTypeError, TypeError) and issubclass(ParameterTypeError,
                                                                    ValueError)


@pytest.mark.parametrize("check", [validation.real, validation.positive, validation.integer])
@pytest.mark.parametrize("value", [True, False, np.bool_(True)])
def test_a_bool_is_never_a_number(check, value):
    with pytest.raises(ParameterTypeError, match=r"^x must be .*, got bool"):
        check("x", value)


@pytest.mark.parametrize(("call", "message"), [
    (lambda: validation.real("x", math.nan), "x must be finite, got nan"),
    (lambda: validation.real("x", math.inf), "x must be finite, got inf"),
    (lambda: validation.real("x", -math.inf, finite=False, low=-math.inf, low_open=True),
     "x must be > -inf, got -inf"),
    (lambda: validation.real("x", 1.5, low=0.0, high=1.0), r"x must be in \[0, 1\], got 1.5"),
    (lambda: validation.real("x", 1.0, low=0.0, high=1.0, low_open=True, high_open=True),
     r"x must be in \(0, 1\), got 1.0"),
    (lambda: validation.real("x", -0.1, low=0.0), "x must be >= 0, got -0.1"),
    (lambda: validation.real("x", None), "x must be a real number, got NoneType None"),
    (lambda: validation.positive("x", 0), "x must be > 0, got 0.0"),
    (lambda: validation.positive("x", 2.0, high=1.0), r"x must be in \(0, 1\], got 2.0"),
    (lambda: validation.positive("x", math.inf), "x must be finite, got inf"),
    (lambda: validation.integer("x", 2.0), "x must be an integer, got float 2.0"),
    (lambda: validation.integer("x", 0, low=1), "x must be >= 1, got 0"),
    (lambda: validation.integer("x", 5, low=1, high=4), r"x must be in \[1, 4\], got 5"),
    (lambda: validation.choice("x", "c", ("a", "b")), "x must be one of 'a', 'b', got 'c'"),
    (lambda: validation.choice("x", None, ("a", "b")),
     "x must be a str, one of 'a', 'b', got NoneType None"),
    (lambda: validation.flag("x", 1), "x must be True or False, got int 1"),
    (lambda: validation.real_array("x", np.zeros((3, 3)), (None, 2)),
     r"x must have shape \(N, 2\), got \(3, 3\)"),
    (lambda: validation.real_array("x", np.zeros(2, bool), (2,)),
     "x must hold real numbers, got dtype bool"),
    (lambda: validation.real_array("x", [[0, 0], [0, math.nan]], (2, 2), row="robot"),
     r"x must be finite \(robot 1 is not\)"),
    (lambda: validation.bool_array("x", np.zeros(3), (3,)),
     "x must be a bool array, got dtype float64"),
    (lambda: validation.bool_array("x", np.zeros(2, bool), (3,)),
     r"x must have shape \(3,\), got \(2,\)"),
])
def test_messages_name_the_parameter_the_rule_and_the_value(call, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        call()


def test_valid_values_come_back_canonical():
    assert validation.real("x", np.float32(0.5)) == 0.5
    assert type(validation.real("x", 3)) is float
    assert validation.positive("x", math.inf, allow_inf=True) == math.inf
    assert type(validation.integer("x", np.int64(3), low=1)) is int
    assert validation.choice("x", "b", ("a", "b")) == "b"
    assert validation.flag("x", np.bool_(False)) is False
    arr = np.zeros((4, 2))
    assert validation.real_array("x", arr, (None, 2)) is arr  # no copy
    assert validation.real_array("x", [[1, 2]], (1, 2)).dtype == np.float64
    flags = np.zeros(3, bool)
    assert validation.bool_array("x", flags, (3,)) is flags


# --------------------------------------------------------------------- through the modules
@pytest.mark.parametrize("name", ["dt", "robot_radius", "n_robots", "max_cycles", "distance",
                                  "max_speed", "spacing", "start_spread"])
def test_a_bool_scenario_parameter_is_an_error_naming_it(name):
    with pytest.raises(ValueError, match=f"^{name} must be .*, got bool True$"):
        make_scenario("headon", **{name: True})
    with pytest.raises(TypeError, match=name):
        SwarmSim("headon", **{name: True})


@pytest.mark.parametrize(("make", "name"), [
    (lambda v: Holonomic(max_speed=v), "max_speed"),
    (lambda v: Unicycle(offset=v), "offset"),
    (lambda v: make_robot_model("unicycle", max_omega=v), "max_omega"),
    (lambda v: MetricsTracker(np.array([0, 1]), 2, v, 1.0, 0.2), "dt"),
    (lambda v: MetricsTracker(np.array([0, 1]), 2, 0.1, 1.0, v), "radius"),
    (lambda v: MetricsTracker(np.array([0, 1]), v, 0.1, 1.0, 0.2), "n_groups"),
    (lambda v: geometry.Ellipse(0.0, 0.0, 0.0, v, 1.0), "s"),
    (lambda v: geometry.Ellipse.from_points(np.zeros((3, 2)), margin=v), "margin"),
    (lambda v: geometry.overlap_area_batched(np.ones(5), np.ones(5), n_samples=v),
     "n_samples"),
])
def test_a_bool_parameter_of_the_models_metrics_and_geometry_is_an_error(make, name):
    with pytest.raises(ParameterTypeError, match=f"^{name} must be .*, got bool True$"):
        make(True)


def test_observation_bounds_reject_bools_and_take_infinite_sensing():
    sim = SwarmSim("headon", n_robots=4)
    with pytest.raises(ValueError, match="^sensing_radius must be a real number"):
        ObservationBuilder(sim, sensing_radius=True)
    with pytest.raises(ValueError, match="^length_bound must be finite"):
        ObservationBuilder(sim, length_bound=math.inf)
    assert ObservationBuilder(sim, sensing_radius=math.inf).sensing_radius == math.inf
