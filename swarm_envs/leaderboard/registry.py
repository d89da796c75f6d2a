"""Policies by name: the ``swarm_envs.policies`` entry-point group, and the checks that
a policy loads, made in a separate process before any episode runs.

A distribution registers a policy with an entry point whose object is a plain mapping::

    # pyproject.toml of my_pkg
    [project.entry-points."swarm_envs.policies"]
    seeker = "my_pkg.registration:seeker"

    # my_pkg/registration.py (imports nothing)
    seeker = {"factory": "my_pkg.policies:make_policy",   # called as factory(info)
              "tracks": ["robots"],                       # default: all three
              "description": "robots straight to their goals",
              "requires": [],                             # modules that must be installed
              "install_hint": ""}                         # shown when one is missing

This package registers its baselines the same way (``baselines/registry.py``). The
mappings are read by a probe process (a clean interpreter, see ``processes``), so the
process that plans and records a run imports no policy code: not the baselines, not a
submitted module, not a checkpoint. The probe also reports each factory's module file,
whose SHA-256 the records carry. Policies registered by ``swarm_envs`` itself (the
built-ins) run in the env worker; every other policy runs sandboxed (``sandbox``).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import socket
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from swarm_envs.leaderboard import processes
from swarm_envs.leaderboard.errors import LeaderboardError
from swarm_envs.leaderboard.policies import SB3_POLICY, PolicySpec, load_object
from swarm_envs.leaderboard.suites import TRACKS

#: The entry-point group of the policies.
ENTRY_POINT_GROUP = "swarm_envs.policies"

#: The distribution whose registered policies are the built-ins (trusted, run in the env
#: worker, the default set of a run).
BUILTIN_DISTRIBUTION = "swarm_envs"

#: Seconds a probe process may take to start (import swarm_envs) before it answers.
PROBE_STARTUP = 120.0


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class RegisteredPolicy:
    """An entry of the ``swarm_envs.policies`` group.

    Attributes
    ----------
    name : the entry point's name (the ``--policy`` value).
    factory : ``module:callable``, called as ``factory(info)`` in the episode's process.
    tracks : the tracks the policy has a meaning on.
    description : one line for ``--list``.
    available : every module of ``requires`` is installed.
    missing_hint : how to install what is missing.
    distribution, version : the distribution that registers it.
    sha256 : SHA-256 of the factory's module file (None if it was not found).
    error : why the entry could not be read (None if it could).
    conflicts : other distributions registering the same name (the name is unusable).
    """

    name: str
    factory: str
    tracks: tuple[str, ...]
    description: str
    available: bool
    missing_hint: str
    distribution: str | None
    version: str | None
    sha256: str | None
    error: str | None = None
    conflicts: tuple[str, ...] = ()

    @property
    def builtin(self) -> bool:
        """Registered by swarm_envs itself."""
        return self.distribution == BUILTIN_DISTRIBUTION

    @property
    def source(self) -> str:
        """``"<distribution> <version>"``, what the records carry."""
        return f"{self.distribution} {self.version}"


@dataclass(frozen=True)
class ResolvedPolicy:
    """A checked ``--policy``: what to load, where it runs, and its file's hash.

    Attributes
    ----------
    spec : the parsed ``--policy``.
    factory : ``module:callable`` to call, or None for an SB3 checkpoint.
    in_process : run in the env worker (a built-in) rather than sandboxed.
    sha256 : SHA-256 of the factory's module file or of the checkpoint.
    source : what the records name as its origin (distribution and version, module, or
        checkpoint file name).
    """

    spec: PolicySpec
    factory: str | None
    in_process: bool
    sha256: str | None
    source: str


# ------------------------------------------------------------------------- the probe


def _read_entry(ep: Any) -> dict[str, Any]:
    dist = getattr(ep, "dist", None)
    item: dict[str, Any] = {"name": ep.name, "distribution": dist.name if dist else None,
                            "version": dist.version if dist else None}
    try:
        obj = ep.load()
        if not isinstance(obj, Mapping) or not isinstance(obj.get("factory"), str):
            raise TypeError(f"{ep.value} must be a mapping with a 'factory' "
                            "('module:callable'), got " + type(obj).__name__)
        factory = obj["factory"]
        module, sep, attr = factory.partition(":")
        if not sep or not module or not attr:
            raise ValueError(f"factory {factory!r} is not 'module:callable'")
        tracks = tuple(obj.get("tracks", TRACKS))
        bad = [t for t in tracks if t not in TRACKS]
        if bad or not tracks:
            raise ValueError(f"tracks {list(tracks)} are not a subset of {list(TRACKS)}")
        requires = [str(r) for r in obj.get("requires", ())]
        item.update(factory=factory, tracks=list(tracks),
                    description=str(obj.get("description", "")),
                    install_hint=str(obj.get("install_hint", "")),
                    available=all(importlib.util.find_spec(r) is not None for r in requires))
        spec = importlib.util.find_spec(module)
        origin = getattr(spec, "origin", None)
        item["sha256"] = file_sha256(origin) if origin and os.path.isfile(origin) else None
    except Exception as exc:
        item["error"] = f"{type(exc).__name__}: {exc}"[:500]
    return item


def _catalog() -> list[dict[str, Any]]:
    from importlib.metadata import entry_points

    return [_read_entry(ep) for ep in entry_points(group=ENTRY_POINT_GROUP)]


def _check(request: Mapping[str, Any]) -> dict[str, Any]:
    """Load a sandboxed policy's factory or checkpoint (in the probe)."""
    sys.path.extend(p for p in request.get("module_path", ()) if p not in sys.path)
    if request["kind"] == "sb3":
        policy = load_object(SB3_POLICY)(request["target"], deterministic=True)
        return {"ok": True, "kind": policy.kind}
    target = request["target"]
    obj = load_object(target)
    if not callable(obj):
        return {"ok": False, "error": f"{target.partition(':')[2]!r} is not callable "
                                      "(expected a factory called with the EnvInfo)"}
    module = sys.modules.get(target.partition(":")[0])
    origin = getattr(module, "__file__", None)
    return {"ok": True, "file": os.path.abspath(origin) if origin else None}


