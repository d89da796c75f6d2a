"""Where episodes run: a pool of local env worker processes, or Ray tasks.

Both yield ``(task, record)`` as episodes finish, a record for every task: when an env
worker dies or overruns its episode (``episode_timeout`` plus a grace period; the env
worker normally stops the episode itself), the episode is recorded ``failed`` with the
reason and the worker is replaced. Closing the iterator (an interrupt, a write error)
stops every worker at once; their policy processes die with them.
"""

from __future__ import annotations

import os
import select
import time
from collections import deque
from collections.abc import Iterator, Sequence
from typing import Any, TextIO

from swarm_envs.leaderboard import processes
from swarm_envs.leaderboard.episodes import EpisodeTask, failed_record, run_episode
from swarm_envs.leaderboard.errors import LeaderboardError
from swarm_envs.leaderboard.sandbox import Limits
from swarm_envs.leaderboard.seeds import SALT_VARIABLE

#: Seconds an env worker may take to start (import swarm_envs) and say hello.
STARTUP_TIMEOUT = 120.0
#: Seconds beyond the episode time limit before the run's process kills an env worker.
GRACE = 30.0

Result = tuple[EpisodeTask, dict[str, Any]]


class _EnvWorker:
    """One env worker process, seen from the run's process."""

    def __init__(self) -> None:
        self.proc, self.sock = processes.spawn("env")
        self.task: EpisodeTask | None = None
        self.started = 0.0

    def hello(self) -> dict[str, Any]:
        """Wait for the worker's hello; check it imports the same swarm_envs as we do."""
        import swarm_envs

        start = time.monotonic()
        try:
            ready, _, _ = select.select([self.sock], [], [], STARTUP_TIMEOUT)
            if not ready:
                raise TimeoutError
            kind, info = processes.recv_message(self.sock)
        except (EOFError, OSError, TimeoutError):
            status = self.stop()
            waited = time.monotonic() - start
            raise LeaderboardError(f"an env worker process {processes.describe_status(status)}"
                                   f" while starting ({waited:.0f} s; its error, if any, is "
                                   "above)") from None
        ours = os.path.realpath(swarm_envs.__file__)
        if kind != "hello" or info.get("file") != ours:
            self.stop()
            raise LeaderboardError(f"the worker processes import swarm_envs from "
                                   f"{info.get('file')!r}, this process from {ours!r}: run "
                                   "the installed swarm-leaderboard (pip install -e .), not "
                                   "a copy found through the current directory")
        return info

    def submit(self, task: EpisodeTask, limits: Limits) -> None:
        processes.send_message(self.sock, ("task", task, limits))
        self.task = task
        self.started = time.monotonic()

    def stop(self) -> int | None:
        self.sock.close()
        return processes.stop(self.proc, grace=0.5)


