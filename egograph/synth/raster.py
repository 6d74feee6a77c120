"""A z-buffer triangle rasteriser for the synthetic renderer (numba, CPU).

What a primary ray cast computes, for a pinhole camera, with a z-buffer:
pixel (x, y) (integer = pixel centre, OpenCV convention) is covered by a
triangle when its three screen-space barycentrics at (x, y) are >= 0, and
its depth is the z of the triangle's plane there, ``1 / z = sum_i b_i / z_i``
(1/z is affine in screen coordinates on a plane, so this is exact, not an
approximation). Triangles crossing the near plane are clipped against it
(Sutherland-Hodgman) first. The nearest triangle wins; of two coplanar ones
(relative depth difference under 1e-9) the one drawn first stays, so
coincident faces do not speckle. Faces are two-sided.

About 6x less CPU than open3d's Embree ray casting of the same view for the
synthetic scenes (~56k triangles at 512x512): most rays cost a BVH walk, a
triangle costs a few arithmetic operations per covered pixel. The kernels
release the GIL, so a render thread runs beside the rest of the generator.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NEAR = 1e-4  # m: the near plane (the ray caster has none; nothing in a scene is this close)
_COPLANAR = 1.0 - 1e-9


@njit(cache=True, nogil=True)
def _fill(x0, y0, z0, x1, y1, z1, x2, y2, z2, tid, fx, fy, cx, cy, zbuf, ids):  # pragma: no cover (jit)
    """Rasterise one camera-frame triangle (all z > 0) into ``zbuf``/``ids``."""
    H, W = zbuf.shape
    u0, v0 = fx * x0 / z0 + cx, fy * y0 / z0 + cy
    u1, v1 = fx * x1 / z1 + cx, fy * y1 / z1 + cy
    u2, v2 = fx * x2 / z2 + cx, fy * y2 / z2 + cy
    area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
    if area == 0.0 or not np.isfinite(area):  # edge-on: no pixel centre is strictly inside
        return
    # clamp as floats first: a far-off vertex must not overflow the int conversion
    xa = int(max(np.ceil(min(u0, u1, u2)), 0.0))
    xb = int(min(np.floor(max(u0, u1, u2)), W - 1.0))
    ya = int(max(np.ceil(min(v0, v1, v2)), 0.0))
    yb = int(min(np.floor(max(v0, v1, v2)), H - 1.0))
    if xa > xb or ya > yb:
        return
    inv = 1.0 / area
    w0, w1, w2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
    # barycentric of vertex i: b_i(x, y) = A_i x + B_i y + C_i (the edge function of the opposite edge / area)
    A0, B0, C0 = (v1 - v2) * inv, (u2 - u1) * inv, (u1 * v2 - u2 * v1) * inv
    A1, B1, C1 = (v2 - v0) * inv, (u0 - u2) * inv, (u2 * v0 - u0 * v2) * inv
    A2, B2, C2 = (v0 - v1) * inv, (u1 - u0) * inv, (u0 * v1 - u1 * v0) * inv
    for y in range(ya, yb + 1):
        r0, r1, r2 = B0 * y + C0, B1 * y + C1, B2 * y + C2
        # the span where every b_i >= 0, with a 1 px margin (the per-pixel test decides)
        lo, hi = float(xa), float(xb)
        if A0 > 0.0:
            lo = max(lo, -r0 / A0 - 1.0)
        elif A0 < 0.0:
            hi = min(hi, -r0 / A0 + 1.0)
        elif r0 < 0.0:
            continue
        if A1 > 0.0:
            lo = max(lo, -r1 / A1 - 1.0)
        elif A1 < 0.0:
            hi = min(hi, -r1 / A1 + 1.0)
        elif r1 < 0.0:
            continue
        if A2 > 0.0:
            lo = max(lo, -r2 / A2 - 1.0)
        elif A2 < 0.0:
            hi = min(hi, -r2 / A2 + 1.0)
        elif r2 < 0.0:
            continue
        if lo > hi:
            continue
        for x in range(int(np.ceil(lo)), int(np.floor(hi)) + 1):
            b0, b1, b2 = A0 * x + r0, A1 * x + r1, A2 * x + r2
            if b0 < 0.0 or b1 < 0.0 or b2 < 0.0:
                continue
            z = 1.0 / (b0 * w0 + b1 * w1 + b2 * w2)
            if z < zbuf[y, x] * _COPLANAR:
                zbuf[y, x] = z
                ids[y, x] = tid


@njit(cache=True, nogil=True)
def rasterize(P, triangles, fx, fy, cx, cy, zbuf, ids, id_offset):  # pragma: no cover (jit)
    """Draw triangles ``triangles`` (T, 3) over camera-frame vertices ``P``
    (V, 3) into the depth buffer ``zbuf`` (H, W) float64 (inf = empty) and
    ``ids`` (H, W) int32, which receives ``id_offset + k`` for triangle k."""
    poly = np.empty((4, 3))
    for k in range(triangles.shape[0]):
        a, b, c = triangles[k, 0], triangles[k, 1], triangles[k, 2]
        za, zb, zc = P[a, 2], P[b, 2], P[c, 2]
        ina, inb, inc = za > NEAR, zb > NEAR, zc > NEAR
        if not (ina or inb or inc):
            continue
        tid = k + id_offset
        if ina and inb and inc:
            _fill(P[a, 0], P[a, 1], za, P[b, 0], P[b, 1], zb, P[c, 0], P[c, 1], zc, tid, fx, fy, cx, cy, zbuf, ids)
            continue
        n = 0  # clip against z = NEAR: a triangle or a quad
        for i in range(3):
            p = a if i == 0 else (b if i == 1 else c)
            q = b if i == 0 else (c if i == 1 else a)
            zp, zq = P[p, 2], P[q, 2]
            if zp > NEAR:
                poly[n, 0], poly[n, 1], poly[n, 2] = P[p, 0], P[p, 1], zp
                n += 1
            if (zp > NEAR) != (zq > NEAR):
                s = (NEAR - zp) / (zq - zp)
                poly[n, 0] = P[p, 0] + s * (P[q, 0] - P[p, 0])
                poly[n, 1] = P[p, 1] + s * (P[q, 1] - P[p, 1])
                poly[n, 2] = NEAR
                n += 1
        for j in range(1, n - 1):
            _fill(poly[0, 0], poly[0, 1], poly[0, 2], poly[j, 0], poly[j, 1], poly[j, 2],
                  poly[j + 1, 0], poly[j + 1, 1], poly[j + 1, 2], tid, fx, fy, cx, cy, zbuf, ids)
