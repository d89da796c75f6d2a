"""Render an episode of a scripted policy to a GIF (or an MP4).

Runs a scripted baseline (the paper's hierarchical method by default, or its comparison,
local repulsion only) on a scenario and draws every ``--every``-th step with
``swarm_envs.render.Renderer``:

    python examples/render_episode.py --scenario headon --n-robots 48 --steps 600 \\
        --every 3 --out results/episode.gif
    python examples/render_episode.py --policy local_repulsion --out results/flat.gif
    python examples/render_episode.py --scenario crossing --n-groups 4 --out results/x.mp4

Each frame has a header (scenario, robot controller, step, time), a legend of the group
colours and marks and a scale bar (frames at least 320 pixels wide and tall; smaller ones
keep the scale bar only, ``--no-legend`` drops the legend); the local repulsion
baseline's group ellipses are drawn dashed, since its robots do not follow them.

A ``.mp4`` output needs imageio-ffmpeg (``pip install imageio-ffmpeg``); without it the
frames go to a GIF of the same name. GIFs are written with Pillow. The episode stops early
when every robot is at its goal or the scenario's step limit is reached. Prints the path
written.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # off-screen drawing needs no display

from baselines.scripted import POLICIES  # noqa: E402
from swarm_envs.render import Renderer  # noqa: E402
from swarm_envs.robots import ROBOT_MODELS  # noqa: E402


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="headon", help="registered scenario name")
    p.add_argument("--policy", default="hierarchical", choices=sorted(POLICIES),
                   help="scripted policy driving both levels")
    p.add_argument("--n-robots", type=int, default=None, help="robots (scenario default)")
    p.add_argument("--n-groups", type=int, default=None, help="groups (scenario default)")
    p.add_argument("--robot-model", default=None,
                   choices=sorted(ROBOT_MODELS),
                   help="robot model (scenario default)")
    p.add_argument("--contact", default=None, choices=("slide", "stall"),
                   help="contact model (scenario default)")
    p.add_argument("--seed", type=int, default=0, help="placement seed")
    p.add_argument("--steps", type=int, default=600, help="maximum simulation steps")
    p.add_argument("--every", type=int, default=3, help="draw every k-th step")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of the output")
    p.add_argument("--size", type=int, default=640, help="frame width and height (pixels)")
    p.add_argument("--no-legend", action="store_true", help="draw no legend")
    p.add_argument("--out", type=Path, default=Path("results/episode.gif"),
                   help="output file, .gif or .mp4")
    args = p.parse_args(argv)
    for name in ("steps", "every", "size"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.fps > 0:
        p.error("--fps must be > 0")
    return args


def record(args: argparse.Namespace) -> tuple[list[np.ndarray], dict]:
    """Run the episode; return the frames and the episode summary."""
    kwargs = {k: v for k, v in (("n_robots", args.n_robots), ("n_groups", args.n_groups),
                                ("robot_model", args.robot_model),
                                ("contact", args.contact)) if v is not None}
    sim = POLICIES[args.policy]().make_sim(args.scenario, **kwargs)
    sim.reset(args.seed)
    renderer = Renderer(args.size, args.size, show_legend=False if args.no_legend else None)
    frames = [renderer.render(sim)]
    for step in range(1, args.steps + 1):
        out = sim.step()
        done = out.terminated or out.truncated
        if step % args.every == 0 or done or step == args.steps:
            frames.append(renderer.render(sim))
        if done:
            break
    renderer.close()
    return frames, sim.summary()


def write_gif(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Write ``frames`` (H, W, 3) uint8 as a looping GIF with Pillow."""
    from PIL import Image

    path = path.with_suffix(".gif")
    images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT)
              for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=max(20, round(1000.0 / fps)), loop=0, optimize=False)
    return path


def write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Write ``frames`` as an H.264 MP4 with imageio-ffmpeg."""
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, macro_block_size=1,
                                         quality=7)
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    return path


def write_video(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Write an MP4 if asked for and imageio-ffmpeg is installed, else a GIF."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        try:
            return write_mp4(frames, path, fps)
        except ImportError:
            print("imageio-ffmpeg is not installed; writing a GIF instead", file=sys.stderr)
    return write_gif(frames, path, fps)


def main(argv: Sequence[str] | None = None) -> Path:
    """Run the command line; returns the path written."""
    args = parse_args(argv)
    frames, summary = record(args)
    path = write_video(frames, args.out, args.fps)
    print(f"{args.policy} on {args.scenario}: {summary['steps']} steps, "
          f"paper_time {summary['paper_time']}, collisions {summary['collisions']}, "
          f"{len(frames)} frames")
    print(path)
    return path


if __name__ == "__main__":
    main()
