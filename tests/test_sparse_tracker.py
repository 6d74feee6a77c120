"""The sparse tracker: confidence-weighted box interpolation, static vs dynamic
updates, hard association by anchors, merging with anchor protection, and the
held-object survival count."""

from __future__ import annotations

import numpy as np

from egograph.config import load_config
from egograph.geometry import make_pose
from egograph.sparse.frontend import SparseDetection
from egograph.sparse.tracker import SparseTracker, interpolate_box, merge_duplicates
from egograph.types import CameraIntrinsics, Frame, OrientedBox

K = CameraIntrinsics(fx=100, fy=100, cx=50, cy=40, width=100, height=80)
UP = np.array([0, 0, 1.0])


def _yawed(c, e, yaw):
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    return OrientedBox(np.asarray(c, float), R, np.asarray(e, float))


def _det(c, e=(0.2, 0.1, 0.3), yaw=0.0, conf=1.0, moving=False, anchor=-1, mask_id=1, emb=None):
    box = _yawed(c, e, yaw)
    return SparseDetection(mask_id=mask_id, pixel_count=100, bbox_2d=(10, 10, 20, 20), points=box.corners(), box=box,
                           embedding=emb, moving=moving, confidence=conf, anchor_id=anchor)


def _frame(i):
    return Frame(index=i, timestamp_ns=i * 33_000_000, rgb=np.zeros((80, 100, 3), np.uint8),
                 T_world_camera=make_pose(np.eye(3), np.zeros(3)), intrinsics=K)


def _tracker(**sparse):
    cfg = load_config("configs/sparse.toml", {f"sparse.{k}": v for k, v in sparse.items()})
    return SparseTracker(cfg, meta={})


def test_interpolate_box_hand_computed():
    a = _yawed([0, 0, 0], [1.0, 2.0, 3.0], 0.0)
    b = _yawed([3, 0, 0], [2.0, 2.0, 3.0], 0.3)
    m = interpolate_box(a, 2.0, b, 1.0, UP)  # s = 1/3
    assert np.allclose(m.center, [1, 0, 0])
    assert np.allclose(m.extent, [4 / 3, 2, 3])
    assert np.isclose(np.arctan2(m.rotation[1, 0], m.rotation[0, 0]), 0.1)
    # yaw difference wraps: 170 deg and -170 deg average to 180 deg, not 0
    m2 = interpolate_box(_yawed([0, 0, 0], [1, 1, 1], np.deg2rad(170)), 1, _yawed([0, 0, 0], [1, 1, 1], np.deg2rad(-170)), 1, UP)
    assert np.isclose(abs(np.arctan2(m2.rotation[1, 0], m2.rotation[0, 0])), np.pi)


def test_static_track_is_smoothed_dynamic_takes_the_prediction():
    tr = _tracker()
    tr.step(_frame(0), [_det([1, 0, 0], conf=1.0)])
    tr.step(_frame(1), [_det([1.1, 0, 0], conf=0.5)])
    (t,) = tr.tracks.values()
    assert np.allclose(t.box.center, [1 + 0.1 * 0.5 / 1.5, 0, 0])  # confidence-weighted mean
    tr.step(_frame(2), [_det([1.2, 0, 0], conf=0.5, moving=True)])
    (t,) = tr.tracks.values()
    assert np.allclose(t.box.center, [1.2, 0, 0])  # dynamic: the current prediction


def test_hard_association_overrides_geometry():
    """Two tracks; the held object's detection lands right on the *other*
    track's box (noisy lifting) but carries the anchor of its own track: it
    goes to its own track."""
    tr = _tracker()
    tr.step(_frame(0), [_det([0, 0, 0], mask_id=1, moving=True, anchor=5), _det([1.0, 0, 0], mask_id=2)])
    ids = {t.mask_id_counts.keys().__iter__().__next__(): tid for tid, t in tr.tracks.items()}
    held, other = ids[1], ids[2]
    assert tr.anchor_track[5] == held
    tr.step(_frame(1), [_det([1.0, 0, 0], mask_id=3, moving=True, anchor=5)])
    assert 3 in tr.tracks[held].mask_id_counts and 3 not in tr.tracks[other].mask_id_counts
    assert tr.num_hard == 1
    # without anchoring the same detection is assigned geometrically, to the other track
    tr2 = _tracker(anchoring=False)
    tr2.step(_frame(0), [_det([0, 0, 0], mask_id=1, moving=True, anchor=5), _det([1.0, 0, 0], mask_id=2)])
    tr2.step(_frame(1), [_det([1.0, 0, 0], mask_id=3, moving=True, anchor=5)])
    owner = [tid for tid, t in tr2.tracks.items() if 3 in t.mask_id_counts]
    assert owner == [next(tid for tid, t in tr2.tracks.items() if 2 in t.mask_id_counts)]


