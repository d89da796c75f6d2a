"""Where the scripted group level aims its goal force in a scene with obstacles
(docs/design.md section 5.8).

Two rules, applied to the goals of eq. (7) where the group level navigates
(``control.navigates``: by default while the confinement keeps its ellipses off the
obstacles, the groups track):

- follow the roadmap: the goal force points along the first leg of the shortest path
  round the obstacles, as strong as the whole path is long (``Roadmap.paths``,
  ``roadmap.leads``);
- give way in a squeeze: of two groups whose ellipses overlap while one of them is
  squeezed (pressed against an obstacle, flattened by the confinement: its support
  towards the obstacle reaches the margin, to less than ``SQUEEZED_AREA`` of the area
  its robots take on the start lattice, ``n_g max(spacing, 2 r)^2``), the one with the longer way
  left (ties: the higher index) backs off, its goal force reversed, until they no longer
  overlap or neither is squeezed. Without it two groups that meet in a door narrower
  than either push against each other for good; where a door lets the flattened
  groups keep a third of that area, they pass each other in it, and in the open
  eq. (5)-(6) lets them pass.

Both faces use ``steering_goals`` on absolute states: the sim's (``SwarmSim``) and the
one the observation-based policy reconstructs from its group rows
(``baselines.scripted``).
"""

from __future__ import annotations

import numpy as np

from swarm_envs import control, geometry
from swarm_envs.obstacles import StaticScene
from swarm_envs.roadmap import Roadmap, leads

__all__ = ["SQUEEZED_AREA", "needed_area", "pressed", "squeezed", "steering_goals"]

#: How near (m) a flattened ellipse's support must come to the margin off an obstacle
#: to count as pressed against it (float32 observations are exact to far less).
PRESS_TOLERANCE = 1e-3

#: A group pressed against an obstacle is squeezed below this fraction of the area its
#: robots take on the start lattice. Measured on v1's bottleneck entries (groups track,
#: seed 0, while one group was pressed and the two overlapped): the area ratio never
#: fell below 0.56 at the 6 m door, where the groups pass each other, and fell to 0.16
#: at the 3 m door, where they block each other.
SQUEEZED_AREA = 1.0 / 3.0


def pressed(ellipses: np.ndarray, scene: StaticScene, margin: float) -> np.ndarray:
    """(G,) whether each ellipse reaches within ``PRESS_TOLERANCE`` of ``margin`` off
    an obstacle along the direction from the obstacle's nearest point to its centre:
    where the confinement flattens it (``control.confine_groups``)."""
    clear, out_dir = control.obstacle_clearances(ellipses[:, :2], scene)
    support = geometry.ellipse_support(ellipses[:, None, :], out_dir)
    return (support >= clear - margin - PRESS_TOLERANCE).any(axis=1)


def squeezed(ellipses: np.ndarray, needed_areas: np.ndarray, scene: StaticScene,
             margin: float) -> np.ndarray:
    """(G,) whether each ellipse is ``pressed`` against an obstacle with less than
    ``SQUEEZED_AREA`` of ``needed_areas`` (G,), the area its robots take."""
    small = np.pi * ellipses[:, 3] * ellipses[:, 4] < SQUEEZED_AREA * needed_areas
    out = np.zeros(len(ellipses), dtype=bool)
    if small.any():
        out[small] = pressed(ellipses[small], scene, margin)
    return out


def steering_goals(ellipses: np.ndarray, goals: np.ndarray, needed_areas: np.ndarray,
                   roadmap: Roadmap, scene: StaticScene, margin: float, n_groups: int
                   ) -> np.ndarray:
    """(B g, 2) the goals eq. (7)'s goal force aims at: the roadmap's virtual goals, and
    for a group that gives way a goal as far behind it.

    Parameters
    ----------
    ellipses : (B g, 5) the groups' ellipses as shown (confined), world after world.
    goals : (B g, 2) their goals.
    needed_areas : (B g,) the area each group's robots take (``needed_area``).
    roadmap : the scene's roadmap (``Roadmap.for_groups``).
    scene : the static scene.
    margin : the confinement's margin (the robot radius).
    n_groups : g, the groups of each world.
    """
    centres = ellipses[:, :2]
    waypoints, lengths = roadmap.paths(centres, goals)
    lead = leads(centres, waypoints, lengths)
    if n_groups > 1:
        tight = squeezed(ellipses, needed_areas, scene, margin)
        if tight.any():
            lead[_gives_way(ellipses, lengths, tight, n_groups)] *= -1.0
    return centres + lead


def needed_area(group_sizes: np.ndarray, spacing: float, radius: float) -> np.ndarray:
    """(G,) the area (m^2) each group's robots take on the start lattice:
    ``n_g max(spacing, 2 r)^2``."""
    return np.asarray(group_sizes, dtype=float) * max(float(spacing), 2.0 * radius) ** 2


def _gives_way(ellipses: np.ndarray, lengths: np.ndarray, tight: np.ndarray,
               n_groups: int) -> np.ndarray:
    """(B g,) the groups that overlap another of their world with the right of way (a
    shorter way left, or as long and a lower index) while one of the two is
    squeezed (``tight``)."""
    i, j = np.triu_indices(n_groups, 1)
    base = np.arange(len(ellipses) // n_groups)[:, None] * n_groups
    i, j = (base + i).ravel(), (base + j).ravel()
    keep = (tight[i] | tight[j]) & geometry.bounding_circles_overlap(ellipses[i],
                                                                     ellipses[j])
    i, j = i[keep], j[keep]
    out = np.zeros(len(ellipses), dtype=bool)
    if not len(i):
        return out
    meet = geometry.overlap_area_batched(ellipses[i], ellipses[j]) > 0.0
    i, j = i[meet], j[meet]
    # i has the lower index: it keeps the way unless j's way left is shorter
    j_first = lengths[j] < lengths[i]
    out[np.where(j_first, i, j)] = True
    return out
