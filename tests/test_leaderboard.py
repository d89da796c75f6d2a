"""Tests of the leaderboard: suites, seeds, policies, records, resume, statistics, CLI."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import swarm_envs.leaderboard as lb

TINY = lb.TEST_SUITE
#: One config, one seed: one episode per policy.
MINI = lb.SUITES["_smoke"]
#: The test policies (leaderboard_policies.py, hostile_policies/) live here.
TESTS = str(Path(__file__).resolve().parent)
CLI_FAST = ["--suite", "_test", "--progress", "none", "--module-path", TESTS, "--no-plots"]


# ------------------------------------------------------------------------- helpers


def _comparable(records):
    """Records keyed by their identity, without the wall time (and the checksum, which
    covers it)."""
    out = {}
    for r in records:
        r = dict(r)
        r.pop("wall_time", None)
        r.pop("checksum", None)
        out[lb.record_key(r)] = r
    return out


def _read(path):
    records, problems = lb.RecordStore(path).load()
    return records, problems


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted CLI run of the tiny suite with one worker (in-process)."""
    out = tmp_path_factory.mktemp("ref")
    assert lb.main(CLI_FAST + ["--workers", "1", "--out", str(out)]) == 0
    records, problems = _read(out / "records.jsonl")
    assert not problems
    return out, records


# --------------------------------------------------------------------------- suites


def test_frozen_suite_hashes_are_stable():
    assert lb.SUITES["quick"].hash == "9f6d7c387019"
    assert lb.SUITES["v0"].hash == "275874fa0951"
    assert {c.id: c.hash for c in lb.SUITES["quick"].configs} == {
        "headon-20-slide": "9f64d3a57fcb",
        "headon-20-stall": "3b5f55fe2088",
        "crossing-4x5-slide": "2d1c797c66ca",
        "crossing-4x5-stall": "6a8a28a2d44d",
        "epuck-12x2": "fd39120dcca2",
    }
    assert {c.id: c.hash for c in lb.SUITES["v0"].configs} == {
        "headon-48-slide": "38bb8dd63a6e",
        "headon-48-stall": "1f7632e3a06f",
        "headon-100-slide": "09e0ec4ea996",
        "headon-100-stall": "727a91cfef06",
        "crossing-4x10-slide": "5cf668b0313a",
        "crossing-4x10-stall": "36fa2a2ac270",
        "crossing-8x5-slide": "c19272ab6d10",
        "crossing-8x5-stall": "d05be90560d2",
        "epuck-12x2": "65ddd992449c",
        "shared_goal-30x3": "dd57837ee035",
        "bottleneck-40x2": "29315f6de439",
        "scale-1000x8": "a435b1cbfd7e",
    }
    # the head-on configs pin the distance the suites were frozen with (24 m), which the
    # scenario's default no longer is beyond 48 robots
    assert all(c.kwargs["distance"] == 24.0 for s in ("quick", "v0")
               for c in lb.SUITES[s].configs if c.scenario == "headon")
    # recomputing gives the same (no dependence on dict order or process state)
    cfg = lb.SUITES["v0"].configs[0]
    again = lb.ScenarioConfig(cfg.id, cfg.scenario, dict(reversed(list(cfg.kwargs.items()))))
    assert again.hash == cfg.hash


def test_config_hashes_differ_across_configs():
    for suite in lb.SUITES.values():
        hashes = [c.hash for c in suite.configs]
        assert len(set(hashes)) == len(hashes)
    base = lb.ScenarioConfig("a", "headon", {"n_robots": 20, "contact": "slide"})
    assert lb.ScenarioConfig("b", "headon", {"n_robots": 20, "contact": "slide"}).hash == \
        base.hash  # the label is not part of the identity
    assert lb.ScenarioConfig("a", "headon", {"n_robots": 21, "contact": "slide"}).hash != \
        base.hash
    assert lb.ScenarioConfig("a", "headon", {"n_robots": 20, "contact": "stall"}).hash != \
        base.hash
    assert lb.ScenarioConfig("a", "crossing", {"n_robots": 20, "contact": "slide"}).hash != \
        base.hash
    v1 = lb.Suite("quick", 1, lb.SUITES["quick"].configs, lb.SUITES["quick"].dev_seeds)
    assert v1.hash != lb.SUITES["quick"].hash


