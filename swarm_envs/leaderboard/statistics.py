"""Statistics of a leaderboard: interquartile means, bootstrap intervals, the score
normalised by the reference baseline, and the ranking.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from swarm_envs.leaderboard.canonical import json_safe
from swarm_envs.leaderboard.policies import REFERENCE_POLICY
from swarm_envs.leaderboard.suites import Suite

#: The metric of the normalised score and the ranking (the paper's time measure:
#: iterations until every robot has passed its group's checkpoint; lower is better).
PRIMARY_METRIC = "paper_time"

#: Per-episode metrics reported (from the sim's episode summary, ``swarm_envs.metrics``),
#: with a label and whether lower is better.
METRICS: dict[str, tuple[str, bool]] = {
    "paper_time": ("paper time (it)", True),
    "makespan": ("makespan (it)", True),
    "mean_arrival_time": ("mean arrival (it)", True),
    "success_rate": ("success rate", False),
    "throughput": ("throughput (1/s)", False),
    "collisions_per_robot_minute": ("collisions / robot-min", True),
    "min_clearance": ("min clearance (m)", False),
    "cohesion": ("cohesion", False),
    "overlap_integral": ("overlap (m^2 s)", True),
    "stall_fraction": ("stall fraction", True),
    "smoothness": ("smoothness (m/s^2)", True),
    "reward_robot": ("robot reward (sum)", False),
    "reward_group": ("group reward (sum)", False),
}

CONFIDENCE = 0.95
N_RESAMPLES = 9999


def iqm(values: Iterable[float]) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x,
    0.25)``, which cuts ``floor(n / 4)`` values at each end); NaN when empty."""
    from scipy import stats

    x = np.asarray(list(values), dtype=np.float64)
    if x.size == 0:
        return math.nan
    return float(stats.trim_mean(x, 0.25))


def _stat_fn(name: str) -> Callable[..., np.ndarray]:
    from scipy import stats

    if name == "mean":
        return lambda x, axis=-1: np.mean(x, axis=axis)
    if name == "iqm":
        return lambda x, axis=-1: stats.trim_mean(x, 0.25, axis=axis)
    raise ValueError(f"unknown statistic {name!r}; valid: mean, iqm")


