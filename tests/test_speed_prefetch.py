"""The reader thread of ``egograph run`` (egograph/io/prefetch.py): frames in
order, errors where they happened, bounded read-ahead, and run outputs byte for
byte those of the sequential reads (issue 16)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from run_helpers import run_outputs

from egograph.io import prefetch
from egograph.io.prefetch import PrefetchedSequence

REPO = Path(__file__).resolve().parents[1]


class _FakeSeq:
    root = Path("/nowhere")

    def __init__(self, bad=(), delay=0.0):
        self.bad, self.delay, self.calls = set(bad), delay, []

    def frame(self, i):
        self.calls.append(i)
        time.sleep(self.delay)
        if i in self.bad:
            raise OSError(f"frame {i} unreadable")
        return ("frame", i)


def test_frames_come_in_order_and_errors_are_raised_at_their_frame():
    seq = _FakeSeq(bad={3, 7})
    with PrefetchedSequence(seq, range(10), depth=2) as p:
        got = []
        for i in range(10):
            try:
                got.append(p.frame(i))
            except OSError as e:
                got.append(str(e))
        assert p.root == seq.root  # everything else is the sequence's own
    assert got == [("frame", i) if i not in (3, 7) else f"frame {i} unreadable" for i in range(10)]


def test_read_ahead_is_bounded_and_close_stops_the_reader():
    seq = _FakeSeq()
    p = PrefetchedSequence(seq, range(1000), depth=3)
    assert p.frame(0) == ("frame", 0)
    time.sleep(0.3)
    assert len(seq.calls) <= 1 + 3 + 1  # the one handed out, a full queue, one waiting to be put
    p.close()
    assert not p._thread.is_alive() and len(seq.calls) < 10
    assert not any(t.name == "egograph-reader" for t in threading.enumerate())


def test_asking_out_of_order_is_an_error():
    with PrefetchedSequence(_FakeSeq(), range(5), depth=2) as p:
        with pytest.raises(RuntimeError, match="in order"):
            p.frame(1)


def _outputs(run: Path) -> dict[str, bytes]:
    """Every output of a run, byte for byte, but the wall-clock figures."""
    return run_outputs(run, ("log.txt",))


@pytest.mark.parametrize("mode", ["heuristic", "online"])
def test_run_outputs_are_byte_identical_with_and_without_the_reader_thread(tmp_path, monkeypatch, mode):
    from egograph.config import load_config
    from egograph.pipeline import run_sequence
    from egograph.synth import generate

    seq = tmp_path / "seq"
    generate("tiny", 1, seq, frames=16, size=(64, 64), progress=False)
    (sorted((seq / "rgb").iterdir())[5]).write_bytes(b"not a png")  # a skipped frame on the way
    cfg = load_config(REPO / "configs" / "dense.toml", {"pipeline.mode": mode, "appearance.embedder": "histhog",
                                                        "pipeline.frontend_process": "off"})  # the thread, in this process
    runs = {}
    started = []
    real_init = PrefetchedSequence.__init__
    monkeypatch.setattr(PrefetchedSequence, "__init__", lambda self, *a, **k: started.append(1) or real_init(self, *a, **k))
    for depth in (0, 4):
        monkeypatch.setattr(prefetch, "DEPTH", depth)
        s = run_sequence(seq, cfg, tmp_path / f"run{depth}", progress=False)
        assert s.skipped_frames == [5]
        runs[depth] = _outputs(tmp_path / f"run{depth}")
    assert "tracks.jsonl" in runs[0] and any(k.endswith(".ply") for k in runs[0])
    assert started == [1]  # the reader thread ran for depth 4 only
    assert runs[4] == runs[0]
