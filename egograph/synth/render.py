"""Ray-cast rendering of a synthetic scene with open3d's RaycastingScene.

The static scene (room shell, furniture, every object at rest) is one
Embree BVH, rebuilt only when an object is picked up or put down. The few
moving meshes (the hand, a carried object) go into a small per-frame scene
that is cast only over their projected image rectangle; the two are
composited by nearest hit. Rays are cast with camera-frame directions
``K^-1 [u, v, 1]`` (z = 1), so ``t_hit`` is directly the z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from egograph.synth.shapes import PATTERN_FABRIC, PATTERN_PLASTER, PATTERN_TILES, PATTERN_WOOD, Mesh
from egograph.types import CameraIntrinsics

HAND_ID = -1  # instance id of hand geometry inside the renderer
LIGHT_DIR = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])


@dataclass
class RenderOutput:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth, 0 = no hit
    instance: np.ndarray  # (H, W) int32, 0 = background, hand pixels 0
    hand: np.ndarray  # (H, W) uint8, 1 = right hand


class _Geometry:
    """A RaycastingScene with per-geometry instance ids and per-triangle albedo."""

    def __init__(self, items: list[tuple[int, Mesh]]):
        self.scene = o3d.t.geometry.RaycastingScene()
        inst, offs, cols, pats = [], [], [], []
        n = 0
        for iid, mesh in items:
            self.scene.add_triangles(mesh.to_o3d())
            inst.append(iid)
            offs.append(n)
            cols.append(mesh.colors)
            pats.append(mesh.patterns)
            n += mesh.num_triangles
        self.instance = np.array(inst + [0], np.int32)  # last entry: misses
        self.offset = np.array(offs + [0], np.int64)
        self.colors = np.concatenate(cols + [np.zeros((1, 3), np.float32)]) if cols else np.zeros((1, 3), np.float32)
        self.patterns = np.concatenate(pats + [np.zeros(1, np.uint8)]) if pats else np.zeros(1, np.uint8)
        self.num = len(items)

    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        r = self.scene.cast_rays(o3d.core.Tensor(rays))
        g = r["geometry_ids"].numpy().astype(np.int64)
        hit = g < self.num
        g = np.where(hit, g, self.num)
        prim = np.where(hit, r["primitive_ids"].numpy().astype(np.int64), 0)
        tri = np.where(hit, self.offset[g] + prim, len(self.colors) - 1)
        return {
            "t": np.where(hit, r["t_hit"].numpy(), np.inf).astype(np.float32),
            "inst": self.instance[g],
            "tri": tri,
            "normal": r["primitive_normals"].numpy(),
            "geo": self,
        }


def pattern_gain(pattern: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Brightness factor of the procedural textures at world points ``p`` (N, 3)."""
    gain = np.ones(len(p), np.float32)
    for pid in (PATTERN_TILES, PATTERN_WOOD, PATTERN_PLASTER, PATTERN_FABRIC):
        sel = pattern == pid
        if not sel.any():
            continue
        q = p[sel]
        if pid == PATTERN_TILES:
            u, v = q[:, 0] / 0.5, q[:, 1] / 0.5
            fu, fv = u - np.floor(u), v - np.floor(v)
            grout = (fu < 0.03) | (fv < 0.03)
            checker = ((np.floor(u) + np.floor(v)) % 2) * 0.08 - 0.04
            g = np.where(grout, 0.72, 1.0 + checker)
        elif pid == PATTERN_WOOD:
            g = 1.0 + 0.09 * np.sin(55.0 * q[:, 0] + 3.0 * np.sin(7.0 * q[:, 1]) + 11.0 * q[:, 2])
        elif pid == PATTERN_PLASTER:
            g = 1.0 + 0.035 * np.sin(13.0 * q[:, 0] + 7.0 * q[:, 2]) * np.sin(11.0 * q[:, 1] - 5.0 * q[:, 2])
        else:
            g = 1.0 + 0.06 * np.sin(180.0 * (q[:, 0] + q[:, 1])) * np.sin(180.0 * q[:, 2])
        gain[sel] = g
    return gain


