"""Voxel grids over point clouds: packed integer voxel keys V(P) (Eq. 6) and
voxel downsampling with a bound on the number of points (Eq. 5's re-downsampling)."""

from __future__ import annotations

import numpy as np

_BITS = 21  # per axis: +-2^20 voxels (+-31 km at 3 cm)
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


def max_coordinate(voxel_size: float) -> float:
    """The largest |coordinate| (metres) the packed keys can hold at ``voxel_size``."""
    return float(_OFFSET * voxel_size)


def _cells(points: np.ndarray, voxel_size: float) -> np.ndarray:
    P = np.asarray(points, dtype=np.float64)
    if voxel_size <= 0:
        raise ValueError(f"voxel size must be > 0, got {voxel_size}")
    ijk = np.floor(P / voxel_size).astype(np.int64)
    if len(ijk) and (ijk.min() < -_OFFSET or ijk.max() >= _OFFSET):
        raise ValueError(
            f"points span more than +-{_OFFSET} voxels of {voxel_size} m; are they in metres?"
        )
    return ijk


def pack_cells(ijk: np.ndarray) -> np.ndarray:
    """Pack integer voxel coordinates (N, 3) into one int64 key each (lexicographic in x, y, z)."""
    ijk = np.asarray(ijk, dtype=np.int64) + _OFFSET
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.int64)
    return np.stack([(keys >> (2 * _BITS)) & _MASK, (keys >> _BITS) & _MASK, keys & _MASK], axis=1) - _OFFSET


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """``V(P)``: the sorted unique keys of the voxels of side ``voxel_size`` that ``points`` occupy."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(pack_cells(_cells(points, voxel_size)))


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """One point per occupied voxel (the centroid of its points), in voxel-key
    order, so the result does not depend on the order of the input points."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return P.reshape(0, 3)
    keys, inv, counts = np.unique(pack_cells(_cells(P, voxel_size)), return_inverse=True, return_counts=True)
    out = np.empty((len(keys), 3))
    for a in range(3):
        out[:, a] = np.bincount(inv, weights=P[:, a], minlength=len(keys)) / counts
    return out


def grid_keys(points: np.ndarray, voxel_size: float) -> np.ndarray | None:
    """The voxel keys of a downsampled cloud (one point per voxel, in key
    order: :func:`voxel_downsample`'s output), or None when two of its points
    fall in one voxel or out of order (a centroid rounded across a voxel
    face), so that :func:`downsample_union` does not apply."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return np.zeros(0, dtype=np.int64)
    keys = pack_cells(_cells(P, voxel_size))
    return keys if bool(np.all(keys[1:] > keys[:-1])) else None


def downsample_union(old: np.ndarray, old_keys: np.ndarray, new: np.ndarray, voxel_size: float) -> np.ndarray:
    """``voxel_downsample(concatenate([old, new]), voxel_size)`` bit for bit,
    where ``old`` (M, 3) is already downsampled at ``voxel_size`` and
    ``old_keys`` are its :func:`grid_keys`: only the N new points are sorted
    (O(N log N) plus O(M) copies instead of sorting M + N keys). A voxel's
    centroid sums its old point first, then the new ones in input order,
    as :func:`voxel_downsample` does."""
    old = np.asarray(old, dtype=np.float64)
    new = np.asarray(new, dtype=np.float64)
    if len(new) == 0 or len(old) == 0:
        return voxel_downsample(np.concatenate([old.reshape(-1, 3), new.reshape(-1, 3)]), voxel_size)
    u, inv, cnt = np.unique(pack_cells(_cells(new, voxel_size)), return_inverse=True, return_counts=True)
    inv = inv.ravel()
    pos = np.searchsorted(old_keys, u)
    hit = old_keys[np.minimum(pos, len(old_keys) - 1)] == u
    fresh = ~hit
    row = pos + np.cumsum(fresh) - fresh  # each new voxel's row in the output (fresh ones inserted before old_keys[pos])
    out = np.empty((len(old) + int(fresh.sum()), 3))
    is_old = np.ones(len(out), bool)
    is_old[row[fresh]] = False
    out[is_old] = old + 0.0  # 0.0 + x, as bincount sums: -0.0 becomes 0.0
    k_hit = np.flatnonzero(hit)
    idx = np.concatenate([k_hit, inv])
    counts = cnt + hit
    for a in range(3):
        out[row, a] = np.bincount(idx, weights=np.concatenate([old[pos[k_hit], a], new[:, a]]), minlength=len(u)) / counts
    return out


#: below this many points already on the grid, sorting everything again is as fast as the union
UNION_MIN_POINTS = 8000


def bounded_downsample(points: np.ndarray, voxel_size: float, max_points: int,
                       base: int | None = None) -> tuple[np.ndarray, float]:
    """Voxel-downsample ``points`` and, while more than ``max_points`` remain,
    re-voxelise the result with a coarser grid (the side grows by
    ``sqrt(n / max_points)``: the count of a surface-like cloud falls with the
    square of the voxel side). Returns the points and the voxel size used.
    ``base``: the first ``base`` points are a cloud already downsampled at
    ``voxel_size`` (a track's P_i before a static update, Eq. 5): from
    :data:`UNION_MIN_POINTS` on, only the others are sorted
    (:func:`downsample_union`, the same result bit for bit; 25-35 % faster
    at 15k-35k points on the grid, slower below ~5k)."""
    keys = grid_keys(points[:base], voxel_size) if base is not None and base >= UNION_MIN_POINTS else None
    if keys is not None:
        P = downsample_union(points[:base], keys, points[base:], voxel_size)
    else:
        P = voxel_downsample(points, voxel_size)
    size = float(voxel_size)
    while max_points > 0 and len(P) > max_points:
        size *= max(np.sqrt(len(P) / max_points), 1.05)
        P = voxel_downsample(P, size)
    return P, size
