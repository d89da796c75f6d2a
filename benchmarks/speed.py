#!/usr/bin/env python
"""Throughput benchmark of swarm_envs' faces, with mpe2 and VMAS as peers.

Faces (``--faces``), each measured at every size N (``--sizes``):

- ``sim_groups``: the simulation with the groups as agents: ``SwarmSim.step`` with
  random external group actions (G, 2); the robots are scripted inside (eq. (4), with
  the neighbour search). No observations, rewards or dicts.
- ``array_robots``: the array face with the robots as agents: ``env.sim.step`` with
  random external robot actions (N, 2), then ``env.robot_observations()`` builds the
  (N, 91) float32 observation array each step.
- ``dict_robots``: the PettingZoo face: ``parallel_env(control="robots").step`` with a
  random action dict (observation, reward, termination and info dicts every step).
- ``aec_robots`` (only when named in ``--faces``): PettingZoo's AEC face, ``env()``: one
  cycle of ``last()`` and ``step(action)`` for every agent in turn is one step.
- ``vec_robots``: the stable-baselines3 face: ``SwarmVecEnv(control="robots")`` stepped
  with a random (num_envs, 2) array (observations and rewards as arrays).

Peers (``--peers``, when installed; at the sizes N <= ``--peer-max-n``): mpe2's
``simple_spread`` (``simple_spread_v4`` from mpe2 1.2, ``_v3`` before; PettingZoo parallel
API, N agents and N landmarks, continuous actions, full observations) and VMAS's
``navigation`` (``--vmas-envs`` batched worlds on the CPU, its default density of 4 agents
in 2 m x 2 m kept by spawning in a square of side ``max(2, sqrt N)``).

Method. Every (face, N) runs in a fresh subprocess, so that its peak resident memory
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``, read in the child at its end) is its own.
The child builds the env, times ``--reset-repeats`` resets (the median is reported),
warms up for ``--warmup`` steps, then times ``--repeats`` windows of ``--steps`` steps and
reports the medians (the tables show the fastest and slowest window beside them). The
windows follow each other along one episode (steps ``warmup`` to ``warmup + repeats *
steps``), the same steps at every N. A peer's window is cut to
fewer steps (at least 5) when it would last longer than ``--peer-max-window-s`` (2 s), so
that the slow peers finish (``--max-window-s`` does the same for swarm_envs, off by
default); the steps actually timed are in the JSON. Random actions are drawn afresh every
step, i.i.d. uniform over the action box, as a random policy acts; the draw is timed
(numpy's uniform of an (N, 2) batch: about 3 us at N = 12 and 100, 11 us at 1,000, 86
us at 10,000), and so is building the action dict from the batch (a policy's output is a
batch). A short cycled pool of batches is not random: its nonzero mean drives every agent
steadily one way, so later windows timed a crowd pinned to the walls. Crowded steps cost
more (mostly pymunk's contact solver, see ``benchmarks/contact_cost.py``). Episodes do
not end during timing (``max_cycles`` = 10**7); were one to end, the reset is timed out
of the window and counted. Throughput is agent-steps per
second: robots (all worlds' robots for the VecEnv) times steps per second; for
``sim_groups`` it counts the robots too (robot-steps), not the G group agents.

Scenarios: ``headon`` (2 groups) for N <= 100, ``scale`` with ``--groups-large`` (8)
groups above, the same 8 at N = 1,000 and 10,000 so that the step-time growth between
them is that of N alone (``--groups-large 16`` halves the groups at 10,000); contact
``"slide"``, holonomic robots, the scripted levels' default gains.

Examples::

    python benchmarks/speed.py                          # the full table (a few minutes)
    python benchmarks/speed.py --peers --json speed.json
    python benchmarks/speed.py --quick                  # N = 12, 100, 1000; ~15 s

The parent process stays light (no numpy) so that the children's ``ru_maxrss``, which
Linux carries across ``exec``, is not raised by the parent's own.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from typing import Any

FACES: tuple[str, ...] = ("sim_groups", "array_robots", "dict_robots", "vec_robots")
#: Faces timed only when asked for (``--faces``).
EXTRA_FACES: tuple[str, ...] = ("aec_robots",)
PEERS: tuple[str, ...] = ("mpe2_simple_spread", "vmas_navigation")
ROBOT_FACES: tuple[str, ...] = ("array_robots", "dict_robots", "vec_robots")

FACE_TITLES = {
    "sim_groups": "sim, groups as agents (SwarmSim + random group actions)",
    "array_robots": "array, robots as agents (sim.step + robot_observations)",
    "dict_robots": "PettingZoo dict, robots (parallel_env.step)",
    "vec_robots": "SB3 VecEnv, robots (SwarmVecEnv.step)",
    "aec_robots": "PettingZoo AEC, robots (env(): last() and step() per agent)",
}
PEER_TITLES = {
    "mpe2_simple_spread": "mpe2 simple_spread (v4, or v3 before mpe2 1.2; parallel, continuous)",
    "vmas_navigation": "VMAS navigation (CPU, batched)",
}
PEER_MODULES = {"mpe2_simple_spread": "mpe2", "vmas_navigation": "vmas"}

DEFAULT_SIZES: tuple[int, ...] = (12, 48, 100, 1000, 10000)
QUICK_SIZES: tuple[int, ...] = (12, 100, 1000)
#: Largest N run on the two-group ``headon`` scenario; above it, ``scale``.
HEADON_MAX_N = 100
#: Never reached during a run: no episode ends by truncation while timing.
MAX_CYCLES = 10**7
MIN_WINDOW_STEPS = 5
RATIO_N = 100

#: The issue's targets (printed beside the figures, never asserted).
TARGET_RATE = {("sim_groups", 1000): 800_000, ("array_robots", 1000): 300_000,
               ("dict_robots", 100): 150_000}
TARGET_STEP_GROWTH = 12.0   # step time at N=10,000 <= 12x that at N=1,000
TARGET_RESET_S = 2.0        # reset at N=10,000
TARGET_RSS_MB = 400.0       # peak RSS at N=10,000
TARGET_RATIO = {"mpe2_simple_spread": 500.0, "vmas_navigation": 30.0}   # at N=100

SETTINGS_FULL = {"steps": 200, "repeats": 5, "warmup": 20, "reset_repeats": 3,
                 "max_window_s": 0.0, "peer_max_window_s": 2.0}
SETTINGS_QUICK = {"steps": 20, "repeats": 3, "warmup": 3, "reset_repeats": 2,
                  "max_window_s": 0.0, "peer_max_window_s": 0.3}


# =============================================================================== child
def _scenario(n: int, groups_large: int) -> tuple[str, dict[str, Any]]:
    """The scenario name and keyword arguments used at size ``n``."""
    kwargs: dict[str, Any] = {"n_robots": n, "contact": "slide", "robot_model": "holonomic",
                              "max_cycles": MAX_CYCLES}
    if n <= HEADON_MAX_N:
        return "headon", {**kwargs, "n_groups": 2}
    return "scale", {**kwargs, "n_groups": groups_large}


class _Case:
    """What the harness times: ``reset(seed)``, and ``step()`` returning True when the
    episode ended (the harness then resets, out of the window)."""

    reset: Callable[[int], None]
    step: Callable[[], bool]
    agents_per_step: int
    info: dict[str, Any]
    auto_resets: Callable[[], int] = staticmethod(lambda: 0)


def _uniform(rng: Any, shape: tuple[int, ...], scale: float = 1.0, low: float = -1.0,
             dtype: Any = None) -> Callable[[], Any]:
    """A fresh i.i.d. batch, ``scale * U(low, 1)`` of ``shape`` (cast to ``dtype``), per
    call."""
    draw = rng.uniform

    def nxt() -> Any:
        batch = draw(low, 1.0, shape)
        if scale != 1.0:
            batch *= scale
        return batch if dtype is None else batch.astype(dtype)
    return nxt


def _case_face(face: str, n: int, spec: dict[str, Any]) -> _Case:
    import numpy as np

    rng = np.random.default_rng(spec["seed"])
    name, kwargs = _scenario(n, spec["groups_large"])
    case = _Case()
    case.info = {"scenario": name, "n_groups": kwargs["n_groups"], "contact": "slide",
                 "robot_model": "holonomic", "max_cycles": MAX_CYCLES}
    if face == "sim_groups":
        from swarm_envs.sim import SwarmSim

        sim = SwarmSim(name, robot_controller="hierarchical", group_controller="avoidance",
                       **kwargs)
        scale = sim.group_gains.max_accel
        nxt = _uniform(rng, (sim.n_groups, 2), scale)

        def step() -> bool:
            out = sim.step(group_actions=nxt())
            return out.terminated or out.truncated

        case.reset, case.step, case.agents_per_step = sim.reset, step, n
        case.info["agents"] = "groups (throughput counts robot-steps)"
        return case

    from swarm_envs import parallel_env

    if face == "array_robots":
        env = parallel_env(name, control="robots", **kwargs)
        sim = env.sim
        nxt = _uniform(rng, (n, 2), env.robot_action_scale)

        def reset(seed: int) -> None:
            sim.reset(seed)
            env.robot_observations()

        def step() -> bool:
            out = sim.step(robot_actions=nxt())
            env.robot_observations()
            return out.terminated or out.truncated

        case.reset, case.step, case.agents_per_step = reset, step, n
        case.info["obs_dim"] = int(env.observation_space("robot_0").shape[0])
        return case

    if face == "dict_robots":
        env = parallel_env(name, control="robots", **kwargs)
        agents = list(env.possible_agents)
        nxt = _uniform(rng, (n, 2), dtype=np.float32)

        def reset(seed: int) -> None:
            env.reset(seed=seed)

        def step() -> bool:
            env.step(dict(zip(agents, nxt(), strict=True)))
            return not env.agents

        case.reset, case.step, case.agents_per_step = reset, step, n
        case.info["obs_dim"] = int(env.observation_space("robot_0").shape[0])
        return case

    if face == "aec_robots":
        from swarm_envs import env as aec_env

        env = aec_env(name, control="robots", **kwargs)
        nxt = _uniform(rng, (n, 2), dtype=np.float32)

        def reset(seed: int) -> None:
            env.reset(seed=seed)

        def step() -> bool:
            # one cycle: every agent observes (last) and acts in turn
            batch = nxt()
            for k in range(n):
                _, _, termination, truncation, _ = env.last()
                env.step(None if termination or truncation else batch[k])
            return not env.agents

        case.reset, case.step, case.agents_per_step = reset, step, n
        case.info["obs_dim"] = int(env.observation_space("robot_0").shape[0])
        return case

    if face == "vec_robots":
        _set_torch_threads(spec["torch_threads"])
        from swarm_envs.vector import SwarmVecEnv

        worlds = spec["vec_worlds"]
        venv = SwarmVecEnv(name, "robots", n_worlds=worlds, seed=spec["seed"], **kwargs)
        nxt = _uniform(rng, (venv.num_envs, 2), dtype=np.float32)
        ends = {"n": 0}

        def reset(seed: int) -> None:
            venv.seed(seed)
            venv.reset()

        def step() -> bool:
            _, _, dones, _ = venv.step(nxt())
            if dones.any():     # the VecEnv resets the world itself; counted, not excluded
                ends["n"] += 1
            return False

        case.reset, case.step, case.agents_per_step = reset, step, venv.num_envs
        case.auto_resets = lambda: ends["n"]
        case.info.update(worlds=worlds, obs_dim=int(venv.observation_space.shape[0]))
        return case
    raise ValueError(f"unknown face {face!r}")


def _set_torch_threads(threads: int) -> None:
    """Torch's intra-op threads; on a busy machine its spinning threads slow it down many
    times, so the benchmark defaults to one (``--torch-threads``)."""
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def _case_peer(peer: str, n: int, spec: dict[str, Any]) -> _Case:
    import numpy as np

    rng = np.random.default_rng(spec["seed"])
    case = _Case()
    if peer == "mpe2_simple_spread":
        import mpe2

        # mpe2 1.2 renamed simple_spread_v3 to v4 (same task, optional k-nearest
        # observations, off by default); take the newest the installed release has.
        version = "simple_spread_v4" if hasattr(mpe2, "simple_spread_v4") else "simple_spread_v3"
        env = getattr(mpe2, version).parallel_env(N=n, max_cycles=MAX_CYCLES,
                                                   continuous_actions=True)
        agents = list(env.possible_agents)
        dim = int(env.action_space(agents[0]).shape[0])
        nxt = _uniform(rng, (n, dim), low=0.0, dtype=np.float32)

        def reset(seed: int) -> None:
            env.reset(seed=seed)

        def step() -> bool:
            env.step(dict(zip(agents, nxt(), strict=True)))
            return not env.agents

        case.reset, case.step, case.agents_per_step = reset, step, n
        case.info = {"env": version, "envs": 1, "landmarks": n, "continuous_actions": True,
                     "obs_dim": int(env.observation_space(agents[0]).shape[0])}
        return case

    if peer == "vmas_navigation":
        import warnings

        warnings.filterwarnings("ignore")
        _set_torch_threads(spec["torch_threads"])
        import torch
        import vmas

        envs = spec["vmas_envs"]
        side = max(1.0, math.sqrt(n) / 2.0)   # half-side: 4 agents in 2 m x 2 m, as default
        env = vmas.make_env("navigation", num_envs=envs, device="cpu",
                            continuous_actions=True, seed=spec["seed"], n_agents=n,
                            world_spawning_x=side, world_spawning_y=side)
        gen = torch.Generator().manual_seed(spec["seed"])

        def nxt() -> list:
            return list((torch.rand(n, envs, 2, generator=gen) * 2.0 - 1.0).unbind(0))
        done_steps = {"n": 0}

        def reset(seed: int) -> None:
            env.reset(seed=seed)

        def step() -> bool:
            _, _, dones, _ = env.step(nxt())
            if bool(dones.any()):   # VMAS does not reset by itself; it keeps stepping
                done_steps["n"] += 1
            return False

        case.reset, case.step, case.agents_per_step = reset, step, n * envs
        case.auto_resets = lambda: done_steps["n"]
        case.info = {"envs": envs, "spawn_half_side_m": side, "device": "cpu",
                     "torch_threads": torch.get_num_threads()}
        return case
    raise ValueError(f"unknown peer {peer!r}")


def _rss_mb() -> tuple[float, float | None]:
    """(ru_maxrss, VmHWM) of this process in MB (2**20 bytes); VmHWM is None off Linux."""
    import resource

    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    maxrss_mb = maxrss / 2**20 if sys.platform == "darwin" else maxrss / 2**10
    hwm = None
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    hwm = int(line.split()[1]) / 2**10
    except OSError:
        pass
    return maxrss_mb, hwm


def _run_case(spec: dict[str, Any]) -> dict[str, Any]:
    """Build, reset, warm up and time one configuration; the child's whole job."""
    kind, what, n = spec["kind"], spec["name"], spec["n"]
    perf = time.perf_counter
    t0 = perf()
    case = _case_face(what, n, spec) if kind == "face" else _case_peer(what, n, spec)
    build_s = perf() - t0
    import_rss_mb, _ = _rss_mb()  # imports and construction: everything but the episode

    seed = spec["seed"]
    resets = []
    for k in range(spec["reset_repeats"]):
        t = perf()
        case.reset(seed + k)
        resets.append(perf() - t)

    ends = {"n": 0}

    def run(steps: int, budget_s: float = 0.0) -> tuple[int, float]:
        """Run up to ``steps`` steps (stop early past ``budget_s`` > 0, after 2); return
        the steps run and their time, resets after an episode end excluded."""
        excluded, start, done = 0.0, perf(), 0
        while done < steps:
            if case.step():
                r = perf()
                ends["n"] += 1
                case.reset(seed + 1000 + ends["n"])
                excluded += perf() - r
            done += 1
            if budget_s > 0 and done >= 2 and perf() - start - excluded > budget_s:
                break
        return done, perf() - start - excluded

    max_window = spec["max_window_s" if kind == "face" else "peer_max_window_s"]
    warm_steps, warm_s = run(max(spec["warmup"], 1), max_window)
    window = spec["steps"]
    if max_window > 0:
        estimate = warm_s / warm_steps
        fit = int(max_window / max(estimate, 1e-9))
        window = max(min(MIN_WINDOW_STEPS, window), min(window, fit))
    windows = []
    for _ in range(spec["repeats"]):
        steps, elapsed = run(window)
        windows.append(elapsed / steps)
    step_s = statistics.median(windows)
    peak_mb, hwm_mb = _rss_mb()
    return {
        "kind": kind, "name": what, "n": n,
        "agents_per_step": case.agents_per_step,
        "agent_steps_per_s": case.agents_per_step / step_s,
        "robot_steps_per_s": (case.agents_per_step / step_s if kind == "face" else None),
        "step_ms": step_s * 1e3,
        "step_ms_windows": [w * 1e3 for w in windows],
        "agent_steps_per_s_windows": [case.agents_per_step / w for w in windows],
        "steps_per_window": window,
        "warmup_steps": warm_steps,
        "reset_s": statistics.median(resets),
        "reset_s_all": resets,
        "build_s": build_s,
        "peak_rss_mb": peak_mb,
        "vm_hwm_mb": hwm_mb,
        "import_rss_mb": import_rss_mb,
        "episode_ends_excluded": ends["n"],
        "auto_reset_steps": case.auto_resets(),
        **case.info,
    }


