"""The registry of scripted controllers and the control settings resolved from it.

A robot controller is one registered definition (``register_robot_controller``): its
name, its gains dataclass, where a scenario keeps its default gains, and its command, a
function ``command(scene, gains) -> (N, 2)`` of a ``control.RobotScene`` (the
simulation's state or the robots' observations, so one function serves both the sim's
scripted level and the scripted policies). A group controller is a name and what it
does to the group gains (``"straight"`` turns eq. (5)-(6) off).

``ControlSettings`` holds what a sim, an env and a scripted policy act with: the chosen
controllers, the resolved gains of every robot controller (the scenario's defaults
with the overrides on top), the group gains and whether the robot model is damped.
``resolve_settings`` builds it once; ``SwarmSim.settings`` is the one the env and the
policies bound to it read.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, is_dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from swarm_envs import control, validation

__all__ = [
    "GROUP_CONTROLLERS",
    "ROBOT_CONTROLLERS",
    "ControlSettings",
    "GroupController",
    "RobotController",
    "register_robot_controller",
    "resolve_settings",
]


@dataclass(frozen=True)
class RobotController:
    """One registered robot controller.

    Attributes
    ----------
    name : the registry name (``SwarmSim(robot_controller=name)``, the gain override
        keyword ``name=``).
    gains_type : its gains dataclass; it must have a ``repulsion`` field
        (``control.RepulsionGains``), whose range ``delta + 2 r`` sets the neighbour
        search.
    defaults : the default gains of a scenario (``lambda sc: sc.flat``).
    command : ``command(scene, gains) -> (N, 2)`` robot commands (accelerations, or
        velocities for a velocity-input model) from a ``control.RobotScene``.
    summary : what it does, in one line.
    """

    name: str
    gains_type: type
    defaults: Callable[[Any], Any]
    command: Callable[[control.RobotScene, Any], np.ndarray]
    summary: str


@dataclass(frozen=True)
class GroupController:
    """One group controller of eq. (7): a name and its ``avoidance`` setting (False
    leaves out the deviation term of eq. (5)-(6))."""

    name: str
    avoidance: bool
    summary: str

    def gains(self, gains: control.GroupGains) -> control.GroupGains:
        """``gains`` as this controller acts with them."""
        if gains.avoidance and not self.avoidance:
            return control.replace_gains(gains, avoidance=False)
        return gains


#: The robot controllers by name, in registration order.
ROBOT_CONTROLLERS: dict[str, RobotController] = {}

#: The group controllers by name.
GROUP_CONTROLLERS: Mapping[str, GroupController] = MappingProxyType({
    "avoidance": GroupController("avoidance", True, "eq. (5)-(7): groups avoid each other"),
    "straight": GroupController("straight", False,
                                "eq. (7) without the deviation term: straight to the goal"),
})

_NAME = re.compile(r"[a-z][a-z0-9_]*")


def register_robot_controller(name: str, *, gains_type: type, defaults: Callable[[Any], Any],
                              command: Callable[[control.RobotScene, Any], np.ndarray],
                              summary: str) -> RobotController:
    """Register a robot controller (see ``RobotController``) and return it.

    Raises
    ------
    ValueError
        For a taken or malformed name (lower-case letters, digits, underscores) or the
        name ``"group"`` (the group gains' keyword), a gains type that is not a
        dataclass with a ``repulsion`` field, a ``command`` or ``defaults`` that is not
        callable, or an empty summary.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name == "group":
        raise ValueError(f"robot controller name must be lower-case letters, digits and "
                         f"underscores (not 'group'), got {name!r}")
    if name in ROBOT_CONTROLLERS:
        raise ValueError(f"robot controller name must be new, got {name!r}, which is "
                         "registered")
    if not (isinstance(gains_type, type) and is_dataclass(gains_type)
            and "repulsion" in {f.name for f in fields(gains_type)}):
        raise ValueError(f"gains_type of robot controller {name!r} must be a dataclass "
                         f"with a repulsion field, got {gains_type!r}")
    for label, fn in (("command", command), ("defaults", defaults)):
        if not callable(fn):
            raise ValueError(f"{label} of robot controller {name!r} must be callable, "
                             f"got {fn!r}")
    if not isinstance(summary, str) or not summary.strip():
        raise ValueError(f"summary of robot controller {name!r} must be a non-empty str")
    entry = RobotController(name, gains_type, defaults, command, summary)
    ROBOT_CONTROLLERS[name] = entry
    return entry


register_robot_controller(
    "hierarchical", gains_type=control.HierarchicalGains,
    defaults=lambda scenario: scenario.hierarchical, command=control.hierarchical_command,
    summary="eq. (4): robots follow their group's ellipse")
register_robot_controller(
    "flat", gains_type=control.FlatGains, defaults=lambda scenario: scenario.flat,
    command=control.flat_command,
    summary="the paper's comparison: own goals and local repulsion only")


@dataclass(frozen=True)
class ControlSettings:
    """The resolved settings of the scripted levels (build with ``resolve_settings``).

    Attributes
    ----------
    robot_controller, group_controller : the chosen controllers' names.
    robot_gains : every registered robot controller's gains, by name (the scenario's
        defaults with the overrides on top).
    group : the group gains (the group controller's ``avoidance`` is applied by
        ``group_gains``, not here: these are the gains as configured).
    damping : the robot model takes accelerations (its controllers keep the damping).
    """

    robot_controller: str
    group_controller: str
    robot_gains: Mapping[str, Any]
    group: control.GroupGains
    damping: bool

    @property
    def robot(self) -> RobotController:
        """The chosen robot controller."""
        return ROBOT_CONTROLLERS[self.robot_controller]

    @property
    def gains(self) -> Any:
        """The chosen robot controller's gains."""
        return self.robot_gains[self.robot_controller]

    def group_gains(self, controller: str | None = None) -> control.GroupGains:
        """The group gains as the (named, default the chosen) group controller acts."""
        return GROUP_CONTROLLERS[controller or self.group_controller].gains(self.group)

    def derive(self, robot_controller: str | None = None, group_controller: str | None = None,
               overrides: Mapping[str, object] | None = None) -> ControlSettings:
        """These settings with other controllers and further gain overrides (see
        ``resolve_settings``)."""
        return _resolve(self.robot_gains, self.group, self.damping,
                        robot_controller or self.robot_controller,
                        group_controller or self.group_controller, overrides)


def _resolve(robot_gains: Mapping[str, Any], group: control.GroupGains, damping: bool,
             robot_controller: str, group_controller: str,
             overrides: Mapping[str, object] | None) -> ControlSettings:
    validation.choice("robot_controller", robot_controller, tuple(ROBOT_CONTROLLERS))
    validation.choice("group_controller", group_controller, tuple(GROUP_CONTROLLERS))
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - {*ROBOT_CONTROLLERS, "group"})
    if unknown:
        raise ValueError(f"unknown gain override(s) {unknown}; valid: "
                         f"{sorted({*ROBOT_CONTROLLERS, 'group'})}")
    resolved = {name: control.resolve_gains(robot_gains[name], overrides.get(name), name)
                for name in robot_gains}
    # a dict, not a read-only proxy: the settings travel with a pickled env
    return ControlSettings(robot_controller, group_controller, resolved,
                           control.resolve_gains(group, overrides.get("group"), "group"),
                           bool(damping))


def resolve_settings(scenario: Any, robot_controller: str = "hierarchical",
                     group_controller: str = "avoidance",
                     overrides: Mapping[str, object] | None = None, *,
                     damping: bool = True) -> ControlSettings:
    """The settings of the scripted levels for ``scenario``.

    Parameters
    ----------
    scenario : a ``Scenario``: every robot controller's default gains (``defaults``) and
        the group gains (``scenario.group``).
    robot_controller, group_controller : registered names.
    overrides : gain overrides by controller name (``"hierarchical"``, ``"flat"``, ...)
        and ``"group"``: a gains instance replaces the default, a dict changes some of its
        fields, None keeps it.
    damping : the robot model takes accelerations.

    Raises
    ------
    ValueError
        For an unknown controller or override name (the message lists the valid ones) or
        a bad gain value; TypeError for an override of the wrong type.
    """
    defaults = {name: entry.defaults(scenario) for name, entry in ROBOT_CONTROLLERS.items()}
    return _resolve(defaults, scenario.group, damping, robot_controller, group_controller,
                    overrides)
