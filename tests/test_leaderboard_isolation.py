"""The leaderboard against hostile policies (tests/hostile_policies): every episode of a
submitted policy plays in a process of its own that may crash, hang, exit, tamper or
snoop without touching the run, the reference baseline, or the machine."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from hostile_policies import EPISODE_TIMEOUT, HOSTILE, SALT, STEP_TIMEOUT

import swarm_envs.leaderboard as lb

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the process checks read /proc")

TESTS = str(Path(__file__).resolve().parent)
SMOKE = lb.SUITES["_smoke"]
BASELINES = [name for name, entry in lb.BUILTIN_POLICIES.items()
             if "robots" in entry.tracks and entry.available]
_SCRIPT = Path(sys.executable).with_name("swarm-leaderboard")
CLI = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "swarm_envs.leaderboard"]
#: the test seeds of the salt the hostile read_salt looks for (given on standard input)
FLAGS = ["--suite", "_smoke", "--seeds", "test", "--salt", "-", "--module-path", TESTS,
         "--no-plots"]
#: a hang is caught within STEP_TIMEOUT s; the baselines of the same run have EPISODE_TIMEOUT s
LIMITS = ["--step-timeout", str(STEP_TIMEOUT), "--episode-timeout", str(EPISODE_TIMEOUT)]


def _comparable(records):
    out = {}
    for r in records:
        r = {k: v for k, v in r.items() if k not in ("wall_time", "checksum")}
        out[lb.record_key(r)] = r
    return out


def _marked(mark: str) -> list[int]:
    """The processes whose environment holds ``LB_TEST_MARK=mark``."""
    needle = f"LB_TEST_MARK={mark}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    if needle in f.read():
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


def _gone(mark: str, timeout: float = 5.0) -> list[int]:
    """The marked processes still there after ``timeout`` seconds (none, we hope)."""
    deadline = time.monotonic() + timeout
    while _marked(mark) and time.monotonic() < deadline:
        time.sleep(0.05)
    return _marked(mark)


def _default_sigint() -> None:
    # a suite started in the background (`pytest &`) has SIGINT ignored, which exec keeps:
    # the CLI must see Ctrl-C as a user at a terminal does
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_cli(args, mark, **env):
    proc = subprocess.Popen(CLI + args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
                            env={**os.environ, "LB_TEST_MARK": mark, **env})
    proc.stdin.write(SALT + "\n")
    proc.stdin.close()
    proc.stdin = None  # for communicate()
    return proc


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """The built-in baselines alone on the smoke suite's test seeds."""
    res = lb.run(SMOKE, "robots", BASELINES, seeds="test", salt=SALT, workers=2,
                 out=tmp_path_factory.mktemp("clean"), progress="none", plots=False)
    assert res.complete and res.n_failed == 0
    return _comparable(res.records)


