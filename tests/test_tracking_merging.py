"""Eq. 6 on known voxel sets, the voxel -> tracks candidate search, and voxel utilities."""

import numpy as np
import pytest

from egograph.frontend.boxes import box_pca
from egograph.observations import Detection
from egograph.tracking.merging import (
    duplicate_count,
    merge_candidates,
    merge_ratio,
    merge_tracks,
    shared_voxel_counts,
)
from egograph.tracking.frameset import FrameSet
from egograph.tracking.track import Track
from egograph.tracking.voxels import bounded_downsample, pack_cells, unpack_keys, voxel_downsample, voxel_keys


def cells_to_points(cells, size):
    return (np.asarray(cells, dtype=np.float64) + 0.5) * size


def row(x0, n):
    """n voxels in a row along x starting at cell x0."""
    return np.array([[x0 + k, 0, 0] for k in range(n)])


def test_merge_ratio_by_hand():
    # |V_i| = 10, |V_j| = 10, 4 shared -> |V_i u V_j| = 16 -> (20 - 16) / 20 = 0.2
    assert merge_ratio(10, 10, 16) == pytest.approx(0.2)
    assert merge_ratio(10, 10, 10) == pytest.approx(0.5)  # identical sets: the maximum
    assert merge_ratio(3, 5, 8) == 0.0  # disjoint
    assert merge_ratio(0, 0, 0) == 0.0


def test_shared_voxel_counts_on_known_sets():
    s = 0.03
    A = voxel_keys(cells_to_points(row(0, 10), s), s)
    B = voxel_keys(cells_to_points(row(6, 10), s), s)  # shares cells 6..9 with A
    C = voxel_keys(cells_to_points(row(100, 3), s), s)  # shares nothing
    D = voxel_keys(cells_to_points(row(8, 1), s), s)  # inside A and B
    pairs, inter, sizes = shared_voxel_counts([A, B, C, D])
    assert sizes.tolist() == [10, 10, 3, 1]
    got = {tuple(p): int(n) for p, n in zip(pairs.tolist(), inter)}
    assert got == {(0, 1): 4, (0, 3): 1, (1, 3): 1}  # C is in no pair
    # Eq. 6 over tau = 0.3: A-B is 0.2, A-D is 1/11, B-D 1/11: none
    assert merge_candidates([A, B, C, D], tau=0.3) == []
    cands = merge_candidates([A, B, C, D], tau=0.15)
    assert [(a, b) for a, b, _ in cands] == [(0, 1)] and cands[0][2] == pytest.approx(0.2)
    # "involve" restricts to pairs with a flagged member
    assert merge_candidates([A, B, C, D], tau=0.0, involve=np.array([False, False, False, True])) == [
        (0, 3, pytest.approx(1 / 11)),
        (1, 3, pytest.approx(1 / 11)),
    ]


def test_voxel_keys_and_downsample():
    cells = np.array([[0, 0, 0], [-3, 2, 7], [5, -1, -2]])
    np.testing.assert_array_equal(unpack_keys(pack_cells(cells)), cells)
    P = np.array([[0.001, 0.002, 0.003], [0.009, 0.008, 0.007], [0.015, 0.0, 0.0]])
    D = voxel_downsample(P, 0.01)  # first two share voxel (0,0,0): centroid (0.005, 0.005, 0.005)
    np.testing.assert_allclose(D, [[0.005, 0.005, 0.005], [0.015, 0.0, 0.0]])
    np.testing.assert_allclose(voxel_downsample(P[::-1], 0.01), D)  # order independent
    assert len(voxel_keys(P, 0.01)) == 2
    many = np.random.default_rng(0).uniform(0, 1, (20000, 3))
    B, size = bounded_downsample(many, 0.01, 500)
    assert len(B) <= 500 and size > 0.01
    with pytest.raises(ValueError, match="metres"):
        voxel_keys(np.array([[1e9, 0, 0]]), 0.01)


def _track(tid, cells, frames, size=0.01):
    P = cells_to_points(cells, size)
    d = Detection(mask_id=tid, pixel_count=len(P), bbox_2d=(0, 0, 1, 1), points=P, box=box_pca(P))
    t = Track(tid, d, frames[0], voxel_size=size, max_points=100000)
    t.seen_frames = FrameSet(frames)
    return t


def slab(x0, x1):
    return np.array([[x, y, z] for x in range(x0, x1) for y in range(6) for z in range(6)])


def test_merge_tracks_keeps_the_older_id_and_skips_co_observed_pairs():
    # tracks 1 and 3 overlap (cells 0..29 and 10..29 of one slab), 2 is elsewhere
    t1 = _track(1, slab(0, 30), [0, 1])
    t2 = _track(2, slab(100, 110), [1])
    t3 = _track(3, slab(12, 30), [4])
    tracks = {1: t1, 2: t2, 3: t3}
    n1, n3 = len(t1.points), len(t3.points)
    merges = merge_tracks(tracks, dirty={3}, voxel_size=0.03, tau=0.3, frame_index=4)
    assert [(m.kept_id, m.removed_id, m.frame_index) for m in merges] == [(1, 3, 4)]
    # at 3 cm voxels: V_1 = x-voxels 0..9 (10 x 2 x 2), V_3 = 4..9 (6 x 2 x 2), all shared:
    # Eq. 6 = 24 / (40 + 24) = 0.375
    assert merges[0].overlap == pytest.approx(24 / 64)
    assert sorted(tracks) == [1, 2]
    assert len(tracks[1].points) == n1  # t3's cells are a subset of t1's
    assert tracks[1].seen_frames == {0, 1, 4} and tracks[1].merges == merges
    assert n3 < n1
    # the same overlap, but both tracks were detected in frame 1: distinct objects
    u1 = _track(1, slab(0, 30), [0, 1])
    u3 = _track(3, slab(12, 30), [1, 4])
    tracks = {1: u1, 3: u3}
    assert merge_tracks(tracks, dirty={3}, voxel_size=0.03, tau=0.3, frame_index=4) == []
    assert sorted(tracks) == [1, 3]


def test_merge_tracks_chains_within_one_frame():
    # 2 overlaps 1 and 3 overlaps 2's union with 1: all three end up in track 1
    tracks = {1: _track(1, slab(0, 30), [0]), 2: _track(2, slab(0, 27), [1]), 3: _track(3, slab(3, 30), [2])}
    merges = merge_tracks(tracks, dirty={2, 3}, voxel_size=0.03, tau=0.3, frame_index=2)
    assert sorted(tracks) == [1]
    assert sorted((m.kept_id, m.removed_id) for m in merges) == [(1, 2), (1, 3)]


def test_duplicate_count():
    assert duplicate_count({1: {5: 100}, 2: {5: 30, 6: 10}, 3: {6: 50}, 4: {}}) == 1
    assert duplicate_count({1: {5: 100}, 2: {6: 30}}) == 0
