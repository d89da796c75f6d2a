"""Policies behind a process boundary: the policy's side and the env's side.

A submitted policy (``module:callable``, ``sb3:PATH``, or an entry point of another
distribution) runs in a process of its own, one per episode: forked from the env worker
before the episode's env exists (on Linux; spawned from a clean interpreter elsewhere and
under Ray). It receives the ``EnvInfo``, the seed and each step's observations, and sends
back actions; it never holds the env or the simulation.

The env's side (``RemotePolicy``) trusts nothing that comes back: a reply is a frame read
with a deadline (the per-call and per-episode time limits) and a size limit, and it is
parsed, never unpickled:

- ``b"O" + JSON``: done (setup, reset, close; the JSON holds the policy's warnings);
- ``b"A" + b"4" | b"8" + raw float32 | float64 actions``, in the order of the agents of the
  observations, each agent's action shape from the env's action spaces;
- ``b"E" + JSON``: the policy raised (any ``BaseException``, ``SystemExit`` and
  ``KeyboardInterrupt`` included): its type and message, traceback and warnings.

A timeout, a malformed reply, or the process exiting or dying fails the episode
(``PolicyFailure`` with the reason) and the process is killed with its process group.
The built-in baselines, which are part of this package, run in the env worker itself
(``LocalPolicy``): same protocol, no round trip.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_envs.leaderboard import processes
from swarm_envs.leaderboard.policies import SB3_POLICY, EnvInfo, build_policy, load_object
from swarm_envs.leaderboard.processes import ProtocolError, recv_frame, send_frame

#: numpy's default floating-point error handling, restored at every episode's start.
NUMPY_ERRSTATE = {"divide": "warn", "over": "warn", "under": "ignore", "invalid": "warn"}

_MAX_WARNINGS = 10
_MAX_REPLY = 1 << 26


@dataclass(frozen=True)
class Limits:
    """Time limits of an episode.

    Attributes
    ----------
    step_timeout : seconds a policy may take to answer one call: its factory, ``reset``
        or one step (``--step-timeout``).
    episode_timeout : seconds one episode may take, env included (``--episode-timeout``).
    """

    step_timeout: float = 60.0
    episode_timeout: float = 1800.0


class PolicyFailure(Exception):
    """The policy failed the episode: ``error`` says how (``"RuntimeError: boom"``,
    ``"timed out: ..."``); ``traceback`` is the policy's, if it raised."""

    def __init__(self, error: str, traceback: str | None = None,
                 warnings: Sequence[str] = ()) -> None:
        super().__init__(error)
        self.error = error
        self.traceback = traceback
        self.warnings = list(warnings)


class WarningLog:
    """Collects the distinct warnings raised while installed (at most ten)."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def __call__(self, message: Any, category: type, *args: Any, **kwargs: Any) -> None:
        text = f"{category.__name__}: {message}"
        if text not in self.messages and len(self.messages) < _MAX_WARNINGS:
            self.messages.append(text)

    def add(self, messages: Sequence[str]) -> None:
        for text in messages:
            if text not in self.messages and len(self.messages) < _MAX_WARNINGS:
                self.messages.append(str(text)[:500])


def describe_exception(exc: BaseException) -> str:
    """``"Type: message"``, at most 2,000 characters, even for an unprintable one."""
    try:
        text = str(exc)
    except Exception:  # a hostile __str__
        text = "<unprintable>"
    return f"{type(exc).__name__}: {text}"[:2000]


def _runs(keys: Sequence[str]) -> list[tuple[str, int]]:
    """Consecutive agents of one kind: ``[("robot", 20), ("group", 2)]``."""
    out: list[tuple[str, int]] = []
    for key in keys:
        kind = key.partition("_")[0]
        if out and out[-1][0] == kind:
            out[-1] = (kind, out[-1][1] + 1)
        else:
            out.append((kind, 1))
    return out


# ===================================================================== policy side


def _action_array(agent: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as an array of ``shape`` with a real numeric dtype, or a clear error
    naming ``agent`` (the checks of the env's ``step``)."""
    if value is None:
        raise ValueError(f"action for agent {agent!r} is None; a live agent must act "
                         f"(an array of shape {shape})")
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise ValueError(f"action for agent {agent!r} is not an array of shape {shape}: "
                         f"{value!r}"[:500]) from exc
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"action for agent {agent!r} must hold real numbers (float or int), "
                        f"got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"action for agent {agent!r} must have shape {shape}, "
                         f"got {arr.shape}")
    return arr


