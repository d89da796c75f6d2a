"""Drawing a ``SwarmSim`` state: an RGB array, or a window, with pygame-ce.

``Renderer.render(sim)`` draws on an off-screen ``pygame.Surface`` (no display needed) and
returns an ``(H, W, 3)`` uint8 array; ``render(sim, mode="human")`` also shows the frame
in a pygame window (headless with ``SDL_VIDEODRIVER=dummy``). What a frame shows, from the
bottom up:

- the arena floor and, on top of everything in the world, its walls;
- each group's goal region (a faint dashed outline), its goal (a cross) and its checkpoint
  line (the segment normal to its start-to-goal direction at the scenario's
  ``checkpoint_fraction`` of the way: the paper's time measure);
- the obstacles (filled polygons);
- each group's abstraction, the ellipse, as an outline in the group's colour: solid
  when its robots follow it (the hierarchical robot controller), dashed when they do not
  (the flat baseline, whose groups' ellipses only move straight to their goals);
- the robots, filled circles in their group's colour, with a heading tick for unicycles;
- a header line (scenario, robot controller or "external policy" when the robots are
  commanded from outside, step, time, robots passed) above the arena
  and, below it, a legend (the groups' colours, the ellipse and how it is used, goal,
  goal region, checkpoint) and a scale bar, when a font is available (the scale bar's
  line is drawn without one too).

The world-to-pixel transform (``Viewport``) fits the arena into the frame between the
header and the legend with a margin, keeps the aspect ratio and puts y up; what lies
outside the arena (an abstraction that leaves it) is clipped. Coordinates are
transformed as arrays; more than
``fast_threshold`` robots are stamped into the pixel array at once (``pygame.surfarray``)
instead of drawn one circle at a time.

pygame-ce is an optional dependency (the ``render`` extra); it is imported when the first
``Renderer`` is made.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_envs import geometry
from swarm_envs.robots import ROBOT_MODELS

if TYPE_CHECKING:
    from swarm_envs.sim import SwarmSim

__all__ = ["FOLLOWING_CONTROLLERS", "PALETTE", "RENDER_MODES", "Renderer", "Viewport",
           "group_colors", "scale_bar_length"]

RENDER_MODES = ("rgb_array", "human")

#: Eight group colours chosen to stay apart for colour-blind viewers: the smallest
#: CIEDE2000 colour difference between any two of them is 17.3 under normal vision and
#: under simulated protanopia, deuteranopia and tritanopia (Machado et al. 2009, severity
#: 1), against 10.9 for the Okabe-Ito palette (12.4 already for its first 3 colours);
#: each prefix keeps a large distance for that many groups (46.1 for 2, 20.7 for 5,
#: 19.7 for 6). Picked by a farthest-point search, then random swaps, over a 16-level
#: sRGB grid restricted to lightness L* 35-80 (visible on the white floor and apart from
#: the dark walls and text) and chroma C* > 35 (no greys, which are the obstacles');
#: ``tests/test_render.py`` recomputes the distances.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (204, 204, 34),   # olive yellow
    (153, 17, 119),   # plum
    (0, 221, 204),    # turquoise
    (221, 0, 0),      # red
    (0, 136, 102),    # green
    (170, 0, 255),    # violet
    (204, 136, 255),  # lilac
    (255, 102, 153),  # pink
)

#: Robot controllers whose robots follow their group's abstraction (eq. (4)); the
#: others' ellipses are drawn dashed, as an abstraction nobody follows.
FOLLOWING_CONTROLLERS: tuple[str, ...] = ("hierarchical",)

#: The header's name for robots commanded from outside (a policy on the robots track),
#: whose ellipses are drawn solid: the renderer cannot tell whether the policy uses them.
EXTERNAL = "external policy"

BACKGROUND = (222, 222, 222)
FLOOR = (255, 255, 255)
WALL = (60, 60, 60)
OBSTACLE = (120, 120, 120)
TEXT = (20, 20, 20)
TICK = (25, 25, 25)
SCALE_BAR = (20, 20, 20)

_pygame: ModuleType | None = None


def _import_pygame() -> ModuleType:
    global _pygame
    if _pygame is None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise ImportError("rendering needs pygame-ce: pip install 'swarm_envs[render]'"
                              ) from exc
        _pygame = pygame
    return _pygame


def group_colors(n_groups: int) -> np.ndarray:
    """(G, 3) uint8 colours of ``n_groups`` groups.

    The palette cycles; each further cycle is darker, then lighter, than the one before,
    so up to ``3 * len(PALETTE)`` groups have distinct colours.
    """
    if n_groups < 0:
        raise ValueError(f"n_groups must be >= 0, got {n_groups}")
    base = np.asarray(PALETTE, dtype=np.float64)
    g = np.arange(n_groups)
    colors = base[g % len(base)]
    cycle = (g // len(base)) % 3
    colors = np.where((cycle == 1)[:, None], 0.6 * colors, colors)
    colors = np.where((cycle == 2)[:, None], colors + 0.5 * (255.0 - colors), colors)
    return np.rint(colors).astype(np.uint8)


def _tint(color: tuple[int, int, int] | np.ndarray, amount: float) -> tuple[int, int, int]:
    """``color`` blended towards white by ``amount`` in [0, 1]."""
    c = np.asarray(color, dtype=np.float64)
    return tuple(int(v) for v in np.rint(c + amount * (255.0 - c)))  # type: ignore[return-value]


def _shade(color: tuple[int, int, int] | np.ndarray, factor: float) -> tuple[int, int, int]:
    """``color`` darkened to ``factor`` of its value."""
    c = np.asarray(color, dtype=np.float64)
    return tuple(int(v) for v in np.rint(factor * c))  # type: ignore[return-value]


def _ellipse_outlines(ellipses: np.ndarray, n: int) -> np.ndarray:
    """(G, n, 2) world points on the borders of ellipses (G, 5) ``[x, y, theta, s, t]``."""
    tau = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    x, y, theta, s, t = (ellipses[:, k, None] for k in range(5))
    lx, ly = s * np.cos(tau), t * np.sin(tau)
    c, sn = np.cos(theta), np.sin(theta)
    return np.stack([x + c * lx - sn * ly, y + sn * lx + c * ly], axis=-1)


def scale_bar_length(pixels_per_metre: float, max_pixels: float) -> float:
    """The longest length of the form 1, 2 or 5 times a power of ten (m) whose bar is at
    most ``max_pixels`` long at ``pixels_per_metre``."""
    if not (pixels_per_metre > 0 and max_pixels > 0):
        raise ValueError(f"pixels_per_metre and max_pixels must be > 0, got "
                         f"{pixels_per_metre!r}, {max_pixels!r}")
    metres = max_pixels / pixels_per_metre
    power = 10.0 ** np.floor(np.log10(metres))
    for step in (5.0, 2.0, 1.0):
        if step * power <= metres * (1.0 + 1e-12):
            return float(step * power)
    return float(power)  # pragma: no cover - 1 * power <= metres always


def _length_label(metres: float) -> str:
    return f"{metres * 100:g} cm" if metres < 1.0 else f"{metres:g} m"


@dataclass(frozen=True)
class Viewport:
    """The world-to-pixel transform of a frame: the arena fitted with a margin, y up.

    Attributes
    ----------
    arena : (xmin, ymin, xmax, ymax) in metres.
    width, height : frame size in pixels.
    margin : minimum free border around the arena, in pixels.
    top, bottom : rows kept free above and below (the header and the legend), in pixels.
    """

    arena: tuple[float, float, float, float]
    width: int
    height: int
    margin: int
    top: int = 0
    bottom: int = 0

    @property
    def scale(self) -> float:
        """Pixels per metre (the same along x and y)."""
        xmin, ymin, xmax, ymax = self.arena
        return min((self.width - 2 * self.margin) / (xmax - xmin),
                   (self.height - self.top - self.bottom - 2 * self.margin) / (ymax - ymin))

    @property
    def offset(self) -> tuple[float, float]:
        """Pixel position of the arena's top-left corner ``(xmin, ymax)``."""
        xmin, ymin, xmax, ymax = self.arena
        s = self.scale
        free = self.height - self.top - self.bottom
        return (0.5 * (self.width - s * (xmax - xmin)),
                self.top + 0.5 * (free - s * (ymax - ymin)))

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """Continuous pixel coordinates ``(col, row)`` of world points (..., 2).

        Pixel ``(col, row)`` covers ``[col, col + 1) x [row, row + 1)``; drawing rounds
        to the nearest integer (``to_pixel_indices``).
        """
        p = np.asarray(points, dtype=np.float64)
        xmin, _, _, ymax = self.arena
        s = self.scale
        ox, oy = self.offset
        return np.stack([ox + s * (p[..., 0] - xmin), oy + s * (ymax - p[..., 1])], axis=-1)

    def to_pixel_indices(self, points: np.ndarray) -> np.ndarray:
        """Integer pixel coordinates ``(col, row)`` of world points (..., 2), as drawn.

        A frame from ``Renderer.render`` is indexed ``frame[row, col]``.
        """
        return np.rint(self.to_pixels(points)).astype(np.int64)

    def arena_rect(self) -> tuple[int, int, int, int]:
        """``(left, top, width, height)`` of the arena in pixels."""
        xmin, ymin, xmax, ymax = self.arena
        (left, top), (right, bottom) = self.to_pixel_indices(
            np.array([[xmin, ymax], [xmax, ymin]]))
        return int(left), int(top), int(right - left), int(bottom - top)


