"""Re-identification against the map (egograph.backend.reid): gates, constellations, look-alikes."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egograph.backend.reid import (
    Hypothesis,
    MapLandmark,
    Query,
    ReidParams,
    fit_correction,
    gate_matrix,
    hypotheses,
)

DRIFT = np.eye(4)
DRIFT[:3, :3] = Rotation.from_euler("z", 5.0, degrees=True).as_matrix()
DRIFT[:3, 3] = [0.30, 0.0, 0.0]  # landmark_world = DRIFT @ query_world


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def emb(k, D=16):
    """A distinctive embedding per k (orthogonal for k < D)."""
    return np.eye(D)[k % D]


def to_query_world(p):
    return (np.linalg.inv(DRIFT) @ np.r_[p, 1.0])[:3]


ROOM = np.array([[1.5, 0.2, 0.4], [-1.2, 1.8, 0.9], [0.3, -2.0, 0.1], [2.2, 2.4, 1.5], [-1.9, -1.1, 0.6]])
EXTENTS = np.array([[0.9, 0.5, 0.4], [0.6, 0.6, 0.3], [1.8, 0.9, 0.8], [0.4, 0.3, 0.2], [1.2, 0.5, 0.5]])


def landmark(k, p, ext=None, e=None, sigma=0.25):
    ext = EXTENTS[k % 5] if ext is None else ext
    return MapLandmark(k, np.asarray(p, float), sigma**2 * np.eye(3), np.asarray(ext, float), e)


def query(i, p_map, ext, e, sigma=0.01, noise=None, drift=True):
    p = to_query_world(p_map) if drift else np.asarray(p_map, float)
    if noise is not None:
        p = p + noise
    return Query(i, p, sigma**2 * np.eye(3), np.asarray(ext, float), e)


def room(noise_m=0.0, seed=0):
    rng = np.random.default_rng(seed)
    lms = [landmark(k, ROOM[k], e=emb(k)) for k in range(5)]
    qs = [query(100 + k, ROOM[k], EXTENTS[k], emb(k), sigma=max(noise_m, 0.005),
                noise=rng.normal(scale=noise_m, size=3) if noise_m else None) for k in range(5)]
    return qs, lms


def rot_err_deg(A, B):
    return np.degrees(np.linalg.norm(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).as_rotvec()))


def test_constellation_of_five_recovers_known_drift():
    qs, lms = room(noise_m=0.002, seed=3)
    hs = hypotheses(qs, lms, ReidParams())
    assert len(hs) == 1
    h = hs[0]
    assert isinstance(h, Hypothesis) and h.supported
    assert h.pairs == tuple((100 + k, k) for k in range(5))
    assert rot_err_deg(h.correction, DRIFT) < 0.2
    pts = np.stack([q.position for q in qs])
    moved = pts @ h.correction[:3, :3].T + h.correction[:3, 3]
    truth = pts @ DRIFT[:3, :3].T + DRIFT[:3, 3]
    assert np.max(np.linalg.norm(moved - truth, axis=1)) < 0.01
    assert np.linalg.norm(h.correction[:3, 3] - DRIFT[:3, 3]) < 0.01
    assert h.residual_m < 0.01
    assert 5.0 < h.score <= 5.5
    assert h.cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(h.cov) > 0)


def test_drift_without_constellation_is_out_of_gate():
    """The same room with a tight landmark covariance (no drift expected): the drifted queries
    fall outside the position gate, nothing is re-identified."""
    qs, _ = room()
    lms = [landmark(k, ROOM[k], e=emb(k), sigma=0.02) for k in range(5)]
    assert hypotheses(qs, lms, ReidParams()) == []


def test_correction_covariance_is_calibrated():
    """Monte Carlo: with query noise sigma the error xi = Log(T_hat^-1 T) has E[xi' Sigma^-1 xi] ~ 6."""
    params = ReidParams(inlier_sigma_m=1e-4, rot_prior_sigma_rad=10.0)
    rng = np.random.default_rng(7)
    m = []
    for _ in range(150):
        qs, lms = room(noise_m=0.01, seed=int(rng.integers(1 << 30)))
        (h,) = hypotheses(qs, lms, params)
        xi = gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(h.correction) @ DRIFT))
        m.append(xi @ np.linalg.solve(h.cov, xi))
    assert 4.8 < np.mean(m) < 7.2


