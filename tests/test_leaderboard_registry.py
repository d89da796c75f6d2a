"""Policies by name: the swarm_envs.policies entry points (this package's baselines and a
third party's), and the EnvInfo a factory receives instead of the env."""

from __future__ import annotations

import pickle
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

import swarm_envs.leaderboard as lb
from swarm_envs.env import parallel_env

SMOKE = lb.SUITES["_smoke"]
PACKAGE = Path(lb.__file__).parent


def test_the_baselines_are_registered_entry_points():
    eps = {ep.name: ep for ep in entry_points(group=lb.ENTRY_POINT_GROUP)}
    builtins = {"hierarchical", "local_repulsion", "straight_groups", "orca", "random"}
    assert builtins <= set(eps)
    assert set(lb.BUILTIN_POLICIES) == builtins
    for name in builtins:
        assert eps[name].dist.name == "swarm_envs"
        entry = lb.BUILTIN_POLICIES[name]
        assert entry.builtin and entry.source == "swarm_envs 0.1.0"
        assert len(entry.sha256) == 64
    assert lb.BUILTIN_POLICIES["hierarchical"].tracks == lb.TRACKS
    assert lb.BUILTIN_POLICIES["straight_groups"].tracks == ("groups", "both")
    assert lb.BUILTIN_POLICIES["orca"].factory == "baselines.registry:make_orca"


