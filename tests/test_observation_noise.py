"""The observation covariance that goes into the graph (issue 15): ``sigma_t``
from the per-point depth noise model ``sigma(z) = k z^2`` of the detection's
points (``frontend/noise.py``), not from a constant."""

import numpy as np

from egograph.config import Config
from egograph.frontend.noise import C_EXTENT, centre_depth_sigma, observation_noise
from egograph.tracking.tracker import Tracker
from tracking_builders import det, frame


def _cluster(z, n, side=0.04, seed=0):
    """``n`` points of a ``side``-wide cube around (0, 0, z) (camera at the origin, looking along +z)."""
    rng = np.random.default_rng(seed)
    return np.array([0.0, 0.0, z]) + rng.uniform(-side / 2, side / 2, size=(n, 3))


def _sigma_t(z, n):
    tr = Tracker(Config())
    r = tr.step(frame(0, cam=(0.0, 0.0, 0.0)), [det(1, _cluster(z, n))])
    (ob,) = r.observations
    return ob.sigma_t, ob


def test_centre_depth_sigma_is_the_weighted_mean_standard_error():
    k = 0.0015
    assert np.isclose(centre_depth_sigma(np.full(16, 2.0), k), k * 4.0 / 4.0)  # k z^2 / sqrt(n)
    z = np.array([1.0, 3.0])
    assert np.isclose(centre_depth_sigma(z, k), 1.0 / np.sqrt((k * 1.0) ** -2 + (k * 9.0) ** -2))
    assert centre_depth_sigma(np.array([np.nan]), k) == float("inf") and centre_depth_sigma(z, 0.0) == 0.0


def test_a_far_noisy_detection_gets_a_larger_sigma_than_a_near_clean_one():
    near, _ = _sigma_t(1.0, 400)
    far, ob = _sigma_t(4.0, 10)
    assert far > 1.5 * near
    # the depth term is the points' own model (k = lifting.depth_noise_k), not C_DEPTH z^2 / sqrt(n)
    z = _cluster(4.0, 10)[:, 2]
    e = np.max(ob.extent)
    assert np.isclose(far, np.hypot(centre_depth_sigma(z, Config().lifting.depth_noise_k), C_EXTENT * e))
    assert not np.isclose(far, observation_noise(10, ob.extent, float(np.median(z)))[0])
    # at one depth, more points give a smaller sigma
    assert _sigma_t(4.0, 400)[0] < far


def test_noise_free_depth_leaves_the_partial_view_term():
    s, _ = observation_noise(10, np.array([0.2, 0.1, 0.1]), 4.0, np.full(10, 4.0), 0.0)
    assert np.isclose(s, C_EXTENT * 0.2)
