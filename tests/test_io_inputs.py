"""Input defects of issue 14: depth in the wrong unit, mask ids beyond int32,
a zero quaternion and bad meta/intrinsics in ``run`` (one check shared with
``validate``), ``ObjectMapper.add`` on a rejected frame, control characters in
names taken from input files."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from io_fixtures import TINY_K, tiny, tiny_base  # noqa: F401  (fixtures)

from egograph.errors import InputError
from egograph.io.sequence import open_sequence
from egograph.io.validate import validate_sequence

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dense.toml"


@pytest.fixture(scope="module")
def synth_base(tmp_path_factory):
    """A 6-frame 64x64 synthetic sequence (objects that the front end detects)."""
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("synth") / "seq"
    generate(preset="tiny", seed=1, out=root, frames=6, size=(64, 64), progress=False)
    return root


def _cfg(mode: str = "heuristic"):
    from egograph.config import load_config

    return load_config(CONFIG, {"appearance.embedder": "histhog", "pipeline.mode": mode})


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    from egograph.cli import main

    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _edit_json(p: Path, edit) -> None:
    d = json.loads(p.read_text())
    d = edit(d)
    p.write_text(json.dumps(d))


# --------------------------------------------------------------------------- 1. depth in the wrong unit


def _depth_png_in_metres(root: Path, frames=None) -> None:
    for p in sorted((root / "depth").glob("*.png")):
        if frames is None or int(p.stem) in frames:
            mm = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(p), np.round(mm / 1000.0).astype(np.uint16))  # whole metres in a "millimetre" PNG


def _depth_npy_in_mm(root: Path) -> None:
    for p in sorted((root / "depth").glob("*.png")):
        mm = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        np.save(p.with_suffix(".npy"), mm.astype(np.float32))  # millimetres in a "metre" .npy
        p.unlink()


def test_depth_png_in_metres_is_an_error_naming_both_units(tiny):
    _depth_png_in_metres(tiny)
    first = tiny / "depth" / "000000.png"
    with pytest.raises(InputError) as ei:
        open_sequence(tiny)
    msg = str(ei.value)
    assert msg.startswith(f"{first}, frame 0: median depth 2 looks like metres")
    assert "expects millimetres (uint16) for .png" in msg
    problems = validate_sequence(tiny)
    assert len(problems) == 3 and all("looks like metres" in p for p in problems)
    assert [f"frame {i}:" in p for i, p in enumerate(problems)] == [True] * 3


def test_depth_npy_in_millimetres_is_an_error_naming_both_units(tiny):
    _depth_npy_in_mm(tiny)
    with pytest.raises(InputError, match=r"000000\.npy, frame 0: median depth 1500 looks like millimetres; "
                                         r"this format expects metres \(float\) for \.npy"):
        open_sequence(tiny)
    problems = validate_sequence(tiny)
    assert len(problems) == 3 and all("looks like millimetres" in p for p in problems)


def test_depth_unit_of_one_frame_is_that_frames_problem(tiny):
    _depth_png_in_metres(tiny, frames={1})
    seq = open_sequence(tiny)  # frames 0 and 2 are fine: the sequence opens
    assert seq.frame(0).depth[0, 0] == pytest.approx(1.5)
    with pytest.raises(InputError, match=r"000001\.png, frame 1: median depth 2 looks like metres"):
        seq.frame(1)
    assert validate_sequence(tiny) == [
        f"{tiny / 'depth' / '000001.png'}, frame 1: median depth 2 looks like metres; "
        "this format expects millimetres (uint16) for .png (docs/format.md)"
    ]


def test_plausible_depths_pass_the_unit_check():
    from egograph.io.checks import depth_scale_problem

    p = Path("d.npy")
    for med in (0.03, 0.1, 1.5, 20.0, 90.0):
        d = np.full((30, 40), med, np.float32)
        d[:5] = np.nan
        d[5:8] = 0.0
        assert depth_scale_problem(d, p, 0) is None
    assert depth_scale_problem(np.zeros((30, 40), np.float32), p, 0) is None  # no valid depth: content
    err = depth_scale_problem(np.full((30, 40), 150.0, np.float32), p, 3)
    assert "median depth 150 looks like millimetres" in str(err) and "frame 3" in str(err)
    err = depth_scale_problem(np.full((30, 40), 1e6, np.float32), p, 3)
    assert "far outside the plausible 0.1-20 m" in str(err)


def test_run_and_validate_cli_stop_on_depth_in_the_wrong_unit(synth_base, tmp_path, capsys):
    seq = tmp_path / "seq"
    shutil.copytree(synth_base, seq)
    _depth_png_in_metres(seq)
    rc, out, err = _cli(["validate", "-q", str(seq)], capsys)
    assert rc == 2 and "looks like metres" in err and "ok" not in out
    rc, out, err = _cli(["run", "-q", str(seq), "--out", str(tmp_path / "run"), "--config", str(CONFIG),
                         "--set", "appearance.embedder=\"histhog\""], capsys)
    assert rc == 2 and "depth/000000.png, frame 0: median depth" in err and "looks like metres" in err
    assert not (tmp_path / "run").exists()  # before any work


# --------------------------------------------------------------------------- 2. mask ids beyond int32


def _write_mask_npy(root: Path, i: int, mask: np.ndarray) -> None:
    png = root / "masks" / f"{i:06d}.png"
    if png.exists():
        png.unlink()
    np.save(root / "masks" / f"{i:06d}.npy", mask)


def _relabel_instances(root: Path, ids: dict[int, int]) -> None:
    _edit_json(root / "gt" / "instances.json", lambda d: [{**x, "id": ids[x["id"]]} for x in d])
    lines = []
    for line in (root / "gt" / "boxes.jsonl").read_text().splitlines():
        d = json.loads(line)
        for b in d["boxes"]:
            b["id"] = ids[b["id"]]
        d["visible"] = {str(ids[int(k)]): v for k, v in d["visible"].items()}
        lines.append(json.dumps(d))
    (root / "gt" / "boxes.jsonl").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("dtype, base", [(np.int64, 2**40), (np.uint64, 4213328128795100), (np.int64, 2**62)])
def test_large_mask_ids_are_read_exactly(tiny, dtype, base):
    ids = {1: base + 1, 2: base + 2}
    masks = []
    for i in range(3):
        m = open_sequence(tiny).read_mask(i)
        big = np.zeros(m.shape, dtype)
        for k, v in ids.items():
            big[m == k] = v
        masks.append(big)
    for i, big in enumerate(masks):
        _write_mask_npy(tiny, i, big)
    _relabel_instances(tiny, ids)
    seq = open_sequence(tiny)
    for i, big in enumerate(masks):
        got = seq.frame(i).mask
        assert got.dtype == np.int64
        assert sorted(int(v) for v in np.unique(got)) == [0, base + 1, base + 2]
        np.testing.assert_array_equal(got.astype(object), big.astype(object))
    assert validate_sequence(tiny, strict_visible=True) == []  # no "negative ids", no unknown ids


def test_mask_ids_above_int64_are_rejected_with_the_right_message(tiny):
    m = np.zeros((12, 16), np.uint64)
    m[2:5, 2:5] = np.uint64(2**63 + 5)
    _write_mask_npy(tiny, 1, m)
    with pytest.raises(InputError, match=r"000001\.npy, frame 1: mask id 9223372036854775813 is above 2\^63 - 1"):
        open_sequence(tiny).frame(1)
    problems = validate_sequence(tiny)
    assert len(problems) == 1 and "above 2^63 - 1" in problems[0] and "negative" not in problems[0]


def test_small_mask_ids_stay_int32(tiny):
    _write_mask_npy(tiny, 0, open_sequence(tiny).read_mask(0).astype(np.int64))
    assert open_sequence(tiny).frame(0).mask.dtype == np.int32


def test_writer_keeps_large_mask_ids(tmp_path):
    from egograph.geometry import make_pose
    from egograph.io.sequence import SequenceWriter
    from egograph.types import Frame

    mask = np.zeros((12, 16), np.int64)
    mask[:, :4] = 2**40 + 7
    with SequenceWriter(tmp_path / "s", TINY_K) as w:
        w.write_frame(Frame(0, 0, np.zeros((12, 16, 3), np.uint8), make_pose(np.eye(3), np.zeros(3)), TINY_K,
                            depth=np.ones((12, 16), np.float32), mask=mask))
    assert int(open_sequence(tmp_path / "s").frame(0).mask.max()) == 2**40 + 7


def _run_tracks(seq: Path, out: Path) -> list[dict]:
    from egograph.pipeline import run_sequence

    run_sequence(seq, _cfg(), out, progress=False)
    return [json.loads(s) for s in (out / "tracks.jsonl").read_text().splitlines()]


def test_run_reports_the_original_large_mask_ids(synth_base, tmp_path):
    """The same sequence with every mask id shifted by 2^40: the run's tracks
    are the same, with the shifted (original input) ids in the output."""
    shift = 2**40
    big = tmp_path / "big"
    shutil.copytree(synth_base, big)
    seq = open_sequence(big)
    for i in range(len(seq)):
        m = seq.read_mask(i).astype(np.int64)
        _write_mask_npy(big, i, np.where(m > 0, m + shift, 0))
    ref = _run_tracks(synth_base, tmp_path / "run_ref")
    got = _run_tracks(big, tmp_path / "run_big")
    assert len(got) == len(ref) and sum(len(r["objects"]) for r in ref) > 0
    for r, g in zip(ref, got):
        for ro, go in zip(r["objects"], g["objects"], strict=True):
            assert go["mask_id"] == ro["mask_id"] + shift
            assert {k: v for k, v in go.items() if k != "mask_id"} == {k: v for k, v in ro.items() if k != "mask_id"}
    ref_scene = json.loads((tmp_path / "run_ref" / "scene.json").read_text())
    big_scene = json.loads((tmp_path / "run_big" / "scene.json").read_text())
    for ro, go in zip(ref_scene["objects"], big_scene["objects"], strict=True):
        assert {int(k) for k in go["mask_id_counts"]} == {int(k) + shift for k in ro["mask_id_counts"]}


def _shift_gt_ids(root: Path, shift: int) -> None:
    """Every GT id of ``root/gt`` (instances, boxes, visible, interactions, mask id map) + ``shift``."""
    g = root / "gt"
    _edit_json(g / "instances.json", lambda d: [{**x, "id": x["id"] + shift} for x in d])
    lines = []
    for line in (g / "boxes.jsonl").read_text().splitlines():
        d = json.loads(line)
        for b in d["boxes"]:
            b["id"] += shift
        d["removed"] = [x + shift for x in d.get("removed", [])]
        d["visible"] = {str(int(k) + shift): v for k, v in d["visible"].items()}
        lines.append(json.dumps(d))
    (g / "boxes.jsonl").write_text("\n".join(lines) + "\n")
    if (g / "interactions.json").is_file():
        _edit_json(g / "interactions.json", lambda d: [{**x, "instance_id": x["instance_id"] + shift} for x in d])
    if (g / "mask_id_map.json").is_file():
        _edit_json(g / "mask_id_map.json", lambda d: {str(int(k) + shift): v + shift for k, v in d.items()})


def test_eval_of_large_ids_equals_eval_of_small_ids(synth_base, tmp_path):
    """Masks and ground truth with every id shifted by 2^40 validate and
    evaluate exactly like the original (eval matches the original ids)."""
    from egograph.eval import evaluate_run
    from egograph.pipeline import run_sequence

    shift = 2**40
    big = tmp_path / "seq"  # same folder name: the report names the sequence
    shutil.copytree(synth_base, big)
    seq = open_sequence(big)
    for i in range(len(seq)):
        m = seq.read_mask(i).astype(np.int64)
        _write_mask_npy(big, i, np.where(m > 0, m + shift, 0))
    _shift_gt_ids(big, shift)
    assert validate_sequence(big) == []
    reports = []
    for s, out in ((synth_base, tmp_path / "ref"), (big, tmp_path / "big")):
        run_sequence(s, _cfg("online"), out, progress=False)
        reports.append(evaluate_run(s, out).table())
    assert reports[0] == reports[1]
    assert "num_tracks 0" not in reports[0]


# --------------------------------------------------------------------------- 3. run applies validate's checks


def _zero_quaternion(root: Path) -> Path:
    p = root / "poses.txt"
    lines = p.read_text().splitlines()
    parts = lines[2].split()
    lines[2] = " ".join(parts[:4] + ["0", "0", "0", "0"])  # frame 1
    p.write_text("\n".join(lines) + "\n")
    return p


DAMAGE = {
    "zero_quaternion": _zero_quaternion,
    "num_frames_sixty": lambda r: (_edit_json(r / "meta.json", lambda d: {**d, "num_frames": "sixty"}), r / "meta.json")[1],
    "num_frames_bool": lambda r: (_edit_json(r / "meta.json", lambda d: {**d, "num_frames": True}), r / "meta.json")[1],
    "meta_list": lambda r: ((r / "meta.json").write_text("[1, 2]"), r / "meta.json")[1],
    "meta_not_utf8": lambda r: ((r / "meta.json").write_bytes(b'{"name": "\xff\xfe"}'), r / "meta.json")[1],
    "fps_text": lambda r: (_edit_json(r / "meta.json", lambda d: {**d, "fps": "fast"}), r / "meta.json")[1],
    "fx_nan": lambda r: (_edit_json(r / "intrinsics.json", lambda d: {**d, "fx": float("nan")}), r / "intrinsics.json")[1],
    "width_float": lambda r: (_edit_json(r / "intrinsics.json", lambda d: {**d, "width": 16.5}), r / "intrinsics.json")[1],
    "intrinsics_list": lambda r: ((r / "intrinsics.json").write_text("[]"), r / "intrinsics.json")[1],
    "principal_point_outside": lambda r: (_edit_json(r / "intrinsics.json", lambda d: {**d, "cx": 99.0}), r / "intrinsics.json")[1],
    "version_2": lambda r: (_edit_json(r / "meta.json", lambda d: {**d, "version": 2}), r / "meta.json")[1],
}


@pytest.mark.parametrize("name", sorted(DAMAGE))
def test_sequence_reader_applies_the_validators_checks(tiny, name):
    damaged = DAMAGE[name](tiny)
    problems = validate_sequence(tiny)  # never crashes
    assert problems and all(str(damaged) in p for p in problems), problems
    with pytest.raises(InputError) as ei:
        open_sequence(tiny)
    assert str(ei.value) == problems[0]  # the same check, the same message


def test_zero_quaternion_frame_is_skipped_when_poses_are_not_checked(tiny):
    from egograph.io.sequence import read_poses_file

    _, T = read_poses_file(_zero_quaternion(tiny), check=False)
    assert np.isnan(T[1]).all() and np.isfinite(T[0]).all()


def test_ground_truth_box_with_a_zero_quaternion_is_named(tiny):
    p = tiny / "gt" / "boxes.jsonl"
    lines = p.read_text().splitlines()
    d = json.loads(lines[1])
    d["boxes"][0]["quat_wxyz"] = [0, 0, 0, 0]
    lines[1] = json.dumps(d)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"boxes\.jsonl, frame 1: line 2: bad ground-truth box line \(box 2: "
                                         r"quat_wxyz must be 4 numbers, not all zero"):
        open_sequence(tiny).ground_truth()
    assert any("boxes.jsonl, frame 1: line 2: box 2: quaternion norm 0.000000" in x for x in validate_sequence(tiny))


def test_trajectory_readers_name_a_zero_quaternion(tmp_path):
    from egograph.io.trajectory import read_tum

    p = tmp_path / "t.txt"
    p.write_text("0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match=r"t\.txt, frame 1: line 2: quaternion is zero \(not a rotation\)"):
        read_tum(p)


@pytest.mark.parametrize("name", ["zero_quaternion", "num_frames_sixty", "meta_list", "fx_nan"])
def test_run_cli_gives_a_clear_error_and_exit_2(synth_base, tmp_path, capsys, name):
    seq = tmp_path / "seq"
    shutil.copytree(synth_base, seq)
    damaged = DAMAGE[name](seq)
    rc, _, err = _cli(["run", "-q", str(seq), "--out", str(tmp_path / "run"), "--config", str(CONFIG)], capsys)
    assert rc == 2, err
    assert err.startswith(f"egograph run: error: {damaged}") and "internal error" not in err
    assert len(err.strip().splitlines()) == 1
    rc, _, err = _cli(["validate", "-q", str(seq)], capsys)
    assert rc == 2 and str(damaged) in err and "internal error" not in err


# --------------------------------------------------------------------------- 4. ObjectMapper.add on a rejected frame


def _frames(seq_path: Path):
    seq = open_sequence(seq_path)
    return seq, [seq.frame(i) for i in range(len(seq))]


def _track_lines(results) -> list:
    return [(r.frame_index, [(t.track_id, np.round(t.box.center, 9).tolist()) for t in r.tracks]) for r in results]


@pytest.mark.parametrize("bad", ["rgb_size", "depth_size", "no_mask"])
def test_mapper_add_raises_frame_rejected_and_stays_usable(synth_base, bad):
    from dataclasses import replace

    from egograph.errors import FrameRejected
    from egograph.mapper import ObjectMapper

    seq, frames = _frames(synth_base)
    ref = ObjectMapper(seq.intrinsics, _cfg())
    want = _track_lines([r for f in frames if f.index != 2 for r in ref.add(f)] + ref.finish())

    f2 = frames[2]
    broken = {
        "rgb_size": replace(f2, rgb=f2.rgb[:-2]),
        "depth_size": replace(f2, depth=f2.depth[:, :-3]),
        "no_mask": replace(f2, mask=None),
    }[bad]
    mapper = ObjectMapper(seq.intrinsics, _cfg())
    results = []
    for f in frames:
        if f.index == 2:
            with pytest.raises(FrameRejected) as ei:
                mapper.add(broken)
            assert isinstance(ei.value, InputError) and ei.value.frame == 2 and "frame 2" in str(ei.value)
            continue
        results += mapper.add(f)
    results += mapper.finish()
    assert _track_lines(results) == want  # nothing of the rejected frame was kept


def test_mapper_skips_a_frame_the_tracker_rejects_without_losing_others(synth_base, caplog, monkeypatch):
    """With the look-ahead window one add() completes several frames; a
    tracker rejection of one of them must not lose the others' results."""
    from egograph.mapper import ObjectMapper

    seq, frames = _frames(synth_base)
    cfg = _cfg()
    cfg.motion.mode = "lookahead"
    mapper = ObjectMapper(seq.intrinsics, cfg)
    check = mapper.tracker._check

    def reject_frame_1(frame, detections):
        if int(frame.index) == 1:
            raise InputError("detection 0: points are not finite", None, 1)
        return check(frame, detections)

    monkeypatch.setattr(mapper.tracker, "_check", reject_frame_1)
    with caplog.at_level(logging.WARNING, logger="egograph"):
        done = [r.frame_index for f in frames for r in mapper.add(f)] + [r.frame_index for r in mapper.finish()]
    assert done == [0, 2, 3, 4, 5]
    assert mapper.skipped_frames == [(1, "frame 1: detection 0: points are not finite")]
    assert any("frame 1" in r.getMessage() and "skipped" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------- 5. control characters in input names


EVIL = "kitchen\x1b[2J\x1b[31m\nINFO egograph: forged line\r\u202e"


def test_printable_escapes_control_characters():
    from egograph.errors import printable

    assert printable(EVIL) == "kitchen\\x1b[2J\\x1b[31m\\nINFO egograph: forged line\\r\\u202e"
    assert printable("Küche 台所 a\\b") == "Küche 台所 a\\b"
    assert printable(printable(EVIL)) == printable(EVIL)
    e = InputError(f"'name' is {EVIL}", Path("/x/\x1b]0;t\x07"), 3)
    assert "\x1b" not in str(e) and "\n" not in str(e) and str(e).startswith("/x/\\x1b]0;t\\x07, frame 3: ")


def test_sequence_name_and_file_names_are_escaped(tiny):
    _edit_json(tiny / "meta.json", lambda d: {**d, "name": EVIL})
    seq = open_sequence(tiny)
    assert seq.name == "kitchen\\x1b[2J\\x1b[31m\\nINFO egograph: forged line\\r\\u202e"
    assert seq.meta["name"] == EVIL  # the raw value is kept
    (tiny / "rgb" / "00\x1b[31m\n.png").write_bytes(b"")
    problems = validate_sequence(tiny)
    assert len(problems) == 1 and "\x1b" not in problems[0] and "\n" not in problems[0]
    assert "00\\x1b[31m\\n.png" in problems[0]


def test_run_prints_and_logs_escaped_names(synth_base, tmp_path, capsys):
    seq = tmp_path / "seq"
    shutil.copytree(synth_base, seq)
    _edit_json(seq / "meta.json", lambda d: {**d, "name": EVIL})
    out = tmp_path / "run"
    rc, stdout, stderr = _cli(["run", str(seq), "--out", str(out), "--config", str(CONFIG),
                               "--set", "appearance.embedder=\"histhog\"", "--mode", "heuristic"], capsys)
    assert rc == 0, stderr
    for text in (stdout, stderr, (out / "log.txt").read_text()):
        assert "\x1b" not in text and "\u202e" not in text and "m\nINFO" not in text and "line\r" not in text
    assert "kitchen\\x1b[2J\\x1b[31m\\nINFO egograph: forged line\\r\\u202e" in stdout  # the summary names it
    assert not any(line.startswith("INFO egograph: forged") for line in (out / "log.txt").read_text().splitlines())