class LocalPool:
    """``workers`` env worker processes playing tasks one at a time each.

    Parameters
    ----------
    workers : the number of processes.
    limits : the episodes' time limits.
    preload : modules every env worker imports once at the start (``baselines.sb3`` for
        checkpoints), so that the policy processes forked from it need not.
    """

    def __init__(self, workers: int, limits: Limits, preload: Sequence[str] = ()) -> None:
        self.workers = int(workers)
        self.limits = limits
        self.preload = list(preload)
        self.live: list[_EnvWorker] = []

    def _start(self, n: int) -> list[_EnvWorker]:
        started = []
        try:
            for _ in range(n):
                started.append(_EnvWorker())
                self.live.append(started[-1])
            for worker in started:
                worker.hello()
                if self.preload:
                    processes.send_message(worker.sock, ("preload", self.preload))
        except BaseException:
            self.close()
            raise
        return started

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[Result]:
        """Play every task; yields ``(task, record)`` as they finish."""
        queue = deque(tasks)
        idle = self._start(min(self.workers, max(1, len(queue))))
        busy: dict[int, _EnvWorker] = {}
        backstop = self.limits.episode_timeout + self.limits.step_timeout + GRACE
        try:
            while queue or busy:
                while idle and queue:
                    worker, task = idle.pop(), queue.popleft()
                    try:
                        worker.submit(task, self.limits)
                    except OSError:  # it died while idle: replace it
                        self.live.remove(worker)
                        worker.stop()
                        worker = self._start(1)[0]
                        worker.submit(task, self.limits)
                    busy[worker.sock.fileno()] = worker
                now = time.monotonic()
                wait = min([w.started + backstop - now for w in busy.values()] + [1.0])
                ready, _, _ = select.select(list(busy), [], [], max(0.0, wait))
                for fd in ready:
                    worker = busy.pop(fd)
                    task = worker.task
                    try:
                        _, record = processes.recv_message(worker.sock)
                    except (EOFError, OSError):
                        self.live.remove(worker)
                        status = worker.stop()
                        record = failed_record(task, f"the env worker process "
                                               f"{processes.describe_status(status)} during "
                                               "the episode (it was replaced)",
                                               wall_time=time.monotonic() - worker.started)
                        worker = self._start(1)[0] if queue else None
                    if worker is not None:
                        worker.task = None
                        idle.append(worker)
                    yield task, record
                now = time.monotonic()
                for fd, worker in list(busy.items()):
                    if now > worker.started + backstop:
                        del busy[fd]
                        task = worker.task
                        record = failed_record(
                            task, f"timed out: the episode took longer than "
                            f"{self.limits.episode_timeout:g} s (--episode-timeout); its env "
                            "worker process was killed and replaced", wall_time=now -
                            worker.started)
                        self.live.remove(worker)
                        worker.stop()
                        if queue:
                            idle.extend(self._start(1))
                        yield task, record
        finally:
            self.close()

    def close(self) -> None:
        """Stop every worker (SIGTERM, then SIGKILL after half a second)."""
        for worker in self.live:
            try:
                worker.proc.terminate()
            except OSError:
                pass
        for worker in self.live:
            worker.stop()
        self.live = []


def _ray_episode(task: EpisodeTask, limits: Limits) -> dict[str, Any]:
    """A Ray task: the episode in the Ray worker, a sandboxed policy in a process spawned
    from a clean interpreter (Ray's worker processes run threads: no fork)."""
    return run_episode(task, limits, "spawn")


def execute_ray(tasks: Sequence[EpisodeTask], address: str | None, limits: Limits
                ) -> Iterator[Result]:
    """Yield results as Ray tasks finish (``ray.init(address)`` unless Ray is already
    initialised; a local instance, bound to 127.0.0.1 and without the salt in its
    environment, is started and shut down here when no address is given)."""
    import ray

    started = False
    if not ray.is_initialized():
        if address is None:  # a local instance, quiet, on loopback only
            salt = os.environ.pop(SALT_VARIABLE, None)
            try:
                ray.init(include_dashboard=False, log_to_driver=False,
                         _node_ip_address="127.0.0.1")
            finally:
                if salt is not None:
                    os.environ[SALT_VARIABLE] = salt
        else:  # a cluster ("auto", "host:port" or a "ray://host:port" client)
            try:
                ray.init(address=address)
            except ConnectionError as exc:
                raise LeaderboardError(f"cannot reach the Ray cluster at {address!r} "
                                       f"(--ray-address): {exc}") from exc
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_episode)
        refs = {remote.remote(t, limits): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # the Ray worker died, and the like
                        record = failed_record(refs[ref], f"the Ray task failed: "
                                               f"{type(exc).__name__}: {exc}"[:2000])
                    yield refs[ref], record
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


class Progress:
    """A tqdm bar on a terminal, plain lines otherwise (or nothing)."""

    def __init__(self, total: int, mode: str, stream: TextIO) -> None:
        self.total, self.done, self.stream = total, 0, stream
        if mode == "auto":
            mode = "bar" if getattr(stream, "isatty", lambda: False)() else "lines"
        self.mode = mode
        self.bar = None
        if mode == "bar":
            try:
                from tqdm import tqdm
            except ImportError:
                self.mode = "lines"
            else:
                self.bar = tqdm(total=total, file=stream, unit="ep", dynamic_ncols=True)

    def update(self, task: EpisodeTask, record: dict[str, Any]) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{task.config_id} {task.policy.label}", refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            wall = record.get("wall_time")
            extra = f" ({wall:.1f} s)" if wall is not None else ""
            status = record["status"]
            if status != "ok":
                status += f": {record.get('error')}"[:200]
            print(f"[{self.done}/{self.total}] {task.config_id} {task.policy.label} "
                  f"seed {task.seed}: {status}{extra}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def default_workers() -> int:
    """The CPUs this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1  # pragma: no cover - not on Linux