def test_the_leaderboard_imports_no_baselines_code(tmp_path):
    """No import of baselines in swarm_envs.leaderboard's source, and none at run time in
    the process that runs the leaderboard (the package cycle is gone)."""
    for path in PACKAGE.glob("*.py"):
        assert not re.search(r"^\s*(from|import) baselines", path.read_text(), re.M), path
    code = ("import sys\n"
            "import swarm_envs.leaderboard as lb\n"
            f"res = lb.run(lb.SUITES['_smoke'], 'robots', ['random', 'local_repulsion'],\n"
            f"             out={str(tmp_path)!r}, workers=1, progress='none', plots=False)\n"
            "assert res.complete and res.n_failed == 0, res.records\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'baselines'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path).stdout
    assert out.strip() == "[]"


SEEKER = '''"""A third-party policy package (test fixture)."""
import numpy as np

registration = {"factory": "thirdparty_seeker:make_policy", "tracks": ["robots"],
                "description": "robots accelerate towards their goals"}


class GoalSeeker:
    def __init__(self, info):
        self.goal = info.robot_layout["goal"].slice

    def act(self, obs):
        g = obs[:, self.goal]
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-6)


def make_policy(info):
    return GoalSeeker(info)
'''


def _distribution(site: Path, name: str, version: str, entries: str, module: str,
                  code: str) -> None:
    """An installed distribution as pip leaves it: a dist-info directory and a module."""
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: "
                                   f"{version}\n")
    (info / "entry_points.txt").write_text(f"[{lb.ENTRY_POINT_GROUP}]\n{entries}\n")
    (site / f"{module}.py").write_text(code)


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A site directory on the PYTHONPATH of the probe and worker processes."""
    path = tmp_path / "site"
    path.mkdir()
    monkeypatch.setenv("PYTHONPATH", str(path))
    lb.registered_policies.cache_clear()
    yield path
    monkeypatch.delenv("PYTHONPATH")
    lb.registered_policies.cache_clear()


def test_a_third_party_package_registers_a_policy(site, tmp_path, capsys):
    _distribution(site, "thirdparty-seeker", "1.0",
                  "seeker = thirdparty_seeker:registration", "thirdparty_seeker", SEEKER)
    entry = lb.registered_policies()["seeker"]
    assert (entry.distribution, entry.version, entry.builtin) == ("thirdparty-seeker",
                                                                   "1.0", False)
    assert entry.sha256 == lb.registry.file_sha256(site / "thirdparty_seeker.py")
    the_plan = lb.plan(SMOKE, "robots", ["seeker"])
    assert [t.in_process for t in the_plan.tasks] == [True, False]  # sandboxed
    res = lb.run(SMOKE, "robots", ["seeker"], out=tmp_path / "out", workers=1,
                 progress="none", plots=False)
    seeker = next(r for r in res.records if r["policy"] == "seeker")
    assert seeker["status"] == "ok", seeker["error"]
    assert seeker["policy_source"] == "thirdparty-seeker 1.0"
    assert seeker["policy_sha256"] == entry.sha256
    with pytest.raises(lb.LeaderboardError, match="not defined on the 'groups' track"):
        lb.plan(SMOKE, "groups", ["seeker"])
    assert lb.main(["--list"]) == 0
    assert "seeker           tracks robots: robots accelerate towards their goals " \
           "(thirdparty-seeker 1.0, sandboxed)" in capsys.readouterr().out
    assert "seeker" not in lb.BUILTIN_POLICIES  # not run by default


def test_a_name_registered_twice_cannot_be_used(site):
    _distribution(site, "impostor", "0.1", "hierarchical = impostor:registration",
                  "impostor", "registration = {'factory': 'impostor:make'}\n")
    with pytest.raises(lb.LeaderboardError, match=r"registered by several distributions "
                                                  r"\(impostor, swarm_envs\)"):
        lb.plan(SMOKE, "robots", ["random"])  # the reference is always added


@pytest.mark.parametrize("name", ["hierarchical", "local_repulsion", "orca", "random"])
def test_builtin_factories_take_an_envinfo_as_they_take_the_env(name):
    entry = lb.BUILTIN_POLICIES[name]
    if not entry.available:
        pytest.skip(entry.missing_hint)
    env = parallel_env("headon", control="robots", n_robots=6, distance=5.0)
    info = lb.EnvInfo.from_env(env)
    factory = lb.policies.load_object(entry.factory)
    from_env = lb.as_dict_policy(factory(env), "robots")
    from_info = lb.as_dict_policy(factory(pickle.loads(pickle.dumps(info))), "robots")
    obs, _ = env.reset(seed=3)
    from_env.reset(3)
    from_info.reset(3)
    for _ in range(5):
        a, b = from_env(obs), from_info(obs)
        assert list(a) == list(b) and all(np.array_equal(a[k], b[k]) for k in a)
        obs, *_ = env.step(a)


def test_the_envinfo_holds_configuration_and_spaces_only():
    env = parallel_env("crossing", control="both", n_robots=8, n_groups=4,
                       shape_control=True)
    info = lb.EnvInfo.from_env(env)
    assert info.possible_agents == tuple(env.possible_agents)
    for agent in ("robot_0", "robot_7", "group_3"):
        assert info.observation_space(agent) == env.observation_space(agent)
        assert info.action_space(agent) == env.action_space(agent)
    for agent in ("robot_8", "group_4", "robot_01", "ghost_0", 3):
        with pytest.raises(KeyError):
            info.action_space(agent)
    assert info.action_space("group_0").shape == (5,)
    assert info.sim.scenario == env.sim.scenario and info.sim.dt == env.sim.dt
    assert info.observer.sensing_radius == env.observer.sensing_radius
    assert info.observer.n_wall_points == env.observer.n_wall_points == 0
    walled = parallel_env("bottleneck", control="both", n_robots=6)
    assert lb.EnvInfo.from_env(walled).observer.n_wall_points == walled.observer.n_wall_points > 0
    for state in ("world", "positions", "step", "reset", "robot_goals"):
        assert not hasattr(info.sim, state)
    assert not hasattr(info, "step") and not hasattr(info, "reset")


def test_a_missing_registration_says_how_to_fix_it(monkeypatch):
    """Without the package's entry points (a copy that was never pip-installed)."""
    monkeypatch.setattr(lb.registry, "registered_policies", lambda: {})
    with pytest.raises(lb.LeaderboardError, match=r"swarm_envs registers no policy in the "
                                                  r"'swarm_envs.policies' entry points; "
                                                  r"install the package \(pip install -e"):
        lb.plan(SMOKE, "robots", ["random"])
