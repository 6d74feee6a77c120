"""Track confirmation (``[tracker] confirm_hits`` / ``confirm_window_frames``): in
the graph modes on open-loop input a track seen in fewer than ``confirm_hits``
frames leaves the map once it has gone ``confirm_window_frames`` unseen; the
heuristic tracker (the paper's), and every mode on trusted poses, keeps every track."""

import numpy as np
import pytest

from egograph.config import Config
from egograph.tracking.tracker import Tracker
from tracking_builders import det, frame, pts, shell

BOX = shell((0, 0, 0), (19, 9, 9))  # a 20 x 10 x 10 cm box at the origin
FAR = pts(shell((0, 0, 0), (9, 9, 9))) + [2.0, 0.0, 0.0]  # a 10 cm box 2 m away


def _tracker(hits: int = 2, window: int | None = None) -> Tracker:
    cfg = Config()
    if window is not None:
        cfg.tracker.confirm_window_frames = window
    tr = Tracker(cfg)
    tr.confirm_hits = hits
    return tr


def _run(tr: Tracker, glimpses: list[int], n: int = 40) -> Tracker:
    """The box seen in every frame, the far box only in the frames ``glimpses``."""
    for i in range(n):
        tr.step(frame(i), [det(5, pts(BOX))] + ([det(6, FAR)] if i in glimpses else []))
    return tr


def test_a_track_seen_once_leaves_the_map_after_the_window():
    cfg = Config()
    assert (cfg.tracker.confirm_hits, cfg.tracker.confirm_window_frames) == (2, 15)
    tr = _tracker()
    for i in range(40):
        r = tr.step(frame(i), [det(5, pts(BOX))] + ([det(6, FAR)] if i == 3 else []))
        assert sorted(tr.tracks) == ([1, 2] if 3 <= i <= 3 + 15 else [1]), i  # in the map up to 15 frames unseen
        assert r.dropped == ([2] if i == 3 + 16 else [])
    assert tr.unconfirmed == [2]
    assert all(t.track_id == 1 for t in tr.states(39))


def test_a_track_seen_twice_stays_and_by_default_every_track_stays():
    assert sorted(_run(_tracker(), [3, 10]).tracks) == [1, 2]  # confirmed
    plain = _run(Tracker(Config()), [3])  # a Tracker alone is the paper's: confirm_hits 1
    assert sorted(plain.tracks) == [1, 2] and plain.unconfirmed == []
    assert sorted(_run(_tracker(window=100), [3]).tracks) == [1, 2]


@pytest.mark.parametrize("mode,source,on", [
    ("online-slam", "open_loop", True), ("offline", "open_loop", True), ("online", "open_loop", True),
    ("heuristic", "open_loop", False), ("online-slam", "ground_truth", False), ("offline", "closed_loop", False),
])
def test_the_mapper_confirms_tracks_in_graph_modes_on_open_loop_input(mode, source, on):
    from egograph.mapper import ObjectMapper
    from tracking_builders import K

    cfg = Config()
    cfg.appearance.embedder = "histhog"  # no model
    m = ObjectMapper(K, cfg, mode=mode, meta={"pose_source": source})
    assert m.tracker.confirm_hits == (2 if on else 1)


def test_a_dropped_id_is_never_reused_and_later_estimates_of_it_are_ignored():
    tr = _run(_tracker(), [3])
    assert 2 not in tr.tracks
    from egograph.observations import ObjectEstimate

    tr.apply_estimates({2: ObjectEstimate(2, np.eye(4), np.ones(3), None, False)})  # the graph still holds it
    tr.step(frame(40), [det(5, pts(BOX)), det(7, FAR + [0.0, 3.0, 0.0])])
    assert sorted(tr.tracks) == [1, 3]


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_the_back_end_stops_publishing_a_dropped_track(mode):
    """FrameResult.dropped: the graph keeps the landmark but neither publishes it nor
    offers it to re-identification or the hindsight fusion (layer.alive_tracks)."""
    import copy

    from egograph.backend import make_estimator
    from egograph.backend.synthetic import make_problem

    pb = make_problem(n_frames=60, n_static=6, n_moving=0, obs_per_frame=4, seed=5)
    victim = pb.results[0].observations[0].track_id
    runs = {}
    for drop in (False, True):
        cfg = Config()
        cfg.pipeline.mode = mode
        cfg.loops.pose_source = "open_loop" if mode != "online" else "ground_truth"
        est = make_estimator(mode, cfg)
        for r in copy.deepcopy(pb.results):
            if drop and r.frame_index == 30:
                r.dropped = [victim]
            if drop and r.frame_index > 20:  # unseen since frame 20, dropped at 30 (as the tracker would)
                r.observations = [o for o in r.observations if o.track_id != victim]
            out = est.update(r)
            if drop and r.frame_index >= 30:
                assert victim not in (out or {})
        runs[drop] = est.finalize()
    assert victim in runs[False].objects and victim not in runs[True].objects
    assert set(runs[True].objects) == set(runs[False].objects) - {victim}
