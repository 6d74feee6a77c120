"""Duplicates in hindsight on the smoothed map (egograph/backend/hindsight.py)."""

import numpy as np

from egograph.backend.hindsight import hindsight_pairs


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


MUG, BOOK = unit([1, 0, 0]), unit([0, 0, 1])


def test_revisits_need_disjoint_time_spans():
    pos = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    ext = np.array([[0.2, 0.1, 0.1]] * 2)
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 10], [20, 30]]), 0.15, 0.8, 0.7) == [(0, 1)]
    assert hindsight_pairs(pos, ext, [MUG, MUG], np.array([[0, 25], [20, 30]]), 0.15, 0.8, 0.7) == []


def test_revisits_need_matching_extents_and_appearance_and_pair_once():
    pos = np.array([[0.0, 0, 0], [0.05, 0, 0], [0.1, 0, 0], [3.0, 0, 0], [3.05, 0, 0]])
    ext = np.array([[0.2, 0.1, 0.1], [0.2, 0.1, 0.1], [0.2, 0.1, 0.1], [0.2, 0.1, 0.1], [0.6, 0.1, 0.1]])
    spans = np.array([[0, 10], [20, 30], [40, 50], [0, 10], [20, 30]])
    # 0-1 nearest first; 2 is left alone (each landmark once); 3-4 differ in size
    assert hindsight_pairs(pos, ext, [MUG, MUG, MUG, MUG, MUG], spans, 0.15, 0.8, 0.7) == [(0, 1)]
    # a different look never pairs; the newer one is second in the pair
    assert hindsight_pairs(pos[:2], ext[:2], [MUG, BOOK], spans[:2], 0.15, 0.8, 0.7) == []
    assert hindsight_pairs(pos[:2], ext[:2], [MUG, MUG], spans[[1, 0]], 0.15, 0.8, 0.7) == [(1, 0)]
    assert hindsight_pairs(pos[:2], ext[:2], [None, MUG], spans[:2], 0.15, 0.8, 0.7) == []
