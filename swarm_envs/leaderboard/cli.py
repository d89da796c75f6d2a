"""``swarm-leaderboard``: the command line of ``runner.run``."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from swarm_envs.leaderboard import processes
from swarm_envs.leaderboard.errors import LeaderboardError, RecordWriteError
from swarm_envs.leaderboard.outputs import summary_markdown
from swarm_envs.leaderboard.registry import ENTRY_POINT_GROUP, registered_policies
from swarm_envs.leaderboard.runner import run
from swarm_envs.leaderboard.sandbox import Limits
from swarm_envs.leaderboard.seeds import SALT_VARIABLE
from swarm_envs.leaderboard.suites import SUITES


def _list_text() -> str:
    lines = ["Suites:"]
    for s in SUITES.values():
        if s.hidden:
            continue
        lines.append(f"  {s.name} (version {s.version}, hash {s.hash}): {s.description}; "
                     f"dev seeds {list(s.dev_seeds)}")
        for c in s.configs:
            args = ", ".join(f"{k}={v}" for k, v in c.env_arguments().items())
            lines.append(f"    {c.id:<22} {c.hash}  {c.scenario}({args})")
    lines.append(f"Registered policies (entry points {ENTRY_POINT_GROUP!r}):")
    for name, p in registered_policies().items():
        if p.error or p.conflicts:
            why = p.error or f"registered by {', '.join(p.conflicts)}"
            lines.append(f"  {name:<16} [unusable: {why}]")
            continue
        avail = "" if p.available else f"  [not installed: {p.missing_hint}]"
        origin = "" if p.builtin else f" ({p.source}, sandboxed)"
        lines.append(f"  {name:<16} tracks {', '.join(p.tracks)}: {p.description}"
                     f"{origin}{avail}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm-leaderboard`` argument parser."""
    visible = [n for n, s in SUITES.items() if not s.hidden]
    limits = Limits()
    p = argparse.ArgumentParser(
        prog="swarm-leaderboard",
        description="Evaluate policies on a frozen swarm_envs suite and write records, "
                    "tables and plots. Submitted policies (module:callable, sb3:PATH) run "
                    "in processes of their own that see observations only; they still "
                    "run code as you: evaluate untrusted submissions in a container.")
    p.add_argument("--suite", default="quick", help=f"suite ({', '.join(visible)}; "
                   "default quick)")
    p.add_argument("--track", default="robots", help="level the policy controls: robots, "
                   "groups or both (default robots)")
    p.add_argument("--policy", action="append", dest="policies", metavar="[LABEL=]SPEC",
                   help="registered name (--list), module:callable (a factory called with "
                   "the EnvInfo) or sb3:PATH; repeatable; default every installed built-in "
                   "of the track")
    p.add_argument("--seeds", default="dev", help="dev (public) or test (from the salt)")
    p.add_argument("--salt", default=None, help="secret salt of the test seeds; '-' reads "
                   f"it from standard input (default ${SALT_VARIABLE})")
    p.add_argument("--n-seeds", type=int, default=None, help="number of seeds")
    p.add_argument("--out", default=None, help="output directory (default "
                   "leaderboard/<suite>-<track>-<seeds>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run "
                   "(skip the recorded episodes; rerun those whose checkpoint or module "
                   "changed)")
    p.add_argument("--retry-failed", action="store_true", help="with --resume, run the "
                   "episodes recorded as failed again")
    p.add_argument("--workers", type=int, default=None, help="local env worker processes "
                   "(default: the CPUs available)")
    p.add_argument("--step-timeout", type=float, default=limits.step_timeout,
                   metavar="S", help="seconds a policy may take for one call: its "
                   f"factory, reset or one step (default {limits.step_timeout:g})")
    p.add_argument("--episode-timeout", type=float, default=limits.episode_timeout,
                   metavar="S", help="seconds one episode may take, env included "
                   f"(default {limits.episode_timeout:g})")
    p.add_argument("--module-path", action="append", default=[], metavar="DIR",
                   help="directory searched for module:callable modules after the "
                   "installed packages (repeatable; '.' for the current directory, which "
                   "is not searched otherwise)")
    p.add_argument("--backend", default="local", choices=("local", "ray"))
    p.add_argument("--ray-address", default=None, help="address of a Ray cluster "
                   "(default: start a local instance on 127.0.0.1)")
    p.add_argument("--progress", default="auto", choices=("auto", "bar", "lines", "none"))
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--list", action="store_true", help="list suites and policies and exit")
    p.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    return p


def _salt(value: str | None, seed_set: str) -> str | None:
    """The salt of ``--salt`` (``-``: a line of standard input)."""
    if value == "-":
        return sys.stdin.readline().rstrip("\r\n")
    if value is not None and seed_set == "test":
        print("warning: a salt on the command line is visible to every process of this "
              "user (ps, /proc/PID/cmdline), submitted policies included; pass it with "
              f"--salt - (standard input) or in ${SALT_VARIABLE}", file=sys.stderr)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """The ``swarm-leaderboard`` console script; returns the exit status (0 when every
    episode is recorded, 1 when some are not (``--resume`` continues) or the records
    could not be written, 2 for bad arguments, 130 when interrupted)."""
    args = build_parser().parse_args(argv)
    try:
        if args.list:
            print(_list_text())
            return 0
        salt = _salt(args.salt, args.seeds)
        if args.seeds == "test":
            # the salt is in this process's memory and environment: make them unreadable
            # to other (non-root) processes of this user (/proc/PID/environ, /mem)
            processes.hide_memory()
        result = run(args.suite, args.track, args.policies, seeds=args.seeds, salt=salt,
                     n_seeds=args.n_seeds, out=args.out, resume=args.resume,
                     retry_failed=args.retry_failed, workers=args.workers,
                     backend=args.backend, ray_address=args.ray_address,
                     limits=Limits(args.step_timeout, args.episode_timeout),
                     module_path=args.module_path, progress=args.progress,
                     plots=not args.no_plots, max_episodes=args.stop_after)
    except LeaderboardError as exc:
        print(f"swarm-leaderboard: error: {exc}", file=sys.stderr)
        return 2
    except RecordWriteError as exc:
        print(f"swarm-leaderboard: error: {exc.strerror}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    try:
        if result.board is not None:
            print(summary_markdown(result.board))
        print(f"{result.n_new} episodes run, {result.n_skipped} resumed, {result.n_failed} "
              f"failed; {result.wall_time:.1f} s; wrote "
              + ", ".join(str(p) for p in result.outputs), flush=True)
    except BrokenPipeError:  # e.g. piped into head; the files are written
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    if not result.complete:
        print("incomplete: run again with --resume to finish", file=sys.stderr)
    return 0 if result.complete else 1
