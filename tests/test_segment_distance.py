"""The radial distance of a segment to an ellipse and its gradient with respect to the
ellipse (``geometry.segment_distance``): against dense sampling and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_envs import geometry

segment_radial_distance = geometry.segment_radial_distance
segment_radial_distance_gradient = geometry.segment_radial_distance_gradient


def _dense(ellipse: np.ndarray, segment: np.ndarray, k: int = 20001) -> float:
    tau = np.linspace(0.0, 1.0, k)[:, None]
    pts = segment[0] + tau * (segment[1] - segment[0])
    return float(geometry.radial_distance(pts, ellipse).min())


def _cases(seed: int, m: int = 40):
    rng = np.random.default_rng(seed)
    e = np.column_stack([rng.uniform(-1, 1, (m, 2)), rng.uniform(-np.pi, np.pi, m),
                         rng.uniform(1.0, 3.0, m), rng.uniform(0.4, 1.5, m)])
    seg = rng.uniform(-5.0, 5.0, (m, 2, 2))
    return e, seg


def test_distance_matches_dense_sampling() -> None:
    e, seg = _cases(0)
    d, p = segment_radial_distance(e, seg)
    want = np.array([_dense(e[i], seg[i]) for i in range(len(e))])
    # sampling can only miss the minimum from above: d is at most the sampled minimum
    # and close below it
    assert (d <= want + 1e-12).all()
    np.testing.assert_allclose(d, want, atol=1e-5)
    # p* lies on its segment and attains d
    np.testing.assert_allclose(geometry.radial_distance(p, e), d, atol=1e-12)
    cross = ((p - seg[:, 0])[:, 0] * (seg[:, 1] - seg[:, 0])[:, 1]
             - (p - seg[:, 0])[:, 1] * (seg[:, 1] - seg[:, 0])[:, 0])
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)


def test_signs_for_a_wall_apart_touching_and_crossing() -> None:
    e = np.array([[0.0, 0.0, 0.0, 2.0, 1.0]] * 3)
    seg = np.array([[[3.0, -5.0], [3.0, 5.0]],    # 1 m beyond the tip
                    [[2.0, -5.0], [2.0, 5.0]],    # tangent at the tip
                    [[1.0, -5.0], [1.0, 5.0]]])   # through the ellipse
    d, _ = segment_radial_distance(e, seg)
    assert d[0] == pytest.approx(1.0, abs=1e-9)
    assert d[1] == pytest.approx(0.0, abs=1e-9)
    assert d[2] < -0.5


@pytest.mark.parametrize("seed", range(3))
def test_gradient_matches_finite_differences(seed: int) -> None:
    e, seg = _cases(10 + seed)
    d, grad = segment_radial_distance_gradient(e, seg)
    h = 1e-6
    for k in range(5):
        step = np.zeros(5)
        step[k] = h
        up, _ = segment_radial_distance(e + step, seg)
        down, _ = segment_radial_distance(e - step, seg)
        fd = (up - down) / (2 * h)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-4, atol=1e-5,
                                   err_msg=f"component {k}")


def test_moving_the_ellipse_along_the_gradient_changes_the_distance_as_predicted() -> None:
    e, seg = _cases(20)
    d, grad = segment_radial_distance_gradient(e, seg)
    step = 1e-4 * grad / np.linalg.norm(grad, axis=1, keepdims=True)
    after, _ = segment_radial_distance(e + step, seg)
    np.testing.assert_allclose(after - d, 1e-4 * np.linalg.norm(grad, axis=1), rtol=1e-2,
                               atol=1e-9)


def test_mismatched_lengths_are_an_error() -> None:
    with pytest.raises(ValueError, match="segments"):
        segment_radial_distance(np.zeros((2, 5)) + 1.0, np.zeros((3, 2, 2)))