def test_v0_suite_covers_the_issue():
    v0 = lb.SUITES["v0"]
    ids = {c.id for c in v0.configs}
    for n in (48, 100):
        for contact in ("slide", "stall"):
            assert f"headon-{n}-{contact}" in ids
    for shape in ("4x10", "8x5"):
        for contact in ("slide", "stall"):
            assert f"crossing-{shape}-{contact}" in ids
    assert {c.scenario for c in v0.configs} == {"headon", "crossing", "epuck", "shared_goal",
                                                "bottleneck", "scale"}
    assert v0.config("scale-1000x8").kwargs["n_robots"] == 1000


# ---------------------------------------------------------------------------- seeds


def test_test_seeds_differ_from_dev_and_depend_on_the_salt():
    suite = lb.SUITES["quick"]
    dev = lb.dev_seeds(suite)
    a = lb.test_seeds(suite, "alpha")
    assert a == lb.test_seeds(suite, "alpha")  # deterministic
    assert a != lb.test_seeds(suite, "beta")
    assert not set(a) & set(dev)
    assert all(s >= 2**32 for s in a) and len(set(a)) == len(a) == len(dev)
    assert lb.test_seeds(suite, "alpha", 7)[: len(a)] == a
    assert lb.test_seeds(lb.SUITES["v0"], "alpha")[:2] != a[:2]  # per suite
    with pytest.raises(lb.LeaderboardError, match="salt"):
        lb.test_seeds(suite, "")
    the_plan = lb.plan(TINY, "robots", ["random"], seeds="test", salt="s3cret")
    assert the_plan.seeds == lb.test_seeds(TINY, "s3cret")
    assert {t.seed_set for t in the_plan.tasks} == {"test"}
    assert all(t.salt_id == lb.salt_id("s3cret") for t in the_plan.tasks)
    assert "s3cret" not in repr(the_plan.tasks)


# ----------------------------------------------------------------------- statistics


def test_iqm_hand_computed():
    assert lb.iqm([1, 2, 3, 4]) == 2.5  # cuts one each end
    assert lb.iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5  # mean of 3, 4, 5, 6
    assert lb.iqm([10, 1, 2, 3, 4, -50, 7, 8]) == 4.0  # sorted middle: 2, 3, 4, 7
    assert lb.iqm([1, 2, 3, 4, 100]) == 3.0  # floor(5 / 4) = 1 cut: 2, 3, 4
    assert lb.iqm([1, 2, 6]) == 3.0  # nothing cut below four values
    assert lb.iqm([5.0]) == 5.0
    assert math.isnan(lb.iqm([]))


def test_bootstrap_ci_hand_computed():
    # resampled means of [0, 1] are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4: the
    # 2.5 % and 97.5 % percentiles are 0 and 1
    assert lb.bootstrap_ci([0.0, 1.0], "mean") == (0.0, 1.0)
    assert lb.bootstrap_ci([3.0, 3.0, 3.0], "iqm") == (3.0, 3.0)
    assert all(math.isnan(v) for v in lb.bootstrap_ci([1.0], "mean"))
    x = [1.0, 2.0, 3.0, 4.0, 10.0]
    lo, hi = lb.bootstrap_ci(x, "iqm")
    assert 1.0 <= lo <= lb.iqm(x) <= hi <= 10.0
    assert lb.bootstrap_ci(x, "iqm") == (lo, hi)  # reproducible
    ref = stats.bootstrap((np.array(x),), lambda a, axis=-1: np.mean(a, axis=axis),
                          n_resamples=lb.N_RESAMPLES, method="percentile",
                          rng=np.random.default_rng(0))
    assert lb.bootstrap_ci(x, "mean") == pytest.approx(
        (ref.confidence_interval.low, ref.confidence_interval.high))
    assert lb.ratio_ci([2.0, 2.0], [1.0, 1.0]) == (2.0, 2.0)
    rlo, rhi = lb.ratio_ci([4.0, 6.0, 5.0], [2.0, 3.0, 2.5])
    assert rlo <= 2.0 <= rhi


