"""Input-chosen camera trust, the keyframe pose graph and object-level loop closure."""

import copy

import numpy as np
import pytest

from egograph.backend import make_estimator
from egograph.backend.keyframes import KeyframeSlamEstimator, camera_noise, resolve_pose_source, with_input
from egograph.backend.synthetic import make_problem, reappear_as_new_tracks
from egograph.config import Config
from egograph.errors import ConfigError


def cam_err(T_est, T_ref):
    return float(np.sqrt(np.mean(np.sum((T_est[:, :3, 3] - T_ref[:, :3, 3]) ** 2, axis=1))))


def run(est, results, relabels=None):
    """Feed ``results`` (copies) like the pipeline does: a track the back end
    re-identified is relabelled to the old id from the next frame on."""
    alias = {}
    for r in copy.deepcopy(results):
        for o in r.observations:
            while o.track_id in alias:
                o.track_id = alias[o.track_id]
        est.update(r)
        for kept, removed, T in getattr(est, "take_relabels", lambda: [])():
            alias[removed] = kept
            if relabels is not None:
                relabels.append((kept, removed, T))
    return est.finalize()


def test_pose_source_comes_from_meta_and_picks_the_camera_noise():
    cfg = Config()
    assert resolve_pose_source(cfg, None) == "ground_truth"
    assert resolve_pose_source(cfg, {"pose_source": "open_loop"}) == "open_loop"
    assert with_input(cfg, {"pose_source": "closed_loop"}).loops.pose_source == "closed_loop"
    assert cfg.loops.pose_source == "auto"  # the copy, not the caller's config
    assert camera_noise(cfg).prior_sigma_t == cfg.loops.trusted_prior_sigma_t
    cfg.loops.pose_source = "closed_loop"
    assert camera_noise(cfg).prior_sigma_t > 10 * cfg.loops.trusted_prior_sigma_t
    cfg.backend.trajectory_preset = "vio"  # an explicit preset wins
    assert camera_noise(cfg).prior_sigma_r == 0.005
    cfg.loops.pose_source = "imu"
    with pytest.raises(ConfigError, match="pose_source"):
        make_estimator("online-slam", cfg)
    cfg = Config()
    assert not isinstance(make_estimator("online-slam", cfg), KeyframeSlamEstimator)
    cfg.loops.pose_source = "open_loop"
    assert isinstance(make_estimator("online-slam", cfg), KeyframeSlamEstimator)


def test_online_slam_keeps_ground_truth_cameras():
    # partial-view bias: every observation of an object is off by the same few cm, so a loosely
    # held camera is dragged; ground-truth poses must stay put (issue 13: ATE +<= 0.2 cm)
    pb = make_problem(n_frames=240, n_static=25, n_moving=0, obs_per_frame=12, seed=3, sigma_t=0.01, sigma_r=0.01)
    rng = np.random.default_rng(0)
    bias = {j: rng.normal(0, 0.04, 3) for j in range(25)}
    for r in pb.results:
        for o in r.observations:
            o.T_camera_object = o.T_camera_object.copy()
            o.T_camera_object[:3, 3] += bias[o.track_id]
    true = pb.T_world_camera_true
    fin = run(make_estimator("online-slam", Config()), pb.results)
    assert cam_err(fin.cameras, true) < 0.002
    loose = Config()
    loose.loops.pose_source = "closed_loop"
    fin2 = run(make_estimator("online-slam", loose), pb.results)
    assert cam_err(fin2.cameras, true) > 2 * cam_err(fin.cameras, true)


def revisit_problem(seed=0, drift_yaw=0.004, drift_t=0.012, look_alike=False):
    """Two laps of a 20 s circle with a yaw / position drift growing in time;
    an object seen again after a gap of more than 150 frames comes back under a
    NEW track id (what a tracker on drifted poses does); embeddings are one
    unit vector per object (``look_alike``: all objects share one)."""
    pb = make_problem(n_frames=1200, n_static=30, n_moving=0, obs_per_frame=8, seed=seed, period_s=20.0,
                      sigma_t=0.04, sigma_r=0.04, drift_yaw_per_s=drift_yaw, drift_trans_per_s=drift_t)
    rng = np.random.default_rng(seed)
    emb = {j: v / np.linalg.norm(v) for j, v in ((j, rng.normal(size=16)) for j in range(30))}
    if look_alike:
        emb = {j: emb[0] for j in emb}
    return pb, reappear_as_new_tracks(pb, gap_frames=150, embeddings=emb)


