"""Rendering of a synthetic scene: z-buffer rasterisation or ray casting.

Two back ends give the same images (they differ only on pixel centres that
lie on a triangle edge, and where coplanar faces of different colour
coincide):

- ``raster`` (default when numba is installed): the z-buffer rasteriser of
  :mod:`egograph.synth.raster`, ~6x less CPU than ray casting.
- ``raycast``: open3d's ``RaycastingScene`` (Embree). The static scene (room
  shell, furniture, every object at rest) is one BVH, rebuilt only when an
  object is picked up or put down. The few moving meshes (the hand, a
  carried object) go into a small per-frame scene cast only over the convex
  hull of their projection, composited by nearest hit. Rays come from
  ``create_rays_pinhole`` with camera-frame directions ``K^-1 [u, v, 1]``
  (z = 1), so ``t_hit`` is the z-depth directly.

Shading is flat and two-sided, computed once per triangle (ambient + a sun
+ a fill light), so a pixel costs one table look-up.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from egograph.errors import ConfigError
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


class _Tables:
    """``items`` merged into one triangle mesh, with per-triangle instance id
    and colour tables whose last row stands for a miss (instance 0, black)."""

    def __init__(self, items: list[tuple[int, Mesh]]):
        self.mesh = concat([m for _, m in items])
        self.num = self.mesh.num_triangles
        counts = [m.num_triangles for _, m in items]
        self.instance = np.append(np.repeat(np.array([i for i, _ in items], np.int32), counts), np.int32(0))
        self.colors = np.concatenate([shade_triangles(self.mesh), np.zeros((1, 3), np.uint8)])


class _Geometry(_Tables):
    """The tables and an open3d RaycastingScene of the merged mesh."""

    def __init__(self, items: list[tuple[int, Mesh]]):
        super().__init__(items)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(self.mesh.to_o3d())

    def cast(self, rays: o3d.core.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(t (N,) float32 with inf on a miss, triangle row (N,), ``num`` on a miss)."""
        r = self.scene.cast_rays(rays)
        prim = r["primitive_ids"].numpy().reshape(-1)  # uint32, INVALID_ID (2^32 - 1) on a miss
        return r["t_hit"].numpy().reshape(-1), np.minimum(prim, np.uint32(self.num))


def has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


RENDERERS = ("auto", "raster", "raycast")


def resolve_renderer(name: str) -> str:
    """``raster`` or ``raycast`` for a requested back end (``auto``: raster when numba is installed)."""
    if name not in RENDERERS:
        raise ConfigError(f"unknown synth renderer {name!r}; valid: {', '.join(RENDERERS)}")
    if name == "auto":
        return "raster" if has_numba() else "raycast"
    if name == "raster" and not has_numba():
        raise ConfigError("synth renderer 'raster' needs numba (pip install numba); or use renderer='raycast'")
    return name


class Renderer:
    """Renders views of a static scene plus a few moving meshes (see the module docstring)."""

    def __init__(self, intrinsics: CameraIntrinsics, backend: str = "auto"):
        self.backend = resolve_renderer(backend)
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
        self.static: _Tables | None = None

    def set_static(self, items: list[tuple[int, Mesh]]) -> None:
        """(Re)build the static scene from (instance id, world-frame mesh) pairs."""
        self.static = _Tables(items) if self.backend == "raster" else _Geometry(items)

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
        if self.backend == "raster":
            return self._rasterize(T_world_camera, dynamic)
        return self._raycast(T_world_camera, dynamic)

    def _rasterize(self, T_world_camera: np.ndarray, dynamic) -> RenderOutput:
        from egograph.synth.raster import rasterize

        W, H = self.K.width, self.K.height
        R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
        k = self.K
        zbuf = np.full((H, W), np.inf)
        ids = np.full((H, W), np.iinfo(np.int32).max, np.int32)
        st = self.static
        rasterize((st.mesh.vertices - t) @ R, st.mesh.triangles, k.fx, k.fy, k.cx, k.cy, zbuf, ids, 0)
        instance, colors = st.instance, st.colors
        if dynamic:
            dyn = _Tables(list(dynamic))
            rasterize((dyn.mesh.vertices - t) @ R, dyn.mesh.triangles, k.fx, k.fy, k.cx, k.cy, zbuf, ids, st.num)
            instance = np.concatenate([st.instance[:-1], dyn.instance])  # one miss row, last
            colors = np.concatenate([st.colors[:-1], dyn.colors])
        tri = np.minimum(ids.reshape(-1), len(instance) - 1)
        inst = np.take(instance, tri).reshape(H, W)
        is_hand = inst == HAND_ID
        inst[is_hand] = 0
        return RenderOutput(rgb=np.take(colors, tri, axis=0).reshape(H, W, 3),
                            depth=np.where(np.isfinite(zbuf), zbuf, 0.0).astype(np.float32), instance=inst,
                            hand=is_hand.view(np.uint8))

    def _raycast(self, T_world_camera: np.ndarray, dynamic) -> RenderOutput:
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
