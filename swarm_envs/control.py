"""The paper's controllers as pure array functions.

Robot level: eq. (3)/(4), the grouping potential summed over the robot's own group and the
groups near it, damping relative to the own group's velocity, and local repulsion F_r.
Group level: eq. (5)-(7), inter-group congestion avoidance from the intersection of the
ellipse borders. The flat controller of the paper's comparison ("only local repulsive
forces") is here too, and the walls (the paper's future work): the robots' share of F_r
from the static scene (``wall_command``) and the group level's wall term
(``obstacle_forces``), both options. Every function takes arrays indexed by robot
(N, ...) or by group (G, ...); ellipses are (G, 5) arrays [x, y, theta, s, t] (see
``geometry``).

Nothing here loops over robots; the only Python loops are over the few rounds of the
batched ellipse intersection inside ``geometry`` (and over its pairs when there are only
a few, solved in floats), and over the two orderings of a single close pair of groups,
which is handled in floats (a batch of one costs more): with two groups the whole of
eq. (5)-(6) runs in floats on geometry's one-pair solver.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, is_dataclass
from typing import Protocol

import numpy as np

from swarm_envs import geometry, validation
from swarm_envs.obstacles import StaticScene

_EPS = 1e-9


def _check_positive(obj: object, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()) -> None:
    """Each field of ``names`` a finite real number > 0 (>= 0 for those of
    ``allow_zero``), named ``<Class>.<field>`` in the error (``validation.real``)."""
    for name in names:
        validation.real(f"{type(obj).__name__}.{name}", getattr(obj, name), low=0.0,
                        low_open=name not in allow_zero)


def _check_flag(obj: object, name: str) -> None:
    validation.flag(f"{type(obj).__name__}.{name}", getattr(obj, name))


def _check_repulsion(obj: object) -> None:
    if not isinstance(obj.repulsion, RepulsionGains):
        raise TypeError(f"{type(obj).__name__}.repulsion must be a RepulsionGains, got "
                        f"{type(obj.repulsion).__name__} (replace_gains converts a dict)")


@dataclass(frozen=True)
class RepulsionGains:
    """Local repulsion F_r between robots (the third term of eq. (3)/(4)).

    Khatib's form on the surface gap ``d = |q_i - q_k| - 2r``:
    ``F_r = k_r (1/d - 1/delta) / d^2`` along the unit vector from k to i, for ``d < delta``,
    with its norm capped at ``cap``.

    ``walls`` adds the same repulsion from the static scene's solids (arena walls and
    obstacles) on the gap ``d = |q_i - p_k| - r`` to each solid's nearest point, and
    takes from the robot's command what pushes into a solid it touches (``wall_command``,
    docs/design.md section 5.7); off by default.
    """

    k_r: float = 0.05
    delta: float = 0.6
    cap: float = 4.0
    walls: bool = False

    def __post_init__(self) -> None:
        _check_positive(self, ("k_r", "delta", "cap"), allow_zero=("k_r",))
        _check_flag(self, "walls")


@dataclass(frozen=True)
class HierarchicalGains:
    """Robot-level gains of eq. (4) for the hierarchical controller.

    Attributes
    ----------
    k1 : gain of the grouping potential term: the wall's peak force (m/s^2).
    k2 : damping gain (relative to the own group's velocity unless ``relative_damping`` is
        False, which gives the literal ``-k2 qdot_i`` of eq. (4)).
    wall_ratio : wall thickness ``1/sqrt(gamma)`` as a fraction of the group's smaller
        semi-axis; gamma is derived from each group's size unless ``gamma`` is given.
    gamma : fixed potential width parameter of eq. (2) for every group, or None.
    release : a robot outside its own ellipse feels no other group's term, only the
        pull back into its own (docs/design.md section 4.5): ``True`` (always),
        ``False``, ``"external"`` (while the group level is driven from outside, by group
        or shape actions: the groups track, as ``GroupGains.confine``) or ``"walls"``
        (the default: as ``"external"``, for the robots within ``RELEASE_WALL_RANGE``
        robot radii of a wall only), so that the paper's method is unchanged and the
        groups track frees robots that another group pins against a wall (section 5.5).
        ``releases`` resolves when it is on.
    repulsion : local repulsion between robots.
    """

    k1: float = 12.0  # the wall's peak force, m/s^2
    k2: float = 2.0
    wall_ratio: float = 0.25
    gamma: float | None = None
    relative_damping: bool = True
    release: bool | str = "walls"
    repulsion: RepulsionGains = RepulsionGains()

    def __post_init__(self) -> None:
        _check_positive(self, ("k1", "k2", "wall_ratio"), allow_zero=("k2",))
        _check_flag(self, "relative_damping")
        if not (isinstance(self.release, (bool, np.bool_)) or (
                isinstance(self.release, str) and self.release in ("external", "walls"))):
            raise validation.ParameterTypeError(
                f"{type(self).__name__}.release must be True, False, 'external' or "
                f"'walls', got {self.release!r}")
        _check_repulsion(self)
        if self.gamma is not None:
            _check_positive(self, ("gamma",))

    def releases(self, external: bool) -> bool:
        """Whether ``release`` is on when the group level is (``external``) or is not
        driven from outside (for ``"walls"``: for the robots near a wall)."""
        return bool(self.release is True or (
            external and isinstance(self.release, str)))


#: ``HierarchicalGains.release="walls"`` releases the robots whose control point is
#: within this many robot radii of a wall (obstacle or arena), so within one radius of
#: touching it.
RELEASE_WALL_RANGE = 2.0


@dataclass(frozen=True)
class FlatGains:
    """The flat baseline (the paper's "only local repulsive forces").

    Each robot is attracted to its own goal, ``k_goal * (goal - q)`` with the distance
    saturated at ``goal_saturation`` metres, damped by ``-k2 qdot``, and repelled by its
    neighbours with the same F_r as the hierarchical robots.
    """

    k_goal: float = 4.0
    goal_saturation: float = 1.0
    k2: float = 2.0
    repulsion: RepulsionGains = RepulsionGains()

    def __post_init__(self) -> None:
        _check_positive(self, ("k_goal", "goal_saturation", "k2"), allow_zero=("k2",))
        _check_repulsion(self)


#: When ``GroupGains.confine`` keeps the abstractions inside the arena.
CONFINE_MODES: tuple[str, ...] = ("external", "always", "never")

#: When the scripted group level steers its goal force along the shortest path round the
#: obstacles (``GroupGains.navigate``): while its ellipses are kept off them, always, never.
NAVIGATE_MODES: tuple[str, ...] = ("confined", "always", "never")

#: The forms of eq. (5)'s crossing force (``GroupGains.eq5``, docs/design.md section
#: 13.1): ``"reinterpreted"`` ``|phi_m(p)| (mu_m - p) / |mu_m - p|``, the default;
#: ``"paper"`` the literal ``phi_m(p) (g_m_hat - p_hat)``, which depends on where the
#: world's origin is.
EQ5_FORMS: tuple[str, ...] = ("reinterpreted", "paper")

#: The robot points a group's abstraction is computed from at reset
#: (``GroupGains.abstraction_points``, docs/design.md section 2): the body centres, or
#: the control points the robots steer (the same for models without an offset point).
ABSTRACTION_POINTS: tuple[str, ...] = ("centres", "control")


@dataclass(frozen=True)
class GroupGains:
    """Group-level gains of eq. (7) and the group's motion limits.

    Attributes
    ----------
    k3 : gain of the deviation force D(m, n) of eq. (6).
    k4 : group damping.
    k_goal, goal_saturation : F_goal = k_goal * (goal - mu) with the distance saturated.
    r_goal : within this distance of its goal a group drops the rotational force R_g
        (the paper's remark: otherwise groups sharing a goal circle forever).
    speed_ratio : the group's speed cap as a fraction of the robots' top speed, so that the
        abstraction never outruns its robots.
    max_accel : norm cap of the group acceleration (m/s^2), applied to scripted and
        external group actions alike.
    avoidance : False gives groups that go straight to their goals (no eq. (5)-(6)).
    k_obstacle : gain of the wall term F_o between each ellipse and the static scene's
        segments (``obstacle_forces``, docs/design.md section 5.7); 0 (default) leaves
        it out.
    confine : when the abstractions are kept inside the arena (``confine_groups``):
        ``"external"`` (default) when the group level is driven from outside (group
        actions or shape control: the groups track), ``"always"`` (the scripted group
        controller too), ``"never"``. The scripted controller is not confined by default:
        it has no term for walls, and unconfined its trajectories are the paper's
        method's (docs/design.md section 5.5).
    confine_squash : how far the arena squashes an ellipse that reaches past a wall
        before it holds the centre, as a fraction of the ellipse's extent along the
        wall's normal, in (0, 1]; 1 holds the centre so that the unsquashed ellipse
        stays inside (``confine_groups``'s ``min_squash``).
    confine_obstacles : whether the confinement keeps the ellipses off the obstacles
        inside the arena too (default): each centre held at least two robot radii out of
        every obstacle, and up to the arena's floor away from passages, each ellipse
        flattened against it until it lies a radius off it (``confine_groups`` with the
        scene; docs/design.md section 5.5).
    navigate : when the scripted group level aims its goal force along the shortest path
        round the obstacles instead of straight at the goal (``NAVIGATE_MODES``,
        ``roadmap.Roadmap``, docs/design.md section 5.8): ``"confined"`` (default) when
        the groups it acts for are kept off the obstacles (``confine`` applies to them
        and ``confine_obstacles``), ``"always"``, ``"never"``. Only scenes with
        obstacles are affected.
    eq5 : the form of eq. (5)'s force between crossing borders (``EQ5_FORMS``):
        ``"reinterpreted"`` (default) or ``"paper"``, the literal
        ``phi_m(p) (g_m_hat - p_hat)`` with unit vectors of world positions, which
        depends on the world's origin (docs/design.md section 13.1).
    abstraction_points : the points the abstraction is computed from at reset
        (``ABSTRACTION_POINTS``): ``"centres"`` (default), the robots' body centres, or
        ``"control"``, the points their controllers steer (the unicycle's offset point).
        The goal regions, checkpoints and the flat baseline's slots stay those of the
        body centres (docs/design.md section 2).
    border_slowdown : the paper's slowing of the ellipse near nonholonomic robots: the
        width, in robot radii, of the band inside the border where a group slows; its
        speed cap is scaled by ``clip(-phi_max / (border_slowdown r), 0, 1)`` with
        ``phi_max`` the largest radial distance of its robots' control points to its
        border (``border_speed_factor``; it stops while a robot is on or outside the
        border). 0 (default) switches it off (docs/design.md section 5.4).
    catch_up : the factor of a group's speed cap while the body centre of one of its
        robots is outside its ellipse (the test of ``out_of_group_fraction``), in
        (0, 1]: a robot that has fallen behind its group then closes in at
        ``1 - catch_up`` of its top speed (``catch_up_factor``, docs/design.md section
        4.5). 1 (default) switches it off; the scenarios set 0.8 under sliding contacts.
    """

    k3: float = 1.0
    k4: float = 1.0
    k_goal: float = 1.0
    goal_saturation: float = 1.0
    r_goal: float = 3.0
    speed_ratio: float = 0.9
    max_accel: float = 2.0
    avoidance: bool = True
    confine: str = "external"
    confine_squash: float = 0.5
    confine_obstacles: bool = True
    navigate: str = "confined"
    eq5: str = "reinterpreted"
    abstraction_points: str = "centres"
    border_slowdown: float = 0.0
    k_obstacle: float = 0.0
    catch_up: float = 1.0

    def __post_init__(self) -> None:
        _check_positive(self, ("k3", "k4", "k_goal", "goal_saturation", "r_goal", "speed_ratio",
                               "max_accel", "border_slowdown", "k_obstacle"),
                        allow_zero=("k3", "k4", "r_goal", "border_slowdown", "k_obstacle"))
        _check_flag(self, "avoidance")
        _check_flag(self, "confine_obstacles")
        validation.choice(f"{type(self).__name__}.confine", self.confine, CONFINE_MODES)
        validation.choice(f"{type(self).__name__}.navigate", self.navigate, NAVIGATE_MODES)
        validation.positive(f"{type(self).__name__}.confine_squash", self.confine_squash,
                            high=1.0)
        validation.choice(f"{type(self).__name__}.eq5", self.eq5, EQ5_FORMS)
        validation.choice(f"{type(self).__name__}.abstraction_points",
                          self.abstraction_points, ABSTRACTION_POINTS)
        validation.positive(f"{type(self).__name__}.catch_up", self.catch_up, high=1.0)


def navigates(gains: GroupGains, external: bool) -> bool:
    """Whether a scripted group level with ``gains`` follows the roadmap: ``external``
    says whether its accelerations reach the sim as group actions (the groups track)
    rather than as the sim's own scripted group level (``GroupGains.navigate``)."""
    if gains.navigate != "confined":
        return gains.navigate == "always"
    confined = gains.confine == "always" or (gains.confine == "external" and external)
    return confined and gains.confine_obstacles


def replace_gains(gains, **changes):
    """``dataclasses.replace`` that names an unknown field in its error; a dict given for a
    nested gains field (``repulsion``) changes some of that field's values."""
    valid = {f.name for f in fields(gains)}
    for key in changes:
        if key not in valid:
            raise ValueError(f"{type(gains).__name__} has no parameter {key!r}; "
                             f"valid: {sorted(valid)}")
    current = {f.name: getattr(gains, f.name) for f in fields(gains)}
    for key, value in changes.items():
        if isinstance(value, dict) and is_dataclass(current[key]):
            changes[key] = replace_gains(current[key], **value)
    return type(gains)(**{**current, **changes})


def resolve_gains(default, value, name: str = "gains"):
    """Gains from an override: None keeps ``default``; an instance of its class replaces
    it; a dict changes some of its fields."""
    if value is None:
        return default
    if isinstance(value, type(default)):
        return value
    if isinstance(value, dict):
        return replace_gains(default, **value)
    raise TypeError(f"{name} must be a {type(default).__name__} or a dict of its fields, "
                    f"got {type(value).__name__}")


def _norm(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # sqrt of the sum of squares: several times faster than np.hypot or np.linalg.norm on
    # these arrays, and the values here are far from overflow
    return np.sqrt(x * x + y * y)


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    norm = _norm(v[..., 0], v[..., 1])
    return v * np.minimum(1.0, cap / np.maximum(norm, _EPS))[..., None]


def local_repulsion(
    positions: np.ndarray, pairs: np.ndarray, radius: float, gains: RepulsionGains
) -> np.ndarray:
    """Sum of F_r over each robot's neighbours (eq. (3)/(4), third term).

    Parameters
    ----------
    positions : (N, 2) robot positions.
    pairs : (M, 2) int array of candidate neighbour pairs (i, k), each pair once; pairs
        whose surface gap is not below ``gains.delta`` contribute nothing.
    radius : robot radius r.
    gains : k_r, delta and the norm cap.

    Returns
    -------
    (N, 2) forces. Each pair contributes equal and opposite forces (Newton's third law).
    """
    n = len(positions)
    if len(pairs) == 0 or gains.k_r == 0:
        return np.zeros((n, 2))
    positions = np.asarray(positions, dtype=float)
    i, k = pairs[:, 0], pairs[:, 1]
    # take is several times faster than fancy indexing for row gathers
    diff = positions.take(i, axis=0)
    diff -= positions.take(k, axis=0)
    dx, dy = diff[:, 0], diff[:, 1]
    dist = _norm(dx, dy)
    gap = np.maximum(dist - 2.0 * radius, 1e-3 * radius)
    inv_gap = 1.0 / gap
    # k_r (1/d - 1/delta) / d^2 is <= 0 exactly where d >= delta, so clipping below at 0
    # is the cut-off at delta
    magnitude = gains.k_r * (inv_gap - 1.0 / gains.delta) * (inv_gap * inv_gap)
    np.minimum(magnitude, gains.cap, out=magnitude)
    np.maximum(magnitude, 0.0, out=magnitude)
    scale = magnitude / np.maximum(dist, _EPS)
    fx, fy = scale * dx, scale * dy
    coincident = dist <= _EPS
    if coincident.any():
        # coincident centres have no direction; a fixed one keeps the push deterministic
        fx[coincident] = magnitude[coincident]
        fy[coincident] = 0.0
    tx = np.bincount(i, weights=fx, minlength=n) - np.bincount(k, weights=fx, minlength=n)
    ty = np.bincount(i, weights=fy, minlength=n) - np.bincount(k, weights=fy, minlength=n)
    clip = np.minimum(1.0, gains.cap / np.maximum(_norm(tx, ty), _EPS))
    out = np.empty((n, 2))
    np.multiply(tx, clip, out=out[:, 0])
    np.multiply(ty, clip, out=out[:, 1])
    return out


def wall_repulsion(points: np.ndarray, scene: StaticScene, radius: float,
                   gains: RepulsionGains) -> np.ndarray:
    """F_r from the static scene (docs/design.md section 5.7): the local repulsion's
    Khatib form on the gap ``d = |q_i - p_k| - r`` between robot i's disc and the nearest
    point ``p_k`` of each solid k (an obstacle polygon, or one arena wall), along the unit
    vector from ``p_k`` to ``q_i``, summed over the solids and clipped to norm ``cap`` (a
    wall has no radius of its own). One term per solid, not per edge: at a polygon's
    corner two edges share the nearest point, and their two terms would push twice.

    Parameters
    ----------
    points : (N, 2) robot control points.
    scene : the walls and obstacles (``StaticScene``).
    radius : robot radius r.
    gains : k_r, delta and the cap of F_r.

    Returns
    -------
    (N, 2) forces.
    """
    points = np.asarray(points, dtype=float)
    if len(points) == 0 or gains.k_r == 0:
        return np.zeros((len(points), 2))
    dist, away = _nearest_of_solids(points, scene)
    return _wall_force(dist, away, radius, gains)


def wall_command(points: np.ndarray, commands: np.ndarray, scene: StaticScene,
                 radius: float, gains: RepulsionGains) -> np.ndarray:
    """The walls in a robot command (eq. (4), and the flat baseline's; docs/design.md
    section 5.7): within one robot radius of a solid, the part of ``commands`` that points
    into it is removed (a wall takes the push, as a contact would), then ``wall_repulsion``
    is added. ``wall_command_nearest`` on the nearest point of each of the scene's solids.

    ``commands`` (N, 2) are the controller's robot commands without the walls; returns
    new (N, 2) commands. Under ``stall`` a robot whose move would overlap a wall does not
    move at all, so a command that leans into the wall, however little, pins it there;
    the removal keeps what slides along the wall.
    """
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return np.array(commands, dtype=float)
    dist, away = _nearest_of_solids(points, scene)
    return wall_command_nearest(commands, dist, away, radius, gains)


def wall_command_nearest(commands: np.ndarray, dist: np.ndarray, away: np.ndarray,
                         radius: float, gains: RepulsionGains) -> np.ndarray:
    """``wall_command`` given each robot's nearest points of the solids, wherever they
    come from: the scene (``wall_command``) or the robots' observations (the scripted
    policies of ``baselines.scripted``).

    Parameters
    ----------
    commands : (N, 2) the controller's robot commands without the walls.
    dist : (N, K) distance from each robot's control point ``q_i`` to the nearest point
        ``p_k`` of solid k; ``inf`` for a slot that holds no solid (it contributes
        nothing).
    away : (N, K, 2) the vectors ``q_i - p_k`` (zero for an ``inf`` slot).
    radius : robot radius r.
    gains : the gains of F_r.

    Returns
    -------
    (N, 2) commands. The removal goes through the solids in slot order: the scene's
    order in ``wall_command``, nearest first in the observations. Where a robot is within
    one radius of two solids whose normals at it are neither orthogonal nor opposite,
    removing the push into one can leave a push into the other and the result depends
    on that order; otherwise the removals commute, up to rounding.
    """
    u = np.array(commands, dtype=float)
    dist = np.asarray(dist, dtype=float)
    away = np.asarray(away, dtype=float)
    touching = dist - radius < radius
    # the solids some robot touches, in slot order (a loop over a few solids, never over
    # robots); the others would remove nothing
    for k in np.flatnonzero(touching.any(axis=0)):
        unit = away[:, k] / np.maximum(dist[:, k], _EPS)[:, None]
        inward = np.minimum(u[:, 0] * unit[:, 0] + u[:, 1] * unit[:, 1], 0.0)
        inward *= touching[:, k]
        u -= inward[:, None] * unit
    return u + _wall_force(dist, away, radius, gains)


def _nearest_of_solids(points: np.ndarray, scene: StaticScene
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) distances of points to the nearest point of each of the scene's K solids and
    the (N, K, 2) vectors from it."""
    dist, away = geometry.point_segment_distance(points, scene.segments)
    rows = np.arange(len(points))[:, None]
    bounds = np.append(scene.solid_starts, len(scene.segments))
    # the nearest edge of each solid (a loop over the few solids, not over robots)
    nearest = np.stack([lo + np.argmin(dist[:, lo:hi], axis=1)
                        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)], axis=1)
    return dist[rows, nearest], away[rows, nearest]


def _wall_force(dist: np.ndarray, away: np.ndarray, radius: float,
                gains: RepulsionGains) -> np.ndarray:
    """F_w of (N, K) distances to the solids' nearest points and (N, K, 2) vectors from
    them (an ``inf`` distance gives nothing), summed over K and clipped to norm ``cap``."""
    gap = np.maximum(dist - radius, 1e-3 * radius)
    magnitude = gains.k_r * (1.0 / gap - 1.0 / gains.delta) / (gap * gap)
    np.clip(magnitude, 0.0, gains.cap, out=magnitude)
    scale = magnitude / np.maximum(dist, _EPS)
    force = np.stack([(scale * away[..., 0]).sum(axis=1),
                      (scale * away[..., 1]).sum(axis=1)], axis=1)
    return _clip_norm(force, gains.cap)


def group_gamma(ellipses: np.ndarray, gains: HierarchicalGains) -> np.ndarray:
    """Potential width gamma of eq. (2) per group: wall thickness ``1/sqrt(gamma)`` at
    ``wall_ratio`` of the group's smaller semi-axis, unless fixed by ``gains.gamma``."""
    if gains.gamma is not None:
        return np.full(len(ellipses), float(gains.gamma))
    small = np.minimum(ellipses[:, 3], ellipses[:, 4])
    return 1.0 / (gains.wall_ratio * small) ** 2


# columns of the per-group table that ``_grouping_terms`` gathers per (robot, group) term
_CX, _CY, _COS, _SIN, _INV_S, _INV_T, _INV_S2, _INV_T2, _NEG_GAMMA, _BOWL, _REACH, _SMALL = (
    range(12))
_E_HALF = float(np.exp(0.5))
# below this many (robot, other group) pairs every pair is evaluated in one batch: cheaper
# than finding the few that are within reach
_DENSE_MAX = 800


def _group_table(ellipses: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """(G, 12) per-group constants of the grouping term (columns ``_CX`` ... ``_SMALL``)."""
    table = np.empty((len(ellipses), 12))
    table[:, _CX:_CY + 1] = ellipses[:, 0:2]
    np.cos(ellipses[:, 2], out=table[:, _COS])
    np.sin(ellipses[:, 2], out=table[:, _SIN])
    np.divide(1.0, ellipses[:, 3:5], out=table[:, _INV_S:_INV_T + 1])
    np.square(table[:, _INV_S:_INV_T + 1], out=table[:, _INV_S2:_INV_T2 + 1])
    np.negative(gamma, out=table[:, _NEG_GAMMA])
    root = np.sqrt(gamma)
    # 2 gamma over the bowl's steepest slope sqrt(2 gamma) e^-1/2
    np.multiply(root, np.sqrt(2.0) * _E_HALF, out=table[:, _BOWL])
    np.divide(3.0, root, out=table[:, _REACH])  # three wall thicknesses 1/sqrt(gamma)
    np.minimum(ellipses[:, 3], ellipses[:, 4], out=table[:, _SMALL])
    return table


def _grouping_terms(
    qx: np.ndarray, qy: np.ndarray, table: np.ndarray, own: bool | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World-frame terms of eq. (4)'s grouping sum for M (point, group) pairs, each clipped
    to norm 1, the points' distances to the groups' centres and their radial distances
    phi to the groups' borders.

    ``table`` is (M, 12), the group's row of ``_group_table`` for each pair. ``own`` (a
    bool, or an (M,) bool array) selects the one-sided correction: outside the own border
    the term is a unit pull inwards; inside another group's border a unit push outwards,
    and beyond three wall thicknesses outside it nothing. One local-frame transform serves
    phi, grad phi and the bowl; ``r`` and ``rho`` are shared by all three.
    """
    c, s = table[:, _COS], table[:, _SIN]
    dx, dy = qx - table[:, _CX], qy - table[:, _CY]
    x = c * dx + s * dy  # psi(q) = R(theta)^T (q - mu)
    y = c * dy - s * dx
    r = _norm(x, y)
    rho = _norm(x * table[:, _INV_S], y * table[:, _INV_T])
    with np.errstate(divide="ignore", invalid="ignore"):  # the centre is patched below
        inv_rho = 1.0 / rho
        border = r * inv_rho
        phi = r - border  # r (1 - 1/rho), accurate near the centre
        # grad phi = (q/r)(1 - 1/rho) + (r/rho^3) (x/s^2, y/t^2)
        radial = (1.0 - inv_rho) / r
        shape = border * inv_rho * inv_rho
        gx = x * (radial + shape * table[:, _INV_S2])
        gy = y * (radial + shape * table[:, _INV_T2])
    centre = r <= _EPS
    if centre.any():
        # as geometry.radial_distance(_gradient): phi = r - min(s, t) where rho vanishes,
        # and no gradient within eps of the centre
        at_centre = rho == 0.0
        phi[at_centre] = r[at_centre] - table[at_centre, _SMALL]
        gx[centre] = 0.0
        gy[centre] = 0.0
    g_norm = _norm(gx, gy)
    # -grad f = 2 gamma phi f grad phi over the steepest slope, its norm clipped to 1:
    # b / max(|b| |grad phi|, 1)
    bowl = table[:, _BOWL] * phi * np.exp(table[:, _NEG_GAMMA] * (phi * phi))
    k = bowl / np.maximum(np.abs(bowl) * g_norm, 1.0)
    unit = 1.0 / np.maximum(g_norm, _EPS)
    if own is True:
        np.copyto(k, -unit, where=phi > 0.0)
    elif own is False:
        np.copyto(k, unit, where=phi < 0.0)
        k *= phi < table[:, _REACH]
    else:
        np.copyto(k, -unit, where=own & (phi > 0.0))
        np.copyto(k, unit, where=~own & (phi < 0.0))
        k *= own | (phi < table[:, _REACH])
    lx, ly = k * gx, k * gy
    return c * lx - s * ly, s * lx + c * ly, r, phi


def _within_reach(
    px: np.ndarray, py: np.ndarray, own_group: np.ndarray, r: np.ndarray,
    ellipses: np.ndarray, table: np.ndarray, per_world: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(robot, other group of its world) pairs that may be within three wall thicknesses
    of that group's border: a superset, tested exactly by ``_grouping_terms``.

    phi is at least the centre distance minus the larger semi-axis, so group b is out of
    reach of a robot farther than ``reach_b = max(s_b, t_b) + 3/sqrt(gamma_b)`` from its
    centre. By the triangle inequality a robot of group a at ``r`` from a's centre is that
    far when ``r <= |mu_a - mu_b| - reach_b``; this prunes whole groups (by their farthest
    robot) and then robots, before the distance test of the rest. Groups ``w per_world``
    to ``(w + 1) per_world - 1`` form world w; only groups of one world are paired.
    """
    g = per_world
    b = len(ellipses) // g
    slack = 1.0 + 1e-6  # for rounding: the bounds must not lose a pair
    reach = (np.maximum(ellipses[:, 3], ellipses[:, 4]) + table[:, _REACH]) * slack
    farthest = np.zeros(len(ellipses))
    np.maximum.at(farthest, own_group, r)
    e = ellipses.reshape(b, g, 5)
    ddx = e[:, :, None, 0] - e[:, None, :, 0]
    ddy = e[:, :, None, 1] - e[:, None, :, 1]
    bound = _norm(ddx, ddy) / slack - reach.reshape(b, 1, g)  # (world, a, b)
    bound[:, np.arange(g), np.arange(g)] = np.inf
    pair = farthest.reshape(b, g, 1) * slack > bound
    if not pair.any():
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    rows = np.flatnonzero(r * slack > bound.min(axis=2).ravel().take(own_group))
    wanted = pair.any(axis=1)  # (world, b): groups some robot of the world may reach
    cols = np.flatnonzero(wanted.any(axis=0))  # group slots wanted in some world
    # (slot, robot) layout: the long axis innermost broadcasts fastest
    base = (own_group.take(rows) // g) * g
    groups = base + cols[:, None]
    cx = ellipses[:, 0].take(groups) - px.take(rows)
    cx *= cx
    cy = ellipses[:, 1].take(groups) - py.take(rows)
    cy *= cy
    cx += cy
    cand = cx < reach.take(groups) ** 2
    cand &= own_group.take(rows) != groups
    cand &= wanted.ravel().take(groups)
    flat = np.flatnonzero(cand)
    return rows.take(flat % len(rows)), groups.ravel().take(flat)


def _release(fx: np.ndarray, fy: np.ndarray, phi: np.ndarray, own: np.ndarray,
             m: int, eligible: np.ndarray | None) -> None:
    """Zero, in place, the other groups' terms of every robot outside its own border
    (and ``eligible``, (N,) bool, where given): ``fx``, ``fy``, ``phi`` and ``own`` are
    (N m,) rows of N robots times m groups."""
    outside = (phi.reshape(-1, m) * own.reshape(-1, m)).sum(axis=1) > 0.0
    if eligible is not None:
        outside &= eligible
    drop = (outside[:, None] & ~own.reshape(-1, m)).ravel()
    fx[drop] = 0.0
    fy[drop] = 0.0


def grouping_force(
    points: np.ndarray,
    own_group: np.ndarray,
    ellipses: np.ndarray,
    gamma: np.ndarray,
    k1: float,
    groups_per_world: int | None = None,
    release: bool = False,
) -> np.ndarray:
    """The grouping term of eq. (4): ``-k1 sum_j R(theta_j) grad f(psi_j(q_i), a_j)``.

    Each group's ``grad f`` is divided by the bowl's steepest slope ``sqrt(2 gamma) e^-1/2``,
    so that ``k1`` is the wall's peak force (m/s^2) whatever the wall's thickness: gamma is
    derived from each group's size, and the wall must push alike in small and large groups.

    The sum runs over the robot's own group and every other group whose wall is within
    three wall thicknesses. Two one-sided corrections of the bowl of eq. (2), both taken
    from the feasibility prototypes (DESIGN 3):

    - a robot outside its own border gets a constant inward pull along ``-grad phi`` of
      the wall's peak force, instead of the bowl's outer slope, which would
      push it further out and strand it;
    - a robot inside another group's border gets the same constant push outwards, instead
      of the inner slope, which would pull it deeper into the other group.

    grad phi has an angular part that grows like 1/r near the centre of an elongated
    ellipse; each group's term is clipped to norm 1 (before ``k1``) to keep ``k1`` the
    peak force there too.

    Small problems evaluate every (robot, group of its world) pair in one batch; larger
    ones the own group for every robot and only the (robot, other group) pairs that can be
    within reach (``_within_reach``).

    Parameters
    ----------
    points : (N, 2) controlled points.
    own_group : (N,) int group index of each robot.
    ellipses : (G, 5) group abstractions.
    gamma : (G,) potential width per group.
    k1 : gain.
    groups_per_world : the groups form worlds of this many groups (groups ``w m`` to
        ``w m + m - 1`` are world w's), and a robot feels only the groups of its own
        world. None: every group is of one world.
    release : a robot outside its own border feels no other group (its own pull alone);
        an (N,) bool array releases only the robots it marks.

    Returns
    -------
    (N, 2) world-frame force.
    """
    points = np.asarray(points, dtype=float)
    ellipses = np.asarray(ellipses, dtype=float)
    own_group = np.asarray(own_group)
    n, g = len(points), len(ellipses)
    eligible = None
    if isinstance(release, np.ndarray):
        eligible = validation.bool_array("release", release, (n,))
        release = bool(eligible.any())
    else:
        release = validation.flag("release", release)
    out = np.empty((n, 2))
    if n == 0:
        return out
    table = _group_table(ellipses, np.asarray(gamma, dtype=float))
    px, py = points[:, 0], points[:, 1]
    m = g if groups_per_world is None else int(groups_per_world)
    if 1 < m and n * (m - 1) <= _DENSE_MAX:
        if m == g:
            own = (own_group[:, None] == np.arange(g)).ravel()
            rows = np.tile(table, (n, 1))
        else:
            groups = (own_group // m * m)[:, None] + np.arange(m)
            own = (own_group[:, None] == groups).ravel()
            rows = table.take(groups.ravel(), axis=0)
        fx, fy, _, phi = _grouping_terms(np.repeat(px, m), np.repeat(py, m), rows, own)
        if release:
            _release(fx, fy, phi, own, m, eligible)
        np.sum(fx.reshape(n, m), axis=1, out=out[:, 0])
        np.sum(fy.reshape(n, m), axis=1, out=out[:, 1])
    else:
        fx, fy, r, phi = _grouping_terms(px, py, table.take(own_group, axis=0), own=True)
        out[:, 0], out[:, 1] = fx, fy
        if m > 1:
            robots, groups = _within_reach(px, py, own_group, r, ellipses, table, m)
            if release and len(robots):
                keep = phi.take(robots) <= 0.0
                if eligible is not None:
                    keep |= ~eligible.take(robots)
                robots, groups = robots[keep], groups[keep]
            if len(robots):
                ox, oy, _, _ = _grouping_terms(px.take(robots), py.take(robots),
                                            table.take(groups, axis=0), own=False)
                out[:, 0] += np.bincount(robots, weights=ox, minlength=n)
                out[:, 1] += np.bincount(robots, weights=oy, minlength=n)
    out *= k1
    return out


def grouping_force_slots(
    points: np.ndarray,
    ellipses: np.ndarray,
    own_slot: int | np.ndarray,
    gamma: np.ndarray,
    k1: float,
    valid: np.ndarray | None = None,
    release: bool = False,
) -> np.ndarray:
    """The grouping term of eq. (4), ``-k1 sum_j R(theta_j) grad f(psi_j(q_i), a_j)``, for
    robots that each see their own list of ellipses.

    ``grouping_force`` evaluates every robot against one shared list of groups indexed
    by absolute group number; here robot i sees the S ellipses ``ellipses[i]`` (for
    example its observation: its own group and the nearby groups, in a frame of its
    own), of which slot ``own_slot[i]`` is its own group. The per-group term is the same
    fused kernel (``_grouping_terms``): the potential of eq. (2) normalised by the bowl's
    steepest slope, the one-sided walls (a constant inward pull outside the own border,
    a constant outward push inside another group's border), only other groups within
    three wall thicknesses, each group's term clipped to norm 1 before the sum.

    Parameters
    ----------
    points : (N, 2) robot positions, in the frame of the ellipses of their rows.
    ellipses : (N, S, 5) ellipses ``[x, y, theta, s, t]`` per robot.
    own_slot : int, or (N,) ints in [0, S): the robot's own group's slot.
    gamma : (N, S) potential width of eq. (2) per slot (``group_gamma``), or broadcastable
        to (N, S).
    k1 : gain (the wall's peak force, m/s^2).
    valid : (N, S) bool, optional
        Real slots; the others (padding, whose ellipse must still be non-degenerate)
        contribute nothing. Default: every slot.
    release : a robot outside its own border feels no other group (its own pull alone).

    Returns
    -------
    (N, 2) world-frame force.
    """
    release = validation.flag("release", release)
    points = np.asarray(points, dtype=float)
    ellipses = np.asarray(ellipses, dtype=float)
    n, s = ellipses.shape[:2]
    out = np.zeros((n, 2))
    if n == 0 or s == 0:
        return out
    gamma = np.asarray(gamma, dtype=float)
    if gamma.shape != (n, s):
        gamma = np.broadcast_to(gamma, (n, s))
    table = _group_table(ellipses.reshape(n * s, 5), gamma.reshape(n * s))
    own = np.zeros((n, s), dtype=bool)
    if isinstance(own_slot, (int, np.integer)):
        own[:, own_slot] = True
    else:
        own[np.arange(n), own_slot] = True
    if valid is not None:
        # a padding slot is another group that is never within reach: its term is 0
        padding = ~np.asarray(valid, dtype=bool).ravel()
        table[padding, _REACH] = -np.inf
        own.ravel()[padding] = False
    fx, fy, _, phi = _grouping_terms(points[:, 0].repeat(s), points[:, 1].repeat(s), table,
                                     own.ravel())
    if release:
        _release(fx, fy, phi, own.ravel(), s, None)
    np.add.reduce(fx.reshape(n, s), axis=1, out=out[:, 0])
    np.add.reduce(fy.reshape(n, s), axis=1, out=out[:, 1])
    out *= k1
    return out


class RobotScene(Protocol):
    """What a robot controller reads about the N robots it commands: the simulation's
    state (``ArrayScene``) or their observations (each robot in a frame of its own, as
    ``baselines.scripted`` rebuilds it). Robot controllers are functions
    ``command(scene, gains) -> (N, 2)`` of this and their gains (``swarm_envs.controllers``
    registers them)."""

    #: whether the robot model takes accelerations (the damping term applies) or
    #: velocities (it is dropped)
    damping: bool

    @property
    def points(self) -> np.ndarray:
        """(N, 2) control points."""

    @property
    def velocities(self) -> np.ndarray:
        """(N, 2) their velocities."""

    @property
    def goals(self) -> np.ndarray:
        """(N, 2) each robot's own goal (the flat baseline's)."""

    @property
    def group_velocities(self) -> np.ndarray:
        """(N, 2) the velocity of each robot's own group."""

    def grouping(self, gains: HierarchicalGains) -> np.ndarray:
        """(N, 2) the grouping term of eq. (4), ``-k1 sum_j R_j grad f_j``."""

    def repulsion(self, gains: RepulsionGains) -> np.ndarray:
        """(N, 2) the sum of F_r over each robot's neighbours."""


@dataclass(frozen=True)
class ArrayScene:
    """The robots of a simulation as a ``RobotScene``: every robot against one shared
    list of groups (``grouping_force``), its neighbours given as ``pairs`` of rows.

    ``groups_per_world`` splits the groups into worlds (see ``grouping_force``); the
    neighbour ``pairs`` must then pair robots of one world only. ``goals`` is needed by
    the flat controller, ``own_group``, ``ellipses`` and ``group_state`` (the (G, 2)
    group velocities) by eq. (4). ``external``: the group level is driven from outside
    this step (``HierarchicalGains.releases``); ``near_wall``: (N,) the robots within
    ``RELEASE_WALL_RANGE`` radii of a wall, whom ``release="walls"`` releases (none
    when None).
    """

    points: np.ndarray
    velocities: np.ndarray
    pairs: np.ndarray
    radius: float
    damping: bool = True
    goals: np.ndarray | None = None
    own_group: np.ndarray | None = None
    ellipses: np.ndarray | None = None
    group_state: np.ndarray | None = None
    groups_per_world: int | None = None
    external: bool = False
    near_wall: np.ndarray | None = None

    @property
    def group_velocities(self) -> np.ndarray:
        return np.take(self.group_state, self.own_group, axis=0)

    def grouping(self, gains: HierarchicalGains) -> np.ndarray:
        gamma = group_gamma(self.ellipses, gains)
        release: bool | np.ndarray = gains.releases(self.external)
        if release and gains.release == "walls":
            release = False if self.near_wall is None else self.near_wall
        return grouping_force(self.points, self.own_group, self.ellipses, gamma, gains.k1,
                              self.groups_per_world, release)

    def repulsion(self, gains: RepulsionGains) -> np.ndarray:
        return local_repulsion(self.points, self.pairs, self.radius, gains)


def hierarchical_command(scene: RobotScene, gains: HierarchicalGains) -> np.ndarray:
    """Robot control of eq. (4), the hierarchical method's robot level.

    ``u_i = -k1 sum_j R_j grad f_j - k2 (qdot_i - gdot_{j(i)}) + sum_k F_r(q_i, q_k)``

    Without damping (the kinematic e-puck model, where ``qdot = u``) the damping term is
    dropped and the own group's velocity is fed forward instead, so that robots move with
    their group (the paper adds the group velocity "for better alignment").

    Returns
    -------
    (N, 2) commanded acceleration (or velocity for the kinematic model).
    """
    u = scene.grouping(gains)
    if scene.damping:
        if gains.relative_damping:
            u -= gains.k2 * (scene.velocities - scene.group_velocities)
        else:
            u -= gains.k2 * scene.velocities
    else:
        u += scene.group_velocities
    u += scene.repulsion(gains.repulsion)
    return u


def flat_command(scene: RobotScene, gains: FlatGains) -> np.ndarray:
    """The paper's comparison: goal attraction, damping and local repulsion only.

    ``u_i = k_goal * sat(goal_i - q_i) - k2 qdot_i + sum_k F_r(q_i, q_k)``; the kinematic
    model drops the damping term.
    """
    to_goal = scene.goals - scene.points
    u = to_goal * (gains.k_goal * np.minimum(
        1.0, gains.goal_saturation / np.maximum(_norm(to_goal[:, 0], to_goal[:, 1]), _EPS)
    ))[:, None]
    if scene.damping:
        u -= gains.k2 * scene.velocities
    u += scene.repulsion(gains.repulsion)
    return u


def hierarchical_robot_control(
    points: np.ndarray,
    velocities: np.ndarray,
    own_group: np.ndarray,
    ellipses: np.ndarray,
    group_velocities: np.ndarray,
    pairs: np.ndarray,
    radius: float,
    gains: HierarchicalGains,
    damping: bool = True,
    groups_per_world: int | None = None,
) -> np.ndarray:
    """``hierarchical_command`` (eq. (4)) on arrays: N robots at ``points`` of groups
    ``own_group`` among the (G, 5) ``ellipses`` moving at ``group_velocities`` (G, 2),
    neighbours ``pairs``; see ``ArrayScene``."""
    return hierarchical_command(ArrayScene(points, velocities, pairs, radius, damping,
                                           None, own_group, ellipses, group_velocities,
                                           groups_per_world), gains)


def flat_robot_control(
    points: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    pairs: np.ndarray,
    radius: float,
    gains: FlatGains,
    damping: bool = True,
) -> np.ndarray:
    """``flat_command`` on arrays: N robots at ``points`` going to ``goals``, neighbours
    ``pairs``; see ``ArrayScene``."""
    return flat_command(ArrayScene(points, velocities, pairs, radius, damping, goals), gains)


@functools.lru_cache(maxsize=64)
def _group_pairs(g: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(g, k=1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def _radial_distance(px: np.ndarray, py: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``geometry.radial_distance`` of points (px, py) against ellipse rows e (M, 5), for
    the few pairs of the group level: the same formula without the general broadcasting."""
    c, s = np.cos(e[:, 2]), np.sin(e[:, 2])
    dx, dy = px - e[:, 0], py - e[:, 1]
    x, y = c * dx + s * dy, c * dy - s * dx
    r = _norm(x, y)
    rho = _norm(x / e[:, 3], y / e[:, 4])
    at_centre = rho == 0.0
    if at_centre.any():
        border = np.minimum(e[:, 3], e[:, 4])
        border[~at_centre] = r[~at_centre] / rho[~at_centre]
        return r - border
    return r - r / rho


def _radial_distance_float(px: float, py: float, e: list[float]) -> float:
    """``geometry.radial_distance`` of one point against one ellipse, in floats."""
    c, s = math.cos(e[2]), math.sin(e[2])
    dx, dy = px - e[0], py - e[1]
    x, y = c * dx + s * dy, c * dy - s * dx
    r = math.hypot(x, y)
    rho = math.hypot(x / e[3], y / e[4])
    return r - (min(e[3], e[4]) if rho == 0.0 else r / rho)


def _unit_float(x: float, y: float) -> tuple[float, float]:
    """The unit vector of (x, y); (0, 0) for the origin itself."""
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 0.0 else (0.0, 0.0)


def _pair_deviation(
    a: list[float], b: list[float], goal_a: list[float], goal_b: list[float],
    crossings: list[Sequence[float]], coincident: bool, eq5: str = "reinterpreted",
) -> tuple[tuple[float, float], tuple[float, float]]:
    """F_g(a, b) and F_g(b, a) of one pair, in floats: ``deviation_forces``' cases."""
    if crossings:
        px = sum(p[0] for p in crossings) / len(crossings)
        py = sum(p[1] for p in crossings) / len(crossings)
    nested = (not crossings and not coincident
              and (_radial_distance_float(a[0], a[1], b) < 0.0
                   or _radial_distance_float(b[0], b[1], a) < 0.0))
    out = []
    for m, n, goal in ((a, b, goal_a), (b, a, goal_b)):
        small = min(m[3], m[4])
        if coincident:
            depth, vx, vy = small, 0.0, 0.0
        elif crossings and eq5 == "paper":
            # the literal eq. (5): phi_m(p) (g_m_hat - p_hat), unit vectors of positions
            phi = _radial_distance_float(px, py, m)
            (gx, gy), (qx, qy) = _unit_float(m[0], m[1]), _unit_float(px, py)
            out.append((phi * (gx - qx), phi * (gy - qy)))
            continue
        elif crossings:
            depth, vx, vy = abs(_radial_distance_float(px, py, m)), m[0] - px, m[1] - py
        elif nested:
            depth, vx, vy = min(small, n[3], n[4]), m[0] - n[0], m[1] - n[1]
        else:
            out.append((0.0, 0.0))
            continue
        v_norm = math.hypot(vx, vy)
        if v_norm > 1e-6 * small:
            scale = depth / max(v_norm, _EPS)
            out.append((scale * vx, scale * vy))
            continue
        # no direction from the geometry: to the right of the direction to the goal
        tx, ty = goal[0] - m[0], goal[1] - m[1]
        t_norm = math.hypot(tx, ty)
        ux, uy = (tx / t_norm, ty / t_norm) if t_norm > _EPS else (1.0, 0.0)
        out.append((depth * uy, -depth * ux))
    return out[0], out[1]


def deviation_forces(
    ellipses: np.ndarray, goals: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
    eq5: str = "reinterpreted",
) -> tuple[np.ndarray, np.ndarray]:
    """F_g(m, n) of eq. (5) for every ordered pair of groups, summed over n.

    ``pairs`` are the groups that may interact, as index arrays ``(i, j)`` with
    ``i < j`` (e.g. the pairs within each world of a batch); by default every pair. Only
    pairs whose bounding circles overlap are intersected (batched). For each pair:

    - z > 0 crossing points: p is their centroid, the depth ``|phi_m(p)|`` and the force
      ``depth * (mu_m - p) / |mu_m - p|``. (The literal ``g_hat - p_hat`` of eq. (5) is a
      difference of unit vectors and depends on the world origin; the intended direction
      is from p to the group's centre.) Tangency gives depth 0 and no force. With
      ``eq5="paper"`` the force is the literal ``phi_m(p) (g_m_hat - p_hat)``, ``x_hat =
      x / |x|`` of the world positions (0 at the origin), docs/design.md section 13.1.
    - no crossing but one ellipse inside the other: pushed apart along the centre line with
      the smaller ellipse's smaller semi-axis as depth.
    - coincident borders (z = infinity), or p at the centre: a deterministic symmetry break,
      to the right of the direction to the goal.

    Returns
    -------
    (G, 2) array of ``sum_n F_g(m, n)`` and the (G, 2) array of the rotational part
    ``sum_n R_g(m, n)`` with ``R_g = (-F_y, F_x)`` (both groups then swerve to their own
    right: "keep right").
    """
    validation.choice("eq5", eq5, EQ5_FORMS)
    ellipses = np.asarray(ellipses, dtype=float)
    g = len(ellipses)
    fg = np.zeros((g, 2))
    i, j = _group_pairs(g) if pairs is None else pairs
    if len(i) == 0:
        return fg, fg.copy()
    if len(i) == 1:
        # one pair (always so with two groups): the bounding-circle test, the
        # intersection (geometry's one-pair solver) and the cases of the force in floats,
        # without the overhead of a batch
        m, n = int(i[0]), int(j[0])
        a, b = ellipses[m].tolist(), ellipses[n].tolist()
        if (math.hypot(a[0] - b[0], a[1] - b[1])
                > (max(a[3], a[4]) + max(b[3], b[4])) * (1.0 + 1e-9)):
            return fg, fg.copy()
        crossings, coincident = geometry.intersect_pair(a, b)
        goals = np.asarray(goals, dtype=float)
        fa, fb = _pair_deviation(a, b, goals[m].tolist(), goals[n].tolist(), crossings,
                                 coincident, eq5)
        fg[m], fg[n] = fa, fb
        return fg, np.stack([-fg[:, 1], fg[:, 0]], axis=1)
    else:
        cx, cy = ellipses[:, 0], ellipses[:, 1]
        large = np.maximum(ellipses[:, 3], ellipses[:, 4])
        # geometry.bounding_circles_overlap, with its slack
        close = (_norm(cx[i] - cx[j], cy[i] - cy[j])
                 <= (large[i] + large[j]) * (1.0 + 1e-9))
        if not close.any():
            return fg, fg.copy()
        i, j = i[close], j[close]
    # the crossing points of a pair are the same seen from either group: solve once
    points, valid, coincident = geometry.intersect_batched(ellipses[i], ellipses[j])
    if len(i) == 1:
        # a single close pair: the same cases in floats
        m, n = int(i[0]), int(j[0])
        goals = np.asarray(goals, dtype=float)
        fg[m], fg[n] = _pair_deviation(
            ellipses[m].tolist(), ellipses[n].tolist(), goals[m].tolist(),
            goals[n].tolist(), points[0][valid[0]].tolist(), bool(coincident[0]), eq5)
        return fg, np.stack([-fg[:, 1], fg[:, 0]], axis=1)
    count = valid.sum(axis=1)
    centroid = (points * valid[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    crossing = count > 0
    p = len(i)
    # ordered pairs (m, n): first (i, j), then (j, i)
    m_idx = np.concatenate([i, j])
    a = ellipses[m_idx]
    mu_n = ellipses[np.concatenate([j, i]), :2]
    # one batch of phi: the centroid against m (the depth), n's centre against m (nesting)
    phi = _radial_distance(np.concatenate([centroid[:, 0], centroid[:, 0], mu_n[:, 0]]),
                           np.concatenate([centroid[:, 1], centroid[:, 1], mu_n[:, 1]]),
                           np.concatenate([a, a]))
    crossing2 = np.concatenate([crossing, crossing])
    # the direction's vector: away from the centroid when crossing, else away from n
    base = np.where(crossing2[:, None], np.concatenate([centroid, centroid]), mu_n)
    vx, vy = a[:, 0] - base[:, 0], a[:, 1] - base[:, 1]
    small_axis = np.minimum(a[:, 3], a[:, 4])
    depth = np.abs(phi[:2 * p]) * crossing2
    # nested without crossing: one centre inside the other ellipse
    inside = phi[2 * p:] < 0.0
    nested = ~crossing & ~coincident & (inside[:p] | inside[p:])
    if nested.any():
        nested_depth = np.minimum(small_axis[:p], small_axis[p:])
        depth = np.where(np.concatenate([nested, nested]),
                         np.concatenate([nested_depth, nested_depth]), depth)
    if coincident.any():
        coincident2 = np.concatenate([coincident, coincident])
        depth = np.where(coincident2, small_axis, depth)
        vx, vy = vx * ~coincident2, vy * ~coincident2
    v_norm = _norm(vx, vy)
    scale = depth / np.maximum(v_norm, _EPS)
    fx, fy = scale * vx, scale * vy
    weak = v_norm <= 1e-6 * small_axis
    if weak.any():
        # no direction from the geometry: to the right of the direction to the goal
        w = m_idx[weak]
        to_goal = goals[w] - ellipses[w, :2]
        to_goal_norm = _norm(to_goal[:, 0], to_goal[:, 1])
        has_goal = to_goal_norm > _EPS
        ux = np.where(has_goal, to_goal[:, 0] / np.maximum(to_goal_norm, _EPS), 1.0)
        uy = np.where(has_goal, to_goal[:, 1] / np.maximum(to_goal_norm, _EPS), 0.0)
        fx[weak] = depth[weak] * uy
        fy[weak] = -depth[weak] * ux
    if eq5 == "paper" and crossing.any():
        # the literal eq. (5) where the borders cross: phi_m(p) (g_m_hat - p_hat)
        lit = crossing2 & ~np.concatenate([coincident, coincident])
        cen = np.concatenate([centroid, centroid])[lit]
        g_hat = a[lit, :2] / np.maximum(_norm(a[lit, 0], a[lit, 1]), _EPS)[:, None]
        p_hat = cen / np.maximum(_norm(cen[:, 0], cen[:, 1]), _EPS)[:, None]
        fx[lit] = phi[:2 * p][lit] * (g_hat[:, 0] - p_hat[:, 0])
        fy[lit] = phi[:2 * p][lit] * (g_hat[:, 1] - p_hat[:, 1])
    fg[:, 0] = np.bincount(m_idx, weights=fx, minlength=g)
    fg[:, 1] = np.bincount(m_idx, weights=fy, minlength=g)
    # R_g = (-F_y, F_x) is linear: the sum of the rotated forces is the rotated sum
    rg = np.empty((g, 2))
    np.negative(fg[:, 1], out=rg[:, 0])
    rg[:, 1] = fg[:, 0]
    return fg, rg


def group_control(
    ellipses: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    gains: GroupGains,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
    scene: StaticScene | None = None,
    clearance: float = 0.0,
) -> np.ndarray:
    """Group controller of eq. (7): ``u_m = k3 sum_n D(m, n) - k4 gdot_m + F_goal(g_m)``,
    plus ``k_obstacle sum_k F_o(m, k)`` against the walls of ``scene`` when
    ``gains.k_obstacle`` > 0 (``obstacle_forces`` at ``clearance``).

    ``D = F_g + R_g`` (eq. (6)); ``R_g`` is dropped within ``r_goal`` of the group's goal.
    With ``gains.avoidance`` False the deviation term is left out (groups go straight).
    ``pairs`` restricts the sum over n to the pairs that may interact (see
    ``deviation_forces``; the pairs within each world of a batch).

    Returns
    -------
    (G, 2) commanded group acceleration.
    """
    to_goal = goals - ellipses[:, :2]
    distance = _norm(to_goal[:, 0], to_goal[:, 1])
    u = to_goal * (gains.k_goal * np.minimum(
        1.0, gains.goal_saturation / np.maximum(distance, _EPS)))[:, None]
    u -= gains.k4 * velocities
    if gains.avoidance and len(ellipses) > 1 and (pairs is None or len(pairs[0])):
        fg, rg = deviation_forces(ellipses, goals, pairs, gains.eq5)
        rg *= (distance >= gains.r_goal)[:, None]
        u += gains.k3 * (fg + rg)
    if gains.k_obstacle > 0.0 and scene is not None:
        u += gains.k_obstacle * obstacle_forces(ellipses, scene.segments, scene.normals,
                                                clearance)
    return u


def border_speed_factor(phi: np.ndarray, group_of: np.ndarray, n_groups: int,
                        band: float) -> np.ndarray:
    """(G,) factor of each group's speed cap for the paper's slowing of the ellipse when a
    nonholonomic robot nears its border (its discussion: "the ellipses should slow down
    or even stop when a robot is located very close to its border"):
    ``clip(-max_i phi_i / band, 0, 1)`` over the group's robots, 1 while every robot is
    deeper than ``band`` inside, 0 while one is on or outside the border, linear between.

    Parameters
    ----------
    phi : (N,) radial distance of each robot's control point to its own group's border.
    group_of : (N,) the group of each robot.
    n_groups : G; a group without robots keeps factor 1.
    band : width of the slowing band (m), > 0.
    """
    worst = np.full(n_groups, -np.inf)
    np.maximum.at(worst, group_of, phi)
    return np.clip(-worst / band, 0.0, 1.0)


def catch_up_factor(outside: np.ndarray, group_of: np.ndarray, n_groups: int,
                    factor: float) -> np.ndarray:
    """(G,) factor of each group's speed cap for ``GroupGains.catch_up``: ``factor`` for a
    group with a robot outside its ellipse, 1 for the others. A group that moves at its
    robots' top speed leaves a robot that has fallen behind its rear border behind until
    the group stops at its goal (docs/design.md section 4.5); slowed, it lets it in.

    Parameters
    ----------
    outside : (N,) bool, whether each robot is outside its own group's ellipse.
    group_of : (N,) the group of each robot.
    n_groups : G.
    factor : the cap's factor for the groups waiting, in (0, 1].
    """
    waiting = np.zeros(n_groups, dtype=bool)
    waiting[group_of[outside]] = True
    return np.where(waiting, factor, 1.0)


def obstacle_forces(ellipses: np.ndarray, segments: np.ndarray, normals: np.ndarray,
                    clearance: float = 0.0) -> np.ndarray:
    """The wall term of the group level (docs/design.md section 5.7), in the manner of
    eq. (5): for each group m and segment k with the segment's radial distance
    ``d_mk = min_{p in k} phi_m(p)`` (``geometry.segment_radial_distance``),

        F_o(m, k) = max(0, c - d_mk) grad_mu d_mk / |grad_mu d_mk|

    the depth by which the segment comes within ``c`` (``clearance``) of the border,
    along the direction in which moving the centre increases ``d`` fastest: normal to the
    segment where its nearest point is inside it, from an end point (a doorway's edge)
    towards the centre otherwise. Where that gradient vanishes (the segment passes
    through the centre) the segment's free-side normal is taken. Only pairs whose
    segment comes within ``max(s, t) + c`` of the centre are evaluated.

    Parameters
    ----------
    ellipses : (G, 5) groups.
    segments : (S, 2, 2) walls and obstacle edges (``StaticScene.segments``).
    normals : (S, 2) their unit normals into the free space.
    clearance : c (m), >= 0.

    Returns
    -------
    (G, 2) ``sum_k F_o(m, k)``.
    """
    ellipses = np.asarray(ellipses, dtype=float)
    out = np.zeros((len(ellipses), 2))
    if len(ellipses) == 0 or len(segments) == 0:
        return out
    centre_dist, _ = geometry.point_segment_distance(ellipses[:, :2], segments)
    reach = np.maximum(ellipses[:, 3], ellipses[:, 4]) + clearance
    m, k = np.nonzero(centre_dist < reach[:, None])
    if len(m) == 0:
        return out
    d, grad = geometry.segment_radial_distance_gradient(ellipses[m], segments[k])
    depth = clearance - d
    hit = depth > 0.0
    if not hit.any():
        return out
    m, k, depth, g = m[hit], k[hit], depth[hit], grad[hit, :2]
    g_norm = _norm(g[:, 0], g[:, 1])
    flat = g_norm <= _EPS
    g[flat] = normals[k[flat]]
    g_norm[flat] = 1.0
    scale = depth / g_norm
    out[:, 0] = np.bincount(m, weights=scale * g[:, 0], minlength=len(ellipses))
    out[:, 1] = np.bincount(m, weights=scale * g[:, 1], minlength=len(ellipses))
    return out


def integrate_groups(
    ellipses: np.ndarray,
    velocities: np.ndarray,
    accelerations: np.ndarray,
    max_speed: float | np.ndarray,
    dt: float,
    max_accel: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Group dynamics ``g'' = u^g`` (the model under eq. (7)), the acceleration's norm
    capped at ``max_accel`` and the speed at ``max_speed`` (one cap, or (G,) caps) so
    that the abstraction never outruns its robots.

    Returns the new (G, 5) ellipses and (G, 2) velocities; shape and orientation unchanged.
    """
    accelerations = np.asarray(accelerations, dtype=float)
    if max_accel < np.inf:  # an infinite cap scales by exactly 1
        accelerations = _clip_norm(accelerations, max_accel)
    new_velocities = _clip_norm(velocities + accelerations * dt, max_speed)
    new = np.array(ellipses, dtype=float)
    new[:, :2] += new_velocities * dt
    return new, new_velocities


def ellipse_half_extents(ellipses: np.ndarray) -> np.ndarray:
    """(G, 2) half-widths of each ellipse's axis-aligned bounding box:
    ``h_x = sqrt(s^2 cos^2 theta + t^2 sin^2 theta)``, ``h_y = sqrt(s^2 sin^2 theta +
    t^2 cos^2 theta)`` (the support function along the world axes)."""
    c, s = np.cos(ellipses[:, 2]), np.sin(ellipses[:, 2])
    a, b = ellipses[:, 3], ellipses[:, 4]
    out = np.empty((len(ellipses), 2))
    out[:, 0] = _norm(a * c, b * s)
    out[:, 1] = _norm(a * s, b * c)
    return out


def confine_groups(
    ellipses: np.ndarray,
    velocities: np.ndarray,
    arena: Sequence[float],
    margin: float = 0.0,
    min_squash: float = 0.5,
    scene: StaticScene | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the abstractions inside the arena and, given the ``scene``, off its
    obstacles (docs/design.md section 5.5).

    The arena: an ellipse that reaches past a wall is squashed along the wall's normal
    until it lies ``margin`` inside, down to ``min_squash`` of its extent; beyond that
    its centre is held, and the velocity component that pointed out through the wall is
    set to zero (an inelastic wall). Per axis, with the arena ``[lo, hi]`` and the
    half-extent ``h`` of ``ellipse_half_extents``: ``x <- clip(x, lo + margin + m h, hi -
    margin - m h)`` with ``m = min_squash``, then the ellipse is scaled about its centre
    by ``k = min(1, (min(x - lo, hi - x) - margin) / h)`` along that axis
    (``geometry.squash_ellipses``). An ellipse for which that box is empty (``2 (m h +
    margin) > hi - lo``) is centred, ``x <- (lo + hi) / 2``, squashed below ``m`` to fit,
    its velocity along the axis zero.

    The obstacles (the scene's convex polygons): first each centre is held out of every
    obstacle, losing the velocity component into it, before the arena's rule: at least
    ``2 margin``, and up to the arena's floor ``margin + m h`` (``h`` the ellipse's
    support towards the obstacle) where no other solid with a gap to that obstacle is
    near, so that a passage between two solids stays open (``_obstacle_hold_distances``);
    then each ellipse is flattened against each obstacle it comes within ``margin`` of
    (``geometry.flatten_ellipses``), so that a group passes a door narrower than itself
    as a thinner ellipse.

    Every returned ellipse lies ``margin`` inside the walls (for an arena wider than
    ``2 margin``) and ``margin`` off every obstacle (unless the arena's hold put its
    centre within ``margin`` of one); one that already did is returned bit for bit: the
    rule acts only at the walls.

    Parameters
    ----------
    ellipses : (G, 5) the groups after the step, as their controller made them.
    velocities : (G, 2) their velocities.
    arena : (xmin, ymin, xmax, ymax).
    margin : clearance between the ellipse and the walls (m), >= 0.
    min_squash : the smallest squash along an axis before the centre is held, in (0, 1].
    scene : the static scene whose polygons the ellipses are kept off; None for the
        arena alone.

    Returns
    -------
    The (G, 5) ellipses and (G, 2) velocities: the arguments themselves when no group
    reaches past the box or near an obstacle, else new arrays. The caller keeps its own
    ellipses' shapes: the squash is recomputed from them each step, so a group leaving
    the wall regains its shape.
    """
    if scene is None or not scene.polygons:
        return _confine_to_box(ellipses, velocities, arena, margin, min_squash)
    centres = ellipses[:, :2]
    clear, out_dir = obstacle_clearances(centres, scene)
    keep = _obstacle_hold_distances(ellipses, clear, out_dir, arena, scene, margin,
                                    min_squash)
    if (clear < keep).any():
        ellipses, velocities = _hold_off_obstacles(ellipses, velocities, scene, keep,
                                                   clear)
    ellipses, velocities = _confine_to_box(ellipses, velocities, arena, margin, min_squash)
    if (ellipses[:, :2] != centres).any():
        clear, out_dir = obstacle_clearances(ellipses[:, :2], scene)
    reach = np.maximum(ellipses[:, 3], ellipses[:, 4])[:, None] + margin
    near = clear < reach
    if not near.any():
        return ellipses, velocities
    # each group against the polygons within its reach, in the scene's order
    rows, cols = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
    sub = np.ix_(rows, cols)
    room = np.where(near[sub], clear[sub] - margin, np.inf)
    out = np.array(ellipses, dtype=float)
    out[rows] = geometry.flatten_ellipses(ellipses[rows], out_dir[sub], room)
    return out, velocities


def _confine_to_box(ellipses: np.ndarray, velocities: np.ndarray, arena: Sequence[float],
                    margin: float, min_squash: float) -> tuple[np.ndarray, np.ndarray]:
    """The arena's part of ``confine_groups``."""
    xmin, ymin, xmax, ymax = (float(v) for v in arena)
    wall_lo, wall_hi = np.array([xmin, ymin]) + margin, np.array([xmax, ymax]) - margin
    half = ellipse_half_extents(ellipses)
    centre = ellipses[:, :2]
    if not ((centre - half < wall_lo) | (centre + half > wall_hi)).any():
        return ellipses, velocities
    lo, hi = wall_lo + min_squash * half, wall_hi - min_squash * half
    below, above = centre < lo, centre > hi
    wide = lo > hi
    mid = np.broadcast_to((wall_lo + wall_hi) / 2, lo.shape)
    held = np.where(wide, mid, np.clip(centre, lo, np.maximum(lo, hi)))
    room = np.minimum(held - wall_lo, wall_hi - held)
    factors = np.clip(room / np.maximum(half, 1e-300), 1e-9, 1.0)
    out = geometry.squash_ellipses(ellipses, factors)
    out[:, :2] = held
    # a group the walls leave alone keeps its exact values
    free = (factors == 1.0).all(axis=1) & (held == centre).all(axis=1)
    out[free] = ellipses[free]
    velocities = np.array(velocities, dtype=float)
    # only the outward part of the velocity is lost: a group at a wall may leave it
    outward = (below & (velocities < 0.0)) | (above & (velocities > 0.0)) | wide
    velocities[outward] = 0.0
    return out, velocities


def obstacle_clearances(points: np.ndarray, scene: StaticScene
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Signed distances (N, P) of points (N, 2) to each of the scene's P convex polygons
    (negative inside: minus the distance to the nearest edge's line) and the (N, P, 2)
    unit vectors out of the polygon at its nearest point (into the free space; inside,
    or on the border, the nearest edge's normal)."""
    start, edge, inv_len2, normal = scene.polygon_edges
    if not len(start):
        return np.zeros((len(points), 0)), np.zeros((len(points), 0, 2))
    rx = points[:, 0, None, None] - start[..., 0]                     # (N, P, K)
    ry = points[:, 1, None, None] - start[..., 1]
    side = rx * normal[..., 0] + ry * normal[..., 1]
    t = np.minimum(np.maximum((rx * edge[..., 0] + ry * edge[..., 1]) * inv_len2, 0.0), 1.0)
    ax, ay = rx - t * edge[..., 0], ry - t * edge[..., 1]
    depth = side.max(axis=2)
    inside = depth < 0.0
    # the nearest edge: the nearest segment outside, the nearest edge's line inside
    key = ax * ax + ay * ay
    if inside.any():
        key = np.where(inside[..., None], -side, key)
    k = side.shape[2]
    flat = np.arange(0, side.size, k).reshape(inside.shape) + key.argmin(axis=2)
    ax, ay = ax.ravel()[flat], ay.ravel()[flat]
    dist = np.sqrt(ax * ax + ay * ay)
    unit = np.empty((*dist.shape, 2))
    on_edge = inside | (dist <= 1e-12)
    if on_edge.any():
        which = flat % k + np.arange(inside.shape[1]) * k
        safe = np.where(on_edge, 1.0, dist)
        unit[..., 0] = np.where(on_edge, normal[..., 0].ravel()[which], ax / safe)
        unit[..., 1] = np.where(on_edge, normal[..., 1].ravel()[which], ay / safe)
        return np.where(inside, depth, dist), unit
    unit[..., 0] = ax / dist
    unit[..., 1] = ay / dist
    return dist, unit


def _obstacle_hold_distances(ellipses: np.ndarray, clear: np.ndarray, out_dir: np.ndarray,
                             arena: Sequence[float], scene: StaticScene, margin: float,
                             min_squash: float) -> np.ndarray:
    """(G, P) how far each centre is held off each polygon: ``2 margin``, plus the part of
    the arena's floor ``margin + m h`` beyond it (``h`` the support along the way out)
    where no other solid that leaves a gap to the polygon is near: the floor is taken
    in full where the nearest such solid is farther than ``3 (margin + m h)``, not at
    all within ``2 (margin + m h)``, linearly between (docs/design.md section 5.5)."""
    keep = np.full(clear.shape, 2.0 * margin)
    reach = margin + min_squash * geometry.ellipse_support(ellipses[:, None, :], out_dir)
    if not (clear < reach).any():
        return keep
    xmin, ymin, xmax, ymax = (float(a) for a in arena)
    x, y = ellipses[:, 0], ellipses[:, 1]
    walls = np.stack([y - ymin, xmax - x, ymax - y, x - xmin], axis=1)
    solids = np.concatenate([clear, walls], axis=1)                        # (G, P + 4)
    apart = scene.solid_gaps > 1e-9                                        # (P, P + 4)
    other = np.where(apart[None], solids[:, None, :], np.inf).min(axis=2)  # (G, P)
    share = np.clip((other - 2.0 * reach) / np.maximum(reach, 1e-300), 0.0, 1.0)
    return keep + share * np.maximum(reach - 2.0 * margin, 0.0)


def _hold_off_obstacles(ellipses: np.ndarray, velocities: np.ndarray, scene: StaticScene,
                        keep: np.ndarray, clear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each centre moved out to ``keep`` (G, P) from every polygon it is nearer
    (``clear``, its clearances now), one polygon after the other in the scene's order,
    its velocity component into that polygon removed."""
    ellipses, velocities = np.array(ellipses, dtype=float), np.array(velocities, dtype=float)
    for j in np.flatnonzero((clear < keep).any(axis=0)):
        dj, nj = obstacle_clearances(ellipses[:, :2], scene)
        near = dj[:, j] < keep[:, j]
        unit = nj[near, j]
        ellipses[near, :2] += (keep[near, j] - dj[near, j])[:, None] * unit
        into = np.minimum(np.sum(velocities[near] * unit, axis=1), 0.0)
        velocities[near] -= into[:, None] * unit
    return ellipses, velocities


#: Rate limits and bounds of the groups' shape control (the paper's future work:
#: expansion, contraction and rotation of the abstraction): rotation rate (rad/s), strain
#: rate of each semi-axis (1/s, exponential), each semi-axis's range as a factor of its
#: value at reset, and the smallest area as a fraction of the area at reset.
SHAPE_LIMITS: dict[str, float] = {
    "rotation_rate": 0.5,
    "strain_rate": 0.25,
    "min_factor": 0.5,
    "max_factor": 2.0,
    "min_area_factor": 0.75,
}


def shape_step(ellipses: np.ndarray, start: np.ndarray, actions: np.ndarray, dt: float,
               limits: dict[str, float] = SHAPE_LIMITS) -> np.ndarray:
    """The ellipses (G, 5) after one step of shape control: ``actions`` (G, 3) in
    [-1, 1] turn each ellipse at up to ``rotation_rate`` rad/s and stretch each semi-axis
    by up to ``strain_rate`` per second (exponentially), within ``[min_factor,
    max_factor]`` of its value in ``start`` (the ellipses at reset) and an area of at
    least ``min_area_factor`` of the start area. Returns a new array; the centre is
    unchanged."""
    lim = limits
    e = np.array(ellipses, dtype=float)
    e[:, 2] += actions[:, 0] * lim["rotation_rate"] * dt
    lo, hi = lim["min_factor"] * start[:, 3:5], lim["max_factor"] * start[:, 3:5]
    axes = e[:, 3:5] * np.exp(actions[:, 1:3] * lim["strain_rate"] * dt)
    axes = np.clip(axes, lo, hi)
    floor = lim["min_area_factor"] * start[:, 3] * start[:, 4]
    grow = np.sqrt(np.maximum(1.0, floor / (axes[:, 0] * axes[:, 1])))
    e[:, 3:5] = np.clip(axes * grow[:, None], lo, hi)
    return e
