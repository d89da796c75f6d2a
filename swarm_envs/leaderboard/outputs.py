"""The outputs of a leaderboard: markdown tables (``leaderboard.md``, the summary the
CLI prints) and the plots."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.leaderboard.records import write_file
from swarm_envs.leaderboard.statistics import METRICS, PRIMARY_METRIC


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    v = float(value)
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits}g}"
    if abs(v) >= 100:
        return f"{v:.0f}"
    if abs(v) >= 10:
        return f"{v:.1f}"
    return f"{v:.{digits - 1}f}" if abs(v) >= 1 else f"{v:.{digits}f}"


def _fmt_ci(value: Any, ci: Sequence[Any]) -> str:
    if value is None:
        return "–"
    if ci is None or ci[0] is None:
        return _fmt(value)
    return f"{_fmt(value)} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return out


def summary_markdown(board: Mapping[str, Any]) -> str:
    """The ranking, the primary metric and the score tables (what the CLI prints)."""
    policies = board["policies"]
    lines = [f"## Ranking (suite {board['suite']} v{board['suite_version']} "
             f"[{board['suite_hash']}], track {board['track']}, {board['seed_set']} seeds "
             f"x{len(board['seeds'])})", ""]
    lines += _table(
        ["rank", "policy", "score (geo. mean)", "mean rank", "configs", "episodes",
         "failed"],
        [[str(e["rank"]), e["policy"], _fmt(e["score"]), _fmt(e["mean_rank"]),
          str(e["n_configs"]), str(e["n_episodes"]), str(e["n_failed"])]
         for e in board["ranking"]])
    label = METRICS[PRIMARY_METRIC][0]
    lines += ["", f"## {label}: IQM [95 % CI] (lower is better)", ""]
    rows = []
    for c in board["configs"]:
        cells = board["results"][c["id"]]
        row = [c["id"]]
        for p in policies:
            m = cells[p]["metrics"][PRIMARY_METRIC]
            text = _fmt_ci(m["iqm"], m["iqm_ci"])
            if cells[p]["n_failed"]:
                text += f" ({cells[p]['n_failed']} failed)"
            row.append(text)
        rows.append(row)
    lines += _table(["config"] + list(policies), rows)
    lines += ["", f"## Score: IQM {PRIMARY_METRIC} of {board['reference_policy']} / the "
              "policy's [95 % CI] (above 1 is better)", ""]
    rows = [[c["id"]] + [_fmt_ci(board["results"][c["id"]][p]["score"],
                                 board["results"][c["id"]][p]["score_ci"])
                         for p in policies] for c in board["configs"]]
    lines += _table(["config"] + list(policies), rows)
    return "\n".join(lines) + "\n"


def to_markdown(board: Mapping[str, Any]) -> str:
    """The full ``leaderboard.md``: summary, then every metric per configuration."""
    lines = [f"# swarm_envs leaderboard: suite {board['suite']} v{board['suite_version']}, "
             f"track {board['track']}", "",
             f"Package {board['package_version']}; {board['seed_set']} seeds "
             f"{', '.join(str(s) for s in board['seeds'])}; intervals are 95 % percentile "
             f"bootstraps ({board['n_resamples']} resamples) over episodes; IQM is the "
             "interquartile mean. Statistics are over successful episodes; in the score a "
             "failed episode counts as never finishing.", ""]
    lines += [summary_markdown(board).rstrip("\n"), ""]
    lines += ["## Configurations", ""]
    lines += _table(["config", "hash", "scenario", "arguments"],
                    [[c["id"], f"`{c['config_hash']}`", c["scenario"],
                      ", ".join(f"{k}={v}" for k, v in {**c["kwargs"],
                                                         **c["env_kwargs"]}.items())]
                     for c in board["configs"]])
    for c in board["configs"]:
        cells = board["results"][c["id"]]
        lines += ["", f"## {c['id']} (`{c['config_hash']}`): mean / IQM [95 % CI]", ""]
        header = ["metric"] + list(board["policies"])
        rows = [["episodes (failed)"] + [f"{cells[p]['n']} ({cells[p]['n_failed']})"
                                         for p in board["policies"]]]
        for m, (label, lower) in METRICS.items():
            if all(cells[p]["metrics"][m]["n"] == 0 for p in board["policies"]):
                continue
            row = [f"{label} {'↓' if lower else '↑'}"]
            for p in board["policies"]:
                s = cells[p]["metrics"][m]
                row.append(f"{_fmt(s['mean'])} / {_fmt_ci(s['iqm'], s['iqm_ci'])}"
                           if s["n"] else "–")
            rows.append(row)
        lines += _table(header, rows)
        errors = {p: cells[p]["errors"] for p in board["policies"] if cells[p]["n_failed"]}
        for p, errs in errors.items():
            shown = (" ".join(e.replace("`", "'").split()) for e in errs)
            lines.append(f"\n{p} failed: " + "; ".join(f"`{e}`" for e in shown))
    return "\n".join(lines) + "\n"


def _save(fig: Any, path: Path, dpi: int) -> None:
    """The figure as a PNG at ``path`` (``records.write_file``: a link there is replaced,
    not followed)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    write_file(path, buffer.getvalue())