def _child_main(spec_json: str) -> int:
    result = _run_case(json.loads(spec_json))
    sys.stdout.write("\n" + json.dumps(result) + "\n")
    return 0


# ============================================================================== parent
def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores, versions and the thread variables of this machine (no heavy imports)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    thread_vars = {k: v for k, v in sorted(os.environ.items())
                   if k.startswith(("OPENBLAS", "OMP_", "MKL_", "NUMEXPR_"))}
    dists = ("numpy", "scipy", "pymunk", "pettingzoo", "gymnasium", "stable-baselines3",
             "torch", "swarm_envs", "mpe2", "vmas")
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": {d: _version(d) for d in dists},
        "thread_env": thread_vars,
        "load_average_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}"
                                         ) from exc
    if not values or min(values) < 2:
        raise argparse.ArgumentTypeError(f"sizes must be integers >= 2, got {text!r}")
    return values


def _face_list(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in values if v not in FACES + EXTRA_FACES]
    if unknown or not values:
        raise argparse.ArgumentTypeError(f"unknown face(s) {unknown or text!r}; valid: "
                                         f"{', '.join(FACES + EXTRA_FACES)}")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="benchmarks/speed.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Every (face, N) runs in a fresh subprocess; figures are medians over the "
               "timing windows. Targets are printed, never enforced.")
    p.add_argument("--sizes", type=_int_list, default=None,
                   help="robot counts N, comma-separated (default 12,48,100,1000,10000; "
                        "--quick: 12,100,1000)")
    p.add_argument("--faces", type=_face_list, default=list(FACES),
                   help=f"faces to time (default {','.join(FACES)}; also "
                   f"{','.join(EXTRA_FACES)})")
    p.add_argument("--peers", action="store_true",
                   help="also time mpe2 simple_spread and VMAS navigation when installed")
    p.add_argument("--quick", action="store_true",
                   help="N = 12, 100, 1000 and few steps (about 15 s without --peers)")
    p.add_argument("--steps", type=int, default=None, help="steps per timing window (200)")
    p.add_argument("--repeats", type=int, default=None, help="timing windows (5)")
    p.add_argument("--warmup", type=int, default=None, help="warm-up steps (20)")
    p.add_argument("--reset-repeats", type=int, default=None, help="timed resets (3)")
    p.add_argument("--max-window-s", type=float, default=None,
                   help="cut a swarm_envs window to fewer steps (>= 5) when it would last "
                        "longer than this many seconds; 0: never (default 0)")
    p.add_argument("--peer-max-window-s", type=float, default=None,
                   help="the same for the peers (default 2.0; --quick 0.3)")
    p.add_argument("--groups-large", type=int, default=8,
                   help="groups of the scale scenario for N > 100 (8)")
    p.add_argument("--vec-worlds", type=int, default=1,
                   help="worlds of the SwarmVecEnv (1; num_envs = worlds x N)")
    p.add_argument("--vmas-envs", type=int, default=32, help="VMAS batched worlds (32)")
    p.add_argument("--peer-max-n", type=int, default=RATIO_N,
                   help="time the peers only at N up to this (100; their cost grows as N^2)")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch intra-op threads in the children (1; 0 leaves torch's own)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--child-timeout", type=float, default=1800.0,
                   help="seconds before a configuration is abandoned (1800)")
    p.add_argument("--json", metavar="PATH", default=None, help="write every figure here")
    p.add_argument("--child", metavar="SPEC", default=None, help=argparse.SUPPRESS)
    return p


