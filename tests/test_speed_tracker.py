"""The tracker's fast paths (issue 16) give the same values as the plain computations."""

import subprocess
import sys

import pytest
from scipy.stats import chi2

from egograph.config import Config
from egograph.tracking.tracker import Tracker


@pytest.mark.parametrize("prob", [0.5, 0.9, 0.95, 0.99, 0.999, 0.99999])
def test_fusion_chi2_threshold_is_scipy_stats_quantile_bit_for_bit(prob):
    cfg = Config()
    cfg.tracker.fusion_chi2_prob = prob
    assert Tracker(cfg)._chi2_threshold == float(chi2.ppf(prob, 3))


def test_fusion_chi2_threshold_does_not_import_scipy_stats():
    code = ("import sys\nfrom egograph.config import Config\nfrom egograph.tracking.tracker import Tracker\n"
            "v = Tracker(Config())._chi2_threshold\nassert 16.2 < v < 16.3, v\n"
            "assert 'scipy.stats' not in sys.modules, 'scipy.stats imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_inside_box_is_the_all_axes_test():
    import numpy as np

    from egograph.tracking.fragments import inside_box
    from egograph.types import OrientedBox

    rng = np.random.default_rng(4)
    for trial in range(50):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        box = OrientedBox(center=rng.normal(size=3) * 0.1, rotation=R, extent=rng.uniform(0.05, 0.5, size=3))
        P = rng.normal(size=(int(rng.integers(0, 3000)), 3)) * 0.3
        for margin in (0.0, 0.03):
            local = (P - box.center) @ R
            want = np.all(np.abs(local) <= box.extent / 2.0 + margin, axis=1)
            got = inside_box(P, box, margin)
            assert got.shape == want.shape and np.array_equal(got, want)
    # on the faces: a point exactly at +-extent/2 along an axis is inside
    box = OrientedBox(center=np.zeros(3), rotation=np.eye(3), extent=np.array([2.0, 4.0, 6.0]))
    assert inside_box(np.array([[1.0, -2.0, 3.0], [1.0, 0.0, 3.0000001]]), box).tolist() == [True, False]
