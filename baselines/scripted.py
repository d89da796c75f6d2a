"""Scripted baseline policies: the paper's method and the paper's comparison.

A policy drives both levels of a ``SwarmSim`` through ``act(sim)``, which returns the
robot commands (N, 2) and the group accelerations (G, 2) computed from the simulation's
state with the policy's own gains; ``run(scenario, seed)`` plays one episode.

- ``HierarchicalPolicy``: groups avoid each other with eq. (5)-(7); robots follow their
  group's ellipse with eq. (4) (the paper's method).
- ``LocalRepulsionPolicy``: robots go to their own goals with local repulsion only (the
  paper's comparison); the group abstractions move straight to their goals and are not
  used for control.
- ``StraightGroupPolicy``: robots follow their ellipses (eq. (4)) but the groups go
  straight to their goals with no avoidance (an ablation of eq. (5)-(6)).
"""

from __future__ import annotations

import numpy as np

from swarm_envs.control import resolve_gains
from swarm_envs.scenarios import Scenario
from swarm_envs.sim import SwarmSim, run_episode


class _ScriptedPolicy:
    name = ""
    robot_controller = "hierarchical"
    group_controller = "avoidance"

    def __init__(self, *, hierarchical=None, group=None, flat=None) -> None:
        self.overrides = {"hierarchical": hierarchical, "group": group, "flat": flat}

    def make_sim(self, scenario: Scenario | str = "headon", **scenario_kwargs) -> SwarmSim:
        """A simulation whose scripted levels are this policy's controllers and gains."""
        return SwarmSim(scenario, robot_controller=self.robot_controller,
                        group_controller=self.group_controller, **self.overrides,
                        **scenario_kwargs)

    def act(self, sim: SwarmSim) -> tuple[np.ndarray, np.ndarray]:
        """Robot commands (N, 2) and group accelerations (G, 2) for the sim's state."""
        sc = sim.scenario
        robot_defaults = sc.flat if self.robot_controller == "flat" else sc.hierarchical
        robot_gains = resolve_gains(robot_defaults, self.overrides[
            "flat" if self.robot_controller == "flat" else "hierarchical"])
        group_gains = resolve_gains(sc.group, self.overrides["group"])
        return (sim.scripted_robot_actions(controller=self.robot_controller, gains=robot_gains),
                sim.scripted_group_actions(controller=self.group_controller, gains=group_gains))

    def run(self, scenario: Scenario | str = "headon", seed: int | None = None,
            until: str = "passed", **scenario_kwargs) -> dict:
        """Play one episode and return its metrics summary."""
        return run_episode(self.make_sim(scenario, **scenario_kwargs), seed, until=until)


class HierarchicalPolicy(_ScriptedPolicy):
    """The paper's hierarchical congestion control (eq. (4) and eq. (5)-(7))."""

    name = "hierarchical"
    robot_controller = "hierarchical"
    group_controller = "avoidance"


class LocalRepulsionPolicy(_ScriptedPolicy):
    """The paper's comparison: only local repulsive forces, each robot to its own goal."""

    name = "local_repulsion"
    robot_controller = "flat"
    group_controller = "straight"


class StraightGroupPolicy(_ScriptedPolicy):
    """Robots follow their ellipses; groups go straight, without avoidance."""

    name = "straight_groups"
    robot_controller = "hierarchical"
    group_controller = "straight"


POLICIES = {p.name: p for p in (HierarchicalPolicy, LocalRepulsionPolicy, StraightGroupPolicy)}
