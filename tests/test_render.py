"""Tests of swarm_envs.render: frames, the transform, colours, human mode, the example."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("pygame")

from swarm_envs.render import (  # noqa: E402
    BACKGROUND,
    OBSTACLE,
    Renderer,
    Viewport,
    group_colors,
)
from swarm_envs.sim import SwarmSim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def sim() -> SwarmSim:
    s = SwarmSim("headon", n_robots=12)
    s.reset(0)
    return s


def _state(s: SwarmSim) -> dict:
    return {
        "positions": s.positions.copy(),
        "velocities": s.velocities.copy(),
        "headings": s.headings.copy(),
        "ellipses": s.ellipses.copy(),
        "group_velocities": s.group_velocities.copy(),
        "group_goals": s.group_goals.copy(),
        "goal_regions": s.goal_regions.copy(),
        "t": s.t,
        "summary": s.summary(),
    }


def _assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def test_rgb_array_shape_and_dtype(sim: SwarmSim) -> None:
    frame = Renderer(320, 240).render(sim)
    assert frame.shape == (240, 320, 3)
    assert frame.dtype == np.uint8
    assert frame.flags.writeable and frame.flags.c_contiguous


def test_frame_is_not_blank(sim: SwarmSim) -> None:
    frame = Renderer().render(sim)
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) > 5
    not_background = np.any(frame != np.array(BACKGROUND, np.uint8), axis=2)
    assert not_background.mean() > 0.2  # the arena floor at least


def test_viewport_keeps_aspect_fits_arena_and_puts_y_up() -> None:
    view = Viewport((-10.0, -5.0, 30.0, 5.0), 400, 300, 20)
    assert view.scale == pytest.approx(min(360 / 40, 260 / 10))
    corners = view.to_pixels(np.array([[-10.0, 5.0], [30.0, -5.0]]))
    assert np.all(corners >= 20 - 1e-9)
    assert corners[1, 0] <= 380 + 1e-9 and corners[1, 1] <= 280 + 1e-9
    # centred, and the same pixels per metre along both axes
    np.testing.assert_allclose(corners.mean(axis=0), [200.0, 150.0])
    size = corners[1] - corners[0]
    assert size[0] / 40.0 == pytest.approx(size[1] / 10.0)
    up = view.to_pixels(np.array([[0.0, 0.0], [0.0, 1.0]]))
    assert up[1, 1] < up[0, 1] and up[1, 0] == up[0, 0]


@pytest.mark.parametrize("fast", [False, True])
def test_robot_pixel_has_its_group_colour(sim: SwarmSim, fast: bool) -> None:
    renderer = Renderer(fast_threshold=0 if fast else 2000)
    frame = renderer.render(sim)
    colours = renderer.group_colors(sim)
    for i in (0, sim.n_robots - 1):
        col, row = renderer.world_to_pixel(sim, sim.positions[i])
        np.testing.assert_array_equal(frame[row, col], colours[sim.group_of[i]])
    # a point of the floor away from everything is not a robot colour
    col, row = renderer.world_to_pixel(sim, np.array(sim.scenario.arena[:2]) + 0.5)
    assert not any(np.array_equal(frame[row, col], c) for c in colours)


def test_robot_drawn_where_it_is_moved(sim: SwarmSim) -> None:
    renderer = Renderer()
    before = renderer.render(sim)
    col, row = renderer.world_to_pixel(sim, sim.positions[0])
    for _ in range(40):
        sim.step()
    after = renderer.render(sim)
    new_col, new_row = renderer.world_to_pixel(sim, sim.positions[0])
    assert (new_col, new_row) != (col, row)
    np.testing.assert_array_equal(after[new_row, new_col], renderer.group_colors(sim)[0])
    assert not np.array_equal(before, after)


def test_groups_have_different_colours(sim: SwarmSim) -> None:
    renderer = Renderer()
    frame = renderer.render(sim)
    first, last = 0, sim.n_robots - 1
    assert sim.group_of[first] != sim.group_of[last]
    (c0, r0), (c1, r1) = renderer.world_to_pixel(sim, sim.positions[[first, last]])
    assert not np.array_equal(frame[r0, c0], frame[r1, c1])
    many = group_colors(21)
    assert len(np.unique(many, axis=0)) == 21
    np.testing.assert_array_equal(group_colors(30)[:7], group_colors(7))


def test_obstacles_are_drawn() -> None:
    s = SwarmSim("bottleneck", n_robots=8)
    s.reset(0)
    renderer = Renderer()
    frame = renderer.render(s)
    centre = s.scenario.obstacles[0].mean(axis=0)
    col, row = renderer.world_to_pixel(s, centre)
    np.testing.assert_array_equal(frame[row, col], OBSTACLE)


def test_checkpoint_segments_are_normal_to_travel_at_the_fraction(sim: SwarmSim) -> None:
    seg = Renderer().checkpoint_segments(sim)
    assert seg.shape == (sim.n_groups, 2, 2)
    centres = sim.ellipses[:, :2]  # fresh from reset: the start abstractions
    travel = sim.group_goals - centres
    expected = centres + sim.scenario.checkpoint_fraction * travel
    np.testing.assert_allclose(seg.mean(axis=1), expected, atol=1e-9)
    along = np.einsum("gi,gi->g", seg[:, 1] - seg[:, 0], travel)
    np.testing.assert_allclose(along, 0.0, atol=1e-9)


def test_unicycle_and_large_swarm_render() -> None:
    s = SwarmSim("crossing", n_robots=16, n_groups=4, robot_model="unicycle")
    s.reset(1)
    frame = Renderer(200, 200).render(s)
    assert frame.shape == (200, 200, 3)
    big = SwarmSim("scale", n_robots=2400, n_groups=8)
    big.reset(0)
    renderer = Renderer(300, 300)
    frame = renderer.render(big)
    colours = renderer.group_colors(big)
    col, row = renderer.world_to_pixel(big, big.positions[-1])
    np.testing.assert_array_equal(frame[row, col], colours[-1])


def test_rendering_does_not_change_the_sim() -> None:
    rendered, plain = SwarmSim("headon", n_robots=12), SwarmSim("headon", n_robots=12)
    rendered.reset(3)
    plain.reset(3)
    renderer = Renderer(160, 160)
    before = _state(rendered)
    renderer.render(rendered)
    renderer.render(rendered, mode="human")
    _assert_same_state(before, _state(rendered))
    for _ in range(15):
        renderer.render(rendered)
        rendered.step()
        plain.step()
    renderer.close()
    _assert_same_state(_state(plain), _state(rendered))


def test_human_mode_opens_and_closes_headless(sim: SwarmSim) -> None:
    renderer = Renderer(200, 160, render_fps=60)
    assert not renderer.window_open
    for _ in range(3):
        assert renderer.render(sim, mode="human") is None
        sim.step()
    assert renderer.window_open
    import pygame

    assert pygame.display.get_surface().get_size() == (200, 160)
    renderer.close()
    assert not renderer.window_open
    renderer.close()  # idempotent
    assert renderer.render(sim).shape == (160, 200, 3)  # still draws off-screen


def test_bad_mode_and_unreset_sim_raise(sim: SwarmSim) -> None:
    renderer = Renderer()
    with pytest.raises(ValueError, match="render mode"):
        renderer.render(sim, mode="ansi")
    with pytest.raises(RuntimeError, match="reset"):
        renderer.render(SwarmSim("headon", n_robots=4))
    with pytest.raises(ValueError, match="width"):
        Renderer(width=0)


def test_example_writes_a_gif(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec = importlib.util.spec_from_file_location("render_episode",
                                                  ROOT / "examples" / "render_episode.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "ep.gif"
    path = module.main(["--scenario", "headon", "--n-robots", "12", "--steps", "6",
                        "--every", "2", "--size", "160", "--out", str(out)])
    assert path == out and out.stat().st_size > 0
    assert str(out) in capsys.readouterr().out
    from PIL import Image

    with Image.open(out) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 4  # t = 0, 2, 4, 6
        assert gif.size == (160, 160)
    flat = module.main(["--policy", "local_repulsion", "--n-robots", "8", "--steps", "2",
                        "--every", "1", "--size", "96", "--out", str(tmp_path / "f.gif")])
    assert flat.exists()
    # a frame large enough for the legend, and the same without it
    frames = {}
    for extra in ([], ["--no-legend"]):
        args = module.parse_args(["--n-robots", "8", "--steps", "1", "--size", "320", *extra])
        frames[bool(extra)] = module.record(args)[0][0]
    assert not np.array_equal(frames[False], frames[True])


# ------------------------------------------------ legend, scale bar, header, palette
def _flat_and_hierarchical(n_robots: int = 12, scenario: str = "headon", **kw):
    """The same start (seed 0) under the flat baseline and the hierarchical robots."""
    out = []
    for controller in ("flat", "hierarchical"):
        s = SwarmSim(scenario, n_robots=n_robots, robot_controller=controller, **kw)
        s.reset(0)
        out.append(s)
    return out


def _drawn_fraction(frame: np.ndarray, renderer: Renderer, sim: SwarmSim) -> float:
    """The fraction of the midpoints of group 0's ellipse outline segments with the
    ellipse colour within one pixel."""
    from swarm_envs.render import _ellipse_outlines, _shade

    color = np.array(_shade(renderer.group_colors(sim)[0], 0.85), np.uint8)
    pts = _ellipse_outlines(sim.ellipses[:1], renderer.ellipse_points)[0]
    mids = 0.5 * (pts + np.roll(pts, -1, axis=0))
    hits = 0
    for col, row in renderer.world_to_pixel(sim, mids).tolist():
        patch = frame[row - 1:row + 2, col - 1:col + 2].reshape(-1, 3)
        hits += bool(np.all(patch == color, axis=1).any())
    return hits / len(mids)


def test_flat_baseline_ellipses_are_dashed_and_labelled_unused() -> None:
    """The flat baseline's robots do not follow the ellipses: they are drawn dashed (a
    third of the outline) and the legend says so; the hierarchical ones solid."""
    flat, hier = _flat_and_hierarchical()
    renderer = Renderer(480, 480, ellipse_points=24)  # dashes several pixels long
    f_frame, h_frame = renderer.render(flat), renderer.render(hier)
    assert _drawn_fraction(h_frame, renderer, hier) > 0.95
    assert 0.2 < _drawn_fraction(f_frame, renderer, flat) < 0.5
    labels = [label for _, _, label in renderer.legend_items(flat)]
    assert "abstraction, not followed by its robots" in labels
    assert "group abstraction (followed)" in [x[2] for x in renderer.legend_items(hier)]
    assert "robots: flat" in renderer.header_text(flat)


def test_robots_driven_from_outside_are_named_so_and_their_ellipses_drawn_solid() -> None:
    """A step with ``robot_actions`` (the robots track) makes the header say "external
    policy" instead of the scripted controller the sim would otherwise run, and the
    legend drop its "(followed)" claim; a scripted step turns both back."""
    sim = SwarmSim("headon", n_robots=8, robot_controller="flat")
    sim.reset(0)
    renderer = Renderer(480, 480, ellipse_points=24)
    sim.step(robot_actions=np.zeros((8, 2)))
    assert "robots: external policy" in renderer.header_text(sim)
    assert "group abstraction" in [x[2] for x in renderer.legend_items(sim)]
    assert _drawn_fraction(renderer.render(sim), renderer, sim) > 0.95
    sim.step()
    assert "robots: flat" in renderer.header_text(sim)
    assert "abstraction, not followed by its robots" in \
        [x[2] for x in renderer.legend_items(sim)]


def test_the_arena_wall_band_scales_with_the_robots() -> None:
    """The wall band is 0.6 robot radii wide in pixels: 0.15 m for 0.25 m robots, and
    thinner on the e-puck's arena of 3.5 cm robots (at least 2 pixels)."""
    from swarm_envs.render import WALL

    for name in ("headon", "epuck"):
        sim = SwarmSim(name, n_robots=6)
        sim.reset(0)
        renderer = Renderer(640, 480)
        frame = renderer.render(sim)
        view = renderer.viewport(sim)
        x0, y0, _, h = view.arena_rect()
        row = frame[y0 + h // 2, :x0 + 1]
        band = int(np.all(row == np.array(WALL, np.uint8), axis=1).sum())
        want = max(2, round(0.6 * sim.scenario.robot_radius * view.scale))
        assert band == want, (name, band, want)


def test_legend_is_drawn_below_the_arena_and_names_every_group() -> None:
    """The legend band below the arena holds drawn pixels (one swatch per group); it
    differs between the two methods (the ellipse entry) and is empty without it."""
    flat, hier = _flat_and_hierarchical(24, "crossing", n_groups=8)
    renderer = Renderer(640, 640)
    view = renderer.viewport(hier)
    items = renderer.legend_items(hier)
    assert [x[2] for x in items[:8]] == [f"group {g}" for g in range(1, 9)]
    colours = renderer.group_colors(hier)
    for (kind, colour, _), expected in zip(items[:8], colours, strict=True):
        assert kind == "robot" and colour == tuple(int(v) for v in expected)
    band = slice(renderer.height - view.bottom, renderer.height)
    h_frame, f_frame = renderer.render(hier), renderer.render(flat)
    legend = h_frame[band]
    assert np.any(legend != np.array(BACKGROUND, np.uint8), axis=2).mean() > 0.02
    # every group's swatch colour is in the legend band
    for c in colours:
        assert np.all(legend == c, axis=2).any()
    assert not np.array_equal(legend, f_frame[band])
    bare = Renderer(640, 640, show_legend=False, show_scale_bar=False)
    assert bare.viewport(hier).bottom == 0
    assert bare.viewport(hier).scale > view.scale  # the arena gets the room


def test_scale_bar_length_in_pixels_matches_the_metres(sim: SwarmSim) -> None:
    """The bar is 1, 2 or 5 times a power of ten metres, at most a quarter of the arena
    wide, and drawn as that many pixels at the viewport's scale."""
    from swarm_envs.render import SCALE_BAR, scale_bar_length

    assert scale_bar_length(10.0, 100.0) == 10.0
    assert scale_bar_length(10.0, 99.0) == 5.0
    assert scale_bar_length(10.0, 45.0) == 2.0
    assert scale_bar_length(1000.0, 150.0) == 0.1
    with pytest.raises(ValueError, match="pixels_per_metre"):
        scale_bar_length(0.0, 10.0)
    for size in ((640, 640), (400, 300)):
        renderer = Renderer(*size)
        frame = renderer.render(sim)
        metres, (x0, y0), (x1, y1) = renderer.scale_bar(sim)
        view = renderer.viewport(sim)
        assert y0 == y1 and x1 - x0 == round(metres * view.scale)
        assert metres * view.scale <= 0.25 * view.arena_rect()[2] + 1
        row = frame[y0, x0:x1 + 1]
        assert np.all(row == np.array(SCALE_BAR, np.uint8))
        # below the arena, inside the frame
        left, top, width, height = view.arena_rect()
        assert top + height < y0 < renderer.height


def test_view_fits_the_arena_between_header_and_legend(sim: SwarmSim) -> None:
    renderer = Renderer(640, 480)
    view = renderer.viewport(sim)
    left, top, width, height = view.arena_rect()
    assert view.top > 0 and view.bottom > 0
    assert top >= view.top + view.margin - 1
    assert top + height <= renderer.height - view.bottom - view.margin + 1
    assert left >= view.margin - 1 and left + width <= renderer.width - view.margin + 1
    # the arena fills the free height or the free width
    free = (renderer.width - 2 * view.margin,
            renderer.height - view.top - view.bottom - 2 * view.margin)
    assert max(width / free[0], height / free[1]) > 0.99
    # the header holds drawn text
    frame = renderer.render(sim)
    header = frame[:view.top]
    assert np.any(header != np.array(BACKGROUND, np.uint8), axis=2).any()


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _lab(linear: np.ndarray) -> np.ndarray:
    xyz = linear @ np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                             [0.0193, 0.1192, 0.9505]]).T / [0.95047, 1.0, 1.08883]
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]),
                     200 * (f[:, 1] - f[:, 2])], axis=1)


