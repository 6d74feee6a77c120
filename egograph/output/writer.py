"""The run folder (``docs/outputs.md``, schema version 1): the streaming writer.

- ``tracks.jsonl`` is append-only, one line per frame, flushed after every
  frame; a run killed mid-write leaves at most one truncated last line, which
  :func:`read_tracks` skips with a warning.
- Every other file (``scene.json``, ``summary.json``, ``config.toml``,
  ``objects/*.ply``) is written atomically and checked
  (:mod:`egograph.output.atomic`), so a reader sees the old file or the new
  one, never half of one, and a failed write is an error naming the file.
- ``INCOMPLETE`` is written first and removed last (:meth:`RunWriter.finish`);
  ``eval``, ``export`` and ``viz`` refuse a folder with it
  (:func:`check_run_complete`).
- Floats are rounded to a fixed number of decimals per quantity
  (:mod:`egograph.output.schema`), so equal inputs give byte-identical files.

The parts live in their own modules, re-exported here so that
``from egograph.output.writer import X`` keeps working:
:mod:`~egograph.output.schema` (file names, the JSON of lines and objects),
:mod:`~egograph.output.ply` (``objects/<id>.ply``, track colours),
:mod:`~egograph.output.run_log` (``log.txt``) and
:mod:`~egograph.output.readers` (the readers).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from egograph.config import Config, dump_config
from egograph.observations import FrameResult, TrackSummary
from egograph.output.atomic import (  # noqa: F401  (re-exported: the writers' one checked helper)
    OutputError,
    atomic_open,
    atomic_path,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    dumps,
    ensure_folder,
    fsync_dir,
    make_temp,
    native_stderr_silenced,
    verify_ply,
)
from egograph.output.folders import INCOMPLETE
from egograph.output.ply import id_color, ply_bytes, write_points_ply  # noqa: F401  (re-exported)
from egograph.output.readers import (  # noqa: F401  (re-exported)
    check_run_complete,
    read_metrics,
    read_object_points,
    read_scene,
    read_summary,
    read_tracks,
    scene_boxes,
)
from egograph.output.run_log import RunLog
from egograph.output.schema import (  # noqa: F401  (re-exported)
    CONFIG,
    DECIMALS,
    LOG,
    METRICS,
    OBJECTS,
    SCENE,
    SCHEMA_VERSION,
    SUMMARY,
    TRACKS,
    _r,
    dominant_mask_id,
    frame_result_to_json,
    normalise_line,
    scene_text,
    summary_to_json,
    tracks_to_json,
)

log = logging.getLogger("egograph.output")

#: threads writing ``objects/*.ply`` at the end of a run (their fsyncs overlap)
PLY_WRITERS = 4


class RunWriter:
    """Writes one run folder (``docs/outputs.md``) into ``out``, which the
    caller chose by the folder rule (:func:`egograph.output.folders.run_folder`).

    The marker file ``INCOMPLETE`` is written first and removed by
    :meth:`finish`, after every other file is written, flushed and checked;
    every write error is an :class:`~egograph.output.atomic.OutputError`
    naming the file. ``resume=True`` keeps an existing ``tracks.jsonl`` (its
    truncated last line, if any, is cut off) and appends to ``log.txt``; call
    :meth:`truncate_tracks` with the first frame to be re-processed.
    """

    def __init__(
        self,
        out: str | Path,
        config: Config,
        sequence_name: str,
        mode: str,
        tracker: str,
        resume: bool = False,
    ):
        self.out = Path(out)
        self.config = config
        self.sequence_name = str(sequence_name)
        self.mode = str(mode)
        self.tracker = str(tracker)
        if self.out.exists() and not self.out.is_dir():
            raise OutputError(self.out, "run output path exists and is not a folder")
        ensure_folder(self.out)
        self.marker = self.out / INCOMPLETE
        atomic_write_text(self.marker, "This run has not finished (it is running, or was interrupted).\n"
                          "Continue it with `egograph run ... --resume`, or redo it with `--overwrite`.\n")
        atomic_write_text(self.out / CONFIG, dump_config(config))
        self._log = RunLog(self.out / LOG, append=resume)
        self.tracks_path = self.out / TRACKS
        self._tracks = None
        try:
            if resume and self.tracks_path.is_file():
                _cut_partial_last_line(self.tracks_path)
                self._tracks = open(self.tracks_path, "a", encoding="utf-8")
            else:
                self._tracks = open(self.tracks_path, "w", encoding="utf-8")
        except OSError as e:
            self._log.close()
            raise OutputError(self.tracks_path, e) from None
        self.frames_written = 0
        self._closed = False
        log.info("run %s: sequence %s, mode %s, tracker %s", self.out, self.sequence_name, self.mode, self.tracker)

    # ---- per frame

    def write_frame(self, result: FrameResult) -> None:
        """Append one line to ``tracks.jsonl`` and flush it."""
        try:
            self._tracks.write(dumps(frame_result_to_json(result)) + "\n")
            self._tracks.flush()
        except OSError as e:
            raise OutputError(self.tracks_path, e) from None
        self.frames_written += 1

    def truncate_tracks(self, next_frame: int) -> None:
        """Keep only the lines of frames ``< next_frame`` (resuming from a
        checkpoint taken before ``next_frame``)."""
        kept = [line for line in read_tracks(self.out) if int(line["frame"]) < next_frame]
        self.rewrite_tracks(kept)

    def _reopen_tracks(self) -> None:
        try:
            self._tracks = open(self.tracks_path, "a", encoding="utf-8")
        except OSError as e:
            raise OutputError(self.tracks_path, e) from None

    def rewrite_tracks(self, lines: Iterable[FrameResult | dict]) -> None:
        """Replace ``tracks.jsonl`` atomically by ``lines`` (the offline mode's
        re-derived per-frame outputs). ``lines`` may be a generator reading the
        current file: the new file is written to a temp file first."""
        try:
            self._tracks.flush()
        except OSError as e:
            raise OutputError(self.tracks_path, e) from None
        finally:
            self._tracks.close()
        n = 0
        try:
            with atomic_open(self.tracks_path, "w") as f:
                for line in lines:
                    d = frame_result_to_json(line) if isinstance(line, FrameResult) else normalise_line(line)
                    f.write(dumps(d) + "\n")
                    n += 1
        finally:
            self._reopen_tracks()
        self.frames_written = n

    # ---- end of run

    def write_scene(
        self,
        summaries: list[TrackSummary],
        num_frames: int,
        camera_path: np.ndarray,
        gt_map: dict[int, int] | None = None,
        *,
        gt_masks: bool | None = None,
    ) -> Path:
        """``scene.json`` (atomic) and ``objects/<id>.ply``.

        ``gt_map``: the sequence's ``gt/mask_id_map.json`` (``None``: mask id =
        GT id). ``gt_masks``: whether the input mask ids identify GT objects
        (default: a map is given, or ``config.pipeline.mask_dir == "masks"``,
        the clean masks); when not, ``gt_id`` is null.
        """
        if gt_masks is None:
            gt_masks = gt_map is not None or self.config.pipeline.mask_dir == "masks"
        summaries = sorted(summaries, key=lambda s: s.track_id)
        cam = np.asarray(camera_path, dtype=np.float64).reshape(-1, 3)
        scene = {
            "schema_version": SCHEMA_VERSION,
            "sequence": self.sequence_name,
            "mode": self.mode,
            "tracker": self.tracker,
            "num_frames": int(num_frames),
            "objects": [summary_to_json(s, gt_map, gt_masks) for s in summaries],
            "camera_path": _r(cam, DECIMALS["position"]),
        }
        if self.config.pipeline.write_points:
            self._write_plys(summaries)
        path = atomic_write_text(self.out / SCENE, scene_text(scene))
        log.info("scene: %d objects, %d frames", len(summaries), num_frames)
        return path

    def _write_plys(self, summaries: list[TrackSummary]) -> None:
        """``objects/<id>.ply`` of every object with points. The files are
        written by a few threads: each one's fsyncs (file and folder) wait on
        the disk without the GIL, so they overlap instead of adding up; the
        first failed write is raised once all are done."""
        from concurrent.futures import ThreadPoolExecutor

        folder = ensure_folder(self.out / OBJECTS)
        jobs = []
        for s in summaries:
            pts = np.asarray(s.points, dtype=np.float64).reshape(-1, 3)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts) == 0:
                continue
            jobs.append((folder / f"{int(s.track_id)}.ply", pts, id_color(s.track_id)))
        with ThreadPoolExecutor(max_workers=PLY_WRITERS) as pool:
            done = [pool.submit(write_points_ply, *job) for job in jobs]
        for f in done:
            f.result()  # raises the first failed write (an OutputError naming its file)
        keep = {job[0].name for job in jobs}
        for p in folder.glob("*.ply"):  # objects of an earlier, resumed attempt
            if p.name not in keep:
                p.unlink()

    def write_summary(self, summary: dict) -> Path:
        return atomic_write_json(self.out / SUMMARY, summary)

    def finish(self) -> None:
        """The last step of a run: flush and fsync ``tracks.jsonl`` and
        ``log.txt`` (an :class:`OutputError` naming the file if any write
        failed), then remove ``INCOMPLETE``. Closes the writer."""
        try:
            self._tracks.flush()
            os.fsync(self._tracks.fileno())
        except OSError as e:
            raise OutputError(self.tracks_path, e) from None
        log.info("run %s: complete", self.out)
        self._log.check()
        self.close()
        try:
            self.marker.unlink()
            fsync_dir(self.out)
        except OSError as e:
            raise OutputError(self.marker, e) from None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._tracks is not None:
                self._tracks.close()
        except OSError:
            pass  # a failed write already raised where it happened
        finally:
            self._log.close()

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _cut_partial_last_line(path: Path) -> None:
    """Drop an unterminated last line (a write interrupted by a kill)."""
    with open(path, "rb+") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size == 0:
            return
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return
        # scan back for the last newline
        pos = size - 1
        block = 65536
        while pos > 0:
            start = max(0, pos - block)
            f.seek(start)
            chunk = f.read(pos - start)
            i = chunk.rfind(b"\n")
            if i >= 0:
                f.truncate(start + i + 1)
                return
            pos = start
        f.truncate(0)


__all__ = [
    "SCHEMA_VERSION",
    "DECIMALS",
    "RunWriter",
    "read_tracks",
    "read_scene",
    "check_run_complete",
    "write_points_ply",
    "OutputError",
    "read_summary",
    "read_metrics",
    "read_object_points",
    "scene_boxes",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "dominant_mask_id",
    "frame_result_to_json",
    "summary_to_json",
    "id_color",
]
