"""FrontEnd orchestration: detections, ordering, timings, id relabelling, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from egograph.config import Config, MotionConfig
from egograph.errors import InputError
from egograph.frontend.appearance import HistHogEmbedder
from egograph.frontend.frontend import STAGES, FrontEnd
from egograph.frontend.motion_eval import gt_moving_flags, motion_pr
from egograph.types import GroundTruthFrame, OrientedBox

from test_frontend_scene import INTR, Plane, render, texture


def _planes():
    return [
        Plane(1, 0.9, -1.0, 1.0, -1.0, 1.0, texture(1)),
        Plane(2, 0.6, -0.15, 0.15, -0.12, 0.12, texture(2), velocity=(0.02, 0.0)),
        Plane(3, 0.7, -0.4, -0.28, 0.05, 0.15, texture(3)),  # left: the card moves away from it
    ]


def _cfg(mode="causal") -> Config:
    cfg = Config()
    cfg.motion = MotionConfig(mode=mode, grid_size=30, lk_win_size=11, lk_max_level=2)
    cfg.appearance = dataclasses.replace(cfg.appearance, embedder="histhog")
    return cfg


def _frames(n=12, relabel=None):
    planes = _planes()
    for t in range(n):
        f = render(planes, np.array([0.005, 0.0, 0.0]) * t, t)
        if relabel is not None:
            lut = np.zeros(4, np.int32)
            for a, b in relabel.items():
                lut[a] = b
            f.mask = lut[f.mask]
        yield f


@pytest.mark.parametrize("mode", ["causal", "lookahead"])
def test_frontend_yields_every_frame_in_order_with_timings(mode):
    fe = FrontEnd(_cfg(mode), INTR, embedder=HistHogEmbedder())
    seen = []
    for frame, dets in fe.process(_frames()):
        seen.append(frame.index)
        assert set(fe.last_timings_ms) == set(STAGES) | {"total"}
        assert all(v >= 0 for v in fe.last_timings_ms.values())
        assert set(fe.last_cpu_ms) == set(STAGES) | {"total"}  # the same stages in CPU time
        assert all(v >= 0 for v in fe.last_cpu_ms.values())
        assert np.isclose(fe.last_cpu_ms["total"], sum(fe.last_cpu_ms[s] for s in STAGES))
        by_id = {d.mask_id: d for d in dets}
        assert set(by_id) == {1, 2, 3}
        wall, card = by_id[1], by_id[2]
        assert wall.touches_border and not card.touches_border
        assert card.embedding.shape == (HistHogEmbedder().dim,)
        # the card: 0.3 x 0.24 m at 0.6 m depth, moving +x 0.02 m per frame from x0 = -0.15
        np.testing.assert_allclose(card.box.center, [0.02 * frame.index, 0.0, 0.6], atol=0.01)
        np.testing.assert_allclose(np.sort(card.box.extent)[::-1][:2], [0.3, 0.24], atol=0.02)
        if (mode == "causal" and frame.index >= 10) or (mode == "lookahead" and frame.index <= 1):
            assert card.moving and abs(card.motion_score - 0.2) < 0.02
            assert not wall.moving and not by_id[3].moving
    assert seen == list(range(12))


def test_relabelled_masks_give_identical_detections():
    perm = {1: 907, 2: 33, 3: 5}
    fe_a = FrontEnd(_cfg(), INTR, embedder=HistHogEmbedder())
    fe_b = FrontEnd(_cfg(), INTR, embedder=HistHogEmbedder())
    for (fa, da), (fb, db) in zip(fe_a.process(_frames(10)), fe_b.process(_frames(10, perm))):
        assert fa.index == fb.index
        ma = {perm[d.mask_id]: d for d in da}
        mb = {d.mask_id: d for d in db}
        assert set(ma) == set(mb)
        for k, a in ma.items():
            b = mb[k]
            np.testing.assert_array_equal(a.points, b.points)
            np.testing.assert_array_equal(a.box.center, b.box.center)
            np.testing.assert_array_equal(a.box.rotation, b.box.rotation)
            np.testing.assert_array_equal(a.box.extent, b.box.extent)
            np.testing.assert_array_equal(a.embedding, b.embedding)
            assert (a.pixel_count, a.bbox_2d, a.moving, a.touches_border) == (b.pixel_count, b.bbox_2d, b.moving, b.touches_border)
            assert a.motion_score == b.motion_score and a.direction_score == b.direction_score


def test_bad_frames_raise_input_errors_naming_source_and_frame():
    fe = FrontEnd(_cfg(), INTR, embedder=HistHogEmbedder(), source="seqs/demo")
    frames = list(_frames(3))
    frames[1].depth = frames[1].depth[:, :-1]
    with pytest.raises(InputError, match="depth has shape") as e:
        list(fe.process(frames))
    assert "seqs/demo" in str(e.value) and "frame 1" in str(e.value)
    frames = list(_frames(2))
    frames[1].T_world_camera = frames[1].T_world_camera.copy()
    frames[1].T_world_camera[0, 0] = 2.0
    with pytest.raises(InputError, match="camera pose: rotation is not orthonormal"):
        list(fe.process(frames))
    frames = list(_frames(2))
    frames[0].mask = None
    with pytest.raises(InputError, match="frame 0: frame has no mask"):
        list(fe.process(frames))


def test_motion_pr_hand_computed():
    def gtf(t, x, visible=True):
        return GroundTruthFrame(t, t, {7: OrientedBox(np.array([x, 0.0, 0.0]), np.eye(3), np.ones(3))},
                                {7: 100} if visible else {})
    # object 7 is still for 3 frames, then moves 1/16 m per frame (exact in binary)
    xs = [0.0, 0.0, 0.0, 0.0625, 0.125, 0.1875, 0.25]
    frames = [gtf(t, x, visible=(t != 5)) for t, x in enumerate(xs)]
    flags = gt_moving_flags(frames, window=2, threshold_m=0.125)
    # farthest within the next 2 frames: t=0: 0, t=1: 1/16, t=2..4: 1/8, t=6: none
    assert flags == {(0, 7): False, (1, 7): False, (2, 7): True, (3, 7): True, (4, 7): True, (6, 7): False}
    pred = {(1, 7): True, (2, 7): True, (3, 7): True, (5, 7): True}  # (5, 7) is not visible: ignored
    r = motion_pr(pred, frames, window=2, threshold_m=0.125)
    assert (r.tp, r.fp, r.fn, r.num_pairs, r.num_gt_moving) == (2, 1, 1, 6, 3)
    assert np.isclose(r.precision, 2 / 3) and np.isclose(r.recall, 2 / 3)