def test_two_pairs_fit_yaw_about_the_up_axis_one_pair_a_translation():
    qs, lms = room()
    (h,) = hypotheses(qs[:2], lms, ReidParams(up_axis=(0.0, 0.0, 1.0), min_constellation=2))
    assert h.pairs == ((100, 0), (101, 1)) and h.supported
    assert rot_err_deg(h.correction, DRIFT) < 0.01
    assert np.allclose(h.correction, DRIFT, atol=1e-9)
    # without an up axis two pairs get a translation: no rotation is fitted
    hs = hypotheses(qs[:2], lms, ReidParams(min_constellation=2))
    assert np.allclose(hs[0].correction[:3, :3], np.eye(3))
    # one distinctive pair: a translation, supported
    (h1,) = hypotheses(qs[2:3], lms, ReidParams())
    assert h1.pairs == ((102, 2),) and h1.supported
    assert np.allclose(h1.correction[:3, :3], np.eye(3))
    assert np.allclose(h1.correction[:3, 3], ROOM[2] - qs[2].position)


def test_gravity_aligned_fit_never_tilts():
    """VIO drifts in yaw and position only: with ``gravity_aligned`` a fit to
    noisy boxes is a yaw about up plus a translation, where the full Kabsch
    fit turns the noise into a tilt."""
    rng = np.random.default_rng(3)
    Pq = rng.uniform(-2, 2, size=(4, 3))
    Rt = Rotation.from_rotvec([0, 0, 0.08]).as_matrix()
    Pl = Pq @ Rt.T + [0.4, -0.3, 0.0] + rng.normal(0, 0.03, size=(4, 3))
    up = np.array([0.0, 0.0, 1.0])
    T_full = fit_correction(Pq, Pl, np.ones(4), ReidParams(up_axis=(0, 0, 1)))
    T_yaw = fit_correction(Pq, Pl, np.ones(4), ReidParams(up_axis=(0, 0, 1), gravity_aligned=True))
    tilt = lambda T: float(np.linalg.norm(T[:3, :3] @ up - up))  # noqa: E731  (2 sin(tilt / 2))
    assert tilt(T_full) > 1e-3
    assert tilt(T_yaw) < 1e-12
    yaw = Rotation.from_matrix(T_yaw[:3, :3]).as_rotvec()[2]
    assert yaw == pytest.approx(0.08, abs=0.03)


def test_fit_correction_falls_back_on_collinear_points():
    """Three collinear pairs cannot fix the roll about their line: yaw (with up) or translation."""
    Pq = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    Pl = Pq @ DRIFT[:3, :3].T + DRIFT[:3, 3]
    T = fit_correction(Pq, Pl, np.ones(3), ReidParams(up_axis=(0, 0, 1)))
    assert np.allclose(T, DRIFT, atol=1e-9)
    T = fit_correction(Pq, Pl, np.ones(3), ReidParams())
    assert np.allclose(T[:3, :3], np.eye(3))
    assert np.allclose(T[:3, 3], Pl.mean(0) - Pq.mean(0))


def chairs(sep=0.6, with_twin=True, embeddings=True):
    e = emb(9) if embeddings else None
    lms = [landmark(0, [1.0, 1.0, 0.5], ext=[0.9, 0.5, 0.5], e=e)]
    if with_twin:
        lms.append(landmark(1, [1.0 + sep, 1.0, 0.5], ext=[0.9, 0.5, 0.5], e=e))
    return lms, [query(7, [1.0, 1.0, 0.5], [0.9, 0.5, 0.5], e)]


def test_lone_lookalike_is_not_supported_a_distinctive_lone_match_is():
    lms, qs = chairs()
    hs = hypotheses(qs, lms, ReidParams())
    assert len(hs) == 1 and len(hs[0].pairs) == 1
    assert not hs[0].supported
    assert "query 7: 2 look-alike landmarks in the gate" in hs[0].reason
    lms, qs = chairs(with_twin=False)
    (h,) = hypotheses(qs, lms, ReidParams())
    assert h.supported and h.pairs == ((7, 0),)
    # with no appearance at all a lone match is never distinctive (unless told otherwise)
    lms, qs = chairs(with_twin=False, embeddings=False)
    h = hypotheses(qs, lms, ReidParams())[0]
    assert not h.supported and "query 7: no appearance on both sides" in h.reason
    assert hypotheses(qs, lms, ReidParams(lone_needs_appearance=False))[0].supported


