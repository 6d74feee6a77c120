"""Pairwise consistency maximisation over loop-closure corrections (egograph.backend.pcm)."""

import gtsam
import numpy as np
import pytest

from egograph.backend.pcm import (
    PCM_CHI2_99,
    Closure,
    adjoint,
    consistent_set,
    max_clique,
    pairwise_chi2,
    se3_log,
)

SIG = np.array([1e-2, 1e-2, 1e-2, 2e-2, 2e-2, 2e-2])  # closure sigmas (rad, m)
COV = np.diag(SIG**2)
ODO = np.array([1e-4, 1e-4, 3e-4, 1e-3, 1e-3, 1e-3])  # per frame
DRIFT = gtsam.Pose3.Expmap(np.array([0.0, 0.0, 0.087, 0.30, -0.10, 0.0])).matrix()  # yaw 5 deg, 30 cm


def exp(xi):
    return gtsam.Pose3.Expmap(np.asarray(xi, dtype=float)).matrix()


def consistent_closures(n=6, seed=0, frame0=1000, step=5):
    rng = np.random.default_rng(seed)
    return [Closure(k, frame0 + step * k, DRIFT @ exp(rng.normal(size=6) * SIG), COV) for k in range(n)]


def test_log_and_adjoint_match_gtsam():
    rng = np.random.default_rng(0)
    xis = np.concatenate([rng.normal(size=(20, 6)) * [1, 1, 1, 3, 3, 3], rng.normal(size=(5, 6)) * 1e-6,
                          [[0.0, 0.0, np.pi - 1e-3, 1.0, 2.0, 3.0]]])
    Ts = np.stack([exp(x) for x in xis])
    ours_log, ours_ad = se3_log(Ts), adjoint(Ts)
    for T, lg, ad in zip(Ts, ours_log, ours_ad):
        P = gtsam.Pose3(T)
        np.testing.assert_allclose(lg, gtsam.Pose3.Logmap(P), atol=1e-9)
        np.testing.assert_allclose(ad, P.AdjointMap(), atol=1e-12)


def test_accepts_six_consistent_rejects_two_inconsistent_with_reasons():
    good = consistent_closures()
    # two wrong closures that agree with each other (a look-alike pair shifted by 40 cm) but not with the six
    bad = [Closure(10, 1010, DRIFT @ exp([0, 0, 0, 0.4, 0, 0]), COV),
           Closure(11, 1012, DRIFT @ exp([0, 0, 0.005, 0.41, 0.01, 0]), COV)]
    closures = good[:3] + bad + good[3:]
    accepted, rejected = consistent_set(closures, ODO, PCM_CHI2_99)
    assert accepted == [0, 1, 2, 3, 4, 5]
    assert set(rejected) == {10, 11}
    for r in rejected.values():
        assert r.startswith("inconsistent with 6 of 6 accepted closures: max chi2 ")
        assert f"> {PCM_CHI2_99:.1f}" in r
    # a lone wrong closure has no partner at all
    accepted, rejected = consistent_set(good + bad[:1], ODO, PCM_CHI2_99)
    assert accepted == list(range(6)) and rejected[10].startswith("alone: no consistent partner among 6 closures")
    # the exact clique and the greedy one agree here
    assert consistent_set(closures, ODO, PCM_CHI2_99, exact_limit=2)[0] == accepted


def test_chi2_is_calibrated():
    """Closures drawn from the model (noise Sigma_i, odometry random walk between frames):
    the statistic is chi2 with 6 dof, mean 6."""
    rng = np.random.default_rng(5)
    m = []
    for _ in range(300):
        f = rng.integers(0, 500, size=2)
        a = DRIFT @ exp(rng.normal(size=6) * SIG)
        walk = exp(rng.normal(size=6) * ODO * np.sqrt(abs(f[1] - f[0])))
        b = DRIFT @ walk @ exp(rng.normal(size=6) * SIG)  # C_j = C_i Exp(eta): here about the truth
        m.append(pairwise_chi2([Closure(0, f[0], a, COV), Closure(1, f[1], b, COV)], ODO)[0, 1])
    assert 5.2 < np.mean(m) < 6.8
    assert 0.96 < np.mean(np.array(m) <= PCM_CHI2_99) <= 1.0


