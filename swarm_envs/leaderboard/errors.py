"""The leaderboard's two errors: a bad argument, found before any episode runs, and a
records file that cannot be written, which stops a run."""

from __future__ import annotations


class LeaderboardError(ValueError):
    """A bad argument (suite, track, policy, seeds, limits, output directory), raised
    before any episode runs (``swarm-leaderboard`` exits with status 2)."""


class RecordWriteError(OSError):
    """``records.jsonl`` could not be written (a full disk, a removed directory, ...).

    The run stops at once; every record written before is intact (a partly written line
    is cut off again), and ``--resume`` plays the unrecorded episodes
    (``swarm-leaderboard`` exits with status 1)."""
