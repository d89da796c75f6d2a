"""The step keeps its behaviour: trajectories, metrics, observations and rewards against
references recorded before the speed work (tests/data/record_reference.py).

Optimisations may reorder floating-point sums, so the comparison allows rounding noise
(amplified a little by contacts over the recorded horizon), far below any physical
effect: positions to 1e-6 m. The horizons are short on purpose: in a crowd, contacts
make the dynamics chaotic and rounding noise grows exponentially after some hundreds of
steps (docs/results/speed.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "data"))
import record_reference as ref  # noqa: E402


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(ref.PATH) as data:
        return dict(data)


@pytest.mark.parametrize("case", sorted(ref.SIM_CASES))
def test_sim_matches_reference(case: str, recorded: dict[str, np.ndarray]) -> None:
    now = ref.sim_trajectory(case)
    np.testing.assert_allclose(now["positions"], recorded[f"{case}/positions"], rtol=0,
                               atol=1e-6, err_msg=f"{case}: positions")
    np.testing.assert_allclose(now["ellipses"], recorded[f"{case}/ellipses"], rtol=0,
                               atol=1e-6, err_msg=f"{case}: ellipses")
    np.testing.assert_allclose(now["metrics"], recorded[f"{case}/metrics"], rtol=1e-6,
                               atol=1e-6, err_msg=f"{case}: step metrics")
    np.testing.assert_allclose(now["summary"], recorded[f"{case}/summary"], rtol=1e-6,
                               atol=1e-6, err_msg=f"{case}: summary")


@pytest.mark.parametrize("case", sorted(ref.ENV_CASES))
def test_env_matches_reference(case: str, recorded: dict[str, np.ndarray]) -> None:
    now = ref.env_trajectory(case)
    np.testing.assert_allclose(now["observations"], recorded[f"{case}/observations"],
                               rtol=1e-5, atol=1e-5, err_msg=f"{case}: observations")
    np.testing.assert_allclose(now["rewards"], recorded[f"{case}/rewards"], rtol=1e-6,
                               atol=1e-6, err_msg=f"{case}: rewards")
