"""The README is a specification: every python block in it runs, its scenario table is the
registry's, and its links lead to files."""

import os
import re
from pathlib import Path

import pytest

from swarm_envs.scenarios import scenario_table

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_quickstart_blocks():
    """The quickstart shows an env, a scripted baseline, rendering and PPO training."""
    text = "\n".join(BLOCKS)
    assert len(BLOCKS) >= 3
    for needle in ("parallel_env", "HierarchicalPolicy", "render", "train_ppo"):
        assert needle in text, needle


def test_readme_blocks_run(tmp_path, monkeypatch):
    """Run the blocks in order in one namespace, as a reader would paste them."""
    if any("stable_baselines3" in b or "train_ppo" in b for b in BLOCKS):
        pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in BLOCKS:
        exec(compile(block, str(README), "exec"), namespace)  # noqa: S102


def test_readme_scenario_table_is_the_registry():
    """The table is ``scenario_table()`` verbatim: a registered scenario is listed, with
    the summary and paper reference of its definition."""
    assert scenario_table() in README.read_text()


def test_readme_and_results_links_lead_to_files():
    """Every relative link of the README, docs/design.md and docs/results/*.md names a
    file."""
    docs = [README, README.parent / "docs" / "design.md",
            *sorted((README.parent / "docs" / "results").glob("*.md"))]
    for doc in docs:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" not in target:
                assert (doc.parent / target).exists(), (doc.name, target)
