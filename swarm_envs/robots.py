"""Robot models: how a commanded holonomic acceleration becomes motion.

The paper's controllers (eq. (4), the flat baseline) output one world-frame vector ``u``
per robot. A robot model turns that vector into the linear and angular velocity the
world applies for the next step:

- :class:`Holonomic` is the paper's double integrator ``qdot = v, vdot = u``.
- :class:`Kinematic` is the e-puck model of the paper's real experiments, ``qdot = u``:
  here ``u`` is a velocity, and the controller drops its damping term for this model.
- :class:`Unicycle` is a differential-drive robot (the paper's P2DX, controlled "following
  the approach presented in [24]") driven by the offset-point method: the point at
  distance ``offset`` ahead of the wheel axle is holonomic, so the holonomic controller
  steers that point and the model maps its velocity to forward and turning speeds.

Every model has the same interface, so nothing outside this module branches on a model's
name: ``command(u, vel, heading, omega, dt)`` returns ``(vel_cmd, omega_cmd)``;
``control_points`` and ``control_velocities`` give the point the controllers steer and
its velocity, ``control_offset`` how far ahead of the body centre that point lies;
``has_heading`` says whether the heading matters (the renderer draws it);
``repulsion_defaults`` and ``crossing_repulsion_defaults`` are the local repulsion gains the
scenarios start from under sliding contacts (docs/design.md section 9.3); a model's
``radius_scaled`` names the length parameters whose scenario default is a multiple of the
robot's radius (``model_defaults``: the unicycle's offset). All functions
take arrays over N robots and have no Python loop over robots.

A model is one frozen dataclass registered with :func:`register_robot_model`: its
fields (with defaults) are its parameters, and every scenario then takes its name as
``robot_model``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields, is_dataclass
from types import MappingProxyType
from typing import ClassVar, Protocol, TypeVar

import numpy as np

from swarm_envs import validation

__all__ = [
    "INPUT_KINDS",
    "OFFSET_RADII",
    "ROBOT_MODELS",
    "CentreSteered",
    "Holonomic",
    "Kinematic",
    "RobotModel",
    "Unicycle",
    "make_robot_model",
    "model_defaults",
    "register_robot_model",
]

#: What ``u`` can be for a model: an acceleration (the controllers keep their damping
#: term) or a velocity (they drop it).
INPUT_KINDS: tuple[str, ...] = ("acceleration", "velocity")

#: The unicycle's control point ahead of its axle, in robot radii, in the scenarios:
#: 0.15 m on the 0.25 m robots of the reproduction (``Unicycle.offset``'s default).
OFFSET_RADII = 0.6

#: The local repulsion gains (``control.RepulsionGains`` fields) of the scenarios under
#: sliding contacts for a model that does not set its own.
_REPULSION = MappingProxyType({"k_r": 0.05, "delta": 0.6, "cap": 4.0})


class RobotModel(Protocol):
    """What the simulation needs from a robot model (see the module docstring)."""

    name: ClassVar[str]
    input_kind: ClassVar[str]
    has_heading: ClassVar[bool]
    repulsion_defaults: ClassVar[Mapping[str, float]]
    crossing_repulsion_defaults: ClassVar[Mapping[str, float]]
    max_speed: float

    @property
    def control_offset(self) -> float: ...

    def command(self, u: np.ndarray, vel: np.ndarray, heading: np.ndarray,
                omega: np.ndarray, dt: float, *, check: bool = True
                ) -> tuple[np.ndarray, np.ndarray]: ...

    def control_points(self, pos: np.ndarray, heading: np.ndarray) -> np.ndarray: ...

    def control_velocities(self, vel: np.ndarray, heading: np.ndarray,
                           omega: np.ndarray) -> np.ndarray: ...


# ----------------------------------------------------------------------------- validation
def _array(name: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (None matches any length), rows
    named as robots in its errors."""
    return validation.real_array(name, value, shape, row="robot")