def resolve_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run's settings: explicit options over the --quick or full defaults."""
    base = SETTINGS_QUICK if args.quick else SETTINGS_FULL
    out = {k: (getattr(args, k) if getattr(args, k) is not None else v)
           for k, v in base.items()}
    for key in ("steps", "repeats", "warmup", "reset_repeats"):
        if out[key] < 1:
            raise SystemExit(f"speed.py: --{key.replace('_', '-')} must be >= 1")
    for key in ("max_window_s", "peer_max_window_s"):
        if out[key] < 0:
            raise SystemExit(f"speed.py: --{key.replace('_', '-')} must be >= 0")
    for key in ("groups_large", "vec_worlds", "vmas_envs"):
        if getattr(args, key) < 1:
            raise SystemExit(f"speed.py: --{key.replace('_', '-')} must be >= 1")
    sizes = args.sizes if args.sizes is not None else list(
        QUICK_SIZES if args.quick else DEFAULT_SIZES)
    out.update(sizes=sizes, faces=list(args.faces), peers=bool(args.peers),
               quick=bool(args.quick), groups_large=args.groups_large,
               vec_worlds=args.vec_worlds, vmas_envs=args.vmas_envs,
               peer_max_n=args.peer_max_n, torch_threads=args.torch_threads, seed=args.seed,
               max_cycles=MAX_CYCLES, child_timeout_s=args.child_timeout)
    return out