def test_odometry_growth_makes_far_apart_closures_more_tolerant():
    a = DRIFT
    b = DRIFT @ exp([0, 0, 0, 0.15, 0, 0])  # 15 cm apart
    near = [Closure(0, 100, a, COV), Closure(1, 110, b, COV)]
    far = [Closure(0, 100, a, COV), Closure(1, 3100, b, COV)]
    assert pairwise_chi2(far, ODO)[0, 1] < pairwise_chi2(near, ODO)[0, 1]
    assert consistent_set(near, ODO, PCM_CHI2_99)[0] == []
    assert consistent_set(far, ODO, PCM_CHI2_99) == ([0, 1], {})
    assert consistent_set(far, np.zeros(6), PCM_CHI2_99)[0] == []


def test_pivot_expresses_yaw_drift_about_the_camera():
    """Yaw drift of 2 deg about a camera 5 m from the origin moves the world correction by
    17 cm: consistent when the closures say where the camera was, not otherwise."""
    p = np.array([5.0, 0.0, 0.0])
    P, Pinv = np.eye(4), np.eye(4)
    P[:3, 3], Pinv[:3, 3] = p, -p
    turn = P @ exp([0, 0, np.radians(2.0), 0, 0, 0]) @ Pinv
    odo = np.array([1e-5, 1e-5, 1e-3, 1e-4, 1e-4, 1e-4])  # yaw random walk, tight translation
    cs = [Closure(0, 0, DRIFT, COV, pivot=p), Closure(1, 400, DRIFT @ turn, COV, pivot=p)]
    assert pairwise_chi2(cs, odo)[0, 1] < PCM_CHI2_99
    cs0 = [Closure(0, 0, DRIFT, COV), Closure(1, 400, DRIFT @ turn, COV)]
    assert pairwise_chi2(cs0, odo)[0, 1] > 2 * PCM_CHI2_99


def test_small_and_empty_sets():
    assert consistent_set([], ODO, PCM_CHI2_99) == ([], {})
    (c,) = consistent_closures(1)
    assert consistent_set([c], ODO, PCM_CHI2_99) == ([0], {})
    # three mutually inconsistent closures: a clique of one is no evidence, all rejected
    cs = [Closure(k, 10 * k, exp([0, 0, 0, k * 0.5, 0, 0]), COV) for k in range(3)]
    accepted, rejected = consistent_set(cs, ODO, PCM_CHI2_99)
    assert accepted == [] and sorted(rejected) == [0, 1, 2]
    assert all(r.startswith("alone:") for r in rejected.values())


def test_max_clique_is_exact_and_greedy_above_the_limit():
    # K4 on {0..3}; a hub 4 joined to 0 and to 5..10 (degree 7, in no clique of more than 2)
    n = 11
    A = np.zeros((n, n), dtype=bool)
    for i in range(4):
        for j in range(4):
            A[i, j] = i != j
    for j in [0, *range(5, 11)]:
        A[4, j] = A[j, 4] = True
    assert max_clique(A) == [0, 1, 2, 3]
    assert max_clique(A, exact_limit=0) == [0, 1, 2, 3]
    assert max_clique(np.zeros((0, 0), dtype=bool)) == []
    # 70 closures: 50 consistent, 20 scattered outliers; greedy path (n > exact_limit)
    rng = np.random.default_rng(3)
    good = consistent_closures(50, seed=1, step=1)
    bad = [Closure(100 + k, 1000 + k, DRIFT @ exp(np.r_[rng.normal(size=3) * 0.2, rng.normal(size=3)]), COV)
           for k in range(20)]
    closures = good + bad
    accepted, rejected = consistent_set(closures, ODO, PCM_CHI2_99)
    # a consistent pair fails the 0.99 test 1 % of the time: of 1225 good pairs ~12 do, costing a few good ones
    assert set(accepted) <= set(range(50)) and len(accepted) >= 45
    assert set(range(100, 120)) <= set(rejected) and len(rejected) + len(accepted) == 70
    M = pairwise_chi2([closures[k] for k in accepted], ODO)
    assert np.all(M <= PCM_CHI2_99)  # a clique


