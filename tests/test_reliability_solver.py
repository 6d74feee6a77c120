"""Solver faults injected on purpose into a full run: caught, logged,
recovered from, and the run finishes with every track it had."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest

import factors.noise
from egograph.config import load_config
from egograph.observations import Observation
from egograph.pipeline import run_sequence
from egograph.tracking.tracker import Tracker

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "dense.toml"
FAULT_FRAME = 8


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("solver_seq") / "tiny"
    generate(preset="tiny", seed=5, out=root, frames=16, size=(80, 80), progress=False)
    return root


def _cfg(mode: str):
    return load_config(CONFIG, {"appearance.embedder": "histhog", "pipeline.mode": mode})


_clean: dict[str, list[int]] = {}


def clean_ids(seq: Path, mode: str, tmp_path_factory) -> list[int]:
    if mode not in _clean:
        out = tmp_path_factory.mktemp(f"clean_{mode}")
        run_sequence(seq, _cfg(mode), out, progress=False)
        _clean[mode] = [o["id"] for o in json.loads((out / "scene.json").read_text())["objects"]]
    return _clean[mode]


def _scene_ids(out: Path) -> list[int]:
    scene = json.loads((out / "scene.json").read_text())
    for o in scene["objects"]:
        assert all(np.isfinite(o["center"])) and all(np.isfinite(o["quat_wxyz"]))
    return [o["id"] for o in scene["objects"]]


def _inject(monkeypatch, edit):
    """Wrap Tracker.step so that ``edit(result)`` changes the observations of FAULT_FRAME."""
    orig = Tracker.step

    def step(self, frame, detections):
        result = orig(self, frame, detections)
        if result.frame_index == FAULT_FRAME:
            edit(result)
        return result

    monkeypatch.setattr(Tracker, "step", step)


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_indeterminant_system_mid_run(seq, mode, tmp_path, tmp_path_factory, monkeypatch, caplog):
    """A factor with (practically) zero information on a new key: GTSAM throws
    IndeterminantLinearSystemException; that track's factors are dropped, the
    solver is rebuilt and every real track survives."""
    ids = clean_ids(seq, mode, tmp_path_factory)
    monkeypatch.setattr(factors.noise, "MAX_SIGMA", 1e300)  # let the bad factor past validation

    def edit(result):
        Z = result.observations[0].T_camera_object.copy()
        result.observations.append(Observation(4000, FAULT_FRAME, result.timestamp_ns, Z, np.ones(3), 1e200, 1e200,
                                               False, 100))

    _inject(monkeypatch, edit)
    with caplog.at_level(logging.WARNING, logger="egograph"):
        summary = run_sequence(seq, _cfg(mode), tmp_path / "run", progress=False)
    assert summary.num_frames == 16
    assert summary.backend_stats["solver_faults"] >= 1
    assert any(f"frame {FAULT_FRAME}, track 4000" in r.getMessage() and "GTSAM fault" in r.getMessage()
               for r in caplog.records)
    assert _scene_ids(tmp_path / "run") == ids


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_non_finite_measurement_mid_run(seq, mode, tmp_path, tmp_path_factory, monkeypatch, caplog):
    ids = clean_ids(seq, mode, tmp_path_factory)

    def edit(result):
        ob = result.observations[0]
        Z = ob.T_camera_object.copy()
        Z[1, 3] = np.inf
        result.observations[0] = dataclasses.replace(ob, T_camera_object=Z)

    _inject(monkeypatch, edit)
    with caplog.at_level(logging.WARNING, logger="egograph"):
        summary = run_sequence(seq, _cfg(mode), tmp_path / "run", progress=False)
    assert summary.backend_stats["dropped_observations"] == 1
    assert any(f"frame {FAULT_FRAME}, track" in r.getMessage() and "non-finite" in r.getMessage() for r in caplog.records)
    assert _scene_ids(tmp_path / "run") == ids
    lines = (tmp_path / "run" / "tracks.jsonl").read_text().splitlines()
    assert len(lines) == 16


@pytest.mark.parametrize("where", ["update", "finalize"])
def test_exception_escaping_the_estimator_is_contained(seq, where, tmp_path, tmp_path_factory, monkeypatch, caplog):
    """A GTSAM error that the estimator does not handle itself (here raised on
    purpose) costs that frame's graph estimates, not the run."""
    from egograph.backend.online import OnlineEstimator

    ids = clean_ids(seq, "online", tmp_path_factory)
    orig = getattr(OnlineEstimator, where)

    def faulty(self, *args):
        if where == "finalize" or args[0].frame_index == FAULT_FRAME:
            raise RuntimeError("Indeterminant linear system detected while working near variable 7 (injected)")
        return orig(self, *args)

    monkeypatch.setattr(OnlineEstimator, where, faulty)
    with caplog.at_level(logging.WARNING, logger="egograph"):
        summary = run_sequence(seq, _cfg("online"), tmp_path / "run", progress=False)
    assert summary.backend_stats["pipeline_backend_faults"] == 1
    text = " ".join(r.getMessage() for r in caplog.records)
    if where == "update":
        assert f"frame {FAULT_FRAME}: back-end fault" in text
    else:
        assert "back-end finalize failed" in text
    assert _scene_ids(tmp_path / "run") == ids
    assert len((tmp_path / "run" / "tracks.jsonl").read_text().splitlines()) == 16


def test_fault_then_kill_then_resume_replays_the_fault(seq, tmp_path, monkeypatch):
    """The journal replays the faulty frame the same way: resumed == uninterrupted."""
    from egograph.output import writer

    monkeypatch.setattr(factors.noise, "MAX_SIGMA", 1e300)

    def edit(result):
        Z = result.observations[0].T_camera_object.copy()
        result.observations.append(Observation(4000, FAULT_FRAME, result.timestamp_ns, Z, np.ones(3), 1e200, 1e200,
                                               False, 100))

    _inject(monkeypatch, edit)
    run_sequence(seq, _cfg("online"), tmp_path / "ref", progress=False)
    orig = writer.RunWriter.write_frame

    def crash(self, result):
        orig(self, result)
        if self.frames_written == 13:
            raise KeyboardInterrupt

    monkeypatch.setattr(writer.RunWriter, "write_frame", crash)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(seq, _cfg("online"), tmp_path / "run", progress=False, checkpoint_every=5)
    monkeypatch.setattr(writer.RunWriter, "write_frame", orig)
    run_sequence(seq, _cfg("online"), tmp_path / "run", progress=False, resume=True)
    for name in ("tracks.jsonl", "scene.json"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()
