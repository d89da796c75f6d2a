"""A leaderboard run in three steps: ``plan`` (check the arguments, list the episodes),
``execute`` (play the episodes not yet recorded, appending each record as it comes) and
``report`` (statistics, tables, plots); ``run`` does all three on a locked output
directory.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from swarm_envs.leaderboard.episodes import EpisodeTask, record_key
from swarm_envs.leaderboard.errors import LeaderboardError, RecordWriteError
from swarm_envs.leaderboard.execution import LocalPool, Progress, default_workers, execute_ray
from swarm_envs.leaderboard.outputs import to_markdown, write_plots
from swarm_envs.leaderboard.policies import (
    REFERENCE_POLICY,
    SB3_POLICY,
    PolicySpec,
    parse_policy,
)
from swarm_envs.leaderboard.records import (
    DAMAGED_SUFFIX,
    RECORDS_FILE,
    SUPERSEDED_SUFFIX,
    OutputLock,
    RecordStore,
    write_file,
)
from swarm_envs.leaderboard.registry import (
    BUILTIN_POLICIES,
    ResolvedPolicy,
    default_policies,
    resolve_policies,
)
from swarm_envs.leaderboard.sandbox import Limits
from swarm_envs.leaderboard.seeds import select_seeds
from swarm_envs.leaderboard.statistics import compute_leaderboard
from swarm_envs.leaderboard.suites import TRACKS, Suite, get_suite


@dataclass(frozen=True)
class Plan:
    """The checked arguments of a run and its episodes.

    Attributes
    ----------
    suite, track, seed_set : what is evaluated.
    seeds : the seeds (each task carries its own; workers never see this list).
    policies : the checked policies, the reference first if it was added.
    tasks : one per (config, policy, seed).
    notes : notes and warnings about the arguments (``"note: ..."``, ``"warning: ..."``).
    """

    suite: Suite
    track: str
    seed_set: str
    seeds: list[int]
    policies: list[ResolvedPolicy]
    tasks: list[EpisodeTask]
    notes: list[str] = field(default_factory=list)

    @property
    def labels(self) -> list[str]:
        return [p.spec.label for p in self.policies]


def _module_path(module_path: Iterable[str | os.PathLike]) -> tuple[str, ...]:
    out = []
    for entry in module_path:
        path = Path(entry).expanduser()
        if not path.is_dir():
            raise LeaderboardError(f"--module-path {str(entry)!r} is not a directory")
        out.append(str(path.resolve()))
    return tuple(out)


def plan(suite: str | Suite = "quick", track: str = "robots",
         policies: Sequence[str | PolicySpec] | None = None, *, seeds: str = "dev",
         salt: str | None = None, n_seeds: int | None = None,
         module_path: Iterable[str | os.PathLike] = (), limits: Limits | None = None) -> Plan:
    """Check the arguments and list the episodes (no episode runs here).

    ``module:callable`` modules and checkpoints are loaded once, in a probe process, to
    check them; ``module_path`` directories are searched for modules after the installed
    packages (the current directory only if listed).

    Raises
    ------
    LeaderboardError
        For an unknown suite, track or seed set, a bad or unloadable policy, a missing
        checkpoint, test seeds without a salt, a bad seed count or module path.
    """
    notes: list[str] = []
    suite = get_suite(suite)
    if track not in TRACKS:
        raise LeaderboardError(f"unknown track {track!r}; valid: {', '.join(TRACKS)}")
    limits = Limits() if limits is None else limits
    seed_list, sid = select_seeds(suite, seeds, salt, n_seeds, notes)
    paths = _module_path(module_path)
    if policies is None or len(policies) == 0:
        specs = default_policies(track, notes)
    else:
        specs = [p if isinstance(p, PolicySpec) else parse_policy(p) for p in policies]
    labels = [s.label for s in specs]
    dupes = sorted({x for x in labels if labels.count(x) > 1})
    if dupes:
        raise LeaderboardError(f"policy label(s) {dupes} given twice; name them with "
                               "LABEL=SPEC")
    reference = PolicySpec(REFERENCE_POLICY, "registered", REFERENCE_POLICY)
    if REFERENCE_POLICY not in labels:
        specs.insert(0, reference)
        notes.append(f"note: added {REFERENCE_POLICY!r}: the score is normalised by it")
    elif specs[labels.index(REFERENCE_POLICY)] != reference:
        raise LeaderboardError(f"the label {REFERENCE_POLICY!r} names the reference baseline "
                               "that scores are normalised by; give this policy another "
                               "label (LABEL=SPEC)")
    resolved = resolve_policies(specs, track, paths, limits.step_timeout)
    if not BUILTIN_POLICIES.get(REFERENCE_POLICY):  # pragma: no cover - a broken install
        raise LeaderboardError(f"the reference {REFERENCE_POLICY!r} is not registered by "
                               "swarm_envs: reinstall the package")
    tasks = [EpisodeTask(suite.name, suite.version, c.id, c.scenario, c.env_arguments(),
                         c.hash, track, p.spec, seeds, int(seed), sid, p.factory,
                         p.in_process, p.sha256, p.source, paths)
             for c in suite.configs for p in resolved for seed in seed_list]
    return Plan(suite, track, seeds, seed_list, resolved, tasks, notes)


# ------------------------------------------------------------------- the records


def _stale(record: Mapping[str, Any], task: EpisodeTask) -> bool:
    """The record was made by another checkpoint, module or spec than the task names."""
    spec = task.policy
    expected = spec.spec if spec.kind != "sb3" else f"sb3:{Path(spec.target).name}"
    return (record.get("policy_sha256") != task.policy_sha256
            or record.get("policy_spec") != expected)


@dataclass
class Prepared:
    """What ``prepare`` found: the tasks left, the records kept, and messages."""

    todo: list[EpisodeTask]
    existing: list[dict[str, Any]]
    n_skipped: int
    messages: list[str]
    problems: list[str]


def prepare(store: RecordStore, the_plan: Plan, resume: bool, retry_failed: bool
            ) -> Prepared:
    """Read the records file and decide what to run.

    Without ``resume`` a non-empty file is an error, unless it holds exactly this plan's
    episodes, current and undamaged (then nothing runs and the tables are rebuilt). With
    ``resume``, damaged lines go to ``records.jsonl.damaged``, and records made by a
    checkpoint or module that has changed since (and, with ``retry_failed``, failed
    ones) to ``records.jsonl.superseded``; their episodes run again.
    """
    import swarm_envs

    scan = store.scan()
    tasks = {t.key: t for t in the_plan.tasks}
    messages: list[str] = []
    if not resume and (scan.records or scan.damaged):
        current = [r for r in scan.records if record_key(r) in tasks
                   and not _stale(r, tasks[record_key(r)])
                   and r.get("package_version") == swarm_envs.__version__]
        if scan.damaged or len(scan.records) != len(tasks) or len(current) != len(tasks):
            raise LeaderboardError(f"{store.path} already holds records; pass --resume to "
                                   "continue that run, or choose another --out")
        # Running the same command again (the README's first one) shows the finished
        # table instead of failing; nothing is rerun or overwritten.
        messages.append(f"note: {store.path} already holds all {len(tasks)} episodes of "
                        "this plan; showing them (choose another --out, or delete it, to "
                        "run again)")
        resume = retry_failed = False
    keep_lines, kept, superseded = [], [], []
    stale_labels: set[str] = set()
    n_failed = 0
    for record, line in zip(scan.records, scan.lines, strict=True):
        task = tasks.get(record_key(record))
        if resume and task is not None and _stale(record, task):
            superseded.append(line)
            stale_labels.add(task.policy.label)
        elif resume and retry_failed and task is not None and record["status"] != "ok":
            superseded.append(line)
            n_failed += 1
        else:
            keep_lines.append(line)
            kept.append(record)
    problems = scan.messages(store.path)
    if resume and (scan.damaged or superseded):
        store.rewrite(keep_lines, {DAMAGED_SUFFIX: [raw for _, raw, _ in scan.damaged],
                                   SUPERSEDED_SUFFIX: superseded})
        messages += [f"warning: {p} (moved to {RECORDS_FILE}{DAMAGED_SUFFIX})"
                     for p in problems]
        for label in sorted(stale_labels):
            messages.append(f"note: policy {label!r}: its checkpoint, module or spec changed "
                            "since it was recorded; its episodes run again (the old "
                            f"records are in {RECORDS_FILE}{SUPERSEDED_SUFFIX})")
        if n_failed:
            messages.append(f"note: --retry-failed: {n_failed} failed episodes run again "
                            f"(the old records are in {RECORDS_FILE}{SUPERSEDED_SUFFIX})")
    done = {record_key(r) for r in kept}
    todo = [t for t in the_plan.tasks if t.key not in done]
    n_skipped = len(the_plan.tasks) - len(todo)
    if n_skipped and resume:
        messages.append(f"resume: {n_skipped} of {len(the_plan.tasks)} episodes already "
                        "recorded")
    return Prepared(todo, kept, n_skipped, messages, problems)


# ------------------------------------------------------------------- execution


@dataclass(frozen=True)
class Execution:
    """How episodes run: ``workers`` local env worker processes, or Ray tasks."""

    workers: int = 1
    backend: str = "local"
    ray_address: str | None = None
    limits: Limits = field(default_factory=Limits)
    progress: str = "auto"


def execution_settings(workers: int | None, backend: str, ray_address: str | None,
                       limits: Limits | None, progress: str) -> Execution:
    """Check the execution arguments (before any work).

    Raises
    ------
    LeaderboardError
        For an unknown backend or progress mode, Ray not installed, a worker count
        below 1, or a time limit that is not a positive number of seconds.
    """
    if backend not in ("local", "ray"):
        raise LeaderboardError(f"unknown backend {backend!r}; valid: local, ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise LeaderboardError("--backend ray needs Ray: pip install "
                                   "'swarm_envs[ray]'") from exc
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or int(workers) < 1:
        raise LeaderboardError(f"--workers must be >= 1, got {workers!r}")
    if progress not in ("auto", "bar", "lines", "none"):
        raise LeaderboardError(f"unknown progress mode {progress!r}")
    limits = Limits() if limits is None else limits
    for name, value in (("--step-timeout", limits.step_timeout),
                        ("--episode-timeout", limits.episode_timeout)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                0 < value < float("inf")):
            raise LeaderboardError(f"{name} must be a positive number of seconds, got "
                                   f"{value!r}")
    return Execution(int(workers), backend, ray_address, limits, progress)


def execute(tasks: Sequence[EpisodeTask], store: RecordStore, settings: Execution,
            log: TextIO) -> list[dict[str, Any]]:
    """Play the tasks, appending each record to ``store`` as it comes; the new records.

    Raises
    ------
    KeyboardInterrupt
        After stopping every worker, with what was recorded intact.
    RecordWriteError
        If a record cannot be written: the run stops at once.
    """
    sb3 = any(t.policy.kind == "sb3" for t in tasks)
    preload = [SB3_POLICY.partition(":")[0]] if sb3 else []
    bar = Progress(len(tasks), settings.progress, log)
    new: list[dict[str, Any]] = []
    if settings.backend == "ray":
        results = execute_ray(tasks, settings.ray_address, settings.limits)
    else:
        results = LocalPool(min(settings.workers, max(1, len(tasks))), settings.limits,
                            preload).run(tasks)
    try:
        for task, record in results:
            new.append(store.append(record))
            bar.update(task, record)
    except KeyboardInterrupt:
        results.close()
        bar.close()
        print(f"interrupted: {len(new)} new episodes recorded in {store.path}; run again "
              "with --resume to continue", file=log)
        raise
    except RecordWriteError as exc:
        results.close()
        raise RecordWriteError(exc.errno, f"{exc.strerror}; the run stopped: the "
                               f"{len(new)} episodes recorded before are intact in "
                               f"{store.path}; make room and run again with --resume"
                               ) from exc
    finally:
        results.close()
        bar.close()
        store.close()
    return new


# ------------------------------------------------------------------- report


def consistency_warnings(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Records of one evaluation made with different package versions or scenario
    defaults (a resumed run after an upgrade)."""
    out = []
    versions = sorted({str(r.get("package_version")) for r in records})
    if len(versions) > 1:
        out.append(f"warning: the records come from package versions {versions}")
    prints: dict[str, set[str]] = {}
    for r in records:
        if r.get("scenario_fingerprint"):
            prints.setdefault(r["config_id"], set()).add(r["scenario_fingerprint"])
    changed = sorted(c for c, fp in prints.items() if len(fp) > 1)
    if changed:
        out.append(f"warning: the scenario defaults changed between records of {changed} "
                   "(same config, different resolved parameters); rerun them in a fresh "
                   "--out")
    return out