def _ciede2000(lab1: np.ndarray, lab2: np.ndarray) -> np.ndarray:
    """CIEDE2000 (Sharma, Wu & Dalal 2005), row by row."""
    l1, a1, b1 = lab1.T
    l2, a2, b2 = lab2.T
    cm = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    g = 0.5 * (1 - np.sqrt(cm**7 / (cm**7 + 25.0**7)))
    a1, a2 = (1 + g) * a1, (1 + g) * a2
    c1, c2 = np.hypot(a1, b1), np.hypot(a2, b2)
    h1, h2 = np.degrees(np.arctan2(b1, a1)) % 360, np.degrees(np.arctan2(b2, a2)) % 360
    dh = h2 - h1
    dh = np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh))
    dh = np.where(c1 * c2 == 0, 0.0, dh)
    big_dh = 2 * np.sqrt(c1 * c2) * np.sin(np.radians(dh / 2))
    hs = h1 + h2
    hm = np.where(np.abs(h1 - h2) > 180, np.where(hs < 360, (hs + 360) / 2, (hs - 360) / 2),
                  hs / 2)
    hm = np.where(c1 * c2 == 0, hs, hm)
    t = (1 - 0.17 * np.cos(np.radians(hm - 30)) + 0.24 * np.cos(np.radians(2 * hm))
         + 0.32 * np.cos(np.radians(3 * hm + 6)) - 0.20 * np.cos(np.radians(4 * hm - 63)))
    lm, cpm = (l1 + l2) / 2, (c1 + c2) / 2
    rc = 2 * np.sqrt(cpm**7 / (cpm**7 + 25.0**7))
    rt = -np.sin(np.radians(60 * np.exp(-(((hm - 275) / 25) ** 2)))) * rc
    sl = 1 + 0.015 * (lm - 50) ** 2 / np.sqrt(20 + (lm - 50) ** 2)
    sc, sh = 1 + 0.045 * cpm, 1 + 0.015 * cpm * t
    dl, dc = l2 - l1, c2 - c1
    return np.sqrt((dl / sl) ** 2 + (dc / sc) ** 2 + (big_dh / sh) ** 2
                   + rt * (dc / sc) * (big_dh / sh))