def loop_cfg(closure="on"):
    cfg = Config()
    cfg.loops.pose_source = "open_loop"
    cfg.loops.closure = closure
    return cfg


def test_a_hand_built_loop_is_closed_and_the_camera_error_falls():
    pb, ident = revisit_problem()
    true = pb.T_world_camera_true
    drifted = np.array([r.T_world_camera for r in pb.results])
    est = make_estimator("online-slam", loop_cfg())
    relabels = []
    fin = run(est, pb.results, relabels)
    off = make_estimator("online-slam", loop_cfg("off"))  # the same keyframe graph without closures
    assert not isinstance(off, KeyframeSlamEstimator)
    open_loop = KeyframeSlamEstimator(loop_cfg())
    open_loop.closer.L = loop_cfg().loops
    open_loop.closer.L.reid_every = 10 ** 9  # never tries
    fin_open = run(open_loop, pb.results)
    e_in, e_open, e_closed = cam_err(drifted, true), cam_err(fin_open.cameras, true), cam_err(fin.cameras, true)
    lc = est.stats()["loop_closures"]
    assert lc["accepted"] >= 3
    assert all(ident[a] == ident[b] for _, a, b, _c in lc["accepted_pairs"])  # no wrong closure
    assert e_in > 0.15
    assert e_closed < 0.4 * e_in and e_closed < 0.4 * e_open
    # the re-identified track keeps the OLD id: the tracker is told (kept, removed, correction)
    assert relabels and all(ident[k] == ident[r] and k < r for k, r, _ in relabels)
    # the new track is gone from the map, its landmark fused into the old one
    assert all(r not in fin.objects for _, r, _ in relabels)


def test_a_look_alike_with_an_inconsistent_correction_is_rejected():
    from egograph.backend.loops import _Seen
    from egograph.backend.reid import Hypothesis

    pb, ident = revisit_problem()
    est = make_estimator("online-slam", loop_cfg())
    run(est, pb.results[:900])
    closer = est.closer
    n_acc = len(closer.closures)
    assert n_acc >= 2
    good = closer.closures[-1].correction @ np.linalg.inv(est.camera_pose(899) @ np.linalg.inv(est.inputs[899]))
    t = 899
    closer.seen[5000] = _Seen(t, t, 0.02)
    closer.seen[5001] = _Seen(t, t, 0.02)
    wrong = good.copy()
    wrong[:3, 3] += [1.0, -0.8, 0.0]  # a look-alike across the room: far from the drift the others agree on
    cov = np.diag([0.02 ** 2] * 3 + [0.03 ** 2] * 3)
    hyps = [Hypothesis(((0, 3),), wrong, 0.01, 1.5, True, cov),
            Hypothesis(((1, 4),), good, 0.01, 1.2, False, cov)]
    G = est.camera_pose(t) @ np.linalg.inv(est.inputs[t])
    out = closer._decide(t, hyps, [5000, 5001], est.camera_pose(t), est.layer, G, int(round(10 * est.walked[t])))
    assert out == []
    rejected = [e for e in closer.events if not e.accepted and e.frame == t]
    assert {e.pairs for e in rejected} == {((5000, 3),), ((5001, 4),)}
    reasons = {e.pairs[0][0]: e.reason for e in rejected}
    assert "look-alike" in reasons[5001] and reasons[5000]
    assert len(closer.closures) == n_acc
    assert est.stats()["loop_closures"]["rejected"] >= 2


def test_a_re_identified_object_keeps_its_track_id():
    from tracking_builders import det, frame, pts, shell

    from egograph.tracking.tracker import Tracker

    tr = Tracker(Config())
    P = pts(shell((0, 0, 0), (20, 10, 8)))
    tr.step(frame(0), [det(1, P)])
    for i in range(1, 5):
        tr.step(frame(i), [])
    drift = np.eye(4)
    drift[:3, 3] = [0.6, 0.0, 0.0]  # the same object, lifted with a drifted camera: too far to associate
    r = tr.step(frame(5), [det(1, P + drift[:3, 3])])
    assert sorted(tr.tracks) == [1, 2] and {o.track_id for o in r.observations} == {2}
    T = np.linalg.inv(drift)  # the loop closure's correction: map = T @ drifted
    m = tr.relabel(2, 1, T, 5)
    assert m is not None and (m.kept_id, m.removed_id) == (1, 2)
    assert sorted(tr.tracks) == [1] and tr.resolve(2) == 1
    assert np.allclose(tr.tracks[1].centroid, P.mean(axis=0), atol=0.01)  # the points were moved onto the map
    # the object seen again where the map has it: the old id
    r = tr.step(frame(6), [det(1, P)])
    assert [o.track_id for o in r.observations] == [1]
    assert tr.relabel(2, 1, T, 6) is None  # already folded


