"""Tracking-quality choices (docs/tracking.md, "Quality choices"): the looser gate
for tracks flagged moving and the merge threshold tau for partial views of big objects.

Objects are voxel cells as in ``test_tracking_scenario.py``: points at cell centres
``(ijk + 0.5) * 0.01``, so 1 cm voxel downsampling keeps them exactly.
"""

import numpy as np
import pytest

from egograph.config import Config
from egograph.tracking.chamfer import chamfer_distance
from egograph.tracking.merging import duplicate_count
from egograph.tracking.tracker import Tracker
from tracking_builders import det, frame, pts, shell


CUBE = shell((0, 0, 0), (1, 1, 1))  # 8 cells, 2 cm across
JUMP = 35  # cells: 0.35 m, far more than the object's size


def test_jump_cost_by_hand():
    # a 2-cell cube shifted by 35 cells along x: the nearest point of every point is the one
    # with the same y, z on the facing side, 0.35 - 0.01 or 0.35 away: mean 0.345 m both ways
    a, b = pts(CUBE), pts(CUBE + [JUMP, 0, 0])
    assert chamfer_distance(a, b) == pytest.approx(0.345)
    # Eq. 4 without embeddings: 1 (IoU 0) + 2 * 0.345 = 1.69, between max_cost 1.6 and max_cost_moving 2.0
    cfg = Config().association
    assert cfg.max_cost < 1.0 + cfg.lambda_chamfer * 0.345 < cfg.max_cost_moving


def _carry_then_jump(moving_before: bool, cfg: Config, wait: int = 0):
    """Three frames at 2 cells per frame (moving or not), ``wait`` frames still, then a
    0.35 m jump seen as a *static* detection (point tracking fails on such jumps)."""
    tr = Tracker(cfg)
    i = 0
    for k in range(3):
        tr.step(frame(i), [det(7, pts(CUBE + [2 * k, 0, 0]), moving=moving_before)])
        i += 1
    for _ in range(wait):
        tr.step(frame(i), [det(7, pts(CUBE + [4, 0, 0]))])
        i += 1
    r = tr.step(frame(i), [det(7, pts(CUBE + [4 + JUMP, 0, 0]))])
    return tr, r


def test_held_object_that_jumps_keeps_its_track():
    cfg = Config()
    tr, r = _carry_then_jump(moving_before=True, cfg=cfg)
    assert list(tr.tracks) == [1]
    assert r.observations[0].track_id == 1
    # the track is still held moving, so its points are replaced (Eq. 5), not unioned
    np.testing.assert_allclose(tr.tracks[1].points, pts(CUBE + [4 + JUMP, 0, 0]))


def test_the_same_jump_of_a_static_track_starts_a_new_one():
    tr, r = _carry_then_jump(moving_before=False, cfg=Config())
    assert sorted(tr.tracks) == [1, 2]
    assert r.observations[0].track_id == 2


def test_the_loose_gate_ends_with_the_moving_hold():
    cfg = Config()
    cfg.tracker.moving_hold_frames = 2
    tr, _ = _carry_then_jump(moving_before=True, cfg=cfg, wait=2)  # last moving detection 3 frames before
    assert sorted(tr.tracks) == [1, 2]
    cfg.association.max_cost_moving = cfg.association.max_cost  # the old single gate
    tr, _ = _carry_then_jump(moving_before=True, cfg=cfg)
    assert sorted(tr.tracks) == [1, 2]


def _slab_then_corner(tau: float):
    """A 60 x 20 x 10 cell slab seen whole (frames 0-2), then only a 9 x 9 cell corner
    of its top face with an unrelated embedding (frame 3). The corner lies on the slab's
    surface but its symmetric Chamfer to the whole slab is large (the slab's far points),
    so Eq. 4 starts a new track; Eq. 6 must then decide."""
    cfg = Config()
    cfg.tracker.merge_tau = tau
    slab = shell((0, 0, 0), (59, 19, 9))
    corner = np.array([(i, j, 9) for i in range(9) for j in range(9)])
    eA, eB = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    tr = Tracker(cfg)
    for i in range(3):
        tr.step(frame(i), [det(1, pts(slab), emb=eA)])
    r = tr.step(frame(3), [det(1, pts(corner), emb=eB)])
    return tr, r


def test_corner_of_a_big_track_merges_at_the_default_tau():
    tr, r = _slab_then_corner(Config().tracker.merge_tau)
    (m,) = r.merges
    assert (m.kept_id, m.removed_id) == (1, 2)
    # 3 cm voxels: the corner covers 3 x 3 voxels of the top layer, all shared with the slab;
    # the slab's shell occupies the 20 x 7 x 4 voxel grid minus its 18 x 5 x 2 interior = 380.
    # Eq. 6: (9 + 380 - 380) / (9 + 380) = 9 / 389
    assert m.overlap == pytest.approx(9.0 / 389.0)
    assert list(tr.tracks) == [1]
    assert duplicate_count({t.track_id: t.mask_id_counts for t in tr.tracks.values()}) == 0


def test_corner_of_a_big_track_stays_a_duplicate_at_tau_0_3():
    tr, r = _slab_then_corner(0.3)
    assert not r.merges and sorted(tr.tracks) == [1, 2]
    assert duplicate_count({t.track_id: t.mask_id_counts for t in tr.tracks.values()}) == 1


def test_moving_flags_of_furniture_sized_objects_are_ignored():
    """A 70 cm slab flagged moving (point tracking near the camera) stays static: Eq. 5
    keeps the union of its views, its state and observations say static; a 9 cm cube
    with the same flags is moving (points replaced)."""
    cfg = Config()
    assert cfg.tracker.max_moving_extent_m == pytest.approx(0.6)
    slab = shell((0, 0, 0), (69, 19, 9))
    left, right = slab[slab[:, 0] < 65], slab[slab[:, 0] >= 5]  # two overlapping 65 cm partial views
    tr = Tracker(cfg)
    views = [left, right, left]
    results = [tr.step(frame(i), [det(3, pts(v), moving=True)]) for i, v in enumerate(views)]
    assert list(tr.tracks) == [1]
    t = tr.tracks[1]
    assert len(t.points) == len(slab)  # the union of both views, not the last one
    assert t.moving_frames == [] and not results[-1].tracks[0].moving
    assert not any(o.moving for r in results for o in r.observations)
    assert tr.summaries()[0].moving_intervals == []

    cube = shell((0, 0, 0), (8, 8, 8))
    tr = Tracker(cfg)
    results = [tr.step(frame(i), [det(3, pts(cube + [2 * i, 0, 0]), moving=True)]) for i in range(3)]
    np.testing.assert_allclose(tr.tracks[1].points, pts(cube + [4, 0, 0]))
    assert all(r.tracks[0].moving and r.observations[0].moving for r in results)