def test_lookalikes_inside_a_constellation_are_resolved_by_it():
    """Query 102's object has a twin 0.5 m away in the map: the constellation picks the right one."""
    qs, lms = room()
    twin = MapLandmark(50, ROOM[2] + [0.5, 0.0, 0.0], lms[2].cov, lms[2].extent, lms[2].embedding)
    (h, *rest) = hypotheses(qs, lms + [twin], ReidParams())
    assert h.supported and (102, 2) in h.pairs and all(t != 50 for _, t in h.pairs)
    assert len(h.pairs) == 5
    assert all(not r.supported for r in rest)


def test_wrong_lookalike_with_a_disagreeing_correction_is_excluded():
    """A sixth query whose only candidate is a look-alike 40 cm from where the
    constellation's correction puts it: not in the hypothesis, and not supported alone."""
    qs, lms = room()
    twin_e = lms[1].embedding
    wrong = MapLandmark(60, [0.5, 0.5, 0.2], lms[1].cov, lms[1].extent, twin_e)
    q6 = Query(106, to_query_world(np.array([0.5, 0.5, 0.2]) + [0.4, 0.0, 0.0]), qs[0].cov, lms[1].extent, twin_e)
    hs = hypotheses(qs + [q6], lms + [wrong], ReidParams())
    main = hs[0]
    assert main.supported and main.pairs == tuple((100 + k, k) for k in range(5))
    assert (106, 60) not in main.pairs
    assert rot_err_deg(main.correction, DRIFT) < 0.01
    others = [h for h in hs[1:] if (106, 60) in h.pairs]
    assert others and not others[0].supported and "contradicts" in others[0].reason


def test_contradicting_distinctive_matches_are_ambiguous():
    """Two lone distinctive matches whose corrections disagree by 45 cm: one frame has one drift,
    so neither is supported; with rival_margin 0 the better one is."""
    lms = [landmark(0, [1.0, 0.0, 0.0], e=emb(0)), landmark(1, [-1.0, 0.0, 0.0], e=emb(1))]
    qs = [query(0, [1.0, 0.0, 0.0], EXTENTS[0], emb(0), drift=False),
          query(1, [-1.0 + 0.45, 0.0, 0.0], EXTENTS[1], emb(1), drift=False)]
    hs = hypotheses(qs, lms, ReidParams())
    assert len(hs) == 2 and not any(h.supported for h in hs)
    assert "ambiguous" in hs[0].reason
    hs = hypotheses(qs, lms, ReidParams(rival_margin=0))
    assert hs[0].supported and hs[0].pairs == ((0, 0),) and not hs[1].supported


def test_matching_is_one_to_one():
    """Two queries on top of one landmark (and its look-alike far away): each landmark is used once."""
    lms, _ = chairs(with_twin=False)
    e = lms[0].embedding
    qs = [query(1, [1.0, 1.0, 0.5], [0.9, 0.5, 0.5], e, drift=False),
          query(2, [1.02, 1.0, 0.5], [0.9, 0.5, 0.5], e, drift=False)]
    hs = hypotheses(qs, lms, ReidParams())
    used = [t for h in hs for _, t in h.pairs]
    assert used == [0]
    assert hs[0].pairs == ((1, 0),)  # the closer one