def test_offline_gnc_keeps_the_closures_and_fuses_duplicates_in_hindsight():
    pb, ident = revisit_problem()
    true = pb.T_world_camera_true
    on = make_estimator("online-slam", loop_cfg())
    fin_on = run(on, pb.results)
    off = make_estimator("offline", loop_cfg())
    fin_off = run(off, pb.results)
    st = off.stats()
    assert st["batch"]["solver"] == "gnc-tls" and st["batch"]["loops"] >= 3
    assert st["loop_closures"]["rejected_offline"] == 0  # every online closure was right
    assert cam_err(fin_off.cameras, true) < 1.1 * cam_err(fin_on.cameras, true) + 0.002
    assert len(fin_off.per_frame) == len(pb.results)
    # no drift and no online re-identification: every revisit is a duplicate the second pass fuses
    pb2, ident2 = revisit_problem(drift_yaw=0.0, drift_t=0.0)
    cfg = loop_cfg()
    cfg.loops.reid_every = 10 ** 9
    off2 = make_estimator("offline", cfg)
    fin2 = run(off2, pb2.results)
    pairs = off2.hindsight
    dups = {j for j in ident2 if j >= 1000}
    assert len(pairs) >= 0.8 * len(dups)
    assert all(ident2[a] == ident2[b] and a < b for a, b in pairs)
    assert all(b not in fin2.objects for _, b in pairs)
    assert {(k, r) for k, r, _ in off2.take_relabels()} == set(pairs)


def test_eval_counts_wrong_closures_from_ground_truth():
    from egograph.eval.data import NO_ID, RunTracks
    from egograph.eval.loops import closure_counts

    # frames 0, 10, 20; tracks 1, 2 (GT 0 and 1) at frame 0, track 3 (GT 0) and 4 (GT 1) at frame 10
    ids = np.array([1, 2, 1, 2, 3, 4, 1, 2])
    gtc = np.array([0, 1, 0, 1, 0, 1, 0, 1])
    m = len(ids)
    run = RunTracks(np.array([0, 10, 20]), np.zeros(3, dtype=np.int64), np.tile(np.eye(4), (3, 1, 1)),
                    np.array([0, 2, 6, 8]), ids, np.zeros((m, 3)), np.tile([1.0, 0, 0, 0], (m, 1)), np.ones((m, 3)),
                    np.zeros(m, bool), np.ones(m, bool), ids.copy(), np.ones(m))
    stats = {"loop_closures": {"accepted": 2, "rejected": 5,
                               "accepted_pairs": [[15, 3, 1, 0], [15, 4, 1, 1], [15, 4, 2, 1]]}}
    lc = closure_counts(run, gtc, stats)
    assert (lc["accepted"], lc["rejected"], lc["wrong"], lc["wrong_pairs"]) == (2, 5, 1, 1)
    assert closure_counts(run, gtc, {}) is None
    gtc[4] = NO_ID  # track 3 stands for no GT object: unverified, not wrong
    assert closure_counts(run, gtc, stats)["unverified_pairs"] == 1


def test_keyframe_graph_retires_the_past_of_moved_objects():
    pb = make_problem(n_frames=400, n_static=15, n_moving=2, obs_per_frame=8, seed=5, move_frames=60,
                      drift_yaw_per_s=0.002, drift_trans_per_s=0.01)
    est = KeyframeSlamEstimator(loop_cfg())
    fin = run(est, pb.results)
    st = est.stats()
    assert st["solver_faults"] == 0
    assert set(fin.objects) >= set(pb.moving_ids)  # the moved objects are still in the map
    # a moved object seen at rest again: its moving chain left iSAM2 (retire_after frames later)
    rested = [j for j in pb.moving_ids if not est.layer.tracks[j].moving]
    assert rested
    for j in rested:
        assert len(est.layer.tracks[j].history) == 1
        assert not [r for r in est.records if r.track == j and r.kind in ("motion", "link")]
    assert est.counts["motion"] > len([r for r in est.records if r.kind == "motion"])  # added > held
    keyed = {k for r in est.records for k in r.keys}
    assert all(est.isam.valueExists(k) for k in keyed)


