"""swarm_envs: PettingZoo environments for robot-swarm navigation under congestion.

Implements "Hierarchical Congestion Control for Robotic Swarms" (Santos & Chaimowicz,
IROS 2011): robots as pymunk circle bodies split into groups, each group abstracted as an
ellipse, the paper's grouping potential, local repulsion and inter-group congestion
avoidance, and congestion metrics.
"""

from swarm_envs.env import SwarmEnv, env, parallel_env, register_environments
from swarm_envs.geometry import Ellipse, intersect
from swarm_envs.scenarios import SCENARIOS, Scenario, make_scenario
from swarm_envs.sim import SimStep, SwarmSim, run_episode

__version__ = "0.1.0"

__all__ = [
    "SCENARIOS",
    "Ellipse",
    "Scenario",
    "SimStep",
    "SwarmEnv",
    "SwarmSim",
    "intersect",
    "env",
    "make_scenario",
    "parallel_env",
    "register_environments",
    "run_episode",
    "__version__",
]

register_environments()
