#!/usr/bin/env python
"""Throughput benchmark of swarm_envs' faces, with mpe2 and VMAS as peers.

The sizes axis. Faces (``--faces``), each measured at every size N (``--sizes``):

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

The worlds axis (``--worlds 1,8,64,256``): B worlds of ``headon`` with
``--worlds-robots`` (20) robots each, through the batched faces (``--worlds-faces``):

- ``batched_robots`` / ``batched_groups``: ``swarm_envs.batched.BatchedSwarmEnv`` with the
  robots (or the groups) as agents, ``auto_reset=True``, stepped with random (B, A, d)
  float32 actions (observations (B, A, D), rewards, per-world dones and infos each step);
- ``vec_robots`` / ``vec_groups``: ``SwarmVecEnv`` (the SB3 VecEnv over one batched
  simulation), random (B A, d) actions, its infos and auto-reset as SB3 sees them;
- ``vec2_robots`` / ``vec2_groups``: the same with ``n_processes=2``, the worlds split
  over two worker processes that step at once (one at B = 1); its CPU time per step
  is the parent's and the workers' together (the wall time gains only where cores are
  idle);

and, with ``--peers``, VMAS ``navigation`` with B worlds of as many agents (CPU, one torch
thread). Episodes last ``--worlds-max-cycles`` (100) steps and every face resets its
worlds as they end, inside the timing (VMAS by ``reset()``, or ``reset_at`` per world, as
its users do), so that a window of 100 steps holds one episode end of every world; these
windows are never cut. Figures are agent-steps/s (robots or groups of all worlds times
steps/s), robot-steps/s and world-steps/s, from the wall time; the child's CPU time per
step (``cpu_step_ms``, every case) is beside it, less inflated by a busy machine; records
of kind ``"worlds"`` in the JSON. The
B values run one after another, all faces of one B side by side. Alone, ``--worlds``
runs only this axis (add ``--sizes`` or ``--faces`` for the sizes axis too).

Scenarios: ``headon`` (2 groups) for N <= 100, ``scale`` with ``--groups-large`` (8)
groups above, the same 8 at N = 1,000 and 10,000 so that the step-time growth between
them is that of N alone (``--groups-large 16`` halves the groups at 10,000); contact
``"slide"``, holonomic robots, the scripted levels' default gains.

Examples::

    python benchmarks/speed.py                          # the full table (a few minutes)
    python benchmarks/speed.py --peers --json speed.json
    python benchmarks/speed.py --quick                  # N = 12, 100, 1000; ~15 s
    python benchmarks/speed.py --worlds 1,8,64,256 --peers --json worlds.json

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

#: The worlds axis (``--worlds``): B worlds of ``headon`` with ``--worlds-robots`` robots
#: through the batched faces, and VMAS ``navigation`` with as many worlds (``--peers``).
WORLDS_FACES: tuple[str, ...] = ("batched_robots", "batched_groups", "vec_robots",
                                 "vec_groups", "vec2_robots", "vec2_groups")
VMAS_WORLDS = "vmas_navigation"
WORLDS_TITLES = {
    "batched_robots": "BatchedSwarmEnv, robots as agents (obs (B, n, 91), auto-reset)",
    "batched_groups": "BatchedSwarmEnv, groups as agents (obs (B, 2, 38), auto-reset)",
    "vec_robots": "SwarmVecEnv, robots as slots (SB3 VecEnv, auto-reset)",
    "vec_groups": "SwarmVecEnv, groups as slots (SB3 VecEnv, auto-reset)",
    "vec2_robots": "SwarmVecEnv, robots as slots, worlds split over 2 worker processes",
    "vec2_groups": "SwarmVecEnv, groups as slots, worlds split over 2 worker processes",
    VMAS_WORLDS: "VMAS navigation (CPU, one torch thread, reset as worlds end)",
}
DEFAULT_WORLDS: tuple[int, ...] = (1, 8, 64, 256)
WORLDS_ROBOTS = 20
#: Episodes short enough to end inside every window: the resets are timed.
WORLDS_MAX_CYCLES = 100

#: The issue's worlds targets (printed beside the figures, never asserted).
TARGET_WORLDS_B = 64
TARGET_WORLDS_RATE = {"robots": 400_000, "groups": 40_000}   # agent-steps/s at 64 worlds
TARGET_WORLDS_SCALING = 8.0      # 64 worlds' slot-steps/s over one world's
TARGET_LARGE_B = 256
TARGET_PER_ROBOT_GROWTH = 1.3    # a robot-step at 256 worlds over one at 64
TARGET_VMAS_RATIO = 10.0         # agent-steps/s over VMAS's at the same worlds

SETTINGS_FULL = {"steps": 200, "repeats": 5, "warmup": 20, "reset_repeats": 3,
                 "max_window_s": 0.0, "peer_max_window_s": 2.0}
SETTINGS_QUICK = {"steps": 20, "repeats": 3, "warmup": 3, "reset_repeats": 2,
                  "max_window_s": 0.0, "peer_max_window_s": 0.3}
#: The worlds axis' windows: one episode of WORLDS_MAX_CYCLES steps each.
WORLDS_SETTINGS_FULL = {"steps": 100, "repeats": 3, "warmup": 10,
                        "max_cycles": WORLDS_MAX_CYCLES}
WORLDS_SETTINGS_QUICK = {"steps": 20, "repeats": 2, "warmup": 2, "max_cycles": 20}


# =============================================================================== child
def _scenario(n: int, groups_large: int) -> tuple[str, dict[str, Any]]:
    """The scenario name and keyword arguments used at size ``n``."""
    kwargs: dict[str, Any] = {"n_robots": n, "contact": "slide", "robot_model": "holonomic",
                              "max_cycles": MAX_CYCLES}
    if n <= HEADON_MAX_N:
        return "headon", {**kwargs, "n_groups": 2}
    return "scale", {**kwargs, "n_groups": groups_large}


def _no_counts() -> dict[str, int]:
    return {}


class _Case:
    """What the harness times: ``reset(seed)``, and ``step()`` returning True when the
    episode ended (the harness then resets, out of the window). A face that resets its
    worlds itself returns False and counts the ends in ``counts()`` (episode ends inside
    the timing, reported as they are)."""

    def __init__(self, reset: Callable[[int], None], step: Callable[[], bool],
                 agents_per_step: int, info: dict[str, Any] | None = None,
                 counts: Callable[[], dict[str, int]] = _no_counts,
                 cpu: Callable[[], float] = time.process_time) -> None:
        self.reset, self.step, self.agents_per_step = reset, step, agents_per_step
        self.info = {} if info is None else info
        self.counts = counts
        #: CPU seconds so far of this process and of any worker processes it steps
        self.cpu = cpu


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


def _env_reset(env: Any) -> Callable[[int], None]:
    def reset(seed: int) -> None:
        env.reset(seed=seed)
    return reset


def _face_sim_groups(name: str, kwargs: dict[str, Any], rng: Any, spec: dict[str, Any]
                     ) -> _Case:
    from swarm_envs.sim import SwarmSim

    sim = SwarmSim(name, robot_controller="hierarchical", group_controller="avoidance",
                   **kwargs)
    nxt = _uniform(rng, (sim.n_groups, 2), sim.group_gains.max_accel)

    def step() -> bool:
        out = sim.step(group_actions=nxt())
        return out.terminated or out.truncated

    return _Case(sim.reset, step, sim.n_robots,
                 {"agents": "groups (throughput counts robot-steps)"})


def _face_array_robots(name: str, kwargs: dict[str, Any], rng: Any, spec: dict[str, Any]
                       ) -> _Case:
    from swarm_envs import parallel_env

    env = parallel_env(name, control="robots", **kwargs)
    sim = env.sim
    nxt = _uniform(rng, (sim.n_robots, 2), env.robot_action_scale)

    def reset(seed: int) -> None:
        sim.reset(seed)
        env.robot_observations()

    def step() -> bool:
        out = sim.step(robot_actions=nxt())
        env.robot_observations()
        return out.terminated or out.truncated

    return _Case(reset, step, sim.n_robots,
                 {"obs_dim": int(env.observation_space("robot_0").shape[0])})


def _face_dict_robots(name: str, kwargs: dict[str, Any], rng: Any, spec: dict[str, Any]
                      ) -> _Case:
    import numpy as np

    from swarm_envs import parallel_env

    env = parallel_env(name, control="robots", **kwargs)
    agents = list(env.possible_agents)
    nxt = _uniform(rng, (len(agents), 2), dtype=np.float32)

    def step() -> bool:
        env.step(dict(zip(agents, nxt(), strict=True)))
        return not env.agents

    return _Case(_env_reset(env), step, len(agents),
                 {"obs_dim": int(env.observation_space("robot_0").shape[0])})


def _face_aec_robots(name: str, kwargs: dict[str, Any], rng: Any, spec: dict[str, Any]
                     ) -> _Case:
    import numpy as np

    from swarm_envs import env as aec_env

    env = aec_env(name, control="robots", **kwargs)
    n = len(env.possible_agents)
    nxt = _uniform(rng, (n, 2), dtype=np.float32)

    def step() -> bool:
        # one cycle: every agent observes (last) and acts in turn
        batch = nxt()
        for k in range(n):
            _, _, termination, truncation, _ = env.last()
            env.step(None if termination or truncation else batch[k])
        return not env.agents

    return _Case(_env_reset(env), step, n,
                 {"obs_dim": int(env.observation_space("robot_0").shape[0])})


def _face_vec_robots(name: str, kwargs: dict[str, Any], rng: Any, spec: dict[str, Any]
                     ) -> _Case:
    worlds = spec["vec_worlds"]
    case = _vec_case(name, "robots", worlds, kwargs, rng, spec)
    case.info["worlds"] = worlds
    return case


def _vec_case(name: str, control: str, worlds: int, kwargs: dict[str, Any], rng: Any,
              spec: dict[str, Any]) -> _Case:
    """``SwarmVecEnv`` stepped with random (num_envs, d) actions; it resets the worlds
    that end itself, and the steps in which some did are counted."""
    import numpy as np

    _set_torch_threads(spec["torch_threads"])
    from swarm_envs.vector import SwarmVecEnv

    venv = SwarmVecEnv(name, control, n_worlds=worlds, seed=spec["seed"], **kwargs)
    nxt = _uniform(rng, (venv.num_envs, int(venv.action_space.shape[0])), dtype=np.float32)
    a = venv.agents_per_world
    ends = {"auto_reset_steps": 0, "worlds_reset": 0}

    def reset(seed: int) -> None:
        venv.seed(seed)
        venv.reset()

    def step() -> bool:
        _, _, dones, _ = venv.step(nxt())
        if dones.any():
            ends["auto_reset_steps"] += 1
            ends["worlds_reset"] += int(np.count_nonzero(dones)) // a
        return False

    def cpu() -> float:
        workers = venv.batch.worker_cpu_seconds() if venv.n_processes > 1 else []
        return time.process_time() + sum(workers)

    return _Case(reset, step, venv.num_envs,
                 {"obs_dim": int(venv.observation_space.shape[0])}, lambda: dict(ends), cpu)


FACE_BUILDERS: dict[str, Callable[..., _Case]] = {
    "sim_groups": _face_sim_groups, "array_robots": _face_array_robots,
    "dict_robots": _face_dict_robots, "aec_robots": _face_aec_robots,
    "vec_robots": _face_vec_robots,
}


def _case_face(face: str, n: int, spec: dict[str, Any]) -> _Case:
    """The case of ``face`` at ``n`` robots (``_scenario``), its actions drawn from a
    generator seeded ``spec["seed"]``."""
    import numpy as np

    if face not in FACE_BUILDERS:
        raise ValueError(f"unknown face {face!r}")
    name, kwargs = _scenario(n, spec["groups_large"])
    case = FACE_BUILDERS[face](name, kwargs, np.random.default_rng(spec["seed"]), spec)
    case.info = {"scenario": name, "n_groups": kwargs["n_groups"], "contact": "slide",
                 "robot_model": "holonomic", "max_cycles": MAX_CYCLES, **case.info}
    return case


def _set_torch_threads(threads: int) -> None:
    """Torch's intra-op threads; on a busy machine its spinning threads slow it down many
    times, so the benchmark defaults to one (``--torch-threads``)."""
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def _peer_mpe2(n: int, rng: Any, spec: dict[str, Any]) -> _Case:
    import mpe2
    import numpy as np

    # mpe2 1.2 renamed simple_spread_v3 to v4 (same task, optional k-nearest
    # observations, off by default); take the newest the installed release has.
    version = "simple_spread_v4" if hasattr(mpe2, "simple_spread_v4") else "simple_spread_v3"
    env = getattr(mpe2, version).parallel_env(N=n, max_cycles=MAX_CYCLES,
                                               continuous_actions=True)
    agents = list(env.possible_agents)
    dim = int(env.action_space(agents[0]).shape[0])
    nxt = _uniform(rng, (n, dim), low=0.0, dtype=np.float32)

    def step() -> bool:
        env.step(dict(zip(agents, nxt(), strict=True)))
        return not env.agents

    return _Case(_env_reset(env), step, n,
                 {"env": version, "envs": 1, "landmarks": n, "continuous_actions": True,
                  "obs_dim": int(env.observation_space(agents[0]).shape[0])})


def _vmas_case(n: int, envs: int, spec: dict[str, Any], max_steps: int | None = None
               ) -> _Case:
    """VMAS ``navigation``: ``envs`` batched worlds of ``n`` agents on the CPU, random
    actions in [-1, 1]. With ``max_steps`` its worlds end after that many steps and are
    reset here as a VMAS user does (``reset()`` when all ended, else ``reset_at`` each);
    without, nothing is reset (VMAS keeps stepping a finished world)."""
    import warnings

    warnings.filterwarnings("ignore")
    _set_torch_threads(spec["torch_threads"])
    import torch
    import vmas

    side = max(1.0, math.sqrt(n) / 2.0)   # half-side: 4 agents in 2 m x 2 m, as default
    env = vmas.make_env("navigation", num_envs=envs, device="cpu", continuous_actions=True,
                        seed=spec["seed"], max_steps=max_steps, n_agents=n,
                        world_spawning_x=side, world_spawning_y=side)
    gen = torch.Generator().manual_seed(spec["seed"])
    ends = {"auto_reset_steps": 0, "worlds_reset": 0}

    def nxt() -> list:
        return list((torch.rand(n, envs, 2, generator=gen) * 2.0 - 1.0).unbind(0))

    def reset(seed: int) -> None:
        env.reset(seed=seed)

    def step() -> bool:
        _, _, dones, _ = env.step(nxt())
        if bool(dones.any()):
            ends["auto_reset_steps"] += 1
            if max_steps is not None:
                done = dones.nonzero().flatten().tolist()
                ends["worlds_reset"] += len(done)
                if len(done) == envs:
                    env.reset()
                else:
                    for w in done:
                        env.reset_at(w)
        return False

    return _Case(reset, step, n * envs,
                 {"envs": envs, "spawn_half_side_m": side, "device": "cpu",
                  "max_steps": max_steps, "torch_threads": torch.get_num_threads()},
                 lambda: dict(ends))


def _peer_vmas(n: int, rng: Any, spec: dict[str, Any]) -> _Case:
    return _vmas_case(n, spec["vmas_envs"], spec)


PEER_BUILDERS: dict[str, Callable[..., _Case]] = {
    "mpe2_simple_spread": _peer_mpe2, "vmas_navigation": _peer_vmas}


def _case_peer(peer: str, n: int, spec: dict[str, Any]) -> _Case:
    import numpy as np

    if peer not in PEER_BUILDERS:
        raise ValueError(f"unknown peer {peer!r}")
    return PEER_BUILDERS[peer](n, np.random.default_rng(spec["seed"]), spec)


def _case_worlds(name: str, n: int, spec: dict[str, Any]) -> _Case:
    """A case of the worlds axis: ``spec["worlds"]`` worlds of ``headon`` with ``n``
    robots through a batched face (``batched_*``: ``BatchedSwarmEnv``, ``vec_*``:
    ``SwarmVecEnv``), or VMAS ``navigation`` with as many worlds of ``n`` agents;
    episodes of ``spec["worlds_max_cycles"]`` steps, reset by the face as they end."""
    import numpy as np

    worlds, cycles = spec["worlds"], spec["worlds_max_cycles"]
    if name == VMAS_WORLDS:
        case = _vmas_case(n, worlds, spec, max_steps=cycles)
    elif name in WORLDS_FACES:
        face, control = name.split("_")
        kwargs = {"n_robots": n, "n_groups": 2, "contact": "slide",
                  "robot_model": "holonomic", "max_cycles": cycles}
        rng = np.random.default_rng(spec["seed"])
        if face == "vec2":
            # one world cannot be split: one worker then
            kwargs["n_processes"] = min(2, worlds)
        build = _batched_case if face == "batched" else _vec_case
        case = build("headon", control, worlds, kwargs, rng, spec)
        case.info.update(scenario="headon", n_groups=2, control=control,
                         robots_per_step=worlds * n)
    else:
        raise ValueError(f"unknown worlds face {name!r}")
    case.info.update(worlds=worlds, agents_per_world=case.agents_per_step // worlds,
                     max_cycles=cycles)
    return case


def _batched_case(name: str, control: str, worlds: int, kwargs: dict[str, Any], rng: Any,
                  spec: dict[str, Any]) -> _Case:
    """``BatchedSwarmEnv`` with auto-reset, stepped with random (B, A, d) actions."""
    import numpy as np

    from swarm_envs.batched import BatchedSwarmEnv

    env = BatchedSwarmEnv(name, control, n_worlds=worlds, auto_reset=True, **kwargs)
    a, d = env.agents_per_world[control], env.action_dims[control]
    nxt = _uniform(rng, (worlds, a, d), dtype=np.float32)
    ends = {"auto_reset_steps": 0, "worlds_reset": 0}

    def step() -> bool:
        info = env.step(nxt())[4]
        if info["ended"].any():
            ends["auto_reset_steps"] += 1
            ends["worlds_reset"] += int(np.count_nonzero(info["ended"]))
        return False

    return _Case(_env_reset(env), step, worlds * a,
                 {"obs_dim": int(env.observation_spaces[control].shape[0])},
                 lambda: dict(ends))


CASES: dict[str, Callable[[str, int, dict[str, Any]], _Case]] = {
    "face": _case_face, "peer": _case_peer, "worlds": _case_worlds}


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


def _timing(spec: dict[str, Any]) -> tuple[int, int, int, float]:
    """(steps per window, windows, warm-up steps, window budget in s) of a case."""
    kind = spec["kind"]
    if kind == "worlds":   # whole windows always, so that each holds its episode ends
        return spec["worlds_steps"], spec["worlds_repeats"], spec["worlds_warmup"], 0.0
    budget = spec["max_window_s" if kind == "face" else "peer_max_window_s"]
    return spec["steps"], spec["repeats"], spec["warmup"], budget


def _run_case(spec: dict[str, Any]) -> dict[str, Any]:
    """Build, reset, warm up and time one configuration; the child's whole job."""
    kind, what, n = spec["kind"], spec["name"], spec["n"]
    perf = time.perf_counter
    t0 = perf()
    case = CASES[kind](what, n, spec)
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

    window, repeats, warmup, max_window = _timing(spec)
    warm_steps, warm_s = run(max(warmup, 1), max_window)
    if max_window > 0:
        estimate = warm_s / warm_steps
        fit = int(max_window / max(estimate, 1e-9))
        window = max(min(MIN_WINDOW_STEPS, window), min(window, fit))
    before = case.counts()
    windows, cpu_windows = [], []
    for _ in range(repeats):
        cpu = case.cpu()
        steps, elapsed = run(window)
        windows.append(elapsed / steps)
        cpu_windows.append((case.cpu() - cpu) / steps)
    counts = {k: v - before.get(k, 0) for k, v in case.counts().items()}
    step_s = statistics.median(windows)
    peak_mb, hwm_mb = _rss_mb()
    robots = case.info.pop("robots_per_step", case.agents_per_step if kind == "face" else None)
    out = {
        "kind": kind, "name": what, "n": n,
        "agents_per_step": case.agents_per_step,
        "agent_steps_per_s": case.agents_per_step / step_s,
        "robot_steps_per_s": None if robots is None else robots / step_s,
        "step_ms": step_s * 1e3,
        "step_ms_windows": [w * 1e3 for w in windows],
        # this process's CPU time per step (a busy machine inflates the wall time, far
        # less this); any reset excluded from the wall time is in it
        "cpu_step_ms": statistics.median(cpu_windows) * 1e3,
        "cpu_step_ms_windows": [w * 1e3 for w in cpu_windows],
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
        "auto_reset_steps": counts.get("auto_reset_steps", 0),
        **case.info,
    }
    if kind == "worlds":
        out["world_steps_per_s"] = spec["worlds"] / step_s
        out["worlds_reset"] = counts.get("worlds_reset", 0)
    return out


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


