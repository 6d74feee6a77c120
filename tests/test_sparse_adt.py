"""Acceptance on the real ADT sample (issue #9): the geometric lifter, run on
the RGB frames with GT masks as prompts and a few thousand random depth pixels
as a stand-in for SLAM points, puts box centres within 10 cm of GT for most
clearly visible objects. "Clearly visible" is decided from the image alone,
before any box is lifted: the object's mask has >= 2000 px, its 2D box is not
cut by the image border (4 px margin), and the object has a GT box. Every such
object counts, furniture seen from one face included (the lifter's amodal
depth completion gives those their hidden depth); small (largest GT side
<= 0.5 m) and large objects are printed separately."""

from __future__ import annotations

import numpy as np
from io_fixtures import adt_converted  # noqa: F401  (fixture)

from egograph.io.sequence import open_sequence
from egograph.sparse.config import SparseConfig, resolve_up
from egograph.sparse.lifting import GeometricBoxLifter
from egograph.sparse.segment import mask_prompts, near_border


def sample_depth_points(depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, n: int, rng) -> np.ndarray:
    """``n`` random valid depth pixels back-projected to the world (Eq. 3)."""
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    pick = rng.choice(len(u), size=min(n, len(u)), replace=False)
    z = depth[v[pick], u[pick]].astype(np.float64)
    Pc = np.stack([(u[pick] - K[0, 2]) / K[0, 0] * z, (v[pick] - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return Pc @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


def test_adt_sparse_lifter_centres_within_10cm(adt_converted):
    root, _ = adt_converted
    seq = open_sequence(root)
    gt = seq.ground_truth()
    up = resolve_up("auto", seq.meta)
    assert np.allclose(up, [0, 1, 0])  # ADT's scene frame: gravity along -y
    lifter = GeometricBoxLifter(SparseConfig(), up)
    rng = np.random.default_rng(0)
    errs, small = [], []
    for f in seq:
        P = sample_depth_points(f.depth, seq.intrinsics.K, f.T_world_camera, 4000, rng)
        pr = mask_prompts(f.mask, 2000)  # clearly visible: >= 2000 px ...
        g = gt.frame(f.index)
        keep = ~near_border(pr.boxes, seq.intrinsics.width, seq.intrinsics.height, 4) & np.isin(pr.ids, list(g.boxes))
        pr = pr.subset(keep)  # ... not cut by the image border, in GT
        out = lifter.lift(f.rgb, seq.intrinsics, f.T_world_camera, P, pr.boxes, pr.crops(f.mask))
        for iid, lb in zip(pr.ids, out):
            gb = g.boxes[int(iid)]
            errs.append(np.inf if lb is None else float(np.linalg.norm(lb.box.center - gb.center)))
            small.append(float(np.max(gb.extent)) <= 0.5)
    errs, small = np.array(errs), np.array(small)

    def figure(sel: np.ndarray) -> str:
        e = errs[sel]
        return f"{int(np.sum(e <= 0.10))}/{len(e)} = {np.mean(e <= 0.10):.1%} within 10 cm, median {np.median(e) * 100:.1f} cm"

    print(f"ADT sparse lifter, {len(errs)} clearly visible objects (>= 2000 px, off the border) over {len(seq)} frames: "
          f"all {figure(np.ones(len(errs), bool))}; small (largest side <= 0.5 m) {figure(small)}; "
          f"large {figure(~small)}")
    assert len(errs) >= 20 and small.sum() >= 6 and (~small).sum() >= 6
    assert np.mean(errs <= 0.10) > 0.5  # "most" of ALL clearly visible objects
