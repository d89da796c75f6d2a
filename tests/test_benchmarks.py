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
                                  ["--sizes", "1"], ["--steps", "0"], ["--worlds", "0"],
                                  ["--worlds", "2", "--worlds-faces", "vec_nope"],
                                  ["--worlds", "2", "--worlds-max-cycles", "0"],
                                  ["--worlds", "2", "--worlds-robots", "1"]])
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


TINY_WORLDS = ["--worlds-robots", "4", "--worlds-max-cycles", "2", "--steps", "3",
               "--repeats", "2", "--warmup", "1", "--reset-repeats", "1"]


def _check_worlds_record(r, name, worlds, n=4):
    assert "error" not in r, r
    assert (r["kind"], r["name"], r["worlds"], r["n"]) == ("worlds", name, worlds, n)
    for key in ("agent_steps_per_s", "world_steps_per_s", "step_ms", "cpu_step_ms",
                "reset_s", "peak_rss_mb"):
        assert _positive(r[key]), (name, key, r[key])
    assert len(r["step_ms_windows"]) == 2 and r["steps_per_window"] == 3
    assert r["world_steps_per_s"] == pytest.approx(r["agent_steps_per_s"]
                                                   / r["agents_per_world"])
    # episodes of 2 steps end inside the 2 windows of 3 steps: resets are timed, and
    # every world is reset as often as the others
    assert r["episode_ends_excluded"] == 0
    assert r["auto_reset_steps"] >= 2 and r["worlds_reset"] == r["auto_reset_steps"] * worlds


def test_worlds_axis_alone_runs_the_batched_faces(tmp_path):
    out = tmp_path / "worlds.json"
    proc = _run("--worlds", "1,3", "--worlds-faces", "batched_groups", *TINY_WORLDS,
                "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert report["settings"]["sizes"] == [] and report["settings"]["faces"] == []
    assert [(r["name"], r["worlds"]) for r in report["results"]] == [
        ("batched_groups", 1), ("batched_groups", 3)]
    for r in report["results"]:
        _check_worlds_record(r, "batched_groups", r["worlds"])
        assert r["agents_per_world"] == 2
        assert r["robot_steps_per_s"] == pytest.approx(r["world_steps_per_s"] * 4)
    # 64 and 256 worlds did not run: only the targets they do not need are reported
    assert report["worlds_targets"] == [] and report["worlds_ratios"] == []
    assert "| robot-steps/s (median) |" not in proc.stdout   # no sizes axis
    rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("| batched_")]
    assert len(rows) == 2 and all(ln.count("|") == 11 for ln in rows)


@pytest.mark.parametrize("name", ["batched_robots", "vec_groups", "vec2_robots",
                                  speed.VMAS_WORLDS])
def test_worlds_cases_of_each_face_and_vmas(name):
    """Each kind of case, run in this process (no second import of torch)."""
    if name == speed.VMAS_WORLDS and importlib.util.find_spec("vmas") is None:
        pytest.skip("vmas not installed")
    pytest.importorskip("stable_baselines3")
    import torch

    args = speed.build_parser().parse_args(["--worlds", "2", *TINY_WORLDS])
    spec = {**speed.resolve_settings(args), "kind": "worlds", "name": name, "n": 4,
            "worlds": 2}
    threads = torch.get_num_threads()
    try:
        r = speed._run_case(spec)
    finally:
        torch.set_num_threads(threads)
    _check_worlds_record(r, name, 2)
    assert r["agents_per_world"] == (2 if name == "vec_groups" else 4)
    if name != speed.VMAS_WORLDS:
        assert r["robot_steps_per_s"] == pytest.approx(r["world_steps_per_s"] * 4)


def _worlds(name, worlds, step_ms, n=20):
    a = 2 if name.endswith("groups") else n
    return {"kind": "worlds", "name": name, "n": n, "worlds": worlds,
            "agents_per_world": a, "agent_steps_per_s": worlds * a / step_ms * 1e3,
            "robot_steps_per_s": None if name == speed.VMAS_WORLDS
            else worlds * n / step_ms * 1e3,
            "world_steps_per_s": worlds / step_ms * 1e3, "step_ms": step_ms,
            "reset_s": 0.01, "peak_rss_mb": 100.0, "auto_reset_steps": 1,
            "worlds_reset": worlds}


def test_worlds_targets_are_reported_not_enforced():
    records = [
        _worlds("batched_robots", 1, 0.5), _worlds("batched_robots", 64, 2.0),
        _worlds("batched_robots", 256, 10.0),
        _worlds("batched_groups", 1, 0.5), _worlds("batched_groups", 64, 5.0),
        _worlds(speed.VMAS_WORLDS, 64, 20.0), _worlds(speed.VMAS_WORLDS, 256, 40.0),
    ]
    got = {(t["face"], t["worlds"], t["target"].split()[0]): t
           for t in speed.worlds_targets(records)}
    # 64 x 20 robots in 2 ms: 640,000 robot-steps/s (>= 400,000), 16x one world
    rate = got[("batched_robots", 64, "robot-steps/s")]
    assert rate["value"] == pytest.approx(640_000) and rate["met"] is True
    assert got[("batched_robots", 64, "64")]["value"] == pytest.approx(16.0)
    # 10 ms / 256 against 2 ms / 64 per robot: 1.25x (<= 1.3x)
    growth = got[("batched_robots", 256, "cost")]
    assert growth["value"] == pytest.approx(1.25) and growth["met"] is True
    # 10x VMAS at 64 worlds (20 ms for the same worlds and agents), 4x at 256: missed
    assert got[("batched_robots", 64, "agent-steps/s")]["value"] == pytest.approx(10.0)
    assert got[("batched_robots", 256, "agent-steps/s")]["met"] is False
    # groups: 25,600 group-steps/s at 64 worlds (< 40,000), 6.4x one world (< 8x)
    assert got[("batched_groups", 64, "group-steps/s")]["met"] is False
    assert got[("batched_groups", 64, "64")]["value"] == pytest.approx(6.4)
    # the groups faces get no VMAS target (2 group agents a world against 20) ...
    assert ("batched_groups", 64, "agent-steps/s") not in got
    assert ("batched_groups", 256, "cost") not in got   # ... nor one without 256 worlds
    ratios = {(r["face"], r["worlds"]): r for r in speed.worlds_ratios(records)}
    assert ratios[("batched_groups", 64)]["world_steps_ratio"] == pytest.approx(4.0)
    assert ratios[("batched_groups", 64)]["target"] is None
    report = {"results": records, "worlds_ratios": speed.worlds_ratios(records),
              "worlds_targets": speed.worlds_targets(records), "peers_skipped": {},
              "settings": {"faces": [], "worlds_robots": 20, "worlds_max_cycles": 100,
                           "worlds_steps": 100, "worlds_repeats": 3, "worlds_warmup": 10}}
    table = speed.render_tables(report)
    assert "| batched_robots | 64 | 20 | 640,000 | 640,000 | 2 [2, 2] | — | 1.56 |" in table
    assert "| robot-steps/s at 64 worlds | batched_robots | 64 | 640,000 | >= 400,000 | met |" \
        in table
    assert "| cost per robot at 256 worlds over 64 | batched_robots | 256 | 1.25x | <= 1.30x " \
        "| met |" in table
    assert "| group-steps/s at 64 worlds | batched_groups | 64 | 25,600 | >= 40,000 " \
        "| **missed** |" in table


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
