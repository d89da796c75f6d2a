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
