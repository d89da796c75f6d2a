"""The geometry subpackage's face: every name the code uses through it resolves, and a
name set on the package reaches the submodule code that calls it."""

import re
from pathlib import Path

import numpy as np

from swarm_envs import geometry

ROOT = Path(__file__).resolve().parents[1]


def test_every_name_used_through_the_package_resolves():
    """``geometry.<name>`` anywhere in the repository's Python files (the controller's and the
    tests' private names included) is an attribute of the package."""
    used = set()
    for folder in ("swarm_envs", "baselines", "tests", "examples", "benchmarks"):
        for path in (ROOT / folder).rglob("*.py"):
            used |= set(re.findall(r"\bgeometry\.(\w+)", path.read_text()))
    used -= {"py", "frames", "potential_field", "abstraction", "quartic", "one_pair",
             "intersections", "overlap", "ellipses"}  # module names and "geometry.py"
    assert {"radial_distance", "_intersect_pair", "_FLOAT_PAIRS"} <= used
    missing = sorted(name for name in used if not hasattr(geometry, name))
    assert not missing, missing
    assert all(hasattr(geometry, name) for name in geometry.__all__)


def test_a_name_set_on_the_package_reaches_its_callers(monkeypatch):
    """``_intersect_pair`` (module ``one_pair``) calls ``_apart``: patched through the
    package, the patch is what it calls; undone, the original is back everywhere."""
    calls = []
    original = geometry._apart

    def counted(*args):
        calls.append(args)
        return original(*args)

    monkeypatch.setattr(geometry, "_apart", counted)
    assert geometry.one_pair._apart is counted
    # apart, one above the other, but their bounding circles meet
    a, b = [0.0, 0.0, 0.0, 1.0, 0.5], [0.0, 1.8, 0.0, 1.0, 0.5]
    points, coincident = geometry._intersect_pair(a, b)
    assert len(calls) == 1 and points == [] and not coincident
    monkeypatch.undo()
    assert geometry._apart is original and geometry.one_pair._apart is original


def test_a_constant_set_on_the_package_reaches_every_module_that_uses_it(monkeypatch):
    """``_FLOAT_PAIRS`` decides the float path of the intersections and of the overlap
    areas; set to 0 through the package, both take the numpy batch, with the same
    results."""
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(-1, 1, (3, 2)), rng.uniform(-3, 3, 3),
                         rng.uniform(0.5, 2, (3, 2))])
    b = a[::-1].copy()
    floats = geometry.intersect_batched(a, b), geometry.overlap_area_batched(a, b)
    monkeypatch.setattr(geometry, "_FLOAT_PAIRS", 0)
    assert geometry.intersections._FLOAT_PAIRS == geometry.overlap._FLOAT_PAIRS == 0
    batch = geometry.intersect_batched(a, b), geometry.overlap_area_batched(a, b)
    np.testing.assert_array_equal(floats[0][1], batch[0][1])
    np.testing.assert_allclose(floats[0][0], batch[0][0], atol=1e-9)
    np.testing.assert_array_equal(floats[1], batch[1])
