"""Broken measurements and solver faults are dropped and logged; the run goes on."""

import logging

import numpy as np
import pytest

import factors.noise
from egograph.backend import make_estimator
from egograph.backend.synthetic import make_problem
from egograph.config import Config
from egograph.errors import ConfigError
from egograph.observations import Observation


def small_problem():
    return make_problem(n_frames=90, n_static=6, n_moving=0, obs_per_frame=6, seed=2, period_s=3.0)


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_nan_measurement_is_dropped_and_logged(mode, caplog):
    pb = small_problem()
    Z = pb.results[10].observations[0].T_camera_object.copy()
    Z[0, 3] = np.nan
    bad = Observation(99, 10, pb.results[10].timestamp_ns, Z, np.ones(3), 0.02, 0.02, False, 100)
    skew = Observation(98, 11, pb.results[11].timestamp_ns, np.diag([2.0, 1, 1, 1]), np.ones(3), 0.02, 0.02, False, 100)
    pb.results[10].observations.append(bad)
    pb.results[11].observations.append(skew)
    est = make_estimator(mode, Config())
    with caplog.at_level(logging.WARNING, logger="egograph.backend"):
        for r in pb.results:
            est.update(r)
        fin = est.finalize()
    msgs = [r.getMessage() for r in caplog.records]
    assert any("frame 10, track 99" in m and "non-finite" in m for m in msgs)
    assert any("frame 11, track 98" in m and "orthonormal" in m for m in msgs)
    assert 99 not in fin.objects and 98 not in fin.objects
    assert est.stats()["dropped_observations"] == 2
    for j, e in fin.objects.items():
        assert np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]) < 0.03


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_indeterminant_system_does_not_stop_the_run(mode, caplog, monkeypatch):
    """A factor with (practically) zero information on a new key makes GTSAM
    throw IndeterminantLinearSystemException: its track's factors are dropped,
    the solver is rebuilt, the other tracks and later frames carry on."""
    monkeypatch.setattr(factors.noise, "MAX_SIGMA", 1e300)  # let the bad factor past validation
    pb = small_problem()
    Z = pb.results[20].observations[0].T_camera_object.copy()
    pb.results[20].observations.append(Observation(77, 20, pb.results[20].timestamp_ns, Z, np.ones(3), 1e200, 1e200,
                                                   False, 100))
    est = make_estimator(mode, Config())
    with caplog.at_level(logging.WARNING, logger="egograph.backend"):
        for r in pb.results:
            est.update(r)
        fin = est.finalize()
    st = est.stats()
    assert st["solver_faults"] >= 1
    assert any("frame 20, track 77" in r.getMessage() and "GTSAM fault" in r.getMessage() for r in caplog.records)
    assert 77 not in fin.objects
    assert set(fin.objects) == set(range(6))
    for j, e in fin.objects.items():
        assert np.all(np.isfinite(e.T_world_object))
        assert np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]) < 0.03


def test_invalid_camera_pose_keeps_running(caplog):
    pb = small_problem()
    pb.results[5].T_world_camera = np.full((4, 4), np.nan)
    est = make_estimator("online-slam", Config())
    with caplog.at_level(logging.WARNING, logger="egograph.backend"):
        for r in pb.results:
            est.update(r)
    assert any("frame 5: input camera pose invalid" in r.getMessage() for r in caplog.records)
    assert np.all(np.isfinite(est.camera_pose(5)))
    assert est.stats()["invalid_camera_poses"] == 1


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown back-end mode"):
        make_estimator("batch", Config())
    cfg = Config()
    cfg.backend.robust_kernel = "lorentz"
    with pytest.raises(ConfigError, match="robust kernel"):
        make_estimator("online", cfg)
    cfg = Config()
    cfg.backend.trajectory_preset = "euroc"
    with pytest.raises(ConfigError, match="trajectory_preset"):
        make_estimator("online-slam", cfg)
