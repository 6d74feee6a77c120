"""The `kitchen-handling` preset: many interactions at kitchen counters, next to look-alikes."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.io.sequence import Sequence
from egograph.synth import PRESETS, build, generate


@pytest.fixture(scope="module")
def plan():
    return build(PRESETS["kitchen-handling"], seed=0)


def test_at_least_eight_interactions_in_400_frames_one_at_a_time(plan):
    layout, script = plan
    assert len(script) == 400
    held = script.held
    assert len(held) >= 8
    for h in held:
        assert h.reach_start < h.grasp < h.lift_end <= h.place_start < h.release <= h.retract_end < len(script)
    # one hand: the interactions (reach to retract) never overlap
    for a, b in zip(held, held[1:]):
        assert a.retract_end < b.reach_start


def test_moves_over_the_counter_put_down_next_to_other_objects(plan):
    layout, script = plan
    arcs = [h for h in script.held if h.carry == "arc"]
    assert len(arcs) >= 5 and any(h.carry == "head" for h in script.held)
    near = 0
    for h in arcs:
        # slid over its own surface: >= min_move_m (0.15 m) away, lifted above it on the way
        assert np.linalg.norm(h.T_dest[:2, 3] - h.T_rest[:2, 3]) >= 0.15 - 1e-9
        assert h.T_dest[2, 3] == pytest.approx(h.T_rest[2, 3])
        mid = script.object_pose(h, (h.lift_end + h.place_start) // 2)
        assert mid[2, 3] == pytest.approx(h.T_rest[2, 3] + h.lift_m)
        # where it lands, the nearest object at the end of the sequence (edge to edge)
        others = [o for o in layout.objects if o.surface is not None and o.id != h.instance_id]
        final = {o.id: o.T_world for o in others}
        for g in script.held:  # moved objects end where their last put-down left them
            if g.instance_id in final:
                final[g.instance_id] = g.T_dest
        r = layout.object(h.instance_id).model.footprint_radius
        gaps = [np.linalg.norm(final[o.id][:2, 3] - h.T_dest[:2, 3]) - r - o.model.footprint_radius for o in others
                if abs(final[o.id][2, 3] - h.T_dest[2, 3]) < 0.05]
        near += int(min(gaps) < 0.1)
    assert near >= 3


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "kh"
    generate("kitchen-handling", 0, out, size=(96, 72), points_per_frame=50, progress=False)
    return out


def test_held_objects_move_only_while_held(small):
    gt = Sequence(small).ground_truth()
    assert len(gt.interactions) >= 8
    spans: dict[int, list[tuple[int, int]]] = {}
    for it in gt.interactions:
        spans.setdefault(it.instance_id, []).append((it.start_frame, it.end_frame))
    dyn = {i for i, inst in gt.instances.items() if inst.motion_type == "dynamic"}
    assert dyn == set(spans)
    for iid in gt.instances:
        c = np.stack([fr.boxes[iid].center for fr in gt.frames])
        moved = np.nonzero(np.any(np.diff(c, axis=0) != 0, axis=1))[0] + 1  # frame k differs from k - 1
        if iid not in spans:
            assert len(moved) == 0, iid
            continue
        inside = np.zeros(len(moved), bool)
        for s, e in spans[iid]:
            inside |= (moved > s) & (moved <= e)
        assert inside.all(), (iid, moved[~inside])