def test_merging_by_iou_and_appearance_and_anchor_protection():
    e1 = np.array([1.0, 0.0])
    tr = _tracker()
    tr.step(_frame(0), [_det([0, 0, 0], mask_id=1, emb=e1)])
    # a far-away second view creates a second track (beyond the association gate)
    tr.step(_frame(1), [_det([5, 0, 0], mask_id=2, emb=e1)])
    assert len(tr.tracks) == 2
    a, b = sorted(tr.tracks)
    tr.tracks[b].fused = tr.tracks[a].fused  # now they are duplicates (same box)
    tr.tracks[b]._set_points(tr.tracks[b].points, 1)
    merges = merge_duplicates(tr.tracks, {b}, 0.25, 0.6, 2)
    assert [(m.kept_id, m.removed_id) for m in merges] == [(a, b)] and list(tr.tracks) == [a]
    # dissimilar appearance: no merge
    tr = _tracker()
    tr.step(_frame(0), [_det([0, 0, 0], mask_id=1, emb=e1)])
    tr.step(_frame(1), [_det([5, 0, 0], mask_id=2, emb=np.array([0.0, 1.0]))])
    a, b = sorted(tr.tracks)
    tr.tracks[b].fused = tr.tracks[a].fused
    tr.tracks[b]._set_points(tr.tracks[b].points, 1)
    assert merge_duplicates(tr.tracks, {b}, 0.25, 0.6, 2) == []
    # distinct active anchors protect the pair
    tr = _tracker()
    tr.step(_frame(0), [_det([0, 0, 0], mask_id=1, emb=e1, moving=True, anchor=1)])
    tr.step(_frame(1), [_det([5, 0, 0], mask_id=2, emb=e1, moving=True, anchor=2)])
    a, b = sorted(tr.tracks)
    assert tr.protected(a, b) and not tr.protected(a, a)
    tr.tracks[b].fused = tr.tracks[a].fused
    tr.tracks[b]._set_points(tr.tracks[b].points, 1)
    assert merge_duplicates(tr.tracks, {b}, 0.25, 0.6, 2, tr.protected) == []
    assert merge_duplicates(tr.tracks, {b}, 0.25, 0.6, 2, None) != []


def test_second_part_of_an_anchored_identity_starts_no_track():
    """A split mask: two detections carry the anchor of one track. The larger is
    hard-associated; the other is left out (it would start a duplicate that can
    never merge back, being co-observed). A carried box whose anchor has no
    track is left out too; without anchoring, or with ``anchor_drop_split_parts``
    off (the default, measured better), the part starts a track."""
    tr = _tracker(anchor_drop_split_parts=True)
    tr.step(_frame(0), [_det([0, 0, 0], mask_id=1, moving=True, anchor=5)])
    held = tr.anchor_track[5]
    big = _det([0.05, 0, 0], mask_id=2, moving=True, anchor=5)
    part = _det([0.4, 0, 0], mask_id=3, moving=True, anchor=5)
    part.pixel_count = 40
    orphan = _det([3.0, 0, 0], mask_id=4, moving=True, anchor=9)
    orphan.carried = True
    tr.step(_frame(1), [part, big, orphan])
    assert sorted(tr.tracks) == [held] and tr.num_dropped == 2
    assert tr.tracks[held].mask_id_counts == {1: 100, 2: 100}
    # a lifted detection is preferred over a carried one of the same identity
    carried = _det([0.5, 0, 0], mask_id=5, moving=True, anchor=5)
    carried.carried, carried.pixel_count = True, 500
    tr.step(_frame(2), [carried, _det([0.1, 0, 0], mask_id=6, moving=True, anchor=5)])
    assert 6 in tr.tracks[held].mask_id_counts and 5 not in tr.tracks[held].mask_id_counts
    tr2 = _tracker(anchoring=False)
    tr2.step(_frame(0), [_det([0, 0, 0], mask_id=1, moving=True, anchor=5)])
    tr2.step(_frame(1), [_det([0.05, 0, 0], mask_id=2, moving=True, anchor=5), _det([3.0, 0, 0], mask_id=3, moving=True, anchor=5)])
    assert len(tr2.tracks) == 2
    tr3 = _tracker()
    tr3.step(_frame(0), [_det([0, 0, 0], mask_id=1, moving=True, anchor=5)])
    part = _det([0.4, 0, 0], mask_id=3, moving=True, anchor=5)
    part.pixel_count = 40
    tr3.step(_frame(1), [part, _det([0.05, 0, 0], mask_id=2, moving=True, anchor=5)])
    assert len(tr3.tracks) == 2 and tr3.num_dropped == 0 and tr3.num_hard == 1


