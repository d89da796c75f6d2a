"""Fixtures shared by the test files.

Scenario tests: a test that takes the argument ``scenario_name`` runs once for every
registered scenario (``swarm_envs.scenarios.SCENARIOS``, read when the tests are
collected), and ``scenario_size`` gives that scenario's own small test size (its
definition's ``test_size``). Registering a scenario is all it takes for every scenario
test to run it; no test file lists scenario names or sizes.
"""

from __future__ import annotations

import pytest

from swarm_envs.scenarios import SCENARIOS


def scenario_names() -> list[str]:
    """The names the scenario tests run: every registered scenario, in registry order."""
    return list(SCENARIOS)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "scenario_name" in metafunc.fixturenames:
        metafunc.parametrize("scenario_name", scenario_names())


@pytest.fixture
def scenario_size(scenario_name: str) -> dict:
    """The scenario's test size: keyword arguments of a small instance."""
    return dict(SCENARIOS[scenario_name].test_size)
