"""``offline`` on open-loop input (closed.py): the batch solve warm-started from the keyframe pass, GNC only
when a loop factor is an outlier there, and the stats shared with the plain ``offline``."""

import numpy as np
from test_backend_loops import cam_err, loop_cfg, revisit_problem, run

from egograph.backend import make_estimator
from egograph.backend.synthetic import make_problem
from egograph.config import Config
from factors.records import FactorRecord


def test_gnc_is_skipped_when_every_loop_is_an_inlier_and_rejects_an_injected_wrong_loop():
    pb, ident = revisit_problem()
    true = pb.T_world_camera_true
    good = make_estimator("offline", loop_cfg())
    fin_good = run(good, pb.results)
    b = good.stats()["batch"]
    assert b["solver"] == "gnc-tls" and b["loops"] >= 3 and b["gnc"].startswith("skipped")
    assert good.stats()["loop_closures"]["rejected_offline"] == 0

    # the same run with one wrong loop factor slipped in before the batch: two objects across the room
    bad = make_estimator("offline", loop_cfg())

    class Inject:  # run() calls finalize(): add the wrong loop first
        def __init__(self, est):
            self.est = est

        def __getattr__(self, name):
            return getattr(self.est, name)

        def finalize(self):
            layer = self.est.layer
            ks = sorted(k for k in layer.poses if layer.keys.decode(k)[0] == "landmark")
            a, c = ks[0], ks[len(ks) // 2]
            assert np.linalg.norm(layer.poses[a][:3, 3] - layer.poses[c][:3, 3]) > 0.5
            sig = np.array([0.05] * 3 + [0.02] * 3)
            self.est.live.records.append(FactorRecord("loop", (a, c), np.eye(4), sig, True, 1199, None))
            return self.est.finalize()

    fin_bad = run(Inject(bad), pb.results)
    b = bad.stats()["batch"]
    assert b["gnc"] == "ran" and b["loops"] == good.stats()["batch"]["loops"] + 1
    assert bad.stats()["loop_closures"]["rejected_offline"] == 1  # the wrong one, and only it
    assert cam_err(fin_bad.cameras, true) < cam_err(fin_good.cameras, true) + 0.005


def test_both_offline_estimators_report_the_batch_the_same_way():
    pb = make_problem(n_frames=120, n_static=10, n_moving=1, obs_per_frame=5, seed=4, move_frames=30)
    plain = make_estimator("offline", Config())
    run(plain, pb.results)
    pb2, _ = revisit_problem()
    closed = make_estimator("offline", loop_cfg())
    run(closed, pb2.results[:400])
    for est, live in ((plain, "online"), (closed, "online-slam")):
        s = est.stats()
        assert s["mode"] == "offline" and s["live_mode"] == live
        assert {"factors", "keys", "num_factors", "num_keys", "error_before", "error_after"} <= set(s["batch"])
        assert s["batch"]["num_factors"] == sum(s["batch"]["factors"].values())
