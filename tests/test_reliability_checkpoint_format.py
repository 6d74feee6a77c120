"""The data-only checkpoint format (issue 14): the codec round-trips the run's
state exactly, refuses what is not plain data, and a resume never unpickles
anything; the sparse variant resumes bit-identically too."""

from __future__ import annotations

import pickle
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from run_helpers import crash_after_line

from egograph.config import load_config
from egograph.errors import InputError
from egograph.pipeline import run_sequence
from egograph.reliability import checkpoint as ck
from egograph.reliability.state import Codec, Malformed
from egograph.tracking.frameset import FrameSet
from egograph.types import OrientedBox

REPO = Path(__file__).resolve().parents[1]
SETS = {"appearance.embedder": "histhog", "pipeline.mode": "online"}


class _Plain:
    pass


def test_codec_round_trip_keeps_types_sharing_and_cycles():
    codec = Codec([_Plain, OrientedBox, FrameSet])
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    fortran = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    shared = [1, 2]
    obj = _Plain()
    obj.me = obj  # a cycle through an object
    obj.box = OrientedBox(center=np.zeros(3), rotation=np.eye(3), extent=np.ones(3))
    fs = FrameSet([1, 2, 3, 7])
    value = {
        "ints": (1, np.int64(2), np.int32(-3), np.uint64(2**63 + 5), True, np.bool_(False)),
        "floats": [1.5, np.float32(0.1), np.float64(np.nan), float("inf"), -0.0],
        "strings": ["", "é\n\x1b"], "none": None,
        "arrays": [a, a, fortran, np.zeros((0, 3), np.int64), np.array(3.0)],
        "shared": [shared, shared], "deque": deque([1, 2], maxlen=5), "set": {3, 4}, "frozen": frozenset({"x"}),
        "path": Path("a/b"), (1, 2): "tuple key", 7: "int key", "obj": obj, "frames": fs,
    }
    back = codec.decode(codec.encode(value))
    assert list(back) == list(value)
    assert [type(v) for v in back["ints"]] == [type(v) for v in value["ints"]]
    assert back["ints"] == value["ints"]
    assert [type(v) for v in back["floats"]] == [type(v) for v in value["floats"]]
    assert np.isnan(back["floats"][2]) and back["floats"][3] == np.inf and str(back["floats"][4]) == "-0.0"
    assert back["floats"][1] == np.float32(0.1)
    assert back["strings"] == value["strings"]
    x, y, f, e, s = back["arrays"]
    assert x is y and x.dtype == np.float32 and np.array_equal(x, a)  # shared array stays one object
    assert f.flags.f_contiguous and np.array_equal(f, fortran) and e.shape == (0, 3) and s.shape == ()
    assert back["shared"][0] is back["shared"][1]
    assert back["deque"].maxlen == 5 and list(back["deque"]) == [1, 2]
    assert back["set"] == {3, 4} and back["frozen"] == frozenset({"x"}) and back["path"] == Path("a/b")
    o = back["obj"]
    assert o.me is o and np.array_equal(o.box.extent, np.ones(3)) and type(o.box) is OrientedBox
    assert back["frames"] == fs and list(back["frames"]) == [1, 2, 3, 7] and len(back["frames"]) == 4


def test_codec_refuses_what_is_not_plain_data():
    codec = Codec([_Plain])
    for bad in (open(__file__), lambda: 0, np.array([object()], dtype=object), OrientedBox):
        with pytest.raises(TypeError, match="cannot checkpoint"):
            codec.encode({"x": bad})
    blob = codec.encode(_Plain())
    tree = blob[8:8 + int.from_bytes(blob[:8], "little")]
    for forged in (tree.replace(b'"_Plain"', b'"Popen"'), b'{"$":"exec","v":"print(1)"}', b'{"$":"ref","id":9}'):
        with pytest.raises(Malformed):
            codec.decode(len(forged).to_bytes(8, "little") + forged + blob[8 + len(tree):])
    with pytest.raises(Malformed):
        codec.decode(b"\x00" * 3)


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("ckf_seq") / "tiny"
    generate(preset="tiny", seed=2, out=root, frames=16, size=(80, 80), progress=False)
    return root


def _outputs(run: Path) -> dict[str, bytes]:
    files = {n: (run / n).read_bytes() for n in ("tracks.jsonl", "scene.json")}
    files.update({p.name: p.read_bytes() for p in sorted((run / "objects").glob("*.ply"))})
    return files


@pytest.mark.parametrize("variant", ["dense", "sparse"])
def test_resume_never_unpickles_and_is_bit_identical(seq, variant, tmp_path, monkeypatch):
    cfg = load_config(REPO / "configs" / f"{variant}.toml", SETS)
    run_sequence(seq, cfg, tmp_path / "ref", progress=False)
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 9, lambda: run_sequence(seq, cfg, out, progress=False, checkpoint_every=4))
    state = (out / ck.CHECKPOINT_DIR / ck.STATE_FILE).read_bytes()
    assert state.startswith(b'{"format": "egograph-checkpoint"') and not (out / ck.CHECKPOINT_DIR / "state.pkl").exists()

    def no_pickle(*a, **k):
        raise AssertionError("a resume must not unpickle anything")

    monkeypatch.setattr(pickle, "loads", no_pickle)
    monkeypatch.setattr(pickle, "load", no_pickle)
    monkeypatch.setattr(pickle, "Unpickler", no_pickle)
    run_sequence(seq, cfg, out, progress=False, resume=True)
    assert _outputs(out) == _outputs(tmp_path / "ref")


def test_old_pickled_checkpoint_is_refused_with_the_format_change(seq, tmp_path, monkeypatch):
    cfg = load_config(REPO / "configs" / "dense.toml", SETS)
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 6, lambda: run_sequence(seq, cfg, out, progress=False, checkpoint_every=4))
    d = out / ck.CHECKPOINT_DIR
    (d / ck.STATE_FILE).unlink()
    (d / ck.LEGACY_STATE_FILE).write_bytes(pickle.dumps({"version": 1}))
    assert ck.has_checkpoint(out)
    with pytest.raises(InputError, match="checkpoint format changed") as e:
        run_sequence(seq, cfg, out, progress=False, resume=True)
    assert e.value.path == d / ck.LEGACY_STATE_FILE


def test_a_forged_state_with_a_valid_checksum_is_still_checked(seq, tmp_path, monkeypatch):
    """The checksum only detects damage; the decoded state is checked too."""
    from egograph.reliability.fuzz_trust import join_blob, join_state, split_blob, split_state

    cfg = load_config(REPO / "configs" / "dense.toml", SETS)
    out = tmp_path / "run"
    crash_after_line(monkeypatch, 6, lambda: run_sequence(seq, cfg, out, progress=False, checkpoint_every=4))
    p = out / ck.CHECKPOINT_DIR / ck.STATE_FILE
    header, payload = split_state(p.read_bytes())
    tree, arrays = split_blob(payload)
    tree["v"]["tracker"] = {"$": "np", "dtype": "<f8", "v": 1.0}  # a tracker that is a number
    p.write_bytes(join_state(header, join_blob(tree, arrays)))
    with pytest.raises(InputError, match="tracker is a float64"):
        run_sequence(seq, cfg, out, progress=False, resume=True)
