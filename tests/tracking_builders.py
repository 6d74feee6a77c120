"""Hand-made scenes for the tracker tests: voxel-cell point sets, detections, frames."""

import numpy as np

from egograph.frontend.boxes import box_pca
from egograph.observations import Detection
from egograph.types import CameraIntrinsics, Frame

V = 0.01  # metres per cell
K = CameraIntrinsics(100.0, 100.0, 50.0, 50.0, 100, 100)


def shell(lo, hi):
    """Integer cells on the surface of the cell box [lo, hi] (inclusive)."""
    r = [np.arange(lo[a], hi[a] + 1) for a in range(3)]
    g = np.stack(np.meshgrid(*r, indexing="ij"), -1).reshape(-1, 3)
    return g[np.any((g == np.asarray(lo)) | (g == np.asarray(hi)), axis=1)]


def pts(cells):
    """Cell centres in metres."""
    return (np.asarray(cells, dtype=np.float64) + 0.5) * V


def det(mask_id, P, emb=None, moving=False, box=None):
    """A detection of the points P (world), boxed by BOX_PCA unless ``box`` is given."""
    return Detection(
        mask_id=mask_id,
        pixel_count=3 * len(P),
        bbox_2d=(0, 0, 10, 10),
        points=np.asarray(P, dtype=np.float64),
        box=box if box is not None else box_pca(P),
        embedding=emb,
        moving=moving,
    )


def frame(i, cam=(0.0, 0.0, -2.0)):
    """Frame i seen from a camera at ``cam`` (no images needed by the tracker)."""
    T = np.eye(4)
    T[:3, 3] = cam
    return Frame(i, 1000 * i, np.zeros((2, 2, 3), np.uint8), T, K)


def random_object_pairs(rng, n: int, n_points: int):
    """``n`` random oriented objects ``(box, SampledCloud, embedding)`` and, for each,
    a detection of it: the box jittered by 5 cm with sides within +-20 %, every other
    point, a noisy embedding. For the association tests' scenes."""
    from scipy.spatial.transform import Rotation

    from egograph.tracking.chamfer import SampledCloud
    from egograph.types import OrientedBox

    objs_t, objs_d = [], []
    for _ in range(n):
        c = rng.uniform(-1.5, 1.5, 3)
        e = rng.uniform(0.05, 0.6, 3)
        R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        P = c + (rng.uniform(-0.5, 0.5, (n_points, 3)) * e) @ R.T
        emb = rng.normal(size=8)
        objs_t.append((OrientedBox(c, R, e), SampledCloud(P, 64), emb))
        jit = rng.normal(scale=0.05, size=3)
        objs_d.append((OrientedBox(c + jit, R, e * rng.uniform(0.8, 1.2, 3)),
                       SampledCloud(P[::2] + jit, 64), emb + rng.normal(scale=0.5, size=8)))
    return objs_t, objs_d