def encode_actions(actions: object, keys: Sequence[str],
                   shapes: Mapping[str, tuple[int, ...]]) -> bytes:
    """The ``b"A"`` reply for a policy's actions (checked: every agent of ``keys`` and no
    other, real numbers of the agent's action shape)."""
    if not isinstance(actions, Mapping):
        raise TypeError(f"actions must be a dict of agent name to action, got "
                        f"{type(actions).__name__}")
    if len(actions) != len(keys) or not all(k in actions for k in keys):
        known = set(keys)
        unknown = [a for a in actions if a not in known]
        if unknown:
            raise ValueError(f"unknown agent(s) in actions: {unknown[:5]!r}")
        missing = [a for a in keys if a not in actions]
        raise ValueError(f"actions missing for agent(s) {missing[:5]!r}; every live agent "
                         "must act every step")
    values = [actions[k] for k in keys]
    if len(shapes) == 1 and {type(v) for v in values} == {np.ndarray} and {
            v.dtype for v in values} == {np.dtype(np.float32)}:
        # the usual case, one kind of float32 actions: one stacking call
        shape = next(iter(shapes.values()))
        if all(v.shape == shape for v in values):
            return b"A4" + np.array(values).tobytes()
    rows = [_action_array(k, v, shapes[k.partition("_")[0]])
            for k, v in zip(keys, values, strict=True)]
    single = all(r.dtype == np.float32 for r in rows)
    dtype = np.float32 if single else np.float64
    data = np.concatenate([np.asarray(r, dtype=dtype).ravel() for r in rows])
    return b"A" + (b"4" if single else b"8") + data.tobytes()


def _reply(sock: socket.socket, tag: bytes, payload: dict[str, Any]) -> None:
    send_frame(sock, tag + json.dumps(payload).encode())


def serve_policy(sock: socket.socket) -> None:
    """The policy process's loop: answer the env's messages until ``close`` or EOF.

    Messages (pickled by the env worker): ``("setup", kind, target, info,
    module_path)``, ``("reset", seed, keys)``, ``("act", blocks)`` with one (n, D) array
    per run of agents of one kind in the order of ``keys``, ``("close",)``.
    """
    np.seterr(**NUMPY_ERRSTATE)
    log = WarningLog()
    warnings.simplefilter("always")
    warnings.showwarning = log  # type: ignore[assignment]
    policy: Any = None
    keys: tuple[str, ...] = ()
    shapes: dict[str, tuple[int, ...]] = {}
    while True:
        try:
            message = pickle.loads(recv_frame(sock))
        except (EOFError, OSError):
            return
        op = message[0]
        try:
            if op == "setup":
                _, kind, target, info, module_path = message
                sys.path.extend(p for p in module_path if p not in sys.path)
                shapes = {k: tuple(act.shape) for k, (_, act) in info.spaces.items()}
                policy = _build(kind, target, info)
                _reply(sock, b"O", {})
            elif op == "reset":
                _, seed, keys = message
                policy.reset(seed)
                _reply(sock, b"O", {})
            elif op == "act":
                rows = [row for block in message[1] for row in block]
                actions = policy(dict(zip(keys, rows, strict=True)))
                send_frame(sock, encode_actions(actions, keys, shapes))
            elif op == "close":
                _reply(sock, b"O", {"warnings": log.messages})
                return
        except BaseException as exc:  # noqa: B036 - SystemExit and the like fail the episode
            _reply(sock, b"E", {"error": describe_exception(exc),
                                "traceback": traceback.format_exc()[-6000:],
                                "warnings": log.messages})
            return


def _build(kind: str, target: str, info: EnvInfo) -> Any:
    if kind == "sb3":
        policy = load_object(SB3_POLICY)(target, deterministic=True)
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
        return build_policy(lambda _info: policy, info)
    factory = load_object(target)
    if not callable(factory):
        raise TypeError(f"{target!r} is not callable (expected a factory called with the "
                        "EnvInfo)")
    return build_policy(factory, info)


