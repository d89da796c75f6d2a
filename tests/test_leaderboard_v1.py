"""The leaderboard's suite v1: v0's entries unchanged, and the scenes with walls."""

from __future__ import annotations

import numpy as np

import swarm_envs.leaderboard as lb
from swarm_envs.scenarios import SCENARIOS, make_scenario, place_robots


def test_v1_holds_v0_unchanged_and_the_walled_scenes_with_stable_hashes():
    v0, v1 = lb.SUITES["v0"], lb.SUITES["v1"]
    assert v1.version == 1 and v1.hash == "a1b7227f27a0"
    assert v1.configs[:len(v0.configs)] == v0.configs
    assert v0.hash == "d5c4ea25ccb4"  # frozen: adding v1 leaves v0 as it was
    assert {c.id: c.hash for c in v1.configs[len(v0.configs):]} == {
        "bottleneck-40x2-stall": "722d73c288e5",
        "bottleneck-40x2-door3": "cd52ea554630",
        "corridor-40x2": "4bb5976f376f",
        "cross_corridors-4x10": "6d1bd745a77c",
    }
    assert v1.dev_seeds == v0.dev_seeds


def test_v1_walled_entries_spell_out_their_geometry_and_are_placeable():
    v1 = lb.SUITES["v1"]
    extra = v1.configs[len(lb.SUITES["v0"].configs):]
    assert {c.scenario for c in extra} == {"bottleneck", "corridor", "cross_corridors"}
    for c in extra:
        # every builder argument that is not a default of the package's robots is named
        defaults = SCENARIOS[c.scenario].defaults
        named = set(c.kwargs)
        geometry = {k for k in defaults if k not in ("robot_radius", "dt", "max_speed",
                                                     "n_robots", "n_groups")}
        assert geometry <= named, geometry - named
        assert c.kwargs["wall_repulsion"] is True
        sc = make_scenario(c.scenario, **c.kwargs)
        assert sc.obstacles and sc.hierarchical.repulsion.walls
        place_robots(sc, np.random.default_rng(0))
