"""The README's quickstart is a specification: every python block in it runs."""

import os
import re
from pathlib import Path

import pytest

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