def serve_probe(sock: socket.socket) -> None:
    """The probe's side: announce readiness, then answer JSON requests (``catalog``, or
    ``check`` one policy) one reply each, until the parent closes the socket."""
    processes.send_frame(sock, b'{"ready": true}')
    while True:
        try:
            request = json.loads(processes.recv_frame(sock))
        except (EOFError, OSError):
            return
        try:
            reply = {"entries": _catalog()} if request["op"] == "catalog" else _check(request)
        except BaseException as exc:  # noqa: B036 - a module that calls sys.exit at import
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"[:2000]}
        processes.send_frame(sock, json.dumps(reply).encode())


class Probe:
    """A probe process (a clean interpreter) that answers requests one at a time.

    Raises
    ------
    LeaderboardError
        From ``ask``, if the probe does not start, does not answer within the timeout,
        dies, or gives no JSON object (naming the job).
    """

    def __init__(self) -> None:
        self.proc, self.sock = processes.spawn("probe")
        self.started = False

    def ask(self, request: Mapping[str, Any], timeout: float, what: str) -> dict[str, Any]:
        try:
            if not self.started:
                processes.recv_frame(self.sock, time.monotonic() + PROBE_STARTUP, 1 << 10)
                self.started = True
            processes.send_frame(self.sock, json.dumps(request).encode())
            raw = processes.recv_frame(self.sock, time.monotonic() + timeout, 1 << 24)
        except TimeoutError:
            self.close()
            raise LeaderboardError(f"{what} did not finish within {timeout:g} s "
                                   "(--step-timeout)") from None
        except (EOFError, OSError, processes.ProtocolError):
            self.sock.close()
            status = processes.stop(self.proc)
            raise LeaderboardError(f"{what}: the process that loads it "
                                   f"{processes.describe_status(status)}") from None
        try:
            reply = json.loads(raw)
        except ValueError:
            reply = None
        if not isinstance(reply, dict):
            self.close()
            raise LeaderboardError(f"{what}: the process that loads it gave a malformed "
                                   "answer")
        return reply

    def close(self) -> None:
        self.sock.close()
        processes.stop(self.proc)


# ------------------------------------------------------------------- the catalog