def test_bad_inputs_raise_clear_errors():
    C = DRIFT
    with pytest.raises(ValueError, match="closure 3: degenerate covariance"):
        Closure(3, 0, C, np.diag([1e-4] * 5 + [0.0]))
    with pytest.raises(ValueError, match="closure 4: covariance is not finite"):
        Closure(4, 0, C, np.full((6, 6), np.nan))
    with pytest.raises(ValueError, match="closure 5: cov must be 6x6"):
        Closure(5, 0, C, np.eye(3))
    with pytest.raises(ValueError, match="closure 6: correction is not a rigid transform"):
        Closure(6, 0, np.diag([2.0, 1, 1, 1]), COV)
    with pytest.raises(ValueError, match="closure 7: correction must be a finite 4x4"):
        Closure(7, 0, np.eye(3), COV)
    cs = consistent_closures(2)
    with pytest.raises(ValueError, match="ids must be unique"):
        consistent_set([cs[0], cs[0]], ODO, PCM_CHI2_99)
    with pytest.raises(ValueError, match="odometry_sigma_per_frame"):
        consistent_set(cs, np.ones(3), PCM_CHI2_99)
    with pytest.raises(ValueError, match="odometry_sigma_per_frame"):
        consistent_set(cs, -ODO, PCM_CHI2_99)
    with pytest.raises(ValueError, match="odometry_sigma_per_frame"):
        consistent_set(cs[:1], np.full(6, np.nan), PCM_CHI2_99)  # checked even with nothing to compare
    with pytest.raises(ValueError, match="chi2_threshold"):
        consistent_set(cs, ODO, 0.0)


def test_incremental_matrix_equals_the_full_one():
    cs = consistent_closures(6) + [Closure(10, 1010, DRIFT @ exp([0, 0, 0, 0.4, 0, 0]), COV)]
    full = pairwise_chi2(cs, ODO)
    part = pairwise_chi2(cs[:4], ODO)
    np.testing.assert_allclose(pairwise_chi2(cs, ODO, known=part), full, rtol=1e-12)
    assert np.allclose(full, full.T) and np.all(np.diag(full) == 0)
    assert consistent_set(cs, ODO, PCM_CHI2_99, chi2_matrix=full) == consistent_set(cs, ODO, PCM_CHI2_99)
    with pytest.raises(ValueError, match="chi2_matrix must be 7x7"):
        consistent_set(cs, ODO, PCM_CHI2_99, chi2_matrix=part)
    with pytest.raises(ValueError, match="known must be"):
        pairwise_chi2(cs[:3], ODO, known=part)


def brute_force_clique(A, w):
    n = len(A)
    best, best_w = [], -1
    for mask in range(1 << n):
        nodes = [k for k in range(n) if mask >> k & 1]
        if all(A[a, b] for a in nodes for b in nodes if a < b):
            wt = sum(w[k] for k in nodes)
            if wt > best_w:
                best, best_w = nodes, wt
    return best_w


@pytest.mark.parametrize("density", [0.2, 0.5, 0.8])
def test_exact_clique_matches_brute_force(density):
    from egograph.backend.pcm import _exact_clique

    rng = np.random.default_rng(int(density * 10))
    for _ in range(15):
        n = int(rng.integers(1, 13))
        A = np.triu(rng.random((n, n)) < density, 1)
        A = A | A.T
        w = rng.integers(1, 20, size=n).tolist()
        got = _exact_clique(A, w)
        assert all(A[a, b] for a in got for b in got if a < b)
        assert sum(w[k] for k in got) == brute_force_clique(A, w)
        # max_clique: the largest size, ties to the higher summed degree
        mc = max_clique(A)
        deg = A.sum(axis=1)
        assert len(mc) == brute_force_clique(A, [1] * n)
        assert len(mc) * (n * n + 1) + sum(deg[mc]) == brute_force_clique(A, [n * n + 1 + int(d) for d in deg])