def fork_policy_process() -> tuple[int, socket.socket]:
    """Fork a policy process from this (trusted) process; returns its pid and our socket.

    The child leads a process group of its own, closes every descriptor but the socket
    and the standard streams, dies with this process, and serves the policy."""
    ours, theirs = socket.socketpair()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        try:
            os.setpgid(0, 0)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            keep = theirs.fileno()
            try:
                fds = [int(fd) for fd in os.listdir("/proc/self/fd")]
            except OSError:
                fds = list(range(3, 256))
            for fd in fds:
                if fd > 2 and fd != keep:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            processes.die_with_parent(parent, watchdog=True)
            serve_policy(theirs)
        finally:
            os._exit(0)
    theirs.close()
    try:
        os.setpgid(pid, pid)  # also from here: the group exists before we may kill it
    except OSError:
        pass
    return pid, ours


# ======================================================================== env side


class LocalPolicy:
    """A built-in policy in this process (the env worker): the same calls as
    ``RemotePolicy``, any exception of the policy's a ``PolicyFailure``."""

    def __init__(self, factory: str) -> None:
        self.factory = factory
        self.policy: Any = None

    def _guard(self, call: Any, *args: Any) -> Any:
        try:
            return call(*args)
        except BaseException as exc:  # noqa: B036 - SystemExit from a policy too
            raise PolicyFailure(describe_exception(exc), traceback.format_exc()[-6000:]
                                ) from None

    def start(self) -> None:
        """Nothing to start."""

    def setup(self, info: EnvInfo, deadline: float) -> None:
        self.policy = self._guard(lambda: build_policy(load_object(self.factory), info))

    def reset(self, seed: int, keys: Sequence[str], deadline: float) -> None:
        self._guard(self.policy.reset, seed)

    def act(self, observations: Mapping[str, np.ndarray], step: int,
            deadline: float) -> Mapping[str, Any]:
        return self._guard(self.policy, observations)

    def close(self) -> list[str]:
        self.policy = None
        return []


