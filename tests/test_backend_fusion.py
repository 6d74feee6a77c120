"""A fusion leaves one object whose estimate uses both histories."""

import numpy as np
from scipy.spatial.transform import Rotation

from egograph.backend import make_estimator
from egograph.backend.offline import merge_aliases, repoint
from egograph.backend.synthetic import camera_loop, perturb
from egograph.config import Config
from egograph.geometry import invert_pose, make_pose
from egograph.observations import FrameResult, Merge, Observation
from factors.records import FactorRecord

SIG = 0.02
Q90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # the second track labelled the box axes differently


def two_tracks(n=160, seed=0):
    """Object seen as track 1 (frames 0..79) and as track 2 (frames 80..159,
    axes relabelled by 90 deg about z), merged at frame 159."""
    rng = np.random.default_rng(seed)
    cams = camera_loop(n, 30.0, period_s=n / 30.0)
    T_wo = make_pose(Rotation.from_euler("z", 0.4).as_matrix(), np.array([1.0, 1.0, 0.9]))
    results, world = [], []
    for t in range(n):
        j = 1 if t < n // 2 else 2
        T = T_wo if j == 1 else T_wo @ make_pose(Q90, np.zeros(3))
        Z = perturb(invert_pose(cams[t]) @ T, SIG, SIG, rng)
        world.append((cams[t] @ Z)[:3, 3])
        ext = np.array([0.4, 0.2, 0.1]) if j == 1 else np.array([0.2, 0.4, 0.1])
        obs = Observation(j, t, int(t * 1e9 / 30), Z, ext, SIG, SIG, False, 300)
        merges = [Merge(1, 2, t)] if t == n - 1 else []
        results.append(FrameResult(t, int(t * 1e9 / 30), cams[t], [], [obs], merges))
    return results, T_wo, np.array(world)


def run(mode, results, robust="none"):
    cfg = Config()
    cfg.backend.robust_kernel = robust
    est = make_estimator(mode, cfg)
    for r in results:
        est.update(r)
    return est, est.finalize()


def test_online_fusion_uses_both_histories():
    results, T_wo, world = two_tracks()
    est, fin = run("online", results)
    assert set(fin.objects) == {1}
    T = fin.objects[1].T_world_object
    # with Gaussian noise and the tight fusion the fused centre is the mean of all 160 observations
    np.testing.assert_allclose(T[:3, 3], world.mean(axis=0), atol=1e-3)
    assert np.linalg.norm(T[:3, 3] - T_wo[:3, 3]) < 0.01
    # rotation stays in the kept track's labelling, the extent is relabelled into it
    assert np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ T_wo[:3, :3]).as_rotvec()) < 0.01
    np.testing.assert_allclose(fin.objects[1].extent, [0.4, 0.2, 0.1], atol=1e-9)
    # the information of both: variance sigma^2 / 160 instead of / 80
    np.testing.assert_allclose(np.diag(fin.objects[1].covariance)[3:], SIG**2 / 160, rtol=0.1)
    assert est.stats()["factors"]["fusion"] == 1


def test_offline_fusion_repoints_removed_factors():
    results, T_wo, world = two_tracks(seed=1)
    est, fin = run("offline", results)
    assert set(fin.objects) == {1}
    batch = est.stats()["batch"]["factors"]
    assert "fusion" not in batch  # re-pointed, not linked
    assert batch["object_prior"] == 160
    assert {r.keys for r in est.batch_records} == {(est.keys.landmark(1, 0),)}  # one key carries both
    np.testing.assert_allclose(fin.objects[1].T_world_object[:3, 3], world.mean(axis=0), atol=1e-6)
    # per-frame: the removed track's early frames show the fused estimate (in its own labelling)
    e2 = fin.per_frame[100][2].T_world_object
    np.testing.assert_allclose(e2[:3, 3], fin.objects[1].T_world_object[:3, 3], atol=1e-9)
    np.testing.assert_allclose(e2[:3, :3], fin.objects[1].T_world_object[:3, :3] @ Q90, atol=1e-9)


def test_repoint_hand_computed():
    D = make_pose(Q90, np.zeros(3))
    M = make_pose(np.eye(3), np.array([1.0, 2, 3]))
    r, k, a = 11, 22, 33
    recs = [
        FactorRecord("object_prior", (r,), M, np.ones(6), True, 0, 2),
        FactorRecord("object_obs", (a, r), M, np.ones(6), True, 0, 2),
        FactorRecord("link", (r, a), M, np.ones(6), False, 0, 2),
        FactorRecord("fusion", (k, r), D, np.ones(6), False, 0, 1),
    ]
    out = repoint(recs, {r: (k, D)})
    assert len(out) == 3  # the fusion collapses
    np.testing.assert_allclose(out[0].measurement, M @ invert_pose(D))
    assert out[1].keys == (a, k)
    np.testing.assert_allclose(out[1].measurement, M @ invert_pose(D))
    assert out[2].keys == (k, a)
    np.testing.assert_allclose(out[2].measurement, D @ M)


def test_merge_aliases_transitive():
    results, _, _ = two_tracks(n=40)
    # a third track fused into track 2 before track 2 is fused into 1
    extra = Observation(5, 10, 0, results[10].observations[0].T_camera_object, np.ones(3) * 0.1, SIG, SIG, False, 10)
    results[10].observations.append(extra)
    results[25].merges.append(Merge(2, 5, 25))
    est, fin = run("offline", results)
    al = merge_aliases(est.layer)
    L = est.keys.landmark
    assert al[L(2, 0)][0] == L(1, 0) and al[L(5, 0)][0] == L(1, 0)
    assert set(fin.objects) == {1}


def test_merge_of_a_track_born_and_fused_in_one_frame_is_a_no_op():
    """The tracker hands the observation of a track created and fused in the
    same frame to the kept track: the layer never saw the removed id, so the
    merge changes nothing and is not counted as a dropped measurement."""
    T_wc = np.eye(4)
    Z = make_pose(np.eye(3), np.array([0.0, 0.0, 2.0]))
    obs = [Observation(1, 0, 0, Z, np.array([0.2, 0.2, 0.2]), SIG, SIG, False, 100)]
    est = make_estimator("online", Config())
    est.update(FrameResult(0, 0, T_wc, [], obs, []))
    obs2 = [Observation(1, 1, 33_000_000, Z, np.array([0.2, 0.2, 0.2]), SIG, SIG, False, 100)]
    out = est.update(FrameResult(1, 33_000_000, T_wc, [], obs2, [Merge(1, 5, 1)]))
    assert est.stats()["dropped_observations"] == 0
    assert est.layer.merges == []
    np.testing.assert_allclose(out[1].T_world_object[:3, 3], [0.0, 0.0, 2.0], atol=1e-9)
    # a merge INTO a track the graph never saw is still reported
    est.update(FrameResult(2, 66_000_000, T_wc, [], [], [Merge(9, 1, 2)]))
    assert est.stats()["dropped_observations"] == 1
