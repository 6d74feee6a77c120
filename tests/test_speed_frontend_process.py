"""The front end in a worker process (egograph/frontend/parallel.py, issue 16):
run folders byte for byte those of the one-process path, errors with their
file, frame and message unchanged, the worker stopped when the run stops."""

from __future__ import annotations

import json
import logging
import multiprocessing
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from run_helpers import run_outputs

from egograph.errors import FrameRejected, InputError
from egograph.frontend import parallel
from egograph.frontend.parallel import WorkerError, _portable, _rebuilt, use_process

REPO = Path(__file__).resolve().parents[1]


def _outputs(run: Path) -> dict[str, bytes]:
    """Every output of a run, byte for byte, but the wall-clock figures (and config.toml, which names the setting)."""
    return run_outputs(run, ("log.txt", "config.toml"))


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("fe") / "seq"
    generate("tiny", 1, root, frames=18, size=(64, 64), progress=False)
    (sorted((root / "rgb").iterdir())[5]).write_bytes(b"not a png")  # unreadable: skipped by the reader
    mask9 = sorted((root / "masks").iterdir())[9]
    ids = cv2.imread(str(mask9), cv2.IMREAD_UNCHANGED).astype(np.int32)
    ids[ids == ids.max()] = -3  # negative mask ids: read, then rejected by the front end
    mask9.unlink()
    np.save(mask9.with_suffix(".npy"), ids)
    return root


def _run(seq, tmp_path, name, setting, caplog, **overrides):
    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    cfg = load_config(REPO / "configs" / "dense.toml", {"appearance.embedder": "histhog",
                                                        "pipeline.frontend_process": setting, **overrides})
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="egograph"):
        s = run_sequence(seq, cfg, tmp_path / name, progress=False)
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    return s, _outputs(tmp_path / name), warnings


@pytest.mark.parametrize("mode, motion", [("online", "causal"), ("heuristic", "lookahead"), ("offline", "causal")])
def test_outputs_are_byte_identical_with_and_without_the_worker(seq, tmp_path, caplog, monkeypatch, mode, motion):
    started = []
    real = parallel.FrontEndProcess.__init__
    monkeypatch.setattr(parallel.FrontEndProcess, "__init__",
                        lambda self, *a, **k: started.append(1) or real(self, *a, **k))
    runs = {}
    for setting in ("off", "on"):
        s, out, warnings = _run(seq, tmp_path, setting, setting, caplog, **{"pipeline.mode": mode, "motion.mode": motion})
        runs[setting] = (s.skipped_frames, out, warnings)
    assert started == [1]  # the worker ran for "on" only
    assert runs["off"][0] == [5, 9]
    assert "tracks.jsonl" in runs["off"][1] and "scene.json" in runs["off"][1]
    assert any(k.endswith(".ply") for k in runs["off"][1])
    assert runs["on"] == runs["off"]  # outputs, skipped frames and every warning, word for word


def test_bad_frames_are_named_the_same_way_through_the_worker(seq, tmp_path, caplog):
    _, _, warnings = _run(seq, tmp_path, "on", "on", caplog)
    assert any(w.startswith(str(seq / "rgb" / "000005.png") + ", frame 5: cannot decode") for w in warnings), warnings
    assert f"{seq}, frame 9: mask has negative ids (0 is background, objects are > 0): frame skipped" in warnings
    summary = json.loads((tmp_path / "on" / "summary.json").read_text())
    assert summary["skipped_frames"] == [5, 9]


def test_errors_cross_the_queue_with_their_type_path_and_frame():
    e = _rebuilt(_portable(FrameRejected("mask has shape (1, 1)", Path("/seq/masks/000003.png"), 3)))
    assert type(e) is FrameRejected and e.path == Path("/seq/masks/000003.png") and e.frame == 3
    assert str(e) == "/seq/masks/000003.png, frame 3: mask has shape (1, 1)"
    e = _rebuilt(_portable(InputError("no pose")))
    assert type(e) is InputError and e.path is None and e.frame is None and str(e) == "no pose"
    e = _rebuilt(_portable(OSError(5, "Input/output error", "/seq/rgb/000001.png")))
    assert type(e) is OSError and e.errno == 5 and e.filename == "/seq/rgb/000001.png"
    e = _rebuilt(_portable(cv2.error("decode failed")))
    assert isinstance(e, cv2.error) and "decode failed" in str(e)

    class Unpicklable(ValueError):  # a local class cannot be pickled: its name and message still come through
        pass

    e = _rebuilt(_portable(Unpicklable("odd")))
    assert type(e) is WorkerError and str(e) == "Unpicklable: odd"