def run_child(kind: str, name: str, n: int, settings: dict[str, Any]) -> dict[str, Any]:
    """One configuration in a fresh interpreter; its result, or an ``error`` record."""
    spec = {**settings, "kind": kind, "name": name, "n": n}
    cmd = [sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec)]
    base = {"kind": kind, "name": name, "n": n}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True,
                              timeout=settings["child_timeout_s"], check=False)
    except subprocess.TimeoutExpired:
        return {**base, "error": f"timed out after {settings['child_timeout_s']:.0f} s"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {**base, "error": f"exit {proc.returncode}: {tail}"}
    return json.loads(lines[-1])


def peer_status() -> dict[str, str | None]:
    """None for an installed peer, else why it is skipped."""
    return {p: (None if importlib.util.find_spec(m) is not None else
                f"{m} not installed (pip install {m})")
            for p, m in PEER_MODULES.items()}


# -------------------------------------------------------------------------- tables
def _fmt_rate(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}"


def _fmt_windows(r: dict) -> str:
    """The median step time and, in brackets, the fastest and slowest window's."""
    w = r.get("step_ms_windows") or [r["step_ms"]]
    return f"{_fmt_ms(r['step_ms'])} [{_fmt_ms(min(w))}, {_fmt_ms(max(w))}]"


def _fmt_ms(x: float) -> str:
    return f"{x:.3g}" if x < 100 else f"{x:,.0f}"


def _fmt_s(x: float) -> str:
    return f"{x:.2g}" if x < 0.01 else f"{x:.3f}"


def _met(ok: bool) -> str:
    return "met" if ok else "**missed**"


def _find(records: Sequence[dict], kind: str, name: str, n: int) -> dict | None:
    for r in records:
        if r["kind"] == kind and r["name"] == name and r["n"] == n and "error" not in r:
            return r
    return None


def face_targets(rec: dict, records: Sequence[dict]) -> str:
    """The issue's targets for this row, with met / missed."""
    face, n = rec["name"], rec["n"]
    parts = []
    if (face, n) in TARGET_RATE:
        goal = TARGET_RATE[(face, n)]
        parts.append(f">= {goal:,} /s: {_met(rec['agent_steps_per_s'] >= goal)}")
    if n == 10000:
        ref = _find(records, "face", face, 1000)
        if ref is not None:
            growth = rec["step_ms"] / ref["step_ms"]
            parts.append(f"step <= {TARGET_STEP_GROWTH:g}x N=1,000 ({growth:.1f}x): "
                         f"{_met(growth <= TARGET_STEP_GROWTH)}")
        parts.append(f"reset < {TARGET_RESET_S:g} s: {_met(rec['reset_s'] < TARGET_RESET_S)}")
        parts.append(f"RSS < {TARGET_RSS_MB:g} MB: "
                     f"{_met(rec['peak_rss_mb'] < TARGET_RSS_MB)}")
    return "; ".join(parts)


def ratios(records: Sequence[dict]) -> list[dict[str, Any]]:
    """swarm_envs' robot faces over each peer, in agent-steps/s, where both ran."""
    out = []
    for peer in PEERS:
        for p in (r for r in records if r["kind"] == "peer" and r["name"] == peer
                  and "error" not in r):
            for face in ROBOT_FACES:
                f = _find(records, "face", face, p["n"])
                if f is not None:
                    ratio = f["agent_steps_per_s"] / p["agent_steps_per_s"]
                    target = TARGET_RATIO[peer] if p["n"] == RATIO_N else None
                    out.append({"face": face, "peer": peer, "n": p["n"], "ratio": ratio,
                                "target": target,
                                "met": None if target is None else ratio >= target})
    return out


def render_tables(report: dict[str, Any]) -> str:
    """The markdown tables of a report: faces, peers, ratios."""
    records, s = report["results"], report["settings"]
    pk = "peer_max_window_s"
    lines = [
        f"{s['steps']} steps per window{_cut(s['max_window_s'])}"
        f"{f' (peers: {_cut(s[pk])[2:]})' if s['peers'] and s[pk] > 0 else ''}, "
        f"{s['repeats']} windows after "
        f"{s['warmup']} warm-up steps; medians. Machine: "
        f"{report['machine']['cpu']}, {report['machine']['usable_cores']} cores, "
        f"load average at start {_fmt_load(report['machine']['load_average_start'])}.",
        "",
        "| face | N | scenario | robot-steps/s (median) | step ms [windows' min, max] "
        "| reset s | peak RSS MB | target |",
        "|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in (r for r in records if r["kind"] == "face"):
        if "error" in r:
            lines.append(f"| {r['name']} | {r['n']:,} | | error: {r['error']} | | | | |")
            continue
        scen = f"{r['scenario']}, {r['n_groups']} groups"
        if r["name"] == "vec_robots" and r.get("worlds", 1) > 1:
            scen += f", {r['worlds']} worlds"
        lines.append(f"| {r['name']} | {r['n']:,} | {scen} | {_fmt_rate(r['robot_steps_per_s'])} "
                     f"| {_fmt_windows(r)} | {_fmt_s(r['reset_s'])} "
                     f"| {r['peak_rss_mb']:.0f} | {face_targets(r, records)} |")
    peers = [r for r in records if r["kind"] == "peer"]
    if peers or report.get("peers_skipped"):
        lines += ["", "| peer | N | worlds | agent-steps/s (median) "
                      "| step ms [windows' min, max] | reset s | peak RSS MB |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for r in peers:
            if "error" in r:
                lines.append(f"| {r['name']} | {r['n']:,} | | error: {r['error']} | | | |")
                continue
            lines.append(f"| {r['name']} | {r['n']:,} | {r['envs']} "
                         f"| {_fmt_rate(r['agent_steps_per_s'])} | {_fmt_windows(r)} "
                         f"| {_fmt_s(r['reset_s'])} | {r['peak_rss_mb']:.0f} |")
        for name, why in report.get("peers_skipped", {}).items():
            lines.append(f"| {name} | | | skipped: {why} | | | |")
    rat = report.get("ratios", [])
    if rat:
        lines += ["", "| face | N | over | ratio (agent-steps/s) | target |",
                  "|---|---:|---|---:|---|"]
        for r in sorted(rat, key=lambda r: (r["n"] != RATIO_N, r["n"], r["peer"])):
            target = ("" if r["target"] is None
                      else f">= {r['target']:g}x: {_met(r['met'])}")
            lines.append(f"| {r['face']} | {r['n']:,} | {r['peer']} | {r['ratio']:,.1f}x "
                         f"| {target} |")
    return "\n".join(lines)


def _cut(seconds: float) -> str:
    return f", cut to >= {MIN_WINDOW_STEPS} steps past {seconds:g} s" if seconds > 0 else ""


def _fmt_load(load: Sequence[float] | None) -> str:
    return "n/a" if not load else " ".join(f"{x:.2f}" for x in load)


# ---------------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.child is not None:
        return _child_main(args.child)
    settings = resolve_settings(args)
    report: dict[str, Any] = {"machine": machine_info(), "settings": settings,
                              "results": [], "peers_skipped": {}, "ratios": []}
    jobs = [("face", face, n) for n in settings["sizes"] for face in settings["faces"]]
    if settings["peers"]:
        status = peer_status()
        report["peers_skipped"] = {p: why for p, why in status.items() if why}
        peer_sizes = [n for n in settings["sizes"] if n <= settings["peer_max_n"]]
        jobs += [("peer", p, n) for n in peer_sizes for p in PEERS if status[p] is None]
    start = time.perf_counter()
    for k, (kind, name, n) in enumerate(jobs, 1):
        t = time.perf_counter()
        rec = run_child(kind, name, n, settings)
        report["results"].append(rec)
        shown = rec.get("error") or (f"{rec['agent_steps_per_s']:,.0f} agent-steps/s, "
                                     f"{rec['step_ms']:.3g} ms/step, "
                                     f"{rec['peak_rss_mb']:.0f} MB")
        print(f"[{k}/{len(jobs)}] {name} N={n}: {shown} ({time.perf_counter() - t:.1f} s)",
              file=sys.stderr, flush=True)
    report["ratios"] = ratios(report["results"])
    report["machine"]["load_average_end"] = (list(os.getloadavg())
                                             if hasattr(os, "getloadavg") else None)
    report["wall_s"] = time.perf_counter() - start
    print(render_tables(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
            fh.write("\n")
    failed = [r for r in report["results"] if "error" in r]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