def _int_list(text: str, minimum: int = 2, what: str = "sizes") -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}"
                                         ) from exc
    if not values or min(values) < minimum:
        raise argparse.ArgumentTypeError(f"{what} must be integers >= {minimum}, got {text!r}")
    return values


def _worlds_list(text: str) -> list[int]:
    return _int_list(text, 1, "worlds")


def _names(text: str, valid: Sequence[str], what: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in values if v not in valid]
    if unknown or not values:
        raise argparse.ArgumentTypeError(f"unknown {what}(s) {unknown or text!r}; valid: "
                                         f"{', '.join(valid)}")
    return values


def _face_list(text: str) -> list[str]:
    return _names(text, FACES + EXTRA_FACES, "face")


def _worlds_face_list(text: str) -> list[str]:
    return _names(text, WORLDS_FACES, "worlds face")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="benchmarks/speed.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Every (face, N) runs in a fresh subprocess; figures are medians over the "
               "timing windows. Targets are printed, never enforced.")
    p.add_argument("--sizes", type=_int_list, default=None,
                   help="robot counts N, comma-separated (default 12,48,100,1000,10000; "
                        "--quick: 12,100,1000)")
    p.add_argument("--faces", type=_face_list, default=None,
                   help=f"faces to time (default {','.join(FACES)}; also "
                   f"{','.join(EXTRA_FACES)})")
    p.add_argument("--worlds", type=_worlds_list, default=None,
                   help="the worlds axis: numbers of worlds B, comma-separated (e.g. "
                        "1,8,64,256); alone it runs only this axis (add --sizes or "
                        "--faces for the sizes axis too)")
    p.add_argument("--worlds-faces", type=_worlds_face_list, default=list(WORLDS_FACES),
                   help=f"faces of the worlds axis (default {','.join(WORLDS_FACES)})")
    p.add_argument("--worlds-robots", type=int, default=WORLDS_ROBOTS,
                   help=f"robots per world on the worlds axis ({WORLDS_ROBOTS})")
    p.add_argument("--worlds-max-cycles", type=int, default=None,
                   help=f"episode length on the worlds axis, so that episodes end and "
                        f"are reset inside the timing ({WORLDS_MAX_CYCLES}; --quick 20)")
    p.add_argument("--peers", action="store_true",
                   help="also time mpe2 simple_spread and VMAS navigation when installed "
                        "(on the worlds axis: VMAS navigation at every B)")
    p.add_argument("--quick", action="store_true",
                   help="N = 12, 100, 1000 and few steps (about 15 s without --peers)")
    p.add_argument("--steps", type=int, default=None,
                   help="steps per timing window (200; worlds axis 100)")
    p.add_argument("--repeats", type=int, default=None, help="timing windows (5; worlds axis 3)")
    p.add_argument("--warmup", type=int, default=None, help="warm-up steps (20; worlds axis 10)")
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
    sizes_axis = args.worlds is None or args.sizes is not None or args.faces is not None
    sizes = args.sizes if args.sizes is not None else list(
        QUICK_SIZES if args.quick else DEFAULT_SIZES)
    out.update(sizes=sizes if sizes_axis else [],
               faces=list(args.faces or FACES) if sizes_axis else [],
               peers=bool(args.peers),
               quick=bool(args.quick), groups_large=args.groups_large,
               vec_worlds=args.vec_worlds, vmas_envs=args.vmas_envs,
               peer_max_n=args.peer_max_n, torch_threads=args.torch_threads, seed=args.seed,
               max_cycles=MAX_CYCLES, child_timeout_s=args.child_timeout)
    out.update(_worlds_settings(args))
    return out


