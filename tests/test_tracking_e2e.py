"""End to end on the synthetic ``tiny`` sequence: generator -> front end -> tracker.

Duplicates are ground-truth objects that are the dominant mask id of two or
more tracks (mask ids mapped to GT ids with ``gt/mask_id_map.json``).
"""

import json

import numpy as np
import pytest

from egograph.config import Config
from egograph.frontend.frontend import FrontEnd
from egograph.io.sequence import open_sequence
from egograph.synth import generate
from egograph.tracking.merging import duplicate_count
from egograph.tracking.osnom import OsnomTracker
from egograph.tracking.tracker import Tracker


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "seq"
    # seed 4: a sequence where partial views leave overlapping duplicates that Eq. 6 (tau = 0.3)
    # resolves; the counts depend on the generator's output (re-check the seed if it changes)
    generate("tiny", seed=4, out=out, progress=False)
    seq = open_sequence(out)
    cfg = Config()
    cfg.appearance.embedder = "histhog"  # no model download
    frames = list(FrontEnd(cfg, seq.intrinsics).process(seq.frames(0, len(seq))))
    p = out / "gt" / "mask_id_map.json"
    id_map = {int(k): int(v) for k, v in json.loads(p.read_text()).items()} if p.is_file() else {}
    return cfg, frames, id_map


def _gt_counts(tracker, id_map):
    out = {}
    for tid, t in tracker.tracks.items():
        c: dict[int, int] = {}
        for m, n in t.mask_id_counts.items():
            g = id_map.get(m, m)
            c[g] = c.get(g, 0) + n
        out[tid] = c
    return out


def _run(cls, cfg, frames):
    tr = cls(cfg)
    results = [tr.step(f, d) for f, d in frames]
    return tr, results


def test_merging_lowers_duplicates_on_tiny(tiny):
    cfg, frames, id_map = tiny
    cfg.tracker.merge = False
    plain, _ = _run(Tracker, cfg, frames)
    cfg.tracker.merge = True
    merged, results = _run(Tracker, cfg, frames)
    d_plain = duplicate_count(_gt_counts(plain, id_map))
    d_merged = duplicate_count(_gt_counts(merged, id_map))
    assert d_plain >= 1
    assert d_merged < d_plain
    assert len(merged.tracks) < len(plain.tracks)
    # every merge is recorded once, the removed id is gone and lives on in the kept one
    merges = [m for r in results for m in r.merges]
    assert merges and merges == merged.merges
    for m in merges:
        assert m.removed_id not in merged.tracks and merged.resolve(m.removed_id) in merged.tracks
        assert m.overlap > cfg.tracker.merge_tau and m.kept_id < m.removed_id


def test_tiny_tracks_are_consistent(tiny):
    cfg, frames, id_map = tiny
    cfg.tracker.merge = True
    tr, results = _run(Tracker, cfg, frames)
    n_det = sum(len(d) for _, d in frames)
    assert n_det > 0
    # one observation per detection, each naming a live track of that frame
    assert sum(len(r.observations) for r in results) == n_det
    for r in results:
        ids = {s.track_id for s in r.tracks}
        assert {o.track_id for o in r.observations} <= ids
        for o in r.observations:
            assert np.allclose(o.T_camera_object[3], [0, 0, 0, 1]) and o.sigma_t > 0
    # the map never forgets: the number of tracks only drops through merges
    counts = [len(r.tracks) for r in results]
    for a, b, r in zip(counts, counts[1:], results[1:]):
        assert b >= a - len(r.merges)
    assert all(s.num_points <= cfg.tracker.max_points_per_track for s in tr.summaries())


def test_osnom_runs_on_tiny(tiny):
    cfg, frames, id_map = tiny
    tr, results = _run(OsnomTracker, cfg, frames)
    assert len(tr.tracks) >= 1 and not tr.merges
    assert sum(len(r.observations) for r in results) == sum(len(d) for _, d in frames)