def test_gates_position_extent_appearance():
    p = ReidParams()
    r = np.sqrt(p.gate_chi2)  # 3.37 sigma for a 3-dof gate at 0.99
    s = np.sqrt(0.25**2 + 0.01**2)
    lm = [landmark(0, [0.0, 0.0, 0.0], ext=[0.6, 0.4, 0.2], e=emb(0))]
    near = query(0, [0.98 * r * s, 0, 0], [0.6, 0.4, 0.2], emb(0), drift=False)
    far = query(1, [1.03 * r * s, 0, 0], [0.6, 0.4, 0.2], emb(0), drift=False)
    ok, d2 = gate_matrix([near, far], lm, p)
    assert ok.all()
    assert d2[0, 0] == pytest.approx((0.98 * r) ** 2) and d2[1, 0] == pytest.approx((1.03 * r) ** 2)
    assert [h.pairs for h in hypotheses([near], lm, p)] == [((0, 0),)]
    assert hypotheses([far], lm, p) == []
    # extent: one axis under half of the landmark's fails; sizes under the floor are not compared
    small = query(2, [0, 0, 0], [0.6, 0.18, 0.18], emb(0), drift=False)  # 0.18 / 0.4 < 0.5
    thin = query(3, [0, 0, 0], [0.6, 0.4, 0.2], emb(0), drift=False)
    lm_thin = [landmark(0, [0.0, 0.0, 0.0], ext=[0.6, 0.4, 0.004], e=emb(0))]
    thin2 = query(4, [0, 0, 0], [0.6, 0.4, 0.02], emb(0), drift=False)
    assert not gate_matrix([small], lm, p)[0].any() and gate_matrix([thin], lm, p)[0].all()
    assert gate_matrix([thin2], lm_thin, p)[0].all()
    # appearance: below min_similarity fails; a missing embedding is no evidence either way
    other = query(5, [0, 0, 0], [0.6, 0.4, 0.2], unit(emb(0) + 1.4 * emb(1)), drift=False)  # cos 0.58
    similar = query(6, [0, 0, 0], [0.6, 0.4, 0.2], unit(emb(0) + 1.2 * emb(1)), drift=False)  # cos 0.64
    blind = query(7, [0, 0, 0], [0.6, 0.4, 0.2], None, drift=False)
    assert gate_matrix([other, similar, blind], lm, p)[0].ravel().tolist() == [False, True, True]


def test_empty_inputs():
    qs, lms = room()
    assert hypotheses([], lms, ReidParams()) == []
    assert hypotheses(qs, [], ReidParams()) == []
    assert hypotheses([], [], ReidParams()) == []


def test_bad_inputs_raise_clear_errors():
    qs, lms = room()
    flat = Query(3, qs[0].position, np.zeros((3, 3)), qs[0].extent, qs[0].embedding)
    with pytest.raises(ValueError, match="query 3: degenerate covariance"):
        hypotheses([flat], lms, ReidParams())
    neg = MapLandmark(7, lms[0].position, -np.eye(3), lms[0].extent, None)
    with pytest.raises(ValueError, match="landmark 7: degenerate covariance"):
        hypotheses(qs, [neg], ReidParams())
    nan = MapLandmark(8, lms[0].position, np.full((3, 3), np.nan), lms[0].extent, None)
    with pytest.raises(ValueError, match="landmark 8: covariance is not finite"):
        hypotheses(qs, [nan], ReidParams())
    skew = Query(4, qs[0].position, np.eye(3) + np.triu(np.ones((3, 3)), 1), qs[0].extent, None)
    with pytest.raises(ValueError, match="query 4: covariance is not symmetric"):
        hypotheses([skew], lms, ReidParams())
    with pytest.raises(ValueError, match="query 5: cov must be 3x3"):
        Query(5, qs[0].position, np.eye(2), qs[0].extent, None)
    with pytest.raises(ValueError, match="landmark 9: position"):
        MapLandmark(9, [0.0, np.inf, 0.0], np.eye(3), [1.0, 1.0, 1.0], None)
    with pytest.raises(ValueError, match="query 6: embedding must be a finite non-zero"):
        Query(6, [0, 0, 0], np.eye(3), [1, 1, 1], np.zeros(8))
    with pytest.raises(ValueError, match="landmark 10: embedding must be a finite non-zero"):
        MapLandmark(10, [0, 0, 0], np.eye(3), [1, 1, 1], np.full(8, np.nan))
    with pytest.raises(ValueError, match="embeddings have"):
        hypotheses([Query(1, [0, 0, 0], np.eye(3) * 1e-4, [1, 1, 1], np.ones(4) / 2)],
                   [MapLandmark(1, [0, 0, 0], np.eye(3) * 1e-2, [1, 1, 1], np.ones(9) / 3)], ReidParams())


def chair_row(n=4, spacing=0.5, seen=(0, 1, 2), shift=0.5, table=False):
    """n identical chairs in a row along x; the queries see ``seen`` shifted by ``shift`` (drift)."""
    ext, e = [0.5, 0.5, 0.45], emb(11)
    lms = [landmark(k, [k * spacing, 0.0, 0.0], ext=ext, e=e, sigma=0.3) for k in range(n)]
    qs = [query(k, [k * spacing - shift, 0.0, 0.0], ext, e, drift=False) for k in seen]
    if table:
        lms.append(landmark(20, [0.5, 1.5, 0.2], ext=[1.6, 0.9, 0.75], e=emb(12), sigma=0.3))
        qs.append(query(20, [0.5 - shift, 1.5, 0.2], [1.6, 0.9, 0.75], emb(12), drift=False))
    return qs, lms