def _inputs(u: object, vel: object, heading: object, omega: object, dt: object
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    u_arr = _array("u", u, (None, 2))
    n = u_arr.shape[0]
    return (u_arr, _array("vel", vel, (n, 2)), _array("heading", heading, (n,)),
            _array("omega", omega, (n,)), validation.positive("dt", dt))


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale the rows of ``v`` whose norm exceeds ``limit`` down to ``limit``."""
    norm = np.hypot(v[:, 0], v[:, 1])
    # Dividing only where the norm is over the limit keeps small rows bit-exact.
    over = norm > limit
    scale = np.ones_like(norm)
    scale[over] = limit / norm[over]
    return v * scale[:, None]


def _clip_rows(v: np.ndarray, limit: float) -> np.ndarray:
    """``_clip_norm`` in place on a fresh float64 (N, 2) ``v`` the caller owns: the factor
    ``limit / max(norm, limit)`` is exactly 1 for rows at or under the limit and the same
    ``limit / norm`` otherwise, so the result is bit-identical, in four array operations
    instead of a boolean gather and scatter."""
    norm = np.hypot(v[:, 0], v[:, 1])
    np.maximum(norm, limit, out=norm)
    np.divide(limit, norm, out=norm)
    v *= norm[:, None]
    return v


def _unit(heading: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(heading), np.sin(heading)], axis=1)


def _centres(pos: object, heading: object) -> np.ndarray:
    pos = _array("pos", pos, (None, 2))
    _array("heading", heading, (pos.shape[0],))
    return pos.copy()


def _centre_velocities(vel: object, heading: object, omega: object) -> np.ndarray:
    vel = _array("vel", vel, (None, 2))
    _array("heading", heading, (vel.shape[0],))
    _array("omega", omega, (vel.shape[0],))
    return vel.copy()


# ----------------------------------------------------------------------------- registry
#: The models by name, as :func:`make_robot_model` knows them
#: (:func:`register_robot_model` adds one).
ROBOT_MODELS: dict[str, type] = {}

_Model = TypeVar("_Model", bound=type)

_MEMBERS = ("command", "control_points", "control_velocities", "control_offset",
            "has_heading", "repulsion_defaults", "crossing_repulsion_defaults")


def register_robot_model(cls: _Model) -> _Model:
    """Register the frozen dataclass ``cls`` as the robot model ``cls.name`` (a class
    decorator; see :class:`RobotModel` for what it must have). Its fields, each with a
    default, are the model's parameters and must include ``max_speed``.

    Raises
    ------
    ValueError
        For a taken or empty name, an unknown ``input_kind``, a missing member or
        field, a field without a default, or repulsion defaults other than
        ``k_r``, ``delta``, ``cap``.
    """
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"robot model {cls!r} must have a str name")
    if name in ROBOT_MODELS:
        raise ValueError(f"robot model name must be new, got {name!r}, which is registered")
    if not is_dataclass(cls) or not cls.__dataclass_params__.frozen:
        raise ValueError(f"robot model {name!r} must be a frozen dataclass")
    validation.choice(f"{name}.input_kind", getattr(cls, "input_kind", None), INPUT_KINDS)
    missing = [m for m in _MEMBERS if not hasattr(cls, m)]
    if missing:
        raise ValueError(f"robot model {name!r} lacks {missing} (see RobotModel)")
    params = {f.name: f.default for f in fields(cls)}
    if "max_speed" not in params or any(v is MISSING for v in params.values()):
        raise ValueError(f"robot model {name!r} must give every field a default, "
                         f"max_speed among them, got {sorted(params)}")
    for attr in ("repulsion_defaults", "crossing_repulsion_defaults"):
        if set(getattr(cls, attr)) != set(_REPULSION):
            raise ValueError(f"{name}.{attr} must set {sorted(_REPULSION)}, got "
                             f"{sorted(getattr(cls, attr))}")
    ROBOT_MODELS[name] = cls
    return cls


# ----------------------------------------------------------------------------- models
class CentreSteered:
    """What the models that steer their body centre share: the control points and their
    velocities are copies of the centres' (``control_offset`` 0), the heading plays no
    part (``has_heading`` False), and the slide repulsion defaults are the common ones.
    A new model of that kind subclasses it and adds its fields and ``command``."""

    has_heading: ClassVar[bool] = False
    repulsion_defaults: ClassVar[Mapping[str, float]] = _REPULSION
    crossing_repulsion_defaults: ClassVar[Mapping[str, float]] = _REPULSION

    @property
    def control_offset(self) -> float:
        """0: the controllers steer the body centre."""
        return 0.0

    def control_points(self, pos: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """The body centres, (N, 2) (a copy of ``pos``)."""
        return _centres(pos, heading)

    def control_velocities(self, vel: np.ndarray, heading: np.ndarray,
                           omega: np.ndarray) -> np.ndarray:
        """The body centres' velocities, (N, 2) (a copy of ``vel``)."""
        return _centre_velocities(vel, heading, omega)


@register_robot_model
@dataclass(frozen=True)
class Holonomic(CentreSteered):
    """The paper's double integrator: ``qdot = v``, ``vdot = u``.

    Parameters
    ----------
    max_speed : float
        Speed cap (m/s); the commanded velocity's norm is clipped at it.
    max_accel : float
        Acceleration cap (m/s^2); ``u``'s norm is clipped at it first.

    Notes
    -----
    ``a = clip(u, max_accel)``, ``v_new = clip(v + a dt, max_speed)``, ``omega_cmd = 0``
    (a holonomic robot keeps its heading). The controllers steer the body centre.
    """

    max_speed: float = 1.0
    max_accel: float = 4.0

    name: ClassVar[str] = "holonomic"
    #: ``u`` is an acceleration: the controller keeps its damping term.
    input_kind: ClassVar[str] = "acceleration"

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_speed", validation.positive("max_speed", self.max_speed))
        object.__setattr__(self, "max_accel", validation.positive("max_accel", self.max_accel))

    def command(self, u: np.ndarray, vel: np.ndarray, heading: np.ndarray,
                omega: np.ndarray, dt: float, *, check: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Velocities for the next step from the commanded accelerations.

        Parameters
        ----------
        u : (N, 2) array
            Commanded world-frame accelerations.
        vel : (N, 2) array
            Current world-frame velocities of the body centres.
        heading, omega : (N,) arrays
            Current headings (rad) and angular velocities (rad/s); unused but validated,
            so that every model takes the same inputs.
        dt : float
            Step length (s).
        check : bool
            Validate the inputs (default). ``False`` is for callers that hand in finite
            float64 arrays of matching shapes (the simulation); ``u`` is never modified.

        Returns
        -------
        vel_cmd : (N, 2) array
            ``clip(vel + clip(u, max_accel) dt, max_speed)``.
        omega_cmd : (N,) array
            Zeros.
        """
        if check:
            u, vel, heading, omega, dt = _inputs(u, vel, heading, omega, dt)
        accel = _clip_rows(u.copy(), self.max_accel)
        accel *= dt
        accel += vel
        return _clip_rows(accel, self.max_speed), np.zeros(len(u))


@register_robot_model
@dataclass(frozen=True)
class Kinematic(CentreSteered):
    """The e-puck model of the paper's real experiments: ``qdot = u``.

    Here ``u`` is a velocity, not an acceleration. The paper modified eq. (4) for this
    model "by removing the damping force"; controllers must check :attr:`input_kind`
    (``"velocity"``) and drop their damping term.

    Parameters
    ----------
    max_speed : float
        Speed cap (m/s); ``u``'s norm is clipped at it.
    """

    max_speed: float = 1.0

    name: ClassVar[str] = "kinematic"
    #: ``u`` is a velocity: the controller drops its damping term.
    input_kind: ClassVar[str] = "velocity"

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_speed", validation.positive("max_speed", self.max_speed))

    def command(self, u: np.ndarray, vel: np.ndarray, heading: np.ndarray,
                omega: np.ndarray, dt: float, *, check: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Velocities for the next step: ``clip(u, max_speed)`` and zero turning.

        Parameters
        ----------
        u : (N, 2) array
            Commanded world-frame velocities.
        vel, heading, omega, dt
            As for :meth:`Holonomic.command`; validated but unused (the model has no
            memory of its velocity).

        Returns
        -------
        vel_cmd : (N, 2) array
        omega_cmd : (N,) array
            Zeros.
        """
        if check:
            u, vel, heading, omega, dt = _inputs(u, vel, heading, omega, dt)
        return _clip_rows(u.copy(), self.max_speed), np.zeros(len(u))


@register_robot_model
@dataclass(frozen=True)
class Unicycle:
    """A differential-drive robot steered by the offset-point method.

    The control point ``p = c + b (cos h, sin h)``, a distance ``b = offset`` ahead of the
    wheel axle's centre ``c``, moves holonomically: its velocity is
    ``v_p = v (cos h, sin h) + b w (-sin h, cos h)``, which the matrix
    ``[[cos h, sin h], [-sin h / b, cos h / b]]`` inverts for ``(v, w)``. The controllers
    treat ``p`` as a double integrator: the desired control-point velocity is
    ``v_p' = v_p + clip(u, max_accel) dt``.

    Parameters
    ----------
    max_speed : float
        Cap on the forward speed ``|v|`` of the body centre (m/s).
    max_omega : float
        Cap on the turning rate ``|w|`` (rad/s).
    offset : float
        Distance ``b`` of the control point ahead of the body centre (m), > 0. The
        scenarios set it to ``OFFSET_RADII`` = 0.6 robot radii (``radius_scaled``): the
        default 0.15 m on the 0.25 m P2DX-like robots, 2.1 cm on a 3.5 cm e-puck.
    max_accel : float
        Cap on the norm of ``u`` (m/s^2).

    Notes
    -----
    Saturation is joint: ``(v, w)`` is divided by ``max(1, |v|/max_speed, |w|/max_omega)``,
    so the control point keeps its direction of motion and only slows down. Forward and
    backward motion are both allowed. The world applies ``vel_cmd = v (cos h, sin h)``,
    so any sideways velocity a contact imparted is dropped at the next command, as the
    wheels would.
    """

    max_speed: float = 0.7
    max_omega: float = 2.5
    offset: float = 0.15
    max_accel: float = 4.0

    name: ClassVar[str] = "unicycle"
    #: ``u`` is an acceleration of the control point: the controller keeps its damping.
    input_kind: ClassVar[str] = "acceleration"
    #: the heading decides where the robot can go
    has_heading: ClassVar[bool] = True
    #: a stronger repulsion: the offset points of two robots side by side are closer
    #: than their bodies
    repulsion_defaults: ClassVar[Mapping[str, float]] = MappingProxyType(
        {"k_r": 0.2, "delta": 0.6, "cap": 4.0})
    #: crossing groups meet at an angle: a weaker, longer-ranged repulsion
    crossing_repulsion_defaults: ClassVar[Mapping[str, float]] = MappingProxyType(
        {"k_r": 0.05, "delta": 1.2, "cap": 4.0})
    #: the control point lies a fixed fraction of the robot's size ahead of its axle
    #: (docs/design.md section 7)
    radius_scaled: ClassVar[Mapping[str, float]] = MappingProxyType({"offset": OFFSET_RADII})

    def __post_init__(self) -> None:
        for field in ("max_speed", "max_omega", "offset", "max_accel"):
            object.__setattr__(self, field, validation.positive(field, getattr(self, field)))

    def command(self, u: np.ndarray, vel: np.ndarray, heading: np.ndarray,
                omega: np.ndarray, dt: float, *, check: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Forward and turning speeds that move the control point as ``u`` asks.

        Parameters
        ----------
        u : (N, 2) array
            Commanded world-frame accelerations of the control points.
        vel : (N, 2) array
            Current world-frame velocities of the body centres.
        heading, omega : (N,) arrays
            Current headings (rad) and angular velocities (rad/s).
        dt : float
            Step length (s).

        Returns
        -------
        vel_cmd : (N, 2) array
            ``v (cos h, sin h)``: the body centre's velocity, along the heading.
        omega_cmd : (N,) array
            ``w``.
        """
        if check:
            u, vel, heading, omega, dt = _inputs(u, vel, heading, omega, dt)
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        b = self.offset
        vp = (vel + (b * omega)[:, None] * np.stack([-sin_h, cos_h], axis=1)
              + _clip_norm(u, self.max_accel) * dt)
        v = cos_h * vp[:, 0] + sin_h * vp[:, 1]
        w = (cos_h * vp[:, 1] - sin_h * vp[:, 0]) / b
        scale = np.maximum(1.0, np.maximum(np.abs(v) / self.max_speed,
                                           np.abs(w) / self.max_omega))
        v, w = v / scale, w / scale
        return v[:, None] * np.stack([cos_h, sin_h], axis=1), w

    @property
    def control_offset(self) -> float:
        """``offset``: the controllers steer the point this far ahead of the centre."""
        return self.offset

    def control_points(self, pos: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """The offset points ``pos + offset (cos h, sin h)``, (N, 2)."""
        pos = _array("pos", pos, (None, 2))
        heading = _array("heading", heading, (pos.shape[0],))
        return pos + self.offset * _unit(heading)

    def control_velocities(self, vel: np.ndarray, heading: np.ndarray,
                           omega: np.ndarray) -> np.ndarray:
        """The offset points' velocities ``vel + offset w (-sin h, cos h)``, (N, 2).

        This is the rigid-body velocity of the offset point, whatever direction ``vel``
        has (a contact may push a robot sideways).
        """
        vel = _array("vel", vel, (None, 2))
        heading = _array("heading", heading, (vel.shape[0],))
        omega = _array("omega", omega, (vel.shape[0],))
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        return vel + (self.offset * omega)[:, None] * normal


def model_defaults(name: str, robot_radius: float | None = None) -> dict[str, float]:
    """The parameters of the named model with their default values, in field order
    (what a scenario starts from before its overrides). With ``robot_radius`` (m) the
    model's ``radius_scaled`` parameters are that many radii instead (the unicycle's
    offset: 0.6 r, which is its default 0.15 m at r = 0.25 m)."""
    cls = ROBOT_MODELS[validation.choice("robot_model", name, tuple(ROBOT_MODELS))]
    defaults = {f.name: f.default for f in fields(cls)}
    if robot_radius is not None:
        r = validation.positive("robot_radius", robot_radius)
        for key, radii in getattr(cls, "radius_scaled", {}).items():
            defaults[key] = radii * r
    return defaults


def make_robot_model(name: str, **kwargs: float) -> RobotModel:
    """Build a robot model by name.

    Parameters
    ----------
    name : str
        A key of ``ROBOT_MODELS`` (``"holonomic"``, ``"kinematic"``, ``"unicycle"``
        and any registered since).
    **kwargs
        The model's parameters (see each class).

    Returns
    -------
    RobotModel

    Raises
    ------
    ValueError
        For an unknown name (the message lists the valid ones) or a bad parameter value.
    TypeError
        For a non-string name, an unknown parameter or a non-numeric value.
    """
    cls = ROBOT_MODELS[validation.choice("robot_model", name, tuple(ROBOT_MODELS))]
    valid = {f.name for f in fields(cls)}
    unknown = sorted(set(kwargs) - valid)
    if unknown:
        raise TypeError(f"unknown parameter {unknown[0]!r} for robot model {name!r}; "
                        "valid parameters: " + ", ".join(sorted(valid)))
    return cls(**kwargs)
