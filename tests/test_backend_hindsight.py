"""Duplicates in hindsight on the smoothed map (egograph/backend/hindsight.py)."""

import numpy as np

from egograph.backend.hindsight import fragment_pairs, hindsight_pairs
from egograph.config import Config


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def frags(pos, ext, emb, n_obs, rot=None):
    L = Config().loops
    pos, ext = np.asarray(pos, dtype=np.float64), np.asarray(ext, dtype=np.float64)
    rot = np.tile(np.eye(3), (len(pos), 1, 1)) if rot is None else rot
    return fragment_pairs(pos, rot, ext, emb, np.asarray(n_obs), L.second_pass_fragment_max_observations,
                          L.second_pass_fragment_min_similarity)


MUG, TABLE, BOOK = unit([1, 0, 0]), unit([0, 1, 0]), unit([0, 0, 1])


def test_a_fragment_inside_a_box_is_folded_only_when_it_looks_like_it():
    table = np.array([0.0, 0.0, 0.37])
    pos = [table, table + [0.4, 0.2, 0.1], [2.0, 0, 0.37], [2.3, 0.1, 0.3]]
    ext = [[1.2, 0.8, 0.74], [0.3, 0.2, 0.3], [1.2, 0.8, 0.74], [0.3, 0.2, 0.3]]
    # a piece of the first table seen once; a book in the second table's box (a different look)
    emb = [TABLE, unit([0.1, 1, 0]), TABLE, BOOK]
    assert frags(pos, ext, emb, [400, 1, 400, 2]) == [(0, 1)]
    # observed often, the same piece is an object of its own
    assert frags(pos, ext, emb, [400, 60, 400, 2]) == []


def test_look_alikes_side_by_side_and_objects_on_a_table_are_never_folded():
    # a row of identical mugs 12 cm apart, one seen only twice; a mug seen once on a table: its
    # centre is above the table's box
    pos = [[0, 0, 0], [0.12, 0, 0], [0.24, 0, 0], [3.0, 0, 0.80], [3.0, 0, 0.37]]
    ext = [[0.1, 0.08, 0.08]] * 3 + [[0.1, 0.08, 0.08], [1.2, 0.8, 0.74]]
    emb = [MUG, MUG, MUG, MUG, unit([1, 1, 0])]
    assert frags(pos, ext, emb, [50, 2, 50, 1, 400]) == []


def test_the_fragment_test_is_in_the_kept_boxs_frame():
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rot = np.stack([R, np.eye(3)])
    ext = [[2.0, 0.2, 0.5], [0.2, 0.1, 0.1]]
    along = R @ np.array([0.8, 0, 0])  # inside the long, rotated box
    across = R @ np.array([0, 0.5, 0])  # beyond its 0.1 m half-width
    assert frags([[0, 0, 0], along], ext, [TABLE, TABLE], [100, 1], rot) == [(0, 1)]
    assert frags([[0, 0, 0], across], ext, [TABLE, TABLE], [100, 1], rot) == []


def test_a_fragment_is_folded_once_and_a_bigger_one_is_never_a_fragment():
    pos = [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]
    ext = [[1.0, 0.5, 0.5], [0.3, 0.2, 0.2], [1.2, 0.6, 0.6]]
    # the small piece lies in both big boxes: it goes to the nearer; the bigger one seen twice
    # is not a fragment of the smaller box
    got = frags(pos, ext, [TABLE, TABLE, TABLE], [100, 1, 2])
    assert got == [(0, 1)]


def test_missing_embeddings_never_fold():
    assert frags([[0, 0, 0], [0.01, 0, 0]], [[0.5, 0.5, 0.5], [0.1, 0.1, 0.1]], [TABLE, None], [10, 1]) == []


def test_revisits_need_disjoint_time_spans():
    pos = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    ext = np.array([[0.2, 0.1, 0.1]] * 2)
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 10], [20, 30]]), 0.15, 0.8, 0.7) == [(0, 1)]
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 25], [20, 30]]), 0.15, 0.8, 0.7) == []