class RemotePolicy:
    """A policy in a process of its own, started per episode (see the module docstring).

    Parameters
    ----------
    kind : ``"module"``, ``"sb3"`` or ``"registered"``; target : its factory or path.
    module_path : directories the policy process appends to ``sys.path``.
    limits : the time limits.
    launch : ``"fork"`` (from this process; Linux) or ``"spawn"`` (a clean interpreter).
    """

    def __init__(self, kind: str, target: str, module_path: Sequence[str], limits: Limits,
                 launch: str) -> None:
        self.kind, self.target, self.module_path = kind, target, list(module_path)
        self.limits, self.launch = limits, launch
        self.pid: int | None = None
        self.proc: Any = None
        self.sock: socket.socket | None = None
        self.keys: tuple[str, ...] = ()
        self.runs: list[tuple[str, int]] = []
        self.dims: dict[str, int] = {}
        self.warnings: list[str] = []

    def start(self) -> None:
        """Start the policy's process (before the episode's env is built)."""
        if self.launch == "fork":
            self.pid, self.sock = fork_policy_process()
        else:
            self.proc, self.sock = processes.spawn("policy")
            self.pid = self.proc.pid

    def _kill(self) -> int | None:
        """Kill the process and its group; its exit status if it had exited."""
        if self.pid is None:
            return None
        processes.kill_group(self.pid)
        if self.proc is not None:
            try:
                status = self.proc.wait(2.0)
            except Exception:
                status = None
        else:
            status = processes.wait_status(self.pid)
        self.pid = None
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        return status

    def _exit_status(self) -> int | None:
        """The status of a process that closed its socket (it normally exits at once)."""
        if self.proc is not None:
            try:
                return self.proc.wait(1.0)
            except Exception:
                return None
        return processes.wait_status(self.pid, 1.0) if self.pid is not None else None

    def _call(self, message: tuple, where: str, deadline: float) -> bytes:
        limits = self.limits
        step_deadline = time.monotonic() + limits.step_timeout
        until = min(step_deadline, deadline)
        try:
            send_frame(self.sock, pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL),
                       until)
            reply = bytes(recv_frame(self.sock, until, _MAX_REPLY))
        except TimeoutError:
            self._kill()
            if step_deadline <= deadline:
                raise PolicyFailure(f"timed out: the policy did not answer within "
                                    f"{limits.step_timeout:g} s (--step-timeout) {where}"
                                    ) from None
            raise PolicyFailure(f"timed out: the episode took longer than "
                                f"{limits.episode_timeout:g} s (--episode-timeout) {where}"
                                ) from None
        except (EOFError, ConnectionError, OSError) as exc:
            status = self._exit_status() if isinstance(exc, (EOFError, ConnectionError)) \
                else None
            self._kill()
            raise PolicyFailure(f"the policy's process {processes.describe_status(status)} "
                                f"{where}") from None
        except ProtocolError as exc:
            self._kill()
            raise PolicyFailure(f"the policy's process sent a malformed reply {where}: "
                                f"{exc}") from None
        if reply[:1] == b"E":
            payload = self._json(reply, where)
            self._kill()
            raise PolicyFailure(str(payload.get("error", "?"))[:2000],
                                str(payload.get("traceback") or "")[-6000:] or None,
                                self._strings(payload.get("warnings")))
        return reply

    def _json(self, reply: bytes, where: str) -> dict[str, Any]:
        try:
            payload = json.loads(reply[1:])
        except ValueError:
            payload = None
        if not isinstance(payload, dict):
            self._kill()
            raise PolicyFailure(f"the policy's process sent a malformed reply {where}")
        return payload

    @staticmethod
    def _strings(value: Any) -> list[str]:
        if not isinstance(value, list):
            return []
        return [str(v)[:500] for v in value[:_MAX_WARNINGS]]

    def _expect_ok(self, reply: bytes, where: str) -> dict[str, Any]:
        if reply[:1] != b"O":
            self._kill()
            raise PolicyFailure(f"the policy's process sent a malformed reply {where}")
        return self._json(reply, where)

    def setup(self, info: EnvInfo, deadline: float) -> None:
        """Build the policy: ``factory(info)`` (or the checkpoint) in its process."""
        self.dims = {k: int(np.prod(act.shape)) for k, (_, act) in info.spaces.items()}
        reply = self._call(("setup", self.kind, self.target, info, self.module_path),
                           "in its factory", deadline)
        self._expect_ok(reply, "in its factory")

    def reset(self, seed: int, keys: Sequence[str], deadline: float) -> None:
        """``policy.reset(seed)``; ``keys`` are the agents of the observations to come."""
        self.keys = tuple(keys)
        self.runs = _runs(self.keys)
        self._expect_ok(self._call(("reset", int(seed), self.keys), "in reset", deadline),
                        "in reset")

    def act(self, observations: Mapping[str, np.ndarray], step: int,
            deadline: float) -> dict[str, np.ndarray]:
        """The policy's actions for one step's observations."""
        values = list(observations.values())
        if tuple(observations) != self.keys:  # pragma: no cover - the env keeps its order
            raise PolicyFailure("the env's agents changed during the episode")
        blocks, start = [], 0
        for _, count in self.runs:
            blocks.append(np.stack(values[start:start + count]))
            start += count
        where = f"at step {step}"
        reply = self._call(("act", blocks), where, deadline)
        if reply[:1] != b"A" or reply[1:2] not in (b"4", b"8"):
            self._kill()
            raise PolicyFailure(f"the policy's process sent a malformed reply {where}")
        dtype = np.float32 if reply[1:2] == b"4" else np.float64
        flat = np.frombuffer(reply, dtype=dtype, offset=2) if (
            len(reply) - 2) % np.dtype(dtype).itemsize == 0 else None
        expected = sum(self.dims[kind] * count for kind, count in self.runs)
        if flat is None or flat.size != expected:
            self._kill()
            raise PolicyFailure(f"the policy's process sent a malformed reply {where} "
                                f"({len(reply) - 2} bytes of actions)")
        actions: dict[str, np.ndarray] = {}
        start, offset = 0, 0
        for kind, count in self.runs:
            d = self.dims[kind]
            rows = flat[offset:offset + count * d].reshape(count, d)
            actions.update(zip(self.keys[start:start + count], rows, strict=True))
            start += count
            offset += count * d
        return actions

    def close(self) -> list[str]:
        """End the policy's process; returns its warnings."""
        if self.sock is not None and self.pid is not None:
            try:
                reply = self._call(("close",), "at the end", time.monotonic() + 5.0)
                self.warnings = self._strings(self._expect_ok(reply, "at the end")
                                              .get("warnings"))
            except PolicyFailure:
                pass
        self._kill()
        return self.warnings
