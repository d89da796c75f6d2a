"""The survival statistics of examples/reproduce_paper.py on hand-checked cases."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

spec = importlib.util.spec_from_file_location(
    "reproduce_paper", Path(__file__).resolve().parents[1] / "examples" / "reproduce_paper.py")
rp = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rp)


def test_restricted_mean_with_censoring_at_the_horizon_is_the_mean_of_min_t_tau():
    """Runs censored at the horizon: the area under the Kaplan-Meier curve up to it is the
    mean with censored runs at the horizon (a lower bound of the unrestricted mean)."""
    t = np.array([300.0, 500.0, 3000.0, 3000.0])
    c = np.array([False, False, True, True])
    assert rp.restricted_mean(t, c, 3000.0) == pytest.approx(1700.0)
    assert rp.restricted_mean(t[:2], c[:2], 500.0) == pytest.approx(400.0)
    assert rp.restricted_mean(t[2:], c[2:], 3000.0) == 3000.0


def test_restricted_mean_with_an_early_censored_run_follows_kaplan_meier():
    """Times 1 and 3, and one run censored at 2, up to tau = 4: S = 1 on [0, 1), 2/3 on
    [1, 3) and 0 from 3 (the censored run leaves the risk set at 2): area 1 + 4/3."""
    t = np.array([1.0, 2.0, 3.0])
    c = np.array([False, True, False])
    assert rp.restricted_mean(t, c, 4.0) == pytest.approx(1.0 + 2 * 2 / 3)
    # against scipy's own curve integrated on a fine grid
    sf = stats.ecdf(stats.CensoredData(uncensored=[1.0, 3.0], right=[2.0])).sf
    grid = np.linspace(0.0, 4.0, 400_001)
    assert rp.restricted_mean(t, c, 4.0) == pytest.approx(
        np.sum(sf.evaluate(grid[:-1]) * np.diff(grid)), abs=1e-4)


def cell(times, censored=None, seeds=None):
    t = np.asarray(times, float)
    c = np.zeros(len(t), bool) if censored is None else np.asarray(censored, bool)
    tau = float(t.max())
    return {"mean": rp.restricted_mean(t, c, tau), "std": float(t.std(ddof=1)), "times": t,
            "flags": c, "tau": tau, "censored": int(c.sum()),
            "seeds": list(range(len(t))) if seeds is None else seeds}


def test_gain_interval_contains_the_point_and_is_paired_by_seed():
    """A hierarchical method exactly 20 % faster on every seed: every paired resample
    gives 20 %, so the interval is the point; unpaired seeds are refused."""
    base = cell([100.0, 140.0, 90.0, 200.0, 130.0])
    hier = cell(0.8 * base["times"])
    point, lo, hi = rp.gain_interval(base, hier)
    assert point == pytest.approx(0.2) and lo == pytest.approx(0.2) and hi == pytest.approx(0.2)
    noisy = cell(base["times"] * np.array([0.7, 0.9, 0.8, 0.75, 0.85]))
    point, lo, hi = rp.gain_interval(base, noisy)
    assert lo < point < hi and 0.0 < lo and hi < 0.35
    with pytest.raises(ValueError, match="same seeds"):
        rp.gain_interval(base, cell(hier["times"], seeds=[5, 6, 7, 8, 9]))


def test_levene_p_separates_equal_from_unequal_spreads():
    rng = np.random.default_rng(0)
    a = cell(1000 + 5 * rng.standard_normal(20))
    b = cell(1000 + 80 * rng.standard_normal(20))
    assert rp.levene_p(a, b) < 0.001
    assert rp.levene_p(a, cell(1000 + 5 * rng.standard_normal(20))) > 0.05


def test_parse_cells_reads_scenario_size_groups_and_names_a_bad_cell():
    assert rp.parse_cells("headon:100:2,crossing:40:4, epuck:12:4") == [
        ("headon", 100, 2), ("crossing", 40, 4), ("epuck", 12, 4)]
    for bad in ("headon:100", "bottleneck:40:2", "headon:x:2"):
        with pytest.raises(ValueError, match="--cells"):
            rp.parse_cells(bad)


def test_options_reach_the_runs_and_the_report(tmp_path):
    """--eq5, --abstraction-points, --border-slowdown, --catch-up and --offset are recorded
    with every run and named in the table; the baseline's runs do not depend on eq. (5)
    (its groups go straight), so they equal those of the default form seed by seed."""
    common = ["--cells", "headon:4:2", "--seeds", "2", "--distance", "5",
              "--max-cycles", "200", "--workers", "1"]
    lit = rp.main(common + ["--eq5", "paper", "--abstraction-points", "control",
                            "--border-slowdown", "1.5", "--offset", "0.1",
                            "--catch-up", "0.8", "--out", str(tmp_path / "a")])
    assert {r["eq5"] for r in lit["runs"]} == {"paper"}
    assert {r["abstraction_points"] for r in lit["runs"]} == {"control"}
    assert {(r["border_slowdown"], r["offset"]) for r in lit["runs"]} == {(1.5, 0.1)}
    assert {r["catch_up"] for r in lit["runs"]} == {0.8}
    md = (tmp_path / "a" / "table.md").read_text()
    assert "`eq5=paper`" in md and "`offset=0.1` m" in md and "| headon | 4 | 2 |" in md
    assert "`catch_up=0.8`" in md
    eq5 = rp.main(common + ["--eq5", "paper", "--out", str(tmp_path / "b")])
    default = rp.main(common + ["--out", str(tmp_path / "c")])
    keys = ("paper_time", "makespan", "sum_of_costs")
    for a, b in zip(rp.select(eq5["runs"], policy="local_repulsion"),
                    rp.select(default["runs"], policy="local_repulsion"), strict=True):
        assert [a[k] for k in keys] == [b[k] for k in keys]
    assert all("eq5" not in r and "catch_up" not in r for r in default["runs"])
    for bad in (["--offset", "-1"], ["--catch-up", "0"], ["--catch-up", "1.5"]):
        with pytest.raises(SystemExit):
            rp.main(common + bad + ["--out", str(tmp_path / "d")])


def test_sensitivity_sweep_runs_at_the_size_asked_against_that_cells_hierarchical_runs(tmp_path):
    """--sensitivity-size adds its head-on cell and sweeps the baseline's cap there: each
    point's gain is 1 - (hierarchical mean) / (baseline mean) of that cell, the baseline
    run with the cap the point names."""
    res = rp.main(["--cells", "headon:4:2", "--seeds", "2", "--distance", "5",
                   "--max-cycles", "200", "--workers", "1", "--sensitivity",
                   "--sensitivity-size", "6", "--ratios", "1,4",
                   "--out", str(tmp_path / "s")])
    assert ("headon", 6, 2) in [tuple(c) for c in res["cells"]]
    assert res["sensitivity_size"] == 6
    hier, _, _ = rp.stats(res["runs"], policy="hierarchical", scenario="headon", n_robots=6)
    caps = sorted({r["repulsion_cap"] for r in res["sensitivity_runs"]})
    assert [p["repulsion_cap"] for p in res["sensitivity"]] == caps
    for p in res["sensitivity"]:
        runs = [r for r in res["sensitivity_runs"] if r["repulsion_cap"] == p["repulsion_cap"]]
        assert {r["n_robots"] for r in runs} == {6} and len(runs) == 2
        base, _, _ = rp.stats(runs)
        assert p["gain"] == pytest.approx(1.0 - hier / base)
    assert "gain at 6 / 2" in (tmp_path / "s" / "table.md").read_text()
    with pytest.raises(SystemExit):
        rp.main(["--sensitivity", "--sensitivity-size", "1", "--out", str(tmp_path / "t")])
