"""Chamfer distance, Eq. 4 matching cost, candidate gating and the gated Hungarian assignment."""

import numpy as np
import pytest

from egograph.config import AssociationConfig
from egograph.tracking.association import (
    ObjectSet,
    associate,
    candidate_pairs,
    cosine_similarity,
    matching_cost,
    solve_gated_assignment,
)
from egograph.tracking.chamfer import SampledCloud, chamfer_distance, subsample
from egograph.types import OrientedBox


def test_chamfer_on_known_sets():
    P = np.array([[0.0, 0, 0]])
    Q = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    # P -> Q: mean of {1} = 1; Q -> P: mean of {1, 2} = 1.5; symmetric mean = 1.25
    assert chamfer_distance(P, Q) == pytest.approx(1.25)
    assert chamfer_distance(Q, P) == pytest.approx(1.25)
    assert chamfer_distance(Q, Q) == 0.0
    # a square against the same square shifted by 0.1 along its normal: every nearest distance is 0.1
    sq = np.array([[x, y, 0.0] for x in (0, 1) for y in (0, 1)])
    assert chamfer_distance(sq, sq + [0, 0, 0.1]) == pytest.approx(0.1)
    assert chamfer_distance(P, np.zeros((0, 3))) == float("inf")
    # large clouds (KD-tree path): two parallel 30 x 30 grids 0.1 apart
    g = np.array([[x, y, 0.0] for x in range(30) for y in range(30)]) * 0.01
    assert chamfer_distance(g, g + [0, 0, 0.1]) == pytest.approx(0.1)
    assert chamfer_distance(g, np.concatenate([g, g[:1] + [0, 0, 0.9]])) == pytest.approx(0.5 * 0.9 / 901)


def test_subsample_is_strided_and_bounded():
    P = np.arange(30, dtype=float).reshape(10, 3)
    S = subsample(P, 4)  # rows (k * 10) // 4 = 0, 2, 5, 7
    np.testing.assert_array_equal(S[:, 0], [0.0, 6.0, 15.0, 21.0])
    np.testing.assert_array_equal(subsample(P, 20), P)  # N <= n: all rows
    c = SampledCloud(np.random.default_rng(0).normal(size=(1000, 3)), 256)
    assert len(c.points) == 256
    assert c.chamfer(c) == 0.0


def test_eq4_cost_by_hand():
    # IoU 1/3, Chamfer 0.05 m, s = 0.6 -> 1 * (2/3) + 2 * 0.05 + 0.5 * 0.4
    s = cosine_similarity(np.array([1.0, 0.0]), np.array([0.6, 0.8]))
    assert s == pytest.approx(0.6)
    c = matching_cost(1.0 / 3.0, 0.05, s, lambda_iou=1.0, lambda_chamfer=2.0, lambda_feat=0.5)
    assert c == pytest.approx(2.0 / 3.0 + 0.1 + 0.2)
    # vectorised
    np.testing.assert_allclose(matching_cost([1.0, 0.0], [0.0, 0.5], [1.0, -1.0], 1.0, 2.0, 0.5), [0.0, 3.0])


def test_candidate_pairs_gate_on_centre_distance_plus_radii():
    tc = np.array([[0.0, 0, 0], [5.0, 0, 0], [10.0, 0, 0]])
    tr = np.array([0.1, 0.1, 2.0])
    dc = np.array([[1.0, 0, 0], [7.5, 0, 0]])
    dr = np.array([0.1, 0.2])
    # gate 1.0: det 0 - track 0: 1.0 < 1.0 + 0.2? yes; det 1 - track 1: 2.5 < 1.3? no;
    # det 1 - track 2: 2.5 < 1 + 2 + 0.2 = 3.2 yes
    pairs = candidate_pairs(tc, tr, dc, dr, gate_center_m=1.0)
    assert pairs.tolist() == [[0, 0], [2, 1]]
    assert len(candidate_pairs(tc, tr, dc, dr, gate_center_m=0.5)) == 1  # det 0 - track 0: 1.0 >= 0.7


