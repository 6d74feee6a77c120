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
