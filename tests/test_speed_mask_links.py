"""mask_links' fast paths (issue 16): the same tables as numpy's set routines give."""

from types import SimpleNamespace

import numpy as np
import pytest

from egograph.frontend import mask_links as ml


def _arrays(rng):
    yield np.zeros(0, np.int64)
    yield np.array([5], np.int64)
    yield np.array([3, 3, 3], np.int64)
    for n in (2, 7, 40, 700):
        yield rng.integers(-6, 9, size=n).astype(np.int64)
        yield np.sort(rng.integers(0, 4, size=n)).astype(np.int64)[::-1].copy()


def test_unique_matches_numpy_for_every_output():
    rng = np.random.default_rng(0)
    for a in _arrays(rng):
        u, first, inv, cnt = np.unique(a, return_index=True, return_inverse=True, return_counts=True)
        assert np.array_equal(ml._unique(a), u)
        got = ml._unique(a, index=True, inverse=True, counts=True)
        for g, w in zip(got, (u, first, inv, cnt)):
            assert np.array_equal(g, w) and g.dtype == w.dtype, a
        gu, gi = ml._unique(a, index=True)
        assert np.array_equal(gi, first)
        gu, gc = ml._unique(a, counts=True)
        assert np.array_equal(gc, cnt)


def test_isin_matches_numpy():
    rng = np.random.default_rng(1)
    for a in _arrays(rng):
        for b in _arrays(rng):
            assert np.array_equal(ml._isin(a, b), np.isin(a, b))


def _window(rng, L=8, K=300, masks=5):
    frames = []
    for j in range(L):
        ids = np.sort(rng.choice(4 * K, size=K, replace=False)).astype(np.int64)
        own = rng.integers(0, masks + 1, size=K).astype(np.int64)
        tracked = rng.random(K) < 0.2  # points on masks the tracker has relabelled (track labels)
        own[tracked] = -(rng.integers(0, 3, size=int(tracked.sum())) + 1)
        P = rng.normal(size=(K, 3)) + own[:, None] * 0.05
        P[rng.random(K) < 0.1] = np.nan
        frames.append((ids, own, P))
    return frames


def test_reference_tables_with_given_centroids_are_the_same():
    rng = np.random.default_rng(2)
    for trial in range(5):
        frames = _window(rng)
        cents = [ml.mask_centroids(o, P) for _, o, P in frames]
        for ref in (0, 3, len(frames) - 1):
            a = ml.reference_tables(frames, ref, 0.3)
            b = ml.reference_tables(frames, ref, 0.3, cents)
            assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a, b))
    with pytest.raises(ValueError, match="centroid tables"):
        ml.reference_tables(frames, 0, 0.3, cents[:-1])


def test_motion_record_centroids_follow_a_relabelled_owner_array():
    rng = np.random.default_rng(3)
    own = rng.integers(0, 4, size=50).astype(np.int64)
    rec = SimpleNamespace(own=own, P=rng.normal(size=(50, 3)))
    first = ml.cached_centroids(rec)
    assert ml.cached_centroids(rec) is first  # cached while ``own`` is the same array
    rec.own = np.where(own == 2, -7, own)  # what MotionDetector.relabel does: a new array
    ids, C = ml.cached_centroids(rec)
    want_ids, want_C = ml.mask_centroids(rec.own, rec.P)
    assert -7 in ids and np.array_equal(ids, want_ids) and np.array_equal(C, want_C)
