"""Motion scoring never depends on input mask ids persisting across frames (issue 15).

The unit tests pin the linking rules of ``egograph/frontend/mask_links.py``; the end-to-end
test runs the tiny sequence once with its ground-truth ids and once with fresh random ids
in every frame and requires the same map and the same motion flags.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from egograph.config import load_config
from egograph.frontend.mask_links import (
    link_by_centroids,
    link_masks,
    map_ids,
    reference_tables,
    relabel_to_reference,
    track_label,
)


def test_link_masks_is_mutual_majority_and_one_to_one():
    # 6 points of mask 7 go to mask 70, 2 of them slipped to mask 80; mask 9's 4 points go to 90
    prev = np.array([7, 7, 7, 7, 7, 7, 7, 7, 9, 9, 9, 9, 0, 5])
    nxt = np.array([70, 70, 70, 70, 70, 70, 80, 80, 90, 90, 90, 90, 70, 0])
    next_ids, prev_ids = link_masks(prev, nxt)
    assert next_ids.tolist() == [70, 90] and prev_ids.tolist() == [7, 9]  # 80 is nobody's majority


def test_link_masks_needs_both_directions():
    # mask 1's points all land on 10, but 10 holds more points that came from mask 2: 10 continues 2
    prev = np.array([1, 1, 2, 2, 2])
    nxt = np.array([10, 10, 10, 10, 10])
    assert [a.tolist() for a in link_masks(prev, nxt)] == [[10], [2]]
    assert [a.tolist() for a in link_masks(np.zeros(3), np.zeros(3))] == [[], []]
    with pytest.raises(ValueError, match="differ"):
        link_masks(np.zeros(3), np.zeros(4))


def test_map_ids_leaves_unknown_and_background_at_zero():
    keys, vals = np.array([2, 5, 9]), np.array([20, 50, 90])
    assert map_ids(np.array([0, 2, 3, 9, 11]), keys, vals).tolist() == [0, 20, 0, 90, 0]


def _window(L=6, K=40, seed=0):
    """K points on 4 masks over L frames, a few points lost and re-seeded, some slipping."""
    rng = np.random.default_rng(seed)
    own = np.repeat(np.arange(1, 5), K // 4)[None, :].repeat(L, axis=0)
    own[rng.random(own.shape) < 0.1] = 0  # not tracked / off the masks at some frames
    slip = rng.random(own.shape) < 0.05
    own[slip] = rng.integers(1, 5, slip.sum())
    return own


def test_relabelling_every_frame_gives_the_reference_ids_back():
    O = _window()
    rng = np.random.default_rng(1)
    perm = np.zeros_like(O)
    for j in range(len(O)):  # fresh ids in every frame
        lut = np.concatenate([[0], rng.choice(np.arange(100, 1000), 4, replace=False)])
        perm[j] = lut[O[j]]
    for ref in (0, 3, len(O) - 1):
        R = relabel_to_reference(perm, ref)
        # in the reference's ids, every frame says what the persistent ids say
        same = relabel_to_reference(O, ref)
        lut_ref = {int(a): int(b) for a, b in zip(O[ref], perm[ref]) if a}
        expect = np.vectorize(lambda v: lut_ref.get(int(v), 0))(same)
        np.testing.assert_array_equal(R, expect)


def test_track_labels_bridge_a_step_no_point_survives():
    # frames 0-1 share chains; frame 2 is re-seeded entirely (a fast head turn): no chain links it,
    # but the tracker labelled frames 0 and 1, and frame 1's mask continues by its centroid
    ids = [np.arange(0, 10), np.arange(0, 10), np.arange(100, 110)]
    own = [np.full(10, track_label(4)), np.full(10, track_label(4)), np.full(10, 33)]
    P = [np.zeros((10, 3)), np.full((10, 3), 0.02), np.full((10, 3), 0.05)]
    off = reference_tables([(i, o, None) for i, o in zip(ids, own)], ref=2)
    assert len(off[1][0]) == 0 and len(off[0][0]) == 0  # votes alone cannot link
    on = reference_tables([(i, o, p) for i, o, p in zip(ids, own, P)], ref=2, link_max_m=0.1)
    assert on[1][0].tolist() == [track_label(4)] and on[1][1].tolist() == [33]
    assert on[0][0].tolist() == [track_label(4)] and on[0][1].tolist() == [33]  # the same track: no vote needed


def test_track_labels_link_frames_whose_chains_died_in_between():
    # frame 0 and frame 2 carry the same track label; frame 1 lost every chain of it
    ids = [np.arange(5), np.arange(50, 55), np.arange(5)]
    own = [np.full(5, track_label(7)), np.zeros(5, np.int64), np.full(5, 12)]
    frames = [(i, o, None) for i, o in zip(ids, own)]
    tables = reference_tables(frames, ref=2)
    assert tables[0][0].tolist() == [track_label(7)] and tables[0][1].tolist() == [12]


def test_centroid_links_are_mutual_nearest_within_the_radius():
    a, b = link_by_centroids(np.array([1, 2]), np.array([[0, 0, 0], [1, 0, 0.0]]),
                             np.array([10, 20, 30]), np.array([[0.05, 0, 0], [1.5, 0, 0], [0.9, 0, 0]]), 0.2)
    assert a.tolist() == [1, 2] and b.tolist() == [10, 30]
    a, _ = link_by_centroids(np.array([1]), np.zeros((1, 3)), np.array([10]), np.full((1, 3), 0.5), 0.2)
    assert len(a) == 0


def test_reference_frame_out_of_range():
    with pytest.raises(ValueError, match="outside"):
        reference_tables([(np.arange(2), np.ones(2, np.int64), None)], ref=3)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from egograph.synth.generate import generate

    out = tmp_path_factory.mktemp("links") / "tiny"
    generate("tiny", 3, out)
    return out


def _run(seq_path, relabel: bool):
    from egograph.io.sequence import Sequence
    from egograph.mapper import ObjectMapper

    seq = Sequence(seq_path)
    cfg = load_config("configs/dense.toml")
    cfg.appearance.embedder = "histhog"
    mapper = ObjectMapper(seq.intrinsics, cfg, mode="heuristic")
    rng = np.random.default_rng(11)
    moving, back = set(), {}
    step = mapper.step

    def spy(frame, dets, timings=None, backend_update=None):
        moving.update((frame.index, back[frame.index].get(d.mask_id, d.mask_id)) for d in dets if d.moving)
        return step(frame, dets, timings, backend_update)

    mapper.step = spy
    for f in seq:
        ids = np.unique(f.mask)
        ids = ids[ids != 0]
        new = rng.choice(np.arange(1, 30000), len(ids), replace=False) if relabel else ids
        lut = np.zeros(int(f.mask.max()) + 1, np.int64)
        lut[ids] = new
        back[f.index] = dict(zip(new.tolist(), ids.tolist()))
        mapper.add(dataclasses.replace(f, mask=lut[f.mask].astype(f.mask.dtype)))
    mapper.finish()
    boxes = [(t.track_id, np.round(t.box.center, 9).tolist(), t.moving) for t in mapper.objects()]
    return moving, boxes


def test_fresh_ids_in_every_frame_give_the_same_map_and_motion(tiny):
    moving_gt, boxes_gt = _run(tiny, relabel=False)
    moving_pf, boxes_pf = _run(tiny, relabel=True)
    assert moving_gt, "the tiny sequence has a moved object: some detections must be flagged moving"
    assert moving_pf == moving_gt
    assert boxes_pf == boxes_gt


def test_pair_votes_equal_unique_over_rows():
    from egograph.frontend.mask_links import _pair_votes

    rng = np.random.default_rng(3)
    for K in (1, 7, 500):
        a = rng.choice(np.array([-9, -1, 3, 5, 2**62, -(2**62)], np.int64), K)
        b = rng.choice(np.array([-4, 1, 8, 2**61 + 7], np.int64), K)
        want, votes = np.unique(np.stack([a, b], axis=1), axis=0, return_counts=True)
        got, got_votes = _pair_votes(a, b)
        assert got.dtype == np.int64 and np.array_equal(got, want) and np.array_equal(got_votes, votes)