@pytest.mark.parametrize("n", [4, 10])
@pytest.mark.parametrize("statistic", ["mean", "iqm"])
def test_bootstrap_cis_is_bootstrap_ci_of_each_sample_bit_for_bit(n, statistic):
    """One resampling for several samples (what the tables use) gives every sample the
    interval of its own call, to the last bit, constant and short samples included."""
    from swarm_envs.leaderboard.statistics import bootstrap_cis

    rng = np.random.default_rng(n)
    rows = rng.normal(500.0, 80.0, (6, n)).tolist()
    rows[2] = [7.0] * n  # constant: (v, v)
    rows[4] = np.round(rows[4]).tolist()  # ties
    got = bootstrap_cis(rows, statistic)
    assert got == [lb.bootstrap_ci(r, statistic) for r in rows]
    assert got[2] == (7.0, 7.0)
    lone = bootstrap_cis([[1.0]], statistic)
    assert len(lone) == 1 and all(math.isnan(v) for v in lone[0])
    assert bootstrap_cis([], statistic) == []
    with pytest.raises(ValueError, match=r"one length, got lengths \[2, 3\]"):
        bootstrap_cis([[1.0, 2.0], [1.0, 2.0, 3.0]], statistic)


def test_compute_leaderboard_score_and_ranking():
    cfg = TINY.configs[0]
    suite = lb.Suite("_one", 0, (cfg,), (0, 1))

    def rec(policy, seed, t, status="ok"):
        return {"suite": suite.name, "suite_version": 0, "config_hash": cfg.hash,
                "config_id": cfg.id, "track": "robots", "policy": policy, "seed": seed,
                "status": status, "metrics": None if status != "ok" else
                {"paper_time": t, "success_rate": 1.0}}

    records = [rec("hierarchical", 0, 100), rec("hierarchical", 1, 100),
               rec("fast", 0, 50), rec("fast", 1, 50),
               rec("flaky", 0, 50), rec("flaky", 1, None, status="failed")]
    board = lb.compute_leaderboard(records, suite, "robots",
                                   ["hierarchical", "fast", "flaky"], [0, 1])
    cell = board["results"][cfg.id]
    assert cell["fast"]["score"] == 2.0
    assert cell["hierarchical"]["score"] == 1.0
    # the failed episode counts as the horizon (200 steps): IQM of [50, 200] = 125
    assert cell["flaky"]["score"] == pytest.approx(100 / 125)
    assert cell["flaky"]["n_failed"] == 1
    assert cell["flaky"]["metrics"]["paper_time"]["iqm"] == 50
    assert [e["policy"] for e in board["ranking"]] == ["fast", "hierarchical", "flaky"]
    assert board["ranking"][0]["rank"] == 1


# --------------------------------------------------------------- policies and errors


@pytest.mark.parametrize("argv, match", [
    (["--suite", "nope"], "unknown suite 'nope'"),
    (["--track", "flock"], "unknown track 'flock'"),
    (["--policy", "not_a_policy"], "unknown policy 'not_a_policy'"),
    (["--policy", "mod:"], "module:callable"),
    (["--policy", "no_such_module_xyz:make"], "cannot import module"),
    (["--policy", "leaderboard_policies:missing"], "has no attribute"),
    (["--policy", "leaderboard_policies:not_a_factory"], "not callable"),
    (["--policy", "sb3:/no/such/checkpoint.zip"], "does not exist"),
    (["--policy", "sb3:/dev/null"], "'/dev/null' is not a regular file"),
    (["--policy", "sb3:/"], "'/' is a directory"),
    (["--policy", "hierarchical=random"], "names the reference baseline"),
    (["--step-timeout", "0"], "--step-timeout must be a positive number"),
    (["--module-path", "/no/such/dir"], "is not a directory"),
    (["--policy", "straight_groups"], "not defined on the 'robots' track"),
    (["--seeds", "test"], "salt"),
    (["--seeds", "holdout"], "unknown seed set"),
    (["--workers", "0"], "--workers must be >= 1"),
])
def test_bad_arguments_fail_before_any_work(tmp_path, capsys, monkeypatch, argv, match):
    monkeypatch.delenv("SWARM_LEADERBOARD_SALT", raising=False)
    out = tmp_path / "out"
    status = lb.main(CLI_FAST + ["--out", str(out)] + argv)
    assert status == 2
    assert match in capsys.readouterr().err
    assert not (out / "records.jsonl").exists()


