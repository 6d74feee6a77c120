"""Tracking quality probe: methods side by side and why objects are missed or duplicated.

    python benchmarks/quality_probe.py /tmp/q/apt0 /tmp/q/tabletop0 [--methods heuristic,nomerge,osnom,online]
        [--cache /tmp/q/cache] [--out /tmp/q/probe] [--set association.max_cost=1.6 ...] [--breakdown online]

The front end runs once per sequence (and front-end config); its detections,
mask-filter decisions and motion flags are cached (a data-only blob, never a pickle) and replayed into
the real ``egograph.pipeline.run_sequence`` for every method, so a tracker
or back-end change costs only the tracker + back end. Each run is scored with
``egograph.eval.report.evaluate_run`` (the numbers ``egograph eval`` prints).

Methods: ``heuristic`` (tracker alone, merging on), ``nomerge`` (heuristic,
``tracker.merge = false``), ``osnom`` (the OSNOM-style baseline, heuristic
mode), ``online`` / ``offline`` (the GTSAM back end).

The breakdown (for the ``--breakdown`` method) explains, at the last frame:

* every missed GT object (seen, but no track stands for it): ``tiny`` (its
  clean mask never reaches ``mask_filter.min_area_px``), ``filtered:<reason>``
  (masks exist but the front end rejected all of them: area, depth, border),
  ``not lifted`` (kept by the filter but the lifting produced no detection),
  ``merged away`` (a track that stood for it was merged into a track of
  another object), ``absorbed`` (its detections went into tracks that stand
  for other objects: over-association);
* every duplicate (tracks beyond the first that stand for one GT object):
  ``split`` (the two tracks were seen in one frame), ``carried`` (the object
  moved and the extra track starts while or after it moved), ``re-id`` (the
  extra track starts after the object was out of view >= 30 frames),
  ``fragment`` (the object is large, >= 1 m, and the two clouds overlap below
  tau), else ``other``; with the Eq. 6 ratio of the pair and the centroid gap.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egograph.config import Config, dump_config, load_config
from egograph.types import Frame

METHODS = {
    "heuristic": {"pipeline.mode": "heuristic"},
    "nomerge": {"pipeline.mode": "heuristic", "tracker.merge": False},
    "osnom": {"pipeline.mode": "heuristic", "pipeline.tracker": "osnom"},
    "online": {"pipeline.mode": "online"},
    "offline": {"pipeline.mode": "offline"},
}
FRONTEND_TABLES = ("mask_filter", "lifting", "motion", "appearance")
REID_GAP_FRAMES = 30
BIG_OBJECT_M = 1.0


# --------------------------------------------------------------------------- front-end cache


@dataclass
class FrontEndCache:
    """What the front end produced for one sequence: per emitted frame the
    light frame (no images), its detections and timings; per input frame the
    mask-filter rejections ``{mask id: reason}`` and the ids it kept."""

    frames: list[tuple[Frame, list, dict]] = field(default_factory=list)
    rejected: dict[int, dict[int, str]] = field(default_factory=dict)
    kept: dict[int, list[int]] = field(default_factory=dict)


def _light(frame: Frame) -> Frame:
    return Frame(frame.index, frame.timestamp_ns, np.zeros((1, 1, 3), np.uint8), frame.T_world_camera, frame.intrinsics)


def _cache_key(seq: Path, cfg: Config) -> str:
    d = cfg.to_dict()
    text = json.dumps({k: d[k] for k in FRONTEND_TABLES} | {"mask_dir": cfg.pipeline.mask_dir}, sort_keys=True)
    return f"{seq.name}-{hashlib.sha1((str(seq.resolve()) + text).encode()).hexdigest()[:10]}"


def build_cache(seq_path: Path, cfg: Config, cache_dir: Path, pin: str = "") -> FrontEndCache:
    """The sequence's cached front-end output (built when missing). ``pin``: use
    ``cache_dir/<sequence>-<pin>.blob`` whatever the front-end config, so that
    tracker comparisons run on one front-end output while its code changes."""
    from egograph.frontend.frontend import FrontEnd
    from egograph.frontend.masks import filter_masks
    from egograph.io.sequence import open_sequence

    from egograph.output.atomic import atomic_write_bytes
    from egograph.reliability.checkpoint import data_codec

    path = cache_dir / (f"{seq_path.name}-{pin}.blob" if pin else f"{_cache_key(seq_path, cfg)}.blob")
    if path.is_file():
        return data_codec((FrontEndCache,)).decode(path.read_bytes())
    seq = open_sequence(seq_path, mask_dir=cfg.pipeline.mask_dir)
    fe = FrontEnd(cfg, seq.intrinsics, source=seq.root)
    cache = FrontEndCache()
    t0 = time.perf_counter()
    fe.reset()
    for frame in seq.frames(0, len(seq)):
        m = filter_masks(frame.mask, frame.depth, cfg.mask_filter, frame.hand_mask, frame.index)
        cache.rejected[frame.index] = dict(m.rejected)
        cache.kept[frame.index] = [int(v) for v in m.ids]
        for f, d in fe.push(frame):
            cache.frames.append((_light(f), d, dict(fe.last_timings_ms)))
    for f, d in fe.finish():
        cache.frames.append((_light(f), d, dict(fe.last_timings_ms)))
    print(f"  front end {seq_path.name}: {time.perf_counter() - t0:.0f} s (cached in {path})", file=sys.stderr)
    cache_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data_codec((FrontEndCache,)).encode(cache))
    return cache


class _ReplayFrontEnd:
    """Stands in for ``FrontEnd`` inside ``run_sequence``: yields the cached
    ``(frame, detections)`` of each input frame as the real one did."""

    cache: FrontEndCache

    def __init__(self, cfg, intrinsics, source=None, **_):
        self._by_index: dict[int, list] = {}
        for f, d, t in self.cache.frames:  # the tracker only reads detections
            self._by_index.setdefault(f.index, []).append((f, d, t))
        self.last_timings_ms: dict[str, float] = {}

    def push(self, frame):
        for f, d, t in self._by_index.pop(frame.index, []):
            self.last_timings_ms = t
            yield f, d

    def finish(self):
        for k in sorted(self._by_index):
            for f, d, t in self._by_index.pop(k):
                self.last_timings_ms = t
                yield f, d


@contextlib.contextmanager
def replaying(cache: FrontEndCache, captured: list):
    """Patch the pipeline to use the cached front end and to hand out its tracker."""
    import egograph.frontend.frontend as ff
    import egograph.pipeline as pl

    real_fe, real_make = ff.FrontEnd, pl.make_tracker
    _ReplayFrontEnd.cache = cache

    def make(cfg):
        t = real_make(cfg)
        captured.append(t)
        return t

    ff.FrontEnd, pl.make_tracker = _ReplayFrontEnd, make
    try:
        yield
    finally:
        ff.FrontEnd, pl.make_tracker = real_fe, real_make


def run_method(seq: Path, cache: FrontEndCache, cfg: Config, out: Path):
    from egograph.eval.report import evaluate_run
    from egograph.pipeline import run_sequence

    captured: list = []
    t0 = time.perf_counter()
    with replaying(cache, captured):
        run_sequence(seq, cfg, out, progress=False, overwrite=True)  # a rerun of the probe replaces its runs
    wall = time.perf_counter() - t0
    return evaluate_run(seq, out).to_dict(), captured[0], wall


# --------------------------------------------------------------------------- breakdown


def _dominant(counts: dict[int, int]) -> int | None:
    return max(sorted(counts), key=lambda k: counts[k]) if counts else None


def _to_gt(counts: dict[int, int], id_map: dict[int, int]) -> dict[int, int]:
    out: dict[int, int] = {}
    for m, n in counts.items():
        g = id_map.get(int(m), int(m))
        out[g] = out.get(g, 0) + int(n)
    return out


def breakdown(seq_path: Path, cache: FrontEndCache, tracker, cfg: Config) -> dict:
    """Reasons for every missed and duplicated GT object at the last frame (see the module doc)."""
    from egograph.eval.data import gt_arrays
    from egograph.eval.motion import gt_moving
    from egograph.io.sequence import open_sequence, read_mask_id_map
    from egograph.tracking.merging import merge_ratio

    seq = open_sequence(seq_path)
    gt = seq.ground_truth()
    ga = gt_arrays(gt, seq_path / "gt" / "boxes.jsonl")
    id_map = read_mask_id_map(seq_path) or {}
    gcol = {int(g): j for j, g in enumerate(ga.ids)}
    last = max(f.index for f, _, _ in cache.frames)
    seen = ga.visible[: last + 1].any(axis=0)
    moving = gt_moving(ga.centers)[: last + 1]
    tracks = tracker.tracks
    stand: dict[int, list[int]] = {}
    for tid, t in tracks.items():
        dom = _dominant(t.mask_id_counts)
        g = id_map.get(dom, dom) if dom is not None else None
        if g in gcol:
            stand.setdefault(g, []).append(tid)
    det_frames: dict[int, set[int]] = {}
    for f, dets, _ in cache.frames:
        for d in dets:
            det_frames.setdefault(id_map.get(d.mask_id, d.mask_id), set()).add(f.index)
    rejected: dict[int, Counter] = {}
    for fi, rej in cache.rejected.items():
        for m, why in rej.items():
            rejected.setdefault(id_map.get(m, m), Counter())[why] += 1
    kept_ids = {id_map.get(m, m) for ids in cache.kept.values() for m in ids}
    removed_dom = {}
    for rid, counts in getattr(tracker, "merged_away", {}).items():
        dom = _dominant(counts)
        removed_dom[rid] = id_map.get(dom, dom) if dom is not None else None
    gt_in_tracks = {tid: _to_gt(t.mask_id_counts, id_map) for tid, t in tracks.items()}
    names = {i: inst.name for i, inst in gt.instances.items()}
    min_area = cfg.mask_filter.min_area_px

    missed = []
    for g in ga.ids[seen]:
        g = int(g)
        if g in stand:
            continue
        j = gcol[g]
        vmax = int(ga.visible_px[: last + 1, j].max())
        if g not in det_frames:
            if vmax < min_area:
                why = "tiny"
            elif g in rejected and g not in kept_ids:
                why = "filtered:" + rejected[g].most_common(1)[0][0]
            else:
                why = "not lifted"
            missed.append({"gt": g, "name": names.get(g, "?"), "why": why, "max_px": vmax})
            continue
        holders = sorted(((c.get(g, 0), tid) for tid, c in gt_in_tracks.items() if c.get(g, 0)), reverse=True)
        merged = [rid for rid, dg in removed_dom.items() if dg == g]
        if merged:
            why = "merged away"
        else:
            why = "absorbed"
        into = None
        if holders:
            tid = holders[0][1]
            dom = _dominant(tracks[tid].mask_id_counts)
            into = {"track": tid, "gt": id_map.get(dom, dom), "name": names.get(id_map.get(dom, dom), "?"),
                    "share": round(holders[0][0] / max(sum(gt_in_tracks[tid].values()), 1), 3)}
        missed.append({"gt": g, "name": names.get(g, "?"), "why": why, "max_px": vmax,
                       "det_frames": len(det_frames[g]), "into": into})

    dups = []
    vs = cfg.tracker.merge_voxel_size_m
    for g, tids in stand.items():
        if len(tids) < 2:
            continue
        j = gcol[g]
        tids = sorted(tids, key=lambda t: -gt_in_tracks[t].get(g, 0))
        main = tracks[tids[0]]
        ext = float(np.max(ga.extents[:last + 1, j][np.isfinite(ga.extents[:last + 1, j, 0])], initial=0.0))
        vis = np.flatnonzero(ga.visible[: last + 1, j])
        mov = np.flatnonzero(moving[:, j])
        for tid in tids[1:]:
            t = tracks[tid]
            vm, vt = main.voxels(vs), t.voxels(vs)
            inter = len(np.intersect1d(vm, vt, assume_unique=True))
            ratio = float(merge_ratio(len(vm), len(vt), len(vm) + len(vt) - inter))
            prev_vis = vis[vis < t.first_seen]
            gap = int(t.first_seen - prev_vis[-1]) if len(prev_vis) else 0
            if not main.seen_frames.isdisjoint(t.seen_frames):
                why = "split"
            elif len(mov) and mov[0] <= t.first_seen + 10:
                why = "carried"
            elif gap >= REID_GAP_FRAMES:
                why = "re-id"
            elif ext >= BIG_OBJECT_M:
                why = "fragment"
            else:
                why = "other"
            dups.append({
                "gt": g, "name": names.get(g, "?"), "why": why, "tracks": [tids[0], tid], "ratio": round(ratio, 3),
                "gap_m": round(float(np.linalg.norm(main.centroid - t.centroid)), 3), "extent_m": round(ext, 2),
                "first_seen": [main.first_seen, t.first_seen], "points": [len(main.points), len(t.points)],
                "vis_gap": gap,
            })
    return {"missed": missed, "duplicates": dups}


# --------------------------------------------------------------------------- main


def _row(seq: str, method: str, m: dict, wall: float) -> str:
    p, c, mo = m["pcl"], m["counts"], m["motion"]
    f = lambda v: "   -" if v is None else f"{v:5.1f}"  # noqa: E731
    return (
        f"{seq:<14}{method:<10}{f(p['avg'])} {f(p['0.1'])} {f(p['0.3'])} {f(p['1.2'])}  {f(m['ap'])} {f(m['f1'])}"
        f"  {f(mo['precision'])} {f(mo['recall'])}  {c['num_tracks']:4d} {c['num_gt_seen']:4d} "
        f"{c['duplicates']:4d} {c['missed']:4d} {wall:6.0f}"
    )


HEADER = (f"{'sequence':<14}{'method':<10}  avg  0.1   0.3   1.2     AP    F1    motP  motR  trk   gt  dup miss  wall_s")


def _parse_set(items: list[str]) -> dict:
    import tomllib

    out = {}
    for it in items:
        k, _, v = it.partition("=")
        try:
            out[k] = tomllib.loads(f"v = {v}")["v"]
        except tomllib.TOMLDecodeError:
            out[k] = v
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("seqs", nargs="+", type=Path)
    ap.add_argument("--methods", default="heuristic,nomerge,osnom,online")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/egograph_probe/cache"))
    ap.add_argument("--out", type=Path, default=Path("/tmp/egograph_probe/runs"))
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--pin", default="", help="front-end cache tag to reuse (cache/<sequence>-<pin>.blob)")
    ap.add_argument("--set", action="append", default=[], help="section.key=value (TOML value), all methods")
    ap.add_argument("--breakdown", default="", help="method whose failures to explain ('' = the first)")
    ap.add_argument("--json", type=Path, default=None, help="write the table and breakdowns here")
    ap.add_argument("--verbose", action="store_true", help="list every missed / duplicated object")
    a = ap.parse_args(argv)
    base = _parse_set(a.set)
    methods = [m for m in a.methods.split(",") if m]
    which = a.breakdown or methods[0]
    print(HEADER)
    report = {}
    for seq in a.seqs:
        cache = build_cache(seq, load_config(a.config, base), a.cache, a.pin)
        for method in methods:
            cfg = load_config(a.config, base | METHODS[method])
            m, tracker, wall = run_method(seq, cache, cfg, a.out / seq.name / method)
            print(_row(seq.name, method, m, wall), flush=True)
            entry = {"metrics": {k: m[k] for k in ("pcl", "ap", "f1", "motion", "counts")}, "wall_s": wall}
            if method == which and cfg.pipeline.tracker == "egotrack3d":
                b = breakdown(seq, cache, tracker, cfg)
                entry["breakdown"] = b
                mc = Counter(x["why"] for x in b["missed"])
                dc = Counter(x["why"] for x in b["duplicates"])
                print(f"    missed: {dict(mc.most_common())}   duplicates: {dict(dc.most_common())}")
                if a.verbose:
                    for x in b["missed"]:
                        print("      miss", json.dumps(x))
                    for x in b["duplicates"]:
                        print("      dup ", json.dumps(x))
            report[f"{seq.name}/{method}"] = entry
    if a.json:
        a.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