#: Machado, Oliveira & Fernandes (2009), severity 1, on linear RGB.
_DICHROMACY = {
    "protanopia": [[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216],
                   [-0.003882, -0.048116, 1.051998]],
    "deuteranopia": [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413],
                     [-0.011820, 0.042940, 0.968881]],
    "tritanopia": [[1.255528, -0.076749, -0.178779], [-0.078411, 0.930809, 0.147602],
                   [0.004733, 0.691367, 0.303900]],
}


def _smallest_difference(colours: np.ndarray) -> float:
    """The smallest CIEDE2000 difference of any two colours, under normal vision and the
    three simulated dichromacies."""
    i, j = np.triu_indices(len(colours), 1)
    worst = np.inf
    for m in [np.eye(3)] + [np.array(v) for v in _DICHROMACY.values()]:
        lab = _lab(np.clip(_srgb_to_linear(colours) @ m.T, 0.0, 1.0))
        worst = min(worst, float(_ciede2000(lab[i], lab[j]).min()))
    return worst


def test_ciede2000_reference_pairs() -> None:
    """Sharma et al.'s published test pairs 1 and 17."""
    lab1 = np.array([[50.0, 2.6772, -79.7751], [50.0, 2.5, 0.0]])
    lab2 = np.array([[50.0, 0.0, -82.7485], [73.0, 25.0, -18.0]])
    np.testing.assert_allclose(_ciede2000(lab1, lab2), [2.0425, 27.1492], atol=1e-4)


def test_palette_tells_eight_groups_apart_for_colour_blind_viewers() -> None:
    """Any two of the first 8 group colours differ by CIEDE2000 > 17 under normal vision
    and simulated protanopia, deuteranopia and tritanopia (Okabe-Ito's seven plus a
    darker blue, the previous palette, by under 11); the colours are visible on the
    white floor and are not greys."""
    colours = group_colors(8).astype(float)
    assert len(np.unique(colours, axis=0)) == 8
    assert _smallest_difference(colours) > 17.0
    for n in (2, 4, 6):
        assert _smallest_difference(colours[:n]) > 19.0
    okabe_ito = np.array([(0, 114, 178), (213, 94, 0), (0, 158, 115), (230, 159, 0),
                          (86, 180, 233), (204, 121, 167), (240, 228, 66), (0, 68, 107)],
                         float)
    assert _smallest_difference(okabe_ito) < 11.0
    lab = _lab(_srgb_to_linear(colours))
    assert np.all((lab[:, 0] > 35) & (lab[:, 0] < 80))
    assert np.all(np.hypot(lab[:, 1], lab[:, 2]) > 35)
