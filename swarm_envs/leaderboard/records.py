"""The records of a run on disk: ``records.jsonl``, its lock, and safe output files.

- ``RecordStore``: one JSON line per finished episode, each with a SHA-256 ``checksum``
  of its content, appended with a single ``write`` on an ``O_APPEND`` descriptor and
  ``fsync``'ed; only the run's process writes it. A write that fails (a full disk) is cut
  off again and stops the run (``RecordWriteError``): the file holds whole, checked lines
  only. Reading checks every line (JSON, the fields a record needs, the checksum); a
  damaged line is reported and, when a run resumes, moved to ``records.jsonl.damaged``.
- ``OutputLock``: ``records.lock`` in the output directory, held with ``flock`` by the
  one process writing there, holding that process's pid; a second run is refused, and
  the lock of a process that died is taken over (the kernel releases ``flock`` locks of
  dead processes), with a message naming it.
- ``write_file``: the tables and plots are written to a temporary file and renamed into
  place, so that a symbolic link planted at their path is replaced, never followed; the
  records file and the lock are opened with ``O_NOFOLLOW``.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import socket
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_envs.leaderboard.canonical import json_safe
from swarm_envs.leaderboard.episodes import record_key
from swarm_envs.leaderboard.errors import LeaderboardError, RecordWriteError
from swarm_envs.leaderboard.statistics import METRICS, PRIMARY_METRIC
from swarm_envs.leaderboard.suites import TRACKS

RECORDS_FILE = "records.jsonl"
LOCK_FILE = "records.lock"
#: Where damaged lines and superseded records (``--resume`` reruns) are moved.
DAMAGED_SUFFIX = ".damaged"
SUPERSEDED_SUFFIX = ".superseded"

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def _dumps(record: Mapping[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, allow_nan=False, separators=(",", ":"))


def record_checksum(record: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the record's canonical JSON without its ``checksum`` field."""
    return hashlib.sha256(_dumps({k: v for k, v in record.items() if k != "checksum"})
                          .encode()).hexdigest()


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


_TEXT_FIELDS = ("suite", "config_hash", "config_id", "policy", "package_version")


def _identity_problem(record: Mapping[str, Any]) -> str | None:
    for name in _TEXT_FIELDS:
        if not isinstance(record.get(name), str):
            return f"has no text {name!r}"
    if not _is_int(record.get("suite_version")):
        return "has no integer 'suite_version'"
    if not _is_int(record.get("seed")) or record["seed"] < 0:
        return f"has a bad 'seed' ({record.get('seed')!r})"
    if record.get("track") not in TRACKS:
        return f"has a bad 'track' ({record.get('track')!r})"
    return None


def _outcome_problem(record: Mapping[str, Any]) -> str | None:
    status = record.get("status")
    if status == "failed":
        return None if isinstance(record.get("error"), str) else \
            "has status failed but no error message"
    if status != "ok":
        return f"has a bad 'status' ({status!r})"
    metrics = record.get("metrics")
    if not isinstance(metrics, dict):
        return "has status ok but no metrics"
    if not _is_real(metrics.get(PRIMARY_METRIC)):
        return f"has status ok but no number {PRIMARY_METRIC!r}"
    for name in METRICS:
        value = metrics.get(name)
        if value is not None and not _is_real(value):
            return f"has a bad metric {name!r} ({value!r})"
    return None


