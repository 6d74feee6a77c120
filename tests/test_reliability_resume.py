"""Checkpoint/resume and determinism of ``egograph run``.

A run killed with SIGKILL midway (in a subprocess) and resumed with
``--resume`` gives byte-identical ``tracks.jsonl``, ``scene.json`` and
object PLYs to an uninterrupted run; two runs of the same input and config
give identical outputs.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from run_helpers import crash_after_line

from egograph.cli import main as cli_main
from egograph.config import load_config
from egograph.errors import InputError
from egograph.pipeline import run_sequence
from egograph.reliability.checkpoint import CHECKPOINT_DIR, JOURNAL_FILE, STATE_FILE, has_checkpoint

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "dense.toml"
SETS = {"appearance.embedder": "histhog"}
FRAMES = 24


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("rel_seq") / "tiny"
    generate(preset="tiny", seed=3, out=root, frames=FRAMES, size=(96, 96), progress=False)
    return root


def _cfg(mode: str):
    return load_config(CONFIG, {**SETS, "pipeline.mode": mode})


def _outputs(run: Path) -> dict[str, bytes]:
    files = {"tracks.jsonl": (run / "tracks.jsonl").read_bytes(), "scene.json": (run / "scene.json").read_bytes()}
    for p in sorted((run / "objects").glob("*.ply")):
        files[f"objects/{p.name}"] = p.read_bytes()
    return files


_reference: dict[str, dict[str, bytes]] = {}


def reference(seq: Path, mode: str, tmp_path_factory) -> dict[str, bytes]:
    """Outputs of an uninterrupted run without checkpoints (cached per mode)."""
    if mode not in _reference:
        out = tmp_path_factory.mktemp(f"ref_{mode}")
        run_sequence(seq, _cfg(mode), out, progress=False)
        _reference[mode] = _outputs(out)
    return _reference[mode]


def _killing_run(seq: Path, out: Path, mode: str, every: int, kill_after_line: int | None = None,
                 kill_in_checkpoint: int | None = None) -> subprocess.CompletedProcess:
    """``egograph run`` in a subprocess that SIGKILLs itself right after writing
    tracks line ``kill_after_line`` (or in the middle of writing its
    ``kill_in_checkpoint``-th checkpoint, after the temp file and before the
    rename)."""
    script = textwrap.dedent(f"""
        import os, signal, sys
        from egograph.output import writer
        from egograph.reliability import checkpoint as ck
        kill_line, kill_ck = {kill_after_line!r}, {kill_in_checkpoint!r}
        orig_write = writer.RunWriter.write_frame
        def write_frame(self, result):
            orig_write(self, result)
            if kill_line is not None and self.frames_written == kill_line:
                os.kill(os.getpid(), signal.SIGKILL)
        writer.RunWriter.write_frame = write_frame
        orig_replace = os.replace
        calls = [0]
        def replace(src, dst):
            if str(dst).endswith("{STATE_FILE}"):
                calls[0] += 1
                if calls[0] == kill_ck:
                    os.kill(os.getpid(), signal.SIGKILL)
            return orig_replace(src, dst)
        ck.os.replace = replace
        from egograph.cli import main
        sys.exit(main(sys.argv[1:]))
    """)
    args = [sys.executable, "-c", script, "-q", "run", str(seq), "--config", str(CONFIG), "--mode", mode,
            "--out", str(out), "--set", 'appearance.embedder="histhog"', "--checkpoint-every", str(every)]
    return subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("mode", ["online", "online-slam"])
def test_sigkill_midway_then_resume_is_bit_identical(seq, mode, tmp_path, tmp_path_factory):
    out = tmp_path / "run"
    # checkpoints after input frames 4, 8, 12, 16; killed after line 18, so
    # resuming must cut tracks.jsonl back to 16 lines and replay 16 frames
    p = _killing_run(seq, out, mode, every=4, kill_after_line=18)
    assert p.returncode == -9, p.stderr
    assert has_checkpoint(out)
    assert not (out / "scene.json").exists()
    assert sum(1 for _ in open(out / "tracks.jsonl")) == 18
    rc = cli_main(["-q", "run", str(seq), "--config", str(CONFIG), "--mode", mode, "--out", str(out),
                   "--set", 'appearance.embedder="histhog"', "--resume"])
    assert rc == 0
    got = _outputs(out)
    ref = reference(seq, mode, tmp_path_factory)
    assert got.keys() == ref.keys()
    for name in ref:
        assert got[name] == ref[name], f"{name} differs after kill + resume"
    assert not (out / CHECKPOINT_DIR).exists()  # a finished run keeps no checkpoint


def test_kill_while_writing_a_checkpoint_keeps_the_previous_one(seq, tmp_path, tmp_path_factory):
    out = tmp_path / "run"
    p = _killing_run(seq, out, "online", every=5, kill_in_checkpoint=3)  # dies renaming the checkpoint at frame 15
    assert p.returncode == -9, p.stderr
    assert sum(1 for _ in open(out / "tracks.jsonl")) == 15
    assert [x.name for x in (out / CHECKPOINT_DIR).glob(".*.tmp")], "the half-done temp file is left behind"
    rc = cli_main(["-q", "run", str(seq), "--config", str(CONFIG), "--out", str(out),
                   "--set", 'appearance.embedder="histhog"', "--resume"])
    assert rc == 0
    assert _outputs(out) == reference(seq, "online", tmp_path_factory)


@pytest.mark.parametrize("mode", ["heuristic", "offline"])
def test_crash_then_resume_in_process(seq, mode, tmp_path, tmp_path_factory, monkeypatch):
    """An exception out of the run after frame 13 (a crash), then resume."""
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 13, lambda: run_sequence(seq, _cfg(mode), out, progress=False, checkpoint_every=6))
    assert has_checkpoint(out)
    run_sequence(seq, _cfg(mode), out, progress=False, resume=True)
    assert _outputs(out) == reference(seq, mode, tmp_path_factory)


def test_resume_with_lookahead_motion_and_osnom(seq, tmp_path, monkeypatch):
    """The look-ahead front end holds frames back (output lags input): its
    buffered frames are in the checkpoint; the OSNOM tracker pickles too."""
    cfg = load_config(CONFIG, {**SETS, "pipeline.mode": "online", "motion.mode": "lookahead",
                               "pipeline.tracker": "osnom"})
    run_sequence(seq, cfg, tmp_path / "ref", progress=False)
    out = tmp_path / "run"
    # lookahead Dt = 10: line 7 (frame 6) comes out at input frame 15, after the
    # checkpoint at input frame 8 that holds 8 buffered frames and no line yet
    crash_after_line(monkeypatch, 7, lambda: run_sequence(seq, cfg, out, progress=False, checkpoint_every=8))
    run_sequence(seq, cfg, out, progress=False, resume=True)
    assert _outputs(out) == _outputs(tmp_path / "ref")


def test_checkpointing_does_not_change_outputs_and_runs_are_deterministic(seq, tmp_path, tmp_path_factory):
    """Same input + config -> identical outputs, with and without checkpoints."""
    ref = reference(seq, "online-slam", tmp_path_factory)
    run_sequence(seq, _cfg("online-slam"), tmp_path / "a", progress=False)
    run_sequence(seq, _cfg("online-slam"), tmp_path / "b", progress=False, checkpoint_every=7)
    assert _outputs(tmp_path / "a") == ref
    assert _outputs(tmp_path / "b") == ref


def test_resume_refuses_a_checkpoint_of_another_config(seq, tmp_path, monkeypatch):
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 9, lambda: run_sequence(seq, _cfg("online"), out, progress=False, checkpoint_every=4))
    lines = (out / "tracks.jsonl").read_bytes()
    other = load_config(CONFIG, {**SETS, "pipeline.mode": "online", "association.max_cost": 1.5})
    with pytest.raises(InputError, match="another sequence, frame count, mode or config"):
        run_sequence(seq, other, out, progress=False, resume=True)
    with pytest.raises(InputError, match="another sequence"):
        run_sequence(seq, _cfg("online"), out, max_frames=20, progress=False, resume=True)
    assert (out / "tracks.jsonl").read_bytes() == lines  # refused before touching anything
    # a damaged state file is a clear error too
    (out / CHECKPOINT_DIR / STATE_FILE).write_bytes(b"not a pickle")
    with pytest.raises(InputError, match="checkpoint is unreadable"):
        run_sequence(seq, _cfg("online"), out, progress=False, resume=True)


def test_resume_without_checkpoint_starts_from_the_first_frame(seq, tmp_path, tmp_path_factory, caplog):
    out = tmp_path / "fresh"
    run_sequence(seq, _cfg("online"), out, progress=False, resume=True)
    assert _outputs(out) == reference(seq, "online", tmp_path_factory)
    assert any("no checkpoint to resume from" in r.getMessage() for r in caplog.records)


def test_truncated_journal_is_a_clear_error(seq, tmp_path, monkeypatch):
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 10, lambda: run_sequence(seq, _cfg("online"), out, progress=False, checkpoint_every=4))
    journal = out / CHECKPOINT_DIR / JOURNAL_FILE
    os.truncate(journal, journal.stat().st_size // 3)
    with pytest.raises(InputError, match="backend journal has"):
        run_sequence(seq, _cfg("online"), out, progress=False, resume=True)


@pytest.mark.parametrize("mode", ["online", "online-slam", "offline"])
def test_journal_replay_reproduces_the_estimator_bit_for_bit(seq, mode, monkeypatch):
    """The contract resume rests on: a fresh estimator fed the journal entries
    returns exactly the estimates the live one returned (if an estimator starts
    reading a FrameResult field the journal drops, this fails first)."""
    import numpy as np

    from egograph.backend import make_estimator
    from egograph.reliability.checkpoint import journal_entry

    cfg = _cfg(mode)
    live = make_estimator(mode, cfg)
    cls = type(live)
    orig = cls.update
    log = []

    def update(self, result):
        entry = journal_entry(result)
        out = orig(self, result)
        log.append((entry, {j: (e.T_world_object.copy(), None if e.covariance is None else e.covariance.copy())
                            for j, e in out.items()}))
        return out

    monkeypatch.setattr(cls, "update", update)
    run_sequence(seq, cfg, Path(seq).parent / f"journal_{mode}", max_frames=14, progress=False)
    monkeypatch.setattr(cls, "update", orig)
    replay = make_estimator(mode, cfg)
    assert len(log) == 14
    for entry, ref in log:
        out = replay.update(entry)
        assert out.keys() == ref.keys()
        for j, (T, C) in ref.items():
            assert np.array_equal(out[j].T_world_object, T), f"frame {entry.frame_index}, track {j}"
            assert (C is None) == (out[j].covariance is None)
            if C is not None:
                assert np.array_equal(out[j].covariance, C)