@dataclass(frozen=True)
class WorldView:
    """One world of a ``SwarmSim`` as the renderer draws it: that world's rows of the
    sim's arrays, its groups numbered from 0."""

    scenario: Any
    n_robots: int
    n_groups: int
    t: int
    positions: np.ndarray
    headings: np.ndarray
    group_of: np.ndarray
    ellipses: np.ndarray
    goal_regions: np.ndarray
    group_goals: np.ndarray
    checkpoint_origin: np.ndarray
    checkpoint_direction: np.ndarray
    checkpoint_distance: np.ndarray
    passed_fraction: float | None
    robot_controller: str = "hierarchical"

    @property
    def follows_abstraction(self) -> bool:
        """Whether the robots' ellipses are drawn as followed (``FOLLOWING_CONTROLLERS``,
        or robots commanded from outside, which may use them)."""
        return self.robot_controller in FOLLOWING_CONTROLLERS + (EXTERNAL,)

    @classmethod
    def of(cls, sim: SwarmSim, world: int = 0) -> WorldView:
        if not hasattr(sim, "ellipses"):
            raise RuntimeError("the simulation has no state yet: call sim.reset() first")
        b = int(getattr(sim, "n_worlds", 1))
        if isinstance(world, bool) or not isinstance(world, (int, np.integer)) \
                or not 0 <= world < b:
            raise ValueError(f"world must be an index in [0, {b}), got {world!r}")
        n, g = sim.n_robots, sim.n_groups
        rows, groups = slice(world * n, (world + 1) * n), slice(world * g, (world + 1) * g)
        t = np.atleast_1d(sim.t)[world]
        passes = sim.tracker.pass_iteration[rows]
        return cls(sim.scenario, n, g, int(t), np.asarray(sim.positions[rows], float),
                   np.asarray(sim.headings[rows], float),
                   np.asarray(sim.group_of[rows]) - world * g, np.asarray(sim.ellipses[groups]),
                   np.asarray(sim.goal_regions[groups]), np.asarray(sim.group_goals[groups]),
                   np.asarray(sim.checkpoint_origin[groups]),
                   np.asarray(sim.checkpoint_direction[groups]),
                   np.asarray(sim.checkpoint_distance[groups]),
                   float(np.mean(passes > 0)) if len(passes) else None,
                   EXTERNAL if getattr(sim, "robots_external", False)
                   else str(getattr(sim, "robot_controller", "hierarchical")))


