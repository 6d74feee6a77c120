"""The front end in a worker process, ahead of the tracker (issue 16).

Most of a frame's cost in ``egograph run`` is the front end: decoding the
PNGs, the mask filter, lifting (Eq. 3), the MobileNetV2 embeddings and the LK
step of the motion detector's point chains. None of it reads the tracker's
state, so on a machine with two cores a worker process does it for the next
frames while the main process tracks the current one (association, update,
merging, the GTSAM back end). :class:`FrontEndProcess` starts the worker
(``spawn``: a fresh interpreter, no state forked from the caller) first
thing, so that its imports overlap the caller's opening of the sequence;
once handed the sequence (:meth:`FrontEndProcess.start`) it reads the
frames (:func:`egograph.io.prefetch.prefetched`) and runs
:meth:`FrontEnd.prepare <egograph.frontend.frontend.FrontEnd.prepare>` on
each; a bounded queue (:data:`DEPTH` frames) keeps memory bounded. The main
process does the part that depends on the tracker: the motion scores of
Eq. 1-2, whose mask links read the tracker's labels of earlier frames
(:meth:`~egograph.frontend.motion.MotionDetector.relabel`), in
:meth:`FrontEnd.push_prepared <egograph.frontend.frontend.FrontEnd.push_prepared>`.

Results are identical to the sequential path, which runs the same two calls
in one process (tests/test_speed_frontend_process.py compares the run
folders byte for byte). Errors keep their type and message: a frame that
cannot be read raises, in the caller, the error reading it raised in the
worker (:meth:`FrontEndProcess.frame`), a frame the front end rejects the
:class:`~egograph.errors.InputError` naming its file and frame
(:meth:`FrontEndProcess.push`); the worker's log records are re-emitted in
the caller. What crosses the queue is pickled by this module in our own two
processes (numpy arrays and egograph's dataclasses); nothing read from disk
is unpickled. The frames reach the caller without their images (only the
front end reads them).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import pickle
import queue
import signal
import sys
import types
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any, Iterable, Iterator

import numpy as np

from egograph import errors
from egograph.types import Frame

#: frames the worker may prepare ahead of the tracker (the bounded queue)
DEPTH = 4
#: seconds :meth:`FrontEndProcess.close` waits for the worker to stop before it terminates it
STOP_WAIT_S = 10.0

_NO_IMAGE = np.zeros((0, 0, 3), np.uint8)


def worker_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def use_process(setting: str) -> bool:
    """Whether ``pipeline.frontend_process = setting`` runs the front end in a
    worker process: ``"on"`` always, ``"off"`` never, ``"auto"`` when this
    process has at least two cores and is not itself a worker of a process
    pool (``egograph bench`` already gives each core a sequence)."""
    if setting == "on":
        return True
    if setting == "auto":
        return worker_cores() >= 2 and multiprocessing.parent_process() is None
    return False


# --------------------------------------------------------------------------- errors across the queue


def _portable(e: BaseException | None) -> tuple | None:
    """An exception as data that unpickles into the same type and message."""
    if e is None:
        return None
    if isinstance(e, errors.InputError) and type(e) is getattr(errors, type(e).__name__, None):
        return ("input", type(e).__name__, e.reason, None if e.path is None else str(e.path), e.frame)
    try:
        back = pickle.loads(pickle.dumps(e))
        if type(back) is type(e) and str(back) == str(e):
            return ("pickled", e)
    except Exception:  # noqa: BLE001 -- an exception that does not survive pickling: its type name and message
        pass
    return ("text", type(e).__name__, str(e))


class WorkerError(RuntimeError):
    """An error of the worker process whose type could not cross to the caller."""


def _rebuilt(p: tuple) -> BaseException:
    kind = p[0]
    if kind == "input":
        _, name, reason, path, frame = p
        return getattr(errors, name)(reason, path, frame)
    if kind == "pickled":
        return p[1]
    return WorkerError(f"{p[1]}: {p[2]}")


# --------------------------------------------------------------------------- the worker


class _Records(logging.Handler):
    """Collects the worker's log records, to be re-emitted by the caller."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        record.msg, record.args = record.getMessage(), None  # formatted here: arguments need not pickle
        record.exc_info = record.exc_text = record.stack_info = None
        self.records.append(record)

    def take(self) -> list[logging.LogRecord]:
        out, self.records = self.records, []
        return out


