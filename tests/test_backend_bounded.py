"""``online`` with ``backend.online_bounded``: the iSAM2 graph stays the size of
the map (one combined prior per landmark, the past of objects at rest
retired), and the estimates are those of the full graph."""

from collections import Counter

import numpy as np
import pytest

from egograph.backend import make_estimator
from egograph.backend.layer import fuse_priors
from egograph.backend.summary import summarise_poses
from egograph.backend.synthetic import make_problem, split_track
from egograph.config import Config
from egograph.geometry import make_pose
from factors.noise import pose_sigmas
from factors.records import FactorRecord


def run(pb, bounded: bool, **backend):
    cfg = Config()
    cfg.backend.online_bounded = bounded
    for k, v in backend.items():
        setattr(cfg.backend, k, v)
    est = make_estimator("online", cfg)
    sizes = []
    for r in pb.results:
        est.update(r)
        sizes.append(est.isam.getFactorsUnsafe().nrFactors())
    return est, est.finalize(), np.array(sizes)


@pytest.fixture(scope="module")
def problem():
    pb = make_problem(n_frames=400, n_static=10, n_moving=3, obs_per_frame=8, seed=2, move_frames=40,
                      outlier_rate=0.03)
    split_track(pb, 1, 50)  # a duplicate fused into track 1 (a fusion factor, kept while 1 is at rest)
    return pb


def test_bounded_graph_has_one_prior_per_landmark_and_the_same_estimates(problem):
    full, fin_full, n_full = run(problem, False)
    bnd, fin_bnd, n_bnd = run(problem, True)
    assert set(fin_full.objects) == set(fin_bnd.objects)
    for j, a in fin_full.objects.items():
        b = fin_bnd.objects[j]
        assert np.linalg.norm(a.T_world_object[:3, 3] - b.T_world_object[:3, 3]) < 3e-3, j
        dR = a.T_world_object[:3, :3].T @ b.T_world_object[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.5, j
        # the information of every observation is in the combined prior
        np.testing.assert_allclose(np.diag(b.covariance), np.diag(a.covariance), rtol=0.25)
    recs = bnd.records
    m = Config().backend.online_prior_window
    priors = Counter(r.keys[0] for r in recs if r.kind == "object_prior" and bnd.keys.decode(r.keys[0])[0] == "landmark")
    # per key: at most the window of robust summaries and one combined (non-robust) prior
    assert max(priors.values()) <= m + 1
    assert all(sum(1 for r in recs if r.keys == (k,) and not r.robust) <= 1 for k in priors)
    # motion chains only of objects still moving (track 11 is last seen carried): the others retired
    moving = {j for j, tr in bnd.layer.tracks.items() if tr.moving and tr.merged_into is None}
    assert moving == {11}
    assert {r.track for r in recs if r.kind in ("motion", "link")} == moving
    assert full.stats()["factors"]["link"] > bnd.stats()["factors"]["link"]
    assert bnd.stats()["factors"]["fusion"] == 1
    # the graph iSAM2 holds: as many factors as the map needs, not as observations
    n_keys = len(priors)
    # the landmarks of the 12 objects at rest, of the fused duplicate and the one carried object 11 left
    assert n_keys == len(fin_bnd.objects) + 1
    chain = sum(1 for r in recs if r.track in moving)
    assert n_bnd[-1] == len(recs) <= n_keys * (m + 1) + 1 + chain
    assert n_full[-1] > 3 * n_bnd[-1]
    assert bnd.stats()["factors_added"]["object_prior"] > 3 * sum(priors.values())


def test_bounded_graph_size_does_not_grow_with_length():
    """Twice the sequence, the same map: the graph's size at the end is the same."""
    sizes = []
    for n in (300, 600):
        pb = make_problem(n_frames=n, n_static=8, n_moving=0, obs_per_frame=8, seed=5, period_s=10.0)
        est, _, s = run(pb, True)
        sizes.append((s[-1], len(est.layer.poses)))
    assert sizes[0] == sizes[1]


def test_fuse_priors_is_the_information_sum():
    rng = np.random.default_rng(0)
    T = np.stack([make_pose(np.eye(3), rng.normal(0, 0.02, 3)) for _ in range(6)])
    st = rng.uniform(0.01, 0.05, 6)
    sr = rng.uniform(0.01, 0.05, 6)
    w = np.ones(6)
    a = summarise_poses(T[:4], st[:4], sr[:4], w[:4], None)
    b = summarise_poses(T[4:], st[4:], sr[4:], w[4:], None)
    ra = FactorRecord("object_prior", (7,), a[0], pose_sigmas(a[1], a[2]), True, 3, 1, weight=4)
    rb = FactorRecord("object_prior", (7,), b[0], pose_sigmas(b[1], b[2]), True, 5, 1, weight=2)
    f = fuse_priors(ra, rb)
    assert not f.robust
    allT, allt, allr, _ = summarise_poses(T, st, sr, w, None)
    np.testing.assert_allclose(f.measurement[:3, 3], allT[:3, 3], atol=1e-12)
    np.testing.assert_allclose(f.sigmas, pose_sigmas(allt, allr), rtol=1e-12)
    assert f.weight == 6 and f.keys == (7,) and f.frame == 5


def test_a_fault_during_a_fold_leaves_a_consistent_graph():
    """The solver rejects the update that folds a summary (a GTSAM fault): the
    layer keeps the old combined prior and window, those stay in iSAM2, and
    later folds replace them as usual."""
    pb = make_problem(n_frames=200, n_static=4, n_moving=0, obs_per_frame=4, seed=7)
    cfg = Config()
    est = make_estimator("online", cfg)
    real = est._apply
    faults = []

    def apply(graph, values, pending):
        if not faults and any(r.kind == "object_prior" and not r.robust for r in pending):
            faults.append([r.track for r in pending])
            raise RuntimeError("injected fault")
        return real(graph, values, pending)

    est._apply = apply
    for r in pb.results:
        est.update(r)
        live = {id(x) for x in est.live.values()}
        for tr in est.layer.tracks.values():  # the layer's view of each segment's priors is in the graph
            assert all(id(x) in live for x in tr.window) and (tr.base is None or id(tr.base) in live)
    assert faults and est.stats()["solver_faults"] == 1
    fin = est.finalize()
    seen = {o.track_id for r in pb.results for o in r.observations}
    assert set(fin.objects) == seen and len(seen) >= 2
    for j, e in fin.objects.items():
        assert np.linalg.norm(e.T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]) < 0.02
    priors = Counter(r.keys[0] for r in est.records if r.kind == "object_prior")
    assert max(priors.values()) <= cfg.backend.online_prior_window + 1


