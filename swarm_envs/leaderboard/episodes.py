"""One episode, and the env worker process that plays episodes one after another.

An env worker is a trusted process: it builds the env, steps it, and writes nothing but
records back to the run's process. It never runs submitted code itself: a built-in
baseline is called in it directly (``LocalPolicy``); any other policy plays from a
process forked for the episode before its env is built (``RemotePolicy``), which sees
the ``EnvInfo``, the seed and the observations only, and is killed with whatever it
started when the episode ends.
"""

from __future__ import annotations

import gc
import math
import os
import select
import signal
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.leaderboard import processes
from swarm_envs.leaderboard.canonical import digest, json_safe
from swarm_envs.leaderboard.policies import EnvInfo, PolicySpec
from swarm_envs.leaderboard.sandbox import (
    NUMPY_ERRSTATE,
    Limits,
    LocalPolicy,
    PolicyFailure,
    RemotePolicy,
    WarningLog,
    describe_exception,
)


@dataclass(frozen=True)
class EpisodeTask:
    """Everything a worker needs to play one episode (picklable, plain data).

    ``factory`` is the ``module:callable`` to call (None for an SB3 checkpoint, whose
    path is the policy's ``target``); ``in_process`` runs it in the env worker (the
    built-ins); ``policy_sha256`` and ``policy_source`` identify the code or checkpoint
    (see ``registry.ResolvedPolicy``); ``module_path`` is appended to a sandboxed
    policy's ``sys.path``.
    """

    suite: str
    suite_version: int
    config_id: str
    scenario: str
    env_arguments: Mapping[str, Any]
    config_hash: str
    track: str
    policy: PolicySpec
    seed_set: str
    seed: int
    salt_id: str | None = None
    factory: str | None = None
    in_process: bool = False
    policy_sha256: str | None = None
    policy_source: str | None = None
    module_path: tuple[str, ...] = ()

    @property
    def key(self) -> tuple:
        """The record's identity (``record_key``)."""
        return (self.suite, self.suite_version, self.config_hash, self.track,
                self.policy.label, self.seed)


def record_key(record: Mapping[str, Any]) -> tuple:
    """(suite, suite_version, config_hash, track, policy, seed): no two records share
    it; ``--resume`` skips the tasks whose key is already recorded."""
    return (record["suite"], record["suite_version"], record["config_hash"],
            record["track"], record["policy"], record["seed"])


def scenario_fingerprint(env: Any) -> str:
    """12 hex digits of the resolved scenario and the sim's gains: changes when the
    package's defaults change, although the config (and its hash) stays the same."""
    sim = env.sim
    return digest({"scenario": sim.scenario, "hierarchical": sim.hierarchical_gains,
                   "group": sim.group_gains, "flat": sim.flat_gains,
                   "controllers": [sim.robot_controller, sim.group_controller]})


def _default_launch() -> str:
    return "fork" if sys.platform.startswith("linux") else "spawn"


def base_record(task: EpisodeTask) -> dict[str, Any]:
    """The identifying fields of a task's record."""
    import swarm_envs

    spec = task.policy
    return {
        "suite": task.suite, "suite_version": task.suite_version,
        "config_id": task.config_id, "scenario": task.scenario,
        "config_hash": task.config_hash, "track": task.track, "policy": spec.label,
        "policy_spec": spec.spec if spec.kind != "sb3" else f"sb3:{Path(spec.target).name}",
        "policy_source": task.policy_source, "policy_sha256": task.policy_sha256,
        "seed_set": task.seed_set, "seed": int(task.seed), "salt_id": task.salt_id,
        "package_version": swarm_envs.__version__,
    }


def failed_record(task: EpisodeTask, error: str, step: int = -1,
                  wall_time: float = 0.0) -> dict[str, Any]:
    """The record of an episode that failed outside ``run_episode`` (its worker died)."""
    return {**base_record(task), "status": "failed", "metrics": None, "error": error,
            "failed_at_step": step, "traceback": None, "warnings": [],
            "wall_time": round(wall_time, 3)}


