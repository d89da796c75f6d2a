"""The records of a run on disk: checksums, damaged lines, write errors, the one-writer
lock, symbolic links, and what ``--resume`` reruns."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import swarm_envs.leaderboard as lb

TESTS = str(Path(__file__).resolve().parent)
SMOKE = lb.SUITES["_smoke"]
FAST = ["--suite", "_smoke", "--progress", "none", "--no-plots", "--workers", "1",
        "--module-path", TESTS]


def _comparable(records):
    return {lb.record_key(r): {k: v for k, v in r.items() if k not in ("wall_time",
                                                                        "checksum")}
            for r in records}


def _line(record):
    return json.dumps(record, sort_keys=True, separators=(",", ":"))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """A clean run of the smoke suite: hierarchical and random, one episode each."""
    out = tmp_path_factory.mktemp("smoke")
    res = lb.run(SMOKE, "robots", ["random"], out=out, workers=1, progress="none",
                 plots=False)
    assert res.complete and len(res.records) == 2
    return out, res.records


def test_damaged_lines_are_moved_aside_with_a_warning(smoke, tmp_path, capsys):
    """Damaged lines never crash a run: each is reported once, moved to
    records.jsonl.damaged, and its episode played again."""
    _, records = smoke
    good, other = records
    bad_seed = {**other, "seed": [3]}
    bad_seed["checksum"] = lb.record_checksum(bad_seed)
    null_metrics = {**other, "metrics": None}
    null_metrics["checksum"] = lb.record_checksum(null_metrics)
    edited = json.loads(_line(other))
    edited["metrics"]["paper_time"] = 1
    damaged = [_line(bad_seed), _line(null_metrics), _line(edited), "{not json",
               _line({k: v for k, v in other.items() if k != "checksum"})]
    path = tmp_path / "records.jsonl"
    path.write_text("\n".join([_line(good)] + damaged) + "\n" + _line(other)[:40])
    assert lb.main(FAST + ["--policy", "random", "--out", str(tmp_path), "--resume"]) == 0
    err = capsys.readouterr().err
    for line, why in ((2, "has a bad 'seed' ([3])"), (3, "has status ok but no metrics"),
                      (4, "does not match its checksum"), (5, "is not JSON"),
                      (6, "has no checksum"), (7, "is truncated")):
        assert f"line {line} {why}" in err
    assert "Traceback" not in err
    aside = (tmp_path / "records.jsonl.damaged").read_text().splitlines()
    assert aside == damaged + [_line(other)[:40]]
    again, problems = lb.RecordStore(path).load()
    assert not problems and _comparable(again) == _comparable(records)
    assert json.loads((tmp_path / "leaderboard.json").read_text())["complete"]


def test_a_write_error_stops_the_run_and_loses_nothing(smoke, tmp_path, monkeypatch, capsys):
    """A full disk: the partly written line is cut off again, the run stops with a clear
    message (exit 1), and --resume plays the rest."""
    _, records = smoke
    real = lb.RecordStore._write_all
    calls = []

    def full_disk(self, fd, data):
        calls.append(len(data))
        if len(calls) == 2:
            os.write(fd, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(self, fd, data)

    monkeypatch.setattr(lb.RecordStore, "_write_all", full_disk)
    assert lb.main(FAST + ["--policy", "random", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "No space left on device; the run stopped: the 1 episodes recorded before are " \
           "intact" in err and "--resume" in err
    data = (tmp_path / "records.jsonl").read_bytes()
    assert data.count(b"\n") == 1 and data.endswith(b"\n")
    monkeypatch.setattr(lb.RecordStore, "_write_all", real)
    assert lb.main(FAST + ["--policy", "random", "--out", str(tmp_path), "--resume"]) == 0
    again, problems = lb.RecordStore(tmp_path / "records.jsonl").load()
    assert not problems and _comparable(again) == _comparable(records)


def test_a_second_writer_is_refused_and_a_stale_lock_taken_over(tmp_path, capsys):
    lock = lb.OutputLock(tmp_path)
    assert lock.acquire() is None
    try:
        assert lb.main(FAST + ["--policy", "random", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert f"is being written by another swarm-leaderboard run (pid {os.getpid()};" in err
    finally:
        lock.release()
    assert not (tmp_path / "records.jsonl").exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "records.lock").write_text(f"{dead.pid} somehost 2020-01-01T00:00:00\n")
    assert lb.main(FAST + ["--policy", "random", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert f"took over the lock {tmp_path / 'records.lock'} left by pid {dead.pid}, which " \
           "is no longer running" in err
    assert (tmp_path / "records.lock").read_text() == ""  # released


def test_symbolic_links_in_the_output_directory_are_not_followed(tmp_path, capsys):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "leaderboard.md").symlink_to(target)
    (out / "leaderboard.json").symlink_to(target)
    assert lb.main(FAST + ["--policy", "random", "--out", str(out)]) == 0
    assert target.read_text() == "keep me"
    assert not (out / "leaderboard.md").is_symlink()
    assert (out / "leaderboard.md").read_text().startswith("# swarm_envs leaderboard")
    other = tmp_path / "other"
    other.mkdir()
    (other / "records.jsonl").symlink_to(target)
    assert lb.main(FAST + ["--policy", "random", "--out", str(other), "--resume"]) == 2
    assert "is a symbolic link; refusing to follow it" in capsys.readouterr().err
    assert target.read_text() == "keep me"


def test_resume_reruns_the_episodes_of_a_changed_module(tmp_path, capsys):
    """Records carry the SHA-256 of the module that made them; after an edit, --resume
    plays that policy's episodes again (the old records go to records.jsonl.superseded)."""
    module = tmp_path / "mods" / "changing.py"
    module.parent.mkdir()
    code = ("import numpy as np\n"
            "def make(info):\n"
            "    return lambda obs: {a: np.full(2, VALUE, np.float32) for a in obs}\n")
    module.write_text("VALUE = 0.0\n" + code)
    argv = FAST + ["--policy", "m=changing:make", "--module-path", str(module.parent),
                   "--out", str(tmp_path / "out")]
    assert lb.main(argv) == 0
    first, _ = lb.RecordStore(tmp_path / "out" / "records.jsonl").load()
    assert lb.main(argv + ["--resume"]) == 0  # unchanged: nothing to do
    assert "0 episodes run, 2 resumed" in capsys.readouterr().out
    module.write_text("VALUE = 0.5\n" + code)
    assert lb.main(argv + ["--resume"]) == 0
    captured = capsys.readouterr()
    assert "policy 'm': its checkpoint, module or spec changed" in captured.err
    assert "1 episodes run, 1 resumed" in captured.out
    second, problems = lb.RecordStore(tmp_path / "out" / "records.jsonl").load()
    old, new = ({r["policy"]: r for r in records} for records in (first, second))
    assert not problems and old["hierarchical"] == new["hierarchical"]
    assert old["m"]["policy_sha256"] != new["m"]["policy_sha256"]
    assert old["m"]["metrics"] != new["m"]["metrics"]
    superseded = (tmp_path / "out" / "records.jsonl.superseded").read_text().splitlines()
    assert [json.loads(line) for line in superseded] == [old["m"]]


def test_retry_failed(tmp_path, monkeypatch, capsys):
    """--resume keeps failed records; --resume --retry-failed plays them again."""
    marker = tmp_path / "marker"
    marker.write_text("")
    monkeypatch.setenv("FLAKY_MARKER", str(marker))
    argv = FAST + ["--policy", "f=leaderboard_policies:make_flaky", "--out",
                   str(tmp_path / "out")]
    assert lb.main(argv) == 0
    records, _ = lb.RecordStore(tmp_path / "out" / "records.jsonl").load()
    assert {r["policy"]: r["status"] for r in records} == {"hierarchical": "ok",
                                                           "f": "failed"}
    marker.unlink()
    assert lb.main(argv + ["--resume"]) == 0
    assert "0 episodes run, 2 resumed, 1 failed" in capsys.readouterr().out
    assert lb.main(argv + ["--resume", "--retry-failed"]) == 0
    captured = capsys.readouterr()
    assert "--retry-failed: 1 failed episodes run again" in captured.err
    assert "1 episodes run, 1 resumed, 0 failed" in captured.out
    records, _ = lb.RecordStore(tmp_path / "out" / "records.jsonl").load()
    assert {r["policy"]: r["status"] for r in records} == {"hierarchical": "ok", "f": "ok"}