# ---------------------------------------------------------------- per-frame segmenters (issue 15)
def _grid(c, e, step=0.02):
    """Points on a ``step`` grid filling the axis-aligned box (c, e)."""
    c, e = np.asarray(c, float), np.asarray(e, float)
    axes = [np.arange(-h + step / 2, h, step) for h in e / 2]
    return c + np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _gdet(c, e, mask_id, emb, points=None):
    box = _yawed(c, e, 0.0)
    P = _grid(c, e) if points is None else points
    return SparseDetection(mask_id=mask_id, pixel_count=10 * len(P), bbox_2d=(10, 10, 20, 20), points=P, box=box,
                           embedding=emb, confidence=1.0)


E1 = np.array([1.0, 0.0])
E2 = np.array([0.0, 1.0])
BIG = ([0.0, 0.0, 0.0], [0.4, 0.2, 0.3])


def test_sparse_fragment_updates_its_track():
    """A split mask: the whole object's detection and a fragment (its points on the
    track's, inside its box) in one frame. The fragment updates the track; its box
    (a part's) is not fused. Without the rule it starts a track that can never merge
    back (co-observed, seen together every time)."""
    for absorb, n_tracks in ((True, 1), (False, 2)):
        tr = _tracker(fragment_absorb=absorb)
        for i in range(3):
            tr.step(_frame(i), [_gdet(*BIG, mask_id=1, emb=E1)])
        whole = _grid(*BIG)
        part = whole[whole[:, 0] > 0.1]
        tr.step(_frame(3), [_gdet(*BIG, mask_id=2, emb=E1), _gdet([0.15, 0, 0], [0.1, 0.2, 0.3], 3, E1, part)])
        assert len(tr.tracks) == n_tracks
        if absorb:
            (t,) = tr.tracks.values()
            assert t.mask_id_counts[3] > 0 and np.allclose(t.box.extent, BIG[1])  # the whole's box, not the part's


def test_sparse_mask_over_two_tracks_is_dropped():
    """Two objects seen side by side (distinct); then one mask covers both: it is
    dropped for the frame (no track absorbs the pair, none starts); with the rule
    off it goes into a track."""
    A, B = ([0.0, 0.0, 0.0], [0.3, 0.2, 0.3]), ([0.5, 0.0, 0.0], [0.3, 0.2, 0.3])
    both = ([0.25, 0.0, 0.0], [0.8, 0.2, 0.3])
    for mode, absorbed in (("drop", False), ("off", True)):
        tr = _tracker(split_merged=mode)
        for i in range(3):
            tr.step(_frame(i), [_gdet(*A, mask_id=1, emb=E1), _gdet(*B, mask_id=2, emb=E2)])
        P = np.concatenate([_grid(*A), _grid(*B)])
        r = tr.step(_frame(3), [_gdet(*both, mask_id=9, emb=E1, points=P)])
        assert any(9 in t.mask_id_counts for t in tr.tracks.values()) == absorbed
        if not absorbed:
            assert len(tr.tracks) == 2 and r.observations == []


def test_merge_duplicates_by_containment_and_split_fragments():
    """A small box inside a big one (IoU 0.05 < merge_iou) merges by containment;
    co-observed tracks only through the split-mask rule (``coseen``)."""
    tr = _tracker()
    tr.step(_frame(0), [_gdet(*BIG, mask_id=1, emb=E1)])
    tr.step(_frame(1), [_gdet([5, 0, 0], [0.1, 0.1, 0.1], mask_id=2, emb=E1)])
    a, b = sorted(tr.tracks)
    tr.tracks[b].fused = _yawed([0.1, 0, 0], [0.1, 0.1, 0.1], 0.0)
    tr.tracks[b]._set_points(tr.tracks[b].points, 1)
    assert merge_duplicates(dict(tr.tracks), {b}, 0.25, 0.6, 2) == []
    assert [(m.kept_id, m.removed_id) for m in merge_duplicates(dict(tr.tracks), {b}, 0.25, 0.6, 2,
                                                                containment_threshold=0.7)] == [(a, b)]
    tr.tracks[b].seen_frames.add(0)  # now co-observed: containment alone is not enough
    assert merge_duplicates(dict(tr.tracks), {b}, 0.25, 0.6, 2, containment_threshold=0.7) == []
    got = []
    merges = merge_duplicates(dict(tr.tracks), {b}, 0.25, 0.6, 2, containment_threshold=0.7,
                              coseen=lambda x, y, c: got.append(c) or c > 0.99)
    assert [(m.kept_id, m.removed_id) for m in merges] == [(a, b)] and np.isclose(got[0], 1.0)