class Renderer:
    """Draws ``SwarmSim`` states to RGB arrays or to a pygame window.

    Parameters
    ----------
    width, height : frame size in pixels.
    margin : minimum free border around the arena, in pixels.
    render_fps : frame rate the human window is held to (``None``: as fast as drawn).
    show_ellipses, show_goals, show_checkpoints, show_text : layers to draw (the text is
        the header line).
    show_legend : draw the legend below the arena; ``None`` (default) draws it in frames
        at least 320 pixels wide and tall.
    show_scale_bar : draw a scale bar below the arena.
    show_headings : draw a heading tick on each robot; ``None`` (default) draws them for
        the robot models whose heading matters (``has_heading``: the unicycle; the
        other models' headings carry no meaning).
    fast_threshold : above this many robots, robots are stamped as pixel discs into the
        frame's pixel array (vectorised) instead of drawn as circles one by one, and
        heading ticks are left out.
    ellipse_points : vertices of each drawn ellipse.
    caption : window title in human mode.

    Notes
    -----
    Rendering only reads the simulation's state. pygame has one display per process, so
    only one ``Renderer`` at a time should use ``mode="human"``.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES)}

    def __init__(
        self,
        width: int = 640,
        height: int = 640,
        *,
        margin: int = 20,
        render_fps: float | None = 30.0,
        show_ellipses: bool = True,
        show_goals: bool = True,
        show_checkpoints: bool = True,
        show_text: bool = True,
        show_legend: bool | None = None,
        show_scale_bar: bool = True,
        show_headings: bool | None = None,
        fast_threshold: int = 2000,
        ellipse_points: int = 96,
        caption: str = "swarm_envs",
    ) -> None:
        for name, value, low in (("width", width, 16), ("height", height, 16),
                                 ("ellipse_points", ellipse_points, 8)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if not 0 <= margin < min(width, height) // 2:
            raise ValueError(f"margin must be in [0, {min(width, height) // 2}), got {margin}")
        if render_fps is not None and not render_fps > 0:
            raise ValueError(f"render_fps must be > 0 or None, got {render_fps!r}")
        self.pygame = _import_pygame()
        self.width, self.height, self.margin = int(width), int(height), int(margin)
        self.render_fps = render_fps
        self.show_ellipses = show_ellipses
        self.show_goals = show_goals
        self.show_checkpoints = show_checkpoints
        self.show_text = show_text
        self.show_legend = (min(width, height) >= 320) if show_legend is None else show_legend
        self.show_scale_bar = show_scale_bar
        self.show_headings = show_headings
        self.fast_threshold = int(fast_threshold)
        self.ellipse_points = int(ellipse_points)
        self.caption = caption
        self.surface = self.pygame.Surface((self.width, self.height))
        self._font: Any = None
        self._small_font: Any = None
        self._font_tried = False
        self._window: Any = None
        self._clock: Any = None

    # ------------------------------------------------------------------ transform
    def viewport(self, sim: SwarmSim | WorldView) -> Viewport:
        """The world-to-pixel transform for ``sim``'s arena in this renderer's frame,
        between the header and the legend."""
        arena = tuple(float(v) for v in sim.scenario.arena)
        top, bottom = self._bands(sim.n_groups)
        return Viewport(arena, self.width, self.height, self.margin,  # type: ignore[arg-type]
                        top, bottom)

    # ------------------------------------------------------------------- layout
    def _header_height(self) -> int:
        font = self._get_font() if self.show_text else None
        return font.get_linesize() + 6 if font is not None else 0

    def _row_height(self) -> int:
        font = self._get_font(small=True)
        return max(14, font.get_linesize() if font is not None else 0) + 4

    def _text_width(self, text: str) -> int:
        font = self._get_font(small=True)
        return font.size(text)[0] if font is not None else 0

    def legend_items(self, sim: SwarmSim | WorldView) -> list[tuple[str, Any, str]]:
        """The legend's entries ``(kind, colour, label)`` for ``sim``: one per group, then
        the abstraction (solid when followed, dashed when not), goal, goal region and
        checkpoint (as drawn, by the shown layers)."""
        if not isinstance(sim, WorldView):
            sim = WorldView.of(sim)
        colors = group_colors(sim.n_groups)
        items: list[tuple[str, Any, str]] = [("robot", tuple(int(v) for v in c),
                                              f"group {g + 1}")
                                             for g, c in enumerate(colors)]
        grey = (90, 90, 90)
        if self.show_ellipses:
            items.append(("ellipse", grey, "group abstraction")
                         if sim.robot_controller == EXTERNAL else
                         ("ellipse", grey, "group abstraction (followed)")
                         if sim.follows_abstraction else
                         ("dashed", grey, "abstraction, not followed by its robots"))
        if self.show_goals:
            items.append(("goal", grey, "goal"))
            items.append(("region", grey, "goal region"))
        if self.show_checkpoints:
            items.append(("checkpoint", grey, "checkpoint (time measure)"))
        return items

    def _legend_rows(self, items: list[tuple[str, Any, str]]) -> list[list[int]]:
        """Indices of the legend items on each row, wrapped to the frame's width."""
        rows: list[list[int]] = [[]]
        x, right = self.margin, self.width - self.margin
        for k, (_, _, label) in enumerate(items):
            w = 22 + self._text_width(label) + 12
            if rows[-1] and x + w > right:
                rows.append([])
                x = self.margin
            rows[-1].append(k)
            x += w
        return rows

    def _bands(self, n_groups: int) -> tuple[int, int]:
        """Pixel rows of the header above the arena and of the legend and scale bar below
        it."""
        top = self._header_height()
        rows = 0
        if self.show_legend:
            rows = len(self._legend_rows(self._item_stub(n_groups)))
        rows += int(self.show_scale_bar)
        bottom = rows * self._row_height() + 4 if rows else 0
        # the arena keeps at least half the frame's height
        limit = max(0, self.height // 2 - 2 * self.margin)
        if top + bottom > limit:
            top, bottom = min(top, limit // 3), min(bottom, limit - min(top, limit // 3))
        return top, bottom

    def _item_stub(self, n_groups: int) -> list[tuple[str, Any, str]]:
        # the labels decide the layout; the flat baseline's label is the longer one
        stub = [("robot", None, f"group {g + 1}") for g in range(n_groups)]
        if self.show_ellipses:
            stub.append(("dashed", None, "abstraction, not followed by its robots"))
        if self.show_goals:
            stub += [("goal", None, "goal"), ("region", None, "goal region")]
        if self.show_checkpoints:
            stub.append(("checkpoint", None, "checkpoint (time measure)"))
        return stub

    def scale_bar(self, sim: SwarmSim | WorldView) -> tuple[float, tuple[int, int],
                                                            tuple[int, int]]:
        """The scale bar: its length (m) and the pixel ``(col, row)`` of its two ends, as
        drawn below the arena (a 1, 2 or 5 times a power of ten length at most a quarter
        of the arena's width)."""
        view = self.viewport(sim)
        left, top, width, height = view.arena_rect()
        metres = scale_bar_length(view.scale, max(1.0, 0.25 * width))
        pixels = int(round(metres * view.scale))
        row = self.height - view.bottom + (view.bottom - 4) - self._row_height() // 2
        row = min(max(row, top + height + 2), self.height - 3)
        x1 = left + width - self._text_width(_length_label(metres)) - 8
        x1 = max(x1, left + pixels)
        return metres, (int(x1 - pixels), int(row)), (int(x1), int(row))

    def world_to_pixel(self, sim: SwarmSim, points: np.ndarray) -> np.ndarray:
        """Integer pixel coordinates ``(col, row)`` at which world points (..., 2) of
        ``sim`` are drawn; index a frame as ``frame[row, col]``."""
        return self.viewport(sim).to_pixel_indices(points)

    def group_colors(self, sim: SwarmSim) -> np.ndarray:
        """(G, 3) uint8 colour of each of ``sim``'s groups."""
        return group_colors(sim.n_groups)

    # ------------------------------------------------------------------- drawing
    def render(self, sim: SwarmSim, mode: str = "rgb_array", world: int = 0
               ) -> np.ndarray | None:
        """Draw ``sim``'s state (of world ``world`` when it has several).

        Parameters
        ----------
        sim : a ``SwarmSim`` after ``reset``.
        mode : ``"rgb_array"`` returns the frame; ``"human"`` shows it in a window (opened
            on first use) held to ``render_fps`` and returns ``None``.
        world : which world of a batched sim.

        Returns
        -------
        frame : (height, width, 3) uint8 array, or ``None`` in human mode.
        """
        if mode not in RENDER_MODES:
            raise ValueError(f"unknown render mode {mode!r}; valid: {', '.join(RENDER_MODES)}")
        self.draw(sim, world)
        if mode == "human":
            self._show()
            return None
        return self.frame()

    def frame(self) -> np.ndarray:
        """The last drawn frame as a (height, width, 3) uint8 array (a copy)."""
        raw = self.pygame.image.tobytes(self.surface, "RGB")
        return np.frombuffer(raw, dtype=np.uint8).reshape(self.height, self.width, 3).copy()

    def draw(self, sim: SwarmSim, world: int = 0) -> Any:
        """Draw ``sim``'s state (world ``world``) on the off-screen surface and return the
        surface."""
        sim = WorldView.of(sim, world)
        pg = self.pygame
        surf = self.surface
        view = self.viewport(sim)
        colors = self.group_colors(sim)
        arena = pg.Rect(view.arena_rect())
        surf.fill(BACKGROUND)
        surf.fill(FLOOR, arena)
        surf.set_clip(arena)
        try:
            if self.show_goals:
                self._draw_goal_regions(sim, view, colors)
            if self.show_checkpoints:
                self._draw_checkpoints(sim, view, colors)
            if self.show_goals:
                self._draw_goal_markers(sim, view, colors)
            self._draw_obstacles(sim, view)
            if self.show_ellipses:
                self._draw_ellipses(sim, view, colors)
            self._draw_robots(sim, view, colors)
        finally:
            surf.set_clip(None)
        # drawn in proportion to the robots (0.15 m for 0.25 m robots), so that a small
        # arena of small robots (the e-puck's) is not framed by a band wider than they are
        wall = max(2, int(round(0.6 * sim.scenario.robot_radius * view.scale)))
        pg.draw.rect(surf, WALL, arena.inflate(2 * wall, 2 * wall), width=wall)
        if self.show_text:
            self._draw_text(sim, view)
        if self.show_legend:
            self._draw_legend(sim, view)
        if self.show_scale_bar:
            self._draw_scale_bar(sim)
        return surf

    def _dashed(self, pts: np.ndarray, color: tuple[int, int, int], width: int,
                period: int = 2) -> None:
        """A closed polyline (n, 2) drawn as dashes: one segment in ``period`` drawn."""
        nxt = np.roll(pts, -1, axis=0)
        draw_line = self.pygame.draw.line
        for a, b in zip(pts[::period].tolist(), nxt[::period].tolist(), strict=True):
            draw_line(self.surface, color, a, b, width)

    def _draw_goal_regions(self, sim: WorldView, view: Viewport, colors: np.ndarray) -> None:
        regions = sim.goal_regions
        if regions.size == 0:
            return
        outlines = view.to_pixels(_ellipse_outlines(regions, self.ellipse_points))
        for g, pts in enumerate(outlines):
            self._dashed(pts, _tint(colors[g], 0.45), 1)

    def checkpoint_segments(self, sim: SwarmSim | WorldView, world: int = 0) -> np.ndarray:
        """(G, 2, 2) world endpoints of each group's checkpoint line.

        The line is normal to the group's start-to-goal direction at
        ``checkpoint_fraction`` of the way, as the sim set it at ``reset`` (from the start
        abstraction's centre); it is as long as the group's goal region is wide, plus a
        metre.
        """
        if not isinstance(sim, WorldView):
            sim = WorldView.of(sim, world)
        direction = sim.checkpoint_direction
        point = sim.checkpoint_origin + direction * sim.checkpoint_distance[:, None]
        normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
        half = geometry.ellipse_support(sim.goal_regions, normal) + 1.0
        return np.stack([point - half[:, None] * normal, point + half[:, None] * normal],
                        axis=1)

    def _draw_checkpoints(self, sim: WorldView, view: Viewport, colors: np.ndarray) -> None:
        segments = view.to_pixels(self.checkpoint_segments(sim))
        for g, (a, b) in enumerate(segments.tolist()):
            self.pygame.draw.line(self.surface, _tint(colors[g], 0.3), a, b, 2)

    def _draw_goal_markers(self, sim: WorldView, view: Viewport, colors: np.ndarray) -> None:
        goals = sim.group_goals
        size = 6
        for g, (x, y) in enumerate(view.to_pixel_indices(goals).tolist()):
            color = _shade(colors[g], 0.8)
            self.pygame.draw.line(self.surface, color, (x - size, y - size),
                                  (x + size, y + size), 3)
            self.pygame.draw.line(self.surface, color, (x - size, y + size),
                                  (x + size, y - size), 3)

    def _draw_obstacles(self, sim: WorldView, view: Viewport) -> None:
        for poly in sim.scenario.obstacles:
            pts = view.to_pixels(np.asarray(poly, float)).tolist()
            self.pygame.draw.polygon(self.surface, OBSTACLE, pts)
            self.pygame.draw.polygon(self.surface, WALL, pts, 1)

    def _draw_ellipses(self, sim: WorldView, view: Viewport, colors: np.ndarray) -> None:
        outlines = view.to_pixels(_ellipse_outlines(np.asarray(sim.ellipses),
                                                    self.ellipse_points))
        if not sim.follows_abstraction:
            # the robots do not follow these ellipses: long dashes, the abstraction unused
            for g, pts in enumerate(outlines):
                self._dashed(pts, _shade(colors[g], 0.85), 2, period=3)
            return
        for g, pts in enumerate(outlines.tolist()):
            self.pygame.draw.polygon(self.surface, _shade(colors[g], 0.85), pts, 2)

    def _draw_robots(self, sim: WorldView, view: Viewport, colors: np.ndarray) -> None:
        pos = np.asarray(sim.positions, dtype=np.float64)
        centres = view.to_pixel_indices(pos)
        robot_colors = colors[np.asarray(sim.group_of)]
        radius = float(sim.scenario.robot_radius) * view.scale
        if len(pos) > self.fast_threshold:
            self._stamp_robots(centres, robot_colors, radius)
            return
        r_px = max(1, int(round(radius)))
        outline = r_px >= 4
        circle = self.pygame.draw.circle
        for c, col in zip(centres.tolist(), robot_colors.tolist(), strict=True):
            circle(self.surface, col, c, r_px)
            if outline:
                circle(self.surface, _shade(col, 0.55), c, r_px, 1)
        headings = self.show_headings
        if headings is None:
            headings = ROBOT_MODELS[sim.scenario.robot_model].has_heading
        if headings and r_px >= 3:
            h = np.asarray(sim.headings, dtype=np.float64)
            tips = centres + np.rint(r_px * np.stack([np.cos(h), -np.sin(h)], axis=1))
            width = 2 if r_px >= 8 else 1
            line = self.pygame.draw.line
            for a, b in zip(centres.tolist(), tips.astype(np.int64).tolist(), strict=True):
                line(self.surface, TICK, a, b, width)

    def _stamp_robots(self, centres: np.ndarray, robot_colors: np.ndarray,
                      radius: float) -> None:
        """Write every robot as a pixel disc into the surface's pixel array at once."""
        r = max(0, int(round(radius)))
        dx, dy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        keep = dx**2 + dy**2 <= max(r * r, 0) + r  # a rounder small disc
        offsets = np.stack([dx[keep], dy[keep]], axis=1)
        pix = (centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
        cols = np.repeat(robot_colors, len(offsets), axis=0)
        left, top, w, h = self.surface.get_clip() if self.surface.get_clip() else (
            0, 0, self.width, self.height)
        ok = ((pix[:, 0] >= left) & (pix[:, 0] < left + w)
              & (pix[:, 1] >= top) & (pix[:, 1] < top + h))
        pixels = self.pygame.surfarray.pixels3d(self.surface)  # (W, H, 3) view, locks
        try:
            pixels[pix[ok, 0], pix[ok, 1]] = cols[ok]
        finally:
            del pixels

    def _get_font(self, small: bool = False) -> Any:
        """The header's font (about a 28th of the frame's smaller side, at least 14 px)
        or the legend's (four fifths of it, at least 12 px); None without font support."""
        if not self._font_tried:
            self._font_tried = True
            try:
                if not self.pygame.font.get_init():
                    self.pygame.font.init()
                size = max(14, min(self.width, self.height) // 28)
                self._font = self.pygame.font.Font(None, size)
                self._small_font = self.pygame.font.Font(None, max(12, int(0.8 * size)))
            except Exception:  # no font support headless: draw no text
                self._font = self._small_font = None
        return self._small_font if small else self._font

    def _blit_text(self, text: str, pos: tuple[int, int], small: bool = False) -> int:
        """Draw ``text`` with its top-left at ``pos``; returns its width (0 without a
        font)."""
        font = self._get_font(small)
        if font is None:
            return 0
        try:
            label = font.render(text, True, TEXT)
        except Exception:  # a broken font backend must not stop rendering
            return 0
        self.surface.blit(label, pos)
        return label.get_width()

    def header_text(self, sim: SwarmSim | WorldView) -> str:
        """The header line: scenario, robot controller, step, time, N, G, passed."""
        if not isinstance(sim, WorldView):
            sim = WorldView.of(sim)
        sc = sim.scenario
        text = (f"{sc.name} | robots: {sim.robot_controller} | t = {sim.t} "
                f"({sim.t * sc.dt:.1f} s) | N = {sim.n_robots} | G = {sim.n_groups}")
        if sim.passed_fraction is not None:
            text += f" | passed {100 * sim.passed_fraction:.0f}%"
        return text

    def _draw_text(self, sim: WorldView, view: Viewport) -> None:
        font = self._get_font()
        if font is None or view.top <= 0:
            return
        self._blit_text(self.header_text(sim),
                        (self.margin, max(0, (view.top - font.get_linesize()) // 2 + 2)))

    def _draw_icon(self, kind: str, color: Any, x: int, y: int) -> None:
        """An 18 x 12 pixel legend icon centred on row ``y``, from column ``x``."""
        draw = self.pygame.draw
        if kind == "robot":
            draw.circle(self.surface, color, (x + 9, y), 6)
            draw.circle(self.surface, _shade(color, 0.55), (x + 9, y), 6, 1)
        elif kind == "ellipse":
            draw.ellipse(self.surface, color, (x, y - 6, 18, 12), 2)
        elif kind == "dashed":
            tau = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
            pts = np.stack([x + 9 + 9 * np.cos(tau), y + 6 * np.sin(tau)], axis=1)
            self._dashed(pts, color, 2, period=3)
        elif kind == "goal":
            draw.line(self.surface, color, (x + 4, y - 5), (x + 14, y + 5), 3)
            draw.line(self.surface, color, (x + 4, y + 5), (x + 14, y - 5), 3)
        elif kind == "region":
            tau = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
            pts = np.stack([x + 9 + 9 * np.cos(tau), y + 6 * np.sin(tau)], axis=1)
            self._dashed(pts, _tint(color, 0.45), 1)
        elif kind == "checkpoint":
            draw.line(self.surface, _tint(color, 0.3), (x + 9, y - 6), (x + 9, y + 6), 2)

    def legend_origin(self, sim: SwarmSim | WorldView) -> tuple[int, int]:
        """Pixel ``(col, row)`` of the legend's top-left corner (below the arena)."""
        view = self.viewport(sim)
        return self.margin, self.height - view.bottom + 2

    def _draw_legend(self, sim: WorldView, view: Viewport) -> None:
        items = self.legend_items(sim)
        row_h = self._row_height()
        x0, y0 = self.legend_origin(sim)
        for r, row in enumerate(self._legend_rows(items)):
            x, y = x0, y0 + r * row_h + row_h // 2
            if y >= self.height:
                return
            for k in row:
                kind, color, label = items[k]
                self._draw_icon(kind, color, x, y)
                font = self._get_font(small=True)
                dy = font.get_linesize() // 2 if font is not None else 0
                x += 22 + self._blit_text(label, (x + 22, y - dy), small=True) + 12

    def _draw_scale_bar(self, sim: WorldView) -> None:
        metres, (x0, y), (x1, _) = self.scale_bar(sim)
        line = self.pygame.draw.line
        line(self.surface, SCALE_BAR, (x0, y), (x1, y), 3)
        line(self.surface, SCALE_BAR, (x0, y - 5), (x0, y + 5), 2)
        line(self.surface, SCALE_BAR, (x1, y - 5), (x1, y + 5), 2)
        font = self._get_font(small=True)
        if font is not None:
            self._blit_text(_length_label(metres), (x1 + 6, y - font.get_linesize() // 2),
                            small=True)

    # --------------------------------------------------------------------- window
    def _show(self) -> None:
        pg = self.pygame
        if self._window is None:
            pg.display.init()
            self._window = pg.display.set_mode((self.width, self.height))
            pg.display.set_caption(self.caption)
            self._clock = pg.time.Clock()
        self._window.blit(self.surface, (0, 0))
        pg.display.flip()
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                return
        if self.render_fps is not None:
            self._clock.tick(self.render_fps)

    @property
    def window_open(self) -> bool:
        """Whether the human-mode window is open."""
        return self._window is not None

    def close(self) -> None:
        """Close the human-mode window (if open); the renderer can still draw frames."""
        if self._window is not None:
            self.pygame.display.quit()
            self._window = None
            self._clock = None

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass
