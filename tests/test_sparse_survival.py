"""Held-object id survival: the counting on hand-built tracks, and with vs without 2D anchoring
on a short interaction-heavy synthetic sequence."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from egograph.sparse.survival import held_id_survival, survival_counts

REPO = Path(__file__).resolve().parents[1]


def _tracks(per_frame: list[list[tuple[int, int, bool]]]):
    """(frames, row_start, ids, gid, visible) from, per frame, (track id, GT id it stands for, visible)."""
    counts = [len(rows) for rows in per_frame]
    flat = [r for rows in per_frame for r in rows]
    return (np.arange(len(per_frame)), np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            np.array([r[0] for r in flat], np.int64), np.array([r[1] for r in flat], np.int64),
            np.array([r[2] for r in flat], bool))


def test_counting_on_hand_built_tracks():
    # object 7 held 3..5: track 1 before, track 2 after (the id swapped at the interaction);
    # object 8 held 3..5: track 3 on both sides (survives), a hidden track 4 also stands for 8;
    # object 9 held 3..5: seen before only (not evaluated)
    per_frame = []
    for f in range(10):
        rows = [(3, 8, f != 4)]
        if f <= 3:
            rows += [(1, 7, True), (5, 9, True)]
        if f >= 6:
            rows += [(2, 7, True), (4, 8, False)]
        per_frame.append(rows)
    inter = [SimpleNamespace(instance_id=g, start_frame=3, end_frame=5) for g in (7, 8, 9)]
    s = survival_counts(inter, *_tracks(per_frame), window=30)
    assert (s.interactions, s.evaluated, s.survived) == (3, 2, 1)
    assert [(d["before"], d["after"], d.get("survived")) for d in s.details] == [(1, 2, False), (3, 3, True), (5, None, None)]
    # a window that ends before the track is seen after the release: nothing to compare
    s = survival_counts(inter[:1], *_tracks(per_frame[:6] + [[]] * 4 + per_frame[6:]), window=3)
    assert (s.evaluated, s.survived) == (0, 0)
    # an invisible (not updated) track does not count as seen
    frames, rs, ids, gid, vis = _tracks(per_frame)
    s = survival_counts(inter[:1], frames, rs, ids, gid, np.where(ids == 1, False, vis), window=30)
    assert s.details[0]["before"] is None and s.evaluated == 0


@pytest.fixture(scope="module")
def handling(tmp_path_factory):
    from egograph.synth import generate

    out = tmp_path_factory.mktemp("surv") / "kh"
    generate("kitchen-handling", 0, out, frames=240, size=(240, 180), interactions=6, progress=False)
    return out


def test_anchoring_keeps_at_least_as_many_held_ids(handling, tmp_path):
    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    got = {}
    # the anchors' contribution alone: issue 15's box-containment merge (sparse.merge_containment) recovers
    # one held id of this sequence for the no-anchoring variant (3/4 against the full variant's 2/4; with the
    # rule off: full 2/4, no-anchoring 2/3); on the Table 2 suite the full variant keeps more (benchmarks/RESULTS.md)
    common = {"pipeline.mode": "heuristic", "sparse.merge_containment": 2.0}
    for name, over in (("full", {}), ("no-anchoring", {"sparse.anchoring": False})):
        cfg = load_config(REPO / "configs" / "sparse.toml", {**common, **over})
        run_sequence(handling, cfg, tmp_path / name, progress=False)
        got[name] = held_id_survival(handling, tmp_path / name)
    full, base = got["full"], got["no-anchoring"]
    assert full.interactions >= 5 and full.interactions == base.interactions
    assert full.evaluated >= 2 and base.evaluated >= 2
    assert full.survived >= 1
    assert full.survived >= base.survived
