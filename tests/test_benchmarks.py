"""benchmarks/speed.py runs and reports every face and size it was asked for.

These tests check behaviour (the CLI, the JSON, the tables), never the timings.
"""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "speed.py"


def _load_module():
    spec = importlib.util.spec_from_file_location("swarm_speed_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


speed = _load_module()


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


def _positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_quick_json_has_every_face_and_size(tmp_path):
    out = tmp_path / "speed.json"
    proc = _run("--quick", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    settings = report["settings"]
    assert settings["quick"] is True
    assert settings["faces"] == list(speed.FACES)
    assert settings["sizes"] == list(speed.QUICK_SIZES)
    faces = [r for r in report["results"] if r["kind"] == "face"]
    assert not [r for r in faces if "error" in r]
    got = {(r["name"], r["n"]) for r in faces}
    assert got == {(f, n) for f in speed.FACES for n in speed.QUICK_SIZES}
    for r in faces:
        for key in ("robot_steps_per_s", "agent_steps_per_s", "step_ms", "reset_s",
                    "peak_rss_mb", "build_s"):
            assert _positive(r[key]), (r["name"], r["n"], key, r[key])
        assert r["steps_per_window"] >= 1
        assert len(r["step_ms_windows"]) == settings["repeats"]
        assert all(_positive(w) for w in r["step_ms_windows"])
        assert r["episode_ends_excluded"] == 0 and r["auto_reset_steps"] == 0
        want = "headon" if r["n"] <= speed.HEADON_MAX_N else "scale"
        assert r["scenario"] == want
        assert r["n_groups"] == (2 if want == "headon" else 8)
    machine = report["machine"]
    assert machine["cpu"] and machine["cores"] >= 1 and machine["python"]
    for dist in ("numpy", "pymunk"):
        assert machine["versions"][dist]
    assert isinstance(machine["thread_env"], dict)
    # the markdown table: one row per face and size
    rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("| ")
            and ln.split("|")[1].strip() in speed.FACES]
    assert len(rows) == len(speed.FACES) * len(speed.QUICK_SIZES)
    assert "robot-steps/s (median)" in proc.stdout and "peak RSS MB" in proc.stdout


def test_faces_and_sizes_options_select_the_runs(tmp_path):
    out = tmp_path / "one.json"
    proc = _run("--sizes", "12", "--faces", "dict_robots,sim_groups,aec_robots", "--steps",
                "3", "--repeats", "2", "--warmup", "1", "--reset-repeats", "1", "--json",
                str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert [(r["name"], r["n"]) for r in report["results"]] == [
        ("dict_robots", 12), ("sim_groups", 12), ("aec_robots", 12)]
    # the AEC face (timed only when named) counts a cycle of every agent's turn as a step
    aec = report["results"][2]
    assert "error" not in aec and aec["agents_per_step"] == 12
    assert _positive(aec["robot_steps_per_s"])
    assert all(r["steps_per_window"] <= 3 for r in report["results"])
    assert report["peers_skipped"] == {} and report["ratios"] == []


@pytest.mark.parametrize("args", [["--faces", "nope"], ["--sizes", "12,x"],
                                  ["--sizes", "1"], ["--steps", "0"]])
def test_bad_options_fail_cleanly(args):
    proc = _run(*args, timeout=30)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr


def test_peers_run_or_are_skipped(tmp_path):
    out = tmp_path / "peers.json"
    proc = _run("--sizes", "12", "--faces", "array_robots", "--peers", "--steps", "3",
                "--repeats", "1", "--warmup", "1", "--reset-repeats", "1",
                "--json", str(out), timeout=180)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    peers = {r["name"]: r for r in report["results"] if r["kind"] == "peer"}
    for peer in speed.PEERS:
        installed = importlib.util.find_spec(speed.PEER_MODULES[peer]) is not None
        if installed:
            assert _positive(peers[peer]["agent_steps_per_s"])
            assert _positive(peers[peer]["peak_rss_mb"])
            assert any(r["peer"] == peer and r["n"] == 12 and _positive(r["ratio"])
                       for r in report["ratios"])
        else:
            assert peer not in peers and peer in report["peers_skipped"]


def _record(name, n, rate, step_ms, reset_s=0.1, rss=100.0, kind="face"):
    return {"kind": kind, "name": name, "n": n, "agent_steps_per_s": rate,
            "robot_steps_per_s": rate if kind == "face" else None, "step_ms": step_ms,
            "reset_s": reset_s, "peak_rss_mb": rss, "scenario": "scale", "n_groups": 8,
            "envs": 32}


def test_targets_and_ratios_are_reported_not_enforced():
    records = [
        _record("sim_groups", 1000, 900_000, 1.0),
        _record("sim_groups", 10000, 50_000, 20.0, reset_s=3.0, rss=300.0),
        _record("dict_robots", 100, 100_000, 1.0),
        _record("mpe2_simple_spread", 100, 100.0, 1000.0, kind="peer"),
        _record("vmas_navigation", 100, 10_000.0, 320.0, kind="peer"),
    ]
    assert "met" in speed.face_targets(records[0], records)
    big = speed.face_targets(records[1], records)
    assert "20.0x" in big and "reset < 2 s: **missed**" in big and "RSS < 400 MB: met" in big
    assert "**missed**" in speed.face_targets(records[2], records)
    rat = {(r["face"], r["peer"]): r for r in speed.ratios(records)}
    assert rat[("dict_robots", "mpe2_simple_spread")]["ratio"] == pytest.approx(1000.0)
    assert rat[("dict_robots", "mpe2_simple_spread")]["met"] is True
    assert rat[("dict_robots", "vmas_navigation")]["met"] is False
    report = {"results": records, "ratios": speed.ratios(records), "peers_skipped": {},
              "settings": speed.SETTINGS_QUICK | {"peers": True},
              "machine": {"cpu": "x", "usable_cores": 2, "load_average_start": None}}
    table = speed.render_tables(report)
    assert "| sim_groups | 10,000 |" in table and "| mpe2_simple_spread | 100 |" in table
    # the median with the spread of the windows beside it (the record's own if it has none)
    assert "| 1 [1, 1] |" in table
    records[0]["step_ms_windows"] = [1.2, 0.9, 1.0, 3.5, 1.1]
    assert "| 1 [0.9, 3.5] |" in speed.render_tables(report)


def test_contact_cost_reports_each_window_and_restores_pymunk(capsys):
    import pymunk

    from swarm_envs import world as world_module

    path = SCRIPT.with_name("contact_cost.py")
    spec = importlib.util.spec_from_file_location("swarm_contact_cost", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    step, direct = pymunk.Space.step, world_module._DIRECT_STEP
    assert module.main(["--n-robots", "40", "--n-groups", "2", "--windows", "0,4",
                        "--steps", "3"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 0")
            or line.startswith("| 4")]
    assert len(rows) == 2
    share = float(rows[0].split("|")[4].strip().rstrip("%"))
    assert 0 < share <= 100
    assert pymunk.Space.step is step and world_module._DIRECT_STEP is direct
    with pytest.raises(SystemExit):
        module.main(["--windows", "5,1"])