def test_hungarian_is_optimal_and_gated():
    # greedy would take (0,0) at cost 1 and then be forced into (1,1) at 10; optimal is 2 + 1.5
    pairs = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])
    costs = np.array([1.0, 2.0, 1.5, 10.0])
    m, c = solve_gated_assignment(pairs, costs, 2, 2)
    assert sorted(map(tuple, m.tolist())) == [(0, 1), (1, 0)]
    assert c.sum() == pytest.approx(3.5)
    # without the (1, 0) pair: both can still match, (0,1) + (1,1) is not possible (det 1 twice),
    # so the max-cardinality solution is (0, 0) + (1, 1)
    keep = [0, 1, 3]
    m, c = solve_gated_assignment(pairs[keep], costs[keep], 2, 2)
    assert sorted(map(tuple, m.tolist())) == [(0, 0), (1, 1)]
    # only pairs of track 0: one match, the cheaper
    m, c = solve_gated_assignment(pairs[:2], costs[:2], 2, 2)
    assert m.tolist() == [[0, 0]] and c.tolist() == [1.0]
    m, c = solve_gated_assignment(np.zeros((0, 2), int), np.zeros(0), 3, 3)
    assert len(m) == 0


def _point_object(center, extent=(0.2, 0.2, 0.2), emb=None):
    b = OrientedBox(np.asarray(center, float), np.eye(3), np.asarray(extent, float))
    return b, SampledCloud(np.asarray(center, float)[None], 16), emb


def _set(objs):
    return ObjectSet.build([o[0] for o in objs], [o[1] for o in objs], [o[2] for o in objs])


def test_associate_costs_and_max_cost_gate():
    cfg = AssociationConfig(lambda_iou=1.0, lambda_chamfer=2.0, lambda_feat=0.5, max_cost=1.6, gate_center_m=1.0)
    e1, e2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    tracks = _set([_point_object([0, 0, 0], emb=e1), _point_object([3, 0, 0], emb=e2)])
    dets = _set([
        _point_object([0.1, 0, 0], emb=e1),  # IoU of 0.2-cubes shifted 0.1: 0.5/1.5 = 1/3; Chamfer 0.1; s = 1
        _point_object([3.0, 0, 0], emb=-e2),  # same box (IoU 1), Chamfer 0, s = -1 -> cost 1.0
        _point_object([8.0, 0, 0], emb=e1),  # out of every gate
    ])
    r = associate(tracks, dets, cfg)
    got = {(int(a), int(b)): float(c) for (a, b), c in zip(r.matches, r.match_costs)}
    assert got.keys() == {(0, 0), (1, 1)}
    assert got[(0, 0)] == pytest.approx(2.0 / 3.0 + 0.2)
    assert got[(1, 1)] == pytest.approx(1.0)
    assert r.unmatched_detections.tolist() == [2] and r.unmatched_tracks.tolist() == []
    # a lower max_cost drops the appearance-contradicting pair
    r = associate(tracks, dets, AssociationConfig(max_cost=0.95))
    assert r.matches.tolist() == [[0, 0]]
    assert r.unmatched_tracks.tolist() == [1] and r.unmatched_detections.tolist() == [1, 2]


def test_associate_skips_chamfer_when_the_lower_bound_exceeds_max_cost():
    cfg = AssociationConfig(gate_center_m=1.0, max_cost=1.6)
    tracks = _set([_point_object([0, 0, 0])])
    # disjoint boxes 0.9 m apart: lower bound 1 + 2 * (0.9 - 0) > 1.6, so no Chamfer and no match
    r = associate(tracks, _set([_point_object([0.9, 0, 0])]), cfg)
    assert r.num_candidates == 1 and r.num_costed == 0 and len(r.matches) == 0


def test_missing_embedding_drops_the_feature_term():
    cfg = AssociationConfig()
    tracks = _set([_point_object([0, 0, 0], emb=None)])
    r = associate(tracks, _set([_point_object([0, 0, 0], emb=np.array([1.0, 0.0]))]), cfg)
    assert r.match_costs.tolist() == [pytest.approx(0.0)]


def test_iou_upper_bound_bounds_the_exact_iou():
    from scipy.spatial.transform import Rotation

    from egograph.tracking.association import iou_upper_bound
    from egograph.tracking.iou import iou_3d

    rng = np.random.default_rng(3)
    objs_t, objs_d = [], []
    for k in range(30):
        for objs in (objs_t, objs_d):
            b = OrientedBox(rng.uniform(-0.2, 0.2, 3), Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix(),
                            rng.uniform(0.1, 0.5, 3))
            objs.append((b, SampledCloud(b.center[None], 1), None))
    T, D = _set(objs_t), _set(objs_d)
    idx = np.arange(30)
    ub = iou_upper_bound(T, D, idx, idx)
    exact = np.array([iou_3d(objs_t[k][0], objs_d[k][0]) for k in idx])
    assert np.all(ub >= exact - 1e-12) and np.any(exact > 0)
    # axis-aligned boxes: the bound is the exact IoU (1/3 for half-shifted unit cubes)
    a = _set([(OrientedBox(np.zeros(3), np.eye(3), np.ones(3)), SampledCloud(np.zeros((1, 3)), 1), None)])
    b = _set([(OrientedBox(np.array([0.5, 0, 0]), np.eye(3), np.ones(3)), SampledCloud(np.zeros((1, 3)), 1), None)])
    assert iou_upper_bound(a, b, np.array([0]), np.array([0]))[0] == pytest.approx(1 / 3)


