"""Bad input: the reader raises one clear InputError naming file and frame;
validate_sequence lists every problem of a folder at once."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from io_fixtures import TINY_N, tiny, tiny_base, tiny_mask  # noqa: F401  (fixtures)

from egograph.errors import InputError
from egograph.io.sequence import open_sequence
from egograph.io.validate import validate_sequence


def _set_pose_line(root, frame: int, text: str) -> None:
    p = root / "poses.txt"
    lines = p.read_text().splitlines()
    lines[1 + frame] = text  # line 1 is the header comment
    p.write_text("\n".join(lines) + "\n")


def _truncate(p) -> None:
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])


def test_valid_tiny_sequence_has_no_problems(tiny_base):
    assert validate_sequence(tiny_base) == []
    seq = open_sequence(tiny_base)
    f = seq.frame(2)
    np.testing.assert_array_equal(f.mask, tiny_mask(2))
    assert f.depth[0, 0] == pytest.approx(1.5) and f.points_world.shape == (5, 3)


def _reader_and_validator_say(root, frame: int, msg: str) -> None:
    """Reading ``frame`` raises exactly ``msg``, and the validator lists ``msg`` and nothing else."""
    with pytest.raises(InputError) as ei:
        open_sequence(root).frame(frame)
    assert str(ei.value) == msg
    assert validate_sequence(root) == [msg]


def test_missing_file(tiny):
    (tiny / "rgb" / "000001.png").unlink()
    _reader_and_validator_say(tiny, 1, f"{tiny / 'rgb' / '000001.png'}, frame 1: file is missing")


def test_wrong_image_size(tiny):
    cv2.imwrite(str(tiny / "depth" / "000002.png"), np.zeros((10, 10), np.uint16))
    _reader_and_validator_say(
        tiny, 2, f"{tiny / 'depth' / '000002.png'}, frame 2: image is 10x10 but intrinsics.json says 16x12"
    )


def test_non_monotonic_timestamps(tiny):
    _set_pose_line(tiny, 2, "0.100000000 0.2 0 0 0 0 0 1")
    with pytest.raises(InputError, match=r"poses\.txt, frame 2: line 4: timestamp 0\.100000000 is not after"):
        open_sequence(tiny)
    problems = validate_sequence(tiny)
    assert any("poses.txt, frame 2: line 4: timestamp" in p for p in problems)
    # boxes.jsonl still says 0.2 s for frame 2: reported as a disagreement too
    assert any("boxes.jsonl, frame 2" in p and "differs from poses.txt" in p for p in problems)


def test_non_orthonormal_rotation(tiny):
    _set_pose_line(tiny, 1, "0.100000000 0.1 0 0 0 0 0.5 0.5")
    with pytest.raises(InputError, match=r"poses\.txt, frame 1: line 3: quaternion norm 0\.707107 is not 1 \(rotation not orthonormal\)"):
        open_sequence(tiny)
    assert validate_sequence(tiny) == [
        f"{tiny / 'poses.txt'}, frame 1: line 3: quaternion norm 0.707107 is not 1 (rotation not orthonormal)"
    ]


def test_nan_pose(tiny):
    _set_pose_line(tiny, 0, "0.000000000 nan 0 0 0 0 0 1")
    with pytest.raises(InputError, match=r"poses\.txt, frame 0: line 2: pose has non-finite values"):
        open_sequence(tiny)
    assert len(validate_sequence(tiny)) == 1


def test_truncated_png(tiny):
    _truncate(tiny / "masks" / "000000.png")
    _reader_and_validator_say(
        tiny, 0, f"{tiny / 'masks' / '000000.png'}, frame 0: cannot decode image (corrupt or truncated file)"
    )


def test_mask_id_not_in_instances_and_visible_mismatch(tiny):
    m = tiny_mask(1)
    m[0, 2] = 7  # one of instance 1's 48 pixels
    cv2.imwrite(str(tiny / "masks" / "000001.png"), m)
    unknown = f"{tiny / 'masks' / '000001.png'}, frame 1: 1 mask id(s) not in gt/instances.json (nor gt/mask_id_map.json): [7]"
    assert validate_sequence(tiny) == [unknown]
    problems = validate_sequence(tiny, strict_visible=True)
    assert len(problems) == 2
    assert problems[0] == unknown
    assert problems[1] == (
        f"{tiny / 'masks' / '000001.png'}, frame 1: pixel counts of 2 id(s) differ from gt/boxes.jsonl "
        "'visible' (e.g. id 1: mask 47, boxes.jsonl 48)"
    )


def test_every_problem_is_listed_at_once(tiny):
    (tiny / "rgb" / "000001.png").unlink()
    cv2.imwrite(str(tiny / "depth" / "000002.png"), np.zeros((10, 10), np.uint16))
    _set_pose_line(tiny, 1, "0.100000000 0.1 0 0 0 0 0.5 0.5")
    _truncate(tiny / "masks_pred" / "000000.png")
    cv2.imwrite(str(tiny / "hands" / "000002.png"), np.zeros((12, 16, 3), np.uint8))
    np.save(tiny / "points" / "000001.npy", np.zeros((4, 2), np.float32))
    cv2.imwrite(str(tiny / "rgb" / "000009.png"), np.zeros((12, 16, 3), np.uint8))
    (tiny / "gt" / "instances.json").write_text(json.dumps([{"id": 1, "name": "box"}, {"id": 1, "name": "dup"}]))
    problems = validate_sequence(tiny)
    expected = [
        ("poses.txt", 1, "quaternion norm"),
        ("rgb/000001.png", 1, "file is missing"),
        ("depth/000002.png", 2, "image is 10x10"),
        ("masks_pred/000000.png", 0, "cannot decode image"),
        ("hands/000002.png", 2, "hand mask must be a single-channel uint8 PNG"),
        ("points/000001.npy", 1, "sparse points must be a numeric (N, 3) array"),
        ("rgb/000009.png", 9, "file beyond the last frame"),
        ("gt/instances.json", None, "entry 1: duplicate id 1"),
        ("masks/000000.png", 0, "mask id(s) not in gt/instances.json (nor gt/mask_id_map.json): [2]"),
    ]
    for name, frame, text in expected:
        where = f"{tiny / name}" + (f", frame {frame}" if frame is not None else "")
        assert any(p.startswith(where + ":") and text in p for p in problems), (name, problems)
    # instance 2 is unknown in every frame's mask: 3 lines; box id 2 in boxes.jsonl frame 0 (written once)
    assert sum("(nor gt/mask_id_map.json): [2]" in p for p in problems) == TINY_N
    assert any("boxes.jsonl, frame 0" in p and "box id 2 is not in gt/instances.json" in p for p in problems)


def test_mask_id_map_makes_fragment_ids_known(tiny):
    m = tiny_mask(0)
    m[4:7, 8:9] = 1001  # a fragment of instance 2 with a fresh id
    cv2.imwrite(str(tiny / "masks" / "000000.png"), m)
    (tiny / "gt" / "mask_id_map.json").write_text(json.dumps({"1001": 2}))
    assert validate_sequence(tiny) == []
    (tiny / "gt" / "mask_id_map.json").write_text(json.dumps({"1001": 9}))
    assert validate_sequence(tiny) == [
        f"{tiny / 'gt' / 'mask_id_map.json'}: maps mask ids to 1 id(s) not in gt/instances.json: [9]"
    ]
    (tiny / "gt" / "mask_id_map.json").write_text("[1, 2]")
    problems = validate_sequence(tiny)
    assert problems[0].startswith(f"{tiny / 'gt' / 'mask_id_map.json'}: bad mask id map")


def test_meta_and_intrinsics_problems(tiny):
    meta = json.loads((tiny / "meta.json").read_text())
    meta["num_frames"] = 5
    (tiny / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="meta.json says 5 frames but poses.txt has 3"):
        open_sequence(tiny)
    (tiny / "intrinsics.json").write_text(json.dumps({"fx": -1, "fy": 20, "cx": 7.5, "cy": 5.5, "width": 16, "height": 12}))
    problems = validate_sequence(tiny)
    assert f"{tiny / 'poses.txt'}: has 3 poses but meta.json says num_frames = 5" in problems
    assert any(p.startswith(f"{tiny / 'intrinsics.json'}: fx and fy must be positive") for p in problems)
    # frames 3 and 4 are announced by meta.json but missing
    assert f"{tiny / 'rgb' / '000004.png'}, frame 4: file is missing" in problems


def test_bad_gt_lines(tiny):
    p = tiny / "gt" / "boxes.jsonl"
    lines = p.read_text().splitlines()
    lines[1] = lines[1][:20]
    p.write_text("\n".join(lines) + "\n")
    problems = validate_sequence(tiny)
    assert len(problems) == 1 and problems[0].startswith(f"{p}, frame 1: line 2: not valid JSON")
    with pytest.raises(InputError, match=r"boxes\.jsonl, frame 1: line 2: bad ground-truth box line"):
        open_sequence(tiny).ground_truth()


def test_not_a_sequence(tmp_path):
    assert validate_sequence(tmp_path / "nope") == [f"{tmp_path / 'nope'}: sequence folder does not exist"]
    problems = validate_sequence(tmp_path)
    assert f"{tmp_path / 'meta.json'}: file is missing" in problems
    assert f"{tmp_path / 'poses.txt'}: file is missing" in problems
