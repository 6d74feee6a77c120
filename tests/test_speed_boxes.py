"""BOX_PCA's fast paths (issue 16) give the same bits as the plain computations."""

import numpy as np
import pytest

from egograph.frontend import boxes
from egograph.frontend.boxes import SELECT_MIN_POINTS, _order_stats, _trimmed_range, box_pca, box_pca_sphere


def _plain_range(local: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """The trimmed range from a full sort of each column (numpy's "linear" quantile, the old code's formula)."""
    n = len(local)
    srt = np.sort(local, axis=0)
    h_lo, h_hi = (n - 1) * q, (n - 1) * (1.0 - q)
    i_lo, i_hi = int(np.floor(h_lo)), int(np.floor(h_hi))

    def at(h: float, i: int) -> np.ndarray:
        j = min(i + 1, n - 1)
        return srt[i] + (h - i) * (srt[j] - srt[i])

    return at(h_lo, i_lo), at(h_hi, i_hi)


def _clouds(rng: np.random.Generator):
    for n in (1, 2, 19, 20, 500, SELECT_MIN_POINTS - 1, SELECT_MIN_POINTS, SELECT_MIN_POINTS + 1, 7001, 25000):
        yield rng.normal(size=(n, 3)) * [0.5, 0.2, 0.05] + [3.0, -2.0, 1.0]
        yield np.round(rng.normal(size=(n, 3)), 1)  # many ties
        yield np.sort(rng.exponential(size=(n, 3)), axis=0)[::-1].copy()  # sorted, descending
        c = np.concatenate([np.full((n // 2, 3), 0.5), rng.normal(size=(n - n // 2, 3))])
        rng.shuffle(c)
        yield c


@pytest.mark.parametrize("q", [0.0, 0.02, 0.1, 0.49])
def test_trimmed_range_is_the_sorted_columns_quantiles(q):
    rng = np.random.default_rng(3)
    for local in _clouds(rng):
        got, want = _trimmed_range(local, q), _plain_range(local, q)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), (len(local), q)


def test_order_stats_falls_back_when_the_sample_misleads():
    # the even sample the cut is taken from holds the smallest (and the largest) values only:
    # the cut keeps too few values on both sides and the whole column is partitioned
    n = 20000
    step = n // 256
    x = np.linspace(1.0, 2.0, n)
    x[::step] = np.concatenate([np.linspace(-2.0, -1.0, len(x[::step]) // 2),
                                np.linspace(5.0, 6.0, len(x[::step]) - len(x[::step]) // 2)])
    ranks = (399, 400, 19599, 19600)
    assert np.array_equal(_order_stats(x, ranks), np.sort(x)[list(ranks)])


def test_order_stats_cut_path_is_taken_and_exact(monkeypatch):
    # on a plain cloud the tails are partitioned alone: the full column is never partitioned
    rng = np.random.default_rng(5)
    x = rng.normal(size=30000)
    calls = []
    real = np.partition

    def spy(a, kth, *args, **kw):
        calls.append(len(a))
        return real(a, kth, *args, **kw)

    monkeypatch.setattr(boxes.np, "partition", spy)
    ranks = (599, 600, 29399, 29400)
    got = _order_stats(x, ranks)
    monkeypatch.undo()
    assert np.array_equal(got, np.sort(x)[list(ranks)])
    assert calls and max(calls) < len(x) // 5


def test_box_pca_sphere_is_box_mean_and_radius_bit_for_bit():
    rng = np.random.default_rng(7)
    for P in _clouds(rng):
        box, m, r = box_pca_sphere(P, 0.02, 0.005)
        want = box_pca(P, 0.02, 0.005)
        mean = P.mean(axis=0)
        assert np.array_equal(box.center, want.center) and np.array_equal(box.rotation, want.rotation)
        assert np.array_equal(box.extent, want.extent)
        assert np.array_equal(m, mean)
        assert r == float(np.sqrt(np.max(np.sum((P - mean) ** 2, axis=1))))


def test_box_pca_sphere_with_a_nonfinite_point_matches_the_separate_calls():
    P = np.random.default_rng(1).normal(size=(50, 3))
    P[3, 1] = np.nan
    box, m, r = box_pca_sphere(P)
    want = box_pca(P)
    assert np.array_equal(box.extent, want.extent)
    assert np.isnan(m[1]) and np.isnan(r)
