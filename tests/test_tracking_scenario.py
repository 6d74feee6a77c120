"""Scripted scenarios of hand-made Detections through the EgoTrack3D tracker (Eq. 4-6)
and the OSNOM baseline.

Objects are shells of 1 cm voxel cells: points at cell centres ``(ijk + 0.5) * 0.01``,
so voxel downsampling at 1 cm keeps them exactly and point counts can be counted by hand.
"""

import numpy as np
import pytest

from egograph.config import Config
from egograph.errors import InputError
from egograph.frontend.boxes import box_pca, gravity_aligned_canonical
from egograph.geometry import invert_pose
from egograph.observations import ObjectEstimate
from egograph.tracking.merging import duplicate_count
from egograph.tracking.osnom import OsnomTracker
from egograph.tracking.tracker import Tracker
from egograph.types import OrientedBox
from tracking_builders import V, det, frame, pts, shell


def cfg_with(**tracker):
    cfg = Config()
    for k, v in tracker.items():
        setattr(cfg.tracker, k, v)
    return cfg


def as_set(cells):
    return {tuple(c) for c in np.asarray(cells).tolist()}


def test_static_object_keeps_one_id_and_accumulates_points():
    full = shell((0, 0, 0), (29, 19, 9))
    # each frame sees the top face plus one more side
    top = full[full[:, 2] == 9]
    sides = [full[full[:, 0] == 0], full[full[:, 0] == 29], full[full[:, 1] == 0], full[full[:, 1] == 19]]
    tr = Tracker(Config())
    seen = set()
    for i in range(8):
        view = np.unique(np.concatenate([top, sides[i % 4]]), axis=0)
        seen |= as_set(view)
        r = tr.step(frame(i), [det(3, pts(view))])
        assert [s.track_id for s in r.tracks] == [1]
        assert r.tracks[0].num_points == len(seen)  # Eq. 5 union, exact at the 1 cm grid
    t = tr.tracks[1]
    assert as_set(np.floor(t.points / V + 1e-9).astype(int)) == seen
    assert t.first_seen == 0 and t.last_seen == 7 and t.mask_id_counts == {3: sum(3 * len(np.unique(np.concatenate([top, sides[i % 4]]), axis=0)) for i in range(8))}
    assert set(r.timings_ms) == {"association", "update", "merging"}


def test_track_points_are_bounded():
    full = shell((0, 0, 0), (39, 29, 19))
    tr = Tracker(cfg_with(max_points_per_track=1000))
    for i in range(4):
        view = full[full[:, i % 3] == 0] if i < 3 else full
        tr.step(frame(i), [det(1, pts(view))])
    t = tr.tracks[1]
    assert len(tr.tracks) == 1
    assert 0 < len(t.points) <= 1000
    assert t.voxel_size > V  # re-voxelised with a coarser grid
    lo, hi = t.points.min(axis=0), t.points.max(axis=0)
    assert np.all(lo >= 0.0) and np.all(hi <= np.array([0.40, 0.30, 0.20]))  # still the same object


def test_object_leaving_view_persists_unchanged():
    A = pts(shell((0, 0, 0), (19, 19, 19)))
    B = pts(shell((100, 0, 0), (119, 9, 9)))
    tr = Tracker(Config())
    for i in range(3):
        tr.step(frame(i), [det(1, A), det(2, B)])
    box_before = tr.tracks[1].box
    pts_before = tr.tracks[1].points.copy()
    for i in range(3, 10):
        r = tr.step(frame(i), [det(2, B)])
    states = {s.track_id: s for s in r.tracks}
    assert sorted(states) == [1, 2]
    a = states[1]
    assert not a.visible and a.last_seen == 2 and a.first_seen == 0
    np.testing.assert_array_equal(tr.tracks[1].points, pts_before)
    np.testing.assert_array_equal(a.box.center, box_before.center)
    assert states[2].visible and states[2].last_seen == 9