def test_a_periodic_row_of_lookalikes_is_ambiguous_until_a_distinctive_object_joins():
    qs, lms = chair_row()
    hs = hypotheses(qs, lms, ReidParams())
    assert not any(h.supported for h in hs)
    assert "ambiguous" in hs[0].reason
    qs, lms = chair_row(table=True)
    hs = hypotheses(qs, lms, ReidParams())
    assert hs[0].supported and hs[0].pairs == ((0, 0), (1, 1), (2, 2), (20, 20))
    assert np.allclose(hs[0].correction[:3, 3], [0.5, 0.0, 0.0], atol=1e-9)
    assert not any(h.supported for h in hs[1:])


def test_each_query_keeps_its_nearest_candidates():
    lms = [landmark(k, [0.1 * k, 0.0, 0.0], ext=[0.5, 0.5, 0.5], e=emb(3)) for k in range(12)]
    qs = [query(0, [0.52, 0.0, 0.0], [0.5, 0.5, 0.5], emb(3), drift=False)]
    hs = hypotheses(qs, lms, ReidParams(max_candidates_per_query=2))
    assert hs[0].pairs == ((0, 5),) and not hs[0].supported  # 12 look-alikes: never supported alone
    assert "query 0: 12 look-alike landmarks in the gate" in hs[0].reason


def test_ids_must_be_unique_and_params_valid():
    qs, lms = room()
    with pytest.raises(ValueError, match="each query index must be unique"):
        hypotheses(qs + qs[:1], lms, ReidParams())
    with pytest.raises(ValueError, match="each landmark track_id must be unique"):
        hypotheses(qs, lms + lms[:1], ReidParams())
    with pytest.raises(ValueError, match="gate_prob must be in"):
        ReidParams(gate_prob=1.0)
    with pytest.raises(ValueError, match="inlier_sigma_m must be > 0"):
        ReidParams(inlier_sigma_m=0.0)
    with pytest.raises(ValueError, match="up_axis"):
        ReidParams(up_axis=(0.0, 0.0, 0.0))


def random_frame(rng, kitchen, lone=False, n_new=3, sigma_l=0.3, centre_bias=0.0):
    """One frame of a random room (40 landmarks in 6 x 6 x 2 m; ``kitchen``: 30 of them copies of
    5 models), drifted by yaw <= 10 deg, roll/pitch <= 1 deg, 0.1-0.5 m; the queries are the map
    objects within 2.5 m of a camera (``lone``: one within 1.2 m) with 3 cm noise, 60-100 % of
    their extent and noisy embeddings, plus ``n_new`` objects the map does not hold (random
    models: in the kitchen, often copies of mapped ones). ``centre_bias``: a partial view moves a
    query's centre by up to this fraction of its largest size. Returns (queries, landmarks, truth)."""
    D = 32
    types = (rng.integers(0, 5, size=30).tolist() + list(range(5, 15))) if kitchen else list(range(40))
    n_types = 15 if kitchen else 40
    base_e = rng.normal(size=(n_types, D))
    base_e /= np.linalg.norm(base_e, axis=1, keepdims=True)
    base_x = -np.sort(-rng.uniform(0.1, 1.2, size=(n_types, 3)), axis=1)
    P = rng.uniform([-3, -3, 0], [3, 3, 2], size=(len(types), 3))
    lms = [MapLandmark(k, P[k], sigma_l**2 * np.eye(3), base_x[t], unit(base_e[t] + 0.05 * rng.normal(size=D)))
           for k, t in enumerate(types)]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [rng.uniform(-10, 10), rng.uniform(-1, 1), rng.uniform(-1, 1)],
                                    degrees=True).as_matrix()
    T[:3, 3] = unit(rng.normal(size=3) * [1, 1, 0.2]) * rng.uniform(0.1, 0.5)
    Ti = np.linalg.inv(T)
    cam = rng.uniform([-3, -3, 1], [3, 3, 1.5])
    vis = np.flatnonzero(np.linalg.norm(P - cam, axis=1) < (1.2 if lone else 2.5))[: 1 if lone else None]
    qs, truth = [], {}
    for k in vis:
        t = types[k]
        bias = unit(rng.normal(size=3)) * rng.uniform(0, centre_bias) * base_x[t][0]
        qs.append(Query(len(qs), (Ti @ np.r_[P[k], 1])[:3] + bias + rng.normal(scale=0.03, size=3), 0.03**2 * np.eye(3),
                        base_x[t] * rng.uniform(0.6, 1.0, size=3), unit(base_e[t] + 0.1 * rng.normal(size=D))))
        truth[len(qs) - 1] = int(k)
    for _ in range(n_new):
        t = int(rng.integers(0, n_types))
        qs.append(Query(len(qs), cam + rng.uniform(-2, 2, size=3) * [1, 1, 0.3], 0.03**2 * np.eye(3),
                        base_x[t] * rng.uniform(0.6, 1.0, size=3), unit(base_e[t] + 0.1 * rng.normal(size=D))))
        truth[len(qs) - 1] = -1
    return qs, lms, truth


