"""The leaderboard benchmark: frozen suites, seeds, sandboxed policies, records,
statistics and outputs.

``swarm-leaderboard`` (``main``) or ``run(...)`` evaluates policies on a versioned, frozen
suite of scenario configurations, one full PettingZoo episode per (configuration, policy,
seed), and writes

- ``records.jsonl``: one JSON line per finished episode, with a checksum (append-only,
  fsync'ed, resumable with ``--resume``; the output directory is locked for one writer);
- ``leaderboard.md`` and ``leaderboard.json``: per configuration and policy the mean and
  the interquartile mean (IQM) of every metric with 95 % bootstrap intervals, a score
  normalised by the hierarchical baseline, and an overall ranking;
- ``paper_time.png``, ``score.png``, ``metrics.png`` (matplotlib).

Tracks (``TRACKS``) say which level the evaluated policy controls: ``robots``, ``groups``
or ``both``; the other level is scripted by the simulation (the paper's eq. (5)-(7)
group avoidance, or eq. (4) robots following their ellipse).

Policies (``--policy``, repeatable; ``LABEL=SPEC`` names one in the tables):

- a name registered in the ``swarm_envs.policies`` entry-point group (``registry``):
  this package's baselines ``hierarchical``, ``local_repulsion``, ``straight_groups``,
  ``orca`` (needs ``pyrvo``), ``random``, or another distribution's;
- ``module:callable``: a factory called as ``factory(info)`` with an ``EnvInfo`` (the
  spaces, agent names, layouts and the scenario's configuration; no env, no sim), once
  per episode, returning a policy;
- ``sb3:PATH``: a stable-baselines3 checkpoint (``baselines.sb3.SB3Policy``).

A policy is a callable ``policy(observations: dict[str, np.ndarray]) -> dict[str,
np.ndarray]`` with an optional ``reset(seed)``, or an object with a batched ``act(obs:
np.ndarray) -> np.ndarray`` over the agents of one kind, or a dict ``{"robot": p,
"group": q}`` of those (for the ``both`` track).

Episodes run in env worker processes (``--workers N``), or as Ray tasks (``--backend
ray``). Every policy but this package's own baselines plays from a process of its own,
one per episode, that sees only its observations and spaces and that can crash, hang or
exit without touching the run: per-call and per-episode time limits, failures recorded
with their reason (``sandbox``, ``episodes``). A record is a deterministic function of
(configuration, seed, policy), apart from ``wall_time``.

Modules: ``suites``, ``seeds``, ``policies`` (the protocol and ``EnvInfo``), ``registry``
(entry points and checks), ``sandbox`` (the policy process), ``episodes`` (one episode,
the env worker), ``execution`` (local pool, Ray), ``records`` (file, lock, checksums),
``statistics``, ``outputs``, ``runner`` (plan, execute, report, run), ``cli``.
"""

from swarm_envs.leaderboard.canonical import json_safe
from swarm_envs.leaderboard.cli import build_parser, main
from swarm_envs.leaderboard.episodes import (
    EpisodeTask,
    record_key,
    run_episode,
    scenario_fingerprint,
)
from swarm_envs.leaderboard.errors import LeaderboardError, RecordWriteError
from swarm_envs.leaderboard.outputs import summary_markdown, to_markdown, write_plots
from swarm_envs.leaderboard.policies import (
    REFERENCE_POLICY,
    EnvInfo,
    ObserverConfig,
    PolicySpec,
    RandomPolicy,
    SimConfig,
    as_dict_policy,
    parse_policy,
)
from swarm_envs.leaderboard.records import (
    RECORDS_FILE,
    OutputLock,
    RecordStore,
    record_checksum,
    record_problem,
)
from swarm_envs.leaderboard.registry import (
    BUILTIN_POLICIES,
    ENTRY_POINT_GROUP,
    RegisteredPolicy,
    registered_policies,
)
from swarm_envs.leaderboard.runner import Plan, RunResult, plan, run
from swarm_envs.leaderboard.sandbox import Limits
from swarm_envs.leaderboard.seeds import SALT_VARIABLE, dev_seeds, salt_id, test_seeds
from swarm_envs.leaderboard.statistics import (
    CONFIDENCE,
    METRICS,
    N_RESAMPLES,
    PRIMARY_METRIC,
    bootstrap_ci,
    compute_leaderboard,
    iqm,
    ratio_ci,
)
from swarm_envs.leaderboard.suites import (
    SUITES,
    TEST_SEED_OFFSET,
    TEST_SUITE,
    TRACKS,
    ScenarioConfig,
    Suite,
    config_hash,
    get_suite,
)

__all__ = [
    "BUILTIN_POLICIES",
    "CONFIDENCE",
    "ENTRY_POINT_GROUP",
    "METRICS",
    "N_RESAMPLES",
    "PRIMARY_METRIC",
    "RECORDS_FILE",
    "REFERENCE_POLICY",
    "SALT_VARIABLE",
    "SUITES",
    "TEST_SEED_OFFSET",
    "TEST_SUITE",
    "TRACKS",
    "EnvInfo",
    "EpisodeTask",
    "LeaderboardError",
    "Limits",
    "ObserverConfig",
    "OutputLock",
    "Plan",
    "PolicySpec",
    "RandomPolicy",
    "RecordStore",
    "RecordWriteError",
    "RegisteredPolicy",
    "RunResult",
    "ScenarioConfig",
    "SimConfig",
    "Suite",
    "as_dict_policy",
    "bootstrap_ci",
    "build_parser",
    "compute_leaderboard",
    "config_hash",
    "dev_seeds",
    "get_suite",
    "iqm",
    "json_safe",
    "main",
    "parse_policy",
    "plan",
    "ratio_ci",
    "record_checksum",
    "record_key",
    "record_problem",
    "registered_policies",
    "run",
    "run_episode",
    "salt_id",
    "scenario_fingerprint",
    "summary_markdown",
    "test_seeds",
    "to_markdown",
    "write_plots",
]