@lru_cache(maxsize=8)
def _load_catalog(key: tuple[str, ...]) -> dict[str, RegisteredPolicy]:
    probe = Probe()
    try:
        reply = probe.ask({"op": "catalog"}, 60.0,
                          f"reading the {ENTRY_POINT_GROUP!r} entry points")
    finally:
        probe.close()
    entries = reply.get("entries")
    if not isinstance(entries, list):
        raise LeaderboardError(f"reading the {ENTRY_POINT_GROUP!r} entry points failed: "
                               f"{reply.get('error', 'no entries')}")
    by_name: dict[str, list[dict[str, Any]]] = {}
    for item in entries:
        by_name.setdefault(str(item["name"]), []).append(item)
    out = {}
    for name, items in sorted(by_name.items()):
        # one distribution listed twice (e.g. an editable and a regular install of the
        # same package) is one registration
        distinct = {(i.get("distribution"), i.get("factory")): i for i in items}
        item = next(iter(distinct.values()))
        dists = sorted({str(i.get("distribution")) for i in distinct.values()})
        out[name] = RegisteredPolicy(
            name=name, factory=str(item.get("factory", "")),
            tracks=tuple(item.get("tracks", ())), description=str(item.get("description",
                                                                           "")),
            available=bool(item.get("available", False)),
            missing_hint=str(item.get("install_hint", "")),
            distribution=item.get("distribution"), version=item.get("version"),
            sha256=item.get("sha256"), error=item.get("error"),
            conflicts=tuple(dists) if len(distinct) > 1 else ())
    return out


def registered_policies() -> dict[str, RegisteredPolicy]:
    """Every policy of the ``swarm_envs.policies`` entry points, by name (read once per
    interpreter and ``PYTHONPATH``)."""
    return dict(_load_catalog((sys.executable, os.environ.get("PYTHONPATH", ""))))


registered_policies.cache_clear = _load_catalog.cache_clear  # type: ignore[attr-defined]


class _BuiltinPolicies(Mapping):
    """The policies registered by swarm_envs itself, read on first use."""

    def _items(self) -> dict[str, RegisteredPolicy]:
        return {n: p for n, p in registered_policies().items() if p.builtin}

    def __getitem__(self, name: str) -> RegisteredPolicy:
        return self._items()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())

    def __repr__(self) -> str:
        return f"BUILTIN_POLICIES({', '.join(self)})"


#: The built-in baselines (``RegisteredPolicy`` by name), read from the entry points.
BUILTIN_POLICIES: Mapping[str, RegisteredPolicy] = _BuiltinPolicies()


def default_policies(track: str, notes: list[str]) -> list[PolicySpec]:
    """Every built-in defined on the track and installed (a note for each one missing)."""
    specs = []
    for name, entry in BUILTIN_POLICIES.items():
        if track not in entry.tracks or entry.error or entry.conflicts:
            continue
        if not entry.available:
            notes.append(f"note: policy {name!r} skipped: {entry.missing_hint}")
            continue
        specs.append(PolicySpec(name, "registered", name))
    return specs


# ------------------------------------------------------------------- resolution


def _registered(spec: PolicySpec, track: str) -> RegisteredPolicy:
    catalog = registered_policies()
    entry = catalog.get(spec.target)
    if entry is None and not any(p.builtin for p in catalog.values()):
        raise LeaderboardError(f"unknown policy {spec.target!r}: swarm_envs registers no "
                               f"policy in the {ENTRY_POINT_GROUP!r} entry points; install "
                               "the package (pip install -e .) so that its baselines are")
    if entry is None:
        raise LeaderboardError(f"unknown policy {spec.target!r}: expected a registered name "
                               f"({', '.join(catalog)}), module:callable or sb3:PATH")
    if entry.conflicts:
        raise LeaderboardError(f"policy {spec.target!r} is registered by several "
                               f"distributions ({', '.join(entry.conflicts)}); uninstall "
                               "one, or name the factory as module:callable")
    if entry.error:
        raise LeaderboardError(f"policy {spec.target!r} ({entry.distribution}) cannot be "
                               f"read: {entry.error}")
    if track not in entry.tracks:
        raise LeaderboardError(f"policy {spec.target!r} is not defined on the {track!r} "
                               f"track (its tracks: {', '.join(entry.tracks)})")
    if not entry.available:
        raise LeaderboardError(f"policy {spec.target!r} is not available: "
                               f"{entry.missing_hint}")
    return entry


