"""Keyframe selection and bounded memory of the keyframe pose graph (``online-slam`` on open-loop input)."""

import copy

import numpy as np

from egograph.backend.keyframes import KeyframeSlamEstimator
from egograph.backend.synthetic import make_problem
from egograph.config import Config


def open_loop_cfg(**loops):
    cfg = Config()
    cfg.loops.pose_source = "open_loop"
    cfg.loops.closure = "on"
    cfg.loops.reid_every = 10 ** 9  # these tests are about the pose graph, not re-identification
    for k, v in loops.items():
        setattr(cfg.loops, k, v)
    return cfg


def feed(est, results):
    for r in copy.deepcopy(results):
        est.update(r)
    return est.finalize()


def cam_err(T_est, T_ref):
    return float(np.sqrt(np.mean(np.sum((T_est[:, :3, 3] - T_ref[:, :3, 3]) ** 2, axis=1))))


def test_a_fast_walk_does_not_make_every_frame_a_keyframe():
    # 0.4 m and 0.4 rad per frame: distance / angle alone would take a keyframe every frame
    pb = make_problem(n_frames=120, n_static=10, n_moving=0, obs_per_frame=5, seed=1, period_s=0.5)
    est = KeyframeSlamEstimator(open_loop_cfg())
    fin = feed(est, pb.results)
    gaps = np.diff(est.kf_frames)
    g = est.cfg.loops.keyframe_min_gap
    assert g >= 2 and gaps.min() >= g
    assert len(est.kf_frames) <= 120 // g + 1
    assert gaps.max() <= est.cfg.loops.keyframe_every
    assert np.isfinite(fin.cameras).all() and len(fin.cameras) == 120


def test_a_changed_view_makes_a_keyframe_before_the_regular_one():
    # a slow walk (keyframes every keyframe_every = 10 frames); from frame 45 on other objects are in view
    pb = make_problem(n_frames=60, n_static=20, n_moving=0, obs_per_frame=5, seed=2, period_s=200.0)
    for r in pb.results:
        if r.frame_index >= 45:
            for o in r.observations:
                o.track_id += 500
    est = KeyframeSlamEstimator(open_loop_cfg())
    feed(est, pb.results)
    assert est.kf_frames[:6] == [0, 10, 20, 30, 40, 45]
    off = KeyframeSlamEstimator(open_loop_cfg(keyframe_min_covisible_fraction=0.0))
    feed(off, pb.results)
    assert off.kf_frames[:6] == [0, 10, 20, 30, 40, 50]


def laps(n_frames, seed=3):
    """A camera circling a room of 30 objects every 20 s (600 frames), drifting."""
    return make_problem(n_frames=n_frames, n_static=30, n_moving=0, obs_per_frame=8, seed=seed, period_s=20.0,
                        sigma_t=0.02, sigma_r=0.02, drift_yaw_per_s=0.002, drift_trans_per_s=0.006)


def test_the_keyframe_budget_bounds_the_graph_on_revisited_ground():
    budget = 60  # above what keyframe_cull_age_frames keeps anyway (300 frames: ~40 keyframes)
    short, long_ = laps(900), laps(1800)
    est = KeyframeSlamEstimator(open_loop_cfg(keyframe_budget=budget))
    fin = feed(est, short.results)
    est2 = KeyframeSlamEstimator(open_loop_cfg(keyframe_budget=budget))
    fin2 = feed(est2, long_.results)
    full = KeyframeSlamEstimator(open_loop_cfg(keyframe_budget=0))
    fin_full = feed(full, long_.results)
    st, st2, st_full = est.stats(), est2.stats(), full.stats()
    assert st2["keyframes_culled"] > st["keyframes_culled"] > 0 and st_full["keyframes_culled"] == 0
    assert len(est2.kf_frames) <= budget + 5
    assert st_full["keyframes"] > 2.5 * budget
    # twice the sequence, (about) the same graph; without the budget it grows with the sequence
    assert st2["num_factors"] <= 1.2 * st["num_factors"] and st_full["num_factors"] > 1.8 * st2["num_factors"]
    # culled keyframes left iSAM2; every key of a held record is in it
    culled = {f for f, *_ in est2._culled}
    assert not any(est2.isam.valueExists(est2.keys.camera(f)) for f in culled)
    assert all(est2.isam.valueExists(k) for r in est2.records for k in r.keys)
    assert est2.isam.getFactorsUnsafe().nrFactors() == len(est2.records)
    # every frame keeps a camera: frames of culled keyframes ride on their neighbours
    true = long_.T_world_camera_true
    drifted = np.array([r.T_world_camera for r in long_.results])
    assert len(fin2.cameras) == 1800 and np.isfinite(fin2.cameras).all()
    assert cam_err(fin2.cameras, true) < 0.5 * cam_err(drifted, true)
    assert cam_err(fin2.cameras, true) < 3 * cam_err(fin_full.cameras, true) + 0.01
    assert len(fin.cameras) == 900


