"""The track score (AP's ranking): E / (E + E_half), E = summed detection confidences."""

import dataclasses
import json

import numpy as np
import pytest

from egograph.config import Config
from egograph.eval.detection import detection_scores
from egograph.observations import Merge
from egograph.output.writer import summary_to_json, tracks_to_json
from egograph.tracking.track import track_score
from egograph.tracking.tracker import Tracker
from tracking_builders import det, frame, pts, shell


def test_track_score_is_half_at_half_evidence_and_monotone():
    assert track_score(5.0, 5.0) == pytest.approx(0.5)
    assert track_score(0.0, 5.0) == 0.0
    s = [track_score(e, 5.0) for e in (1, 2, 10, 100, 1e6)]
    assert all(a < b for a, b in zip(s, s[1:])) and s[-1] < 1.0


def _cube(offset):
    return pts(shell((0, 0, 0), (9, 9, 9)) + np.asarray(offset))


def test_tracks_accumulate_confidence_and_merges_add_it():
    tr = Tracker(Config())
    A, B = _cube((0, 0, 0)), _cube((60, 0, 0))
    weak = dataclasses.replace(det(2, B), confidence=0.5)
    tr.step(frame(0), [det(1, A), weak])
    for i in range(1, 6):
        tr.step(frame(i), [det(1, A)])
    s = {t.track_id: t for t in tr.states(5)}
    assert set(s) == {1, 2}
    assert s[1].confidence == pytest.approx(6 / 11)  # six detections of confidence 1, half at 5
    assert s[2].confidence == pytest.approx(0.5 / 5.5)
    t1, t2 = tr.tracks[1], tr.tracks[2]
    t1.absorb_track(t2, Merge(kept_id=1, removed_id=2, frame_index=5, overlap=0.0))
    assert t1.evidence == pytest.approx(6.5)
    summ = {x.track_id: x for x in tr.summaries()}
    assert summ[1].confidence == pytest.approx(6.5 / 11.5)


def test_confidence_is_written_and_ranks_ap():
    tr = Tracker(Config())
    tr.step(frame(0), [det(1, _cube((0, 0, 0))), det(2, _cube((60, 0, 0)))])
    for i in range(1, 4):
        tr.step(frame(i), [det(2, _cube((60, 0, 0)))])
    objs = tracks_to_json(tr.states(3))
    json.dumps(objs)
    conf = {o["id"]: o["confidence"] for o in objs}
    assert conf[2] > conf[1] > 0
    assert summary_to_json(tr.summaries()[0], None)["confidence"] == pytest.approx(conf[1])
    # one GT box, matched by track 2 only: ranked by confidence the true positive comes first (AP 1);
    # with ties in id order the false positive (track 1) would come first
    iou = np.array([[0.0], [0.9]])
    ranked = detection_scores(iou, np.array([conf[1], conf[2]]), (0.5,))
    tied = detection_scores(iou, None, (0.5,))
    assert ranked.mean_ap == pytest.approx(1.0)
    assert tied.mean_ap < ranked.mean_ap
