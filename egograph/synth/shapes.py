"""Triangle meshes for the synthetic scenes, built from primitives.

Every shape is a :class:`Mesh`: vertices (V, 3), triangles (T, 3) and one
RGB albedo per triangle. Textures are geometry (floor tiles are quads of
alternating tone, wood is strips), so rendering needs no per-pixel texture
work and textures stay put on moving objects. Object models
are expressed in their own frame with the origin at the centre of the base
(the face that rests on a surface) and z up, so that placing an object is a
pose whose translation is the contact point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3) float64
    triangles: np.ndarray  # (T, 3) int32
    colors: np.ndarray  # (T, 3) float32 in [0, 1]

    @property
    def num_triangles(self) -> int:
        return int(len(self.triangles))

    def transformed(self, T: np.ndarray) -> "Mesh":
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return Mesh(v, self.triangles, self.colors)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def to_o3d(self) -> o3d.t.geometry.TriangleMesh:
        m = o3d.t.geometry.TriangleMesh()
        m.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        m.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return m


def concat(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all the parts (vertex indices offset)."""
    offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offs)]).astype(np.int32),
        np.concatenate([m.colors for m in meshes]).astype(np.float32),
    )


def _from_legacy(m: o3d.geometry.TriangleMesh, color) -> Mesh:
    v = np.asarray(m.vertices, dtype=np.float64)
    t = np.asarray(m.triangles, dtype=np.int32)
    c = np.broadcast_to(np.asarray(color, np.float32), (len(t), 3)).copy()
    return Mesh(v, t, c)


def box(extent, center=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7)) -> Mesh:
    """An axis-aligned box of full side lengths ``extent`` centred at ``center``."""
    e = np.asarray(extent, float)
    m = o3d.geometry.TriangleMesh.create_box(float(e[0]), float(e[1]), float(e[2]))
    m.translate(np.asarray(center, float) - e / 2.0)
    return _from_legacy(m, color)


def wood_slab(extent, center=(0.0, 0.0, 0.0), color=(0.6, 0.4, 0.25), strips: int = 9) -> Mesh:
    """A box made of ``strips`` planks along x with alternating tone (wood grain)."""
    e = np.asarray(extent, float)
    c = np.asarray(center, float)
    w = e[1] / strips
    tones = 1.0 + 0.07 * np.sin(np.arange(strips) * 2.4) * np.array([1, -1])[np.arange(strips) % 2]
    return concat([box((e[0], w, e[2]), c + [0.0, -e[1] / 2 + (k + 0.5) * w, 0.0], np.clip(np.asarray(color) * t, 0, 1))
                   for k, t in enumerate(tones)])


def tiled_floor(lo, hi, color, tile: float = 0.5, z: float = 0.0) -> Mesh:
    """Upward-facing quads of ``tile`` metres in alternating tones between
    ``lo`` and ``hi`` (xy), at height z."""
    nx = max(1, int(np.ceil((hi[0] - lo[0]) / tile)))
    ny = max(1, int(np.ceil((hi[1] - lo[1]) / tile)))
    gx = np.linspace(lo[0], hi[0], nx + 1)
    gy = np.linspace(lo[1], hi[1], ny + 1)
    X, Y = np.meshgrid(gx, gy)
    v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    i, j = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    a = (i * (nx + 1) + j).ravel()
    b, c, d = a + 1, a + nx + 2, a + nx + 1
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    parity = ((i + j) % 2).ravel()
    tone = np.where(parity == 1, 0.92, 1.04)
    col = np.clip(np.asarray(color, np.float32)[None] * tone[:, None], 0, 1).astype(np.float32)
    return Mesh(v, tris, np.concatenate([col, col]))


def cylinder(radius: float, height: float, base=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7),
             resolution: int = 16, axis: str = "z") -> Mesh:
    """A closed cylinder along ``axis`` whose base centre is ``base``."""
    m = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution, 1)
    m.translate((0.0, 0.0, height / 2.0))
    if axis != "z":
        R = {"x": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float),
             "y": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)}[axis]
        m.rotate(R, center=(0.0, 0.0, 0.0))
    m.translate(np.asarray(base, float))
    return _from_legacy(m, color)


def ellipsoid(radii, center=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7), resolution: int = 8) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution)
    v = np.asarray(m.vertices) * np.asarray(radii, float) + np.asarray(center, float)
    m.vertices = o3d.utility.Vector3dVector(v)
    return _from_legacy(m, color)


def torus(radius: float, tube: float, center=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7),
          plane: str = "xz") -> Mesh:
    """A torus in the given plane (``xz``: a handle standing up beside a mug)."""
    m = o3d.geometry.TriangleMesh.create_torus(radius, tube, 16, 8)
    if plane == "xz":
        m.rotate(np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float), center=(0.0, 0.0, 0.0))
    m.translate(np.asarray(center, float))
    return _from_legacy(m, color)


def lathe(profile: np.ndarray, colors, segments: int = 20, closed_top: bool = True) -> Mesh:
    """A surface of revolution about z.

    ``profile`` (K, 2) rows ``(r, z)`` from the bottom up; ``colors`` (K-1, 3)
    is the albedo of each band between consecutive profile rows (bands make
    stripes and labels). The bottom is capped, and the top too if ``closed_top``.
    """
    profile = np.asarray(profile, float)
    colors = np.asarray(colors, np.float32).reshape(-1, 3)
    K = len(profile)
    if len(colors) == 1:
        colors = np.repeat(colors, K - 1, axis=0)
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)  # (S, 2)
    v = np.concatenate(
        [profile[:, :1, None] * ring.T[None], np.broadcast_to(profile[:, 1:2, None], (K, 1, segments))], axis=1
    )  # (K, 3, S)
    verts = v.transpose(0, 2, 1).reshape(-1, 3)
    k = np.arange(K - 1)[:, None]
    s = np.arange(segments)[None, :]
    s1 = (s + 1) % segments
    i00, i01 = k * segments + s, k * segments + s1
    i10, i11 = (k + 1) * segments + s, (k + 1) * segments + s1
    tris = np.concatenate(
        [np.stack([i00, i01, i11], -1).reshape(-1, 3), np.stack([i00, i11, i10], -1).reshape(-1, 3)]
    )
    band = np.concatenate([np.repeat(np.arange(K - 1), segments)] * 2)
    tcol = colors[band]
    # caps: fan around an added centre vertex
    extra_v = [np.array([[0.0, 0.0, profile[0, 1]]])]
    cb = len(verts)
    cap_b = np.stack([np.full(segments, cb), s1[0], s[0]], -1)
    caps, capc = [cap_b], [np.repeat(colors[:1], segments, 0)]
    if closed_top:
        extra_v.append(np.array([[0.0, 0.0, profile[-1, 1]]]))
        top = (K - 1) * segments
        caps.append(np.stack([np.full(segments, cb + 1), top + s[0], top + s1[0]], -1))
        capc.append(np.repeat(colors[-1:], segments, 0))
    verts = np.concatenate([verts] + extra_v)
    tris = np.concatenate([tris] + caps).astype(np.int32)
    tcol = np.concatenate([tcol] + capc)
    return Mesh(verts, tris, tcol.astype(np.float32))