def report(the_plan: Plan, records: Sequence[Mapping[str, Any]], out_dir: Path,
           plots: bool, log: TextIO) -> tuple[dict[str, Any] | None, list[Path]]:
    """The leaderboard of the plan's records, written as ``leaderboard.md``,
    ``leaderboard.json`` and (``plots``) the PNG plots; returns it and the files."""
    for message in consistency_warnings(records):
        print(message, file=log)
    if not records:
        return None, []
    board = compute_leaderboard(records, the_plan.suite, the_plan.track, the_plan.labels,
                                the_plan.seeds, the_plan.seed_set)
    board["complete"] = len(records) == len(the_plan.tasks)
    md, js = out_dir / "leaderboard.md", out_dir / "leaderboard.json"
    write_file(md, to_markdown(board).encode())
    write_file(js, (json.dumps(board, indent=1, sort_keys=False, allow_nan=False)
                    + "\n").encode())
    outputs = [md, js]
    if plots:
        try:
            outputs += write_plots(board, out_dir)
        except ImportError as exc:
            print(f"note: no plots ({exc}; pip install 'swarm_envs[leaderboard]')", file=log)
    return board, outputs


# ------------------------------------------------------------------- run


@dataclass
class RunResult:
    """What ``run`` did.

    Attributes
    ----------
    board : the leaderboard (``compute_leaderboard``), as written to leaderboard.json.
    records : the records of this evaluation (every task's, sorted by key).
    n_new : episodes run now; n_skipped : episodes already recorded (``--resume``).
    n_failed : records of this evaluation with status ``failed``.
    problems : messages about damaged lines of the records file.
    outputs : the files written.
    wall_time : seconds.
    complete : every task has a record.
    """

    board: dict[str, Any] | None
    records: list[dict[str, Any]]
    n_new: int
    n_skipped: int
    n_failed: int
    problems: list[str]
    outputs: list[Path]
    wall_time: float
    complete: bool