def test_an_output_directory_that_cannot_be_made_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert lb.main(CLI_FAST + ["--out", str(blocker / "out")]) == 2
    err = capsys.readouterr().err
    assert "cannot create the output directory" in err and "--out" in err


def test_an_unreachable_ray_cluster_is_a_clear_error(tmp_path, capsys, monkeypatch):
    ray = pytest.importorskip("ray")

    def refuse(*args, **kwargs):
        raise ConnectionError("Failed to connect to Ray cluster at 10.0.0.1:1")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", refuse)
    status = lb.main(CLI_FAST + ["--workers", "1", "--out", str(tmp_path), "--backend", "ray",
                                 "--ray-address", "10.0.0.1:1"])
    assert status == 2
    err = capsys.readouterr().err
    assert "cannot reach the Ray cluster at '10.0.0.1:1'" in err
    records = tmp_path / "records.jsonl"
    assert not records.exists() or records.stat().st_size == 0  # no episode ran


def test_existing_records_need_resume(tmp_path, capsys):
    (tmp_path / "records.jsonl").write_text('{"x": 1}\n')
    assert lb.main(CLI_FAST + ["--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_rerunning_a_finished_plan_shows_it_again(reference, tmp_path, capsys):
    import shutil

    ref_dir, _ = reference
    shutil.copy(ref_dir / "records.jsonl", tmp_path / "records.jsonl")
    before = (tmp_path / "records.jsonl").read_bytes()
    capsys.readouterr()
    assert lb.main(CLI_FAST + ["--workers", "1", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "already holds all" in captured.err
    assert "0 episodes run" in captured.out + captured.err
    assert (tmp_path / "records.jsonl").read_bytes() == before
    assert (tmp_path / "leaderboard.json").read_text() == \
        (ref_dir / "leaderboard.json").read_text()
    # a part of the plan, or another plan's records, still needs --resume
    lines = before.splitlines(keepends=True)
    (tmp_path / "records.jsonl").write_bytes(b"".join(lines[:-1]))
    assert lb.main(CLI_FAST + ["--workers", "1", "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_parse_policy():
    assert lb.parse_policy("hierarchical") == lb.PolicySpec("hierarchical", "registered",
                                                            "hierarchical")
    spec = lb.parse_policy("mine=pkg.mod:make_policy")
    assert (spec.label, spec.kind, spec.target) == ("mine", "module", "pkg.mod:make_policy")
    spec = lb.parse_policy("sb3:ckpt/ppo.zip")
    assert spec.kind == "sb3" and Path(spec.target).is_absolute()
    assert spec.label == "sb3:ckpt/ppo.zip"


def test_module_callable_policies(tmp_path):
    res = lb.run(MINI, "robots", ["zero=leaderboard_policies:make_zero"],
                 out=tmp_path / "r", workers=1, progress="none", plots=False,
                 module_path=[TESTS])
    assert res.complete
    assert {(r["policy"], r["status"]) for r in res.records} == {("zero", "ok"),
                                                                  ("hierarchical", "ok")}
    assert res.board["ranking"][0]["policy"] in ("zero", "hierarchical")
    res = lb.run(MINI, "both", ["leaderboard_policies:make_split", "hierarchical"],
                 out=tmp_path / "b", workers=1, progress="none", plots=False,
                 module_path=[TESTS])
    assert all(r["status"] == "ok" for r in res.records), [r["error"] for r in res.records]
    assert all(r["metrics"]["reward_group"] is not None for r in res.records)
    with pytest.raises(lb.LeaderboardError, match="not defined"):
        lb.run(MINI, "groups", ["local_repulsion"], out=tmp_path / "g", progress="none")


def test_raising_policy_is_recorded_and_others_continue(tmp_path):
    res = lb.run(TINY, "robots", ["boom=leaderboard_policies:make_raising", "random"],
                 out=tmp_path, workers=2, progress="none", plots=False, module_path=[TESTS])
    assert res.complete and res.n_failed == len(TINY.configs) * len(TINY.dev_seeds)
    failed = [r for r in res.records if r["policy"] == "boom"]
    assert len(failed) == len(TINY.configs) * len(TINY.dev_seeds)
    assert all(r["status"] == "failed" and r["metrics"] is None for r in failed)
    assert all(r["error"] == "RuntimeError: boom at step 4" for r in failed)
    assert all(r["failed_at_step"] == 3 and "make_raising" not in r["error"] for r in failed)
    others = [r for r in res.records if r["policy"] != "boom"]
    assert others and all(r["status"] == "ok" for r in others)
    md = (tmp_path / "leaderboard.md").read_text()
    assert "boom failed: `RuntimeError: boom at step 4`" in md
    board = json.loads((tmp_path / "leaderboard.json").read_text())
    assert board["ranking"][-1]["policy"] == "boom"


# ---------------------------------------------------------------- records and resume


def test_record_store_appends_whole_checked_lines_and_skips_a_truncated_one(tmp_path):
    store = lb.RecordStore(tmp_path / "records.jsonl")
    base = {"suite": "s", "suite_version": 0, "config_hash": "h", "config_id": "c",
            "track": "robots", "policy": "p", "package_version": "0", "status": "ok",
            "metrics": {"paper_time": 5, "x": float("nan"), "y": float("inf")}}
    for seed in range(3):
        written = store.append({**base, "seed": seed})
        assert written["checksum"] == lb.record_checksum(written)
    store.close()
    data = store.path.read_bytes()
    assert data.count(b"\n") == 3 and b"NaN" not in data and b"Infinity" not in data
    store.path.write_bytes(data + b'{"suite": "s", "seed": 3, "polic')
    records, problems = store.load()
    assert [r["seed"] for r in records] == [0, 1, 2]
    assert records[0]["metrics"] == {"paper_time": 5, "x": None, "y": None}
    assert len(problems) == 1 and "line 4 is truncated" in problems[0]


def test_cli_workers_1_and_2_give_the_same_records(reference, tmp_path):
    ref_dir, ref_records = reference
    assert lb.main(CLI_FAST[:-1] + ["--workers", "2", "--out", str(tmp_path)]) == 0
    records, problems = _read(tmp_path / "records.jsonl")
    assert not problems
    assert _comparable(records) == _comparable(ref_records)
    n_tasks = len(TINY.configs) * len(TINY.dev_seeds) * len(
        [p for p, b in lb.BUILTIN_POLICIES.items() if "robots" in b.tracks and b.available])
    assert len(records) == n_tasks
    for d in (ref_dir, tmp_path):
        md = (d / "leaderboard.md").read_text()
        board = json.loads((d / "leaderboard.json").read_text())
        for policy in {r["policy"] for r in records}:
            assert f"| {policy} |" in md
            assert policy in board["policies"]
            assert policy in {e["policy"] for e in board["ranking"]}
        assert {c["id"] for c in board["configs"]} == {c.id for c in TINY.configs}
    assert (ref_dir / "leaderboard.json").read_text() == \
        (tmp_path / "leaderboard.json").read_text()
    for png in ("paper_time.png", "score.png", "metrics.png"):
        assert (tmp_path / png).stat().st_size > 1000


def test_resume_after_stop_gives_the_same_records(reference, tmp_path):
    _, ref_records = reference
    argv = CLI_FAST + ["--workers", "1", "--out", str(tmp_path)]
    assert lb.main(argv + ["--stop-after", "5"]) == 1  # incomplete
    assert len(_read(tmp_path / "records.jsonl")[0]) == 5
    assert lb.main(argv + ["--resume"]) == 0
    records, problems = _read(tmp_path / "records.jsonl")
    assert not problems and len(records) == len(ref_records)
    assert _comparable(records) == _comparable(ref_records)
    assert lb.main(argv + ["--resume"]) == 0  # nothing left: no duplicates
    assert len(_read(tmp_path / "records.jsonl")[0]) == len(ref_records)
    assert len(store_lines(tmp_path)) == len(ref_records)


def store_lines(d):
    return [ln for ln in (d / "records.jsonl").read_text().splitlines() if ln.strip()]


def test_resume_after_a_truncated_last_line(reference, tmp_path, capsys):
    _, ref_records = reference
    path = tmp_path / "records.jsonl"
    lines = [json.dumps(r) for r in ref_records[:5]]
    path.write_text("\n".join(lines[:4]) + "\n" + lines[4][: len(lines[4]) // 2])
    assert lb.main(CLI_FAST + ["--workers", "1", "--out", str(tmp_path), "--resume"]) == 0
    assert "truncated" in capsys.readouterr().err
    records, problems = _read(path)
    assert not problems
    assert len(store_lines(tmp_path)) == len(ref_records)
    assert _comparable(records) == _comparable(ref_records)


def test_resume_after_a_real_kill(reference, tmp_path):
    _, ref_records = reference
    path = tmp_path / "records.jsonl"
    code = "import sys; from swarm_envs.leaderboard import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", code] + CLI_FAST +
                            ["--workers", "1", "--out", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and proc.poll() is None:
            if path.exists() and path.read_bytes().count(b"\n") >= 3:
                break
            time.sleep(0.02)
        if proc.poll() is not None:
            pytest.skip("the run finished before it could be killed")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    n_before = len(_read(path)[0])
    assert 3 <= n_before < len(ref_records)
    assert lb.main(CLI_FAST + ["--workers", "1", "--out", str(tmp_path), "--resume"]) == 0
    records, _ = _read(path)
    assert len(store_lines(tmp_path)) == len(ref_records)
    assert _comparable(records) == _comparable(ref_records)


# ------------------------------------------------------------------------ SB3 and Ray


def test_sb3_checkpoint_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from baselines.sb3 import META_ATTR, make_vec_env, save

    cfg = MINI.configs[0]
    venv = make_vec_env(cfg.scenario, "groups", n_worlds=1, seed=0, normalize=False,
                        **cfg.env_arguments())
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    setattr(model, META_ATTR, {"scenario": cfg.scenario, "control": "groups",
                               "kind": "group", "env_kwargs": {}, "obs_norm": None})
    path = save(model, tmp_path / "ppo.zip")
    res = lb.run(MINI, "groups", [f"ppo=sb3:{path}"], out=tmp_path / "out", workers=1,
                 progress="none", plots=False)
    assert {r["policy"]: r["status"] for r in res.records} == {"ppo": "ok",
                                                                "hierarchical": "ok"}
    ppo = next(r for r in res.records if r["policy"] == "ppo")
    assert ppo["policy_spec"] == "sb3:ppo.zip" and ppo["policy_source"] == "sb3:ppo.zip"
    assert ppo["policy_sha256"] == lb.registry.file_sha256(path)
    with pytest.raises(lb.LeaderboardError, match="acts for group agents"):
        lb.run(MINI, "robots", [f"sb3:{path}"], out=tmp_path / "r", progress="none")
    # another checkpoint at the same path: --resume plays its episodes again
    model.learn(64)
    save(model, path)
    log = io.StringIO()
    again = lb.run(MINI, "groups", [f"ppo=sb3:{path}"], out=tmp_path / "out", workers=1,
                   progress="none", plots=False, resume=True, log=log)
    assert (again.n_new, again.n_skipped) == (1, 1)
    assert "policy 'ppo': its checkpoint, module or spec changed" in log.getvalue()
    new = next(r for r in again.records if r["policy"] == "ppo")
    assert new["status"] == "ok" and new["policy_sha256"] == lb.registry.file_sha256(path)
    assert new["policy_sha256"] != ppo["policy_sha256"]


def test_ray_backend_gives_the_same_records(reference, tmp_path):
    ray = pytest.importorskip("ray")
    _, ref_records = reference
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        res = lb.run(TINY, "robots", ["hierarchical", "random"], out=tmp_path,
                     backend="ray", progress="none", plots=False)
    finally:
        ray.shutdown()
    assert res.complete
    wanted = {k: r for k, r in _comparable(ref_records).items()
              if r["policy"] in ("hierarchical", "random")}
    assert _comparable(res.records) == wanted
