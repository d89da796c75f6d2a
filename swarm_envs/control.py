"""The paper's controllers as pure array functions.

Robot level: eq. (3)/(4), the grouping potential summed over the robot's own group and the
groups near it, damping relative to the own group's velocity, and local repulsion F_r.
Group level: eq. (5)-(7), inter-group congestion avoidance from the intersection of the
ellipse borders. The flat controller of the paper's comparison ("only local repulsive
forces") is here too. Every function takes arrays indexed by robot (N, ...) or by group
(G, ...); ellipses are (G, 5) arrays [x, y, theta, s, t] (see ``geometry``).

Nothing here loops over robots; the only Python loops are over the few rounds of the
batched ellipse intersection inside ``geometry``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass

import numpy as np

from swarm_envs import geometry

_EPS = 1e-9


def _check_positive(obj: object, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()) -> None:
    for name in names:
        value = getattr(obj, name)
        if not np.isfinite(value) or value < 0 or (value == 0 and name not in allow_zero):
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive finite number, "
                             f"got {value!r}")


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
    """

    k_r: float = 0.05
    delta: float = 0.6
    cap: float = 4.0

    def __post_init__(self) -> None:
        _check_positive(self, ("k_r", "delta", "cap"), allow_zero=("k_r",))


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
    repulsion : local repulsion between robots.
    """

    k1: float = 12.0  # the wall's peak force, m/s^2
    k2: float = 2.0
    wall_ratio: float = 0.25
    gamma: float | None = None
    relative_damping: bool = True
    repulsion: RepulsionGains = RepulsionGains()

    def __post_init__(self) -> None:
        _check_positive(self, ("k1", "k2", "wall_ratio"), allow_zero=("k2",))
        _check_repulsion(self)
        if self.gamma is not None:
            _check_positive(self, ("gamma",))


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
    """

    k3: float = 1.0
    k4: float = 1.0
    k_goal: float = 1.0
    goal_saturation: float = 1.0
    r_goal: float = 3.0
    speed_ratio: float = 0.9
    max_accel: float = 2.0
    avoidance: bool = True

    def __post_init__(self) -> None:
        _check_positive(self, ("k3", "k4", "k_goal", "goal_saturation", "r_goal", "speed_ratio",
                               "max_accel"), allow_zero=("k3", "k4", "r_goal"))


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


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, cap / np.maximum(norm, _EPS))