def _check_sb3_path(spec: PolicySpec, track: str) -> Path:
    path = Path(spec.target)
    if not path.exists():
        raise LeaderboardError(f"SB3 checkpoint {spec.target!r} does not exist; expected a "
                               "checkpoint file (sb3:PATH; only that exact path is opened)")
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "is not a regular file"
        raise LeaderboardError(f"SB3 checkpoint {spec.target!r} {what}; expected a "
                               "checkpoint file (sb3:PATH; only that exact path is opened)")
    if track == "both":
        raise LeaderboardError("an SB3 checkpoint acts for one kind of agent; use the "
                               "robots or groups track, or a module:callable factory "
                               "returning {'robot': ..., 'group': ...} for both")
    if importlib.util.find_spec("stable_baselines3") is None:
        raise LeaderboardError("sb3 policies need stable-baselines3 (pip install "
                               "'swarm_envs[train]')")
    return path


def _checked(spec: PolicySpec, reply: Mapping[str, Any], track: str,
             module_path: Sequence[str]) -> None:
    """Raise for a failed check of a sandboxed policy."""
    if spec.kind == "sb3":
        if not reply.get("ok"):
            raise LeaderboardError(f"cannot load SB3 checkpoint {spec.target!r}: "
                                   f"{reply.get('error', '?')}")
        expected = {"robots": "robot", "groups": "group"}[track]
        kind = reply.get("kind")
        if kind is not None and kind != expected:
            raise LeaderboardError(f"SB3 checkpoint {spec.target!r} acts for {kind} agents; "
                                   f"the {track!r} track needs {expected} agents")
    elif not reply.get("ok"):
        error = str(reply.get("error", "?"))
        hint = ""
        if "No module named" in error and not module_path:
            hint = ("; the current directory is not searched: add it with --module-path . "
                    "(searched after the installed packages)")
        raise LeaderboardError(f"policy {spec.spec!r}: {error}{hint}")


def resolve_policies(specs: Sequence[PolicySpec], track: str, module_path: Sequence[str] = (),
                     timeout: float = 60.0) -> list[ResolvedPolicy]:
    """Check, before any episode, that each policy exists, loads and fits the track.

    Registered names: known, read, installed, defined on the track. ``module:callable``
    and other distributions' entries: importable and callable; ``sb3:PATH``: a regular
    file that loads and acts for the track's kind of agent. Those are loaded in one probe
    process (which runs the modules' import-time code and the checkpoints' pickled code,
    never this process), each within ``timeout`` seconds.

    Raises
    ------
    LeaderboardError
        Naming the policy and what is wrong.
    """
    plans: list[tuple[PolicySpec, str | None, bool, str | None, str, dict | None]] = []
    for spec in specs:
        if spec.kind == "registered":
            entry = _registered(spec, track)
            request = None if entry.builtin else {"op": "check", "kind": "module",
                                                   "target": entry.factory}
            plans.append((spec, entry.factory, entry.builtin, entry.sha256, entry.source,
                          request))
        elif spec.kind == "sb3":
            path = _check_sb3_path(spec, track)
            plans.append((spec, None, False, file_sha256(path), f"sb3:{path.name}",
                          {"op": "check", "kind": "sb3", "target": spec.target}))
        elif spec.kind == "module":
            plans.append((spec, spec.target, False, None, spec.target.partition(":")[0],
                          {"op": "check", "kind": "module", "target": spec.target}))
        else:
            raise LeaderboardError(f"unknown policy kind {spec.kind!r}")
    out = []
    probe = Probe() if any(p[-1] for p in plans) else None
    try:
        for spec, factory, builtin, sha, source, request in plans:
            if request is not None:
                what = (f"loading SB3 checkpoint {spec.target!r}" if spec.kind == "sb3"
                        else f"loading policy {spec.spec!r}")
                reply = probe.ask({**request, "module_path": list(module_path)}, timeout,
                                  what)
                _checked(spec, reply, track, module_path)
                file = reply.get("file")
                if spec.kind == "module":
                    sha = file_sha256(file) if file and os.path.isfile(file) else None
            out.append(ResolvedPolicy(spec, factory, builtin, sha, source))
    finally:
        if probe is not None:
            probe.close()
    return out