def run_episode(task: EpisodeTask, limits: Limits | None = None,
                launch: str | None = None) -> dict[str, Any]:
    """Play one episode and return its record; never raises for a policy's failure.

    The env is ``parallel_env(scenario, control=track, **config)``; the policy is built
    with ``factory(EnvInfo.from_env(env))``, the env reset with the task's seed and the
    policy reset with the same seed; the episode runs until every agent is done
    (termination, or truncation at ``max_cycles``). The record holds the sim's episode
    summary (``infos[agent]["episode_metrics"]``) and the summed rewards per agent kind,
    or status ``"failed"`` with the error (the policy raised, returned invalid actions,
    exceeded a time limit, or its process died).

    Parameters
    ----------
    task : the episode.
    limits : the time limits (default ``Limits()``).
    launch : how a sandboxed policy's process starts, ``"fork"`` (default on Linux) or
        ``"spawn"``.
    """
    import swarm_envs  # noqa: F401  (the records' package version)
    from swarm_envs.env import parallel_env

    limits = Limits() if limits is None else limits
    start = time.perf_counter()
    deadline = time.monotonic() + limits.episode_timeout
    record = base_record(task)
    log = WarningLog()
    if task.in_process:
        driver: LocalPolicy | RemotePolicy = LocalPolicy(task.factory or "")
    else:
        driver = RemotePolicy(task.policy.kind, task.factory or task.policy.target,
                              task.module_path, limits, launch or _default_launch())
        gc.collect()  # the previous episode's objects are not forked along
    step = -1
    env = None
    with warnings.catch_warnings(), np.errstate(**NUMPY_ERRSTATE):
        warnings.simplefilter("always")
        warnings.showwarning = log  # type: ignore[assignment]
        try:
            driver.start()  # before the env exists: a forked policy has no copy of it
            env = parallel_env(task.scenario, control=task.track, **dict(task.env_arguments))
            record["scenario_fingerprint"] = scenario_fingerprint(env)
            step = 0
            driver.setup(EnvInfo.from_env(env), deadline)
            obs, _ = env.reset(seed=int(task.seed))
            driver.reset(int(task.seed), tuple(obs), deadline)
            robots = [a for a in env.possible_agents if a.startswith("robot_")]
            groups = [a for a in env.possible_agents if a.startswith("group_")]
            reward_robot = 0.0
            reward_group = 0.0
            infos: dict[str, Any] = {}
            terminations: dict[str, bool] = {}
            truncations: dict[str, bool] = {}
            while env.agents:
                actions = driver.act(obs, step, deadline)
                obs, rewards, terminations, truncations, infos = env.step(actions)
                step += 1
                if robots:
                    reward_robot += math.fsum(rewards[a] for a in robots)
                if groups:
                    reward_group += math.fsum(rewards[a] for a in groups)
                if time.monotonic() > deadline:
                    raise PolicyFailure(f"timed out: the episode took longer than "
                                        f"{limits.episode_timeout:g} s (--episode-timeout) "
                                        f"at step {step}")
            summary = dict(next(iter(infos.values()))["episode_metrics"])
            summary["reward_robot"] = reward_robot if robots else None
            summary["reward_group"] = reward_group if groups else None
            summary["terminated"] = bool(any(terminations.values()))
            summary["truncated"] = bool(any(truncations.values()))
            record.update(status="ok", metrics=json_safe(summary), error=None)
        except PolicyFailure as failure:
            record.update(status="failed", metrics=None, error=failure.error,
                          failed_at_step=step, traceback=failure.traceback)
            log.add(failure.warnings)
        except Exception as exc:  # the env refused the policy's actions, and the like
            record.update(status="failed", metrics=None, error=describe_exception(exc),
                          failed_at_step=step, traceback=traceback.format_exc()[-6000:])
        finally:
            log.add(driver.close())
            if env is not None:
                env.close()
    record["warnings"] = log.messages
    record["wall_time"] = round(time.perf_counter() - start, 3)
    return record


# ----------------------------------------------------------------- the env worker


def _terminate(signum: int, frame: Any) -> None:
    processes.kill_children(0.5)
    os._exit(128 + signum)


def serve_env_worker(sock: socket.socket, parent: int) -> None:
    """The env worker's loop: ``("preload", modules)``, ``("task", task, limits)`` ->
    ``("record", record)``, until ``("stop",)`` or the parent's end.

    SIGINT is ignored (the run's process handles Ctrl-C and stops its workers); SIGTERM
    kills the current policy process and exits. The worker is the subreaper of what its
    policy processes start, and kills all of it after every episode.
    """
    import swarm_envs

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminate)
    processes.become_subreaper()
    processes.send_message(sock, ("hello", {
        "pid": os.getpid(), "version": swarm_envs.__version__,
        "file": os.path.realpath(swarm_envs.__file__)}))
    while True:
        ready, _, _ = select.select([sock], [], [], 1.0)
        if not ready:
            if os.getppid() != parent:  # where PR_SET_PDEATHSIG is not available
                return
            continue
        try:
            message = processes.recv_message(sock)
        except (EOFError, OSError):
            return
        if message[0] == "preload":
            for module in message[1]:
                __import__(module)
        elif message[0] == "task":
            _, task, limits = message
            record = run_episode(task, limits, "fork")
            if not task.in_process:
                processes.kill_children()
            processes.send_message(sock, ("record", record))
        elif message[0] == "stop":
            return
