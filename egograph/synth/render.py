"""Ray-cast rendering of a synthetic scene with open3d's RaycastingScene.

The static scene (room shell, furniture, every object at rest) is one
Embree BVH, rebuilt only when an object is picked up or put down. The few
moving meshes (the hand, a carried object) go into a small per-frame scene
that is cast only over their projected image rectangle; the two are
composited by nearest hit. Rays come from ``create_rays_pinhole`` with
camera-frame directions ``K^-1 [u, v, 1]`` (z = 1), so ``t_hit`` is the
z-depth directly.

Shading is flat and two-sided, computed once per triangle (ambient + a sun
+ a fill light), so a pixel costs one ray and one table look-up.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from egograph.geometry import invert_pose
from egograph.synth.shapes import Mesh, concat
from egograph.types import CameraIntrinsics

HAND_ID = -1  # instance id of hand geometry inside the renderer
SUN = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])
FILL = np.array([-0.6, 0.7, 0.2]) / np.linalg.norm([-0.6, 0.7, 0.2])
_GROW = np.ones((5, 5), np.uint8)  # 2 px margin around the projected hull of a moving mesh


@dataclass
class RenderOutput:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth, 0 = no hit
    instance: np.ndarray  # (H, W) int32, 0 = background, hand pixels 0
    hand: np.ndarray  # (H, W) uint8, 1 = right hand


def shade_triangles(mesh: Mesh) -> np.ndarray:
    """uint8 RGB of each triangle: albedo x (0.38 + 0.45 |n.sun| + 0.2 |n.fill|)."""
    v = mesh.vertices[mesh.triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    k = 0.38 + 0.45 * np.abs(n @ SUN) + 0.2 * np.abs(n @ FILL)
    return np.clip(mesh.colors * k[:, None] * 255.0 + 0.5, 0, 255).astype(np.uint8)


class _Geometry:
    """One RaycastingScene holding ``items`` merged into a single triangle mesh,
    with per-triangle instance id and colour tables (last row: misses)."""

    def __init__(self, items: list[tuple[int, Mesh]]):
        merged = concat([m for _, m in items])
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(merged.to_o3d())
        self.num = merged.num_triangles
        counts = [m.num_triangles for _, m in items]
        self.instance = np.append(np.repeat(np.array([i for i, _ in items], np.int32), counts), np.int32(0))
        self.colors = np.concatenate([shade_triangles(merged), np.zeros((1, 3), np.uint8)])  # misses are black

    def cast(self, rays: o3d.core.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(t (N,) float32 with inf on a miss, triangle row (N,), ``num`` on a miss)."""
        r = self.scene.cast_rays(rays)
        prim = r["primitive_ids"].numpy().reshape(-1)  # uint32, INVALID_ID (2^32 - 1) on a miss
        return r["t_hit"].numpy().reshape(-1), np.minimum(prim, np.uint32(self.num))


class Renderer:
    def __init__(self, intrinsics: CameraIntrinsics):
        self.K = intrinsics
        # open3d puts pixel centres at u + 0.5; egograph (OpenCV) at integer u
        K = intrinsics.K.copy()
        K[0, 2] += 0.5
        K[1, 2] += 0.5
        self._K_o3d = o3d.core.Tensor(K)
        W, H = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.rays_cam = np.stack(
            [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1
        ).astype(np.float32)  # (H, W, 3), z = 1
        self.static: _Geometry | None = None

    def set_static(self, items: list[tuple[int, Mesh]]) -> None:
        """(Re)build the static scene from (instance id, world-frame mesh) pairs."""
        self.static = _Geometry(items)

    def rays(self, T_world_camera: np.ndarray) -> o3d.core.Tensor:
        """(H, W, 6) rays: origin, direction with camera-frame z = 1."""
        return o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            self._K_o3d, o3d.core.Tensor(invert_pose(T_world_camera)), self.K.width, self.K.height
        )

    def _footprint(self, T_world_camera: np.ndarray, meshes: list[Mesh]) -> np.ndarray | None:
        """Flat indices of the pixels whose rays can hit ``meshes``, or None.

        Each mesh in front of the camera covers the convex hull of its projected
        vertices (the projection of a mesh lies inside it), filled and grown by
        2 px against vertex rounding. A mesh that reaches the near plane
        (z <= 1 cm) or projects far outside the image covers its image
        rectangle instead, with vertices behind pushed to the near plane."""
        W, H = self.K.width, self.K.height
        cover = np.zeros((H, W), np.uint8)
        far = 8 * max(W, H)
        for m in meshes:
            pc = (m.vertices - T_world_camera[:3, 3]) @ T_world_camera[:3, :3]
            if np.all(pc[:, 2] <= 0.0):
                continue
            z = np.maximum(pc[:, 2], 0.01)
            u = self.K.fx * pc[:, 0] / z + self.K.cx
            v = self.K.fy * pc[:, 1] / z + self.K.cy
            if np.any(pc[:, 2] <= 0.01) or np.abs(u).max() > far or np.abs(v).max() > far:
                x0, x1 = int(np.clip(np.floor(u.min()) - 1, 0, W)), int(np.clip(np.ceil(u.max()) + 2, 0, W))
                y0, y1 = int(np.clip(np.floor(v.min()) - 1, 0, H)), int(np.clip(np.ceil(v.max()) + 2, 0, H))
                cover[y0:y1, x0:x1] = 1
                continue
            hull = cv2.convexHull(np.round(np.stack([u, v], 1)).astype(np.int32))
            cv2.fillConvexPoly(cover, hull, 1)
        idx = np.flatnonzero(cv2.dilate(cover, _GROW))
        return idx if len(idx) else None

    def render(self, T_world_camera: np.ndarray, dynamic: list[tuple[int, Mesh]] = ()) -> RenderOutput:
        """Render one view. ``dynamic``: (instance id or HAND_ID, world mesh)."""
        assert self.static is not None, "set_static first"
        W, H = self.K.width, self.K.height
        rays = self.rays(T_world_camera)
        t, tri = self.static.cast(rays)
        t = t.reshape(H, W)
        inst = np.take(self.static.instance, tri).reshape(H, W)  # np.take: ~4x faster than fancy indexing
        rgb = np.take(self.static.colors, tri, axis=0).reshape(H, W, 3)
        idx = self._footprint(T_world_camera, [m for _, m in dynamic]) if dynamic else None
        if idx is not None:
            dyn = _Geometry(list(dynamic))
            td, trid = dyn.cast(o3d.core.Tensor.from_numpy(rays.numpy().reshape(-1, 6)[idx]))
            closer = td < t.reshape(-1)[idx]  # nearest hit wins
            j, trid = idx[closer], trid[closer]
            t.reshape(-1)[j] = td[closer]
            inst.reshape(-1)[j] = np.take(dyn.instance, trid)
            rgb.reshape(-1, 3)[j] = np.take(dyn.colors, trid, axis=0)
        is_hand = inst == HAND_ID
        inst[is_hand] = 0
        return RenderOutput(rgb=rgb, depth=np.where(np.isfinite(t), t, np.float32(0.0)), instance=inst,
                            hand=is_hand.view(np.uint8))