def write_plots(board: Mapping[str, Any], out: Path) -> list[Path]:
    """``paper_time.png`` (IQM with intervals), ``score.png`` (normalised score) and
    ``metrics.png`` (IQM of six more metrics), grouped by configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = [c["id"] for c in board["configs"]]
    policies = board["policies"]
    x = np.arange(len(configs))
    width = 0.8 / max(1, len(policies))

    def bars(ax: Any, metric: str | None) -> None:
        for k, p in enumerate(policies):
            vals, lo, hi = [], [], []
            for c in configs:
                cell = board["results"][c][p]
                if metric is None:
                    v, ci = cell["score"], cell["score_ci"]
                else:
                    v, ci = cell["metrics"][metric]["iqm"], cell["metrics"][metric]["iqm_ci"]
                v = math.nan if v is None else v
                vals.append(v)
                lo.append(v - ci[0] if ci[0] is not None else 0.0)
                hi.append(ci[1] - v if ci[1] is not None else 0.0)
            ax.bar(x + (k - (len(policies) - 1) / 2) * width, vals, width, label=p,
                   yerr=[np.maximum(lo, 0), np.maximum(hi, 0)], capsize=2)
        ax.set_xticks(x)
        ax.set_xticklabels(configs, rotation=30, ha="right", fontsize=8)

    paths = []
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(configs) + 2), 4))
    bars(ax, PRIMARY_METRIC)
    ax.set_ylabel(f"{METRICS[PRIMARY_METRIC][0]}, IQM and 95 % CI")
    ax.set_title(f"{board['suite']} v{board['suite_version']}, track {board['track']}")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "paper_time.png")
    _save(fig, paths[-1], 120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(configs) + 2), 4))
    bars(ax, None)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_ylabel(f"score vs {board['reference_policy']} (higher is better)")
    ax.set_title(f"normalised score, {board['suite']} v{board['suite_version']}, "
                 f"track {board['track']}")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "score.png")
    _save(fig, paths[-1], 120)
    plt.close(fig)

    more = ["makespan", "success_rate", "collisions_per_robot_minute", "cohesion",
            "stall_fraction", "min_clearance"]
    fig, axes = plt.subplots(2, 3, figsize=(max(9, 1.6 * len(configs) + 4), 6.5))
    for ax, m in zip(axes.ravel(), more, strict=True):
        bars(ax, m)
        ax.set_title(f"{METRICS[m][0]} {'(lower better)' if METRICS[m][1] else ''}",
                     fontsize=9)
    axes.ravel()[2].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    paths.append(out / "metrics.png")
    _save(fig, paths[-1], 110)
    plt.close(fig)
    return paths
