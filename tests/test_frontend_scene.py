"""A tiny exact renderer of textured fronto-parallel planes, for front-end tests
(known depth, masks and poses), plus checks of the renderer itself."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from egograph.geometry import make_pose
from egograph.types import CameraIntrinsics, Frame

INTR = CameraIntrinsics(fx=120.0, fy=120.0, cx=79.5, cy=59.5, width=160, height=120)


def texture(seed: int, size: int = 512) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = (rng.random((size, size, 3)) * 255).astype(np.uint8)
    return cv2.GaussianBlur(t, (0, 0), 2.0)


@dataclass
class Plane:
    """A textured rectangle at world depth ``z`` spanning ``[x0, x1] x [y0, y1]``
    (world metres) at frame 0, moving by ``velocity`` (m/frame, in x and y)."""

    mask_id: int
    z: float
    x0: float
    x1: float
    y0: float
    y1: float
    tex: np.ndarray
    velocity: tuple[float, float] = (0.0, 0.0)
    px_per_m: float = 400.0


def render(planes: list[Plane], cam_xyz: np.ndarray, t: int, intr: CameraIntrinsics = INTR) -> Frame:
    """Frame ``t``: camera at ``cam_xyz`` looking along +z (no rotation)."""
    W, H = intr.width, intr.height
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    depth = np.full((H, W), np.inf, np.float32)
    mask = np.zeros((H, W), np.int32)
    rgb = np.zeros((H, W, 3), np.uint8)
    for p in planes:
        zc = p.z - cam_xyz[2]
        X = cam_xyz[0] + (u - intr.cx) / intr.fx * zc
        Y = cam_xyz[1] + (v - intr.cy) / intr.fy * zc
        ox, oy = p.x0 + p.velocity[0] * t, p.y0 + p.velocity[1] * t
        inside = (X >= ox) & (X < ox + (p.x1 - p.x0)) & (Y >= oy) & (Y < oy + (p.y1 - p.y0))
        front = inside & (zc < depth)
        mx = ((X - ox) * p.px_per_m).astype(np.float32)
        my = ((Y - oy) * p.px_per_m).astype(np.float32)
        col = cv2.remap(p.tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        depth[front] = zc
        mask[front] = p.mask_id
        rgb[front] = col[front]
    depth[~np.isfinite(depth)] = 0.0
    T = make_pose(np.eye(3), np.asarray(cam_xyz, float))
    return Frame(index=t, timestamp_ns=t * 33_333_333, rgb=rgb, T_world_camera=T, intrinsics=intr,
                 depth=depth, mask=mask)


def tabletop_planes(object_velocity=(0.0, 0.0)) -> list[Plane]:
    """A background wall at 0.9 m and an object card at 0.6 m."""
    return [
        Plane(1, 0.9, -1.0, 1.0, -1.0, 1.0, texture(1)),
        Plane(2, 0.6, -0.08, 0.08, -0.06, 0.06, texture(2), velocity=object_velocity),
    ]


def test_render_depth_and_mask_are_exact():
    f = render(tabletop_planes(), np.zeros(3), 0)
    # the principal point sees the object card, a corner sees the wall
    assert f.mask[60, 80] == 2 and np.isclose(f.depth[60, 80], 0.6)
    assert f.mask[0, 0] == 1 and np.isclose(f.depth[0, 0], 0.9)
    # card spans x in [-0.08, 0.08) at z = 0.6: u = cx + fx * x / z = 79.5 +- 16
    cols = np.flatnonzero(f.mask[60] == 2)
    assert cols.min() == 64 and cols.max() == 95