def test_online_slam_bounded_bookkeeping_gives_the_same_estimates():
    """online-slam: the smoother's window was already bounded; the bounded
    layer also forgets retired keys once they leave the window and sums the
    corrections of final cameras per landmark (exact: the box shift is
    linear in C_t), so the estimates are the unbounded ones."""
    pb = make_problem(n_frames=360, n_static=8, n_moving=3, obs_per_frame=6, seed=3, move_frames=40,
                      drift_yaw_per_s=0.02, drift_trans_per_s=0.01)
    ests, outs = {}, {}
    for bounded in (False, True):
        cfg = Config()
        cfg.backend.online_bounded = bounded
        cfg.backend.trusted_poses = False
        est = make_estimator("online-slam", cfg)
        per = []
        for r in pb.results:
            per.append({j: e.T_world_object.copy() for j, e in est.update(r).items()})
        ests[bounded], outs[bounded] = est, (per, est.finalize())
    for a, b in zip(outs[False][0], outs[True][0], strict=True):
        assert set(a) == set(b)
        for j in a:
            np.testing.assert_allclose(a[j], b[j], atol=1e-9)
    for j, e in outs[False][1].objects.items():
        np.testing.assert_allclose(e.T_world_object, outs[True][1].objects[j].T_world_object, atol=1e-9)
    full, bnd = ests[False], ests[True]
    assert len(bnd.layer.poses) < len(full.layer.poses) and len(bnd.frozen) < len(full.frozen)
    lag = Config().backend.lag_frames
    assert max(len(f) for f, _ in bnd.layer.obs_frames.values()) <= 3 * lag  # the rest is summed
    assert max(len(f) for f, _ in full.layer.obs_frames.values()) > 100