def test_moving_object_points_are_replaced():
    cube = shell((0, 0, 0), (9, 9, 9))
    tr = Tracker(cfg_with(moving_hold_frames=2))
    obs_moving = []
    for i in range(6):  # carried: 2 cm per frame along x
        r = tr.step(frame(i), [det(4, pts(cube + [2 * i, 0, 0]), moving=True)])
        obs_moving.append(r.observations[0].moving)
        t = tr.tracks[1]
        np.testing.assert_allclose(t.points, pts(cube + [2 * i, 0, 0]))  # P_i = P_j
        assert r.tracks[0].moving
    assert all(obs_moving)
    assert len(tr.tracks) == 1
    np.testing.assert_allclose(tr.tracks[1].box.center, [0.05 + 0.10, 0.05, 0.05], atol=1e-9)
    # put down at x + 10 cells; two frames of hold, then static again
    placed = cube + [10, 0, 0]
    states = []
    for i in range(6, 10):
        r = tr.step(frame(i), [det(4, pts(placed), moving=False)])
        states.append(r.tracks[0].moving)
    assert states == [True, True, False, False]  # hold of 2 frames after the last moving detection (frame 5)
    s = tr.summaries()[0]
    assert s.moving_intervals == [(0, 5)]
    # static again: a new face seen accumulates (Eq. 5 union)
    extra = shell((10, 0, 10), (19, 9, 12))
    r = tr.step(frame(10), [det(4, pts(np.concatenate([placed, extra])))])
    assert r.tracks[0].num_points == len(as_set(placed) | as_set(extra))


def _two_partial_views(merge: bool):
    full = shell((0, 0, 0), (59, 19, 19))
    left, right = full[full[:, 0] < 30], full[full[:, 0] >= 30]
    eL, eR = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    eF = (eL + eR) / np.sqrt(2.0)
    tr = Tracker(cfg_with(merge=merge))
    views = [(left, eL)] * 3 + [(right, eR)] * 3 + [(full, eF)] * 2
    results = [tr.step(frame(i), [det(5, pts(c), e)]) for i, (c, e) in enumerate(views)]
    return tr, results


def test_partial_views_become_duplicates_without_merging():
    tr, results = _two_partial_views(merge=False)
    # the right half does not match the left track: IoU 0 (cost 1), Chamfer ~0.15 m (0.3),
    # orthogonal embeddings (0.5): above max_cost 1.6
    assert [len(r.tracks) for r in results] == [1, 1, 1, 2, 2, 2, 2, 2]
    assert duplicate_count({t.track_id: t.mask_id_counts for t in tr.tracks.values()}) == 1
    assert all(not r.merges for r in results)


def test_partial_views_become_one_track_with_merging():
    tr, results = _two_partial_views(merge=True)
    assert [len(r.tracks) for r in results] == [1, 1, 1, 2, 2, 2, 1, 1]
    (m,) = results[6].merges
    assert (m.kept_id, m.removed_id, m.frame_index) == (1, 2, 6)
    # at 3 cm voxels the right half occupies exactly half of the whole's voxels (the cut at
    # x = 0.30 m is a voxel boundary): Eq. 6 = |V_R| / (|V_F| + |V_R|) = 1/3 > 0.3
    assert m.overlap == pytest.approx(1.0 / 3.0)
    t = tr.tracks[1]
    assert t.merges == [m]
    assert len(t.points) == len(shell((0, 0, 0), (59, 19, 19)))
    assert t.first_seen == 0 and t.last_seen == 7
    assert duplicate_count({t.track_id: t.mask_id_counts for t in tr.tracks.values()}) == 0
    # the observation of frame 6 names the kept id
    assert [o.track_id for o in results[6].observations] == [1]


def test_tracks_seen_together_in_one_frame_never_merge():
    full = shell((0, 0, 0), (59, 19, 19))
    left, right = full[full[:, 0] < 30], full[full[:, 0] >= 30]
    tr = Tracker(Config())
    tr.step(frame(0), [det(1, pts(left), np.array([1.0, 0])), det(2, pts(right), np.array([0.0, 1]))])
    assert sorted(tr.tracks) == [1, 2]
    r = tr.step(frame(1), [det(1, pts(full), np.array([1.0, 1]) / np.sqrt(2))])
    assert sorted(tr.tracks) == [1, 2] and not r.merges


