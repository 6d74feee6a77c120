"""Duplicates in hindsight on the smoothed map (egograph/backend/hindsight.py)."""

import numpy as np

from egograph.backend.hindsight import fold_pairs, hindsight_pairs
from egograph.config import Config


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def fold(pos, ext, emb, n_obs, rot=None):
    L = Config().loops
    pos, ext = np.asarray(pos, dtype=np.float64), np.asarray(ext, dtype=np.float64)
    rot = np.tile(np.eye(3), (len(pos), 1, 1)) if rot is None else rot
    return fold_pairs(pos, rot, ext, emb, np.asarray(n_obs), L.second_pass_colocated_per_size,
                      L.second_pass_colocated_floor_m, L.second_pass_colocated_max_m, L.second_pass_colocated_min_similarity,
                      L.second_pass_fragment_max_observations, L.second_pass_fragment_min_similarity)


MUG, TABLE, BOOK = unit([1, 0, 0]), unit([0, 1, 0]), unit([0, 0, 1])


def test_one_object_tracked_twice_at_one_place_is_folded_into_the_better_observed_track():
    # two long-lived tracks of one mug 2 cm apart (the second one has more observations: it is kept)
    pos = [[0, 0, 0], [0.02, 0, 0], [1.0, 0, 0]]
    ext = [[0.1, 0.08, 0.08], [0.12, 0.08, 0.08], [0.1, 0.08, 0.08]]
    assert fold(pos, ext, [MUG, unit([1, 0.1, 0]), MUG], [40, 300, 50]) == [(1, 0, "co-located")]


def test_co_located_furniture_needs_to_be_within_ten_centimetres():
    # two cabinets of one model 35 cm apart (centres; a third of their size): two objects
    pos = [[0, 0, 0], [0.35, 0, 0]]
    ext = [[1.6, 1.3, 0.45], [1.6, 0.9, 0.5]]
    assert fold(pos, ext, [TABLE, TABLE], [300, 300]) == []
    assert fold([[0, 0, 0], [0.08, 0, 0]], ext, [TABLE, TABLE], [300, 300]) == [(0, 1, "co-located")]


def test_a_small_object_inside_a_big_box_that_looks_different_stays():
    # a 25 cm object standing inside a 1.6 m shelf's box, 2 cm from its centre
    pos = [[0, 0, 0], [0.02, 0, 0]]
    ext = [[1.6, 0.9, 0.5], [0.25, 0.17, 0.14]]
    assert fold(pos, ext, [TABLE, unit([1, 1.2, 0])], [300, 300]) == []  # cosine 0.77


def test_look_alikes_side_by_side_are_never_folded():
    # a row of identical mugs 12 cm apart (edge to edge 2 cm), all well observed, and a mug on a
    # table: the mug's centre is above the table's box
    pos = [[0, 0, 0], [0.12, 0, 0], [0.24, 0, 0], [3.0, 0, 0.80], [3.0, 0, 0.37]]
    ext = [[0.1, 0.08, 0.08]] * 3 + [[0.1, 0.08, 0.08], [1.2, 0.8, 0.74]]
    emb = [MUG, MUG, MUG, MUG, TABLE]
    assert fold(pos, ext, emb, [50, 50, 50, 3, 400]) == []


def test_a_fragment_inside_a_box_is_folded_only_when_it_looks_like_it():
    table = np.array([0.0, 0.0, 0.37])
    pos = [table, table + [0.4, 0.2, 0.1], [2.0, 0, 0.37], [2.3, 0.1, 0.3]]
    ext = [[1.2, 0.8, 0.74], [0.3, 0.2, 0.3], [1.2, 0.8, 0.74], [0.3, 0.2, 0.3]]
    # a piece of the first table seen once; a book in the second table's box (a different look)
    emb = [TABLE, unit([0.1, 1, 0]), TABLE, BOOK]
    assert fold(pos, ext, emb, [400, 1, 400, 2]) == [(0, 1, "fragment")]
    # observed often, the same piece is an object of its own (not a fragment, not co-located)
    assert fold(pos, ext, emb, [400, 60, 400, 2]) == []


def test_the_fragment_test_is_in_the_kept_boxs_frame():
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rot = np.stack([R, np.eye(3)])
    ext = [[2.0, 0.2, 0.5], [0.2, 0.1, 0.1]]
    along = R @ np.array([0.8, 0, 0])  # inside the long, rotated box
    across = R @ np.array([0, 0.5, 0])  # beyond its 0.1 m half-width
    assert fold([[0, 0, 0], along], ext, [TABLE, TABLE], [100, 1], rot) == [(0, 1, "fragment")]
    assert fold([[0, 0, 0], across], ext, [TABLE, TABLE], [100, 1], rot) == []


def test_missing_embeddings_never_fold():
    assert fold([[0, 0, 0], [0.01, 0, 0]], [[0.1, 0.1, 0.1]] * 2, [None, MUG], [10, 10]) == []


def test_revisits_need_disjoint_time_spans():
    pos = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    ext = np.array([[0.2, 0.1, 0.1]] * 2)
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 10], [20, 30]]), 0.15, 0.8, 0.7) == [(0, 1)]
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 25], [20, 30]]), 0.15, 0.8, 0.7) == []