def test_chamfer_box_bound_is_a_lower_bound():
    from egograph.tracking.chamfer import chamfer_lower_bound

    rng = np.random.default_rng(11)
    for _ in range(200):
        P = rng.normal(size=(int(rng.integers(1, 80)), 3)) * rng.uniform(0.01, 1.0, 3)
        Q = rng.normal(size=(int(rng.integers(1, 80)), 3)) * rng.uniform(0.01, 1.0, 3) + rng.normal(size=3)
        a, b = SampledCloud(P, 256), SampledCloud(Q, 256)
        assert chamfer_lower_bound(P, Q, a.bounds, b.bounds) <= chamfer_distance(P, Q) + 1e-12
    # two unit squares 2 m apart along z: every nearest distance is 2, and so is the box bound
    sq = np.array([[x, y, 0.0] for x in (0, 1) for y in (0, 1)])
    a, b = SampledCloud(sq, 16), SampledCloud(sq + [0, 0, 2.0], 16)
    assert a.chamfer_lower_bound(b) == pytest.approx(2.0) == a.chamfer(b)


def _brute_force(tracks, dets, cfg):
    """Eq. 4 on every (track, detection) pair inside the centre gate, exact IoU and Chamfer, then Hungarian."""
    from egograph.tracking.iou import iou_3d

    pairs, costs = [], []
    for i in range(len(tracks)):
        for j in range(len(dets)):
            d = np.linalg.norm(tracks.centers[i] - dets.centers[j])
            if d >= cfg.gate_center_m + tracks.radii[i] + dets.radii[j]:
                continue
            bi = OrientedBox(tracks.centers[i], tracks.rotations[i], tracks.extents[i])
            bj = OrientedBox(dets.centers[j], dets.rotations[j], dets.extents[j])
            s = float(cosine_similarity(tracks.embeddings[i:i + 1], dets.embeddings[j:j + 1])[0])
            c = float(matching_cost(iou_3d(bi, bj), tracks.clouds[i].chamfer(dets.clouds[j]), s,
                                    cfg.lambda_iou, cfg.lambda_chamfer, cfg.lambda_feat))
            if c <= cfg.max_cost:
                pairs.append((i, j))
                costs.append(c)
    return solve_gated_assignment(np.array(pairs, dtype=np.intp).reshape(-1, 2), np.array(costs), len(tracks), len(dets))


def test_associate_with_all_its_bounds_equals_brute_force():
    """The gates (centre, IoU upper bound, Chamfer ball and box bounds) only skip
    pairs that cannot be matched: the matches and their costs are those of the
    exhaustive evaluation of Eq. 4, and the box bound does drop pairs here."""
    from tests.tracking_builders import random_object_pairs

    rng = np.random.default_rng(5)
    cfg = AssociationConfig(gate_center_m=0.5)
    bounded = 0
    for trial in range(8):
        objs_t, objs_d = random_object_pairs(rng, 25, 120)
        T, D = _set(objs_t), _set(objs_d[:18])
        r = associate(T, D, cfg)
        m, c = _brute_force(T, D, cfg)
        assert r.matches.tolist() == m.tolist()
        np.testing.assert_allclose(r.match_costs, c, rtol=0, atol=1e-12)
        bounded += r.num_chamfer_bounded
        assert r.num_iou_overlap <= r.num_iou <= r.num_candidates
    assert bounded > 0


def test_batched_chamfer_bounds_equal_the_per_pair_bound():
    from egograph.tracking.chamfer import chamfer_lower_bounds

    rng = np.random.default_rng(2)
    A = [SampledCloud(rng.normal(size=(int(rng.integers(1, 300)), 3)) + rng.normal(size=3), 256) for _ in range(7)]
    B = [SampledCloud(rng.normal(size=(int(rng.integers(1, 300)), 3)) * 0.3, 256) for _ in range(5)]
    ia, ib = rng.integers(0, 7, 40), rng.integers(0, 5, 40)
    got = chamfer_lower_bounds(A, B, ia, ib)
    want = [A[i].chamfer_lower_bound(B[j]) for i, j in zip(ia, ib)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    assert np.all(got <= np.array([A[i].chamfer(B[j]) for i, j in zip(ia, ib)]) + 1e-12)
    assert chamfer_lower_bounds(A, B, [], []).shape == (0,)