def _scene(rng):
    """Five objects over 6 frames, partial views, one detection list per frame."""
    objs = [shell((20 * k, 0, 0), (20 * k + 9 + k, 9, 7)) for k in range(5)]
    embs = [np.eye(8)[k] for k in range(5)]
    frames = []
    for i in range(6):
        dets = []
        for k, c in enumerate(objs):
            if (i + k) % 3 == 0:
                continue  # out of view
            view = c[c[:, (i + k) % 3] != c[:, (i + k) % 3].min()]  # drop one face
            dets.append((k, view, embs[k]))
        frames.append(dets)
    return frames


def _run(frames, mask_of, order_rng):
    tr = Tracker(Config())
    for i, dets in enumerate(frames):
        ds = [det(mask_of[k], pts(view), e) for k, view, e in dets]
        order = order_rng.permutation(len(ds))
        tr.step(frame(i), [ds[j] for j in order])
    return tr


def test_relabelled_mask_ids_give_identical_tracks():
    frames = _scene(np.random.default_rng(0))
    ids_a = {k: 10 + k for k in range(5)}
    perm = np.random.default_rng(7).permutation(5)
    ids_b = {k: 100 + int(perm[k]) for k in range(5)}
    ta = _run(frames, ids_a, np.random.default_rng(1))
    tb = _run(frames, ids_b, np.random.default_rng(2))  # also a different detection order
    assert sorted(ta.tracks) == sorted(tb.tracks) == [1, 2, 3, 4, 5]
    relabel = {ids_a[k]: ids_b[k] for k in range(5)}
    for tid in ta.tracks:
        a, b = ta.tracks[tid], tb.tracks[tid]
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.box.center, b.box.center)
        np.testing.assert_array_equal(a.box.rotation, b.box.rotation)
        assert (a.first_seen, a.last_seen) == (b.first_seen, b.last_seen)
        assert {relabel[m]: n for m, n in a.mask_id_counts.items()} == b.mask_id_counts


def test_observation_is_the_detection_box_in_the_camera_frame_with_stable_axes():
    c = pts(shell((0, 0, 0), (39, 19, 9)))  # 0.4 x 0.2 x 0.1 box
    tr = Tracker(Config())
    f0 = frame(0, cam=(0.2, 0.1, -2.0))
    r0 = tr.step(f0, [det(1, c)])
    (o0,) = r0.observations
    b0 = gravity_aligned_canonical(box_pca(c))
    np.testing.assert_allclose(o0.T_camera_object, invert_pose(f0.T_world_camera) @ b0.pose, atol=1e-12)
    np.testing.assert_allclose(o0.T_camera_object[:3, 3], [0.0, 0.0, 2.05], atol=1e-9)  # centre (0.2, 0.1, 0.05)
    assert o0.num_points == len(c) and o0.sigma_t > 0 and o0.sigma_r > 0
    # the same box given with its axes relabelled (x -> y -> z): the observation must not jump
    pb = box_pca(c)
    Q = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    relabelled = OrientedBox(pb.center, pb.rotation @ Q, np.abs(Q.T) @ pb.extent)
    r1 = tr.step(frame(1, cam=(0.2, 0.1, -2.0)), [det(1, c, box=relabelled)])
    (o1,) = r1.observations
    np.testing.assert_allclose(o1.T_camera_object, o0.T_camera_object, atol=1e-9)
    np.testing.assert_allclose(o1.extent, o0.extent, atol=1e-12)


