"""Do held objects keep their id through their interactions? (the failure mode
that 2D dynamic anchoring and interaction-guided dynamics target, Sec. 4.3).

For every ground-truth interaction (object ``g`` held from ``start`` to
``end``), the run's track standing for ``g`` (its dominant mask id maps to
``g``, the evaluation's rule) is looked up at the last processed frame
in ``[start - window, start]`` where such a track is visible, and at the
first one in ``[end + 1, end + window]``. The interaction is *evaluated*
when both exist and the object *survives* when both are the same track id.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egograph.errors import InputError
from egograph.eval.data import gt_arrays, gt_columns, load_mask_id_map, load_run_tracks
from egograph.io.sequence import open_sequence


@dataclass
class SurvivalCounts:
    interactions: int  # ground-truth interactions
    evaluated: int  # with a track of the object both before and after
    survived: int  # ... and the same id on both sides
    details: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"interactions": self.interactions, "evaluated": self.evaluated, "survived": self.survived,
                "details": self.details}


def _track_of(row_start: np.ndarray, ids: np.ndarray, vis_g: np.ndarray, positions) -> int | None:
    for p in positions:
        s = slice(int(row_start[p]), int(row_start[p + 1]))
        hit = np.flatnonzero(vis_g[s])
        if len(hit):
            return int(ids[s][hit[0]])
    return None


def survival_counts(interactions, frames: np.ndarray, row_start: np.ndarray, ids: np.ndarray, gid: np.ndarray,
                    visible: np.ndarray, window: int = 30) -> SurvivalCounts:
    """The counting of :func:`held_id_survival` on arrays: ``frames`` (F,) the processed
    frame indices; per frame ``f`` the rows ``row_start[f]:row_start[f + 1]`` of ``ids``
    (track ids), ``gid`` (the GT id each track stands for, -1 for none) and ``visible``
    (updated at that frame). ``interactions`` have ``instance_id``, ``start_frame``,
    ``end_frame``."""
    frames = np.asarray(frames)
    out = SurvivalCounts(len(interactions), 0, 0)
    for it in interactions:
        vis_g = (np.asarray(gid) == it.instance_id) & np.asarray(visible, dtype=bool)
        before = np.flatnonzero((frames >= it.start_frame - window) & (frames <= it.start_frame))[::-1]
        after = np.flatnonzero((frames > it.end_frame) & (frames <= it.end_frame + window))
        a = _track_of(row_start, ids, vis_g, before)
        b = _track_of(row_start, ids, vis_g, after)
        d = {"instance_id": int(it.instance_id), "start": int(it.start_frame), "end": int(it.end_frame), "before": a, "after": b}
        if a is not None and b is not None:
            out.evaluated += 1
            d["survived"] = a == b
            out.survived += int(a == b)
        out.details.append(d)
    return out


def held_id_survival(seq: str | Path, run: str | Path, window: int = 30) -> SurvivalCounts:
    """Held-object id survival of the run folder ``run`` on the sequence ``seq`` (module docstring)."""
    seq, run = Path(seq), Path(run)
    sequence = open_sequence(seq)
    gt = sequence.ground_truth()
    if gt is None:
        raise InputError("the sequence has no ground truth (gt/)", seq / "gt")
    ga = gt_arrays(gt, seq / "gt" / "boxes.jsonl")
    rt = load_run_tracks(run / "tracks.jsonl")
    col = gt_columns(rt.mask_ids, ga.ids, load_mask_id_map(seq))
    gid = np.where(col >= 0, ga.ids[np.clip(col, 0, None)], -1)
    return survival_counts(gt.interactions, rt.frames, rt.row_start, rt.ids, gid, rt.visible, window)