def test_hostile_policies_next_to_the_baselines(clean, tmp_path):
    """The issue's end-to-end run: every hostile episode recorded failed with its reason,
    every baseline episode as in a clean run, a second writer refused, no process left."""
    out = tmp_path / "out"
    mark = uuid.uuid4().hex
    policies = [a for name in BASELINES + [f"{h}=hostile_policies:{h}" for h in HOSTILE]
                for a in ("--policy", name)]
    proc = _start_cli(FLAGS + LIMITS + ["--workers", "2", "--progress", "lines", "--out",
                                        str(out)] + policies, mark)
    lock = out / "records.lock"
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and not (
            lock.exists() and lock.read_text().strip()):
        time.sleep(0.05)
    second = subprocess.run(CLI + ["--suite", "_smoke", "--policy", "random", "--no-plots",
                                   "--progress", "none", "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert second.returncode == 2, second.stderr
    assert "being written by another swarm-leaderboard run" in second.stderr
    records, problems = lb.RecordStore(out / "records.jsonl").load()
    assert not problems
    by_policy = {r["policy"]: r for r in records}
    assert len(records) == len(by_policy) == len(BASELINES) + len(HOSTILE)
    for name, reason in HOSTILE.items():
        record = by_policy[name]
        assert record["status"] == "failed" and record["metrics"] is None, name
        assert reason in record["error"], (name, record["error"])
    baselines = {k: r for k, r in _comparable(records).items() if r["policy"] in BASELINES}
    assert baselines == clean
    assert "| hierarchical |" in stdout and "failed" in stdout
    assert not _gone(mark)


def test_a_crashing_policy_with_one_worker(tmp_path, capsys):
    """os._exit in a policy fails its episode only (it once lost the whole run)."""
    status = lb.main(["--suite", "_smoke", "--workers", "1", "--module-path", TESTS,
                      "--progress", "none", "--no-plots", "--out", str(tmp_path),
                      "--policy", "x=hostile_policies:exit_in_step"])
    assert status == 0
    records, _ = lb.RecordStore(tmp_path / "records.jsonl").load()
    by_policy = {r["policy"]: r for r in records}
    assert by_policy["hierarchical"]["status"] == "ok"
    assert by_policy["x"]["error"] == "the policy's process exited with status 1 at step 2"
    assert "| x |" in capsys.readouterr().out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_an_interrupted_or_killed_run_leaves_no_process(tmp_path, sig):
    """Ctrl-C stops a run with a hanging policy at once (exit 130); kill -9 of the run's
    process takes its workers and their policy processes with it."""
    mark = uuid.uuid4().hex
    started = tmp_path / "started"
    proc = _start_cli(FLAGS + ["--step-timeout", "600", "--workers", "2", "--out",
                               str(tmp_path / "out"), "--policy",
                               "s=hostile_policies:sleep_in_step"],
                      mark, HOSTILE_STARTED=str(started))
    deadline = time.monotonic() + 120
    while not started.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert started.exists() and len(_marked(mark)) >= 3  # the run, a worker, the policy
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 5.0
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in stderr
    assert not _gone(mark)


def test_the_reference_is_the_installed_one_whatever_the_current_directory(
        clean, tmp_path, monkeypatch):
    """A baselines/ folder in the current directory replaces nothing, also next to a
    module:callable policy."""
    fake = tmp_path / "cwd" / "baselines"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    for name in ("scripted.py", "registry.py"):
        (fake / name).write_text("raise RuntimeError('the shadow baselines were imported')\n")
    monkeypatch.chdir(fake.parent)
    res = lb.run(SMOKE, "robots", ["hierarchical", "z=leaderboard_policies:make_zero"],
                 seeds="test", salt=SALT, workers=1, out=tmp_path / "out", progress="none",
                 plots=False, module_path=[TESTS])
    records = _comparable(res.records)
    assert [r["status"] for r in records.values()] == ["ok", "ok"]
    reference = {k: r for k, r in records.items() if r["policy"] == "hierarchical"}
    assert reference == {k: r for k, r in clean.items() if r["policy"] == "hierarchical"}
    assert next(iter(reference.values()))["policy_source"] == "swarm_envs 0.1.0"


def test_the_salt_is_out_of_reach(tmp_path, monkeypatch):
    """With the salt in $SWARM_LEADERBOARD_SALT, a policy finds it neither in its own
    environment and command line nor in those of its ancestors."""
    monkeypatch.setenv(lb.SALT_VARIABLE, SALT)
    res = lb.run(SMOKE, "robots", ["spy=hostile_policies:read_salt"], seeds="test",
                 workers=1, out=tmp_path, progress="none", plots=False, module_path=[TESTS])
    spy = next(r for r in res.records if r["policy"] == "spy")
    assert spy["error"] == "RuntimeError: no salt found"
    assert spy["seed"] == lb.test_seeds(SMOKE, SALT)[0]


def test_ignored_flags_are_warned_about(capsys, monkeypatch):
    notes = lb.plan(lb.TEST_SUITE, "robots", ["random"], salt="x", n_seeds=10).notes
    assert any("--salt is ignored with development seeds" in n for n in notes)
    assert any("--n-seeds 10: suite '_test' has 2 development seeds" in n for n in notes)
    assert len(lb.plan(lb.TEST_SUITE, "robots", ["random"], n_seeds=10).seeds) == 2
    assert lb.main(["--seeds", "test", "--salt", "abc", "--suite", "nope"]) == 2
    err = capsys.readouterr().err
    assert "a salt on the command line is visible to every process" in err
    monkeypatch.setattr("sys.stdin", __import__("io").StringIO("from-stdin\n"))
    assert lb.main(["--seeds", "test", "--salt", "-", "--suite", "nope"]) == 2
    assert "visible" not in capsys.readouterr().err


def test_numpy_error_state_is_reset_for_each_episode():
    """An episode plays with numpy's default error handling whatever the process's (this
    one underflows in exp), and leaves the process's as it was."""
    task = next(t for t in lb.plan(lb.TEST_SUITE, "robots", ["hierarchical"]).tasks
                if t.config_id == "epuck-4x2-stall" and t.seed == 1)
    reference = lb.run_episode(task)
    old = np.seterr(all="raise")
    try:
        record = lb.run_episode(task)
        assert np.geterr() == {"divide": "raise", "over": "raise", "under": "raise",
                               "invalid": "raise"}
    finally:
        np.seterr(**old)
    assert record["status"] == "ok"
    assert _comparable([record]) == _comparable([reference])


def test_a_local_ray_instance_binds_loopback(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    calls = []

    class Stop(Exception):
        pass

    def init(*args, **kwargs):
        calls.append(kwargs)
        raise Stop

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", init)
    with pytest.raises(Stop):
        lb.run(SMOKE, "robots", ["random"], backend="ray", out=tmp_path, progress="none",
               plots=False)
    assert calls[0]["_node_ip_address"] == "127.0.0.1"


def test_run_episode_records_carry_the_policy_identity(clean):
    record = next(iter(clean.values()))
    assert record["package_version"] == "0.1.0"
    assert len(record["policy_sha256"]) == 64
    assert json.dumps(record)  # strict JSON