def _worlds_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The worlds axis' settings (``worlds`` empty when it does not run): explicit
    ``--steps``, ``--repeats``, ``--warmup`` and ``--worlds-max-cycles`` over its own
    defaults."""
    base = WORLDS_SETTINGS_QUICK if args.quick else WORLDS_SETTINGS_FULL
    given = {"steps": args.steps, "repeats": args.repeats, "warmup": args.warmup,
             "max_cycles": args.worlds_max_cycles}
    out = {f"worlds_{k}": v if given[k] is None else given[k] for k, v in base.items()}
    if args.worlds_robots < 2:
        raise SystemExit(f"speed.py: --worlds-robots must be >= 2, got {args.worlds_robots}")
    if out["worlds_max_cycles"] < 1:
        raise SystemExit("speed.py: --worlds-max-cycles must be >= 1, got "
                         f"{out['worlds_max_cycles']}")
    out.update(worlds=list(args.worlds or []), worlds_faces=list(args.worlds_faces),
               worlds_robots=args.worlds_robots)
    return out


def run_child(kind: str, name: str, n: int, settings: dict[str, Any],
              worlds: int | None = None) -> dict[str, Any]:
    """One configuration in a fresh interpreter; its result, or an ``error`` record.
    ``worlds``: B of a case of the worlds axis (``kind="worlds"``)."""
    base: dict[str, Any] = {"kind": kind, "name": name, "n": n}
    if worlds is not None:
        base["worlds"] = worlds
    spec = {**settings, **base}
    cmd = [sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec)]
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
    """The markdown tables of a report: the sizes axis (faces, peers, ratios) and the
    worlds axis (faces and VMAS by B, targets), each when it ran."""
    records = report["results"]
    parts = []
    if report["settings"].get("faces") or any(r["kind"] in ("face", "peer") for r in records):
        parts.append(_render_sizes(report))
    if any(r["kind"] == "worlds" for r in records):
        parts.append(render_worlds_tables(report))
    return "\n\n".join(parts)


def _render_sizes(report: dict[str, Any]) -> str:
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


# ------------------------------------------------------------- the worlds axis
def _worlds_find(records: Sequence[dict], name: str, worlds: int) -> dict | None:
    for r in records:
        if (r["kind"] == "worlds" and r["name"] == name and r.get("worlds") == worlds
                and "error" not in r):
            return r
    return None


def _control(name: str) -> str:
    return name.split("_")[1]


def worlds_ratios(records: Sequence[dict]) -> list[dict[str, Any]]:
    """Each face of the worlds axis over VMAS at the same B: in agent-steps/s (the
    target's measure; for the groups faces an agent is a group, 2 per world against
    VMAS's n agents) and in world-steps/s (worlds x steps/s, a world of n robots against
    one of n VMAS agents)."""
    out = []
    for v in (r for r in records if r["kind"] == "worlds" and r["name"] == VMAS_WORLDS
              and "error" not in r):
        for face in WORLDS_FACES:
            f = _worlds_find(records, face, v["worlds"])
            if f is None:
                continue
            ratio = f["agent_steps_per_s"] / v["agent_steps_per_s"]
            robots = _control(face) == "robots"
            out.append({"face": face, "worlds": v["worlds"], "ratio": ratio,
                        "world_steps_ratio": f["world_steps_per_s"] / v["world_steps_per_s"],
                        "target": TARGET_VMAS_RATIO if robots else None,
                        "met": ratio >= TARGET_VMAS_RATIO if robots else None})
    return out


def _target(what: str, face: str, worlds: int, value: float, goal: float,
            at_least: bool = True) -> dict[str, Any]:
    met = value >= goal if at_least else value <= goal
    return {"target": what, "face": face, "worlds": worlds, "value": value, "goal": goal,
            "at_least": at_least, "met": met}


def worlds_targets(records: Sequence[dict]) -> list[dict[str, Any]]:
    """The issue's worlds targets, face by face, where the runs they need exist: the
    rate at 64 worlds, 64 worlds over one, a robot-step at 256 over one at 64 (step time
    per robot), and robots faces over VMAS at the same B."""
    b, big = TARGET_WORLDS_B, TARGET_LARGE_B
    out = []
    for face in WORLDS_FACES:
        control = _control(face)
        mid, one, large = (_worlds_find(records, face, w) for w in (b, 1, big))
        if mid is not None:
            out.append(_target(f"{control[:-1]}-steps/s at {b} worlds", face, b,
                               mid["agent_steps_per_s"], TARGET_WORLDS_RATE[control]))
        if mid is not None and one is not None:
            out.append(_target(f"{b} worlds' slot-steps/s over one world's", face, b,
                               mid["agent_steps_per_s"] / one["agent_steps_per_s"],
                               TARGET_WORLDS_SCALING))
        if mid is not None and large is not None:
            growth = (large["step_ms"] / big) / (mid["step_ms"] / b)
            out.append(_target(f"cost per robot at {big} worlds over {b}", face, big,
                               growth, TARGET_PER_ROBOT_GROWTH, at_least=False))
    for r in worlds_ratios(records):
        if r["target"] is not None:
            out.append(_target("agent-steps/s over VMAS navigation's", r["face"],
                               r["worlds"], r["ratio"], r["target"]))
    return out


def _fmt_cpu(r: dict) -> str:
    return "—" if r.get("cpu_step_ms") is None else _fmt_ms(r["cpu_step_ms"])


def _fmt_x(x: float) -> str:
    return f"{x:,.1f}x" if x >= 10 else f"{x:.2f}x"


def render_worlds_tables(report: dict[str, Any]) -> str:
    """The worlds axis as markdown: every face and VMAS by B, then the targets."""
    records, s = report["results"], report["settings"]
    rows = [r for r in records if r["kind"] == "worlds"]
    ratio = {(r["face"], r["worlds"]): r for r in report.get("worlds_ratios", [])}
    lines = [
        f"Worlds axis: headon, {s.get('worlds_robots', '?')} robots per world, episodes of "
        f"{s.get('worlds_max_cycles', '?')} steps reset as they end (inside the timing); "
        f"{s.get('worlds_steps', '?')} steps per window, {s.get('worlds_repeats', '?')} "
        f"windows after {s.get('worlds_warmup', '?')} warm-up steps; medians.",
        "",
        "| face | worlds | agents/world | agent-steps/s | robot-steps/s | step ms "
        "[windows' min, max] | CPU ms | us per robot-step | worlds reset (steps) "
        "| over VMAS |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['name']} | {r.get('worlds', '')} | | error: {r['error']} "
                         "| | | | | | |")
            continue
        per_robot = r["step_ms"] * 1e3 / (r["worlds"] * r["n"])
        vs = ratio.get((r["name"], r["worlds"]))
        over = "" if vs is None else (f"{_fmt_x(vs['ratio'])} agent-steps, "
                                      f"{_fmt_x(vs['world_steps_ratio'])} world-steps")
        lines.append(
            f"| {r['name']} | {r['worlds']:,} | {r['agents_per_world']} "
            f"| {_fmt_rate(r['agent_steps_per_s'])} | {_fmt_rate(r['robot_steps_per_s'])} "
            f"| {_fmt_windows(r)} | {_fmt_cpu(r)} | {_fmt_ms(per_robot)} "
            f"| {r.get('worlds_reset', 0):,} ({r['auto_reset_steps']}) | {over} |")
    targets = report.get("worlds_targets", [])
    if targets:
        lines += ["", "| target | face | worlds | measured | goal | |",
                  "|---|---|---:|---:|---:|---|"]
        for t in targets:
            rate = "steps/s at" in t["target"]
            fmt = _fmt_rate if rate else _fmt_x
            goal = f"{'>=' if t['at_least'] else '<='} {fmt(t['goal'])}"
            value = fmt(t["value"])
            lines.append(f"| {t['target']} | {t['face']} | {t['worlds']:,} | {value} "
                         f"| {goal} | {_met(t['met'])} |")
    return "\n".join(lines)


def _cut(seconds: float) -> str:
    return f", cut to >= {MIN_WINDOW_STEPS} steps past {seconds:g} s" if seconds > 0 else ""


def _fmt_load(load: Sequence[float] | None) -> str:
    return "n/a" if not load else " ".join(f"{x:.2f}" for x in load)


# ---------------------------------------------------------------------------- main
def plan_jobs(settings: dict[str, Any], report: dict[str, Any]
              ) -> list[tuple[str, str, int, int | None]]:
    """The (kind, name, N, worlds) of every child to run, in order: the sizes axis, its
    peers, then the worlds axis B by B (each B's faces and VMAS side by side). Skipped
    peers go to ``report["peers_skipped"]``."""
    jobs: list[tuple[str, str, int, int | None]] = [
        ("face", face, n, None) for n in settings["sizes"] for face in settings["faces"]]
    status = peer_status() if settings["peers"] else {}
    if settings["peers"]:
        report["peers_skipped"] = {p: why for p, why in status.items() if why}
        peer_sizes = [n for n in settings["sizes"] if n <= settings["peer_max_n"]]
        jobs += [("peer", p, n, None) for n in peer_sizes for p in PEERS
                 if status[p] is None]
    names = list(settings["worlds_faces"])
    if settings["peers"] and status[VMAS_WORLDS] is None:
        names.append(VMAS_WORLDS)
    jobs += [("worlds", name, settings["worlds_robots"], b)
             for b in settings["worlds"] for name in names]
    return jobs


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.child is not None:
        return _child_main(args.child)
    settings = resolve_settings(args)
    report: dict[str, Any] = {"machine": machine_info(), "settings": settings,
                              "results": [], "peers_skipped": {}, "ratios": []}
    jobs = plan_jobs(settings, report)
    start = time.perf_counter()
    for k, (kind, name, n, worlds) in enumerate(jobs, 1):
        t = time.perf_counter()
        rec = run_child(kind, name, n, settings, worlds)
        report["results"].append(rec)
        shown = rec.get("error") or (f"{rec['agent_steps_per_s']:,.0f} agent-steps/s, "
                                     f"{rec['step_ms']:.3g} ms/step, "
                                     f"{rec['peak_rss_mb']:.0f} MB")
        where = f"N={n}" if worlds is None else f"B={worlds} x N={n}"
        print(f"[{k}/{len(jobs)}] {name} {where}: {shown} ({time.perf_counter() - t:.1f} s)",
              file=sys.stderr, flush=True)
    report["ratios"] = ratios(report["results"])
    report["worlds_ratios"] = worlds_ratios(report["results"])
    report["worlds_targets"] = worlds_targets(report["results"])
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
