"""This package's baselines in the leaderboard's ``swarm_envs.policies`` entry points.

Each entry is plain data (see ``swarm_envs.leaderboard.registry``): the factory, called
as ``factory(info)`` with the episode's ``EnvInfo`` in the env worker, the tracks on
which the policy means something, and what it needs installed. This module imports
nothing, so reading the entries loads no policy code.
"""

ALL_TRACKS = ["robots", "groups", "both"]

hierarchical = {
    "factory": "baselines.scripted:HierarchicalPolicy.for_env",
    "tracks": ALL_TRACKS,
    "description": "the paper: robots follow their ellipse (eq. 4), groups avoid each "
                   "other (eq. 5-7)",
}

local_repulsion = {
    "factory": "baselines.scripted:LocalRepulsionPolicy.for_env",
    "tracks": ["robots", "both"],
    "description": "the paper's comparison: robots to their own goals with local "
                   "repulsion only",
}

straight_groups = {
    "factory": "baselines.scripted:StraightGroupPolicy.for_env",
    "tracks": ["groups", "both"],
    "description": "groups straight to their goals without avoidance (robots as the "
                   "hierarchy's)",
}

orca = {
    "factory": "baselines.registry:make_orca",
    "tracks": ["robots", "both"],
    "description": "robots by ORCA (RVO2) to their own goals; groups straight on the both "
                   "track",
    "requires": ["pyrvo"],
    "install_hint": "install the orca extra: pip install 'swarm_envs[orca]'",
}

random = {
    "factory": "swarm_envs.leaderboard.policies:RandomPolicy.for_env",
    "tracks": ALL_TRACKS,
    "description": "uniform random actions",
}


def make_orca(info):
    """ORCA for the robots; on the both track the groups go straight to their goals."""
    from baselines.orca import ORCAPolicy
    from baselines.scripted import StraightGroupPolicy

    group = StraightGroupPolicy.for_env(info) if info.control == "both" else None
    return ORCAPolicy.for_env(info, group_policy=group)
