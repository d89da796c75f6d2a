"""Ellipse geometry of the group abstractions (Santos & Chaimowicz 2011; docs/design.md
sections 2, 3 and 5.1).

Conventions
-----------
An ellipse has centre ``mu = (x, y)``, orientation ``theta``, semi-axis ``s`` along its local
x axis and ``t`` along its local y axis (the abstraction ``a_j = (g_j, p_j)`` of eq. (1)).
In array form an ellipse is a float64 array of shape ``(..., 5)`` with columns
``[x, y, theta, s, t]``. ``psi(q) = R(theta)^T (q - mu)`` maps world points to the local
frame; a local vector goes back to the world by ``R(theta)`` alone.

Every array function takes points of shape ``(..., 2)`` and broadcasts over the leading
dimensions, so that ``points[:, None, :]`` against ``ellipses[None, :, :]`` evaluates every
robot against every group at once. The ``Ellipse`` dataclass is a thin scalar face over
the same functions.

Modules
-------
``frames``           frames, rotations, ellipse arrays, the bounding-circle pre-test,
                     ellipses squashed along the axes or flattened against a wall
``potential_field``  the radial distance ``phi`` and the potential of eq. (2), gradients
``abstraction``      the Belta-Kumar abstraction of a group from its robots
``quartic``          border intersections of many pairs: the quartic in ``exp(i tau)``
``one_pair``         the same for one pair in Python floats (Ferrari's roots)
``intersections``    ``intersect_batched`` and ``intersect``: which of the two to use
``overlap``          overlap area of two filled ellipses
``segment_distance`` the radial distance of a wall segment to an ellipse, its gradient,
                     of many pairs at once; points' distances to segments
``ellipses``         the scalar ``Ellipse``

Every name is used through this package (``from swarm_envs import geometry;
geometry.radial_distance(...)``), the private ones the controller and the tests need
included. Setting one of its names (``monkeypatch.setattr(geometry, "_ferrari", f)`` in a
test) sets it in every submodule that holds the same object under that name, so that the
patch reaches the code that calls it.
"""

from __future__ import annotations

import sys
import types

from swarm_envs.geometry import (
    abstraction,
    ellipses,
    frames,
    intersections,
    one_pair,
    overlap,
    potential_field,
    quartic,
    segment_distance,
)
from swarm_envs.geometry.abstraction import abstraction_from_points, coverage_constant
from swarm_envs.geometry.ellipses import Ellipse
from swarm_envs.geometry.frames import (
    ELLIPSE_FIELDS,
    BoolArray,
    FloatArray,
    bounding_circles_overlap,
    ellipse_support,
    flatten_ellipses,
    local_from_columns,
    rotation_matrix,
    squared_pair_distances,
    squash_ellipses,
    to_local,
    to_world_vectors,
)
from swarm_envs.geometry.intersections import Intersection, intersect, intersect_batched
from swarm_envs.geometry.one_pair import (  # noqa: F401  (used through the package)
    _FLOAT_PAIRS,
    _apart,
    _ferrari,
    _intersect_pair,
    intersect_pair,
)
from swarm_envs.geometry.overlap import overlap_area_batched
from swarm_envs.geometry.potential_field import (
    inside,
    potential,
    potential_gradient,
    potential_gradient_local,
    potential_local,
    radial_distance,
    radial_distance_gradient,
    radial_distance_gradient_local,
    radial_distance_local,
)
from swarm_envs.geometry.segment_distance import (
    point_segment_distance,
    segment_radial_distance,
    segment_radial_distance_gradient,
    segment_radial_distances,
)

__all__ = [
    "ELLIPSE_FIELDS",
    "BoolArray",
    "Ellipse",
    "FloatArray",
    "Intersection",
    "abstraction_from_points",
    "bounding_circles_overlap",
    "coverage_constant",
    "ellipse_support",
    "flatten_ellipses",
    "inside",
    "intersect",
    "intersect_batched",
    "intersect_pair",
    "local_from_columns",
    "overlap_area_batched",
    "point_segment_distance",
    "potential",
    "potential_gradient",
    "potential_gradient_local",
    "potential_local",
    "radial_distance",
    "radial_distance_gradient",
    "radial_distance_gradient_local",
    "radial_distance_local",
    "rotation_matrix",
    "segment_radial_distance",
    "segment_radial_distance_gradient",
    "segment_radial_distances",
    "squared_pair_distances",
    "squash_ellipses",
    "to_local",
    "to_world_vectors",
]

_SUBMODULES = (frames, potential_field, abstraction, quartic, one_pair, intersections,
               overlap, ellipses, segment_distance)


class _Package(types.ModuleType):
    """The package module: setting one of its names sets it in the submodules that hold the
    same object under that name, where the functions that use it look it up."""

    def __setattr__(self, name: str, value: object) -> None:
        current = self.__dict__.get(name, _MISSING)
        if current is not _MISSING:
            for module in _SUBMODULES:
                if module.__dict__.get(name, _MISSING) is current:
                    setattr(module, name, value)
        super().__setattr__(name, value)


_MISSING = object()
sys.modules[__name__].__class__ = _Package