def record_problem(record: Any) -> str | None:
    """Why ``record`` (a parsed line) is not a usable record, or None.

    Checked: a JSON object whose checksum matches its content, with the identifying
    fields of their types, status ``ok`` with a metrics object whose values are numbers
    or null (``paper_time`` a number), or status ``failed`` with an error message.
    """
    if not isinstance(record, dict):
        return "is not a JSON object"
    checksum = record.get("checksum")
    if not isinstance(checksum, str):
        return "has no checksum"
    if checksum != record_checksum(record):
        return "does not match its checksum (edited or damaged)"
    return _identity_problem(record) or _outcome_problem(record)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _open_nofollow(path: Path, flags: int, mode: int = 0o644) -> int:
    try:
        return os.open(path, flags | _NOFOLLOW | _CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise LeaderboardError(f"{path} is a symbolic link; refusing to follow it "
                                   "(remove it, or choose another --out)") from None
        raise


def _append_lines(path: Path, lines: Iterable[bytes]) -> None:
    data = b"".join(line.rstrip(b"\n") + b"\n" for line in lines)
    if not data:
        return
    fd = _open_nofollow(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def write_file(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file renamed into place (a
    symbolic link at ``path`` is replaced, not followed).

    Raises
    ------
    RecordWriteError
        If the file cannot be written.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
    except OSError as exc:
        raise RecordWriteError(exc.errno, f"cannot write {path}: "
                                          f"{exc.strerror or exc}") from exc


@dataclass
class Scan:
    """The lines of a records file.

    Attributes
    ----------
    records : the usable records (the first of each key), in file order.
    lines : their raw lines, in the same order.
    damaged : ``(line number, raw line, what is wrong)`` for every other line.
    """

    records: list[dict[str, Any]] = field(default_factory=list)
    lines: list[bytes] = field(default_factory=list)
    damaged: list[tuple[int, bytes, str]] = field(default_factory=list)

    def messages(self, path: Path) -> list[str]:
        """One message per damaged line."""
        return [f"{path}: line {n} {why}; skipped" for n, _, why in self.damaged]


class RecordStore:
    """The append-only ``records.jsonl`` of a run (see the module docstring)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def scan(self) -> Scan:
        """Read and check every line (a missing file is empty)."""
        scan = Scan()
        try:
            fd = _open_nofollow(self.path, os.O_RDONLY)
        except FileNotFoundError:
            return scan
        with os.fdopen(fd, "rb") as f:
            data = f.read()
        lines = data.split(b"\n")
        tail = lines.pop()  # after the last newline: b"" unless truncated
        seen: set[tuple] = set()
        for number, raw in enumerate(lines, start=1):
            if not raw.strip():
                continue
            try:
                record = json.loads(raw)
            except ValueError:
                scan.damaged.append((number, raw, "is not JSON"))
                continue
            problem = record_problem(record)
            if problem is not None:
                scan.damaged.append((number, raw, problem))
                continue
            key = record_key(record)
            if key in seen:
                scan.damaged.append((number, raw, f"repeats the recorded episode {key}"))
                continue
            seen.add(key)
            scan.records.append(record)
            scan.lines.append(raw)
        if tail.strip():
            scan.damaged.append((len(lines) + 1, tail, f"is truncated ({len(tail)} bytes "
                                 "without a newline: the run was killed while writing)"))
        return scan

    def load(self) -> tuple[list[dict[str, Any]], list[str]]:
        """The usable records, and a message per skipped line."""
        scan = self.scan()
        return scan.records, scan.messages(self.path)

    def rewrite(self, keep: Sequence[bytes], aside: Mapping[str, Sequence[bytes]]) -> None:
        """Keep only the lines ``keep``; the lines of ``aside[suffix]`` are appended to
        ``records.jsonl<suffix>`` first (and ``fsync``'ed), so that no line is lost if
        the run is killed in between. The new file replaces the old by a rename."""
        self.close()
        for suffix, lines in aside.items():
            _append_lines(self.path.with_name(self.path.name + suffix), lines)
        write_file(self.path, b"".join(line + b"\n" for line in keep))
        _fsync_dir(self.path.parent)

    def _write_all(self, fd: int, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]

    def append(self, record: Mapping[str, Any]) -> dict[str, Any]:
        """Append one record with its checksum (one write of the whole line, then
        fsync); returns the record as written.

        Raises
        ------
        RecordWriteError
            If the line cannot be written; the file is cut back to its previous length.
        """
        record = json_safe(dict(record))
        record.pop("checksum", None)
        record["checksum"] = record_checksum(record)
        line = (_dumps(record) + "\n").encode()
        try:
            if self._fd is None:
                created = not self.path.exists()
                self._fd = _open_nofollow(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
                if created:
                    _fsync_dir(self.path.parent)
            size = os.fstat(self._fd).st_size
        except OSError as exc:
            raise RecordWriteError(exc.errno, f"cannot write {self.path}: "
                                              f"{exc.strerror or exc}") from exc
        try:
            self._write_all(self._fd, line)
            os.fsync(self._fd)
        except OSError as exc:
            try:
                os.ftruncate(self._fd, size)
                os.fsync(self._fd)
            except OSError:
                pass
            raise RecordWriteError(exc.errno, f"cannot write {self.path}: "
                                              f"{exc.strerror or exc}") from exc
        return record

    def close(self) -> None:
        """Close the file."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputLock:
    """The one-writer lock of an output directory (see the module docstring)."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.path = Path(directory) / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> str | None:
        """Take the lock; returns a message if the lock of a dead process was taken over.

        Raises
        ------
        LeaderboardError
            If another live process holds it.
        """
        fd = _open_nofollow(self.path, os.O_RDWR | os.O_CREAT)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise LeaderboardError(f"{self.path.parent} is being written by another "
                                   f"swarm-leaderboard run (pid {holder.split()[0]}; lock "
                                   f"{self.path}: {holder}); wait for it to finish, or "
                                   "choose another --out") from None
        except OSError as exc:
            os.close(fd)
            raise LeaderboardError(f"cannot lock {self.path}: {exc.strerror or exc}"
                                   ) from None
        previous = os.pread(fd, 200, 0).decode(errors="replace").strip()
        message = None
        if previous:
            pid = previous.split()[0]
            alive = pid.isdigit() and _pid_alive(int(pid))
            message = (f"took over the lock {self.path} left by pid {pid}, which "
                       f"{'no longer holds it' if alive else 'is no longer running'}")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()} "
                      f"{time.strftime('%Y-%m-%dT%H:%M:%S')}\n".encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return message

    def release(self) -> None:
        """Empty the lock file (a clean end) and release the lock."""
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)
        except OSError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None