def test_the_worker_stops_when_the_run_fails(seq, tmp_path, monkeypatch):
    from egograph.config import load_config
    from egograph.pipeline import run_sequence
    from egograph.tracking.tracker import Tracker

    real = Tracker.step

    def step(self, frame, dets):
        if frame.index == 3:
            raise RuntimeError("tracker bug")
        return real(self, frame, dets)

    monkeypatch.setattr(Tracker, "step", step)
    cfg = load_config(REPO / "configs" / "dense.toml", {"appearance.embedder": "histhog",
                                                        "pipeline.frontend_process": "on"})
    with pytest.raises(RuntimeError, match="tracker bug"):
        run_sequence(seq, cfg, tmp_path / "run", progress=False)
    assert not [p for p in multiprocessing.active_children() if p.name == "egograph-frontend"]


def test_the_worker_does_not_rerun_an_unguarded_script(seq, tmp_path):
    # spawn re-imports the caller's __main__ unless told otherwise: a script without a main guard would run twice
    script = tmp_path / "script.py"
    script.write_text(
        "from egograph.config import load_config\n"
        "from egograph.pipeline import run_sequence\n"
        f"cfg = load_config({str(REPO / 'configs' / 'dense.toml')!r}, {{'appearance.embedder': 'histhog', "
        "'pipeline.frontend_process': 'on', 'pipeline.mode': 'heuristic'})\n"
        f"s = run_sequence({str(seq)!r}, cfg, {str(tmp_path / 'run')!r}, progress=False, max_frames=4)\n"
        "print('frames', s.num_frames)\n"
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                       env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.splitlines() == ["frames 4"]


def test_the_setting_picks_the_process(monkeypatch):
    assert use_process("on") and not use_process("off")
    monkeypatch.setattr(parallel, "worker_cores", lambda: 1)
    assert not use_process("auto")
    monkeypatch.setattr(parallel, "worker_cores", lambda: 2)
    assert use_process("auto")
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())  # inside a pool's worker
    assert not use_process("auto")


def test_sequential_flag_turns_the_worker_off(seq, tmp_path, monkeypatch):
    from egograph.cli import main

    started = []
    monkeypatch.setattr(parallel.FrontEndProcess, "__init__", lambda self, *a, **k: started.append(1) or 1 / 0)
    assert main(["run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--frames", "3", "--sequential",
                 "--set", "appearance.embedder=histhog", "--mode", "heuristic"]) == 0
    assert started == []


def test_cameras_predicted_by_the_back_end_keep_the_front_end_here(seq, tmp_path, caplog, monkeypatch):
    # with loop closure the front end lifts each frame with the back end's camera: the worker is turned down
    closed = []
    real = parallel.FrontEndProcess.close
    monkeypatch.setattr(parallel.FrontEndProcess, "close", lambda self: closed.append(1) or real(self))
    runs = {}
    for setting in ("off", "on"):
        caplog.set_level(logging.INFO, logger="egograph")
        _, out, _ = _run(seq, tmp_path, setting, setting, caplog, **{"pipeline.mode": "online-slam", "loops.closure": "on"})
        runs[setting] = {k: v for k, v in out.items() if k != "summary.json"}  # its back-end stats hold timings
    assert closed and "tracks.jsonl" in runs["off"] and runs["on"] == runs["off"]


def test_a_worker_that_cannot_start_leaves_the_front_end_here(seq, tmp_path, caplog, monkeypatch):
    def no_process(self, *a, **k):
        raise OSError(38, "Function not implemented")  # e.g. no POSIX semaphores in a sandbox

    monkeypatch.setattr(parallel.FrontEndProcess, "__init__", no_process)
    s, out, warnings = _run(seq, tmp_path, "run", "on", caplog, **{"pipeline.mode": "heuristic"})
    assert s.skipped_frames == [5, 9] and "tracks.jsonl" in out
    assert any("cannot start its worker process" in w for w in warnings)


def test_a_worker_that_fails_to_start_stops_the_run_instead_of_skipping_frames():
    import pickle
    import queue

    from egograph.reliability.frames import read_frame

    class _Alive:
        def is_alive(self):
            return True

    w = object.__new__(parallel.FrontEndProcess)
    w._queue, w._proc, w._seq, w._item = queue.Queue(), _Alive(), None, None
    reason = _portable(InputError("appearance.onnx_cache must stay inside its folder", Path("/x.onnx")))
    w._queue.put(pickle.dumps((parallel._FATAL, None, None, None, reason, [])))
    with pytest.raises(WorkerError, match="could not start: InputError: /x.onnx: appearance.onnx_cache"):
        read_frame(w, 0)  # an InputError here would be logged as a skipped frame
