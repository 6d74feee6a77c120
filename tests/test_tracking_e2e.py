"""End to end on synthetic ``tiny`` sequences: generator -> front end -> tracker.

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


SEEDS = (2, 3, 4)  # several generated sequences, so the merging claim does not rest on one lucky seed


def _frames(tmp_path_factory, seed):
    out = tmp_path_factory.mktemp(f"tiny{seed}") / "seq"
    generate("tiny", seed=seed, out=out, progress=False)
    seq = open_sequence(out)
    cfg = Config()
    cfg.appearance.embedder = "histhog"  # no model download
    frames = list(FrontEnd(cfg, seq.intrinsics).process(seq.frames(0, len(seq))))
    p = out / "gt" / "mask_id_map.json"
    id_map = {int(k): int(v) for k, v in json.loads(p.read_text()).items()} if p.is_file() else {}
    return cfg, frames, id_map


@pytest.fixture(scope="module")
def tiny_all(tmp_path_factory):
    return {seed: _frames(tmp_path_factory, seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def tiny(tiny_all):
    return tiny_all[4]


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


def test_merging_lowers_duplicates_on_tiny(tiny_all):
    """Eq. 6 removes duplicates: on every seed merging never adds one, over all seeds it
    removes most of them (no merge 2 + 2 + 3, merge 0 + 1 + 1 duplicates when written)."""
    plain_total = merged_total = 0
    for seed, (cfg, frames, id_map) in tiny_all.items():
        cfg.tracker.merge = False
        plain, _ = _run(Tracker, cfg, frames)
        cfg.tracker.merge = True
        merged, results = _run(Tracker, cfg, frames)
        d_plain = duplicate_count(_gt_counts(plain, id_map))
        d_merged = duplicate_count(_gt_counts(merged, id_map))
        assert d_merged <= d_plain, seed
        plain_total += d_plain
        merged_total += d_merged
        # every merge is recorded once, the removed id is gone and lives on in the kept one
        merges = [m for r in results for m in r.merges]
        assert merges == merged.merges
        for m in merges:
            assert m.removed_id not in merged.tracks and merged.resolve(m.removed_id) in merged.tracks
            assert m.overlap > cfg.tracker.merge_tau and m.kept_id < m.removed_id
    assert plain_total >= len(SEEDS)
    assert merged_total <= plain_total // 2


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