def test_per_frame_observation_lists_are_summed_per_keyframe():
    pb = laps(600)
    est = KeyframeSlamEstimator(open_loop_cfg())
    feed(est, pb.results)
    n_obs = {}
    for r in pb.results:
        for o in r.observations:
            n_obs[o.track_id] = n_obs.get(o.track_id, 0) + 1
    kfs = set(np.unique(est.kf_of[:600]).tolist())
    for key, (frames, _w) in est.layer.obs_frames.items():
        j = est.keys.track_of(key)
        old = [f for f in frames if f < est.kf_frames[-1]]
        assert set(old) <= kfs  # one entry per keyframe that saw it
        assert len(frames) <= n_obs[j] // 2 + est.cfg.loops.keyframe_every


def test_the_final_trajectory_interpolates_the_keyframe_corrections():
    pb = laps(200)
    est = KeyframeSlamEstimator(open_loop_cfg())
    fin = feed(est, pb.results)
    for k in est.kf_frames:
        np.testing.assert_allclose(fin.cameras[k], est.camera_pose(k), atol=1e-9)
    a, b = est.kf_frames[3], est.kf_frames[4]
    t = (a + b) // 2
    Ca, Cb = (est.camera_pose(f) @ np.linalg.inv(est.inputs[f]) for f in (a, b))
    C = fin.cameras[t] @ np.linalg.inv(est.inputs[t])
    s = (est.walked[t] - est.walked[a]) / (est.walked[b] - est.walked[a])
    np.testing.assert_allclose(C[:3, 3], Ca[:3, 3] + s * (Cb[:3, 3] - Ca[:3, 3]), atol=2e-3)
    assert np.isfinite(fin.cameras).all()


def test_a_moving_object_gets_a_node_per_keyframe_not_per_frame():
    """A carried object's node tells nothing about the cameras: in the keyframe graph it gets one
    per keyframe it is seen moving in (per-frame nodes piled up in iSAM2: 5,818 keys for 300
    keyframes on bench_backend's 3000 frames), and it still ends where it was put down."""
    pb = make_problem(n_frames=200, n_static=15, n_moving=2, obs_per_frame=8, seed=4, move_frames=80)
    est = KeyframeSlamEstimator(open_loop_cfg())
    moving_frames = {r.frame_index for r in pb.results for o in r.observations if o.moving}
    assert len(moving_frames) > 40
    fin = feed(est, pb.results)
    import gtsam

    nodes = [k for k in est.layer.poses if chr(gtsam.Symbol(k).chr()) == "o"]
    kf_moving = moving_frames & set(est.kf_frames)
    assert 0 < len(nodes) <= len(pb.moving_ids) * len(kf_moving) < len(moving_frames)
    for j in pb.moving_ids:  # put down where it ends
        err = fin.objects[j].T_world_object[:3, 3] - pb.T_world_object_true[j][-1][:3, 3]
        assert np.linalg.norm(err) < 0.1


class CountingIsam:
    """iSAM2 with its updates recorded (``force_relinearize`` of each)."""

    def __init__(self, isam, calls):
        self.isam, self.calls = isam, calls

    def __getattr__(self, name):
        return getattr(self.isam, name)

    def update(self, *args, **kw):
        self.calls.append(bool(kw.get("force_relinearize", False)))
        return self.isam.update(*args, **kw)