def _without_images(frame: Frame) -> Frame:
    return replace(frame, rgb=_NO_IMAGE, depth=None, mask=None, hand_mask=None)


def _light(prep: Any, frame: Frame, chains_only: bool) -> Any:
    """``prep`` without what the caller never reads: the frame's images
    (``frame`` is the frame without them), and the motion record's images
    when the scores come from the chains alone (``chains_only``)."""
    if prep is None:
        return None
    rec = prep.motion_rec
    if rec is not None:
        rec = replace(rec, frame=frame)
        if chains_only:
            rec = replace(rec, gray=_NO_IMAGE[..., 0], depth=_NO_IMAGE[..., 0], owner_img=_NO_IMAGE[..., 0])
    return replace(prep, frame=frame, motion_rec=rec)


def _work(cfg: Any, job: Any, out: Any, stop: Any, outside: bool, level: int) -> None:
    """The worker process: import the front end and build its embedder while
    the caller opens the sequence, then read, prepare and send every frame
    of the job ``(sequence, indices)`` it is handed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the caller, which stops this process
    from egograph.io.paths import allow_outside

    allow_outside(outside)
    try:
        from egograph.frontend.appearance import make_embedder
        from egograph.frontend.frontend import FrontEnd
        from egograph.io.prefetch import prefetched

        embedder, failed = make_embedder(cfg.appearance), None
    except BaseException as e:  # noqa: BLE001 -- raised by the caller at the first frame
        embedder, failed = None, e
    handed = job.get()
    if handed is None:  # the caller stopped before handing a job
        return
    seq, indices = handed
    records = _Records()
    top = logging.getLogger("egograph")
    top.handlers[:] = [records]
    top.setLevel(level)
    top.propagate = False

    def send(item: tuple) -> bool:
        try:
            blob = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as e:  # noqa: BLE001 -- reported at the frame instead of lost
            blob = pickle.dumps((item[0], None, None, None, _portable(e), records.take()))
        while not stop.is_set():
            try:
                out.put(blob, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    try:
        if failed is not None:
            raise failed
        frontend = FrontEnd(cfg, seq.intrinsics, embedder=embedder, source=seq.root)
    except BaseException as e:  # noqa: BLE001 -- raised by the caller at the first frame
        send((_FATAL, None, None, None, _portable(e), records.take()))
        return
    last = None  # the motion record of the last frame prepared
    chains_only = frontend.motion is not None and frontend.motion.scores_from_chains
    reader = prefetched(seq, indices)
    try:
        for i in indices:
            if stop.is_set():
                return
            frame = prep = read_error = error = None
            try:
                frame = reader.frame(i)
            except BaseException as e:  # noqa: BLE001 -- raised by the caller where it reads frame i
                read_error = e
            if frame is not None:
                try:
                    prep = frontend.prepare(frame, last)
                except BaseException as e:  # noqa: BLE001 -- raised by the caller where it pushes frame i
                    error = e
                else:
                    if prep.motion_rec is not None:
                        last = prep.motion_rec
            light = None if frame is None else _without_images(frame)
            prep = _light(prep, light, chains_only)
            if not send((i, light, _portable(read_error), prep, _portable(error), records.take())):
                return
    finally:
        reader.close()


_FATAL = -1


# --------------------------------------------------------------------------- the caller's side


@contextmanager
def _caller_script_hidden() -> Iterator[None]:
    """While the worker starts, a bare ``__main__``: a spawned process runs
    the caller's ``__main__`` again unless told otherwise, and a script that
    calls :func:`~egograph.pipeline.run_sequence` without an
    ``if __name__ == "__main__"`` guard would run itself in the worker. The
    worker needs nothing from it (its code and arguments are egograph's)."""
    saved = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")  # no __spec__, no __file__: nothing to re-run
    try:
        yield
    finally:
        if saved is not None:
            sys.modules["__main__"] = saved


@dataclass
class _Item:
    index: int
    frame: Frame | None
    read_error: tuple | None
    prepared: Any
    error: tuple | None


class FrontEndProcess:
    """The frames ``indices`` of a sequence (in that order), read and
    prepared by a worker process running the front end of ``cfg``.

    The worker starts at once (it imports the front end and builds the
    embedder meanwhile); :meth:`start` hands it the sequence and the frames.
    Then ``frame(i)`` is ``seq.frame(i)`` (the frame without its images, or
    the error reading it raised) and ``push(frontend, frame)`` is
    ``frontend.push(frame)`` for that frame, with the worker's work done.
    Any other attribute is the sequence's own. Call :meth:`close` (or use as
    a context manager): the worker stops when the caller stops early."""

    def __init__(self, cfg: Any, depth: int = DEPTH):
        from egograph.io.paths import outside_allowed

        if depth < 1:
            raise ValueError(f"front-end queue depth must be >= 1, got {depth}")
        self._seq: Any = None
        self._item: _Item | None = None
        self._closed = False
        ctx = multiprocessing.get_context("spawn")
        self._queue = ctx.Queue(maxsize=depth)
        self._job = ctx.SimpleQueue()
        self._stop = ctx.Event()
        level = logging.getLogger("egograph").getEffectiveLevel()
        self._proc = ctx.Process(
            target=_work, name="egograph-frontend", daemon=True,
            args=(cfg, self._job, self._queue, self._stop, outside_allowed(), level),
        )
        with _caller_script_hidden():
            self._proc.start()

    def start(self, seq: Any, indices: Iterable[int]) -> "FrontEndProcess":
        """Hand the worker the sequence ``seq`` and the frames to prepare."""
        if self._seq is not None:
            raise RuntimeError("the front-end worker has its sequence already")
        self._job.put((seq, list(indices)))
        self._seq = seq
        return self

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._seq, name)

    def _next(self) -> _Item:
        while True:
            try:
                blob = self._queue.get(timeout=0.2)
                break
            except queue.Empty:
                if not self._proc.is_alive():
                    try:
                        blob = self._queue.get(timeout=0.5)  # the last item may still be in the pipe
                        break
                    except queue.Empty:
                        raise WorkerError(f"the front-end worker process stopped (exit code {self._proc.exitcode})") from None
        i, frame, read_error, prepared, error, records = pickle.loads(blob)  # from our own worker process
        for r in records:
            logging.getLogger(r.name).handle(r)
        if i == _FATAL:  # not a frame's problem: never to be skipped as one (read_frame skips InputErrors)
            e = _rebuilt(error)
            raise WorkerError(f"the front-end worker process could not start: {type(e).__name__}: {e}") from e
        return _Item(i, frame, read_error, prepared, error)

    def frame(self, index: int) -> Frame:
        """Frame ``index`` (asked in the order of ``indices``) as read by the worker."""
        item = self._next()
        if item.index != index:
            self.close()
            raise RuntimeError(f"prepared frames are read in order: frame {index} asked, {item.index} is next")
        self._item = item
        if item.read_error is not None:
            raise _rebuilt(item.read_error)
        return item.frame  # type: ignore[return-value]

    def push(self, frontend: Any, frame: Frame) -> Iterator[tuple[Frame, list]]:
        """``frontend.push(frame)`` for the frame :meth:`frame` just returned:
        its rejection (the :class:`~egograph.errors.InputError` naming file
        and frame), or :meth:`~egograph.frontend.frontend.FrontEnd.push_prepared`
        of the worker's result."""
        item = self._item
        if item is None or item.index != frame.index:
            raise RuntimeError(f"frame {frame.index} pushed before it was read")
        self._item = None
        if item.error is not None:
            raise _rebuilt(item.error)
        return frontend.push_prepared(item.prepared)

    def close(self) -> None:
        """Stop the worker (it ends within a frame) and wait for it (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._seq is None:  # no job handed yet: nothing of the worker's to finish
            self._proc.terminate()
        self._proc.join(0)
        waited = 0.0
        while self._proc.is_alive() and waited < STOP_WAIT_S:
            try:  # unblock a worker waiting to put into a full queue
                while True:
                    self._queue.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                pass
            self._proc.join(0.05)
            waited += 0.05
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join()
        self._queue.close()
        self._queue.join_thread()

    def __enter__(self) -> "FrontEndProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["DEPTH", "FrontEndProcess", "WorkerError", "use_process", "worker_cores"]
