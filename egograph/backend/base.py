"""What every estimator shares: the result types, estimate read-out, and the
fault-tolerant solver update."""

from __future__ import annotations

import logging
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Protocol

import gtsam
import numpy as np

from egograph.observations import FrameResult, ObjectEstimate
from factors.keys import KeyScheme
from factors.records import FactorRecord, to_factor

log = logging.getLogger("egograph.backend")

OBJECT_KEYS = KeyScheme(object_symbol="l", motion_symbol="o", camera_symbol="x")


@dataclass
class FinalEstimate:
    """The end of a run: every object with its marginal covariance, the
    (refined) camera trajectory, and for ``offline`` the per-frame estimates
    re-derived from the smoothed graph."""

    objects: dict[int, ObjectEstimate]
    cameras: np.ndarray  # (N, 4, 4) T_world_camera
    per_frame: list[dict[int, ObjectEstimate]] | None = None
    stats: dict = field(default_factory=dict)


class Estimator(Protocol):
    def update(self, result: FrameResult) -> dict[int, ObjectEstimate]: ...

    def camera_pose(self, frame_index: int) -> np.ndarray: ...

    def finalize(self) -> FinalEstimate: ...

    def stats(self) -> dict: ...


@dataclass
class Faults:
    """Solver faults and dropped measurements of a run."""

    solver: list[tuple[int, str]] = field(default_factory=list)  # (frame, message)
    dropped_factors: list[tuple[int, int | None, str]] = field(default_factory=list)  # (frame, track, kind)


_KEY_RE = re.compile(r"near variable\s+(\d+)")


def culprit_key(message: str) -> int | None:
    """The key GTSAM's IndeterminantLinearSystemException names, if any."""
    m = _KEY_RE.search(message)
    return int(m.group(1)) if m else None


def guarded_update(
    frame: int,
    records: list[FactorRecord],
    new_keys: list[int],
    initial: Callable[[int], np.ndarray],
    apply: Callable[[gtsam.NonlinearFactorGraph, gtsam.Values, list[FactorRecord]], None],
    rebuild: Callable[[], None],
    kernel,
    faults: Faults,
    key_track: Callable[[int], int | None],
) -> tuple[list[FactorRecord], set[int | None]]:
    """Add ``records`` through ``apply(graph, values, records)``; on a GTSAM fault
    (``RuntimeError``: indeterminant system, non-finite values, ...) drop the
    factors of the responsible track (the one GTSAM names, else each track in
    turn), log it with the frame and track, ``rebuild()`` the solver from the
    accepted factors and retry. Returns the accepted records and the tracks
    whose factors were dropped (``None``: camera factors)."""
    dropped: set[int | None] = set()
    pending = list(records)
    for attempt in range(len({r.track for r in records}) + 2):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        used = set()
        for rec in pending:
            graph.add(to_factor(rec, kernel))
            used.update(rec.keys)
        for k in new_keys:
            if k in used:
                values.insert(k, gtsam.Pose3(initial(k)))
        try:
            apply(graph, values, pending)
            return pending, dropped
        except RuntimeError as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            key = culprit_key(str(e))
            bad = key_track(key) if key is not None else None
            if bad is None or bad not in {r.track for r in pending}:
                # GTSAM did not say: drop the tracks one at a time, newest first
                tracks = [r.track for r in pending]
                bad = tracks[-1] if tracks else None
            log.error("frame %d, track %s: GTSAM fault, its factors are dropped: %s", frame, bad, msg)
            faults.solver.append((frame, msg))
            for r in pending:
                if r.track == bad:
                    faults.dropped_factors.append((frame, r.track, r.kind))
            pending = [r for r in pending if r.track != bad]
            dropped.add(bad)
            rebuild()
            if not pending:
                return pending, dropped
    return [], dropped


def pose_ok(T: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(T)))


def graph_summary(records: list[FactorRecord], keys: KeyScheme = OBJECT_KEYS) -> dict:
    """Counts of factors per kind and of keys per symbol."""
    kinds = Counter(r.kind for r in records)
    allkeys = {k for r in records for k in r.keys}
    sym = Counter(chr(gtsam.Symbol(k).chr()) for k in allkeys)
    return {"factors": dict(kinds), "keys": dict(sym), "num_factors": len(records), "num_keys": len(allkeys)}


def layer_stats(layer, faults: Faults, invalid_camera_poses) -> dict:
    """The figures every estimator with an object layer reports beside its
    graph summary: observations, faults and the map's size."""
    return dict(
        observations=layer.n_observations,
        dropped_observations=len(layer.dropped),
        solver_faults=len(faults.solver),
        dropped_factors=len(faults.dropped_factors),
        invalid_camera_poses=len(invalid_camera_poses),
        objects=len(layer.alive_tracks()),
        merges=len(layer.merges),
    )


def publish_estimates(layer, poses: dict[int, np.ndarray], covs: dict[int, np.ndarray | None],
                      camera_pose: Callable[[int], np.ndarray], store: dict[int, ObjectEstimate],
                      correction: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[int, ObjectEstimate]:
    """The graph's key poses -> the boxes the tracker adopts: hand ``poses``
    to the object layer, resolve the tracker boxes it carries, and build one
    :class:`ObjectEstimate` per track of ``covs`` (kept in ``store`` too)."""
    layer.set_poses(poses)
    layer.resolve_shapes(camera_pose)
    out: dict[int, ObjectEstimate] = {}
    for j, cov in covs.items():
        tr = layer.tracks[j]
        T, ext, cov = layer.shaped(tr.key, poses[tr.key], tr.extent, cov, correction)
        out[j] = store[j] = ObjectEstimate(j, T, ext, cov, tr.moving)
    return out