def test_a_frames_factors_wait_for_the_next_keyframe_and_give_the_same_map():
    """[loops] batch_updates: one iSAM2 update per keyframe instead of one per frame (on
    bench_backend's 3000 frames 26 -> 1 ms median), the same objects published every frame
    (a new one at its initial value; at a keyframe also those the frames since touched), and
    the same final map and trajectory."""
    pb = laps(600)
    batched = KeyframeSlamEstimator(open_loop_cfg())
    per_frame = KeyframeSlamEstimator(open_loop_cfg(batch_updates=False, relinearize_skip=1))
    assert batched.cfg.loops.batch_updates
    calls_b, calls_p = [], []
    batched.isam, per_frame.isam = CountingIsam(batched.isam, calls_b), CountingIsam(per_frame.isam, calls_p)
    new_at_non_keyframes = 0
    seen = set()
    for r in copy.deepcopy(pb.results):
        out_b, out_p = batched.update(copy.deepcopy(r)), per_frame.update(r)
        if r.frame_index in batched.kf_frames:  # the keyframe's update moved what the frames since touched
            assert set(out_b) >= set(out_p)
        else:
            assert set(out_b) == set(out_p)
        for j, e in out_b.items():
            assert np.isfinite(e.T_world_object).all()
            if j not in seen and r.frame_index not in batched.kf_frames:
                new_at_non_keyframes += 1
        seen |= set(out_b)
    assert new_at_non_keyframes > 0
    fin_b, fin_p = batched.finalize(), per_frame.finalize()
    n_kf = len(np.unique(batched.kf_of[:600]))
    assert len(calls_b) <= n_kf + 5 < 600 <= len(calls_p)
    true = pb.T_world_camera_true
    assert cam_err(fin_b.cameras, fin_p.cameras) < 0.005
    assert cam_err(fin_b.cameras, true) < cam_err(fin_p.cameras, true) + 0.002
    assert set(fin_b.objects) == set(fin_p.objects)
    d = [np.linalg.norm(fin_b.objects[j].T_world_object[:3, 3] - fin_p.objects[j].T_world_object[:3, 3])
         for j in fin_b.objects]
    assert max(d) < 0.01


class RelinearizationCounter:
    """iSAM2 with the number of variables each update relinearized recorded (new
    variables, which iSAM2 counts as relinearized, left out)."""

    def __init__(self, isam, counts):
        self.isam, self.counts = isam, counts

    def __getattr__(self, name):
        return getattr(self.isam, name)

    def update(self, *args, **kw):
        res = self.isam.update(*args, **kw)
        new = args[1].size() if len(args) > 1 else 0
        self.counts.append(int(res.getVariablesRelinearized()) - int(new))
        return res


def test_the_keyframe_graph_relinearizes_by_its_own_thresholds():
    """[loops] relinearize_threshold_rad / _m, not [backend] relinearize_threshold (the
    fixed-lag window's), decide which poses the keyframe graph relinearizes: the default 5 cm
    translation threshold relinearizes far fewer than 1 cm (on bench_backend's 3000 frames
    p95 35 -> 18 ms per frame) and finds the same cameras."""
    pb = laps(600)
    true = pb.T_world_camera_true
    drifted = np.array([r.T_world_camera for r in pb.results])
    runs = {}
    for name, loops_m, backend_thr in (("1 cm", 0.01, None), ("default", None, None), ("backend tiny", None, 1e-9)):
        cfg = open_loop_cfg() if loops_m is None else open_loop_cfg(relinearize_threshold_m=loops_m)
        if backend_thr is not None:
            cfg.backend.relinearize_threshold = backend_thr
        est = KeyframeSlamEstimator(cfg)
        counts = []
        est.isam = RelinearizationCounter(est.isam, counts)
        fin = feed(est, pb.results)
        runs[name] = (sum(counts), fin.cameras)
    L = Config().loops
    assert (L.relinearize_threshold_rad, L.relinearize_threshold_m) == (0.01, 0.05)
    assert runs["default"][0] == runs["backend tiny"][0] and np.array_equal(runs["default"][1], runs["backend tiny"][1])
    assert runs["default"][0] < 0.8 * runs["1 cm"][0]
    err, err_tight = cam_err(runs["default"][1], true), cam_err(runs["1 cm"][1], true)
    assert err < err_tight + 0.005 and err < 0.5 * cam_err(drifted, true)
