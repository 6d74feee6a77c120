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
