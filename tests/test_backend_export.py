"""Graph export: Graphviz, serialisation and the factor/key summary."""

import numpy as np

from egograph.backend import make_estimator
from egograph.backend.export import export_graph
from egograph.config import Config
from egograph.observations import FrameResult, Observation


def test_export_counts_and_files(tmp_path):
    cfg = Config()
    cfg.backend.static_obs_every = 1
    cfg.backend.slam_obs_every = 1
    est = make_estimator("online-slam", cfg)
    Z = np.eye(4)
    Z[2, 3] = 2.0
    for t in range(3):
        T = np.eye(4)
        T[0, 3] = 0.1 * t
        obs = [Observation(7, t, t * 33_000_000, Z, np.ones(3) * 0.2, 0.02, 0.02, False, 100)]
        est.update(FrameResult(t, t * 33_000_000, T, [], obs, []))
    s = export_graph(est, tmp_path)
    # 3 camera priors, 2 odometry, 3 observations of one landmark
    assert s["factors"] == {"camera_prior": 3, "odometry": 2, "object_obs": 3}
    assert s["keys"] == {"x": 3, "l": 1}
    dot = (tmp_path / "graph.dot").read_text()
    assert "l7.0" in dot and "x2" in dot
    assert len((tmp_path / "graph.txt").read_text()) > 100