class Renderer:
    def __init__(self, intrinsics: CameraIntrinsics):
        self.K = intrinsics
        W, H = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.rays_cam = np.stack(
            [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1
        ).astype(np.float32)  # (H, W, 3), z = 1
        self.static: _Geometry | None = None

    def set_static(self, items: list[tuple[int, Mesh]]) -> None:
        """(Re)build the static scene from (instance id, world-frame mesh) pairs."""
        self.static = _Geometry(items)

    def _rays(self, T_world_camera: np.ndarray, window=None) -> np.ndarray:
        d = self.rays_cam if window is None else self.rays_cam[window[1]:window[3], window[0]:window[2]]
        d = d.reshape(-1, 3) @ T_world_camera[:3, :3].T.astype(np.float32)
        o = np.broadcast_to(T_world_camera[:3, 3].astype(np.float32), d.shape)
        return np.ascontiguousarray(np.concatenate([o, d], axis=1), dtype=np.float32)

    def _window(self, T_world_camera: np.ndarray, meshes: list[Mesh]):
        """Image rectangle (x0, y0, x1, y1) covering the meshes, or None if all behind."""
        W, H = self.K.width, self.K.height
        v = np.concatenate([m.vertices for m in meshes])
        pc = (v - T_world_camera[:3, 3]) @ T_world_camera[:3, :3]
        if np.all(pc[:, 2] <= 0.01):
            return None
        if np.any(pc[:, 2] <= 0.01):
            return (0, 0, W, H)
        u = self.K.fx * pc[:, 0] / pc[:, 2] + self.K.cx
        w = self.K.fy * pc[:, 1] / pc[:, 2] + self.K.cy
        x0, x1 = int(np.clip(np.floor(u.min()) - 1, 0, W)), int(np.clip(np.ceil(u.max()) + 2, 0, W))
        y0, y1 = int(np.clip(np.floor(w.min()) - 1, 0, H)), int(np.clip(np.ceil(w.max()) + 2, 0, H))
        if x1 <= x0 or y1 <= y0:
            return None
        return (x0, y0, x1, y1)

    def render(self, T_world_camera: np.ndarray, dynamic: list[tuple[int, Mesh]] = ()) -> RenderOutput:
        """Render one view. ``dynamic``: (instance id or HAND_ID, world mesh)."""
        assert self.static is not None, "set_static first"
        W, H = self.K.width, self.K.height
        rays = self._rays(T_world_camera)
        hit = self.static.cast(rays)
        t, inst, tri, normal = hit["t"], hit["inst"], hit["tri"], hit["normal"]
        colors = self.static.colors[tri]
        patterns = self.static.patterns[tri]
        if dynamic:
            win = self._window(T_world_camera, [m for _, m in dynamic])
            if win is not None:
                dyn = _Geometry(list(dynamic))
                sub = dyn.cast(self._rays(T_world_camera, win))
                x0, y0, x1, y1 = win
                idx = (np.arange(y0, y1)[:, None] * W + np.arange(x0, x1)[None, :]).reshape(-1)
                closer = sub["t"] < t[idx]
                j = idx[closer]
                t[j] = sub["t"][closer]
                inst[j] = sub["inst"][closer]
                normal[j] = sub["normal"][closer]
                colors[j] = dyn.colors[sub["tri"][closer]]
                patterns[j] = dyn.patterns[sub["tri"][closer]]
        valid = np.isfinite(t)
        d = rays[:, 3:]
        # shading: ambient + sun (Lambert) + a weak head light; normals face the camera
        ndotd = np.einsum("ij,ij->i", normal, d)
        normal = normal * -np.sign(ndotd)[:, None]
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        shade = 0.32 + 0.5 * np.clip(normal @ LIGHT_DIR.astype(np.float32), 0, None) + 0.28 * np.abs(
            np.einsum("ij,ij->i", normal, dn)
        )
        if np.any(patterns):
            sel = patterns > 0
            p = rays[sel, :3] + np.where(valid[sel], t[sel], 0)[:, None] * d[sel]
            shade[sel] *= pattern_gain(patterns[sel], p)
        rgb = np.clip(colors * shade[:, None] * 255.0, 0, 255)
        rgb[~valid] = 0
        is_hand = inst == HAND_ID
        depth = np.where(valid, t, 0.0).astype(np.float32)
        instance = np.where(is_hand, 0, inst).astype(np.int32)
        return RenderOutput(
            rgb=rgb.astype(np.uint8).reshape(H, W, 3),
            depth=depth.reshape(H, W),
            instance=instance.reshape(H, W),
            hand=is_hand.astype(np.uint8).reshape(H, W),
        )