def _scatter_add(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    out = np.empty((n, 2))
    out[:, 0] = np.bincount(index, weights=values[:, 0], minlength=n)
    out[:, 1] = np.bincount(index, weights=values[:, 1], minlength=n)
    return out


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
    i, k = pairs[:, 0], pairs[:, 1]
    diff = positions[i] - positions[k]
    dist = np.linalg.norm(diff, axis=1)
    gap = np.maximum(dist - 2.0 * radius, 1e-3 * radius)
    magnitude = np.where(
        gap < gains.delta,
        np.minimum(gains.k_r * (1.0 / gap - 1.0 / gains.delta) / gap**2, gains.cap),
        0.0,
    )
    # Coincident centres have no direction; a fixed one keeps the push deterministic.
    unit = np.where(dist[:, None] > _EPS, diff / np.maximum(dist, _EPS)[:, None], [1.0, 0.0])
    force = magnitude[:, None] * unit
    total = _scatter_add(i, force, n) - _scatter_add(k, force, n)
    return _clip_norm(total, gains.cap)


def group_gamma(ellipses: np.ndarray, gains: HierarchicalGains) -> np.ndarray:
    """Potential width gamma of eq. (2) per group: wall thickness ``1/sqrt(gamma)`` at
    ``wall_ratio`` of the group's smaller semi-axis, unless fixed by ``gains.gamma``."""
    if gains.gamma is not None:
        return np.full(len(ellipses), float(gains.gamma))
    small = np.minimum(ellipses[:, 3], ellipses[:, 4])
    return 1.0 / (gains.wall_ratio * small) ** 2


def grouping_force(
    points: np.ndarray,
    own_group: np.ndarray,
    ellipses: np.ndarray,
    gamma: np.ndarray,
    k1: float,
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

    Parameters
    ----------
    points : (N, 2) controlled points.
    own_group : (N,) int group index of each robot.
    ellipses : (G, 5) group abstractions.
    gamma : (G,) potential width per group.
    k1 : gain.

    Returns
    -------
    (N, 2) world-frame force.
    """
    n, g = len(points), len(ellipses)
    e = ellipses[None, :, :]  # (1, G, 5)
    q = points[:, None, :]  # (N, 1, 2)
    phi = geometry.radial_distance(q, e)  # (N, G)
    grad_phi = geometry.radial_distance_gradient(q, e)  # (N, G, 2), world frame
    gam = gamma[None, :]
    f = np.exp(-gam * phi**2)
    # -grad f = 2 gamma phi f grad phi, divided by the bowl's steepest slope
    # sqrt(2 gamma) exp(-1/2) so that k1 is the wall's peak force whatever its thickness
    steepest = np.sqrt(2.0 * gam) * np.exp(-0.5)
    bowl = (2.0 * gam * phi * f / steepest)[..., None] * grad_phi
    unit = grad_phi / np.maximum(np.linalg.norm(grad_phi, axis=-1, keepdims=True), _EPS)
    own = own_group[:, None] == np.arange(g)[None, :]
    inward, outward = -unit, unit
    force = np.where(
        own[..., None],
        np.where((phi > 0)[..., None], inward, bowl),
        np.where((phi < 0)[..., None], outward, bowl),
    )
    near = own | (phi < 3.0 / np.sqrt(gam))
    # grad phi has an angular part that grows like 1/r near the centre of an elongated
    # ellipse; bounding each group's term keeps k1 the peak force there too
    force = _clip_norm(np.where(near[..., None], force, 0.0), 1.0)
    return k1 * force.sum(axis=1).reshape(n, 2)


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
) -> np.ndarray:
    """Robot control of eq. (4), the hierarchical method's robot level.

    ``u_i = -k1 sum_j R_j grad f_j - k2 (qdot_i - gdot_{j(i)}) + sum_k F_r(q_i, q_k)``

    With ``damping=False`` (the kinematic e-puck model, where ``qdot = u``) the damping
    term is dropped and the own group's velocity is fed forward instead, so that robots
    move with their group (the paper adds the group velocity "for better alignment").

    Returns
    -------
    (N, 2) commanded acceleration (or velocity for the kinematic model).
    """
    gamma = group_gamma(ellipses, gains)
    u = grouping_force(points, own_group, ellipses, gamma, gains.k1)
    own_velocity = group_velocities[own_group]
    if damping:
        reference = own_velocity if gains.relative_damping else 0.0
        u = u - gains.k2 * (velocities - reference)
    else:
        u = u + own_velocity
    return u + local_repulsion(points, pairs, radius, gains.repulsion)


def flat_robot_control(
    points: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    pairs: np.ndarray,
    radius: float,
    gains: FlatGains,
    damping: bool = True,
) -> np.ndarray:
    """The paper's comparison: goal attraction, damping and local repulsion only.

    ``u_i = k_goal * sat(goal_i - q_i) - k2 qdot_i + sum_k F_r(q_i, q_k)``; the kinematic
    model drops the damping term.
    """
    u = gains.k_goal * _clip_norm(goals - points, gains.goal_saturation)
    if damping:
        u = u - gains.k2 * velocities
    return u + local_repulsion(points, pairs, radius, gains.repulsion)


def _perpendicular_right(v: np.ndarray) -> np.ndarray:
    return np.stack([v[..., 1], -v[..., 0]], axis=-1)


def deviation_forces(
    ellipses: np.ndarray, goals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F_g(m, n) of eq. (5) for every ordered pair of groups, summed over n.

    Only pairs whose bounding circles overlap are intersected (batched). For each pair:

    - z > 0 crossing points: p is their centroid, the depth ``|phi_m(p)|`` and the force
      ``depth * (mu_m - p) / |mu_m - p|``. (The literal ``g_hat - p_hat`` of eq. (5) is a
      difference of unit vectors and depends on the world origin; the intended direction
      is from p to the group's centre.) Tangency gives depth 0 and no force.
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
    g = len(ellipses)
    fg = np.zeros((g, 2))
    if g < 2:
        return fg, fg.copy()
    i, j = np.triu_indices(g, k=1)
    close = geometry.bounding_circles_overlap(ellipses[i], ellipses[j])
    i, j = i[close], j[close]
    if len(i) == 0:
        return fg, fg.copy()
    # the crossing points of a pair are the same seen from either group: solve once
    points, valid, coincident = geometry.intersect_batched(ellipses[i], ellipses[j])
    count = valid.sum(axis=1)
    centroid = (points * valid[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    m_idx, n_idx = np.concatenate([i, j]), np.concatenate([j, i])
    count, coincident = np.tile(count, 2), np.tile(coincident, 2)
    centroid = np.tile(centroid, (2, 1))
    a, b = ellipses[m_idx], ellipses[n_idx]
    mu_m, mu_n = a[:, :2], b[:, :2]

    to_goal = goals[m_idx] - mu_m
    to_goal_unit = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), _EPS)
    to_goal_unit = np.where(np.linalg.norm(to_goal, axis=1, keepdims=True) > _EPS,
                            to_goal_unit, [1.0, 0.0])
    fallback_dir = _perpendicular_right(to_goal_unit)
    small_axis = np.minimum(a[:, 3], a[:, 4])

    away = mu_m - centroid
    away_norm = np.linalg.norm(away, axis=1)
    depth = np.abs(geometry.radial_distance(centroid, a))
    direction = np.where((away_norm > 1e-6 * small_axis)[:, None],
                         away / np.maximum(away_norm, _EPS)[:, None], fallback_dir)
    force = np.where((count > 0)[:, None], depth[:, None] * direction, 0.0)

    # Nested without crossing: one centre inside the other ellipse.
    nested = (count == 0) & ~coincident & (
        (geometry.radial_distance(mu_m, b) < 0) | (geometry.radial_distance(mu_n, a) < 0)
    )
    apart = mu_m - mu_n
    apart_norm = np.linalg.norm(apart, axis=1)
    apart_dir = np.where((apart_norm > 1e-6 * small_axis)[:, None],
                         apart / np.maximum(apart_norm, _EPS)[:, None], fallback_dir)
    nested_depth = np.minimum(small_axis, np.minimum(b[:, 3], b[:, 4]))
    force = np.where(nested[:, None], nested_depth[:, None] * apart_dir, force)
    force = np.where(coincident[:, None], small_axis[:, None] * fallback_dir, force)

    fg = _scatter_add(m_idx, force, g)
    rg = _scatter_add(m_idx, np.stack([-force[:, 1], force[:, 0]], axis=1), g)
    return fg, rg


def group_control(
    ellipses: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    gains: GroupGains,
) -> np.ndarray:
    """Group controller of eq. (7): ``u_m = k3 sum_n D(m, n) - k4 gdot_m + F_goal(g_m)``.

    ``D = F_g + R_g`` (eq. (6)); ``R_g`` is dropped within ``r_goal`` of the group's goal.
    With ``gains.avoidance`` False the deviation term is left out (groups go straight).

    Returns
    -------
    (G, 2) commanded group acceleration.
    """
    to_goal = goals - ellipses[:, :2]
    u = gains.k_goal * _clip_norm(to_goal, gains.goal_saturation) - gains.k4 * velocities
    if gains.avoidance and len(ellipses) > 1:
        fg, rg = deviation_forces(ellipses, goals)
        near_goal = np.linalg.norm(to_goal, axis=1) < gains.r_goal
        rg = np.where(near_goal[:, None], 0.0, rg)
        u = u + gains.k3 * (fg + rg)
    return u


def integrate_groups(
    ellipses: np.ndarray,
    velocities: np.ndarray,
    accelerations: np.ndarray,
    max_speed: float,
    dt: float,
    max_accel: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Group dynamics ``g'' = u^g`` (the model under eq. (7)), the acceleration's norm
    capped at ``max_accel`` and the speed at ``max_speed`` so that the abstraction never
    outruns its robots.

    Returns the new (G, 5) ellipses and (G, 2) velocities; shape and orientation unchanged.
    """
    accelerations = _clip_norm(accelerations, max_accel)
    new_velocities = _clip_norm(velocities + accelerations * dt, max_speed)
    new = ellipses.copy()
    new[:, :2] += new_velocities * dt
    return new, new_velocities
