"""The leaderboard's suite v1: v0's entries unchanged, and the scenes with walls."""

from __future__ import annotations

import numpy as np

import swarm_envs.leaderboard as lb
from swarm_envs.scenarios import SCENARIOS, make_scenario, place_robots


def test_v1_holds_v0_unchanged_and_the_walled_scenes_with_stable_hashes():
    v0, v1 = lb.SUITES["v0"], lb.SUITES["v1"]
    assert v1.version == 1 and v1.hash == "3ffa32d0275e"
    assert v1.configs[:len(v0.configs)] == v0.configs
    assert v0.hash == "275874fa0951"  # frozen: adding v1 leaves v0 as it was
    assert {c.id: c.hash for c in v1.configs[len(v0.configs):]} == {
        "bottleneck-40x2-stall": "be6595064e7b",
        "bottleneck-40x2-door3": "34b0c0214434",
        "corridor-40x2": "6387d501bbdd",
        "cross_corridors-4x10": "09a0a35b67e1",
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
        assert dict(c.env_kwargs) == {"n_wall_points": 4}
        sc = make_scenario(c.scenario, **c.kwargs)
        assert sc.obstacles and sc.hierarchical.repulsion.walls
        place_robots(sc, np.random.default_rng(0))


def test_v0_bottleneck_stays_blind_to_walls_as_its_records_were_measured():
    """The scene's defaults give the robots wall repulsion and wall observations; v0's
    entry pins both off, so its episodes are those of its published records."""
    from swarm_envs.env import parallel_env

    cfg = lb.SUITES["v0"].config("bottleneck-40x2")
    env = parallel_env(cfg.scenario, **cfg.env_arguments())
    assert env.observer.n_wall_points == 0
    assert not env.sim.hierarchical_gains.repulsion.walls
    default = parallel_env("bottleneck", n_robots=40)
    assert default.observer.n_wall_points > 0 and default.sim.hierarchical_gains.repulsion.walls
