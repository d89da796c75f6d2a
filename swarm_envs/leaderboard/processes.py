"""Worker processes: how they start, talk, die with their parent and are killed.

Every worker starts from a clean interpreter, ``python -c BOOTSTRAP ROLE FD PPID``: the
command line holds no argument of the run (no salt, no seeds), the environment is the
parent's without ``SWARM_LEADERBOARD_SALT`` and with one thread per numeric library, the
current directory is not on ``sys.path`` (``python -c`` puts it first; the bootstrap
removes it before importing anything), and the only inherited descriptor besides the
standard streams is the socket ``FD`` to the parent. Standard output goes to the parent's
standard error, so that a policy's prints never mix into the tables on standard output.

A worker dies with its parent: on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (through
ctypes), checked against the parent pid it was given right after (the parent may have
died before the call), and, where asked, a watchdog thread that polls the parent pid.
Each worker is the leader of its own process group, so that killing the group also
kills whatever it forked.

Messages are frames (a 4-byte length, then the bytes) on a stream socket. A frame from a
process that runs submitted code is read with a deadline and a size limit and is never
unpickled (``sandbox``); frames between the trusted processes carry pickles.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from typing import Any

from swarm_envs.leaderboard.seeds import SALT_VARIABLE

_PR_SET_PDEATHSIG = 1
_PR_SET_DUMPABLE = 4
_PR_SET_CHILD_SUBREAPER = 36
_LENGTH = struct.Struct("!I")

#: ``python -c`` code that starts every worker (``child_main``).
BOOTSTRAP = ("import sys\n"
             "if sys.path and sys.path[0] == '':\n"
             "    del sys.path[0]\n"
             "from swarm_envs.leaderboard.processes import child_main\n"
             "child_main(sys.argv[1:])\n")

#: Environment variables set to 1 in workers unless already set: one thread each, so that
#: parallel episodes do not oversubscribe the cores (and forking stays safe).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class ProtocolError(RuntimeError):
    """A frame that is too long, malformed or not what was expected."""


# ------------------------------------------------------------------- life and death


def _prctl(option: int, value: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(option, value, 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        return False


def die_with_parent(parent_pid: int, watchdog: bool = False) -> None:
    """Arrange for this process to be killed when ``parent_pid`` (its parent) dies.

    ``PR_SET_PDEATHSIG`` on Linux; then the parent pid is checked (an orphan exits at
    once); ``watchdog`` adds a daemon thread that exits the process within half a second
    of the parent's death (the fallback where the prctl is not available).
    """
    _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:
        os._exit(1)
    if watchdog:
        def watch() -> None:
            while True:
                time.sleep(0.5)
                if os.getppid() != parent_pid:
                    os._exit(1)

        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def hide_memory() -> bool:
    """Make this process's memory and environment unreadable to other processes of the
    same (non-root) user: ``prctl(PR_SET_DUMPABLE, 0)`` on Linux (no core dumps either)."""
    return _prctl(_PR_SET_DUMPABLE, 0)


def become_subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux), so that a
    process a policy forks and detaches is re-parented here and killed with the rest
    (``kill_children``)."""
    return _prctl(_PR_SET_CHILD_SUBREAPER, 1)


def child_pids() -> list[int]:
    """The pids of this process's children (Linux ``/proc``; empty elsewhere)."""
    me = os.getpid()
    out = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # pid (comm) state ppid ...; comm may hold spaces and parentheses
        fields = stat[stat.rfind(b")") + 2:].split()
        if len(fields) > 1 and int(fields[1]) == me:
            out.append(int(entry))
    return out


def kill_group(pid: int) -> None:
    """SIGKILL the process group led by ``pid`` and the process itself (either may be
    gone already)."""
    for kill, target in ((os.killpg, pid), (os.kill, pid)):
        try:
            kill(target, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def kill_children(timeout: float = 2.0) -> None:
    """SIGKILL every child of this process and its group, and reap them (several rounds,
    for processes forked meanwhile), for at most ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = child_pids()
        for pid in pids:
            kill_group(pid)
        reaped = False
        while True:
            try:
                pid, _ = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                break
            reaped = True
        if not pids and not reaped:
            time.sleep(0.005)


def describe_status(status: int | None) -> str:
    """``"exited with status 3"``, ``"was killed by signal 9 (SIGKILL)"`` from a
    ``Popen.returncode`` (negative: a signal) or None."""
    if status is None:
        return "did not exit"
    if status < 0:
        try:
            name = signal.Signals(-status).name
        except ValueError:
            name = "unknown"
        return f"was killed by signal {-status} ({name})"
    return f"exited with status {status}"


def wait_status(pid: int, timeout: float = 2.0) -> int | None:
    """Reap child ``pid`` within ``timeout`` seconds; its status as ``Popen.returncode``
    would give it (negative for a signal), or None if it is still running."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return None
        if done:
            return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.005)


