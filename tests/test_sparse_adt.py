"""Acceptance on the real ADT sample: the geometric lifter, run on the RGB
frames with GT masks as prompts and a few thousand random depth pixels as a
stand-in for SLAM points, puts box centres within 10 cm of GT for most
clearly visible objects: >= 2000 px, not cut by the border, and small enough
(largest side <= 0.5 m) that the visible surface pins the centre. Furniture seen
from one face (a cabinet's front) has its centre ~half its hidden depth behind
the surface; a geometric lifter has no prior for that depth (BoxerNet learns
one), so those are printed but not asserted."""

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
        pr = pr.subset(keep)  # ... and not cut by the image border
        out = lifter.lift(f.rgb, seq.intrinsics, f.T_world_camera, P, pr.boxes, pr.crops(f.mask))
        for iid, lb in zip(pr.ids, out):
            gb = g.boxes[int(iid)]
            errs.append(np.inf if lb is None else float(np.linalg.norm(lb.box.center - gb.center)))
            small.append(float(np.max(gb.extent)) <= 0.5)
    errs, small = np.array(errs), np.array(small)
    frac = float(np.mean(errs[small] <= 0.10))
    print(f"ADT sparse lifter: {small.sum()} clearly visible objects (of {len(errs)} >= 2000 px off the border) "
          f"over {len(seq)} frames: {frac:.1%} with the box centre within 10 cm of GT, median "
          f"{np.median(errs[small]) * 100:.1f} cm; all {len(errs)}: {np.mean(errs <= 0.10):.1%} within 10 cm, "
          f"median {np.median(errs) * 100:.1f} cm")
    assert small.sum() >= 6
    assert frac > 0.5  # "most"