def score_frames(kitchen, lone, n, seed=1, params=ReidParams(), centre_bias=0.0):
    """(correct supported pairs, wrong supported pairs, mapped objects seen) over n random frames."""
    rng = np.random.default_rng(seed)
    good = bad = seen = 0
    for _ in range(n):
        qs, lms, truth = random_frame(rng, kitchen, lone, centre_bias=centre_bias)
        seen += sum(v >= 0 for v in truth.values())
        for h in hypotheses(qs, lms, params):
            if h.supported:
                good += sum(truth[q] == t for q, t in h.pairs)
                bad += sum(truth[q] != t for q, t in h.pairs)
    return good, bad, seen


@pytest.mark.parametrize("kitchen", [False, True])
def test_random_rooms_constellations_are_found_and_never_wrong(kitchen):
    """Frames that see several mapped objects (and 3 unmapped ones, look-alikes of mapped ones
    in the kitchen): every seen object re-identified, no wrong supported pair."""
    good, bad, seen = score_frames(kitchen, lone=False, n=40)
    assert bad == 0
    assert good >= 0.97 * seen


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 12))
def test_fit_correction_recovers_any_rigid_transform(seed, n):
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.normal(scale=2.0, size=3)
    Pq = rng.uniform(-3, 3, size=(n, 3))
    if np.sqrt(np.linalg.eigvalsh(np.cov(Pq.T, bias=True))[1]) < 0.2:
        return  # nearly collinear: the fall-backs are tested on their own
    Pl = Pq @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(fit_correction(Pq, Pl, rng.uniform(0.1, 1.0, size=n), ReidParams()), T, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), kitchen=st.booleans())
def test_hypotheses_do_not_depend_on_input_order(seed, kitchen):
    rng = np.random.default_rng(seed)
    qs, lms, _ = random_frame(rng, kitchen)
    ref = [(h.pairs, h.supported) for h in hypotheses(qs, lms, ReidParams()) if h.supported]
    pq, pl = rng.permutation(len(qs)), rng.permutation(len(lms))
    got = [(h.pairs, h.supported) for h in hypotheses([qs[k] for k in pq], [lms[k] for k in pl], ReidParams())
           if h.supported]
    assert got == ref


def test_centre_sigma_per_size_admits_a_big_object_seen_from_one_side():
    """Query 102 is the 1.8 m object with its centre 30 cm towards the seen side: out of the
    constellation with the default (its covariance says 5 mm), in it with 0.1 per metre of size."""
    qs, lms = room()
    biased = Query(102, qs[2].position + [0.0, 0.3, 0.0], qs[2].cov, qs[2].extent, qs[2].embedding)
    qs = qs[:2] + [biased] + qs[3:]
    (h, *_) = hypotheses(qs, lms, ReidParams())
    assert h.supported and (102, 2) not in h.pairs and len(h.pairs) == 4
    (h, *_) = hypotheses(qs, lms, ReidParams(centre_sigma_per_size=0.1))
    assert h.supported and (102, 2) in h.pairs and len(h.pairs) == 5
    with pytest.raises(ValueError, match="centre_sigma_per_size"):
        ReidParams(centre_sigma_per_size=-0.1)