# -------------------------------------------------------------------------- frames


def _set_deadline(sock: socket.socket, deadline: float | None) -> None:
    """Block on ``sock`` until ``deadline`` (a ``time.monotonic()`` value) at most."""
    if deadline is None:
        sock.settimeout(None)
        return
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        raise TimeoutError
    sock.settimeout(remaining)


def _recv_exact(sock: socket.socket, n: int, deadline: float | None) -> bytearray:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        _set_deadline(sock, deadline)
        k = sock.recv_into(view[got:])
        if k == 0:
            raise EOFError
        got += k
    return buf


def send_frame(sock: socket.socket, data: bytes, deadline: float | None = None) -> None:
    """Send one frame; TimeoutError if the peer does not take it before ``deadline``
    (a ``time.monotonic()`` value)."""
    _set_deadline(sock, deadline)
    sock.sendall(_LENGTH.pack(len(data)) + data)


def recv_frame(sock: socket.socket, deadline: float | None = None,
               limit: int = 1 << 26) -> bytearray:
    """Receive one frame of at most ``limit`` bytes before ``deadline``.

    Raises
    ------
    TimeoutError, EOFError (the peer closed or died), ProtocolError (too long).
    """
    (n,) = _LENGTH.unpack(_recv_exact(sock, _LENGTH.size, deadline))
    if n > limit:
        raise ProtocolError(f"a message of {n} bytes (the limit is {limit})")
    return _recv_exact(sock, n, deadline)


def send_message(sock: socket.socket, obj: Any) -> None:
    """Send a pickled object (between trusted processes, or to a sandboxed one)."""
    send_frame(sock, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def recv_message(sock: socket.socket) -> Any:
    """Receive a pickled object from a trusted process."""
    return pickle.loads(recv_frame(sock))


# ------------------------------------------------------------------------- spawning


def child_environment() -> dict[str, str]:
    """The environment of a worker: this one without the salt, one thread per numeric
    library unless set."""
    env = {k: v for k, v in os.environ.items() if k != SALT_VARIABLE}
    for var in THREAD_VARIABLES:
        env.setdefault(var, "1")
    return env


def spawn(role: str) -> tuple[subprocess.Popen, socket.socket]:
    """Start a worker of ``role`` (``"env"``, ``"policy"`` or ``"probe"``); returns the
    process and this side's socket."""
    ours, theirs = socket.socketpair()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", BOOTSTRAP, role, str(theirs.fileno()), str(os.getpid())],
            pass_fds=(theirs.fileno(),), env=child_environment(), stdin=subprocess.DEVNULL,
            stdout=2, start_new_session=True)
    except BaseException:
        ours.close()
        raise
    finally:
        theirs.close()
    return proc, ours


def stop(proc: subprocess.Popen, grace: float = 1.0) -> int | None:
    """SIGTERM a spawned worker, SIGKILL its group if it is still there after ``grace``
    seconds; returns its exit status."""
    if proc.poll() is None:
        try:
            proc.terminate()
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            pass
    kill_group(proc.pid)
    try:
        return proc.wait(grace)
    except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not ignored
        return None


def child_main(argv: list[str]) -> None:
    """The bootstrap's entry: ``ROLE FD PPID``."""
    role, fd, parent = argv[0], int(argv[1]), int(argv[2])
    sock = socket.socket(fileno=fd)
    if role == "env":
        die_with_parent(parent)
        from swarm_envs.leaderboard.episodes import serve_env_worker

        serve_env_worker(sock, parent)
    elif role == "policy":
        die_with_parent(parent, watchdog=True)
        from swarm_envs.leaderboard.sandbox import serve_policy

        serve_policy(sock)
    elif role == "probe":
        die_with_parent(parent, watchdog=True)
        from swarm_envs.leaderboard.registry import serve_probe

        serve_probe(sock)
    else:  # pragma: no cover - only BOOTSTRAP calls this
        raise SystemExit(f"unknown worker role {role!r}")
    os._exit(0)
