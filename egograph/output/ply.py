"""``objects/<id>.ply``: an object's points in its track's colour, as the
binary PLY open3d writes (so no run needs open3d), written atomically and
checked (:mod:`egograph.output.atomic`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egograph.output.atomic import atomic_path, verify_ply


# --------------------------------------------------------------------------- colours


def id_color(ids: np.ndarray | int) -> np.ndarray:
    """A deterministic, well-spread RGB colour in [0, 1] per integer id
    (golden-ratio hues, fixed saturation/value). Shape (..., 3).

    HSV to RGB by the usual six-sector formula, in numpy: the same values as
    ``matplotlib.colors.hsv_to_rgb`` (tested), without importing matplotlib
    into a run."""
    ids = np.asarray(ids, dtype=np.int64)
    h = np.mod(ids * 0.61803398875 + 0.13, 1.0)
    s, v = 0.75, 0.92
    h6 = h * 6.0
    sector = h6.astype(int)
    f = h6 - sector
    p = np.full_like(h, v * (1.0 - s))
    q = v * (1.0 - s * f)
    t = v * (1.0 - s * (1.0 - f))
    vv = np.full_like(h, v)
    sector = sector % 6
    cases = [sector == k for k in range(6)]
    r = np.select(cases, [vv, q, p, p, t, vv])
    g = np.select(cases, [t, vv, vv, q, p, p])
    b = np.select(cases, [p, p, t, vv, vv, q])
    return np.stack([r, g, b], axis=-1)


#: the header of ``objects/N.ply``; byte for byte the one open3d's ``write_point_cloud``
#: writes for a coloured point cloud (binary), so files read the same either way
_PLY_HEAD = (
    "ply\nformat binary_little_endian 1.0\ncomment Created by Open3D\nelement vertex {n}\n"
    "property double x\nproperty double y\nproperty double z\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
)
_PLY_VERTEX = np.dtype([("xyz", "<f8", (3,)), ("rgb", "u1", (3,))])  # 27 bytes a vertex, packed


def ply_bytes(points: np.ndarray, color: np.ndarray) -> bytes:
    """``points`` (N, 3) in one RGB ``color`` (in [0, 1]) as a binary little-endian
    PLY: the bytes open3d writes for the same point cloud (the colour as
    ``floor(255 c + 0.5)``, clamped to 0..255), built with numpy in one pass."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    rgb = np.clip(np.floor(np.asarray(color, dtype=np.float64).reshape(3) * 255.0 + 0.5), 0, 255).astype(np.uint8)
    rows = np.empty(len(pts), dtype=_PLY_VERTEX)
    rows["xyz"] = pts
    rows["rgb"] = rgb
    return _PLY_HEAD.format(n=len(pts)).encode("ascii") + rows.tobytes()


def write_points_ply(path: Path, points: np.ndarray, color: np.ndarray) -> Path:
    """``points`` (N, 3) in one ``color`` as a binary PLY (:func:`ply_bytes`),
    written atomically and checked: the file's size must match its header and
    the header the N points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    with atomic_path(path, verify=verify_ply({"vertex": len(pts)})) as tmp:
        tmp.write_bytes(ply_bytes(pts, color))
    return path
