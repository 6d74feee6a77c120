"""Fixtures of the data-in tests (``tests/test_io_*.py``).

- ``adt_converted``: the real ADT sample converted once per session (seconds).
- ``adt_memory``: the same frames as the converter produces them in memory.
- :func:`write_tiny_sequence`: a hand-made valid 3-frame sequence (16x12), the
  base of the bad-input tests; ``tiny_base`` is it written once per test
  module, ``tiny`` a fresh copy of it per test (to damage).

Import the fixtures into a test module with ``from io_fixtures import ...``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from egograph.geometry import make_pose
from egograph.io.sequence import SequenceWriter
from egograph.types import CameraIntrinsics, Frame, GroundTruthFrame, Instance, OrientedBox

DATA = Path(__file__).resolve().parent / "data"
ADT = DATA / "adt_sample"
MPS = DATA / "aria_mps_sample"


@pytest.fixture(scope="session")
def adt_converted(tmp_path_factory):
    """(folder, ConvertReport) of the ADT sample converted with the defaults."""
    from egograph.io.adt import convert_adt

    out = tmp_path_factory.mktemp("adt") / "seq"
    report = convert_adt(ADT, out, progress=False)
    return out, report


@pytest.fixture(scope="session")
def adt_memory():
    """(AdtSequence, [(Frame, GroundTruthFrame), ...]) of the ADT sample, in memory."""
    from egograph.io.adt import AdtSequence

    seq = AdtSequence(ADT)
    return seq, [seq.frame(i) for i in range(len(seq))]


TINY_K = CameraIntrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=16, height=12)
TINY_N = 3


def tiny_mask(i: int) -> np.ndarray:
    """Instance 1 fills columns 2..5 (48 px), instance 2 a 3x3 block that
    slides one column right per frame (9 px)."""
    m = np.zeros((12, 16), np.uint16)
    m[:, 2:6] = 1
    m[4:7, 8 + i : 11 + i] = 2
    return m


def write_tiny_sequence(root: Path) -> Path:
    """A valid sequence of every folder kind: 3 frames, 16x12, instances 1 and 2,
    camera sliding 0.1 m along +x per frame, timestamps 0, 0.1, 0.2 s."""
    rng = np.random.default_rng(7)
    with SequenceWriter(root, TINY_K, name="tiny", fps=10.0, source="test") as w:
        w.write_instances([Instance(1, "box", "box"), Instance(2, "cup", "cup", "dynamic")])
        for i in range(TINY_N):
            mask = tiny_mask(i)
            frame = Frame(
                index=i,
                timestamp_ns=i * 100_000_000,
                rgb=rng.integers(0, 256, (12, 16, 3), dtype=np.uint8),
                T_world_camera=make_pose(np.eye(3), np.array([0.1 * i, 0.0, 0.0])),
                intrinsics=TINY_K,
                depth=np.full((12, 16), 1.5, np.float32),
                mask=mask.astype(np.int32),
                hand_mask=np.zeros((12, 16), np.uint8),
                points_world=rng.normal(size=(5, 3)).astype(np.float32),
            )
            boxes = {
                1: OrientedBox(np.array([0.0, 0.0, 1.5]), np.eye(3), np.array([0.3, 0.9, 0.1])),
                2: OrientedBox(np.array([0.1 * i, 0.0, 1.5]), np.eye(3), np.array([0.1, 0.1, 0.1])),
            }
            visible = {1: 48, 2: 9}
            w.write_frame(frame, gt=GroundTruthFrame(i, frame.timestamp_ns, boxes, visible), pred_mask=mask.astype(np.int32))
    return root


@pytest.fixture(scope="module")
def tiny_base(tmp_path_factory):
    """:func:`write_tiny_sequence`, written once per test module (do not modify it)."""
    return write_tiny_sequence(tmp_path_factory.mktemp("tiny") / "base")


@pytest.fixture
def tiny(tiny_base, tmp_path):
    """A copy of ``tiny_base`` of this test's own, to damage."""
    root = tmp_path / "seq"
    shutil.copytree(tiny_base, root)
    return root
