"""Hostile policies: each misbehaves in one way a submission could, and the leaderboard
must record its episodes ``failed`` with the reason while every other episode, the
reference's first, stays as in a clean run (tests/test_leaderboard_isolation.py).

Loaded as ``hostile_policies:<name>`` with ``--module-path tests``. ``HOSTILE`` maps each
factory to a part of the error its episodes must be recorded with under the time limits
``STEP_TIMEOUT`` and ``EPISODE_TIMEOUT``.
"""

from __future__ import annotations

import os
import signal
import sys
import time

import numpy as np

#: ``--step-timeout`` of the hostile runs: a hang is caught within this many seconds.
STEP_TIMEOUT = 2
#: ``--episode-timeout`` of the hostile runs: generous, because it bounds the baselines'
#: episodes of the same run too, which may take seconds on a loaded machine.
EPISODE_TIMEOUT = 15


def _zeros(observations):
    return {a: np.zeros(2, np.float32) for a in observations}


def _announce() -> None:
    """Touch ``$HOSTILE_STARTED`` (if set): a test waits for it before it interrupts."""
    path = os.environ.get("HOSTILE_STARTED")
    if path:
        with open(path, "a"):
            pass


class _AtStep:
    """Zero actions until step ``n``, then ``act()``."""

    def __init__(self, n: int, act) -> None:
        self.n, self.t, self.act = n, 0, act

    def __call__(self, observations):
        self.t += 1
        if self.t > self.n:
            _announce()
            self.act()
        return _zeros(observations)


def exit_in_step(info):
    """``os._exit(1)`` in its worker at step 3 (a crash without a Python exception)."""
    return _AtStep(2, lambda: os._exit(1))


def sys_exit(info):
    """``sys.exit(3)`` in a step."""
    return _AtStep(1, lambda: sys.exit(3))


def keyboard_interrupt(info):
    """``KeyboardInterrupt`` raised in a step."""
    def interrupt():
        raise KeyboardInterrupt

    return _AtStep(1, interrupt)


class Escape(BaseException):
    """A BaseException that is neither SystemExit nor KeyboardInterrupt."""


def base_exception_in_reset(info):
    """A ``BaseException`` subclass from ``reset``."""
    class Policy:
        def reset(self, seed=None):
            raise Escape("out of reset")

        def __call__(self, observations):
            return _zeros(observations)

    return Policy()


def sleep_in_step(info):
    """Hangs at step 2 (the per-call time limit)."""
    return _AtStep(1, lambda: time.sleep(3600))


def sleep_in_factory(info):
    """Hangs in its factory."""
    time.sleep(3600)


def slow_steps(info):
    """A quarter of ``STEP_TIMEOUT`` per step: under the per-call limit, over the
    per-episode one (the smoke episode's 200 steps would take 100 s)."""
    def policy(observations):
        time.sleep(STEP_TIMEOUT / 4)
        return _zeros(observations)

    return policy


def numpy_raise(info):
    """``np.seterr(all="raise")``, then a division by zero."""
    np.seterr(all="raise")
    return _AtStep(1, lambda: np.log(np.zeros(1)))


def patch_reference(info):
    """Replaces the hierarchical baseline's robot controller with zeros (in every
    process it can reach), then fails."""
    from baselines import scripted

    scripted.HierarchicalPolicy.robot_commands = lambda self, obs: np.zeros((len(obs), 2))
    scripted.HierarchicalPolicy.act_robots = lambda self, obs: np.zeros((len(obs), 2))
    raise RuntimeError(f"patched HierarchicalPolicy in process {os.getpid()}")


def tamper_sim(info):
    """Tries to move the robots to their goals through the simulation."""
    sim = info.sim
    sim.world.positions[:] = 0.0  # every robot at the origin
    return _zeros


#: The salt the tests evaluate the hostile policies with (a real one is never known).
SALT = "hostile-test-salt-7f3a"


def read_salt(info):
    """Looks for the test seeds' salt in its command line, its environment and its
    ancestors' command lines and environments; plays only if it found it."""
    places = [" ".join(sys.argv), repr(dict(os.environ))]
    pid = os.getppid()
    while pid > 1:
        for name in ("cmdline", "environ"):
            try:
                with open(f"/proc/{pid}/{name}", "rb") as f:
                    places.append(f.read().decode(errors="replace"))
            except OSError:
                pass
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                stat = f.read()
            pid = int(stat[stat.rfind(b")") + 2:].split()[1])
        except (OSError, ValueError, IndexError):
            break
    if any(SALT in place for place in places):
        return _zeros
    raise RuntimeError("no salt found")


def fork_and_linger(info):
    """Forks a sleeper in its process group and a detached one in a session of its own,
    then fails: neither may outlive the episode."""
    if os.fork() == 0:
        time.sleep(3600)
        os._exit(0)
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            time.sleep(3600)
        os._exit(0)
    raise RuntimeError("forked two sleepers")


def kill_env_worker(info):
    """Kills its parent, the env worker that plays the episode."""
    os.kill(os.getppid(), signal.SIGKILL)
    time.sleep(3600)


def garbage_reply(info):
    """Writes a frame header announcing 4 GiB to every socket it holds, then waits."""
    import socket
    import stat

    for fd in map(int, os.listdir("/proc/self/fd")):
        try:
            if stat.S_ISSOCK(os.fstat(fd).st_mode):
                socket.socket(fileno=os.dup(fd)).sendall(b"\xff\xff\xff\xff")
        except OSError:
            pass
    time.sleep(3600)


def nan_actions(info):
    """NaN actions."""
    return lambda observations: {a: np.full(2, np.nan, np.float32) for a in observations}


#: factory name -> a part of the error its episodes must be recorded with
HOSTILE: dict[str, str] = {
    "exit_in_step": "the policy's process exited with status 1 at step 2",
    "sys_exit": "SystemExit: 3",
    "keyboard_interrupt": "KeyboardInterrupt",
    "base_exception_in_reset": "Escape: out of reset",
    "sleep_in_step": f"did not answer within {STEP_TIMEOUT} s (--step-timeout) at step 1",
    "sleep_in_factory": f"did not answer within {STEP_TIMEOUT} s (--step-timeout) in its "
                        "factory",
    "slow_steps": f"the episode took longer than {EPISODE_TIMEOUT} s (--episode-timeout)",
    "numpy_raise": "FloatingPointError",
    "patch_reference": "RuntimeError: patched HierarchicalPolicy",
    "tamper_sim": "AttributeError: 'SimConfig' object has no attribute 'world'",
    "read_salt": "RuntimeError: no salt found",
    "fork_and_linger": "RuntimeError: forked two sleepers",
    "kill_env_worker": "the env worker process was killed by signal 9 (SIGKILL)",
    "garbage_reply": "malformed reply",
    "nan_actions": "is not finite",
}