def test_apply_estimates_replaces_the_box_until_the_next_update():
    c = pts(shell((0, 0, 0), (19, 19, 19)))
    tr = Tracker(Config())
    tr.step(frame(0), [det(1, c)])
    T = np.eye(4)
    T[:3, 3] = [0.12, 0.1, 0.1]
    cov = np.diag([1e-4, 1e-4, 1e-4, 4e-4, 9e-4, 1e-4])
    tr.apply_estimates({1: ObjectEstimate(1, T, np.array([0.2, 0.2, 0.2]), cov), 99: ObjectEstimate(99, T, np.ones(3))})
    (s,) = tr.states(0)
    np.testing.assert_allclose(s.box.center, [0.12, 0.1, 0.1])
    np.testing.assert_allclose(s.covariance, np.diag([4e-4, 9e-4, 1e-4]))
    # out of view: the estimate stays
    r = tr.step(frame(1), [])
    np.testing.assert_allclose(r.tracks[0].box.center, [0.12, 0.1, 0.1])
    # observed again: BOX_PCA(P_i) until the back end answers
    r = tr.step(frame(2), [det(1, c)])
    np.testing.assert_allclose(r.tracks[0].box.center, [0.1, 0.1, 0.1], atol=1e-9)
    assert r.tracks[0].covariance is None and len(tr.tracks) == 1


@pytest.mark.parametrize(
    "bad, msg",
    [
        (lambda d: setattr(d, "points", np.zeros((0, 3))), "points must be"),
        (lambda d: setattr(d, "points", np.full((4, 3), np.nan)), "non-finite"),
        (lambda d: setattr(d, "box", OrientedBox(np.zeros(3), np.eye(3), np.array([0.1, 0.0, 0.1]))), "extent"),
        (lambda d: setattr(d, "embedding", np.array([np.inf, 0.0])), "embedding"),
    ],
)
def test_bad_detections_raise_input_error_naming_the_frame(bad, msg):
    d = det(42, pts(shell((0, 0, 0), (4, 4, 4))))
    bad(d)
    with pytest.raises(InputError, match=msg) as e:
        Tracker(Config()).step(frame(3), [d])
    assert e.value.frame == 3 and "mask id 42" in str(e.value)


def test_embedding_size_change_is_an_input_error():
    c = pts(shell((0, 0, 0), (4, 4, 4)))
    tr = Tracker(Config())
    tr.step(frame(0), [det(1, c, np.ones(4) / 2)])
    with pytest.raises(InputError, match="embedding has 3 values") as e:
        tr.step(frame(1), [det(1, c, np.ones(3))])
    assert e.value.frame == 1


def test_osnom_matches_by_point_distance_and_keeps_everything():
    cfg = Config()  # osnom_gate_m 0.5, lambda_dist 1, lambda_feat 0.5, max_cost 0.6
    tr = OsnomTracker(cfg)
    cube = shell((0, 0, 0), (9, 9, 9))
    e = np.array([1.0, 0.0])
    r = tr.step(frame(0), [det(1, pts(cube), e), det(2, pts(cube + [200, 0, 0]), e)])
    assert [s.track_id for s in r.tracks] == [1, 2]
    # object 1 moved 0.3 m (cost 0.3 <= 0.6): same id, its point and box are the latest detection's
    r = tr.step(frame(1), [det(1, pts(cube + [30, 0, 0]), e)])
    assert [s.track_id for s in r.tracks] == [1, 2]
    np.testing.assert_allclose(tr.tracks[1].location, [0.35, 0.05, 0.05])
    np.testing.assert_allclose(r.tracks[0].box.center, [0.35, 0.05, 0.05], atol=1e-9)
    # 0.3 m away but a contradicting appearance (s = -1: cost 0.3 + 1.0): a new object
    r = tr.step(frame(2), [det(1, pts(cube + [60, 0, 0]), -e)])
    assert [s.track_id for s in r.tracks] == [1, 2, 3]
    # beyond the 0.5 m gate: a new object; nothing is ever merged or dropped
    r = tr.step(frame(3), [det(1, pts(cube + [130, 0, 0]), e)])
    assert [s.track_id for s in r.tracks] == [1, 2, 3, 4] and not r.merges
    assert [o.track_id for o in r.observations] == [4]
    assert len(tr.summaries()) == 4