def test_open_loop_keyframes_get_a_gravity_prior_and_no_absolute_pose_prior():
    """Open-loop VIO observes roll and pitch (gravity), never yaw or position:
    a keyframe after the first gets an attitude factor that ignores a yaw or a
    shift of the camera and penalises a tilt; no pose prior pulls the keyframes
    back onto the drifted input."""
    import gtsam
    from scipy.spatial.transform import Rotation

    from factors.records import FactorRecord, to_factor

    pb, _ = revisit_problem()
    est = KeyframeSlamEstimator(loop_cfg())
    est.closer.L.reid_every = 10 ** 9
    run(est, pb.results[:40])
    counts = est.stats()["factors"]
    assert counts.get("camera_prior") == 1  # the gauge only
    assert counts.get("gravity", 0) >= 2
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [0.7, 0.1, -0.2]).as_matrix()
    f = to_factor(FactorRecord("gravity", (0,), T, np.array([0.01]), False, 0, None, direction=np.array([0.0, 0.0, 1.0])))

    def err(R, t):
        v = gtsam.Values()
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = R, t
        v.insert(0, gtsam.Pose3(P))
        return f.error(v)

    assert err(T[:3, :3], [0, 0, 0]) < 1e-12
    assert err(Rotation.from_euler("z", 0.5).as_matrix() @ T[:3, :3], [3.0, -2.0, 1.0]) < 1e-12  # yaw, shift: free
    assert err(Rotation.from_euler("x", 0.05).as_matrix() @ T[:3, :3], [0, 0, 0]) == pytest.approx(0.5 * 25, rel=0.02)


def test_a_stale_retirement_never_removes_the_key_a_new_stop_links_to():
    """An object stops (its past is due to retire ``retire_after`` frames later),
    moves again and stops again exactly on that date: the stale date must not
    retire the moving node the new stop's link factor points at (it did: GTSAM
    fault, the track's factors dropped)."""
    pb = make_problem(n_frames=80, n_static=4, n_moving=0, obs_per_frame=4, seed=2)
    j = pb.results[0].observations[0].track_id
    cfg = loop_cfg()
    R = int(cfg.backend.retire_after)
    first_stop = 15
    moving = set(range(10, first_stop)) | set(range(20, first_stop + R))  # stops again at first_stop + R
    results = copy.deepcopy(pb.results)
    for r in results:
        for o in r.observations:
            if o.track_id == j:
                o.moving = r.frame_index in moving
    est = KeyframeSlamEstimator(cfg)
    est.closer.L.reid_every = 10 ** 9
    run(est, results)
    assert est.stats()["solver_faults"] == 0
    keyed = {k for r in est.records for k in r.keys}
    assert all(est.isam.valueExists(k) for k in keyed)


def test_up_axis_is_resolved_from_the_input():
    cfg = Config()
    assert with_input(cfg, {"source": "adt"}).loops.up_axis == "y"  # ADT's scene frame: gravity along -y
    assert with_input(cfg, {"source": "egograph-synth:apartment-vio"}).loops.up_axis == "z"
    cfg.loops.up_axis = "-z"
    assert with_input(cfg, {"source": "adt"}).loops.up_axis == "-z"  # an explicit axis wins


def test_a_loop_closure_update_relinearizes_and_closes_the_loop_with_batched_updates():
    """With [loops] batch_updates (one iSAM2 update per keyframe) and relinearize_skip, the
    update that adds a loop closure still relinearizes (it moves the whole map)."""
    from test_backend_keyframes import CountingIsam

    pb, ident = revisit_problem()
    cfg = loop_cfg()
    cfg.loops.relinearize_skip = 3  # relinearization between keyframes' updates is skipped ...
    assert cfg.loops.batch_updates
    est = KeyframeSlamEstimator(cfg)
    calls = []
    est.isam = CountingIsam(est.isam, calls)
    fin = run(est, pb.results)
    lc = est.stats()["loop_closures"]
    assert lc["accepted"] >= 3 and sum(calls) >= lc["accepted"]
    assert len(calls) < len(pb.results) / 2
    drifted = np.array([r.T_world_camera for r in pb.results])
    assert cam_err(fin.cameras, pb.T_world_camera_true) < 0.4 * cam_err(drifted, pb.T_world_camera_true)
