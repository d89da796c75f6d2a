"""Development seeds (public) and held-out test seeds (derived from a secret salt).

The salt stays in the process that plans the run: worker processes receive one episode
at a time with its seed, never the salt or the list of seeds (see ``runner``).
"""

from __future__ import annotations

import hashlib
import os

from swarm_envs.leaderboard.errors import LeaderboardError
from swarm_envs.leaderboard.suites import TEST_SEED_OFFSET, Suite

#: The environment variable a salt may come from (it is not passed on to workers).
SALT_VARIABLE = "SWARM_LEADERBOARD_SALT"


def dev_seeds(suite: Suite, n: int | None = None) -> list[int]:
    """The suite's public development seeds (the first ``n`` of them)."""
    seeds = list(suite.dev_seeds)
    return seeds if n is None else seeds[:n]


def test_seeds(suite: Suite, salt: str, n: int | None = None) -> list[int]:
    """Held-out test seeds derived from a secret salt.

    ``seed_i = 2**32 + int(sha256("swarm_envs-leaderboard|<suite>|<version>|<salt>|<i>")
    [:6 bytes])``: deterministic in (suite, version, salt, i), different for every salt,
    and never one of the development seeds (which are below 2**32).

    Parameters
    ----------
    suite : the suite.
    salt : a non-empty secret string.
    n : how many (default: as many as the suite's development seeds).
    """
    if not isinstance(salt, str) or not salt:
        raise LeaderboardError(f"test seeds need a non-empty salt (--salt S, --salt - to "
                               f"read it from standard input, or the {SALT_VARIABLE} "
                               "environment variable)")
    n = len(suite.dev_seeds) if n is None else int(n)
    out = []
    for i in range(n):
        text = f"swarm_envs-leaderboard|{suite.name}|{suite.version}|{salt}|{i}"
        digest = hashlib.sha256(text.encode()).digest()
        out.append(TEST_SEED_OFFSET + int.from_bytes(digest[:6], "big"))
    return out


test_seeds.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def salt_id(salt: str) -> str:
    """8 hex digits naming a salt in the records without revealing it."""
    return hashlib.sha256(f"salt|{salt}".encode()).hexdigest()[:8]


def select_seeds(suite: Suite, seed_set: str, salt: str | None, n_seeds: int | None,
                 notes: list[str]) -> tuple[list[int], str | None]:
    """The seeds of a run and the salt's id (None for development seeds).

    ``salt`` None reads ``$SWARM_LEADERBOARD_SALT`` for test seeds. A salt given with
    development seeds, and more development seeds asked for than the suite has, are
    noted in ``notes`` (they change nothing).

    Raises
    ------
    LeaderboardError
        For an unknown seed set, a count below 1, or test seeds without a salt.
    """
    if n_seeds is not None and (isinstance(n_seeds, bool) or int(n_seeds) < 1):
        raise LeaderboardError(f"--n-seeds must be >= 1, got {n_seeds!r}")
    if seed_set == "dev":
        if salt is not None:
            notes.append("warning: --salt is ignored with development seeds (--seeds dev); "
                         "it selects the held-out seeds of --seeds test")
        if n_seeds is not None and int(n_seeds) > len(suite.dev_seeds):
            notes.append(f"warning: --n-seeds {n_seeds}: suite {suite.name!r} has "
                         f"{len(suite.dev_seeds)} development seeds; running those "
                         f"{len(suite.dev_seeds)} (--seeds test derives any number)")
        return dev_seeds(suite, n_seeds), None
    if seed_set == "test":
        if salt is None:
            salt = os.environ.get(SALT_VARIABLE)
        return test_seeds(suite, salt or "", n_seeds), salt_id(salt or "")
    raise LeaderboardError(f"unknown seed set {seed_set!r}; valid: dev, test")
