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


def test_centroid_box_bound_is_below_the_box_bound():
    import numpy as np

    from egograph.tracking.chamfer import SampledCloud, centroid_box_bounds, chamfer_lower_bounds

    rng = np.random.default_rng(8)
    A = [SampledCloud(rng.normal(size=(int(rng.integers(1, 300)), 3)) * rng.uniform(0.01, 1.0, 3)
                      + rng.normal(size=3), 256) for _ in range(9)]
    B = [SampledCloud(rng.normal(size=(int(rng.integers(1, 300)), 3)) * 0.3, 256) for _ in range(6)]
    ia, ib = rng.integers(0, 9, 80), rng.integers(0, 6, 80)
    cheap, box = centroid_box_bounds(A, B, ia, ib), chamfer_lower_bounds(A, B, ia, ib)
    assert np.all(cheap <= box + 1e-12) and np.any(cheap > 0)
    assert centroid_box_bounds(A, B, [], []).shape == (0,)
    # two unit squares 2 m apart along z: each centroid is 2 m from the other's box, as every point is
    sq = np.array([[x, y, 0.0] for x in (0, 1) for y in (0, 1)])
    a, b = SampledCloud(sq, 16), SampledCloud(sq + [0, 0, 2.0], 16)
    assert centroid_box_bounds([a], [b], [0], [0])[0] == 2.0


def test_association_is_the_same_without_the_centroid_bound(monkeypatch):
    """The centroid bound only spares the box bound its work: with it replaced by
    0 (no pruning) every match, cost and counter is the same; and it prunes here."""
    import numpy as np

    import egograph.tracking.association as A
    from egograph.config import AssociationConfig
    from tests.tracking_builders import random_object_pairs

    rng = np.random.default_rng(6)
    cfg = AssociationConfig(gate_center_m=0.5)
    sizes = []
    real_box = A.chamfer_lower_bounds
    monkeypatch.setattr(A, "chamfer_lower_bounds", lambda ca, cb, ia, ib: sizes.append(len(ia)) or real_box(ca, cb, ia, ib))
    for trial in range(6):
        objs_t, objs_d = random_object_pairs(rng, 30, 150)

        def pack(objs):
            return A.ObjectSet.build([o[0] for o in objs], [o[1] for o in objs], [o[2] for o in objs])

        T, D = pack(objs_t), pack(objs_d[:20])
        r = A.associate(T, D, cfg)
        with monkeypatch.context() as m:
            m.setattr(A, "centroid_box_bounds", lambda ca, cb, ia, ib: np.zeros(len(ia)))
            w = A.associate(T, D, cfg)
        assert r.matches.tolist() == w.matches.tolist()
        assert np.array_equal(r.match_costs, w.match_costs)
        assert (r.num_candidates, r.num_costed, r.num_iou, r.num_iou_overlap, r.num_chamfer_bounded) == (
            w.num_candidates, w.num_costed, w.num_iou, w.num_iou_overlap, w.num_chamfer_bounded)
    with_bound, without = sizes[0::2], sizes[1::2]
    assert sum(with_bound) < sum(without)  # the centroid bound spared the box bound some pairs