def test_reid_hypotheses_as_closures_a_wrong_lone_match_is_rejected():
    """Frames of one revisit give re-identification hypotheses (egograph.backend.reid) whose
    corrections drift slowly; a distinctive lone match of an unmapped copy (a wrong closure,
    supported in its frame) disagrees with them and PCM rejects it."""
    from scipy.spatial.transform import Rotation

    from egograph.backend.reid import MapLandmark, Query, ReidParams, hypotheses

    rng = np.random.default_rng(2)
    P = rng.uniform([-3, -3, 0], [3, 3, 1.5], size=(12, 3))
    E = np.eye(16)[:12]
    X = -np.sort(-rng.uniform(0.2, 1.0, size=(12, 3)), axis=1)
    lms = [MapLandmark(k, P[k], 0.3**2 * np.eye(3), X[k], E[k]) for k in range(12)]

    def drift(frame):  # yaw grows 0.02 deg / frame about the origin, translation 1 mm / frame
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("z", 0.02 * frame, degrees=True).as_matrix()
        T[:3, 3] = [0.001 * frame, 0.0, 0.0]
        return T

    def frame_queries(frame, seen, wrong_at=None):
        Ti = np.linalg.inv(drift(frame))
        qs = [Query(k, (Ti @ np.r_[P[k], 1])[:3] + rng.normal(scale=0.01, size=3), 0.01**2 * np.eye(3), X[k] * 0.9,
                    E[k]) for k in seen]
        if wrong_at is not None:  # an unmapped copy of object 11, 45 cm from where the drift puts object 11
            qs.append(Query(11, (Ti @ np.r_[P[11] + wrong_at, 1])[:3], 0.01**2 * np.eye(3), X[11] * 0.9, E[11]))
        return qs

    closures = []
    plan = [(200, [0, 1, 2, 3, 4], None), (230, [2, 3, 4, 5, 6], None), (250, [], [0.45, 0.0, 0.0]),
            (260, [5, 6, 7, 8], None), (300, [7, 8, 9, 10], None)]
    for frame, seen, wrong in plan:
        (h,) = hypotheses(frame_queries(frame, seen, wrong), lms, ReidParams())
        assert h.supported  # the wrong lone match looks distinctive in its frame
        pivot = np.mean([(np.linalg.inv(drift(frame)) @ np.r_[P[k], 1])[:3] for k in (seen or [11])], axis=0)
        closures.append(Closure(frame, frame, h.correction, h.cov, pivot=pivot))
    odo = np.array([1e-4, 1e-4, 1e-3, 2e-3, 2e-3, 2e-3])
    accepted, rejected = consistent_set(closures, odo, PCM_CHI2_99)
    assert accepted == [200, 230, 260, 300]
    assert list(rejected) == [250] and rejected[250].startswith("alone: no consistent partner")


def test_chi2_cache_computes_each_pair_once_and_matches_the_matrix():
    from egograph.backend import pcm
    from egograph.backend.pcm import Chi2Cache

    cs = consistent_closures(6) + [Closure(10, 1010, DRIFT @ exp([0, 0, 0, 0.4, 0, 0]), COV)]
    cache = Chi2Cache(ODO)
    calls = []
    orig = pcm._chi2_pairs

    def counting(closures, sigma, i, j):
        calls.append(len(i))
        return orig(closures, sigma, i, j)

    pcm._chi2_pairs = counting
    try:
        first = cache.matrix(cs[:4])
        order = [6, 2, 0, 5, 1, 4, 3]  # a different order: only the 21 - 6 new pairs are computed
        M = cache.matrix([cs[k] for k in order])
        again = cache.matrix(cs)
    finally:
        pcm._chi2_pairs = orig
    assert calls == [6, 15]
    np.testing.assert_allclose(first, pairwise_chi2(cs[:4], ODO))
    np.testing.assert_allclose(again, pairwise_chi2(cs, ODO))
    np.testing.assert_allclose(M, pairwise_chi2([cs[k] for k in order], ODO))
    np.testing.assert_allclose(M, again[np.ix_(order, order)])  # the statistic does not depend on the order
    assert consistent_set(cs, ODO, PCM_CHI2_99, chi2_matrix=again)[0] == [0, 1, 2, 3, 4, 5]
    cache.forget([10])
    assert all(10 not in k for k in cache._chi2) and len(cache._chi2) == 15
