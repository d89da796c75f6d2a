"""The worlds of a batch split over worker processes, stepped in parallel.

``ProcessBatch(scenario, control, n_worlds, n_processes)`` holds ``n_worlds`` worlds in
``n_processes`` worker processes, each an auto-resetting ``BatchedSwarmEnv`` of a
contiguous slice of the worlds (``np.array_split`` of ``range(n_worlds)``). A step sends
every worker its slice of the actions and lets them all step at once: one batched world
step costs about 4 to 8 us per robot in numpy and pymunk (the fixed cost of a step is
already paid once for all worlds), so once the worlds are batched, the remaining way to
go faster is more cores. It is the engine of ``SwarmVecEnv(..., n_processes=P)`` and
shows that face what it needs of a ``BatchedSwarmEnv``: the agent spaces, ``reset``,
``step``, ``episode_seeds``, ``render`` of one world, attribute access.

Arrays (actions, observations, rewards, episode flags) pass through one block of shared
memory; each step's message to a worker is a few bytes, and its answer holds only what
the worlds that ended need (their last observations, summaries and seeds).

Equivalence: the worlds of a worker are one batched simulation, so world ``w`` follows
the trajectory it has in a ``BatchedSwarmEnv`` of its worker's slice seeded alike, bit
for bit (``tests/test_vector.py``); against one process holding every world it is the
same up to pymunk's contact solver order (``swarm_envs.world``), as for any batch.

Workers ignore SIGINT (the parent shuts them down), die with the parent (daemons), and a
worker that fails or exits makes the next call raise a ``RuntimeError`` that names it.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
import time
import traceback
import weakref
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from swarm_envs.batched import BatchedSwarmEnv
from swarm_envs.validation import integer

__all__ = ["ProcessBatch"]

#: What a worker answers for an attribute its env does not have.
_MISSING = "<swarm_envs.process_batch: no such attribute>"
#: Seconds a worker gets to build its worlds or to finish a call before it is declared
#: dead (a step of thousands of robots takes milliseconds; building them, seconds).
_TIMEOUT = 600.0


def _layout(n_worlds: int, agents: int, obs_dim: int, act_dim: int
            ) -> tuple[dict[str, tuple[int, tuple[int, ...], str]], int]:
    """Byte offset, shape and dtype of each shared array, and the block's size."""
    shapes = {"actions": ((n_worlds * agents, act_dim), "float64"),
              "obs": ((n_worlds, agents, obs_dim), "float32"),
              "rewards": ((n_worlds, agents), "float32"),
              "terminated": ((n_worlds,), "bool"),
              "truncated": ((n_worlds,), "bool")}
    out, offset = {}, 0
    for name, (shape, dtype) in shapes.items():
        out[name] = (offset, shape, dtype)
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        offset += -(-size // 64) * 64  # cache-line aligned
    return out, offset


def _views(buf: memoryview, layout: dict, lo: int = 0, hi: int | None = None,
           agents: int = 1) -> dict[str, np.ndarray]:
    """The shared arrays over ``buf``; with ``lo:hi``, the rows of those worlds."""
    out = {}
    for name, (offset, shape, dtype) in layout.items():
        arr = np.ndarray(shape, dtype=dtype, buffer=buf, offset=offset)
        if hi is not None:
            arr = arr[lo * agents:hi * agents] if name == "actions" else arr[lo:hi]
        out[name] = arr
    return out


def _worker(conn: Any, shm_name: str, layout: dict, lo: int, hi: int,
            kwargs: dict[str, Any]) -> None:
    """Serve one slice of the worlds until told to close (or the parent goes away)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    shm = None
    try:
        shm = shared_memory.SharedMemory(name=shm_name)
        env = BatchedSwarmEnv(n_worlds=hi - lo, auto_reset=True, **kwargs)
        kind = env.kinds[0]
        views = _views(shm.buf, layout, lo, hi, env.agents_per_world[kind])
        conn.send(("ok", None))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises
        conn.send(("error", traceback.format_exc()))
        return
    try:
        while True:
            try:
                command, arg = conn.recv()
            except EOFError:
                return
            try:
                if command == "close":
                    env.close()
                    conn.send(("ok", None))
                    return
                conn.send(("ok", _serve(env, kind, views, command, arg)))
            except BaseException:  # noqa: BLE001
                conn.send(("error", traceback.format_exc()))
    finally:
        del views
        if shm is not None:
            shm.close()


def _serve(env: BatchedSwarmEnv, kind: str, views: dict[str, np.ndarray], command: str,
           arg: Any) -> Any:
    if command == "step":
        obs, rewards, terminated, truncated, info = env.step(
            {kind: views["actions"]}, check=False)
        views["obs"][...] = obs
        views["rewards"][...] = rewards
        views["terminated"][...] = terminated
        views["truncated"][...] = truncated
        ended = np.flatnonzero(info["ended"])
        if not ended.size:
            return None
        return (ended, info["final_observation"][ended],
                [info["episode_metrics"][w] for w in ended.tolist()],
                info["episode_seed"][ended], env.episode_seeds.copy())
    if command == "reset":
        obs, info = env.reset(seed=arg)
        views["obs"][...] = obs
        return info["episode_seed"]
    if command == "cpu":
        return time.process_time()
    if command == "getattr":
        return getattr(env, arg, _MISSING)
    if command == "setattr":
        setattr(env, *arg)
        return None
    if command == "call":
        name, args, kwargs = arg
        return getattr(env, name)(*args, **kwargs)
    raise ValueError(f"unknown command {command!r}")


def _shutdown(procs: list, conns: list, shm: shared_memory.SharedMemory) -> None:
    for conn in conns:
        try:
            conn.send(("close", None))
        except (OSError, ValueError):
            pass
    for proc, conn in zip(procs, conns, strict=True):
        try:
            if conn.poll(5.0):
                conn.recv()
        except (OSError, EOFError, ValueError):
            pass
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=5.0)
        conn.close()
    try:
        shm.close()
    except BufferError:  # views still held at collection: freed with the process
        pass
    try:
        shm.unlink()
    except FileNotFoundError:
        pass


class ProcessBatch:
    """``n_worlds`` auto-resetting worlds of one agent kind in ``n_processes`` worker
    processes; see the module docstring.

    Parameters
    ----------
    scenario, control : as ``BatchedSwarmEnv`` (``control`` ``"robots"`` or
        ``"groups"``).
    n_worlds : worlds in all (>= ``n_processes``).
    n_processes : worker processes (>= 1), each holding a contiguous slice of worlds.
    start_method : ``multiprocessing`` start method. Default ``"fork"`` on Linux: a
        worker starts at once, with the parent's modules (the workers run only numpy,
        scipy and pymunk, never the parent's torch threads); ``"spawn"`` elsewhere, or
        when asked for (a spawned or forkserver worker imports the main module again,
        torch included in a training script: seconds per worker).
    **env_kwargs : further ``BatchedSwarmEnv`` keyword arguments, the same in every
        worker (``auto_reset`` is always on).

    Attributes
    ----------
    n_worlds, n_processes, control, kinds : as given.
    bounds : (P + 1,) the first world of each worker, then ``n_worlds``.
    observation_spaces, action_spaces, agents_per_world, action_dims, n_robots,
        n_groups, scenario, render_mode : those of every worker's ``BatchedSwarmEnv``.
    episode_seeds : (n_worlds,) the seed of each world's current episode.
    """

    def __init__(self, scenario: Any = "headon", control: str = "groups",
                 n_worlds: int = 2, n_processes: int = 2, *,
                 start_method: str | None = None, **env_kwargs: Any) -> None:
        if control not in ("robots", "groups"):
            raise ValueError(f"control must be 'robots' or 'groups', got {control!r}")
        n_worlds = integer("n_worlds", n_worlds, low=1)
        n_processes = integer("n_processes", n_processes, low=1)
        if n_processes > n_worlds:
            raise ValueError(f"n_processes ({n_processes}) must not exceed n_worlds "
                             f"({n_worlds}): each worker holds at least one world")
        if "auto_reset" in env_kwargs:
            raise ValueError("auto_reset: the worlds of a ProcessBatch always auto-reset")
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "fork" if sys.platform.startswith("linux") else "spawn"
        elif start_method not in methods:
            raise ValueError(f"start_method must be one of {methods}, got {start_method!r}")
        # one world here, for the spaces and to check the arguments before any process
        probe = BatchedSwarmEnv(scenario, control, 1, **env_kwargs)
        kind = probe.kinds[0]
        self.n_worlds, self.n_processes, self.control = n_worlds, n_processes, control
        self.kinds = probe.kinds
        self.observation_spaces = probe.observation_spaces
        self.action_spaces = probe.action_spaces
        self.agents_per_world = probe.agents_per_world
        self.action_dims = probe.action_dims
        self.n_robots, self.n_groups = probe.n_robots, probe.n_groups
        self.scenario, self.render_mode = probe.scenario, probe.render_mode
        agents = self.agents_per_world[kind]
        obs_dim = int(self.observation_spaces[kind].shape[0])
        layout, size = _layout(n_worlds, agents, obs_dim, self.action_dims[kind])
        self._agents = agents
        self._shm = shared_memory.SharedMemory(create=True, size=size)
        self._arrays = _views(self._shm.buf, layout)
        self.bounds = np.array([part[0] for part in np.array_split(
            np.arange(n_worlds), n_processes)] + [n_worlds])
        self.episode_seeds = np.zeros(n_worlds, dtype=np.int64)
        ctx = mp.get_context(start_method)
        kwargs = dict(env_kwargs, scenario=scenario, control=control)
        self._procs, self._conns = [], []
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns,
                                           self._shm)
        for k in range(n_processes):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, name=f"swarm_envs-worker-{k}", daemon=True,
                               args=(child, self._shm.name, layout, int(self.bounds[k]),
                                     int(self.bounds[k + 1]), kwargs))
            proc.start()
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)
        try:
            self._collect(range(n_processes), "start")
        except RuntimeError:
            self._finalizer()  # the workers that did start stop now, not at collection
            raise

    # ------------------------------------------------------------- messaging
    def _collect(self, workers: Any, what: str) -> list[Any]:
        """Every named worker's answer (all of them read, so that none is left in a pipe
        for the next call); the first failure is raised after."""
        out, failure = [], None
        for k in workers:
            conn, proc = self._conns[k], self._procs[k]
            where = self._where(k)
            try:
                if not conn.poll(_TIMEOUT):
                    failure = failure or RuntimeError(
                        f"{where} did not answer {what} within {_TIMEOUT:.0f} s")
                    continue
                status, value = conn.recv()
            except (EOFError, OSError):
                proc.join(timeout=1.0)
                failure = failure or RuntimeError(
                    f"{where} exited during {what} (exit code {proc.exitcode})")
                continue
            if status == "error":
                failure = failure or RuntimeError(f"{where} failed during {what}:\n{value}")
            out.append(value)
        if failure is not None:
            raise failure
        return out

    def _where(self, k: int) -> str:
        return f"worker {k} (worlds {self.bounds[k]} to {self.bounds[k + 1] - 1})"

    def _broadcast(self, command: str, args: list[Any] | None = None,
                   workers: list[int] | None = None) -> list[Any]:
        """Send ``command`` (with ``args[i]`` to the i-th worker named) to ``workers``
        (default all) and return their answers."""
        if not self._finalizer.alive:
            raise RuntimeError("the ProcessBatch is closed")
        workers = list(range(self.n_processes)) if workers is None else workers
        sent, failure = [], None
        for i, k in enumerate(workers):
            try:
                self._conns[k].send((command, None if args is None else args[i]))
                sent.append(k)
            except (OSError, ValueError):
                proc = self._procs[k]
                proc.join(timeout=1.0)
                failure = failure or RuntimeError(
                    f"{self._where(k)} exited before {command} (exit code {proc.exitcode})")
        out = self._collect(sent, command)  # read every answer sent for, failed or not
        if failure is not None:
            raise failure
        return out

    # ---------------------------------------------------------------- episodes
    def reset(self, seed: list[int | None] | None = None) -> tuple[np.ndarray, dict]:
        """Start every world: ``seed`` one seed per world (None entries, or None, continue
        a world's chain of episode seeds). Returns the observations (B, A, D) and
        ``{"episode_seed": (B,)}``."""
        if seed is None:
            seed = [None] * self.n_worlds
        if len(seed) != self.n_worlds:
            raise ValueError(f"seed: {len(seed)} seeds for {self.n_worlds} worlds")
        b = self.bounds
        seeds = self._broadcast("reset", [list(seed[b[k]:b[k + 1]])
                                          for k in range(self.n_processes)])
        self.episode_seeds = np.concatenate(seeds)
        return self._arrays["obs"].copy(), {"episode_seed": self.episode_seeds.copy()}

    def step(self, actions: dict[str, np.ndarray], *, check: bool = False
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One step of every world with ``{control: (B A, d) float64 in [-1, 1]}``
        (validated by the caller; ``check`` must be False). Returns ``BatchedSwarmEnv.
        step``'s arrays and an info dict with ``"ended"``, ``"final_observation"``
        (meaningful in the rows of the worlds that ended), ``"episode_metrics"`` and
        ``"episode_seed"``."""
        if check:
            raise ValueError("ProcessBatch.step takes validated actions (check=False)")
        arrays = self._arrays
        arrays["actions"][...] = actions[self.control]
        answers = self._broadcast("step")
        obs = arrays["obs"].copy()
        ended = np.zeros(self.n_worlds, dtype=bool)
        info: dict[str, Any] = {"ended": ended, "episode_seed": self.episode_seeds.copy(),
                                "episode_metrics": [None] * self.n_worlds}
        if any(a is not None for a in answers):
            final = obs.copy()
            for k, answer in enumerate(answers):
                if answer is None:
                    continue
                local, last_obs, summaries, seeds, now = answer
                rows = local + int(self.bounds[k])
                ended[rows] = True
                final[rows] = last_obs
                info["episode_seed"][rows] = seeds
                for w, summary in zip(rows.tolist(), summaries, strict=True):
                    info["episode_metrics"][w] = summary
                self.episode_seeds[self.bounds[k]:self.bounds[k + 1]] = now
            info["final_observation"] = final
        return (obs, arrays["rewards"].copy(), arrays["terminated"].copy(),
                arrays["truncated"].copy(), info)

    # ------------------------------------------------------------- attributes
    def worker_of(self, world: int) -> tuple[int, int]:
        """(worker, index in its slice) of world ``world``."""
        world = integer("world", world, low=0)
        if world >= self.n_worlds:
            raise ValueError(f"world {world} is not a world (n_worlds={self.n_worlds})")
        k = int(np.searchsorted(self.bounds, world, side="right") - 1)
        return k, world - int(self.bounds[k])

    def get_attr(self, name: str) -> Any:
        """Attribute ``name`` of the first worker's ``BatchedSwarmEnv`` (the settings are
        every worker's)."""
        value = self._broadcast("getattr", [name], workers=[0])[0]
        if isinstance(value, str) and value == _MISSING:
            raise AttributeError(f"the worlds have no attribute {name!r}")
        return value

    def set_attr(self, name: str, value: Any) -> None:
        """Set attribute ``name`` in every worker (each validates it)."""
        self._broadcast("setattr", [(name, value)] * self.n_processes)

    def call(self, name: str, *args: Any, **kwargs: Any) -> list[Any]:
        """Call method ``name`` of every worker's ``BatchedSwarmEnv``; one result each."""
        return self._broadcast("call", [(name, args, kwargs)] * self.n_processes)

    def worker_cpu_seconds(self) -> list[float]:
        """CPU seconds each worker process has used so far."""
        return self._broadcast("cpu")

    def render(self, world: int = 0) -> np.ndarray | None:
        """World ``world`` drawn by its worker (``BatchedSwarmEnv.render``)."""
        k, local = self.worker_of(world)
        return self._broadcast("call", [("render", (local,), {})], workers=[k])[0]

    def close(self) -> None:
        """Stop the workers and free the shared memory (also done when collected)."""
        self._arrays = {}
        self._finalizer()

    def __getstate__(self) -> dict:
        raise TypeError("a ProcessBatch (worker processes) cannot be pickled; pickle the "
                        "settings and build a new one")

    def __repr__(self) -> str:
        return (f"ProcessBatch({self.scenario.name!r}, control={self.control!r}, "
                f"n_worlds={self.n_worlds}, n_processes={self.n_processes})")