def _bootstrap_arrays(data: tuple[np.ndarray, ...], statistic: Callable[..., np.ndarray],
                      confidence: float, n_resamples: int, seed: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval's bounds over the samples' last axis (any leading axes
    are samples resampled with the same indices)."""
    from scipy import stats

    params = inspect.signature(stats.bootstrap).parameters
    rng_arg = "rng" if "rng" in params else "random_state"
    res = stats.bootstrap(data, statistic, n_resamples=n_resamples, vectorized=True,
                          confidence_level=confidence, method="percentile", axis=-1,
                          **{rng_arg: np.random.default_rng(seed)})
    return np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)


def _bootstrap(data: tuple[np.ndarray, ...], statistic: Callable[..., np.ndarray],
               confidence: float, n_resamples: int, seed: int) -> tuple[float, float]:
    lo, hi = _bootstrap_arrays(data, statistic, confidence, n_resamples, seed)
    return float(lo), float(hi)


def bootstrap_ci(values: Iterable[float], statistic: str = "iqm",
                 confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean or the IQM (``scipy.stats.bootstrap``,
    resampling the episodes; a fixed generator seed makes it reproducible).

    Returns (NaN, NaN) for fewer than two values, and (v, v) when all values equal v.
    """
    x = np.asarray(list(values), dtype=np.float64)
    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    return _bootstrap((x,), _stat_fn(statistic), confidence, n_resamples, seed)


def bootstrap_cis(rows: Sequence[Sequence[float]], statistic: str = "iqm",
                  confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
                  seed: int = 0) -> list[tuple[float, float]]:
    """``bootstrap_ci`` of each of several samples of one length, bit for bit, from one
    resampling: the generator's draws are the (n_resamples, n) episode indices alone,
    the same for every sample of length n, so one ``scipy.stats.bootstrap`` over the
    stacked samples (resampled together along the last axis) gives each sample's
    interval at a fraction of the cost of one call per sample (whose validation and
    draws dominate for a few episodes)."""
    lengths = sorted({len(r) for r in rows})
    if len(lengths) > 1:
        raise ValueError(f"bootstrap_cis needs samples of one length, got lengths {lengths}")
    if not lengths:
        return []
    x = np.asarray(rows, dtype=np.float64).reshape(len(rows), -1)
    out = [bootstrap_ci(r, statistic, confidence, n_resamples, seed) if r.size < 2
           or np.all(r == r[0]) else None for r in x]
    todo = [i for i, ci in enumerate(out) if ci is None]
    if todo:
        fn = _stat_fn(statistic)

        def per_sample(a: np.ndarray, axis: int = -1) -> np.ndarray:
            # numpy sums a (k, B, n) block in another order than a (B, n) one (the last
            # bit of a mean of ten values differs): one sample at a time
            return np.stack([fn(row, axis=axis) for row in a])

        lo, hi = _bootstrap_arrays((x[todo],), per_sample, confidence, n_resamples, seed)
        for i, low, high in zip(todo, lo.tolist(), hi.tolist(), strict=True):
            out[i] = (low, high)
    return out  # type: ignore[return-value]


def ratio_ci(reference: Iterable[float], values: Iterable[float],
             confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
             seed: int = 0) -> tuple[float, float]:
    """Bootstrap interval of ``IQM(reference) / IQM(values)``, both samples resampled
    independently; (NaN, NaN) with fewer than two values in either."""
    ref = np.asarray(list(reference), dtype=np.float64)
    x = np.asarray(list(values), dtype=np.float64)
    if ref.size < 2 or x.size < 2:
        return math.nan, math.nan
    if np.all(ref == ref[0]) and np.all(x == x[0]):
        value = float(ref[0] / x[0]) if x[0] != 0 else math.nan
        return value, value
    iqm_fn = _stat_fn("iqm")

    def ratio(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return iqm_fn(a, axis=axis) / iqm_fn(b, axis=axis)

    return _bootstrap((ref, x), ratio, confidence, n_resamples, seed)


def _metric_stats(columns: Mapping[str, list[float]]) -> dict[str, dict[str, Any]]:
    """Per metric: the count, mean and IQM of its finite values, with their bootstrap
    intervals (``bootstrap_cis`` over the metrics with as many values)."""
    finite = {m: [v for v in values if v is not None and math.isfinite(v)]
              for m, values in columns.items()}
    out: dict[str, dict[str, Any]] = {}
    for n in sorted({len(x) for x in finite.values()}):
        names = [m for m, x in finite.items() if len(x) == n]
        if n == 0:
            out.update({m: {"n": 0, "mean": None, "mean_ci": [None, None], "iqm": None,
                            "iqm_ci": [None, None]} for m in names})
            continue
        rows = [finite[m] for m in names]
        cis = {s: bootstrap_cis(rows, s) for s in ("mean", "iqm")}
        for k, m in enumerate(names):
            x = finite[m]
            out[m] = {"n": n, "mean": float(np.mean(x)), "mean_ci": list(cis["mean"][k]),
                      "iqm": iqm(x), "iqm_ci": list(cis["iqm"][k])}
    return {m: out[m] for m in columns}


def _cells(records: Iterable[Mapping[str, Any]], suite: Suite, track: str,
           policies: Sequence[str], seeds: Sequence[int]
           ) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    """The records of the evaluation by (config id, policy)."""
    wanted = set(seeds)
    by_cell: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    hashes = {c.hash: c for c in suite.configs}
    for rec in records:
        if (rec.get("suite") != suite.name or rec.get("suite_version") != suite.version
                or rec.get("track") != track or rec.get("config_hash") not in hashes
                or rec.get("policy") not in policies or rec.get("seed") not in wanted):
            continue
        config = hashes[rec["config_hash"]]
        by_cell.setdefault((config.id, rec["policy"]), []).append(rec)
    return by_cell


def _config_results(config: Any, policies: Sequence[str],
                    by_cell: Mapping[tuple[str, str], list[Mapping[str, Any]]]
                    ) -> dict[str, Any]:
    """Per policy on one config: counts, metric statistics, score and primary IQM (a
    failed episode counted as the horizon in the last two)."""
    horizon = config.horizon
    results: dict[str, Any] = {}
    primary: dict[str, list[float]] = {}
    for policy in policies:
        recs = sorted(by_cell.get((config.id, policy), []), key=lambda r: r["seed"])
        ok = [r for r in recs if r.get("status") == "ok"]
        failed = [r for r in recs if r.get("status") != "ok"]
        metrics = _metric_stats({m: [r["metrics"].get(m) for r in ok] for m in METRICS})
        primary[policy] = [float(r["metrics"][PRIMARY_METRIC]) for r in ok] + \
            [float(horizon)] * len(failed)
        results[policy] = {
            "n": len(recs), "n_ok": len(ok), "n_failed": len(failed),
            "errors": sorted({r.get("error") or "" for r in failed})[:3],
            "metrics": metrics,
        }
    ref = primary.get(REFERENCE_POLICY, [])
    for policy in policies:
        vals = primary[policy]
        cell = results[policy]
        if ref and vals:
            cell["score"] = iqm(ref) / iqm(vals)
            cell["score_ci"] = list(ratio_ci(ref, vals))
        else:
            cell["score"], cell["score_ci"] = None, [None, None]
        cell["primary_iqm"] = iqm(vals) if vals else None
    return results


def _ranking(results: Mapping[str, Mapping[str, Any]], suite: Suite,
             policies: Sequence[str]) -> list[dict[str, Any]]:
    """Policies by the geometric mean of their scores (ties: fewer failures, then the
    better mean rank by primary IQM)."""
    from scipy.stats import rankdata

    ranks: dict[str, list[float]] = {p: [] for p in policies}
    for config in suite.configs:
        present = [p for p in policies if results[config.id][p]["primary_iqm"] is not None]
        if not present:
            continue
        r = rankdata([results[config.id][p]["primary_iqm"] for p in present])
        for p, value in zip(present, r, strict=True):
            ranks[p].append(float(value))
    ranking = []
    for p in policies:
        scores = [results[c.id][p]["score"] for c in suite.configs
                  if results[c.id][p]["score"] is not None]
        positive = [s for s in scores if s > 0 and math.isfinite(s)]
        geo = float(np.exp(np.mean(np.log(positive)))) if positive else None
        ranking.append({
            "policy": p, "score": geo, "mean_rank": float(np.mean(ranks[p])) if ranks[p]
            else None, "n_configs": len(scores),
            "n_episodes": sum(results[c.id][p]["n"] for c in suite.configs),
            "n_failed": sum(results[c.id][p]["n_failed"] for c in suite.configs),
        })
    ranking.sort(key=lambda e: (-(e["score"] if e["score"] is not None else -math.inf),
                                e["n_failed"],
                                e["mean_rank"] if e["mean_rank"] is not None else math.inf,
                                e["policy"]))
    for i, entry in enumerate(ranking, start=1):
        entry["rank"] = i
    return ranking


def compute_leaderboard(records: Iterable[Mapping[str, Any]], suite: Suite, track: str,
                        policies: Sequence[str], seeds: Sequence[int],
                        seed_set: str = "dev") -> dict[str, Any]:
    """Statistics and ranking from the records of one (suite, track, seeds) evaluation.

    Per configuration and policy: every metric's mean and IQM with 95 % bootstrap
    intervals over the successful episodes, the counts of episodes and failures, and the
    normalised score ``IQM(reference paper_time) / IQM(policy paper_time)`` (above 1:
    faster than the hierarchical baseline to get every robot past its checkpoint), in
    which a failed episode counts as never finishing (``paper_time`` = the horizon).
    Overall: policies ranked by the geometric mean of their scores over the
    configurations (ties: fewer failed episodes, then the better mean rank), with their
    mean rank (by the IQM of ``paper_time``, failures counted as the horizon) beside it.
    """
    by_cell = _cells(records, suite, track, policies, seeds)
    results = {c.id: _config_results(c, policies, by_cell) for c in suite.configs}
    ranking = _ranking(results, suite, policies)
    import swarm_envs

    return json_safe({
        "suite": suite.name, "suite_version": suite.version, "suite_hash": suite.hash,
        "track": track, "seed_set": seed_set, "seeds": list(seeds),
        "package_version": swarm_envs.__version__,
        "primary_metric": PRIMARY_METRIC, "reference_policy": REFERENCE_POLICY,
        "confidence": CONFIDENCE, "n_resamples": N_RESAMPLES,
        "policies": list(policies),
        "configs": [{"id": c.id, "config_hash": c.hash, **c.to_dict()} for c in suite.configs],
        "results": results,
        "ranking": ranking,
    })