def output_directory(out: str | os.PathLike | None, the_plan: Plan) -> Path:
    """The output directory, created (default ``leaderboard/<suite>-<track>-<seeds>``).

    Raises
    ------
    LeaderboardError
        If it cannot be created, or its records file is a symbolic link.
    """
    out_dir = Path(out if out is not None else os.path.join(
        "leaderboard", f"{the_plan.suite.name}-{the_plan.track}-{the_plan.seed_set}"))
    if out_dir.exists() and not out_dir.is_dir():
        raise LeaderboardError(f"--out {str(out_dir)!r} exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LeaderboardError(f"cannot create the output directory {str(out_dir)!r} "
                               f"(--out): {exc.strerror or exc}") from exc
    if (out_dir / RECORDS_FILE).is_symlink():
        raise LeaderboardError(f"{out_dir / RECORDS_FILE} is a symbolic link; refusing to "
                               "follow it (remove it, or choose another --out)")
    return out_dir


def run(suite: str | Suite = "quick", track: str = "robots",
        policies: Sequence[str | PolicySpec] | None = None, *, seeds: str = "dev",
        salt: str | None = None, n_seeds: int | None = None,
        out: str | os.PathLike | None = None, resume: bool = False,
        retry_failed: bool = False, workers: int | None = None, backend: str = "local",
        ray_address: str | None = None, limits: Limits | None = None,
        module_path: Iterable[str | os.PathLike] = (), progress: str = "auto",
        plots: bool = True, max_episodes: int | None = None,
        log: TextIO | None = None) -> RunResult:
    """Evaluate policies on a suite and write the records, tables and plots.

    Parameters
    ----------
    suite : a suite name (``SUITES``) or a ``Suite``.
    track : ``"robots"``, ``"groups"`` or ``"both"``.
    policies : ``--policy`` values or ``PolicySpec``; default every built-in baseline
        defined on the track and installed (the hierarchical reference is always added).
    seeds : ``"dev"`` (the suite's public seeds) or ``"test"`` (derived from ``salt``).
    salt : the test-seed salt (default ``$SWARM_LEADERBOARD_SALT``).
    n_seeds : use this many seeds (default: as many as the suite's dev seeds).
    out : output directory (default ``leaderboard/<suite>-<track>-<seeds>``).
    resume : continue from an existing ``records.jsonl`` (skip recorded episodes, rerun
        those whose checkpoint or module changed); without it an existing non-empty
        records file is an error.
    retry_failed : with ``resume``, run the episodes recorded ``failed`` again.
    workers : local env worker processes (default: the CPUs available).
    backend : ``"local"`` or ``"ray"``.
    ray_address : ``ray.init(address=...)`` (default: a local Ray instance on 127.0.0.1,
        or the one already initialised).
    limits : the time limits per policy call and per episode (``Limits()``: 60 s, 1800 s).
    module_path : directories searched for ``module:callable`` modules after the
        installed packages.
    progress : ``"auto"`` (a bar on a terminal, lines otherwise), ``"bar"``, ``"lines"``,
        ``"none"``.
    plots : write the PNG plots.
    max_episodes : stop after this many new episodes (as if killed; for tests).
    log : where progress and notes go (default stderr).

    Raises
    ------
    LeaderboardError
        For bad arguments, or an output directory another run is writing to, before any
        episode runs.
    RecordWriteError
        If the records cannot be written (the run stops; what was recorded is intact).
    """
    log = sys.stderr if log is None else log
    t0 = time.perf_counter()
    settings = execution_settings(workers, backend, ray_address, limits, progress)
    the_plan = plan(suite, track, policies, seeds=seeds, salt=salt, n_seeds=n_seeds,
                    module_path=module_path, limits=settings.limits)
    out_dir = output_directory(out, the_plan)
    lock = OutputLock(out_dir)
    taken = lock.acquire()
    try:
        store = RecordStore(out_dir / RECORDS_FILE)
        prepared = prepare(store, the_plan, resume, retry_failed)
        for message in the_plan.notes + ([f"note: {taken}"] if taken else []) + \
                prepared.messages:
            print(message, file=log)
        todo = prepared.todo
        if max_episodes is not None:
            todo = todo[: int(max_episodes)]
        new = execute(todo, store, settings, log) if todo else []
        keys = {t.key for t in the_plan.tasks}
        records = sorted((r for r in prepared.existing + new if record_key(r) in keys),
                         key=lambda r: [str(x) for x in record_key(r)])
        board, outputs = report(the_plan, records, out_dir, plots, log)
    finally:
        lock.release()
    return RunResult(board, records, len(new), prepared.n_skipped,
                     sum(r["status"] != "ok" for r in records), prepared.problems,
                     [store.path] + outputs, time.perf_counter() - t0,
                     len(records) == len(the_plan.tasks))

